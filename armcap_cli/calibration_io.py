"""Calibration edges: finding and pairing view files, detecting corners over processes, and the
text of calibration.yaml and calibration.toml (anipose / Pose2Sim / Caliscope schema).

Takes paths and a `CalibrationResult`; gives detections and file texts. Writing is `pipeline`'s.
"""

from __future__ import annotations

import glob
import math
import multiprocessing
import os
import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from armcap_cli import __version__, geometry
from armcap_cli.calibration import (
    USED,
    Board,
    CalibrationResult,
    Detection,
    board_found,
    find_corners,
    orient_like,
)
from armcap_cli.errors import CalibrationError, ConfigError, SessionLayoutError
from armcap_cli.rig import dump_yaml, rig_to_dict
from armcap_cli.session import IMAGE_SUFFIXES, read_image

Progress = Callable[[Iterable[Any], int, str], Iterator[Any]]


# ---------------------------------------------------------------------------- loose files


def expand_images(spec: str, option: str) -> list[Path]:
    """The images named by a folder or a glob pattern, sorted by file name."""
    path = Path(spec)
    if path.is_dir():
        found = [p for p in path.iterdir()]
    else:
        found = [Path(p) for p in glob.glob(spec)]
    images = sorted((p for p in found if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                    key=lambda p: (p.name, str(p)))
    if not images:
        what = "folder" if path.is_dir() else "pattern"
        raise SessionLayoutError(f"{option} {spec!r}: the {what} matches no PNG or JPEG images")
    return images


def _strip_common(stems: list[str]) -> list[str]:
    # Drop the prefix and suffix all names share (left01, left02 -> 01, 02) but never digits,
    # so left09 / left10 keep their numbers whole.
    if len(stems) < 2:
        return stems
    prefix = os.path.commonprefix(stems)
    prefix = re.sub(r"\d+$", "", prefix)
    suffix = os.path.commonprefix([s[::-1] for s in stems])[::-1]
    suffix = re.sub(r"^\d+", "", suffix)
    out = [s[len(prefix):len(s) - len(suffix)] for s in stems]
    return out if all(out) and len(set(out)) == len(out) else stems


def pair_loose(left_spec: str, right_spec: str) -> list[tuple[str, Path, Path]]:
    """Pair loose calibration images: by equal file names, by equal names once the camera part
    is taken off (left01 / right01), else by sorted order, which needs equal counts.

    Raises `SessionLayoutError` when none of these pairs them.
    """
    left = expand_images(left_spec, "--left")
    right = expand_images(right_spec, "--right")
    for keys in ([p.stem for p in left], None):
        if keys is None:
            keys_l = _strip_common([p.stem for p in left])
            keys_r = _strip_common([p.stem for p in right])
        else:
            keys_l, keys_r = keys, [p.stem for p in right]
        if len(set(keys_l)) == len(keys_l) and sorted(keys_l) == sorted(keys_r):
            by_r = dict(zip(keys_r, right, strict=True))
            return sorted(((k, p, by_r[k]) for k, p in zip(keys_l, left, strict=True)),
                          key=lambda t: t[0])
    if len(left) == len(right):
        return [(lp.stem, lp, rp) for lp, rp in zip(left, right, strict=True)]
    raise SessionLayoutError(
        f"--left {left_spec!r} matches {len(left)} images but --right {right_spec!r} matches "
        f"{len(right)}, and their names do not pair up; give the same file names to both "
        "cameras, or the same number of images in the same sorted order")


# ---------------------------------------------------------------------------- detection


def _init_worker() -> None:
    # One process per core already; OpenCV's own threads would only compete with each other.
    cv2.setNumThreads(1)


def _detect_one(args: tuple[str, tuple[int, int], str, float]) -> Detection:
    path, inner_corners, detector, fraction = args
    return find_corners(read_image(Path(path), color=False), inner_corners, detector=detector,
                        subpix_window_fraction=fraction)


def _found_one(args: tuple[str, tuple[int, int]]) -> bool:
    path, inner_corners = args
    return board_found(read_image(Path(path), color=False), inner_corners)


def _parallel_map(func: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
                  progress: Progress | None, desc: str) -> list[Any]:
    """`func` over `tasks` in order; processes when workers > 1 (results are the same)."""
    n_workers = min(workers or os.cpu_count() or 1, len(tasks))
    if n_workers <= 1:
        it: Iterable[Any] = map(func, tasks)
        return list(progress(it, len(tasks), desc) if progress else it)
    # spawn, not fork: forking a process that holds OpenCV's thread pool can deadlock.
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_init_worker) as pool:
        it = pool.map(func, tasks)
        return list(progress(it, len(tasks), desc) if progress else it)


