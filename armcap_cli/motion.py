"""Arm motion for synthetic sessions: smooth, legal, collision-free paths of the four angles.

Keyframe poses are drawn inside Table 1 (with a margin) by kind (anywhere, hand in front of the
torso, arm raised above the shoulder, hand before the face); consecutive keyframes are joined by
minimum-jerk paths whose durations keep every segment's angular speed and acceleration below a
fraction of the limits. Speeds are measured on the segment directions, so poles cost nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from armcap_cli import body

# joints(angles (..., 4)) -> (shoulder, elbow, hand) (..., 3), head point at the origin.
JointsFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
CollidesFn = Callable[[np.ndarray], np.ndarray]

KEY_MARGIN_RAD = np.radians(6.0)


@dataclass(frozen=True)
class MotionStyle:
    speed_fraction: float            # of the speed and acceleration limits, at the peak
    hold_frames: tuple[int, int]     # pause at each keyframe, frames (min, max)
    required: tuple[str, ...]        # keyframe kinds that must occur, in random order
    extra_kinds: tuple[str, ...]     # kinds drawn for the remaining keyframes


@dataclass(frozen=True)
class BodyLayout:
    """Where the body is, relative to the head point at the origin (camera axes, mm)."""

    torso_centre_mm: np.ndarray      # (3,)
    torso_radii_mm: tuple[float, float]
    torso_height_mm: float


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10s^3 - 15s^4 + 6s^5 on [0, 1]: zero speed and acceleration at ends."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def angular_rates(directions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (K-1, S) and acceleration (K-2, S) of unit directions (K, S, 3) sampled at dt.

    The angular velocity vector is axis x angle / dt between consecutive samples; the
    acceleration is the change of that vector.
    """
    a, b = directions[:-1], directions[1:]
    angle = body.angle_between(a, b)
    axis = np.cross(a, b)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        omega = np.where(norm > 1e-15, axis / norm, 0.0) * (angle / dt)[..., None]
    speed = angle / dt
    accel = np.linalg.norm(np.diff(omega, axis=0), axis=-1) / dt
    return speed, accel


def _limits_box(limits) -> np.ndarray:
    box = np.array([limits.theta_s_rad, limits.phi_s_rad, limits.theta_e_rad, limits.phi_e_rad])
    box[:, 0] += KEY_MARGIN_RAD
    box[:, 1] -= KEY_MARGIN_RAD
    # Keep keyframes off the poles, where phi is undefined and motion would be degenerate.
    box[0] = np.clip(box[0], np.radians(20), np.radians(165))
    box[2, 0] = max(box[2, 0], np.radians(15))
    box[2, 1] = min(box[2, 1], np.radians(130))
    return box


def _kind_mask(kind: str, S: np.ndarray, E: np.ndarray, H: np.ndarray, layout: BodyLayout
               ) -> np.ndarray:
    c = layout.torso_centre_mm
    rx, rz = layout.torso_radii_mm
    front_z = c[2] - rz
    half_h = layout.torso_height_mm / 2
    behind = (H[:, 2] > c[2] - 0.3 * rz) & (np.abs(H[:, 0] - c[0]) < rx + 60)
    visible = ~behind & (H[:, 1] < c[1] + half_h + 250)
    if kind == "free":
        return visible
    if kind == "front":
        return (visible & (H[:, 0] > c[0] - 0.6 * rx) & (H[:, 0] < c[0] + 0.8 * rx)
                & (H[:, 2] < front_z - 50) & (H[:, 1] > c[1] - half_h + 40)
                & (H[:, 1] < c[1] + half_h - 60))
    if kind == "raised":
        return visible & (H[:, 1] < S[:, 1] - 220) & (E[:, 1] < S[:, 1] + 60)
    if kind == "face":
        return visible & (np.abs(H[:, 0]) < 130) & (np.abs(H[:, 1]) < 140) & (H[:, 2] < -80)
    if kind == "side":
        return visible & (H[:, 0] > S[:, 0] + 250) & (np.abs(H[:, 2] - S[:, 2]) < 250)
    raise ValueError(f"unknown keyframe kind {kind!r}")


def sample_keyframes(rng: np.random.Generator, kind: str, n: int, *, box: np.ndarray,
                     joints: JointsFn, collides: CollidesFn, layout: BodyLayout) -> np.ndarray:
    """Up to `n` legal, collision-free poses (M, 4) of one kind, drawn uniformly in the box."""
    for _ in range(20):
        cand = rng.uniform(box[:, 0], box[:, 1], size=(20000, 4))
        S, E, H = joints(cand)
        ok = _kind_mask(kind, S, E, H, layout) & ~collides(cand)
        if ok.any():
            picked = cand[ok]
            return picked[rng.permutation(len(picked))[:n]]
    raise RuntimeError(f"no legal keyframe of kind {kind!r} found")  # pragma: no cover


def _segment_duration_s(a: np.ndarray, b: np.ndarray, joints: JointsFn, *, max_speed: float,
                        max_accel: float, fraction: float) -> float:
    s = np.linspace(0.0, 1.0, 201)
    path = a + (b - a) * min_jerk(s)[:, None]
    S, E, H = joints(path)
    dirs = body.segment_directions(S, E, H)
    speed, accel = angular_rates(dirs, s[1] - s[0])
    v1 = float(np.max(speed))
    a1 = float(np.max(accel))
    return max(v1 / (fraction * max_speed), np.sqrt(a1 / (fraction * max_accel)), 0.3)


def _path_collides(a: np.ndarray, b: np.ndarray, collides: CollidesFn) -> bool:
    s = min_jerk(np.linspace(0.0, 1.0, 41))
    return bool(collides(a + (b - a) * s[:, None]).any())


def plan_motion(rng: np.random.Generator, n_frames: int, fps: float, *, limits,
                max_speed_rad_s: float, max_accel_rad_s2: float, joints: JointsFn,
                collides: CollidesFn, layout: BodyLayout, style: MotionStyle) -> np.ndarray:
    """Angles (n_frames, 4) rad at t = k / fps: keyframes joined by minimum-jerk paths."""
    box = _limits_box(limits)
    required = list(style.required)
    rng.shuffle(required)
    current = sample_keyframes(rng, "free", 1, box=box, joints=joints, collides=collides,
                               layout=layout)[0]
    frames: list[np.ndarray] = []
    hold = int(rng.integers(style.hold_frames[0], style.hold_frames[1] + 1))
    frames.extend([current] * max(1, hold))
    while len(frames) < n_frames:
        kind = required.pop(0) if required else str(rng.choice(style.extra_kinds))
        candidates = sample_keyframes(rng, kind, 200, box=box, joints=joints, collides=collides,
                                      layout=layout)
        target = next((c for c in candidates if not _path_collides(current, c, collides)), None)
        if target is None:
            continue
        duration_s = _segment_duration_s(current, target, joints, max_speed=max_speed_rad_s,
                                         max_accel=max_accel_rad_s2,
                                         fraction=style.speed_fraction)
        # Whole frames only: rounding the duration up can only slow the motion down.
        n = int(np.ceil(duration_s * fps))
        s = min_jerk(np.arange(1, n + 1) / n)
        frames.extend(current + (target - current) * s[:, None])
        current = target
        hold = int(rng.integers(style.hold_frames[0], style.hold_frames[1] + 1))
        frames.extend([current] * hold)
    return np.array(frames[:n_frames])
