"""The `armcap` command line: click commands that parse, call one pipeline function and report.

Heavy modules are imported inside the commands so that `armcap --help` answers at once. Only
`ArmcapError` becomes `Error: ...` with exit code 1; anything else is a bug and shows a traceback.
"""

from __future__ import annotations

import functools
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import click

from armcap_cli import __version__
from armcap_cli.errors import ArmcapError


@dataclass(frozen=True)
class Globals:
    """Options given before the subcommand."""

    config_file: Path | None
    overrides: tuple[str, ...]
    quiet: bool
    verbose: int


def _reports_errors(func):
    """Turn `ArmcapError` into click's `Error: ...` line and exit code 1."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except ArmcapError as exc:
            raise click.ClickException(str(exc)) from None
    return wrapper


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"Warning: {message}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="armcap")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="YAML settings merged over configs/default.yaml (session.yaml and --set win).")
@click.option("--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
              help="Override one setting, value read as YAML (repeatable), e.g. "
                   "--set track.alpha_step_deg=1.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars or summaries.")
@click.option("-v", "--verbose", count=True, help="More detail on stderr (repeatable).")
@click.pass_context
def main(ctx: click.Context, config_file: Path | None, overrides: tuple[str, ...], quiet: bool,
         verbose: int) -> None:
    """armcap: measure how a person's left arm moves, from two ordinary cameras.

    A batch processor for recorded stereo sessions (Moeslund & Granum's multiple-cue,
    analysis-by-synthesis arm tracker). Each command reads a session folder and the layered
    YAML settings and writes its artefacts under SESSION/armcap/ unless told otherwise.
    """
    warnings.showwarning = _show_warning
    ctx.obj = Globals(config_file, overrides, quiet, verbose)


@main.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.pass_obj
@_reports_errors
def info(g: Globals, session: Path) -> None:
    """Print what a session holds: frames, size, fps, calibration views, ground truth."""
    from armcap_cli import pipeline

    click.echo(pipeline.run_info(session, config_file=g.config_file, overrides=g.overrides))


@main.command()
@click.argument("session", required=False, type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(path_type=Path),
              help="Output folder, or a .yaml file path [default: SESSION/armcap/, or . for "
                   "--left/--right].")
@click.option("--left", metavar="DIR|GLOB", help="Left images without a session, e.g. "
              "'imgs/left*.jpg'.")
@click.option("--right", metavar="DIR|GLOB", help="Right images, paired with --left by name.")
@click.option("--board", metavar="COLSxROWS", help="Inner corners, e.g. 9x6 "
              "(overrides checkerboard.inner_corners).")
@click.option("--square-mm", type=float, help="Side of one square in mm; 1 if unknown "
              "(overrides checkerboard.square_mm).")
@click.pass_obj
@_reports_errors
def calibrate(g: Globals, session: Path | None, out: Path | None, left: str | None,
              right: str | None, board: str | None, square_mm: float | None) -> None:
    """Calibrate the stereo rig from checkerboard views -> calibration.yaml (+ .toml, pictures)."""
    from armcap_cli import pipeline

    summary = pipeline.run_calibrate(session, out=out, left=left, right=right, board=board,
                                     square_mm=square_mm, config_file=g.config_file,
                                     overrides=g.overrides, quiet=g.quiet)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output folder holding calibration.yaml [default: SESSION/armcap/].")
@click.option("--debug-frame", type=click.IntRange(min=0), metavar="N",
              help="Also write segment/debug_N.png: skin mask, blobs, silhouette of frame N.")
@click.pass_obj
@_reports_errors
def segment(g: Globals, session: Path, out: Path | None, debug_frame: int | None) -> None:
    """Find head and hand skin blobs and the arm silhouette in every frame -> segment/."""
    from armcap_cli import pipeline

    summary = pipeline.run_segment(session, out=out, config_file=g.config_file,
                                   overrides=g.overrides, quiet=g.quiet, debug_frame=debug_frame)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output folder holding calibration.yaml [default: SESSION/armcap/].")
@click.pass_obj
@_reports_errors
def triangulate(g: Globals, session: Path, out: Path | None) -> None:
    """Triangulate head and hand of every frame -> points3d.csv (mm, left camera frame)."""
    from armcap_cli import pipeline

    summary = pipeline.run_triangulate(session, out=out, config_file=g.config_file,
                                       overrides=g.overrides, quiet=g.quiet)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--seed", type=int, required=True, help="Random seed: same seed, same bytes.")
@click.option("--frames", type=click.IntRange(min=1), default=120, show_default=True,
              help="Number of frames to render.")
@click.option("--variant", type=click.Choice(["easy", "standard", "hard"]), default="standard",
              show_default=True, help="Sleeve looseness, noise, tilt, speed and occlusion.")
@click.option("--format", "image_format", type=click.Choice(["png", "jpg"]), default="png",
              show_default=True, help="Image files to write (jpg at quality 92).")
@click.option("--force", is_flag=True, help="Replace OUT if it exists.")
@click.pass_obj
@_reports_errors
def synth(g: Globals, out: Path, seed: int, frames: int, variant: str, image_format: str,
          force: bool) -> None:
    """Render a synthetic stereo session with ground truth (per the session contract)."""
    from armcap_cli import pipeline

    summary = pipeline.run_synth(out, seed=seed, frames=frames, variant=variant,
                                 image_format=image_format, force=force, quiet=g.quiet)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("sessions", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (default SESSION/armcap/; with several sessions, "
                   "OUT/<session name>/).")
@click.option("--force", is_flag=True, help="Redo every stage, even those up to date.")
@click.option("--evaluate", "do_evaluate", is_flag=True,
              help="Compare with SESSION/ground_truth.csv when it exists.")
@click.pass_obj
@_reports_errors
def track(g: Globals, sessions: tuple[Path, ...], out: Path | None, force: bool,
          do_evaluate: bool) -> None:
    """Track the left arm: runs missing or stale stages, writes trajectory.csv."""
    from armcap_cli import pipeline

    lines, failed = pipeline.run_track(
        sessions, out=out, force=force, evaluate=do_evaluate, config_file=g.config_file,
        overrides=g.overrides, quiet=g.quiet,
        report_error=lambda msg: click.echo(f"Error: {msg}", err=True))
    if not g.quiet:
        click.echo("\n".join(lines))
    if failed:
        raise click.ClickException(f"{failed} of {len(sessions)} sessions failed (see above)")


@main.command()
@click.argument("trajectory", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("ground_truth", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@click.option("--visibility", "visibility", type=click.Path(dir_okay=False, path_type=Path),
              help="The truth's visibility.csv (default: truth/visibility.csv beside "
                   "GROUND_TRUTH). A points3d.csv is scored where each part is visible in both "
                   "views; a trajectory also gets its ok rate where head and hand both are.")
@_reports_errors
def evaluate(trajectory: Path, ground_truth: Path, as_json: bool, visibility: Path | None
             ) -> None:
    """Joint errors (mm) and angle errors (deg) of a trajectory against ground truth.

    Given a points3d.csv instead of TRAJECTORY, head and hand of segment + triangulate: found
    rate where visible in both views, 3-D error (mm), false finds, and issue 4's acceptance.
    """
    from armcap_cli import pipeline

    click.echo(pipeline.run_evaluate(trajectory, ground_truth, as_json=as_json,
                                     visibility_csv=visibility))


def _int_list(ctx: click.Context, param: click.Parameter, value: str | None
              ) -> tuple[int, ...] | None:
    """Parse '10,40' into (10, 40); a bad item is a usage error (exit 2)."""
    if value is None:
        return None
    try:
        items = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        raise click.BadParameter(f"{value!r}: give whole numbers separated by commas, "
                                 "e.g. 10,40") from None
    if not items or min(items) < 0:
        raise click.BadParameter(f"{value!r}: give one or more numbers >= 0, e.g. 10,40")
    return items


_RESULTS = click.option("--results", type=click.Path(file_okay=False, path_type=Path),
                        help="Folder `armcap track` wrote to [default: SESSION/armcap/].")


@main.command("render-overlay")
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--camera", type=click.Choice(["left", "right", "both"]), default="left",
              show_default=True, help="View to draw; both = the two side by side.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Video file [default: RESULTS/overlay_CAMERA.mp4; .avi if only MJPG works].")
@_RESULTS
@click.pass_obj
@_reports_errors
def render_overlay(g: Globals, session: Path, camera: str, output: Path | None,
                   results: Path | None) -> None:
    """Video of the session with skeleton, elbow circle and silhouette drawn on every frame."""
    from armcap_cli import pipeline

    summary = pipeline.run_render_overlay(session, camera=camera, output=output,
                                          results=results, config_file=g.config_file,
                                          overrides=g.overrides, quiet=g.quiet)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--frames", callback=_int_list, metavar="N,M,...",
              help="Frames for the similarity-over-alpha figures [default: two frames with a "
                   "pose, at 1/3 and 2/3 of the session].")
@click.option("--widths", callback=_int_list, default="1,3,5", show_default=True,
              metavar="W,...", help="Arm widths (px) of the similarity curves.")
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for the PNG files [default: RESULTS/plots/].")
@_RESULTS
@click.pass_obj
@_reports_errors
def plot(g: Globals, session: Path, frames: tuple[int, ...] | None, widths: tuple[int, ...],
         output: Path | None, results: Path | None) -> None:
    """PNG figures: joint angles, 3-D joint error, similarity over alpha (needs matplotlib)."""
    from armcap_cli import pipeline

    summary = pipeline.run_plot(session, frames=frames, widths_px=widths, output=output,
                                results=results, config_file=g.config_file,
                                overrides=g.overrides)
    if not g.quiet:
        click.echo(summary)


@main.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["bvh", "trc", "csv-angles"]),
              required=True, help="BVH skeleton, TRC markers, or a joint-angle CSV.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="File to write [default: RESULTS/export/arm.bvh, arm.trc or angles.csv].")
@_RESULTS
@click.pass_obj
@_reports_errors
def export(g: Globals, session: Path, fmt: str, output: Path | None,
           results: Path | None) -> None:
    """Export the tracked motion for animation and biomechanics tools (Y up, mm)."""
    from armcap_cli import pipeline

    summary = pipeline.run_export(session, fmt=fmt, output=output, results=results,
                                  config_file=g.config_file, overrides=g.overrides)
    if not g.quiet:
        click.echo(summary)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