def detect_views(paths: Sequence[Path], inner_corners: tuple[int, int], *, detector: str,
                 subpix_window_fraction: float, workers: int,
                 progress: Progress | None = None) -> list[Detection]:
    """Detect the board in every image, in parallel; the order of `paths` is kept."""
    tasks = [(str(p), tuple(inner_corners), detector, subpix_window_fraction) for p in paths]
    return _parallel_map(_detect_one, tasks, workers, progress, "corners")


def count_boards(paths: Sequence[Path], boards: Sequence[tuple[int, int]], *, workers: int
                 ) -> dict[tuple[int, int], int]:
    """In how many of `paths` each board size is found (quick classic check)."""
    tasks = [(str(p), tuple(b)) for b in boards for p in paths]
    hits = _parallel_map(_found_one, tasks, workers, None, "boards")
    return {tuple(b): sum(hits[i * len(paths):(i + 1) * len(paths)])
            for i, b in enumerate(boards)}


# ---------------------------------------------------------------------------- calibration.yaml


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _list(a: np.ndarray) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def calibration_dict(result: CalibrationResult) -> dict[str, Any]:
    """The calibration.yaml mapping: `rig_to_dict`'s keys plus the report (see the README)."""
    rig, board = result.rig, result.board
    unit = board.length_unit
    data = rig_to_dict(rig)
    if unit == "squares":
        data["units"] = ("square_mm = 1 (board of unknown size): T_mm, baseline_mm and every "
                         "length here are in board squares, not mm; image coordinates in px")
    data = {"armcap_version": __version__, "opencv_version": cv2.__version__, **data}
    n_views = len(result.views)
    n_used = len(result.used_names)
    for cam, mono, found, dropped in (("left", result.left, result.found_left,
                                       result.dropped_left),
                                      ("right", result.right, result.found_right,
                                       result.dropped_right)):
        data[cam]["distortion_model"] = ("k1 k2 p1 p2 k3" if result.fit_k3
                                         else "k1 k2 p1 p2 (k3 fixed at 0)")
        data[cam]["rms_px"] = mono.rms_px
        data[cam]["views_found"] = found
        data[cam]["views_dropped"] = dropped
        data[cam]["views_used_stereo"] = n_used
    stereo = data["stereo"]
    stereo["rotation_deg"] = math.degrees(geometry.rotation_angle(rig.R_right_from_left))
    stereo["epipolar_error_px"] = result.epipolar_error_px
    stereo["method"] = result.stereo_method
    stereo["rms_fixed_intrinsics_px"] = result.stereo_rms_fixed_px
    stereo["pairs_used"] = n_used
    stereo["pairs_total"] = n_views
    rect = result.rectification
    data["rectification"] = {"R1": _list(rect.R1), "R2": _list(rect.R2), "P1": _list(rect.P1),
                             "P2": _list(rect.P2), "Q": _list(rect.Q)}
    data["board"] = {"inner_corners": list(board.inner_corners), "square_mm": board.square_mm,
                     "length_unit": unit}
    if unit == "squares":
        data["board"]["note"] = ("square_mm = 1: the board size is unknown, so lengths are in "
                                 "squares")
    s, o = result.scale, result.orientation
    data["checks"] = {
        "scale": {"pairs": s.n_pairs, "mean_square_mm": s.mean_square_mm,
                  "rms_error_mm": s.rms_error_mm, "bias_mm": s.bias_mm,
                  "max_abs_error_mm": s.max_abs_error_mm, "relative_bias": s.relative_bias},
        "orientation": {"boards_in_front": o.boards_in_front, "pairs_behind": list(o.pairs_behind),
                        "right_camera_centre_mm": list(o.right_centre_mm),
                        "right_is_right_of_left": o.right_is_right,
                        "board_depth_range_mm": list(o.depth_range_mm)},
    }
    data["views"] = [{"name": v.name, "status": v.status, "reason": v.reason,
                      "detector": {"left": v.detector_left or None,
                                   "right": v.detector_right or None},
                      "rms_px": {"left": _num(v.rms_left_px), "right": _num(v.rms_right_px)}}
                     for v in result.views]
    data["warnings"] = list(result.notes)
    return data


