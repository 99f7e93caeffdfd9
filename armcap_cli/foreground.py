"""Foreground (paper 3.4): background subtraction robust to a global brightness change, the
projected head and torso of the body model, the arm's region of interest, and the arm silhouette
with the body's area marked (silhouette values `SIL_*`)."""

from __future__ import annotations

import cv2
import numpy as np

from armcap_cli import body
from armcap_cli.arrays import channels_f32
from armcap_cli.config import Subject

# Silhouette values (see silhouettes.py).
SIL_OUTSIDE = 0   # background, or outside the region of interest
SIL_ARM = 1       # foreground outside the projected head/torso: the arm
SIL_BODY = 2      # foreground inside the projected head/torso: arm or body
SIL_ARM_ON_BODY = 3  # inside the projected head/torso, unlike the body seen there before: arm


def brightness_gain(frame_bgr: np.ndarray, background_bgr: np.ndarray, *, step: int = 4
                    ) -> np.ndarray:
    """(3,) per-channel gain of the frame over the background: median ratio on a pixel grid.

    The median ignores the subject as long as it covers less than half the image, so a
    global change of exposure or light between background and frame is undone.
    """
    f = frame_bgr[::step, ::step].reshape(-1, 3).astype(np.float32)
    b = background_bgr[::step, ::step].reshape(-1, 3).astype(np.float32)
    gain = np.ones(3)
    for c in range(3):
        ok = (b[:, c] > 12) & (b[:, c] < 250) & (f[:, c] < 250)
        if np.count_nonzero(ok) > 16:
            gain[c] = float(np.median(f[ok, c] / b[ok, c]))
    return gain


def background_difference(frame_bgr: np.ndarray, background_bgr: np.ndarray, *,
                          gain: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float32 max over channels of |frame - gain * background|, grey levels, after the
    global brightness gain (`brightness_gain`, unless given) is undone."""
    gain = np.asarray(brightness_gain(frame_bgr, background_bgr) if gain is None else gain,
                      np.float32)
    # Channel by channel: numpy's max over a last axis of three is as slow as its broadcast.
    b, g, r = (cv2.absdiff(f, room) for f, room in zip(channels_f32(frame_bgr),
                                                     channels_f32(background_bgr, gain),
                                                     strict=True))
    return cv2.max(cv2.max(b, g), r)


# `room_change`: the noise is never taken for less than this many grey levels (an 8-bit
# image's quantisation and JPEG's ringing, where a clean synthetic frame measures 0).
_MIN_NOISE_THRESHOLD = 3.0
# `room_change`: a pixel changed by less than the fixed threshold counts where at least this
# fraction of its 5x5 neighbourhood did too, this many px or more inside the edge of such.
_WEAK_CHANGE_DENSITY = 0.6
_WEAK_EDGE_PX = 2


def change_threshold(difference: np.ndarray, *, at_most: float, noise_factor: float,
                     step: int = 4) -> float:
    """`noise_factor` times the median of `difference` (`background_difference`) on a pixel
    grid, at most `at_most`; `at_most` itself when `noise_factor` is 0. The median is the
    camera's noise as long as the subject covers less than half the image, as in
    `brightness_gain`."""
    if noise_factor <= 0:
        return float(at_most)
    noise = float(np.median(difference[::step, ::step]))
    return float(min(at_most, max(noise_factor * noise, _MIN_NOISE_THRESHOLD)))


def room_change(difference: np.ndarray, *, threshold: float, noise_factor: float
                ) -> np.ndarray:
    """(H, W) bool: pixels that changed from the empty room. More than `threshold` grey
    levels of `difference`; or more than `change_threshold` (the camera's measured noise times
    `noise_factor`, where that is less) where most of the pixel's 5x5 neighbours did too and
    the pixel lies `_WEAK_EDGE_PX` or more inside the edge of such dense change.

    A fixed threshold suits one camera only: our sessions' median difference runs from 2.0
    grey levels (easy) to 3.9 (hard), so 10 keeps 2.5 % of a hard session's still wall but
    misses the top of a hand before a wooden panel of its own colour in an easy one, where the
    hand differs from the panel by 8 to 14 (easy 1637: 84 % of the hands found). Below the
    fixed threshold only dense change well inside its edge counts: JPEG's ringing and colour
    bleeding beside a hand's edge change the panel by as much, in thin streaks and a band 1-2
    px wide, which would join the hand (easy 1411's hand grew by 6 % and moved 0.5 px; its
    p90 18.4 -> 25.9 mm). A hand wholly before its panel loses a rim of 2-3 px."""
    strong = difference > threshold
    low = change_threshold(difference, at_most=threshold, noise_factor=noise_factor)
    if low >= threshold:
        return strong
    weak = (difference > low).astype(np.float32)
    dense = (cv2.boxFilter(weak, -1, (5, 5), borderType=cv2.BORDER_REPLICATE)
             >= _WEAK_CHANGE_DENSITY).astype(np.uint8)
    inner = cv2.erode(dense, np.ones((2 * _WEAK_EDGE_PX + 1,) * 2, np.uint8),
                      borderType=cv2.BORDER_REPLICATE)
    return strong | inner.astype(bool)


def foreground_mask(frame_bgr: np.ndarray, background_bgr: np.ndarray, *, threshold: float,
                    closing_kernel_px: int, difference: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool silhouette: |frame - gain * background| above `threshold` in any channel,
    after the brightness gain is undone, then closed with an elliptic kernel (paper 3.4).
    `difference` is `background_difference(frame_bgr, background_bgr)` if already computed."""
    if difference is None:
        difference = background_difference(frame_bgr, background_bgr)
    fg = (difference > threshold).astype(np.uint8)
    if closing_kernel_px > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                           (closing_kernel_px, closing_kernel_px))
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, kernel)
    return fg.astype(bool)


