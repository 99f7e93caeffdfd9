"""Pipeline: the one place that chains stages over frames, owns progress bars and output folders.

Each `run_*` function takes paths and options from the CLI, loads settings, calls the pure core
stage by stage, writes artefacts through `outputs` (never half-written) and returns a summary line.
"""

from __future__ import annotations

import sys
import warnings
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

    def mm(v):
        return v if isinstance(v, str) else f"{v:g} mm"
    lines.append(f"subject:      upper arm {sub.upper_arm_mm:g} mm, forearm {sub.forearm_mm:g} mm,"
                 f" hand skin offset {mm(sub.hand_skin_offset_mm)}, sleeve sag "
                 f"{mm(sub.sleeve_sag_mm)}")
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
        joint_refinement=cal.joint_refinement, fit_k3=cal.fit_k3, warn_rms_px=cal.warn_rms_px,
        where=where)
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


# ---------------------------------------------------------------------------- segment, triangulate


def _stage_inputs(session_path: Path, out: Path | None, config_file: Path | None,
                  overrides: Iterable[str], rig):
    """Session, settings, frames, output folder and rig of the segment/triangulate stages."""
    from armcap_cli.errors import CalibrationError
    from armcap_cli.rig import read_rig

    session = open_session(session_path)
    resolved = resolve_config(session, config_file=config_file, overrides=overrides)
    source = frame_source(session)
    out_dir = Path(out) if out is not None else session.default_out
    if rig is None:
        rig = read_rig(out_dir / "calibration.yaml")
    if tuple(rig.image_size_px) != tuple(source.image_size_px):
        w, h = source.image_size_px
        raise CalibrationError(f"{out_dir / 'calibration.yaml'}: calibrated for "
                               f"{rig.image_size_px[0]}x{rig.image_size_px[1]} px but the "
                               f"frames are {w}x{h}; calibrate with views of this camera setup")
    return session, resolved, source, out_dir, rig


def _commonest(counts: dict[str, int], ok: str) -> str:
    bad = {k: v for k, v in counts.items() if k != ok and v}
    if not bad:
        return "none"
    word = max(bad, key=bad.get)
    return f"{word} ({bad[word]})"


