"""Plot stage: PNG figures of a tracked session (matplotlib, the optional `plots` extra).

Joint angles over time, 3-D joint error against ground truth, and the similarity over alpha of
chosen frames for several arm widths (the paper's figure 5). `similarity_curves` is pure numpy
(it re-scores the frame's elbow circle the way the tracker does); the figure functions return
matplotlib figures and `save_figure` writes one atomically.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from armcap_cli import body, outputs, tracking
from armcap_cli.config import AngleLimits, Subject, TrackSettings
from armcap_cli.errors import ArmcapError
from armcap_cli.rig import StereoRig
from armcap_cli.trajectory import ANGLES, Trajectory

JOINTS = ("head", "shoulder", "elbow", "hand")
REASON_COLOURS = {  # matplotlib colours, matching the overlay's
    tracking.KINEMATIC: "tab:red", tracking.COLLISION: "tab:pink", tracking.SPEED: "tab:orange",
    tracking.ACCEL: "tab:cyan", tracking.NOT_TESTED: "0.7"}


def pyplot():
    """matplotlib.pyplot on the Agg backend, or an ArmcapError saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise ArmcapError("plots need matplotlib, which is not installed; install the plots "
                          "extra: pip install 'armcap[plots]'") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: Path, *, dpi: int = 110) -> Path:
    """Write a figure as PNG (atomically) and close it."""
    plt = pyplot()
    try:
        with outputs.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------- core


def similarity_curves(shoulder_mm: np.ndarray, hand_mm: np.ndarray, alpha_rad: np.ndarray,
                      silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                      settings: TrackSettings, widths_px: tuple[int, ...],
                      grey: dict[str, np.ndarray] | None = None) -> dict[int, np.ndarray]:
    """The tracker's objective over the whole circle for each arm width: {width: (A,)}.

    Scored the way `tracking.track_frame` scores (`tracking.pose_scores`: the same silhouette
    values, cameras, samples and, with the frame's `grey` images, stereo cue), but at every
    alpha, legal or not; the width of `settings` reproduces the stored curve.
    Returns {} when the frame has no circle.
    """
    circle = tracking.elbow_circle(shoulder_mm, hand_mm, upper_arm_mm=subject.upper_arm_mm,
                                   forearm_mm=subject.forearm_mm)
    if circle is None:
        return {}
    elbows = tracking.circle_points(circle, alpha_rad)
    values = tracking.match_values_by_camera(silhouettes, np.asarray(hand_mm, float), rig,
                                             settings)
    return {w: tracking.pose_scores(shoulder_mm, elbows, hand_mm, values, rig,
                                    replace(settings, arm_width_px=w), grey,
                                    sag_mm=subject.sleeve_sag_mm)
            for w in widths_px}


def alpha_of(elbow_mm: np.ndarray, shoulder_mm: np.ndarray, hand_mm: np.ndarray, *,
             upper_arm_mm: float, forearm_mm: float) -> float:
    """The alpha (rad) of an elbow (e.g. the true one) on a frame's circle; NaN without one."""
    circle = tracking.elbow_circle(shoulder_mm, hand_mm, upper_arm_mm=upper_arm_mm,
                                   forearm_mm=forearm_mm)
    if circle is None or not np.all(np.isfinite(elbow_mm)):
        return float("nan")
    d = np.asarray(elbow_mm, float) - circle.centre_mm
    return float(np.arctan2(d @ circle.e2, d @ circle.e1))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index runs of True in a 1-D mask (not wrapping)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


# ---------------------------------------------------------------------------- figures


def _pose_gaps(ax, time_s: np.ndarray, ok: np.ndarray, label: bool) -> None:
    dt = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 1.0
    for k, (a, b) in enumerate(_runs(~ok)):
        ax.axvspan(time_s[a] - dt / 2, time_s[b - 1] + dt / 2, color="0.85", lw=0,
                   label="no estimate" if label and k == 0 else None)


