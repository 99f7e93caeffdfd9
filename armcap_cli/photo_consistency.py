"""Track stage, a stereo cue: does a candidate arm's front surface look the same in both views?

The silhouette cannot tell an elbow from its mirror image through the plane of the camera and the
shoulder-hand line, nor place an arm seen against the body. Both views can: points on the real
sleeve show the same cloth to both cameras, points of a wrong pose land on different things.
Takes grey images and candidate arms (shoulder, elbow, hand), gives one correlation per pose.
"""

from __future__ import annotations

import numpy as np

from armcap_cli.body import arm_samples
from armcap_cli.rig import StereoRig


def front_surface_points(axis_mm: np.ndarray, direction: np.ndarray, radius_mm: float,
                         viewpoint_mm: np.ndarray) -> np.ndarray:
    """Where the line of sight from `viewpoint_mm` to each axis point `axis_mm` (..., 3) meets
    the sleeve, a cylinder of `radius_mm` along the unit `direction` (..., 3): what the cameras
    see of the arm there, not its inside. An arm seen end-on meets the line of sight far from
    its axis; that is cut at 2.5 radii (its end, not its side, is what shows)."""
    towards = np.asarray(viewpoint_mm, float) - axis_mm
    towards = towards / np.linalg.norm(towards, axis=-1, keepdims=True)
    sine = np.linalg.norm(np.cross(towards, direction), axis=-1, keepdims=True)
    return axis_mm + towards * radius_mm / np.maximum(sine, 0.4)


def _segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
                      ) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1 (broadcast, (..., 3) -> (...,))."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    den = np.maximum(a * e - b * b, 1e-12)
    s = np.clip((b * f - c * e) / den, 0.0, 1.0)
    t = np.clip((b * s + f) / np.maximum(e, 1e-12), 0.0, 1.0)
    s = np.clip((b * t - c) / np.maximum(a, 1e-12), 0.0, 1.0)
    return np.linalg.norm(r + s[..., None] * d1 - t[..., None] * d2, axis=-1)


