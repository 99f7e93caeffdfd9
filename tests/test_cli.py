"""The armcap command line: help for every command, version, info, exit codes 0 / 1 / 2."""

from __future__ import annotations

import subprocess
import sys

import pytest
from click.testing import CliRunner

from armcap_cli import __version__
from armcap_cli.cli import main

COMMANDS = sorted(main.commands)


def _run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def _error_line(result) -> str:
    lines = [line for line in result.output.splitlines() if line.startswith("Error: ")]
    assert len(lines) == 1, result.output
    return lines[0]


# ---------------------------------------------------------------------------- help and version


def test_help_lists_every_subcommand_with_a_description():
    result = _run("--help")
    assert result.exit_code == 0
    listed = result.output.split("Commands:", 1)[1].splitlines()
    for name in COMMANDS:
        rows = [row.split() for row in listed if row.split()[:1] == [name]]
        assert rows, f"{name} missing from --help"
        assert len(rows[0]) > 1, f"{name} has no one-line description"
        assert main.commands[name].get_short_help_str(limit=200).strip()


@pytest.mark.parametrize("name", COMMANDS)
def test_each_subcommand_help_exits_0(name):
    result = _run(name, "--help")
    assert result.exit_code == 0, result.output
    assert result.output.startswith(f"Usage: main {name} ") or \
        result.output.startswith(f"Usage: armcap {name} ")


def test_short_help_option():
    assert _run("-h").exit_code == 0


def test_version():
    result = _run("--version")
    assert result.exit_code == 0
    assert result.output == f"armcap, version {__version__}\n"


def test_console_module_answers_help():
    out = subprocess.run([sys.executable, "-m", "armcap_cli", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "info" in out.stdout


# ---------------------------------------------------------------------------- info


def test_info_describes_a_tiny_session(make_session):
    root = make_session(n_frames=4, n_calibration=3, session_yaml={"fps": 25},
                        ground_truth=True)
    result = _run("info", str(root))
    assert result.exit_code == 0, result.output
    out = result.output
    assert "frames:       4 pairs (images), 32x24 px, 25 fps, 0.16 s" in out
    assert "calibration:  3 view pairs, board 9x6 inner corners, square 30 mm" in out
    assert "ground truth: yes" in out
    assert "background:   left: yes (left.png)" in out


def test_info_without_ground_truth_or_calibration(make_session):
    root = make_session(n_frames=2, n_calibration=0, background=False)
    out = _run("info", str(root)).output
    assert "frames:       2 pairs (images), 32x24 px, 30 fps" in out
    assert "ground truth: no" in out
    assert "calibration:  none (calibration/ missing)" in out
    assert "background:   right: MISSING (right.png)" in out


def test_info_on_a_video_session(make_session):
    out = _run("info", str(make_session(n_frames=5, video=True))).output
    assert "frames:       5 pairs (video), 32x24 px" in out


def test_info_uses_global_config_and_set(make_session, tmp_path):
    root = make_session(n_calibration=1)
    config_file = tmp_path / "cfg.yaml"
    config_file.write_text("checkerboard: {inner_corners: [7, 5]}\nfps: 50\n")
    out = _run("--config", str(config_file), "--set", "checkerboard.square_mm=24", "info",
               str(root)).output
    assert "board 7x5 inner corners, square 24 mm" in out
    assert "50 fps" in out


def test_info_missing_folder_is_exit_1(tmp_path):
    missing = tmp_path / "no_such_session"
    result = _run("info", str(missing))
    assert result.exit_code == 1
    assert _error_line(result) == f"Error: {missing}: no such session folder"


def test_bad_set_is_exit_1_with_key_path(make_session):
    root = make_session()
    result = _run("--set", "subject.forearm_mm=-360", "info", str(root))
    assert result.exit_code == 1
    assert _error_line(result) == (
        "Error: --set: subject.forearm_mm must be a positive length in mm, got -360")
    result = _run("--set", "track.limits.theta_x_deg=3", "info", str(root))
    assert result.exit_code == 1
    assert _error_line(result) == ("Error: --set: unknown key track.limits.theta_x_deg; "
                                   "did you mean track.limits.theta_s_deg?")


def test_bad_session_yaml_is_exit_1_naming_the_file(make_session):
    root = make_session(session_yaml="segment:\n  downsample: 0\n", name="bad")
    result = _run("info", str(root))
    assert result.exit_code == 1
    assert _error_line(result) == (
        "Error: bad/session.yaml: segment.downsample must be a whole number in [1, 64], got 0")


def test_layout_error_is_exit_1(make_session):
    root = make_session()
    for path in (root / "frames" / "right").iterdir():
        path.unlink()
    result = _run("info", str(root))
    assert result.exit_code == 1
    assert _error_line(result) == f"Error: {root / 'frames' / 'right'}/: no PNG or JPEG images"


@pytest.mark.parametrize("args", [["info"], ["no-such-command"], ["--set"], ["--nope"],
                                  ["info", "a", "b"]])
def test_usage_errors_are_exit_2(args):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, result.output


def test_a_bug_is_not_turned_into_an_error_line(make_session, monkeypatch):
    from armcap_cli import pipeline

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(pipeline, "run_info", broken)
    result = CliRunner().invoke(main, ["info", str(make_session())])
    assert isinstance(result.exception, ZeroDivisionError)  # traceback, not "Error: ..."
    assert "Error:" not in result.output