def run_segment(session_path: Path, *, out: Path | None = None, config_file: Path | None = None,
                overrides: Iterable[str] = (), quiet: bool = False, rig=None,
                debug_frame: int | None = None) -> str:
    """Segment every frame: `<out>/segment/blobs.csv` and `<out>/segment/silhouettes.bin`.

    Head and hand are identified in both views and triangulated inside this stage (the head's
    3-D point places the body model for the silhouette's ROI and head/torso area). `rig`
    replaces `<out>/calibration.yaml` (tests). With `debug_frame`, also writes
    `<out>/segment/debug_<frame>.png`. Frames are streamed (the leading ones without head or
    hand are held, at most `lead_in.LEAD_MAX_FRAMES`, and segmented again backward); outputs
    appear atomically.
    """
    from armcap_cli import lead_in
    from armcap_cli import segmentation as seg_mod
    from armcap_cli.errors import SessionLayoutError
    from armcap_cli.session import read_background
    from armcap_cli.silhouettes import SilhouetteWriter

    session, resolved, source, out_dir, rig = _stage_inputs(session_path, out, config_file,
                                                            overrides, rig)
    s = resolved.settings
    if debug_frame is not None and not 0 <= debug_frame < len(source):
        raise SessionLayoutError(f"--debug-frame {debug_frame}: the session has {len(source)} "
                                 f"frames (0..{len(source) - 1})")
    backgrounds = seg_mod.prepare_backgrounds(
        tuple(read_background(session, source.image_size_px)), s.segment)
    seg_dir = out_dir / "segment"
    outputs.remove_stale_temps(seg_dir)
    counts: dict[str, int] = {}
    state = seg_mod.SegmentState()
    debug_path = None

    def segment(clock, frames, state):
        return seg_mod.segment_frame(clock, frames, backgrounds, rig, state, settings=s.segment,
                                     subject=s.subject, limits=s.track.limits)

    def read(index):
        pair = source.read(index)
        return pair.left_bgr, pair.right_bgr

    with outputs.atomic_path(seg_dir / "blobs.csv") as tmp_csv, \
            open(tmp_csv, "w", encoding="utf-8", newline="") as csv_file, \
            SilhouetteWriter(seg_dir / "silhouettes.bin", source.image_size_px) as sil:
        csv_file.write(",".join(seg_mod.BLOBS_COLUMNS) + "\n")

        def write(index, result, frames=None):
            nonlocal debug_path
            for cam, view, mask in zip(seg_mod.CAMERAS, result.views, result.silhouettes,
                                       strict=True):
                csv_file.write(seg_mod.blobs_csv_line(index, cam, view))
                sil.add(index, cam, mask)
            word = seg_mod.frame_word(result.views)
            counts[word] = counts.get(word, 0) + 1
            if index == debug_frame:
                debug_path = outputs.write_image(
                    seg_dir / f"debug_{index:06d}.png",
                    seg_mod.debug_picture(frames or read(index), result, settings=s.segment))

        # The leading frames' outcomes, held until a frame finds head and hand in both views;
        # then they are segmented again backward from it (`lead_in`). None once written.
        held: list | None = []
        for pair in progress(source, total=len(source), desc="segment", quiet=quiet):
            frames = (pair.left_bgr, pair.right_bgr)
            result, state = segment(pair.index, frames, state)
            if held is not None:
                if not lead_in.found_both(result) and pair.index < lead_in.LEAD_MAX_FRAMES:
                    held.append(result if pair.index == debug_frame else lead_in.light(result))
                    continue
                if held and lead_in.found_both(result):
                    again = lead_in.segment_backward(pair.index, len(source), read, segment,
                                                     whole=debug_frame)
                    held = [lead_in.found_more(h, a) for h, a in zip(held, again, strict=True)]
                for index, h in enumerate(held):
                    write(index, h)
                held = None
            write(pair.index, result, frames)
        for index, h in enumerate(held or ()):
            write(index, h)
    write_config_used(out_dir, resolved)
    n = len(source)
    if n and counts.get("no_head", 0) == n:
        sk = s.segment.skin
        warnings.warn(f"{session.root}: no frame has a head in both views. Is the face hidden, or "
                      f"is its colour outside segment.skin's box (r {sk.r_min}..{sk.r_max}, g "
                      f"{sk.g_min}..{sk.g_max})? `armcap segment {session.root} --debug-frame 0` "
                      "shows the skin mask and the blobs; a coarser segment.downsample joins a "
                      "face that is skin in a speckle.", stacklevel=2)
    line = (f"segmented: {counts.get('ok', 0)} of {n} frames with head and hand in both views, "
            f"commonest failure {_commonest(counts, 'ok')} -> {seg_dir}/")
    return line + (f"\ndebug picture: {debug_path}" if debug_path else "")


def run_triangulate(session_path: Path, *, out: Path | None = None,
                    config_file: Path | None = None, overrides: Iterable[str] = (),
                    quiet: bool = False, rig=None) -> str:
    """Triangulate head and hand of every frame: `<out>/points3d.csv` (mm, left camera frame).

    Reads `<out>/segment/blobs.csv`, running `run_segment` first when it is missing.
    """
    import numpy as np

    from armcap_cli import point_filter
    from armcap_cli import segmentation as seg_mod
    from armcap_cli import triangulation as tri_mod

    session, resolved, source, out_dir, rig = _stage_inputs(session_path, out, config_file,
                                                            overrides, rig)
    t = resolved.settings.triangulate
    blobs_csv = out_dir / "segment" / "blobs.csv"
    prefix = ""
    if not blobs_csv.exists():
        prefix = run_segment(session_path, out=out_dir, config_file=config_file,
                             overrides=overrides, quiet=quiet, rig=rig) + "\n"
    counts: dict[str, int] = {}
    errors: list[float] = []
    with open(blobs_csv, encoding="utf-8") as lines, \
            outputs.atomic_path(out_dir / "points3d.csv") as tmp, \
            open(tmp, "w", encoding="utf-8", newline="") as csv_file:
        csv_file.write(tri_mod.points3d_rows_text([], header=True))
        rows = seg_mod.parse_blobs_rows(lines, str(blobs_csv))

        def measured():
            for frame, left, right in progress(rows, total=len(source), desc="triangulate",
                                               quiet=quiet):
                tri = tri_mod.triangulate(np.array([left.head_px, left.hand_px]),
                                          np.array([right.head_px, right.hand_px]), rig,
                                          refine=t.refine)
                yield frame, tri.points_mm, tri.reproj_px

        def trusted(row):
            # Points over the reprojection limit must not pull their neighbours.
            _frame, pts, err = row
            return np.where((err <= t.max_reproj_px)[:, None], pts, np.nan)

        def filtered(row, new):
            frame, pts, err = row
            return frame, np.where(np.isfinite(new), new, pts), err

        for frame, (head, hand), (e_head, e_hand) in point_filter.filter_rows(
                measured(), t.smooth_frames, frame_of=lambda r: r[0], points_of=trusted,
                with_points=filtered):
            status = tri_mod.frame_status(bool(np.isfinite(e_head)), bool(np.isfinite(e_hand)),
                                          e_head, e_hand, max_reproj_px=t.max_reproj_px)
            counts[status] = counts.get(status, 0) + 1
            errors.extend(e for e in (e_head, e_hand) if np.isfinite(e))
            csv_file.write(tri_mod.points3d_rows_text(
                [(frame, head, e_head, hand, e_hand, status)], header=False))
    write_config_used(out_dir, resolved)
    n = sum(counts.values())
    med = f"{np.median(errors):.2f} px" if errors else "n/a"
    return prefix + (f"triangulated: {counts.get('ok', 0)} of {n} frames ok, commonest failure "
                     f"{_commonest(counts, 'ok')}, median reprojection error {med} -> "
                     f"{out_dir / 'points3d.csv'}")