def hidden_by_the_arm(points_mm: np.ndarray, camera_mm: np.ndarray, joints_mm: np.ndarray,
                      radius_mm: float) -> np.ndarray:
    """Which surface points (A, N, 3) a camera at `camera_mm` (3,) cannot see because the arm
    itself, capsules of `radius_mm` about the segments of `joints_mm` (A, J, 3), stands in the
    way: a forearm brought back across the upper arm hides it, and a point behind the hand shows
    the hand, not the sleeve. (A, N) bool."""
    # The line of sight stops short of the point: the point's own capsule touches it there.
    sight_end = points_mm + 0.3 * radius_mm * _unit(camera_mm - points_mm)
    hidden = np.zeros(points_mm.shape[:-1], dtype=bool)
    for j in range(joints_mm.shape[1] - 1):
        a = joints_mm[:, None, j]
        b = joints_mm[:, None, j + 1]
        hidden |= _segment_distance(camera_mm, sight_end, a, b) < 0.95 * radius_mm
    return hidden


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _patches(grey: np.ndarray, uv_px: np.ndarray, half_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Square patches (..., n, n) of `grey` about the pixels `uv_px` (..., 2); whether each lies
    wholly inside the image (...,)."""
    h, w = grey.shape
    with np.errstate(invalid="ignore"):
        u = np.rint(uv_px[..., 0])
        v = np.rint(uv_px[..., 1])
        inside = (u >= half_px) & (u < w - half_px) & (v >= half_px) & (v < h - half_px)
    # Each patch is a window of the image's view of all n x n windows: one index per patch, not
    # n x n of them (a third of the time).
    windows = np.lib.stride_tricks.sliding_window_view(grey, (2 * half_px + 1,) * 2)
    ui = np.where(inside, u, half_px).astype(np.int64) - half_px
    vi = np.where(inside, v, half_px).astype(np.int64) - half_px
    return windows[vi, ui], inside


def patch_ncc(grey_left: np.ndarray, grey_right: np.ndarray, uv_left_px: np.ndarray,
              uv_right_px: np.ndarray, *, half_px: int, min_contrast: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of the patches about matching pixels in the two views.

    Returns the correlation (...,) in [-1, 1] and where it means something (...,) bool: both
    patches inside their image and at least one with a grey-level standard deviation of
    `min_contrast` (a flat patch correlates with anything, or with nothing).
    """
    a, in_a = _patches(grey_left, uv_left_px, half_px)
    b, in_b = _patches(grey_right, uv_right_px, half_px)
    a = a - a.mean(axis=(-1, -2), keepdims=True)
    b = b - b.mean(axis=(-1, -2), keepdims=True)
    var_a = (a * a).mean(axis=(-1, -2))
    var_b = (b * b).mean(axis=(-1, -2))
    ncc = (a * b).mean(axis=(-1, -2)) / np.sqrt(np.maximum(var_a * var_b, 1e-12))
    usable = in_a & in_b & (np.maximum(var_a, var_b) >= min_contrast ** 2)
    return np.where(usable, ncc, 0.0), usable


def arm_photo_consistency(joints_mm: np.ndarray, grey: dict[str, np.ndarray], rig: StereoRig,
                          *, n_per_segment: int, radius_mm: float, half_px: int,
                          min_contrast: float, skip_ends: tuple[int, int] = (0, 0),
                          behind_mm: float = 0.0) -> np.ndarray:
    """Mean stereo correlation along each candidate arm (A,), 0 where nothing is textured.

    `joints_mm` (A, 3, 3) are shoulder, elbow and hand of each candidate; each segment is
    sampled at `n_per_segment` points (as equation 12's lines are). The first and last
    `skip_ends` samples are left out (the shoulder is hidden in the torso's outline, the hand's
    skin has no texture to match), and so are points the arm itself hides from either camera.

    With `behind_mm` > 0 each point counts its correlation less the (positive) correlation
    `behind_mm` farther along the line of sight: broad stripes on a shirt correlate at any depth
    near the shirt, and an arm put in front of it must beat the shirt itself to score. The patch
    behind is not held to `min_contrast`: smooth shading (light falling off across cloth) passes
    the gate at one point and fails it a few pixels away, and it correlates at any depth either
    way (easy 1755: a wrong forearm laid along such shading on the shirt won by it). A patch that
    is truly flat correlates only by its noise, and takes little away.
    """
    left, right = rig.camera("left"), rig.camera("right")
    viewpoint = 0.5 * (left.centre_world_mm + right.centre_world_mm)
    S, E, H = joints_mm[:, 0, None], joints_mm[:, 1], joints_mm[:, 2, None]
    axis = arm_samples(S, E, H, n_per_segment)
    half = axis[:, :n_per_segment].shape
    direction = np.concatenate([np.broadcast_to(_unit(E[:, None] - S), half),
                                np.broadcast_to(_unit(H - E[:, None]), half)], axis=1)
    keep = slice(skip_ends[0], 2 * n_per_segment - skip_ends[1])
    pts = front_surface_points(axis[:, keep], direction[:, keep], radius_mm, viewpoint)
    ncc, usable = patch_ncc(grey["left"], grey["right"], left.project(pts), right.project(pts),
                            half_px=half_px, min_contrast=min_contrast)
    if behind_mm > 0:
        back = pts + behind_mm * _unit(pts - viewpoint)
        ncc_back, usable_back = patch_ncc(grey["left"], grey["right"], left.project(back),
                                          right.project(back), half_px=half_px,
                                          min_contrast=0.0)
        ncc = ncc - np.where(usable_back, np.maximum(ncc_back, 0.0), 0.0)
    for cam in (left, right):
        usable &= ~hidden_by_the_arm(pts, cam.centre_world_mm, joints_mm, radius_mm)
    return np.where(usable, ncc, 0.0).sum(axis=1) / np.maximum(usable.sum(axis=1), 1)
