"""armcap evaluate: a trajectory against ground truth, in millimetres and degrees.

Joint errors are 3-D distances over the frames whose status is `ok`; the naive baseline puts the
elbow at alpha = 0 on the same shoulder and hand, so the figures show what the silhouette adds.
Given points3d.csv instead, head and hand of the segment + triangulate stage are measured where
the synthetic truth says the part is visible (found rate, 3-D error, false finds, issue 4's lines).
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armcap_cli import body, tracking
from armcap_cli.errors import StageError
from armcap_cli.trajectory import ANGLES, JOINTS, Trajectory, read_csv_table
from armcap_cli.triangulation import POINTS3D_COLUMNS, Points3D

UNDEFINED_WITHIN_RAD = math.radians(10.0)


def _stats(errors: np.ndarray) -> dict[str, float | None]:
    e = errors[np.isfinite(errors)]
    if e.size == 0:
        return {"median": None, "p90": None, "max": None, "n": 0}
    return {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)),
            "max": float(e.max()), "n": int(e.size)}


def _defined_phi(gt_angles: np.ndarray) -> np.ndarray:
    """(F, 4) where each angle of the truth is defined (the contract's undefined-phi rule)."""
    theta_s, theta_e = gt_angles[:, 0], gt_angles[:, 2]
    tol = UNDEFINED_WITHIN_RAD
    ok = np.ones(gt_angles.shape, bool)
    ok[:, 1] = (theta_s >= tol) & (theta_s <= np.pi - tol)
    ok[:, 3] = (theta_s <= np.pi - tol) & (theta_e >= tol)
    return ok


def evaluate(estimate: Trajectory, truth: Trajectory, measurable: np.ndarray | None = None
             ) -> dict[str, Any]:
    """Per-joint 3-D error (mm), ok rate, median angle errors (deg), and the alpha = 0 baseline.

    `measurable` (F,) bool per row of `estimate` marks the frames where head and hand are visible
    in both views (`visible_in_both`): the report then also has `measurable` (their count) and
    `ok_rate_measurable`, the ok rate over them. A hand hidden behind the body cannot be
    measured, and is marked, not invented; this rate says how often the tracker delivers where
    it could.
    """
    gt_index = {int(f): i for i, f in enumerate(truth.frame)}
    missing = [int(f) for f in estimate.frame if int(f) not in gt_index]
    if missing:
        raise StageError(f"ground truth has no row for frame(s) {missing[:5]}; is it the same "
                         "session?")
    g = np.array([gt_index[int(f)] for f in estimate.frame], dtype=int)
    status = np.array(estimate.status)
    ok = status == tracking.OK
    n = len(status)
    report: dict[str, Any] = {
        "frames": n,
        "ok": int(ok.sum()),
        "ok_rate": float(ok.mean()) if n else 0.0,
        "statuses": dict(Counter(estimate.status)),
        "joints_mm": {},
        "angles_median_deg": {},
    }
    if measurable is not None:
        measurable = np.asarray(measurable, dtype=bool)
        m = int(measurable.sum())
        report["measurable"] = m
        report["ok_rate_measurable"] = float((ok & measurable).sum() / m) if m else None
    for joint in JOINTS:
        err = np.linalg.norm(estimate.joint(joint)[ok] - truth.joint(joint)[g[ok]], axis=1)
        report["joints_mm"][joint] = _stats(err)
    defined = _defined_phi(truth.angles_rad[g[ok]])
    for i, name in enumerate(ANGLES):
        diff = estimate.angles_rad[ok, i] - truth.angles_rad[g[ok], i]
        if name.startswith("phi"):
            diff = body.wrap_angle(diff)
        diff = np.abs(np.degrees(diff))[defined[:, i]]
        report["angles_median_deg"][name] = float(np.median(diff)) if diff.size else None
    # The naive baseline on the same shoulder and hand, with the arm lengths the tracker used.
    S, E, H = estimate.shoulder_mm[ok], estimate.elbow_mm[ok], estimate.hand_mm[ok]
    if ok.any():
        upper = float(np.median(np.linalg.norm(E - S, axis=1)))
        fore = float(np.median(np.linalg.norm(H - E, axis=1)))
        naive = np.array([tracking.naive_elbow(s, h, upper_arm_mm=upper, forearm_mm=fore)
                          for s, h in zip(S, H, strict=True)])
        report["naive_alpha0_elbow_mm"] = _stats(np.linalg.norm(naive - truth.elbow_mm[g[ok]],
                                                                axis=1))
    else:
        report["naive_alpha0_elbow_mm"] = _stats(np.array([]))
    return report


def _fmt(v: float | None) -> str:
    return "   -  " if v is None else f"{v:6.1f}"


def format_report(report: dict[str, Any]) -> str:
    """The evaluation as a small table."""
    lines = [f"frames {report['frames']}, ok {report['ok']} ({100 * report['ok_rate']:.1f} %); "
             + ", ".join(f"{k} {v}" for k, v in sorted(report["statuses"].items()))]
    if report.get("measurable") is not None:
        rate = report["ok_rate_measurable"]
        lines.append(f"ok where head and hand are visible in both views: {report['measurable']} "
                     "frames, " + ("-" if rate is None else f"{100 * rate:.1f} % ok"))
    lines.append("3-D error over ok frames (mm):   median    p90    max")
    for joint, s in report["joints_mm"].items():
        lines.append(f"  {joint:<28}  {_fmt(s['median'])} {_fmt(s['p90'])} {_fmt(s['max'])}")
    s = report["naive_alpha0_elbow_mm"]
    lines.append(f"  {'elbow, naive alpha = 0':<28}  {_fmt(s['median'])} {_fmt(s['p90'])} "
                 f"{_fmt(s['max'])}")
    lines.append("median angle error (deg): " + ", ".join(
        f"{k} {_fmt(v).strip()}" for k, v in report["angles_median_deg"].items()))
    return "\n".join(lines)


# ---------------------------------------------------------------------------- points3d.csv: the
# segment + triangulate stage against the synthetic truth

PARTS = ("head", "hand")
VISIBLE_ABOVE = 0.5       # share of a part's pixels in one view above which it counts as visible
ACCEPT_FOUND_RATE = 0.98  # issue 4: found in >= 98 % of the frames where visible in both views,
ACCEPT_MEDIAN_MM = 15.0   # 3-D error median <= 15 mm
ACCEPT_P90_MM = 30.0      # and 90th percentile <= 30 mm, for head and hand alike
VISIBILITY_COLUMNS = ("frame", "head_visible_left", "head_visible_right", "hand_visible_left",
                      "hand_visible_right")


@dataclass(frozen=True)
class Visibility:
    """truth/visibility.csv: the share of each part visible in each view, 0..1."""

    frames: np.ndarray  # (F,) int64
    head: np.ndarray    # (F, 2) float64, axis 1 is (left, right)
    hand: np.ndarray    # (F, 2) float64

    def __post_init__(self) -> None:
        for name in ("frames", "head", "hand"):
            a = np.array(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def _rows_for(frames: np.ndarray, source_frames: np.ndarray, source: str) -> np.ndarray:
    """Row of `source_frames` holding each of `frames`; StageError naming `source` otherwise."""
    index = {int(f): i for i, f in enumerate(source_frames)}
    missing = [int(f) for f in frames if int(f) not in index]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise StageError(f"{source}: no row for frame(s) {', '.join(map(str, missing[:5]))}{more}"
                         "; is it the same session?")
    return np.array([index[int(f)] for f in frames], dtype=int)


def visible_in_both(visibility: Visibility, frames: np.ndarray, *, source: str = "visibility",
                    above: float = VISIBLE_ABOVE) -> tuple[np.ndarray, np.ndarray]:
    """(head, hand), each (F,) bool for `frames`: more than `above` of the part in both views.

    Raises
    ------
    StageError
        A frame has no row in `visibility` (the message names `source`).
    """
    rows = _rows_for(frames, visibility.frames, source)
    return ((visibility.head[rows] > above).all(axis=1),
            (visibility.hand[rows] > above).all(axis=1))


def _passes(found_rate: float | None, error_mm: dict[str, float | None]) -> bool:
    median, p90 = error_mm["median"], error_mm["p90"]
    return (found_rate is not None and found_rate >= ACCEPT_FOUND_RATE and median is not None
            and median <= ACCEPT_MEDIAN_MM and p90 is not None and p90 <= ACCEPT_P90_MM)


def evaluate_points(points: Points3D, truth: Trajectory, visible_head: np.ndarray | None = None,
                    visible_hand: np.ndarray | None = None, *, truth_source: str = "ground truth"
                    ) -> dict[str, Any]:
    """Head and hand of points3d.csv against ground truth: found rate, 3-D error, false finds.

    A part is found in a frame when its 3-D point is finite. The found rate is over the frames
    where the part is visible; the error (median, 90th percentile, max, n) over the visible frames
    with a point; a false find is a point given in a frame where the part is not visible.

    Parameters
    ----------
    points : Points3D
        Read with `max_reproj_px=math.inf`, so that every triangulated point counts.
    truth : Trajectory
        Ground truth; its head and hand (mm, left-camera frame) are the reference.
    visible_head, visible_hand : np.ndarray or None
        (F,) bool per row of `points` (see `visible_in_both`); None counts every frame as visible.
    truth_source : str
        Names the ground truth in error messages (its path).

    Returns
    -------
    dict
        `frames`, `acceptance` (issue 4's limits) and `parts`: per part `visible`, `found`,
        `found_rate` (0..1, None without visible frames), `error_mm` (median, p90, max, n),
        `false_finds` and `passed` (all of issue 4's limits met).

    Raises
    ------
    StageError
        A frame of `points` has no row in the ground truth.
    """
    rows = _rows_for(points.frames, truth.frame, truth_source)
    n = len(points.frames)
    report: dict[str, Any] = {
        "frames": n,
        "acceptance": {"found_rate_min": ACCEPT_FOUND_RATE, "median_mm_max": ACCEPT_MEDIAN_MM,
                       "p90_mm_max": ACCEPT_P90_MM},
        "parts": {},
    }
    for part, visible in zip(PARTS, (visible_head, visible_hand), strict=True):
        visible = np.ones(n, bool) if visible is None else np.asarray(visible, dtype=bool)
        if visible.shape != (n,):
            raise ValueError(f"visible_{part} has shape {visible.shape}, expected ({n},)")
        point_mm = getattr(points, f"{part}_mm")
        found = np.isfinite(point_mm).all(axis=1)
        hit = visible & found
        n_visible, n_found = int(visible.sum()), int(hit.sum())
        rate = n_found / n_visible if n_visible else None
        error = _stats(np.linalg.norm(point_mm[hit] - truth.joint(part)[rows[hit]], axis=1))
        report["parts"][part] = {"visible": n_visible, "found": n_found, "found_rate": rate,
                                 "error_mm": error, "false_finds": int((found & ~visible).sum()),
                                 "passed": _passes(rate, error)}
    return report


def _why_failed(s: dict[str, Any]) -> str:
    rate, e = s["found_rate"], s["error_mm"]
    why = []
    if rate is None or rate < ACCEPT_FOUND_RATE:
        why.append("no visible frames" if rate is None else f"found {100 * rate:.1f} %")
    if e["median"] is None:
        why.append("no error measured")
    else:
        if e["median"] > ACCEPT_MEDIAN_MM:
            why.append(f"median {e['median']:.1f} mm")
        if e["p90"] > ACCEPT_P90_MM:
            why.append(f"p90 {e['p90']:.1f} mm")
    return ", ".join(why)


def format_points_report(report: dict[str, Any]) -> str:
    """The points3d evaluation as a small table, ending with issue 4's pass/fail line."""
    source = report.get("visibility_csv")
    lines = [f"frames {report['frames']}; " + (
        f"visible = more than half of the part in both views per {source}" if source else
        "no visibility file: every frame counts as visible"),
        "found where visible; 3-D error over those frames (mm); false finds where not visible:",
        "  part   visible  found    rate   median    p90    max     n  false finds"]
    verdicts = []
    for part, s in report["parts"].items():
        e = s["error_mm"]
        rate = "   -   " if s["found_rate"] is None else f"{100 * s['found_rate']:5.1f} %"
        lines.append(f"  {part:<6} {s['visible']:>7} {s['found']:>6}  {rate}  {_fmt(e['median'])} "
                     f"{_fmt(e['p90'])} {_fmt(e['max'])} {e['n']:>5} {s['false_finds']:>12}")
        verdicts.append(f"{part} pass" if s["passed"] else f"{part} FAIL ({_why_failed(s)})")
    a = report["acceptance"]
    lines.append(f"issue 4 acceptance (found >= {100 * a['found_rate_min']:.0f} %, median <= "
                 f"{a['median_mm_max']:.0f} mm, p90 <= {a['p90_mm_max']:.0f} mm): "
                 + ", ".join(verdicts))
    return "\n".join(lines)


# ---------------------------------------------------------------------------- files


def is_points3d_csv(path: Path | str) -> bool:
    """Whether the file starts with points3d.csv's header (False if it cannot be read)."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError):
        return False
    return header is not None and tuple(header) == POINTS3D_COLUMNS


def read_visibility(path: Path | str) -> Visibility:
    """Read the synthetic truth's visibility.csv (other columns, such as hand_px_*, are ignored).

    Raises
    ------
    StageError
        Missing file, missing column, or a field that is not a number.
    """
    path = Path(path)
    header, rows = read_csv_table(path, VISIBILITY_COLUMNS,
                                  not_found_hint="; name the session's truth/visibility.csv "
                                  "with --visibility")
    rows = [row for row in rows if row]
    values = np.empty((len(rows), len(VISIBILITY_COLUMNS)))
    for k, row in enumerate(rows):
        for j, name in enumerate(VISIBILITY_COLUMNS):
            i = header.index(name)
            text = row[i].strip() if i < len(row) else ""
            try:
                values[k, j] = float(text)
            except ValueError:
                raise StageError(f"{path}: row {k + 2}, column {name}: {text!r} is not a "
                                 "number") from None
    frames = values[:, 0]
    if not np.all(frames == np.round(frames)):
        raise StageError(f"{path}: frame numbers must be whole numbers")
    return Visibility(frames.astype(np.int64), values[:, 1:3], values[:, 3:5])