def angles_figure(trajectory: Trajectory, truth: Trajectory | None, *, fps: float,
                  limits: AngleLimits):
    """The four joint angles (deg) over time, ground truth dashed, Table 1 limits dotted."""
    plt = pyplot()
    time_s = _times(trajectory, fps)
    ok = np.array([s in tracking.POSE_STATUSES for s in trajectory.status])
    lims = (limits.theta_s_rad, limits.phi_s_rad, limits.theta_e_rad, limits.phi_e_rad)
    a = trajectory.angles_rad
    tol = limits.undefined_within_rad
    # Where a phi is undefined (session_format.md) its value means little and no limit applies:
    # drawn thin and pale there, so a swing past a dotted limit reads as what it is.
    undefined = np.zeros(a.shape, bool)
    undefined[:, 1] = (a[:, 0] < tol) | (a[:, 0] > np.pi - tol)
    undefined[:, 3] = (a[:, 0] > np.pi - tol) | (a[:, 2] < tol)
    fig, axes = plt.subplots(4, 1, figsize=(9, 8.5), sharex=True, layout="constrained")
    for k, (ax, name) in enumerate(zip(axes, ANGLES, strict=True)):
        _pose_gaps(ax, time_s, ok, label=k == 0)
        deg = np.degrees(a[:, k])
        ax.plot(time_s, deg, color="tab:blue", lw=0.8, alpha=0.5,
                label="estimate, phi undefined" if k == 3 and undefined[:, k].any() else None)
        ax.plot(time_s, np.where(undefined[:, k], np.nan, deg), color="tab:blue", lw=1.6,
                label="estimate")
        if truth is not None:
            t_truth = truth.frame / fps
            ax.plot(t_truth, np.degrees(truth.angles_rad[:, k]), color="k", lw=1.0, ls="--",
                    label="ground truth")
        for v in np.degrees(lims[k]):
            ax.axhline(v, color="tab:red", lw=0.8, ls=":")
        ax.set_ylabel(f"{name} (deg)")
        ax.grid(alpha=0.3)
    axes[0].plot([], [], color="tab:red", lw=0.8, ls=":", label="Table 1 limits")
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    if undefined[:, 3].any():
        axes[3].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Joint angles (session_format.md convention)")
    return fig


