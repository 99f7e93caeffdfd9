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


# ---------------------------------------------------------------------------- calibrate


def run_calibrate(session_path: Path | None, *, out: Path | None = None,
                  left: str | None = None, right: str | None = None, board: str | None = None,
                  square_mm: float | None = None, config_file: Path | None = None,
                  overrides: Iterable[str] = (), quiet: bool = False) -> str:
    """Calibrate a stereo rig from SESSION/calibration/ or loose --left/--right images.

    Writes `calibration.yaml` (or the .yaml file `out` names), `calibration.toml`,
    `calibration/*.png` and `config.used.yaml` into the output folder, each atomically and
    only once everything has been computed. Returns the summary table and a final line.
    """
    from armcap_cli import calibration, calibration_io, calibration_report
    from armcap_cli.errors import ConfigError

    loose = session_path is None
    if not loose and (left or right):
        raise ConfigError("give SESSION or --left/--right, not both")
    if loose and not (left and right):
        raise ConfigError("give a SESSION folder, or both --left and --right image folders or "
                          "globs")
    session = None if loose else open_session(session_path)
    extra = calibration_io.board_overrides(board, square_mm)
    resolved = resolve_config(session, config_file=config_file,
                              overrides=(*overrides, *extra))
    calibration_io.check_square_given(dict(resolved.origin), loose)
    s, cal = resolved.settings, resolved.settings.calibration
    if loose:
        pairs = calibration_io.pair_loose(left, right)
        where = f"--left {left!r} / --right {right!r}"
    else:
        pairs = pair_by_name(session.calibration_dir / "left", session.calibration_dir / "right",
                             what="calibration")
        where = f"{session.calibration_dir}/"
    yaml_path = (out if out is not None and out.suffix in (".yaml", ".yml") else
                 (out or (Path(".") if loose else session.default_out)) / "calibration.yaml")
    out_dir = yaml_path.parent
    the_board = calibration.Board(s.checkerboard.inner_corners, s.checkerboard.square_mm)
    paths = [p for _, lp, rp in pairs for p in (lp, rp)]
    found = calibration_io.detect_views(
        paths, the_board.inner_corners, detector=cal.detector,
        subpix_window_fraction=cal.subpix_window_fraction, workers=cal.workers,
        progress=lambda it, total, desc: progress(it, total=total, desc=desc, quiet=quiet))
    dets_left, dets_right = found[0::2], found[1::2]
    calibration_io.check_sizes(pairs, dets_left, dets_right)
    if not any(d.found for d in found):
        neighbours = (calibration_io.count_boards(
            paths, calibration.neighbour_boards(the_board.inner_corners), workers=cal.workers)
            if cal.try_neighbour_boards else {})
        raise calibration_io.no_board_error(where, the_board, len(pairs), neighbours, loose)
    result = calibration.calibrate(
        [name for name, _, _ in pairs], dets_left, dets_right, the_board,
        min_views=cal.min_views, drop_factor=cal.drop_factor, drop_min_px=cal.drop_min_px,
        joint_refinement=cal.joint_refinement, warn_rms_px=cal.warn_rms_px, where=where)
    # Everything is computed before the first write, so a fault leaves `out` as it was.
    files = calibration_io.render_outputs(result, pairs, dets_left, dets_right,
                                          drop_factor=cal.drop_factor,
                                          drop_min_px=cal.drop_min_px)
    toml_text = calibration_io.calibration_toml(result)
    yaml_text = calibration_io.calibration_yaml(result)
    table = calibration_report.summary_table(result, where)
    outputs.remove_stale_temps(out_dir)
    stale = out_dir / "calibration" / "views"
    for old in (stale.glob("*.*") if stale.is_dir() else ()):
        if f"calibration/views/{old.name}" not in files:
            old.unlink()
    for rel, data in files.items():
        outputs.write_bytes(out_dir / rel, data)
    outputs.write_text(yaml_path.with_suffix(".toml"), toml_text)
    write_config_used(out_dir, resolved)
    outputs.write_text(yaml_path, yaml_text)  # last: its presence means a complete run
    rig = result.rig
    return (table + f"\ncalibrated: {len(result.used_names)} of "
            f"{len(pairs)} pairs used, stereo RMS {rig.rms_px:.3f} px, baseline "
            f"{rig.baseline_mm:.4g} {the_board.length_unit} -> {yaml_path}")


# ---------------------------------------------------------------------------- synth


def run_synth(out: Path, *, seed: int, frames: int, variant: str, image_format: str = "png",
              force: bool = False, quiet: bool = False) -> str:
    """Render a synthetic session into `out` (see `armcap_cli.synth`)."""
    from armcap_cli import synth_writer

    return synth_writer.write_session(out, seed=seed, n_frames=frames, variant=variant,
                                      image_format=image_format, force=force,
                                      progress=lambda it, total, desc: progress(
                                          it, total=total, desc=desc, quiet=quiet))