# ---------------------------------------------------------------------------- synth


def run_synth(out: Path, *, seed: int, frames: int, variant: str, image_format: str = "png",
              force: bool = False, quiet: bool = False) -> str:
    """Render a synthetic session into `out` (see `armcap_cli.synth`)."""
    from armcap_cli import synth_writer

    return synth_writer.write_session(out, seed=seed, n_frames=frames, variant=variant,
                                      image_format=image_format, force=force,
                                      progress=lambda it, total, desc: progress(
                                          it, total=total, desc=desc, quiet=quiet))


# ---------------------------------------------------------------------------- track


def _track_stage(out_dir: Path, resolved: config_mod.ResolvedConfig, session: Session, *,
                 quiet: bool) -> str:
    """The tracker over every frame of points3d.csv: trajectory.csv, similarity/, track_log.csv.
    The frames themselves are read (streamed) only for the stereo cue (`track.photo_weight`)."""
    import csv
    import json
    from collections import Counter
    from dataclasses import replace

    import numpy as np

    from armcap_cli import clothes_fit, tracking, triangulation
    from armcap_cli.rig import read_rig
    from armcap_cli.silhouettes import SilhouetteReader
    from armcap_cli.similarity_store import SimilarityWriter
    from armcap_cli.trajectory import result_row, trajectory_writer

    s = resolved.settings
    rig = read_rig(out_dir / "calibration.yaml")
    points = triangulation.read_points3d(out_dir / "points3d.csv",
                                         max_reproj_px=s.triangulate.max_reproj_px)
    silhouettes = SilhouetteReader(out_dir / "segment" / "silhouettes.bin")
    cams = ("left", "right") if s.track.cameras == "both" else (s.track.cameras,)
    alphas = tracking.alpha_grid(s.track.alpha_step_rad)
    curves = SimilarityWriter(out_dir / "similarity", len(points), alphas)
    counts: Counter[str] = Counter()
    frames_source = frame_source(session) if tracking.uses_photo(s.track) else None

    def observations(every: int = 1):
        read = None if frames_source is None else frames_source.forward_reader()
        for i in range(0, len(points), every):
            frame = int(points.frames[i])
            grey = None if read is None else read(frame).grey()
            yield (frame, frame / s.fps, points.head_mm[i], points.hand_mm[i],
                   {c: silhouettes.mask(frame, c) for c in cams}, grey)

    subject, estimates = s.subject, []
    for setting in clothes_fit.GRID_MM:   # the sag first, then the skin offset with it
        if getattr(subject, setting) != "auto":
            continue
        trial = replace(subject, **{k: 0.0 for k in clothes_fit.GRID_MM    # not yet found
                                    if getattr(subject, k) == "auto"})
        sample = [clothes_fit.frame_scores(setting, frame, t, head, hand, masks, rig, trial,
                                           s.track, grey=grey)
                  for frame, t, head, hand, masks, grey in progress(
                      observations(clothes_fit.SAMPLE_EVERY),
                      total=-(-len(points) // clothes_fit.SAMPLE_EVERY),
                      desc=clothes_fit.label(setting), quiet=quiet)]
        estimates.append(clothes_fit.choose(setting, np.array(sample)))
        subject = replace(subject, **{setting: estimates[-1].value_mm})

    def causal():
        history = tracking.History()
        for frame, t, head, hand, masks, grey in progress(observations(), total=len(points),
                                                          desc="track", quiet=quiet):
            result, curve, history = tracking.track_frame(frame, t, head, hand, masks, rig,
                                                          subject, s.track, history, grey=grey)
            yield result, curve

    def sequence():
        # Two passes: candidates and their similarities per frame (small: two arrays of the
        # alpha grid each), then the best path over the whole session.
        from armcap_cli import smoothing

        frames = [tracking.frame_candidate_layers(frame, t, head, hand, masks, rig, subject,
                                                  s.track, grey=grey)
                  for frame, t, head, hand, masks, grey in progress(
                      observations(), total=len(points), desc="track", quiet=quiet)]
        choices, reasons = smoothing.smooth(frames, s.track)
        for layers, ch, r in zip(frames, choices, reasons, strict=True):
            c = layers[ch.layer]
            yield (tracking.result_for(c, ch.index, ch.offset, status=ch.status, note=ch.note),
                   tracking.Curve(c.score, r, c.circle))

    try:
        with trajectory_writer(out_dir / "trajectory.csv") as rows, \
                outputs.atomic_path(out_dir / "track_log.csv") as log_tmp, \
                open(log_tmp, "w", newline="", encoding="utf-8") as log_file:
            log = csv.writer(log_file, lineterminator="\n")
            log.writerow(["frame", "status", "note", *(f"n_{r}" for r in tracking.REASONS)])
            for i, (result, curve) in enumerate(sequence() if s.track.peak == "sequence"
                                                else causal()):
                rows.writerow(result_row(result))
                curves.write(i, curve)
                counts[result.status] += 1
                tally = [int((curve.reason == k).sum()) for k in range(len(tracking.REASONS))]
                log.writerow([result.frame, result.status, result.note, *tally])
        curves.commit()
    except BaseException:
        curves.abort()
        raise
    for setting, (name, _) in clothes_fit.ARTEFACT.items():
        est = next((e for e in estimates if e.setting == setting), None)
        if est is not None:
            outputs.write_text(out_dir / name, json.dumps(clothes_fit.as_json(est), indent=1))
        else:
            (out_dir / name).unlink(missing_ok=True)   # an earlier auto run's
    estimated = "".join(
        f", {clothes_fit.label(e.setting)} {e.value_mm:g} mm " +
        ("(estimated)" if e.frames else "(no sampled frame posed at every value)")
        for e in sorted(estimates, key=lambda e: e.setting))
    n = len(points)
    rms = "n/a" if rig.rms_px != rig.rms_px else f"{rig.rms_px:.3f} px"
    return (f"tracked: {counts[tracking.OK]} of {n} frames ok, commonest failure "
            f"{_commonest(dict(counts), tracking.OK)}, calibration RMS {rms}{estimated} -> "
            f"{out_dir / 'trajectory.csv'}")


def _clothes_settings() -> tuple[str, ...]:
    """The subject settings only the tracker reads (what the clothes do to the images), as
    config paths."""
    from armcap_cli.clothes_fit import GRID_MM

    return tuple(f"subject.{name}" for name in GRID_MM)


def _track_key_settings(resolved: config_mod.ResolvedConfig) -> dict:
    """The settings the track stage depends on. The clothes' settings are hashed as read (8 and
    8.0 alike) and left out at 0, the paper's arm: outputs tracked before they existed stay
    fresh."""
    clothes = _clothes_settings()
    out = resolved.section("fps", "subject", "triangulate", "track", without=clothes)
    for key in clothes:
        name = key.removeprefix("subject.")
        value = getattr(resolved.settings.subject, name)
        if value != 0:
            out["subject"][name] = value
    return out


def _tracked_subject(out_dir: Path, subject: config_mod.Subject) -> config_mod.Subject:
    """The subject as the tracker used it: an `auto` clothes setting read back from the
    estimate it wrote (`clothes_fit.ARTEFACT`)."""
    import json
    from dataclasses import replace

    from armcap_cli.clothes_fit import ARTEFACT
    from armcap_cli.errors import StageError

    for setting, (name, word) in ARTEFACT.items():
        if getattr(subject, setting) != "auto":
            continue
        path = out_dir / name
        try:
            value = float(json.loads(path.read_text(encoding="utf-8"))[f"{word}_mm"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise StageError(f"{path}: cannot read the estimated subject.{setting} "
                             f"({type(e).__name__}: {e}); run `armcap track` with it auto "
                             "first") from e
        subject = replace(subject, **{setting: value})
    return subject


def _stage(out_dir: Path, name: str, key: str, artefacts: list[Path], force: bool, run) -> str:
    from armcap_cli import manifest

    if not force and manifest.is_fresh(out_dir, name, key, artefacts):
        return ""
    manifest.forget(out_dir, name)
    line = run()
    manifest.record(out_dir, name, key)
    return line


def track_session(session_path: Path, *, out: Path | None = None, force: bool = False,
                  evaluate: bool = False, config_file: Path | None = None,
                  overrides: Iterable[str] = (), quiet: bool = False) -> str:
    """Run calibrate, segment, triangulate where stale or missing, then track one session."""
    from armcap_cli import manifest
    from armcap_cli.tracking import uses_photo

    session = open_session(session_path)
    resolved = resolve_config(session, config_file=config_file, overrides=overrides)
    out_dir = Path(out) if out is not None else session.default_out
    out_dir.mkdir(parents=True, exist_ok=True)
    root = session.root
    calibration_yaml = out_dir / "calibration.yaml"
    kw = dict(out=out_dir, config_file=config_file, overrides=overrides, quiet=quiet)
    lines = []
    if session.calibration_dir.is_dir() or not calibration_yaml.exists():
        key = manifest.stage_key([session.calibration_dir], resolved.section(
            "checkerboard", "calibration"), root=root)
        lines.append(_stage(out_dir, "calibrate", key, [calibration_yaml], force,
                            lambda: run_calibrate(session.root, **kw).splitlines()[-1]))
    seg = out_dir / "segment"
    key = manifest.stage_key([session.frames_dir, root / "background", calibration_yaml],
                             resolved.section("segment", "subject", "track.limits",
                                              without=_clothes_settings()),
                             root=root)
    lines.append(_stage(out_dir, "segment", key, [seg / "blobs.csv", seg / "silhouettes.bin"],
                        force, lambda: run_segment(session.root, **kw)))
    key = manifest.stage_key([seg / "blobs.csv", calibration_yaml],
                             resolved.section("triangulate"), root=root)
    lines.append(_stage(out_dir, "triangulate", key, [out_dir / "points3d.csv"], force,
                        lambda: run_triangulate(session.root, **kw)))
    key = manifest.stage_key([out_dir / "points3d.csv", seg / "silhouettes.bin",
                              calibration_yaml] +
                             ([session.frames_dir] if uses_photo(resolved.settings.track) else []),
                             _track_key_settings(resolved), root=root)
    from armcap_cli.clothes_fit import ARTEFACT
    estimated = [out_dir / name for setting, (name, _) in ARTEFACT.items()
                 if getattr(resolved.settings.subject, setting) == "auto"]
    track_line = _stage(out_dir, "track", key, [out_dir / "trajectory.csv", *estimated], force,
                        lambda: _track_stage(out_dir, resolved, session, quiet=quiet))
    write_config_used(out_dir, resolved)
    lines.append(track_line or f"tracked: up to date -> {out_dir / 'trajectory.csv'}")
    if evaluate:
        if session.ground_truth_csv.exists():
            lines.append(run_evaluate(out_dir / "trajectory.csv", session.ground_truth_csv,
                                      json_out=out_dir / "evaluation.json"))
        else:
            lines.append(f"evaluate: {session.ground_truth_csv} not found; nothing to compare")
    return "\n".join(line for line in lines if line)


def run_track(sessions: Iterable[Path], *, out: Path | None = None, force: bool = False,
              evaluate: bool = False, config_file: Path | None = None,
              overrides: Iterable[str] = (), quiet: bool = False,
              report_error=None) -> tuple[list[str], int]:
    """Track several sessions one after another; a failing one does not stop the rest.

    With `out` and more than one session, each writes to `out/<session name>/`. Returns the
    summary lines and the number of sessions that failed (each reported via `report_error`).
    """
    from armcap_cli.errors import ArmcapError

    sessions = list(sessions)
    lines, failed = [], 0
    for path in sessions:
        target = None if out is None else (Path(out) if len(sessions) == 1 else
                                           Path(out) / Path(path).resolve().name)
        try:
            text = track_session(path, out=target, force=force, evaluate=evaluate,
                                 config_file=config_file, overrides=overrides, quiet=quiet)
            lines.append(f"{path}:\n  " + text.replace("\n", "\n  ") if len(sessions) > 1
                         else text)
        except ArmcapError as exc:
            failed += 1
            if report_error is None or len(sessions) == 1:
                raise
            report_error(f"{path}: {exc}")
    return lines, failed


# ---------------------------------------------------------------------------- evaluate


def _default_visibility(ground_truth_csv: Path, visibility_csv: Path | None) -> Path | None:
    """`visibility_csv`, else the synthetic truth's `truth/visibility.csv` beside
    ground_truth.csv if there is one, else None."""
    default = Path(ground_truth_csv).parent / "truth" / "visibility.csv"
    if visibility_csv is None and default.exists():
        return default
    return visibility_csv


def _evaluate_points3d(points3d_csv: Path, ground_truth_csv: Path, visibility_csv: Path | None
                       ) -> dict:
    """points3d.csv against ground truth; visible per `visibility_csv`, by default the
    synthetic truth's `truth/visibility.csv` beside ground_truth.csv, else every frame."""
    import math

    from armcap_cli import evaluate as evaluate_mod
    from armcap_cli import triangulation
    from armcap_cli.trajectory import read_csv_trajectory

    points = triangulation.read_points3d(points3d_csv, max_reproj_px=math.inf)
    truth = read_csv_trajectory(ground_truth_csv, ground_truth=True)
    visibility_csv = _default_visibility(ground_truth_csv, visibility_csv)
    visible = (None, None)
    if visibility_csv is not None:
        visible = evaluate_mod.visible_in_both(evaluate_mod.read_visibility(visibility_csv),
                                               points.frames, source=str(visibility_csv))
    report = evaluate_mod.evaluate_points(points, truth, *visible,
                                          truth_source=str(ground_truth_csv))
    return {**report, "visibility_csv": None if visibility_csv is None else str(visibility_csv)}


def run_evaluate(trajectory_csv: Path, ground_truth_csv: Path, *, as_json: bool = False,
                 json_out: Path | None = None, visibility_csv: Path | None = None) -> str:
    """Compare a trajectory, or a points3d.csv (head and hand where visible), with ground truth;
    text table, or JSON with `as_json`."""
    import json

    import numpy as np

    from armcap_cli import evaluate as evaluate_mod
    from armcap_cli.trajectory import read_csv_trajectory

    points_mode = evaluate_mod.is_points3d_csv(trajectory_csv)
    if points_mode:
        report = _evaluate_points3d(trajectory_csv, ground_truth_csv, visibility_csv)
    else:
        estimate = read_csv_trajectory(trajectory_csv)
        visibility_csv = _default_visibility(ground_truth_csv, visibility_csv)
        measurable = None
        if visibility_csv is not None:
            head, hand = evaluate_mod.visible_in_both(
                evaluate_mod.read_visibility(visibility_csv), np.asarray(estimate.frame),
                source=str(visibility_csv))
            measurable = head & hand
        report = evaluate_mod.evaluate(estimate,
                                       read_csv_trajectory(ground_truth_csv, ground_truth=True),
                                       measurable)
        report["visibility_csv"] = None if visibility_csv is None else str(visibility_csv)
    text = json.dumps(report, indent=1)
    if json_out is not None:
        outputs.write_text(json_out, text + "\n")
    if as_json:
        return text
    return (evaluate_mod.format_points_report if points_mode else
            evaluate_mod.format_report)(report)


# ---------------------------------------------------------------------------- results: overlay,
# plots, export (they read what `armcap track` wrote)


def _tracked_inputs(session_path: Path, results: Path | None, config_file: Path | None,
                    overrides: Iterable[str], *, need_rig: bool = True):
    """Session, settings, results folder, rig, trajectory and ground truth (or None)."""
    from armcap_cli.errors import StageError
    from armcap_cli.rig import read_rig
    from armcap_cli.trajectory import read_csv_trajectory

    session = open_session(session_path)
    out_dir = Path(results) if results is not None else session.default_out
    trajectory_csv = out_dir / "trajectory.csv"
    if not trajectory_csv.exists():
        raise StageError(f"{trajectory_csv}: not found; run `armcap track {session.root}` "
                         "first" + (f" (with -o {out_dir})" if results is not None else ""))
    resolved = resolve_config(session, config_file=config_file, overrides=overrides)
    rig = read_rig(out_dir / "calibration.yaml") if need_rig else None
    truth = (read_csv_trajectory(session.ground_truth_csv, ground_truth=True)
             if session.ground_truth_csv.exists() else None)
    return session, resolved, out_dir, rig, read_csv_trajectory(trajectory_csv), truth


def run_render_overlay(session_path: Path, *, camera: str = "left", output: Path | None = None,
                       results: Path | None = None, config_file: Path | None = None,
                       overrides: Iterable[str] = (), quiet: bool = False) -> str:
    """Write the overlay video of a tracked session (default `<out>/overlay_<camera>.mp4`).

    Frames are streamed from the session one pair at a time into the video writer.
    """
    import numpy as np

    from armcap_cli import overlay
    from armcap_cli.silhouettes import SilhouetteReader
    from armcap_cli.similarity_store import read_similarity

    session, resolved, out_dir, rig, traj, truth = _tracked_inputs(
        session_path, results, config_file, overrides)
    s, source = resolved.settings, frame_source(session)
    alpha_deg, _, reasons = read_similarity(out_dir / "similarity")
    silhouettes = SilhouetteReader(out_dir / "segment" / "silhouettes.bin")
    names = ["left", "right"] if camera == "both" else [camera]
    cameras = [rig.camera(c) for c in names]
    rows = {int(f): i for i, f in enumerate(traj.frame)}
    truth_rows = {} if truth is None else {int(f): i for i, f in enumerate(truth.frame)}
    sil_frames = set(silhouettes.frames)
    w, h = source.image_size_px
    path = Path(output) if output is not None else out_dir / f"overlay_{camera}.mp4"
    with overlay.VideoSink(path, fps=s.fps, size_px=(w * len(names), h)) as sink:
        for pair in progress(source, total=len(source), desc="overlay", quiet=quiet):
            row = rows.get(pair.index)
            data = overlay.frame_data(
                traj, row, frame=pair.index, fps=s.fps, truth=truth,
                truth_row=truth_rows.get(pair.index), alpha_rad=np.radians(alpha_deg),
                reason=None if row is None or row >= len(reasons) else reasons[row],
                upper_arm_mm=s.subject.upper_arm_mm, forearm_mm=s.subject.forearm_mm)
            images = {"left": pair.left_bgr, "right": pair.right_bgr}
            masks = [silhouettes.mask(pair.index, c) if pair.index in sil_frames
                     else None for c in names]
            sink.write(overlay.compose([images[c] for c in names], cameras, names, data, masks))
    poses = sum(st in ("ok", "reacquired") for st in traj.status)
    note = "" if sink.path.suffix == path.suffix else f" (not {path.suffix}: no codec for it)"
    return (f"overlay: {sink.frames} frames ({poses} with a pose), {sink.codec} "
            f"({sink.fourcc}), {w * len(names)}x{h} px -> {sink.path}{note}")


def run_plot(session_path: Path, *, frames: Iterable[int] | None = None,
             widths_px: Iterable[int] = (1, 3, 5), output: Path | None = None,
             results: Path | None = None, config_file: Path | None = None,
             overrides: Iterable[str] = ()) -> str:
    """PNG figures of a tracked session in `<out>/plots/` (or `output`): angles.png,
    errors.png (with ground truth) and similarity_<frame>.png for each of `frames`."""
    import numpy as np

    from armcap_cli import plots
    from armcap_cli.errors import StageError
    from armcap_cli.silhouettes import SilhouetteReader
    from armcap_cli.similarity_store import read_similarity

    plots.pyplot()  # before any work: say at once how to get matplotlib
    session, resolved, out_dir, rig, traj, truth = _tracked_inputs(
        session_path, results, config_file, overrides)
    s = resolved.settings
    folder = Path(output) if output is not None else out_dir / "plots"
    rows = {int(f): i for i, f in enumerate(traj.frame)}
    frames = plots.default_frames(traj) if frames is None else list(frames)
    for f in frames:
        if f not in rows:
            raise StageError(f"--frames {f}: trajectory.csv has frames {traj.frame.min()}.."
                             f"{traj.frame.max()}; choose frames from that range")
        if traj.status[rows[f]] in ("no_head", "no_hand"):
            ok = [int(fr) for fr, st in zip(traj.frame, traj.status, strict=True)
                  if st in plots.tracking.POSE_STATUSES]
            near = min(ok, key=lambda k: abs(k - f)) if ok else None
            raise StageError(f"--frames {f}: status {traj.status[rows[f]]}, so no elbow circle "
                             "to plot" + (f"; the nearest frame with a pose is {near}"
                                          if near is not None else ""))
    written = [plots.save_figure(plots.angles_figure(traj, truth, fps=s.fps,
                                                     limits=s.track.limits),
                                 folder / "angles.png")]
    if truth is not None:
        written.append(plots.save_figure(plots.errors_figure(traj, truth, fps=s.fps),
                                         folder / "errors.png"))
    alpha_deg, _, reasons = read_similarity(out_dir / "similarity")
    alpha_rad = np.radians(alpha_deg)
    silhouettes = SilhouetteReader(out_dir / "segment" / "silhouettes.bin")
    frames_source = frame_source(session) if plots.tracking.uses_photo(s.track) else None
    sub, widths = _tracked_subject(out_dir, s.subject), tuple(widths_px)
    lengths = dict(upper_arm_mm=sub.upper_arm_mm, forearm_mm=sub.forearm_mm)
    truth_rows = {} if truth is None else {int(f): i for i, f in enumerate(truth.frame)}
    for f in frames:
        i = rows[f]
        S, H = traj.shoulder_mm[i], traj.hand_mm[i]
        masks = {c: silhouettes.mask(f, c) for c in ("left", "right")}
        grey = frames_source.read(f).grey() if frames_source is not None else None
        curves = plots.similarity_curves(S, H, alpha_rad, masks, rig, sub, s.track, widths,
                                         grey)
        t = truth_rows.get(f)
        true_alpha = (float("nan") if t is None else
                      plots.alpha_of(truth.elbow_mm[t], S, H, **lengths))
        fig = plots.similarity_figure(alpha_rad, curves, np.asarray(reasons[i]), frame=f,
                                      status=traj.status[i], chosen_alpha_rad=traj.alpha_rad[i],
                                      true_alpha_rad=true_alpha,
                                      photo_weight=s.track.photo_weight
                                      if frames_source is not None else 0.0)
        written.append(plots.save_figure(fig, folder / f"similarity_{f:04d}.png"))
    skipped = "" if truth is not None else " (no ground_truth.csv: no errors.png)"
    return f"plots: {len(written)} figures{skipped} -> {folder}/ (" + \
        ", ".join(p.name for p in written) + ")"


EXPORT_SUFFIXES = {"bvh": ".bvh", "trc": ".trc", "csv-angles": ".csv"}


def run_export(session_path: Path, *, fmt: str, output: Path | None = None,
               results: Path | None = None, config_file: Path | None = None,
               overrides: Iterable[str] = ()) -> str:
    """Export the trajectory as BVH, TRC or a joint-angle CSV (default `<out>/export/arm.*`).

    BVH and TRC need a pose in every frame: frames without one hold the last pose and are
    listed in `<file>.held.csv` beside the file.
    """
    from armcap_cli import export

    session, resolved, out_dir, _, traj, _ = _tracked_inputs(
        session_path, results, config_file, overrides, need_rig=False)
    fps = resolved.settings.fps
    path = Path(output) if output is not None else \
        out_dir / "export" / f"{'angles' if fmt == 'csv-angles' else 'arm'}{EXPORT_SUFFIXES[fmt]}"
    if fmt == "csv-angles":
        outputs.write_text(path, export.angles_csv_text(traj))
        return f"exported: {len(traj.frame)} frames of joint angles (degrees) -> {path}"
    filled = export.hold_last_pose(traj)
    text = (export.bvh_text(traj, filled, fps=fps) if fmt == "bvh" else
            export.trc_text(traj, filled, fps=fps, file_name=path.name))
    held_csv = path.with_name(path.stem + ".held.csv")
    outputs.write_text(held_csv, export.held_frames_csv(traj, filled))
    outputs.write_text(path, text)
    units = ("lengths in mm, rotations in degrees (ZYX)" if fmt == "bvh" else "markers in mm")
    return (f"exported: {len(traj.frame)} frames, {int(filled.held.sum())} held from the last "
            f"pose (listed in {held_csv.name}), {units}, Y up -> {path}")
