"""The body template: how the head/torso area of one camera looks, learnt as a median of recent
crops that move with the head. What differs from it is arm in front of the body
(`SIL_ARM_ON_BODY`), or a hand in front of the face."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import cv2
import numpy as np


@dataclass(frozen=True)
class BodyTemplate:
    """One camera's recent views of the head/torso area, in a frame that moves with the head.

    `crops` are grey images (half resolution) of the same box relative to the projected head
    point, `box_px` (x0, y0, x1, y1) full-resolution offsets from it; `age` counts frames since
    the last crop was kept.
    """

    box_px: tuple[int, int, int, int] | None = None
    crops: tuple[np.ndarray, ...] = ()
    age: int = 0
    # (known, hi, lo, median) of the crops, kept with them (`_template_bounds`); None when
    # empty.
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None


def _template_bounds(crops: tuple[np.ndarray, ...]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the crops' per-pixel median is known, its 3x3 maximum and minimum (what a pixel
    may be and not have changed), and the median itself."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # pixels no crop has seen
        ref = np.nanmedian(np.stack(crops), axis=0)
    known = np.isfinite(ref)
    k = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(np.where(known, ref, 0.0).astype(np.float32), k)
    lo = cv2.erode(np.where(known, ref, 255.0).astype(np.float32), k)
    return known, hi, lo, ref


# Pixels darker than this (grey levels) in the template do not vote on the frame's gain.
_GAIN_MIN_GREY = 30.0


def _frame_gain(crop: np.ndarray, known: np.ndarray, ref: np.ndarray) -> float:
    """The frame's brightness relative to the template: the median ratio of crop to template
    over the pixels both know. The arm covers a minority of the box, so the median is the
    body's, and the lamp's flicker (a few per cent per frame) is taken out before comparing:
    uncorrected, a face of grey 180 lit 6 % brighter differs by 11 levels everywhere."""
    m = known & np.isfinite(crop) & (ref > _GAIN_MIN_GREY)
    if m.sum() < 50:
        return 1.0
    return float(np.median(crop[m] / ref[m]))


def head_relative_crop(grey_half: np.ndarray, anchor_px: np.ndarray,
                        box_px: tuple[int, int, int, int]) -> np.ndarray:
    """The half-resolution grey crop (float32, NaN outside the image) of `box_px` placed at
    `anchor_px` (the projected head point)."""
    x0, y0, x1, y1 = box_px
    ax, ay = int(round(anchor_px[0] / 2.0)), int(round(anchor_px[1] / 2.0))
    cx0, cy0, cx1, cy1 = ax + x0 // 2, ay + y0 // 2, ax + x1 // 2, ay + y1 // 2
    h, w = grey_half.shape
    out = np.full((cy1 - cy0, cx1 - cx0), np.nan, np.float32)
    sx0, sy0, sx1, sy1 = max(cx0, 0), max(cy0, 0), min(cx1, w), min(cy1, h)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - cy0:sy1 - cy0, sx0 - cx0:sx1 - cx0] = grey_half[sy0:sy1, sx0:sx1]
    return out


def body_changes(frame_bgr: np.ndarray, anchor_px: np.ndarray, body_area: np.ndarray,
                 template: BodyTemplate, *, threshold: float, history: int, stride: int,
                 min_crops: int) -> tuple[np.ndarray | None, BodyTemplate]:
    """Where the head/torso area no longer looks as it did: the arm in front of the body.

    Background subtraction cannot see an arm in front of the torso: both are foreground. But
    head and torso are frontoparallel and move with the head, so the torso's own appearance can
    be learnt as the background was: the per-pixel median of the last `history` crops (one
    every `stride` frames, and every frame until `min_crops` are kept) of the area around the
    body, placed relative to the projected head point. The arm moves and covers any one torso
    pixel for a small part of the time, so the median is the torso. A pixel darker or brighter
    by more than `threshold` grey levels than every template pixel in its 3x3 neighbourhood
    (half resolution: a pixel's sway and a check pattern's edge are not change) is something in
    front of the body. Until `min_crops` crops are kept the answer is None (nothing known).
    Returns the (H, W) bool change mask within `body_area`, and the template for the next frame.
    """
    ys, xs = np.nonzero(body_area)
    if ys.size == 0:
        return None, template
    box = template.box_px
    if box is None:
        ax, ay = float(anchor_px[0]), float(anchor_px[1])
        box = (int(xs.min() - ax) - 4, int(ys.min() - ay) - 4,
               int(xs.max() - ax) + 6, int(ys.max() - ay) + 6)
        box = tuple(2 * (v // 2) for v in box)
    crop = head_relative_crop(grey_half(frame_bgr), anchor_px, box)
    change = template_changes(crop, anchor_px, body_area, replace(template, box_px=box),
                              threshold=threshold, min_crops=min_crops)
    age = template.age + 1
    crops, bounds = template.crops, template.bounds
    # A crop every `stride` frames, and every frame until the template is in use: a hand that
    # reaches the face in the first frames finds it learnt there (from frame 5, not 13), not
    # learnt with the hand on it (hard 1682's, over the face in frames 5-15). The extra crops
    # keep the schedule: the same frames are kept once they have left the history.
    scheduled = age >= stride or not crops
    if scheduled or len(crops) < min_crops:
        if bounds is not None:
            crop = crop / _frame_gain(crop, bounds[0], bounds[3])   # at the template's light
        # The median changes only with the crops: it is worked out here, once per crop kept.
        crops, age = (*crops, crop)[-history:], 0 if scheduled else age
        bounds = _template_bounds(crops) if len(crops) >= min_crops else None
    return change, BodyTemplate(box, crops, age, bounds)


def grey_half(frame_bgr: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, (grey.shape[1] // 2, grey.shape[0] // 2),
                      interpolation=cv2.INTER_AREA).astype(np.float32)


def aligned_anchor(grey: np.ndarray, anchor_px: np.ndarray, template: BodyTemplate, *,
                   max_shift_half_px: int, min_crops: int) -> np.ndarray:
    """(2,) full-resolution: where to place the template's crop (`head_relative_crop`) so that
    it best matches the template, up to `max_shift_half_px` half-resolution pixels each way
    about `anchor_px`: the least median absolute difference, at the template's light. The
    projected head point is a few pixels off the face when the head is held (a hand over the
    face), and the face's eyes and hairline then differ from the template by their own edges;
    the median is the body's, not the arm's. A moved anchor lies on the half-resolution grid
    the crops are cut on (so up to a pixel more than whole steps from `anchor_px`); `anchor_px`
    comes back unchanged where it matches best already, and until the template holds
    `min_crops` crops. `grey` is `grey_half` of the frame."""
    anchor = np.asarray(anchor_px, np.float64)
    if len(template.crops) < min_crops or template.box_px is None:
        return anchor
    known, _, _, ref = template.bounds or _template_bounds(template.crops)
    s = max_shift_half_px
    x0, y0, x1, y1 = template.box_px
    # One crop `s` half-resolution pixels wider each way; each shift is a window of it.
    wide = head_relative_crop(grey, anchor, (x0 - 2 * s, y0 - 2 * s, x1 + 2 * s, y1 + 2 * s))
    h, w = ref.shape
    wide = wide / _frame_gain(wide[s:s + h, s:s + w], known, ref)
    best, best_cost = (0, 0), np.inf
    for dy in range(-s, s + 1):
        for dx in range(-s, s + 1):
            crop = wide[s + dy:s + dy + h, s + dx:s + dx + w]
            m = known & np.isfinite(crop)
            if m.sum() < 50:
                continue
            cost = float(np.median(np.abs(crop[m] - ref[m])))
            if cost < best_cost or (cost == best_cost and dx == dy == 0):
                best, best_cost = (dx, dy), cost
    if best == (0, 0):
        return anchor
    # On the half-resolution grid the crops are cut on, so that a crop there is this one.
    return 2.0 * np.round(anchor / 2.0) + 2.0 * np.array(best, np.float64)


def template_changes(crop: np.ndarray, anchor_px: np.ndarray, area: np.ndarray,
                     template: BodyTemplate, *, threshold: float, min_crops: int
                     ) -> np.ndarray | None:
    """(H, W) bool: where the head-relative `crop` (`head_relative_crop` of the template's box
    at `anchor_px`) differs from the template (see `body_changes`), within `area`; None until
    the template holds `min_crops` crops. The crop is first brought to the template's light
    (`_frame_gain`). The template is not changed."""
    change = None
    if len(template.crops) >= min_crops and template.box_px is not None:
        box = template.box_px
        known, hi, lo, ref = template.bounds or _template_bounds(template.crops)
        crop = crop / _frame_gain(crop, known, ref)
        k = np.ones((3, 3), np.uint8)
        diff = np.maximum(crop - hi, lo - crop)
        moved = ((diff > threshold) & known & np.isfinite(crop)).astype(np.uint8)
        # A sleeve of the shirt's own pattern differs from it along the pattern's lines: close
        # those into the arm's area, then drop what is thinner than a few pixels.
        moved = cv2.morphologyEx(moved, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        moved = cv2.morphologyEx(moved, cv2.MORPH_OPEN, k)
        # Back to full resolution, in image coordinates.
        change = np.zeros(area.shape, bool)
        ax, ay = int(round(anchor_px[0] / 2.0)), int(round(anchor_px[1] / 2.0))
        cy, cx = np.nonzero(moved)
        u, v = 2 * (cx + ax + box[0] // 2), 2 * (cy + ay + box[1] // 2)
        for du in (0, 1):
            for dv in (0, 1):
                uu, vv = u + du, v + dv
                ok = (uu >= 0) & (uu < change.shape[1]) & (vv >= 0) & (vv < change.shape[0])
                change[vv[ok], uu[ok]] = True
        change &= area
    return change