def errors_figure(trajectory: Trajectory, truth: Trajectory, *, fps: float):
    """3-D distance (mm) of each estimated joint from the true one, over time."""
    plt = pyplot()
    rows = {int(f): i for i, f in enumerate(truth.frame)}
    idx = np.array([rows.get(int(f), -1) for f in trajectory.frame])
    time_s = _times(trajectory, fps)
    ok = np.array([s in tracking.POSE_STATUSES for s in trajectory.status])
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    _pose_gaps(ax, time_s, ok, label=True)
    for name in JOINTS:
        est = trajectory.joint(name)
        true = np.where(idx[:, None] >= 0, truth.joint(name)[np.maximum(idx, 0)], np.nan)
        err = np.linalg.norm(est - true, axis=1)
        med = np.nanmedian(err) if np.isfinite(err).any() else np.nan
        # head and shoulder differ by a constant offset: their errors coincide, head dashed.
        ax.plot(time_s, err, lw=1.4, ls="--" if name == "head" else "-", zorder=3 if name ==
                "head" else 2, label=f"{name} (median {med:.1f} mm)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("3-D error (mm)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Distance of each estimated joint from ground truth")
    return fig


def similarity_figure(alpha_rad: np.ndarray, curves: dict[int, np.ndarray], reason: np.ndarray,
                      *, frame: int, status: str, chosen_alpha_rad: float,
                      true_alpha_rad: float = float("nan"), photo_weight: float = 0.0):
    """Similarity over alpha for each arm width, legal arc shaded, rejected alphas by reason.

    Like the paper's figure 5, the curves are bold only where the constraints keep the alpha.
    The axis runs over one turn centred on the estimate (else on the legal arc), so that the
    arc is never cut in two at +-180 degrees.
    """
    plt = pyplot()
    legal = np.asarray(reason) == tracking.LEGAL
    centre = _centre_deg(alpha_rad, legal, chosen_alpha_rad)
    shown = np.degrees(body.wrap_angle(alpha_rad - np.radians(centre))) + centre
    order = np.argsort(shown)
    a_deg, legal, reason = shown[order], legal[order], np.asarray(reason)[order]

    def place(alpha: float) -> float:
        return float(np.degrees(body.wrap_angle(alpha - np.radians(centre))) + centre)

    # With the stereo cue the objective leaves [0, 1]: the axis follows it, the marks below it.
    values = np.concatenate([np.asarray(c, float).ravel() for c in curves.values()] or [[0.0]])
    values = values[np.isfinite(values)]
    low = min(-0.06, float(values.min(initial=0.0)) - 0.06)
    high = max(1.02, float(values.max(initial=0.0)) + 0.02)
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for k, (a, b) in enumerate(_runs(legal)):
        ax.axvspan(a_deg[a], a_deg[b - 1], color="tab:green", alpha=0.15, lw=0,
                   label="legal arc" if k == 0 else None)
    for code, colour in REASON_COLOURS.items():
        hit = reason == code
        if hit.any():
            ax.plot(a_deg[hit], np.full(hit.sum(), low + 0.03), "|", color=colour, ms=8,
                    label=f"rejected: {tracking.REASONS[code]}")
    styles = (("tab:blue", "-"), ("tab:purple", "--"), ("tab:brown", ":"), ("tab:olive", "-."))
    for (width, curve), (colour, ls) in zip(sorted(curves.items()), styles * 4, strict=False):
        curve = np.asarray(curve)[order]
        ax.plot(a_deg, curve, color=colour, lw=0.8, ls=ls, alpha=0.45)
        ax.plot(a_deg, np.where(legal, curve, np.nan), color=colour, lw=2.0, ls=ls,
                label=f"width {width} px")
    if np.isfinite(chosen_alpha_rad):
        ax.axvline(place(chosen_alpha_rad), color="k", lw=1.2, label="estimate")
    if np.isfinite(true_alpha_rad):
        ax.axvline(place(true_alpha_rad), color="k", lw=1.2, ls="--", label="ground truth")
    ax.set_xlim(centre - 180, centre + 180)
    ax.set_ylim(low, high)
    ticks = np.arange(centre - 180, centre + 181, 45)
    ax.set_xticks(ticks, [f"{np.degrees(body.wrap_angle(np.radians(t))):.0f}" for t in ticks])
    ax.set_xlabel("alpha (deg; 0 = highest elbow)")
    ax.set_ylabel("similarity (eq. 13)" if photo_weight == 0 else
                  f"similarity (eq. 13 + {photo_weight:g} x stereo correlation)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    ax.set_title(f"Frame {frame} ({status}): similarity over the elbow circle")
    return fig


def _centre_deg(alpha_rad: np.ndarray, legal: np.ndarray, chosen_alpha_rad: float) -> float:
    """The axis centre (deg, a multiple of 15): the estimate, else the legal alphas' mean."""
    if np.isfinite(chosen_alpha_rad):
        centre = np.degrees(chosen_alpha_rad)
    elif legal.any():
        a = alpha_rad[legal]
        centre = np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean()))
    else:
        centre = 0.0
    return float(15.0 * np.round(centre / 15.0))


def _times(trajectory: Trajectory, fps: float) -> np.ndarray:
    t = trajectory.time_s
    return np.where(np.isfinite(t), t, trajectory.frame / fps)


def default_frames(trajectory: Trajectory, n: int = 2) -> list[int]:
    """Frames with a pose spread over the session (at 1/3 and 2/3 for n = 2)."""
    ok = np.flatnonzero([s in tracking.POSE_STATUSES for s in trajectory.status])
    if ok.size == 0:
        return []
    picks = ok[np.round(np.linspace(0, ok.size - 1, n + 2)[1:-1]).astype(int)]
    return sorted({int(trajectory.frame[i]) for i in picks})

