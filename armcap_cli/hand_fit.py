"""Segment: a hand one view sees whole, placed where it lies in the other view's skin blob
that it has joined with the face.

Before the face, the hand is skin on skin: the skin mask shows one blob, and what of it is the
hand cannot be told from colour. Beside or over the face's edge, part of the hand stands off
the face's remembered skin, and that part is surely the hand. The other view, further round,
may see the same hand apart from the face. Its mask, slid along the epipolar line of its centre
(the places the hand may be seen at from there), covers the sure part and stays on the merged
skin at one place only: where the hand is. Its centre moved as far is this view's.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# The skin off the face is opened with a square of this side (px): the face's rim moves a
# pixel or two from its remembered shape, and those slivers are no hand.
_SLIVER_PX = 3


@dataclass(frozen=True)
class Placement:
    """Where the whole view's hand lies in the merged view, and how well it fits there."""

    shift_px: np.ndarray   # (2,) px: the whole hand moved by this lies on the other's (sub-px)
    sure_px: int           # pixels of the merged blob off the face: surely the hand
    covered: float         # share of the sure pixels the placed hand covers
    spill: float           # share of the placed hand off the merged blob's skin
    score: float           # (sure pixels covered - pixels off the skin) / sure pixels


def sure_hand(merged: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(H, W) bool: the merged blob's skin off the face (`face`, where its skin may lie), less
    slivers along the face's rim."""
    off = (merged & ~face).astype(np.uint8)
    kernel = np.ones((_SLIVER_PX, _SLIVER_PX), np.uint8)
    return cv2.morphologyEx(off, cv2.MORPH_OPEN, kernel).astype(bool)


def _crop(mask: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """(y1 - y0, x1 - x0) float32 window of `mask`, zero beyond the image."""
    h, w = mask.shape
    out = np.zeros((y1 - y0, x1 - x0), np.float32)
    gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if gx1 > gx0 and gy1 > gy0:
        out[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] = mask[gy0:gy1, gx0:gx1]
    return out


def scaled_pixels(xs: np.ndarray, ys: np.ndarray, centre_px: np.ndarray,
                  scale_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pixels (`xs`, `ys`, (N,) int) of a mask scaled by `scale_xy` (2,) across and down
    about `centre_px` (2,), resampled to the nearest pixel: the hand as a view nearer it, or
    with a longer lens, would see it."""
    xs, ys = np.asarray(xs, np.int64), np.asarray(ys, np.int64)
    sx, sy = (float(v) for v in scale_xy)
    if not xs.size or (abs(sx - 1.0) < 1e-3 and abs(sy - 1.0) < 1e-3):
        return xs, ys
    x0, y0 = int(xs.min()), int(ys.min())
    mask = np.zeros((int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1), np.uint8)
    mask[ys - y0, xs - x0] = 1
    h, w = mask.shape
    out_w, out_h = max(1, int(round(w * sx))), max(1, int(round(h * sy)))
    jy, jx = np.nonzero(cv2.resize(mask, (out_w, out_h), interpolation=cv2.INTER_NEAREST))
    cx, cy = (float(v) for v in centre_px)
    # Where each resampled pixel's centre lay in the mask, then that scaled about the centre.
    x = x0 - 0.5 + (jx + 0.5) * w / out_w
    y = y0 - 0.5 + (jy + 0.5) * h / out_h
    return (np.round(cx + sx * (x - cx)).astype(np.int64),
            np.round(cy + sy * (y - cy)).astype(np.int64))


def place_whole_hand(xs: np.ndarray, ys: np.ndarray, merged: np.ndarray, sure: np.ndarray,
                     shifts_px: np.ndarray) -> Placement | None:
    """The shift among `shifts_px` that lays the whole hand's pixels (`xs`, `ys`, (N,) int,
    in its own view) best over the other view's merged blob, refined to a sub-pixel by a
    parabola through the scores about it; None where no skin of that blob lies off the face or
    no shift is given.

    `merged` (H, W) bool is the other view's skin blob of face and hand, `sure` (H, W) bool
    the part of it that is surely the hand (`sure_hand`), `shifts_px` (K, 2) int the shifts to
    try (the epipolar line of the hand's centre, `epipolar_shifts`). A placement scores the
    sure hand's pixels it covers less its own pixels off the merged skin: one slid towards the face
    leaves sure hand bare, one slid away leaves the skin. Counted in the sure hand's pixels,
    the score compares hands of different sizes too: one larger than the hand gains sure
    pixels only where the face's rim left some, and loses one for each pixel it spills.
    """
    xs, ys = np.asarray(xs, np.int64), np.asarray(ys, np.int64)
    shifts = np.asarray(shifts_px, np.int64).reshape(-1, 2)
    n_sure = int(sure.sum())
    if n_sure == 0 or not len(shifts) or not xs.size:
        return None
    x0, y0 = int(xs.min()), int(ys.min())
    template = np.zeros((int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1), np.float32)
    template[ys - y0, xs - x0] = 1.0
    th, tw = template.shape
    # One window holding every placement; each score is then one cell of a correlation.
    rx0, ry0 = x0 + int(shifts[:, 0].min()), y0 + int(shifts[:, 1].min())
    rx1, ry1 = x0 + int(shifts[:, 0].max()) + tw, y0 + int(shifts[:, 1].max()) + th
    cover = cv2.matchTemplate(_crop(sure, rx0, ry0, rx1, ry1), template, cv2.TM_CCORR)
    inside = cv2.matchTemplate(_crop(merged, rx0, ry0, rx1, ry1), template, cv2.TM_CCORR)
    at_x, at_y = x0 + shifts[:, 0] - rx0, y0 + shifts[:, 1] - ry0
    area = float(xs.size)
    score = cover - (area - inside)
    k = int(np.argmax(score[at_y, at_x]))
    iy, ix = int(at_y[k]), int(at_x[k])
    sub = np.array([_vertex(score[iy, ix - 1:ix + 2]) if 0 < ix < score.shape[1] - 1 else 0.0,
                    _vertex(score[iy - 1:iy + 2, ix]) if 0 < iy < score.shape[0] - 1 else 0.0])
    return Placement(shifts[k] + sub, n_sure, float(cover[iy, ix]) / n_sure,
                     float(area - inside[iy, ix]) / area, float(score[iy, ix]) / n_sure)


def _vertex(three: np.ndarray) -> float:
    """Offset in [-0.5, 0.5] of the peak of the parabola through three equally spaced scores
    about the middle one (0 where they are flat)."""
    a, b, c = (float(v) for v in three)
    den = a - 2.0 * b + c
    return 0.0 if den >= 0 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


def epipolar_shifts(uv_px: np.ndarray, camera, other, near_mm: np.ndarray, reach_mm: float,
                    *, band_px: int = 1) -> np.ndarray:
    """(K, 2) int shifts from `uv_px` (distorted, in `camera`) to where the same point may lie
    in `other`: its ray's points within `reach_mm` of `near_mm` (a shoulder), projected, to the
    nearest pixel and `band_px` each way about it (calibration's own error); empty where the
    ray passes further off. `camera`, `other`: `rig.CameraModel`."""
    d = camera.ray_direction(uv_px)
    d /= np.linalg.norm(d)
    o = camera.centre_world_mm
    along = float(np.dot(np.asarray(near_mm, np.float64) - o, d))
    off2 = float(np.sum((np.asarray(near_mm, np.float64) - o - along * d) ** 2))
    if off2 > reach_mm ** 2:
        return np.zeros((0, 2), np.int64)
    half = float(np.sqrt(reach_mm ** 2 - off2))
    t = np.linspace(max(along - half, 1.0), max(along + half, 1.0), 512)
    uv = other.project(o + t[:, None] * d)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    base = np.round(uv - np.asarray(uv_px, np.float64)).astype(np.int64)
    b = np.arange(-band_px, band_px + 1)
    grid = np.stack(np.meshgrid(b, b), axis=-1).reshape(-1, 2)
    return np.unique((base[:, None, :] + grid[None]).reshape(-1, 2), axis=0)