def calibration_yaml(result: CalibrationResult) -> str:
    header = ("# armcap calibration (armcap calibrate). Plain YAML; matrices as nested lists.\n"
              "# x_right = R x_left + T_mm; world = the left camera frame; lengths in "
              f"{result.board.length_unit}, image coordinates in px.\n")
    return header + dump_yaml(calibration_dict(result))


# ---------------------------------------------------------------------------- calibration.toml


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else
                                                 ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def calibration_toml(result: CalibrationResult) -> str:
    """The rig in the TOML schema of anipose/aniposelib, Pose2Sim and Caliscope.

    `[cam_0]` (left) and `[cam_1]` (right): name, size [w, h], matrix, distortions (k1 k2 p1 p2
    k3), rotation (Rodrigues vector, rad) and translation of the world-to-camera transform.
    """
    rig = result.rig
    unit = result.board.length_unit
    lines = ["# armcap calibration for anipose/aniposelib, Pose2Sim and Caliscope.",
             f"# translation in {unit} (Pose2Sim works in metres: multiply by 0.001); "
             "rotation as a Rodrigues vector in rad;",
             "# x_cam = R(rotation) x_world + translation, world = the left camera (cam_0).", ""]
    cams = (("left", rig.K_left, rig.dist_left, np.zeros(3), np.zeros(3)),
            ("right", rig.K_right, rig.dist_right,
             geometry.matrix_to_rodrigues(rig.R_right_from_left), rig.t_right_from_left_mm))
    for i, (name, K, dist, rvec, t) in enumerate(cams):
        lines += [f"[cam_{i}]",
                  f"name = {_toml_value(name)}",
                  f"size = {_toml_value([int(v) for v in rig.image_size_px])}",
                  f"matrix = {_toml_value(_list(K))}",
                  f"distortions = {_toml_value(_list(dist))}",
                  f"rotation = {_toml_value(_list(rvec))}",
                  f"translation = {_toml_value(_list(t))}",
                  "fisheye = false", ""]
    lines += ["[metadata]",
              "adjusted = false",
              f"error = {_toml_value(float(rig.rms_px))}",
              f"units = {_toml_value(unit)}",
              f"square_mm = {_toml_value(float(result.board.square_mm))}",
              f"board = {_toml_value(list(result.board.inner_corners))}",
              f"views_used = {len([v for v in result.views if v.status == USED])}",
              f"source = {_toml_value('armcap ' + __version__ + ', OpenCV ' + cv2.__version__)}",
              ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- run helpers


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6); raises `ConfigError` naming --board."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", text)
    if not m or min(int(m.group(1)), int(m.group(2))) < 2:
        raise ConfigError(f"--board {text!r}: expected COLSxROWS inner corners, each at least 2, "
                          "e.g. --board 9x6 (a board of 10x7 squares has 9x6 inner corners)")
    return int(m.group(1)), int(m.group(2))


def board_overrides(board: str | None, square_mm: float | None) -> list[str]:
    """--board / --square-mm as `--set` items (they override checkerboard.* last)."""
    items = []
    if board is not None:
        cols, rows = parse_board(board)
        items.append(f"checkerboard.inner_corners=[{cols}, {rows}]")
    if square_mm is not None:
        if not (math.isfinite(square_mm) and square_mm > 0):
            raise ConfigError(f"--square-mm must be a positive length in mm, got {square_mm:g}; "
                              "use 1 for a board of unknown size (lengths are then in squares)")
        items.append(f"checkerboard.square_mm={float(square_mm)!r}")
    return items


def check_square_given(origin: dict[str, str], loose: bool) -> None:
    """The square size must come from the user, not silently from configs/default.yaml."""
    if origin.get("checkerboard.square_mm", "configs/default.yaml") == "configs/default.yaml":
        where = ("give --square-mm" if loose else
                 "set checkerboard.square_mm in session.yaml (or give --square-mm)")
        raise ConfigError(f"checkerboard.square_mm is missing: {where}, the side of one "
                          "checkerboard square in mm; use 1 for a board of unknown size "
                          "(lengths are then in squares)")


