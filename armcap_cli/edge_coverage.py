"""A blob's centre of mass with each edge pixel weighed by how much of it is skin.

A pixel on a hand's outline sees part hand, part room. Whether the skin test keeps it depends on
the room behind: a mixed pixel of skin and a red poster is still skin-coloured, one of skin and
a grey wall is not. So the binary blob gains a ring of pixels on one side and loses one on the
other, and its centroid moves by up to a pixel towards the skin-coloured side. The two cameras
see different parts of the room behind the hand, so the shift differs between the views, and a
pixel of disparity at 2 m is 40-50 mm of depth (easy 1622's hand beside a red poster in the
left view only: 31 mixed pixels beyond its tip, the centroid 1.8 px further out than the right
view's).

The empty room is known pixel by pixel (the background image), and the skin's colour from the
blob's inside. A mixed pixel's colour lies on the line between the two, at the share of skin
it sees: that share is its weight. A pixel whose colour is not on that line (a sleeve's edge,
another object) keeps its binary weight, as does one where skin and room look alike.
"""

from __future__ import annotations

import cv2
import numpy as np

# Pixels within this many px of the binary blob's outline, inside or out, are weighed.
_BAND_PX = 2
# The square window (px) both of the skin's local colour (inner pixels around a band pixel) and
# of the guard against other foreground: it reaches just past the band on either side.
_WINDOW_PX = 4 * _BAND_PX + 3
# Skin and room must differ by this much (grey levels, Euclidean over B, G, R) for a share to
# mean anything.
_MIN_CONTRAST = 30.0
# A mixed pixel lies within this of the skin-room line: the larger of a floor (camera noise and
# JPEG) and a share of the contrast (shading across the band).
_RESIDUAL_FLOOR = 10.0
_RESIDUAL_SHARE = 0.2


def coverage_weights(mask: np.ndarray, frame_bgr: np.ndarray, room_bgr: np.ndarray,
                     foreground: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float64 weight of each pixel of a window: 1 inside the blob `mask` (H, W) bool,
    the share of skin in the pixels of the band along its outline, 0 elsewhere.

    `frame_bgr` and `room_bgr` (H, W, 3) are the window of the frame and of the empty room in
    the frame's brightness (gain undone). The skin's colour at a band pixel is the mean of the
    blob's inner pixels (more than the band inside) around it. With `foreground` (H, W) bool,
    the silhouette, band pixels next to foreground beyond the band (a sleeve, the body: not the
    room) keep their binary weights: a sleeve of a darker skin-like brown lies near enough the
    skin-room line to pass for the room.
    """
    m = mask.astype(np.uint8)
    k = np.ones((2 * _BAND_PX + 1, 2 * _BAND_PX + 1), np.uint8)
    inner = cv2.erode(m, k, borderType=cv2.BORDER_REPLICATE)
    grown = cv2.dilate(m, k).astype(bool)
    band = grown & ~inner.astype(bool)
    if foreground is not None:
        other = (foreground & ~grown).astype(np.uint8)
        # The band reaches `_BAND_PX` inside the blob; `other` starts `_BAND_PX` + 1 outside.
        band &= ~cv2.dilate(other, np.ones((_WINDOW_PX, _WINDOW_PX), np.uint8)).astype(bool)
    image = frame_bgr.astype(np.float32)
    room = room_bgr.astype(np.float32)
    win = (_WINDOW_PX, _WINDOW_PX)
    count = cv2.blur(inner.astype(np.float32), win)
    skin = cv2.blur(image * inner[..., None], win) / np.maximum(count, 1e-6)[..., None]
    weights = mask.astype(np.float64)
    band &= count > 0
    if not band.any():
        return weights
    d = (skin - room)[band]
    x = (image - room)[band]
    n2 = np.einsum("ij,ij->i", d, d)
    share = np.einsum("ij,ij->i", x, d) / np.maximum(n2, 1e-6)
    residual = np.linalg.norm(x - share[:, None] * d, axis=1)
    contrast = np.sqrt(n2)
    ok = (contrast >= _MIN_CONTRAST) \
        & (residual <= np.maximum(_RESIDUAL_FLOOR, _RESIDUAL_SHARE * contrast))
    ys, xs = np.nonzero(band)
    weights[ys[ok], xs[ok]] = np.clip(share[ok], 0.0, 1.0)
    return weights


def coverage_centroid(xs: np.ndarray, ys: np.ndarray, frame_bgr: np.ndarray,
                      room_bgr: np.ndarray, gain: np.ndarray,
                      foreground: np.ndarray | None = None) -> np.ndarray:
    """(2,) centre of mass of a blob's full-resolution pixels (N,) with its edge pixels weighed
    by their share of skin (`coverage_weights`). `frame_bgr` and `room_bgr` (H, W, 3) are the
    whole frame and the empty room, `gain` (3,) the frame's brightness over the room's
    (`foreground.brightness_gain`), `foreground` (H, W) bool the silhouette (see
    `coverage_weights`). The plain centroid for a blob without inner pixels (nothing
    to take the skin's colour from)."""
    h, w = frame_bgr.shape[:2]
    pad = 2 * _BAND_PX + 2
    x0, y0 = max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0)
    x1, y1 = min(int(xs.max()) + pad + 1, w), min(int(ys.max()) + pad + 1, h)
    mask = np.zeros((y1 - y0, x1 - x0), bool)
    mask[ys - y0, xs - x0] = True
    room = room_bgr[y0:y1, x0:x1].astype(np.float32) * np.asarray(gain, np.float32)
    fg = None if foreground is None else foreground[y0:y1, x0:x1]
    weights = coverage_weights(mask, frame_bgr[y0:y1, x0:x1], room, fg)
    total = weights.sum()
    if total <= 0:
        return np.array([xs.mean(), ys.mean()], np.float64)
    return np.array([weights.sum(axis=0) @ np.arange(x0, x1),
                     weights.sum(axis=1) @ np.arange(y0, y1)]) / total
