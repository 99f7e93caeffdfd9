"""Errors a user can act on: each message says what is wrong, where, and what to do.

The CLI turns any `ArmcapError` into `Error: <message>` and exit code 1; anything else is a bug.
"""


class ArmcapError(Exception):
    """A fault that stops a whole run and that the user can fix."""


class ConfigError(ArmcapError):
    """A configuration file or `--set` value is malformed, unknown or out of range."""


class SessionLayoutError(ArmcapError):
    """A session folder does not follow the session contract (missing, mismatched, unreadable)."""


class CalibrationError(ArmcapError):
    """Calibration could not be computed or loaded from what was given."""


class StageError(ArmcapError):
    """A pipeline stage could not run on its inputs (missing artefact, bad artefact)."""