def _cylinder_points(centre_mm: np.ndarray, radii_mm: tuple[float, float], y_range_mm:
                     tuple[float, float], n: int = 24) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.stack([radii_mm[0] * np.cos(a), np.zeros(n), radii_mm[1] * np.sin(a)], axis=-1)
    return np.concatenate([centre_mm + ring + [0.0, y, 0.0] for y in y_range_mm])


def body_outline_points(head_mm: np.ndarray, subject: Subject) -> list[np.ndarray]:
    """3-D outline points (M, 3) of torso, head and neck, each a convex part, for a head point.

    The neck fills the gap between the head cylinder and the torso cylinder (a collar or a
    neck is foreground there but not arm); it is the head's cylinder narrowed to 60 %.
    """
    parts = []
    for centre, cyl in body.body_cylinders(head_mm, subject):
        half = cyl.height_mm / 2.0
        parts.append(_cylinder_points(centre, cyl.radii_mm, (-half, half)))
    (torso_c, torso), (head_c, head) = body.body_cylinders(head_mm, subject)
    neck_top = head_c[1] + head.height_mm / 2.0 - 10.0
    neck_bottom = torso_c[1] - torso.height_mm / 2.0 + 10.0
    if neck_bottom > neck_top:
        radii = (0.6 * head.radii_mm[0], 0.6 * head.radii_mm[1])
        centre = np.array([head_c[0], 0.0, head_c[2]])
        parts.append(_cylinder_points(centre, radii, (neck_top, neck_bottom)))
    return parts


def body_area_mask(head_mm: np.ndarray, subject: Subject, camera, image_size_px:
                   tuple[int, int], *, margin_px: float) -> np.ndarray:
    """(H, W) bool: the projected head, neck and torso of the body model, grown by `margin_px`.

    Each part is convex, so the filled hull of its projected outline is its image area.
    """
    return _parts_mask(body_outline_points(head_mm, subject), camera, image_size_px, margin_px)


def _parts_mask(parts: list[np.ndarray], camera, image_size_px: tuple[int, int],
                margin_px: float) -> np.ndarray:
    """(H, W) bool: the filled hulls of convex 3-D outlines (M, 3) projected, grown by
    `margin_px`."""
    w, h = image_size_px
    out = np.zeros((h, w), np.uint8)
    for pts in parts:
        uv = camera.project(pts)
        uv = uv[np.all(np.isfinite(uv), axis=-1)]
        if len(uv) < 3:
            continue
        hull = cv2.convexHull(np.round(np.clip(uv, -4 * w, 4 * w)).astype(np.int32))
        cv2.fillConvexPoly(out, hull, 1)
    if margin_px > 0:
        k = 2 * int(round(margin_px)) + 1
        out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return out.astype(bool)


def arm_roi(shoulder_mm: np.ndarray, hand_mm: np.ndarray, subject: Subject, camera,
            image_size_px: tuple[int, int], *, margin_mm: float) -> tuple[int, int, int, int]:
    """Region of interest (x0, y0, x1, y1 exclusive) of the arm in one camera (paper 3.4).

    The head gives the shoulder (frontoparallel body), the hand is observed; the elbow is then
    within the upper arm's length of the shoulder. The ROI is the image box of the 3-D box
    around both, grown by `margin_mm`; without a hand, the shoulder's whole reach.
    """
    w, h = image_size_px
    if np.all(np.isfinite(hand_mm)):
        r = subject.upper_arm_mm + margin_mm
        lo = np.minimum(shoulder_mm - r, hand_mm - margin_mm)
        hi = np.maximum(shoulder_mm + r, hand_mm + margin_mm)
    else:
        r = subject.upper_arm_mm + subject.forearm_mm + margin_mm
        lo, hi = shoulder_mm - r, shoulder_mm + r
    lo = lo.copy()
    lo[2] = max(lo[2], 50.0)  # keep the box in front of the camera
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], max(hi[2], lo[2] + 1.0))])
    uv = camera.project(corners)
    uv = uv[np.all(np.isfinite(uv), axis=-1)]
    if len(uv) == 0:
        return 0, 0, 0, 0
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 1
    x0, x1 = int(np.clip(x0, 0, w)), int(np.clip(x1, 0, w))
    y0, y1 = int(np.clip(y0, 0, h)), int(np.clip(y1, 0, h))
    return x0, y0, max(x1, x0), max(y1, y0)


def arm_silhouette(foreground: np.ndarray, body_area: np.ndarray,
                   roi: tuple[int, int, int, int]) -> np.ndarray:
    """(H, W) uint8: 0 outside the ROI or background, 1 arm, 2 foreground on the body area."""
    out = np.zeros(foreground.shape, np.uint8)
    x0, y0, x1, y1 = roi
    fg = foreground[y0:y1, x0:x1]
    out[y0:y1, x0:x1] = np.where(fg, np.where(body_area[y0:y1, x0:x1], SIL_BODY, SIL_ARM),
                                 SIL_OUTSIDE)
    return out


def body_part_mask(head_mm: np.ndarray, subject: Subject, camera,
                   image_size_px: tuple[int, int], part: str, *, margin_px: float = 0.0
                   ) -> np.ndarray:
    """(H, W) bool: one projected part of the body model, "torso" or "head", grown by
    `margin_px`."""
    outline = body_outline_points(head_mm, subject)[("torso", "head").index(part)]
    return _parts_mask([outline], camera, image_size_px, margin_px)