def check_sizes(pairs: Sequence[tuple[str, Path, Path]], left: Sequence[Detection],
                right: Sequence[Detection]) -> tuple[int, int]:
    """All views one size, both cameras the same; returns (width, height)."""
    w, h = left[0].image_size_px
    first = pairs[0][1]
    for (_, lp, rp), dl, dr in zip(pairs, left, right, strict=True):
        if dl.image_size_px != (w, h):
            raise SessionLayoutError(f"{lp}: {dl.image_size_px[0]}x{dl.image_size_px[1]} px but "
                                     f"{first} is {w}x{h}; every calibration view needs the "
                                     "same image size")
        if dr.image_size_px != dl.image_size_px:
            raise SessionLayoutError(
                f"{rp}: {dr.image_size_px[0]}x{dr.image_size_px[1]} px but {lp} is "
                f"{dl.image_size_px[0]}x{dl.image_size_px[1]}; both cameras need images of "
                "one size")
    return w, h


def no_board_error(where: str, board: Board, n_pairs: int,
                   neighbours: dict[tuple[int, int], int], loose: bool) -> CalibrationError:
    """The message for a board found in no view, naming a neighbouring size if one was found."""
    key = "--board" if loose else "checkerboard.inner_corners"
    msg = f"{where}: no {board.label} board found in any of the {n_pairs} view pairs"
    best = max(neighbours.items(), key=lambda kv: kv[1], default=None)
    if best and best[1] > 0:
        (c, r), count = best
        msg += (f"; a {c}x{r} board was found in {count} of {2 * n_pairs} images — check {key} "
                f"(inner corners, not squares: a board of {c + 1}x{r + 1} squares has {c}x{r} "
                "inner corners)")
    else:
        msg += (f"; check {key} (inner corners, not squares) and that the whole board is in "
                "view, sharp and evenly lit")
    return CalibrationError(msg)


def render_outputs(result: CalibrationResult, pairs: Sequence[tuple[str, Path, Path]],
                   left: Sequence[Detection], right: Sequence[Detection], *,
                   drop_factor: float, drop_min_px: float) -> dict[str, bytes]:
    """Every picture of the report, encoded, keyed by path relative to the output folder."""
    from armcap_cli import calibration_report as report

    out: dict[str, bytes] = {}
    used = set(result.used_names)
    views = {v.name: v for v in result.views}
    first_used = {}
    for cam, dets, col in (("left", left, 1), ("right", right, 2)):
        corners = [d.corners_px for (name, *_), d in zip(pairs, dets, strict=True)
                   if name in used]
        bg_path = next(p[col] for p in pairs if p[0] in used)
        first_used[cam] = bg_path
        img = report.draw_coverage(cam, corners, result.board.inner_corners,
                                   result.rig.image_size_px, read_image(bg_path, color=False))
        out[f"calibration/coverage_{cam}.png"] = _png(img)
    out["calibration/per_view_error.png"] = _png(report.draw_per_view_error(
        result, drop_factor=drop_factor, drop_min_px=drop_min_px))
    for (name, lp, rp), dl, dr in zip(pairs, left, right, strict=True):
        v = views[name]
        if dl.found and dr.found:  # draw the right corners in the ordering stereo used
            dr = Detection(True, orient_like(dl.corners_px, dr.corners_px), dr.detector,
                           dr.image_size_px)
        img = report.draw_view(name, read_image(lp, color=False), read_image(rp, color=False),
                               dl, dr, result.board, v.status, v.reason, v.rms_left_px,
                               v.rms_right_px)
        out[f"calibration/views/{name}.jpg"] = _jpg(img)
    return out


def _jpg(image: np.ndarray) -> bytes:
    # Photographs with thin marks: JPEG keeps them legible at a tenth of the PNG size.
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:  # pragma: no cover
        raise RuntimeError("OpenCV could not encode a JPEG")
    return buf.tobytes()


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover
        raise RuntimeError("OpenCV could not encode a PNG")
    return buf.tobytes()
