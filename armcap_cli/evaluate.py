"""armcap evaluate: a trajectory against ground truth, in millimetres and degrees.

Joint errors are 3-D distances over the frames whose status is `ok`; the naive baseline puts the
elbow at alpha = 0 on the same shoulder and hand, so the figures show what the silhouette adds.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from armcap_cli import body, tracking
from armcap_cli.errors import StageError
from armcap_cli.trajectory import ANGLES, JOINTS, Trajectory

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


def evaluate(estimate: Trajectory, truth: Trajectory) -> dict[str, Any]:
    """Per-joint 3-D error (mm), ok rate, median angle errors (deg), and the alpha = 0 baseline."""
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
             + ", ".join(f"{k} {v}" for k, v in sorted(report["statuses"].items())),
             "3-D error over ok frames (mm):   median    p90    max"]
    for joint, s in report["joints_mm"].items():
        lines.append(f"  {joint:<28}  {_fmt(s['median'])} {_fmt(s['p90'])} {_fmt(s['max'])}")
    s = report["naive_alpha0_elbow_mm"]
    lines.append(f"  {'elbow, naive alpha = 0':<28}  {_fmt(s['median'])} {_fmt(s['p90'])} "
                 f"{_fmt(s['max'])}")
    lines.append("median angle error (deg): " + ", ".join(
        f"{k} {_fmt(v).strip()}" for k, v in report["angles_median_deg"].items()))
    return "\n".join(lines)
