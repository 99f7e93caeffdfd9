"""Pipeline: the one place that chains stages over frames, owns progress bars and output folders.

Each `run_*` function takes paths and options from the CLI, loads settings, calls the pure core
stage by stage, writes artefacts through `outputs` (never half-written) and returns a summary line.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from tqdm import tqdm

from armcap_cli import config as config_mod
from armcap_cli import outputs
from armcap_cli.session import Session, frame_source, open_session, pair_by_name

T = TypeVar("T")


def progress(items: Iterable[T], *, total: int | None, desc: str, quiet: bool) -> Iterator[T]:
    """A tqdm bar on stderr; off with --quiet and whenever stderr is not a terminal."""
    disable = quiet or not sys.stderr.isatty()
    yield from tqdm(items, total=total, desc=desc, disable=disable, leave=False, unit="frame",
                    file=sys.stderr, dynamic_ncols=True)


def resolve_config(session: Session | None, *, config_file: Path | None,
                   overrides: Iterable[str]) -> config_mod.ResolvedConfig:
    """Settings for a session: default <- --config <- session.yaml <- --set."""
    session_yaml = session.session_yaml if session is not None else None
    return config_mod.load_config(config_file, session_yaml, tuple(overrides))


def write_config_used(out_dir: Path, resolved: config_mod.ResolvedConfig) -> Path:
    """Write `<out>/config.used.yaml`, the merged settings of this run."""
    return outputs.write_text(out_dir / "config.used.yaml", config_mod.dump_config(resolved))


# ---------------------------------------------------------------------------- info


def run_info(session_path: Path, *, config_file: Path | None = None,
             overrides: Iterable[str] = ()) -> str:
    """Describe a session: frames, image size, fps, calibration views, ground truth."""
    session = open_session(session_path)
    resolved = resolve_config(session, config_file=config_file, overrides=overrides)
    source = frame_source(session)
    s = resolved.settings
    w, h = source.image_size_px
    lines = [
        f"session:      {session.root}",
        f"frames:       {len(source)} pairs ({source.kind}), {w}x{h} px, "
        f"{s.fps:g} fps, {len(source) / s.fps:.2f} s",
    ]
    if session.calibration_dir.is_dir():
        pairs = pair_by_name(session.calibration_dir / "left", session.calibration_dir / "right",
                             what="calibration")
        cols, rows = s.checkerboard.inner_corners
        lines.append(f"calibration:  {len(pairs)} view pairs, board {cols}x{rows} inner corners, "
                     f"square {s.checkerboard.square_mm:g} mm")
    else:
        lines.append("calibration:  none (calibration/ missing)")
    for cam in ("left", "right"):
        path = session.background_path(cam)
        lines.append(f"background:   {cam}: {'yes' if path.exists() else 'MISSING'}"
                     f" ({path.name})")
    lines.append(f"ground truth: {'yes' if session.ground_truth_csv.exists() else 'no'}")
    sub = s.subject
    lines.append(f"subject:      upper arm {sub.upper_arm_mm:g} mm, forearm {sub.forearm_mm:g} mm")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- synth


def run_synth(out: Path, *, seed: int, frames: int, variant: str, image_format: str = "png",
              force: bool = False, quiet: bool = False) -> str:
    """Render a synthetic session into `out` (see `armcap_cli.synth`)."""
    from armcap_cli import synth_writer

    return synth_writer.write_session(out, seed=seed, n_frames=frames, variant=variant,
                                      image_format=image_format, force=force,
                                      progress=lambda it, total, desc: progress(
                                          it, total=total, desc=desc, quiet=quiet))
