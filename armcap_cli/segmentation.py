"""Stage `segment` (paper 3.1, 3.4): a stereo pair -> head and hand blobs, arm silhouettes.

Pure core over numpy arrays: chromatic skin mask, connected components on a downsampled grid,
blob shape features, head and hand identification with a constant-acceleration predictor per blob
and camera, full-resolution centroid refinement; background subtraction robust to a global
brightness change, closing, a region of interest and the projected head/torso area.

Identification uses both views at once: a head or hand hypothesis is a pair of blobs (left,
right), triangulated. A pair must reproject within `segment.pair_max_reproj_px`; a head must sit
on foreground where the body model puts the torso; a hand must lie within arm's reach of the
shoulder the body model derives from the head. Wall patches are far behind the subject, so they
fail the reach and torso tests in 3-D even where their image size or shape would pass.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from armcap_cli import body, geometry, triangulation
from armcap_cli.config import BlobShape, SegmentSettings, SkinSettings, Subject
from armcap_cli.rig import StereoRig

CAMERAS = ("left", "right")

# Per-camera outcomes in blobs.csv (the frame-level words of points3d.csv live in triangulation).
STATUS_OK = triangulation.STATUS_OK
STATUS_NO_HEAD = triangulation.STATUS_NO_HEAD
STATUS_NO_HAND = triangulation.STATUS_NO_HAND

# Silhouette values (see silhouettes.py).
SIL_OUTSIDE = 0   # background, or outside the region of interest
SIL_ARM = 1       # foreground outside the projected head/torso: the arm
SIL_BODY = 2      # foreground inside the projected head/torso: arm or body
SIL_ARM_ON_BODY = 3  # inside the projected head/torso, unlike the body seen there before: arm


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------- skin


def chromaticity(frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chromatic colours r = R/c, g = G/c and the intensity c = R+G+B, each (H, W) float32."""
    f = frame_bgr.astype(np.float32)
    c = f[..., 0] + f[..., 1] + f[..., 2]
    inv = 1.0 / np.maximum(c, 1.0)
    return f[..., 2] * inv, f[..., 1] * inv, c


def balance_gains(backgrounds_bgr: tuple[np.ndarray, np.ndarray], *, max_gain: float,
                  min_intensity: float = 90.0) -> np.ndarray:
    """(2, 3) per-camera channel gains (B, G, R) that bring both cameras of a pair to their common
    colour response (the geometric middle of the two), from the empty room each sees.

    Two cameras differ in white balance by a gain per channel. Both look at the same room from
    nearby viewpoints, so the distribution of each channel over the room is about the same up
    to that gain: the gain is the median, over the 10th..90th percentiles, of the right/left
    ratio of each channel's percentile (dark and saturated pixels left out). Overall brightness
    is removed (the gains' mean is 1): only colour matters to the skin box. Each gain is held
    within [1 / `max_gain`, `max_gain`]: a pair that sees very different parts of a room must
    not be pushed further than real white balance errors go.
    """
    qs = np.linspace(10.0, 90.0, 17)
    per = []
    for b in backgrounds_bgr:
        f = b.reshape(-1, 3).astype(np.float32)
        ok = (f.sum(axis=1) >= min_intensity) & (f.max(axis=1) < 250)
        if ok.sum() < 100:
            return np.ones((2, 3))
        per.append(np.percentile(f[ok], qs, axis=0))
    ratio = np.median(per[1] / np.maximum(per[0], 1.0), axis=0)   # right / left per channel
    ratio = ratio / ratio.mean()
    half = np.clip(np.sqrt(ratio), 1.0 / max_gain, max_gain)
    gains = np.stack([half, 1.0 / half])
    return gains / gains.mean(axis=1, keepdims=True)


def frame_intensity(frame_bgr: np.ndarray) -> np.ndarray:
    """(H, W) float32 R+G+B."""
    return frame_bgr.astype(np.float32).sum(axis=-1)


def skin_mask(frame_bgr: np.ndarray, skin: SkinSettings, gain_bgr: np.ndarray | None = None
              ) -> np.ndarray:
    """(H, W) bool: pixels whose chromatic (r, g) fall inside the skin box (paper 3.1).

    `gain_bgr` (3,) multiplies the channels first (`balance_gains`: the box then applies in the
    pair's common colour response). Pixels with R+G+B below `skin.min_intensity` are never
    skin: there the chromaticity is dominated by noise.
    """
    if gain_bgr is not None:
        frame_bgr = frame_bgr.astype(np.float32) * np.asarray(gain_bgr, np.float32)
    r, g, c = chromaticity(frame_bgr)
    return ((r >= skin.r_min) & (r <= skin.r_max) & (g >= skin.g_min) & (g <= skin.g_max)
            & (c >= skin.min_intensity))


@dataclass(frozen=True)
class SkinBlobs:
    """Coherent skin blobs of one image, labelled on a grid downsampled by `downsample`."""

    mask: np.ndarray          # (H, W) bool full-resolution skin mask
    labels: np.ndarray        # (h, w) int32 coarse labels, 0 = no blob, b + 1 = blob b
    downsample: int
    areas_px: np.ndarray      # (B,) float64 full-resolution skin pixels of each blob
    centroids_px: np.ndarray  # (B, 2) float64 full-resolution centre of mass (u, v)
    bboxes_px: np.ndarray     # (B, 4) int64 x0, y0, x1, y1 (exclusive), full resolution
    elongation: np.ndarray    # (B,) float64 ratio of principal axes, >= 1
    fill: np.ndarray          # (B,) float64 area / area of the moment ellipse, ~1 for an ellipse
    intensity: np.ndarray     # (H, W) float32 R+G+B of the image, for the refinement
    skin_cells: np.ndarray    # (h, w) bool coarse cells that were skin before any opening

    def __post_init__(self) -> None:
        for name in ("mask", "labels", "areas_px", "centroids_px", "bboxes_px", "elongation",
                     "fill", "intensity", "skin_cells"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.areas_px)


def _coarse(mask: np.ndarray, factor: int, min_cell_fill: float) -> np.ndarray:
    h, w = mask.shape
    hc, wc = -(-h // factor), -(-w // factor)
    padded = np.zeros((hc * factor, wc * factor), np.float32)
    padded[:h, :w] = mask
    frac = padded.reshape(hc, factor, wc, factor).mean(axis=(1, 3))
    return frac >= min_cell_fill


def _connected_components(binary: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """8-connected labels of a bool image: (count without background, labels, stats)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8),
                                                           connectivity=8, ltype=cv2.CV_32S)
    return n - 1, labels, stats[1:]


# See `find_blobs`: at downsample 4 and 8 the cross is 3x3 cells.
_OPEN_PX = 4.0


def find_blobs(mask: np.ndarray, *, downsample: int, min_cell_fill: float = 0.5,
               open_cells: bool = False, intensity: np.ndarray | None = None) -> SkinBlobs:
    """Label skin blobs on the mask shrunk by `downsample` (a cell is skin when at least
    `min_cell_fill` of its pixels are), then measure each at full resolution.

    `intensity` (H, W) is R+G+B of the image (for `refine_centroid`); all ones if not given.
    """
    f = int(downsample)
    coarse = skin_cells = _coarse(mask, f, min_cell_fill)
    if open_cells:
        # A morphological opening with a cross on the coarse grid: single cells and diagonal
        # chains (a skin-coloured check or stripe of a shirt, noise) go, a face or hand stays.
        # A component the opening erases completely (a small, far hand) comes back whole. The
        # cross spans about `_OPEN_PX` full-resolution px either side whatever the downsample:
        # on a finer grid a 3x3 cross keeps a shirt's 3 px stripes, which join face and hand.
        r = max(1, int(round(_OPEN_PX / f)))
        cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (2 * r + 1, 2 * r + 1))
        opened = cv2.morphologyEx(coarse.astype(np.uint8), cv2.MORPH_OPEN, cross).astype(bool)
        n0, lab0, _ = _connected_components(coarse)
        survived = np.zeros(n0 + 1, bool)
        survived[np.unique(lab0[opened])] = True
        survived[0] = True  # label 0 is "no skin"
        coarse = opened | ~survived[lab0]
    n, labels, stats = _connected_components(coarse)
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    lab = labels[ys // f, xs // f]
    keep = lab > 0
    ys, xs, lab = ys[keep].astype(np.float64), xs[keep].astype(np.float64), lab[keep] - 1
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.bincount(lab, xs, minlength=n) / cnt
        my = np.bincount(lab, ys, minlength=n) / cnt
        dx, dy = xs - mx[lab], ys - my[lab]
        sxx = np.bincount(lab, dx * dx, minlength=n) / cnt + 1.0 / 12.0  # a pixel has extent
        syy = np.bincount(lab, dy * dy, minlength=n) / cnt + 1.0 / 12.0
        sxy = np.bincount(lab, dx * dy, minlength=n) / cnt
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4.0 - det, 0.0))
    l1, l2 = tr / 2.0 + disc, np.maximum(tr / 2.0 - disc, 1e-9)
    with np.errstate(invalid="ignore", divide="ignore"):
        elong = np.sqrt(l1 / l2)
        # A uniform ellipse with semi-axes a, b has moment eigenvalues a^2/4, b^2/4.
        fill = cnt / (4.0 * np.pi * np.sqrt(l1 * l2))
    x0, y0 = stats[:, cv2.CC_STAT_LEFT] * f, stats[:, cv2.CC_STAT_TOP] * f
    x1 = np.minimum((stats[:, cv2.CC_STAT_LEFT] + stats[:, cv2.CC_STAT_WIDTH]) * f, w)
    y1 = np.minimum((stats[:, cv2.CC_STAT_TOP] + stats[:, cv2.CC_STAT_HEIGHT]) * f, h)
    empty = cnt == 0
    if intensity is None:
        intensity = np.ones(mask.shape, np.float32)
    return SkinBlobs(mask, labels, f, cnt, np.stack([mx, my], axis=-1).reshape(n, 2),
                     np.stack([x0, y0, x1, y1], axis=-1).astype(np.int64).reshape(n, 4),
                     np.where(empty, np.inf, elong), np.where(empty, 0.0, fill),
                     intensity.astype(np.float32, copy=False), skin_cells)


def shape_fits(blobs: SkinBlobs, shape: BlobShape) -> np.ndarray:
    """(B,) bool: blobs whose full-resolution area, elongation and fill fit `shape`."""
    return ((blobs.areas_px >= shape.min_area_px) & (blobs.areas_px <= shape.max_area_px)
            & (blobs.elongation <= shape.max_elongation) & (blobs.fill >= shape.min_fill))


@dataclass(frozen=True)
class BlobPart:
    """One blob's full-resolution pixels (see `blob_pixels`) and what is measured from them."""

    xs: np.ndarray          # (N,) int64
    ys: np.ndarray          # (N,) int64
    uv_px: np.ndarray       # (2,) centre of mass
    area_px: float
    extent_px: np.ndarray   # (4,) float64 u0, v0, u1, v1 (inclusive)


def measure_part(blobs: SkinBlobs, index: int, *, min_relative_intensity: float = 0.0
                 ) -> BlobPart:
    """The pixels of blob `index` in its window, gathered once, with their centre of mass, area
    and extent; without any (all too dark), the coarse blob's centroid, area and box."""
    xs, ys = blob_pixels(blobs, index, min_relative_intensity=min_relative_intensity)
    if ys.size == 0:
        x0, y0, x1, y1 = blobs.bboxes_px[index]
        return BlobPart(xs, ys, blobs.centroids_px[index].copy(), float(blobs.areas_px[index]),
                        np.array([x0, y0, x1 - 1, y1 - 1], np.float64))
    return BlobPart(xs, ys, np.array([xs.mean(), ys.mean()]), float(ys.size),
                    np.array([xs.min(), ys.min(), xs.max(), ys.max()], np.float64))


def refine_centroid(blobs: SkinBlobs, index: int, *, min_relative_intensity: float = 0.0
                    ) -> tuple[np.ndarray, float]:
    """Centre of mass (2,) px and area px of blob `index` at full resolution in its window
    (see `blob_pixels`)."""
    part = measure_part(blobs, index, min_relative_intensity=min_relative_intensity)
    return part.uv_px, part.area_px


def hand_outline_centre(xs: np.ndarray, ys: np.ndarray, foreground: np.ndarray, *,
                        min_true_edge: float = 0.4) -> np.ndarray | None:
    """(2,) the centre of the ellipse fitted to a hand blob's own outline, or None (see
    `hand_outline`)."""
    fit = hand_outline(xs, ys, foreground, min_true_edge=min_true_edge)
    return None if fit is None else fit[0]


def hand_outline(xs: np.ndarray, ys: np.ndarray, foreground: np.ndarray, *,
                 min_true_edge: float = 0.4) -> tuple[np.ndarray, float] | None:
    """((2,) centre, area px) of the ellipse fitted to a hand blob's own outline, or None.

    Two things take pixels from a hand blob, differently in each view, and so move its centre
    of mass by a different amount in each: the sleeve (or the image border) hiding its wrist
    end, and the strip of bare wrist the sleeve leaves, which the blob takes in. Across a stereo
    pair a few pixels of that become centimetres in depth. The outline tells them apart: where
    the blob meets the background, its edge is the hand's own; where it meets other foreground
    (the sleeve, the arm) or the image border, the edge is an occluder's. The hand is the blob's
    thick end: an opening with a disc of half its largest inscribed radius drops a thinner wrist
    strip. An ellipse fitted to the own-edge points of what remains has the hand's centre.

    `foreground` (H, W) bool is the silhouette before masking. None when less than
    `min_true_edge` of the outline is the hand's own (a hand in front of the torso: nothing
    tells the sleeve from the body behind), for too few pixels, or for an implausible fit.
    """
    if xs.size < 30:
        return None
    h_img, w_img = foreground.shape
    span = max(xs.max() - xs.min(), ys.max() - ys.min()) + 1
    pad = 3 + int(span) // 2   # room for the part of the hand under the sleeve
    x0, y0 = int(xs.min()) - pad, int(ys.min()) - pad
    w, h = int(xs.max()) + pad + 1 - x0, int(ys.max()) + pad + 1 - y0
    blob = np.zeros((h, w), np.uint8)
    blob[ys - y0, xs - x0] = 1
    blob = cv2.morphologyEx(blob, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    radius = float(cv2.distanceTransform(blob, cv2.DIST_L2, 3).max())
    k = 2 * int(round(0.5 * radius)) + 1
    if k >= 3:
        hand = cv2.morphologyEx(blob, cv2.MORPH_OPEN,
                                cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        n, lab, stats, _ = cv2.connectedComponentsWithStats(hand, connectivity=8)
        if n < 2:
            return None
        hand = (lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    else:
        hand = blob
    contours, _ = cv2.findContours(hand, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    edge = max(contours, key=len).reshape(-1, 2) + [x0, y0]  # (N, 2) x, y image px
    # The foreground around the window that is not this blob: occluders (and the body).
    gx0, gy0 = max(x0, 0), max(y0, 0)
    gx1, gy1 = min(x0 + w, w_img), min(y0 + h, h_img)
    other = np.ones((h, w), np.uint8)  # outside the image counts as an occluder
    other[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] = foreground[gy0:gy1, gx0:gx1]
    other &= 1 - blob
    seen = other | blob   # foreground: the hand, or something that may hide it
    other = cv2.dilate(other, np.ones((5, 5), np.uint8))
    own = other[edge[:, 1] - y0, edge[:, 0] - x0] == 0
    if own.mean() < min_true_edge or own.sum() < 12:
        return None
    (cx, cy), (d1, d2), angle = cv2.fitEllipseAMS(edge[own].astype(np.float32))
    if not (np.isfinite(cx) and np.isfinite(cy) and np.isfinite(d1) and np.isfinite(d2)) \
            or max(d1, d2) > 2.5 * span or min(d1, d2) < 2:
        return None
    # A fit to a few arcs can go anywhere (a sleeve's skin-coloured checks joined to the blob
    # give it edges of their own): the ellipse must hold the hand and lie on foreground.
    fitted = np.zeros((h, w), np.uint8)
    cv2.ellipse(fitted, ((cx - x0, cy - y0), (d1, d2), angle), 1, thickness=-1)
    area = int(fitted.sum())
    if area == 0 or (fitted & hand).sum() < 0.85 * hand.sum() \
            or (fitted & seen).sum() < 0.9 * area:
        return None
    return np.array([cx, cy]), float(area)


def blob_cells_of(blobs: SkinBlobs, index: int, *, grow: int = 0) -> np.ndarray:
    """(H, W) bool: the full-resolution area of blob `index`'s coarse cells, grown by `grow`
    cells."""
    cells = (blobs.labels == index + 1).astype(np.uint8)
    if grow > 0:
        cells = cv2.dilate(cells, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    f = blobs.downsample
    h, w = blobs.mask.shape
    return np.repeat(np.repeat(cells.astype(bool), f, axis=0), f, axis=1)[:h, :w]


def blob_pixels(blobs: SkinBlobs, index: int, *, min_relative_intensity: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution skin pixels (xs, ys) (N,) int64 of blob `index` in its window.

    The window is the blob's box grown by one coarse cell; it takes the skin pixels of the
    blob's cells and of the empty cells around them (the blob's ragged edge, which the coarse
    grid dropped), never those of another blob. Pixels darker than `min_relative_intensity`
    times the blob's median R+G+B are left out: dark hair has the chromaticity of skin, and
    only its darkness relative to the face tells it apart.
    """
    f = blobs.downsample
    h, w = blobs.mask.shape
    x0, y0, x1, y1 = (int(v) for v in blobs.bboxes_px[index])
    cx0, cy0 = max(x0 // f - 1, 0), max(y0 // f - 1, 0)
    cx1 = min(-(-x1 // f) + 1, blobs.labels.shape[1])
    cy1 = min(-(-y1 // f) + 1, blobs.labels.shape[0])
    lab = blobs.labels[cy0:cy1, cx0:cx1]
    own = (lab == index + 1).astype(np.uint8)
    # Empty neighbours include cells the opening removed: the corners of a face go with them.
    grown = cv2.dilate(own, np.ones((3, 3), np.uint8)).astype(bool) & ((lab == 0) | (own > 0))
    cells = np.repeat(np.repeat(grown, f, axis=0), f, axis=1)
    fy0, fx0 = cy0 * f, cx0 * f
    fy1, fx1 = min(cy1 * f, h), min(cx1 * f, w)
    sel = cells[: fy1 - fy0, : fx1 - fx0] & blobs.mask[fy0:fy1, fx0:fx1]
    if min_relative_intensity > 0 and sel.any():
        lum = blobs.intensity[fy0:fy1, fx0:fx1]
        sel &= lum >= min_relative_intensity * float(np.median(lum[sel]))
    ys, xs = np.nonzero(sel)
    return xs.astype(np.int64) + fx0, ys.astype(np.int64) + fy0


def complete_cut_centre(uv_px: np.ndarray, extent_px: np.ndarray, other_uv_px: np.ndarray,
                        other_extent_px: np.ndarray, image_size_px: tuple[int, int]
                        ) -> np.ndarray:
    """(2,) centre of a blob the image border cuts, from the same blob whole in the other view.

    The centroid of what is left inside the image lies off the object's centre, towards the
    inside; across a stereo pair that becomes a depth error of decimetres. The edge of the blob
    away from the border is a true edge of the object (a hand's wrist at the cuff), and the
    other view shows how far the centre lies from that edge. The offset is taken as it is: a
    stereo pair sees the object from about the same distance with about the same focal length
    (scaling it by the extents across the cut was worse: the cut narrows the blob too). An axis
    cut on both sides, or where the cut blob is no shorter than the other view's, keeps the
    centroid.

    Cut on the same side in both views (a hand below the bottom of both images), neither view
    has the centre; the two centroids would then lie on different points of the hand, and the
    pair would not triangulate (8-11 px of reprojection error). The view that sees less of it
    takes the other's offset from the inner edge: both then name the same point of the hand, a
    little inside its centre. An axis cut on opposite sides in the two views keeps both.
    """
    w, h = image_size_px
    out = np.array(uv_px, np.float64)
    size = (w, h)
    for a in range(2):
        lo, hi = extent_px[a] <= 0, extent_px[a + 2] >= size[a] - 1
        other_lo, other_hi = other_extent_px[a] <= 0, other_extent_px[a + 2] >= size[a] - 1
        if lo == hi or ((other_lo or other_hi) and (other_lo, other_hi) != (lo, hi)):
            continue
        if extent_px[a + 2] - extent_px[a] >= other_extent_px[a + 2] - other_extent_px[a]:
            # As long as the whole one: the border took nothing (the blob only touches it), or
            # the blob has taken in something else (skin-coloured checks of the sleeve).
            continue
        if hi:
            out[a] = extent_px[a] + (other_uv_px[a] - other_extent_px[a])
        else:
            out[a] = extent_px[a + 2] - (other_extent_px[a + 2] - other_uv_px[a])
    return out


# ---------------------------------------------------------------------------- prediction


@dataclass(frozen=True)
class Track2D:
    """One blob in one camera: its last observations and the misses since the last one."""

    frames: tuple[int, ...] = ()                    # up to three, oldest first
    uv_px: tuple[tuple[float, float], ...] = ()     # matching (u, v) centres
    misses: int = 0

    def predict(self, frame: int) -> np.ndarray | None:
        """Predicted (u, v) at `frame`: second order through the last three observations
        (constant acceleration), lower order with fewer; None when there is nothing to go by."""
        if not self.frames:
            return None
        t = np.array(self.frames, dtype=np.float64)
        p = np.array(self.uv_px, dtype=np.float64)
        if frame - t[-1] > 2:
            return p[-1]  # after a gap, extrapolating a stale velocity overshoots
        # Lagrange polynomial through the observations, evaluated at `frame`.
        out = np.zeros(2)
        for i in range(len(t)):
            wgt = 1.0
            for j in range(len(t)):
                if j != i:
                    wgt *= (frame - t[j]) / (t[i] - t[j])
            out += wgt * p[i]
        return out

    def observed(self, frame: int, uv_px: np.ndarray) -> Track2D:
        frames = (*self.frames, int(frame))[-3:]
        uv = (*self.uv_px, (float(uv_px[0]), float(uv_px[1])))[-3:]
        return Track2D(frames, uv, 0)

    def missed(self, *, forget_after: int) -> Track2D:
        """One more miss; after `forget_after` misses the track starts afresh (whole image)."""
        if self.misses + 1 >= forget_after:
            return Track2D()
        return Track2D(self.frames, self.uv_px, self.misses + 1)


def search_window(track: Track2D, frame: int, image_size_px: tuple[int, int], *,
                  margin_px: float, growth: float) -> tuple[np.ndarray | None, float]:
    """Predicted centre and window half-size (px) for a track; (None, inf) = the whole image.

    The half-size grows by `growth` per miss; once it covers the image the search is global.
    """
    centre = track.predict(frame)
    if centre is None:
        return None, np.inf
    half = margin_px * growth ** track.misses
    if half >= max(image_size_px):
        return None, np.inf
    return centre, half


def in_window(blobs: SkinBlobs, centre: np.ndarray | None, half_px: float) -> np.ndarray:
    """(B,) bool: blobs whose box meets the square window (all when there is no window)."""
    if centre is None:
        return np.ones(len(blobs), dtype=bool)
    b = blobs.bboxes_px
    return ((b[:, 0] <= centre[0] + half_px) & (b[:, 2] >= centre[0] - half_px)
            & (b[:, 1] <= centre[1] + half_px) & (b[:, 3] >= centre[1] - half_px))


# ---------------------------------------------------------------------------- silhouette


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


def background_difference(frame_bgr: np.ndarray, background_bgr: np.ndarray) -> np.ndarray:
    """(H, W) float32 max over channels of |frame - gain * background|, grey levels, after the
    global brightness gain is undone."""
    gain = brightness_gain(frame_bgr, background_bgr).astype(np.float32)
    diff = np.abs(frame_bgr.astype(np.float32) - background_bgr.astype(np.float32) * gain)
    return diff.max(axis=-1)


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


# ---------------------------------------------------------------------------- body template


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
    # (known, hi, lo) of the crops' median, kept with them (`_template_bounds`); None when empty.
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _template_bounds(crops: tuple[np.ndarray, ...]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the crops' per-pixel median is known, and its 3x3 maximum and minimum (what a
    pixel may be and not have changed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # pixels no crop has seen
        ref = np.nanmedian(np.stack(crops), axis=0)
    known = np.isfinite(ref)
    k = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(np.where(known, ref, 0.0).astype(np.float32), k)
    lo = cv2.erode(np.where(known, ref, 255.0).astype(np.float32), k)
    return known, hi, lo


def _head_relative_crop(grey_half: np.ndarray, anchor_px: np.ndarray,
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
    every `stride` frames) of the area around the body, placed relative to the projected head
    point. The arm moves and covers any one torso pixel for a small part of the time, so the
    median is the torso. A pixel darker or brighter by more than `threshold` grey levels than
    every template pixel in its 3x3 neighbourhood (half resolution: a pixel's sway and a check
    pattern's edge are not change) is something in front of the body. Until `min_crops` crops
    are kept the answer is None (nothing known). Returns the (H, W) bool change mask within
    `body_area`, and the template for the next frame.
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
    crop = _head_relative_crop(_grey_half(frame_bgr), anchor_px, box)
    change = template_changes(crop, anchor_px, body_area, replace(template, box_px=box),
                              threshold=threshold, min_crops=min_crops)
    age = template.age + 1
    crops, bounds = template.crops, template.bounds
    if age >= stride or not crops:
        # The median changes only with the crops: it is worked out here, once per crop kept.
        crops, age = (*crops, crop)[-history:], 0
        bounds = _template_bounds(crops) if len(crops) >= min_crops else None
    return change, BodyTemplate(box, crops, age, bounds)


def _grey_half(frame_bgr: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, (grey.shape[1] // 2, grey.shape[0] // 2),
                      interpolation=cv2.INTER_AREA).astype(np.float32)


def template_changes(crop: np.ndarray, anchor_px: np.ndarray, area: np.ndarray,
                     template: BodyTemplate, *, threshold: float, min_crops: int
                     ) -> np.ndarray | None:
    """(H, W) bool: where the head-relative `crop` (`_head_relative_crop` of the template's box
    at `anchor_px`) differs from the template (see `body_changes`), within `area`; None until
    the template holds `min_crops` crops. The template is not changed."""
    change = None
    if len(template.crops) >= min_crops and template.box_px is not None:
        box = template.box_px
        known, hi, lo = template.bounds or _template_bounds(template.crops)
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


# ---------------------------------------------------------------------------- identification


@dataclass(frozen=True)
class ViewResult:
    """What one camera saw of the head and hand in one frame."""

    head_px: np.ndarray         # (2,) float64 (u, v), NaN if not found
    head_area_px: float         # NaN if not found
    hand_px: np.ndarray         # (2,) float64
    hand_area_px: float
    head_blob: int = -1         # blob index, -1 = none
    hand_blob: int = -1

    @property
    def status(self) -> str:
        if not np.all(np.isfinite(self.head_px)):
            return STATUS_NO_HEAD
        if not np.all(np.isfinite(self.hand_px)):
            return STATUS_NO_HAND
        return STATUS_OK


@dataclass(frozen=True)
class FaceShape:
    """Where a whole face's skin lay in one view: a mask placed relative to the projected head
    point, so that it moves with the head."""

    mask: np.ndarray        # (h, w) bool
    offset_px: np.ndarray   # (2,) int64: the mask's top-left corner minus the head point

    def __post_init__(self) -> None:
        object.__setattr__(self, "mask", _frozen(self.mask))
        object.__setattr__(self, "offset_px", _frozen(np.asarray(self.offset_px, np.int64)))


def face_shape(xs: np.ndarray, ys: np.ndarray, anchor_px: np.ndarray) -> FaceShape:
    """The `FaceShape` of a face's pixels (xs, ys) with the head point at `anchor_px`."""
    x0, y0 = int(xs.min()), int(ys.min())
    mask = np.zeros((int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1), bool)
    mask[ys - y0, xs - x0] = True
    a = np.round(np.asarray(anchor_px, float)).astype(np.int64)
    return FaceShape(mask, np.array([x0, y0]) - a)


def face_shape_mask(shape: FaceShape, anchor_px: np.ndarray, image_size_px: tuple[int, int],
                    *, margin_px: int) -> np.ndarray:
    """(H, W) bool: `shape` placed at the head point `anchor_px`, grown by `margin_px`."""
    w_img, h_img = image_size_px
    out = np.zeros((h_img, w_img), bool)
    if not np.all(np.isfinite(anchor_px)):
        return out
    m = margin_px
    grown = cv2.dilate(np.pad(shape.mask, m).astype(np.uint8),
                       cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1)))
    x0, y0 = np.round(np.asarray(anchor_px, float)).astype(np.int64) + shape.offset_px - m
    h, w = grown.shape
    gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x0 + w, w_img), min(y0 + h, h_img)
    if gx1 > gx0 and gy1 > gy0:
        out[gy0:gy1, gx0:gx1] = grown[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] > 0
    return out


@dataclass(frozen=True)
class SegmentState:
    """What `segment_frame` carries from one frame to the next (`SegmentState()` to start)."""

    head: tuple[Track2D, Track2D] = (Track2D(), Track2D())
    hand: tuple[Track2D, Track2D] = (Track2D(), Track2D())
    head_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # last head seen
    head_frame: int = -1   # the frame of `head_mm`
    # Per camera (r_min, r_max, g_min, g_max) learnt from the subject's face, None = the default.
    skin_boxes: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    # Per camera the learnt look of the head/torso area (see `body_changes`).
    body_templates: tuple[BodyTemplate, BodyTemplate] = (BodyTemplate(), BodyTemplate())
    # Per camera the face's area (px) in the last frames where the two views agreed on it, and
    # the head point and frame of the last such frame (see `one_view_face`).
    head_areas: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    agreed_head_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    agreed_frame: int = -1
    disagreed: int = 0   # frames in a row with a face in both views that did not agree
    headless: int = 0    # frames in a row without a head pair (see `_BOX_RESET_MISSES`)
    # Per camera the hand's area (px) in the last frames it was a blob of its own.
    hand_areas: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    # Per camera where the face's skin lay in the last frame the views agreed on it.
    face_shapes: tuple[FaceShape | None, FaceShape | None] = (None, None)


# The face-area history: its length, how much of it is needed, and how old (frames) the last
# agreed head point may be to stand in for a view.
_AREA_HISTORY = 15
_AREA_MIN_HISTORY = 5
_AGREED_MAX_AGE = 30


def faces_agree(area_left_px: float, area_right_px: float, head_mm: np.ndarray,
                rig: StereoRig, *, tolerance: float) -> bool:
    """Do the two views' face areas agree with one face at `head_mm`? Each camera sees it at an
    area proportional to fx * fy / depth^2; a face half hidden by the arm, or merged with the
    hand, in one view breaks that proportion by more than `tolerance` (a fraction)."""
    scale = []
    for cam in CAMERAS:
        camera = rig.camera(cam)
        z = float(camera.depth_mm(head_mm))
        scale.append(camera.K[0, 0] * camera.K[1, 1] / max(z, 1.0) ** 2)
    ratio = (area_left_px / area_right_px) / (scale[0] / scale[1])
    return bool(abs(np.log(ratio)) <= np.log1p(tolerance))


def point_on_ray_near(camera, uv_px: np.ndarray, near_mm: np.ndarray) -> np.ndarray:
    """(3,) the point of the viewing ray of pixel `uv_px` (distorted) closest to `near_mm`."""
    xy = geometry.undistort_pixels(np.asarray(uv_px, np.float64)[None], camera.K, camera.dist)[0]
    d = camera.R_cam_from_world.T @ np.array([xy[0], xy[1], 1.0])
    o = camera.centre_world_mm
    return o + d * float(np.dot(near_mm - o, d) / np.dot(d, d))


def off_usual(area_px: float, history: tuple[float, ...]) -> float | None:
    """|log(area / median of `history`)|: how far an area is off its usual size; None while
    `history` is shorter than `_AREA_MIN_HISTORY`."""
    if len(history) < _AREA_MIN_HISTORY:
        return None
    return abs(float(np.log(area_px / float(np.median(history)))))


def one_view_face(areas_px: tuple[float, float], history: tuple[tuple[float, ...], ...],
                  *, tolerance: float) -> int | None:
    """Which view's face is not whole (0 left, 1 right), or None: the one whose area is off its
    own recent median by more than half `tolerance` (and twice as much as the other's) while
    the other's is within half of it."""
    dev = [off_usual(a, h) for a, h in zip(areas_px, history, strict=True)]
    if None in dev:
        return None
    for c in (0, 1):
        if dev[c] > np.log1p(tolerance / 2) and dev[1 - c] <= np.log1p(tolerance / 2) \
                and dev[c] > 2 * dev[1 - c]:
            return c
    return None


def remember_face(state: SegmentState, agreed: bool | None, areas_px: tuple[float, float],
                  head_mm: np.ndarray, frame: int) -> SegmentState:
    """`state` with the face memory updated after a frame: an agreed face (`agreed` True) adds
    its areas to each view's history and becomes the last agreed head; a face in both views
    that did not agree (False) counts one more frame of disagreement (None: no face in both,
    the count starts again). After more than `_AGREED_MAX_AGE` disagreeing frames in a row the
    histories are learnt again: longer than the last agreed head may stand in for the face,
    the usual areas were learnt from faces that were not whole (a session that starts with
    the hand at the face), or the face has changed."""
    if agreed:
        areas = tuple((*h, float(a))[-_AREA_HISTORY:]
                      for h, a in zip(state.head_areas, areas_px, strict=True))
        return replace(state, head_areas=(areas[0], areas[1]),
                       agreed_head_mm=np.asarray(head_mm, float), agreed_frame=frame,
                       disagreed=0)
    disagreed = 0 if agreed is None else state.disagreed + 1
    if disagreed > _AGREED_MAX_AGE:
        return replace(state, head_areas=((), ()), disagreed=0)
    return replace(state, disagreed=disagreed)


def faces_off_usual(areas_px: tuple[float, float], history: tuple[tuple[float, ...], ...],
                    *, tolerance: float) -> bool:
    """Is either view's face area off its own recent median by more than `tolerance` (a
    fraction)? False while a history is shorter than `_AREA_MIN_HISTORY`."""
    dev = [off_usual(a, h) for a, h in zip(areas_px, history, strict=True)]
    return None not in dev and max(dev) > np.log1p(tolerance)


@dataclass(frozen=True)
class FrameSegmentation:
    """The outcome of one stereo pair."""

    views: tuple[ViewResult, ViewResult]               # (left, right)
    head_mm: np.ndarray                                # (3,) float64 triangulated, NaN if none
    hand_mm: np.ndarray                                # (3,) float64
    silhouettes: tuple[np.ndarray, np.ndarray]         # (H, W) uint8 each, SIL_* values
    rois: tuple[tuple[int, int, int, int], ...]        # (x0, y0, x1, y1) per camera
    blobs: tuple[SkinBlobs, SkinBlobs]
    windows: tuple[tuple, ...]                         # ((centre|None, half) head, hand) per cam


def _pair_grid(cand_l: np.ndarray, cand_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.meshgrid(cand_l, cand_r, indexing="ij")
    return i.ravel(), j.ravel()


def _torso_support(head_mm: np.ndarray, subject: Subject, rig: StereoRig,
                   fg: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(N,) fraction of foreground at sample points of the torso's front, both views, for N
    head hypotheses; NaN where no sample falls in an image."""
    torso = subject.torso
    rx, _rz = torso.radii_mm
    gx, gy = np.meshgrid(np.linspace(-0.6, 0.6, 5) * rx,
                         np.linspace(-0.4, 0.3, 5) * torso.height_mm)
    centre = np.asarray(head_mm)[:, None, :] + np.asarray(torso.centre_from_head_mm)
    # Points on the front half of the ellipse (towards the camera: -z).
    z = -torso.radii_mm[1] * np.sqrt(np.clip(1.0 - (gx.ravel() / rx) ** 2, 0.0, 1.0))
    offsets = np.stack([gx.ravel(), gy.ravel(), z], axis=-1)
    pts = centre + offsets  # (N, M, 3)
    hits = np.zeros(pts.shape[:2])
    seen = np.zeros(pts.shape[:2])
    for cam, mask in zip(CAMERAS, fg, strict=True):
        uv = rig.camera(cam).project(pts)
        h, w = mask.shape
        ok = np.all(np.isfinite(uv), axis=-1)
        ui = np.where(ok, np.round(np.nan_to_num(uv[..., 0])), -1).astype(int)
        vi = np.where(ok, np.round(np.nan_to_num(uv[..., 1])), -1).astype(int)
        inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        hits += np.where(inside, mask[np.clip(vi, 0, h - 1), np.clip(ui, 0, w - 1)], 0.0)
        seen += inside
    with np.errstate(invalid="ignore", divide="ignore"):
        return hits.sum(axis=1) / seen.sum(axis=1)


# How far (mm) from the last agreed head a head pair may be for the cost of one search window,
# and how far it may be at all (a head moves little within `_AGREED_MAX_AGE` frames).
_HEAD_PRIOR_MM = 100.0
_HEAD_GATE_MM = 250.0
# ... once the two views have agreed on the head in this many frames.
_PRIOR_MIN_AGREED = 10
# Before that, the last head seen is the prior for this many frames.
_LAST_HEAD_MAX_AGE = 5


def _window_cost(uv: np.ndarray, window: tuple[np.ndarray | None, float]) -> np.ndarray:
    centre, half = window
    if centre is None:
        return np.zeros(len(uv))
    return np.linalg.norm(uv - centre, axis=-1) / half


def _choose_head(blobs: tuple[SkinBlobs, SkinBlobs], windows, rig: StereoRig,
                 fg: tuple[np.ndarray, np.ndarray], seg: SegmentSettings, subject: Subject,
                 prior_mm: np.ndarray | None = None) -> tuple[int, int, np.ndarray]:
    """(left blob, right blob, 3-D point) of the head, (-1, -1, NaN) if none.

    `prior_mm` is where the head was last seen for sure (an agreed head, recent): a person's
    head moves little, a hand raised above it moves a lot, so each pair pays its distance from
    there in units of `_HEAD_PRIOR_MM` on top of the search windows' cost, and no pair farther
    than `_HEAD_GATE_MM` is a head. Without a pair, a face in one view whose ray passes within
    `_HEAD_PRIOR_MM` of the prior is the head, at the point of that ray nearest the prior
    (`_one_view_head`): the other view's face is hidden by the hand, or merged with it.
    """
    has_prior = prior_mm is not None and np.all(np.isfinite(prior_mm))
    found = _head_pair(blobs, windows, rig, fg, seg, subject, prior_mm if has_prior else None)
    if found[0] < 0 and has_prior:
        return _one_view_head(blobs, rig, seg, prior_mm)
    return found


def _one_view_head(blobs: tuple[SkinBlobs, SkinBlobs], rig: StereoRig, seg: SegmentSettings,
                   prior_mm: np.ndarray) -> tuple[int, int, np.ndarray]:
    """(left blob or -1, right blob or -1, 3-D point) of a head seen in one view only, near
    `prior_mm`; (-1, -1, NaN) if no face-shaped blob's ray passes within `_HEAD_PRIOR_MM`."""
    best = (np.inf, -1, -1, np.full(3, np.nan))
    for c, (cam, b) in enumerate(zip(CAMERAS, blobs, strict=True)):
        camera = rig.camera(cam)
        for k in np.flatnonzero(shape_fits(b, seg.head)):
            X = point_on_ray_near(camera, b.centroids_px[k], prior_mm)
            d = float(np.linalg.norm(X - prior_mm))
            if d <= _HEAD_PRIOR_MM and d < best[0]:
                best = (d, int(k) if c == 0 else -1, int(k) if c == 1 else -1, X)
    return best[1], best[2], best[3]


def _head_pair(blobs: tuple[SkinBlobs, SkinBlobs], windows, rig: StereoRig,
               fg: tuple[np.ndarray, np.ndarray], seg: SegmentSettings, subject: Subject,
               prior_mm: np.ndarray | None) -> tuple[int, int, np.ndarray]:
    cands = [np.flatnonzero(shape_fits(b, seg.head) & in_window(b, *win))
             for b, win in zip(blobs, windows, strict=True)]
    if not all(len(c) for c in cands):
        return -1, -1, np.full(3, np.nan)
    i, j = _pair_grid(*cands)
    uv_l, uv_r = blobs[0].centroids_px[i], blobs[1].centroids_px[j]
    tri = triangulation.triangulate(uv_l, uv_r, rig, refine=False)
    support = _torso_support(tri.points_mm, subject, rig, fg)
    ok = (tri.reproj_px <= seg.pair_max_reproj_px) & (tri.points_mm[:, 2] > 0) \
        & (support >= seg.min_torso_support)
    if prior_mm is not None:
        away = np.linalg.norm(tri.points_mm - prior_mm, axis=-1)
        ok &= away <= _HEAD_GATE_MM
    if not ok.any():
        return -1, -1, np.full(3, np.nan)
    tracked = windows[0][0] is not None or windows[1][0] is not None
    if tracked:
        cost = _window_cost(uv_l, windows[0]) + _window_cost(uv_r, windows[1])
    else:
        # Acquisition: the larger, upper blob (paper 3.1), well supported by a torso below.
        area = blobs[0].areas_px[i] + blobs[1].areas_px[j]
        h = blobs[0].mask.shape[0]
        cost = -area / area.max() * (1.5 - (uv_l[:, 1] + uv_r[:, 1]) / (2 * h)) - support
    if prior_mm is not None:
        cost = cost + away / _HEAD_PRIOR_MM
    cost = np.where(ok, cost, np.inf)
    k = int(np.argmin(cost))
    return int(i[k]), int(j[k]), tri.points_mm[k]


def _choose_hand(blobs: tuple[SkinBlobs, SkinBlobs], windows, exclude: tuple[int, int],
                 rig: StereoRig, shoulder_mm: np.ndarray, seg: SegmentSettings,
                 subject: Subject) -> tuple[int, int]:
    """(left blob, right blob) of the hand, (-1, -1) if none: a hand-shaped pair that
    triangulates, within arm's reach of a shoulder in `shoulder_mm` ((3,) or (k, 3): where
    the head might be, each row a shoulder; NaN rows are none), nearest the search windows,
    or the largest without them."""
    cands = []
    for b, win, ex in zip(blobs, windows, exclude, strict=True):
        sel = shape_fits(b, seg.hand) & in_window(b, *win)
        if ex >= 0:
            sel[ex] = False
        cands.append(np.flatnonzero(sel))
    shoulders = np.asarray(shoulder_mm, np.float64).reshape(-1, 3)
    shoulders = shoulders[np.all(np.isfinite(shoulders), axis=1)]
    if not all(len(c) for c in cands) or not len(shoulders):
        return -1, -1
    i, j = _pair_grid(*cands)
    uv_l, uv_r = blobs[0].centroids_px[i], blobs[1].centroids_px[j]
    tri = triangulation.triangulate(uv_l, uv_r, rig, refine=False)
    reach = np.linalg.norm(tri.points_mm[:, None] - shoulders[None], axis=-1).min(axis=1)
    ok = (tri.reproj_px <= seg.pair_max_reproj_px) & (tri.points_mm[:, 2] > 0) \
        & (reach <= subject.upper_arm_mm + subject.forearm_mm + seg.reach_tolerance_mm)
    if not ok.any():
        return -1, -1
    tracked = windows[0][0] is not None or windows[1][0] is not None
    cost = (_window_cost(uv_l, windows[0]) + _window_cost(uv_r, windows[1])) if tracked else \
        -(blobs[0].areas_px[i] + blobs[1].areas_px[j])
    k = int(np.argmin(np.where(ok, cost, np.inf)))
    return int(i[k]), int(j[k])


@dataclass(frozen=True)
class Background:
    """The empty scene of one camera and where it is already skin-coloured."""

    bgr: np.ndarray    # (H, W, 3) uint8
    skin: np.ndarray   # (H, W) bool: skin-coloured patches of the room (wooden panels, posters)
    gain_bgr: np.ndarray = field(default_factory=lambda: np.ones(3))  # (3,) see balance_gains

    def __post_init__(self) -> None:
        object.__setattr__(self, "bgr", _frozen(self.bgr))
        object.__setattr__(self, "skin", _frozen(self.skin))
        object.__setattr__(self, "gain_bgr", _frozen(np.asarray(self.gain_bgr, np.float64)))


def prepare_background(background_bgr: np.ndarray, skin: SkinSettings,
                       gain_bgr: np.ndarray | None = None) -> Background:
    """A `Background` for `segment_frame`: the image, its channel gains and its own skin mask
    (in the same balanced colours as the frames will be)."""
    gain = np.ones(3) if gain_bgr is None else np.asarray(gain_bgr, np.float64)
    return Background(background_bgr, skin_mask(background_bgr, skin, gain), gain)


def prepare_backgrounds(backgrounds_bgr: tuple[np.ndarray, np.ndarray], seg: SegmentSettings
                        ) -> tuple[Background, Background]:
    """Both cameras' `Background`s; with `segment.skin.balance_cameras` each gets the gains
    that bring the pair to a common colour response (`balance_gains`)."""
    if seg.skin.balance_cameras:
        gains = balance_gains(backgrounds_bgr, max_gain=seg.skin.balance_max_gain,
                              min_intensity=seg.skin.min_intensity)
    else:
        gains = np.ones((2, 3))
    left, right = (prepare_background(b, seg.skin, g)
                   for b, g in zip(backgrounds_bgr, gains, strict=True))
    return left, right


# The body template: crops kept, one every this many frames, and how many before it is used.
_TEMPLATE_HISTORY = 15
_TEMPLATE_STRIDE = 3
_TEMPLATE_MIN_CROPS = 5

# Weight of the newest face in the learnt skin box (the rest is the box learnt so far).
_FACE_BOX_WEIGHT = 0.3
# An edge of the skin box moves out only where it cuts off more than this share of the face,
# and only where it takes in less than this share of the subject's clothes.
_FACE_CUT_FRACTION = 0.1
_CLOTHES_MAX_FRACTION = 0.02
# Where more than this share of the clothes is skin-coloured, an edge moves in to the face's
# `_FACE_KEEP_PERCENTILE` (less `_NARROW_MARGIN`) if that halves the share.
_CLOTHES_NARROW_FRACTION = 0.05
_FACE_KEEP_PERCENTILE = 5.0
_NARROW_MARGIN = 0.005
# A learnt box goes back to the default after this many frames in a row without a head pair: a
# box that let something else join the face (clothes, a panel) must not keep it lost for good.
_BOX_RESET_MISSES = 15


def box_settings(skin: SkinSettings, box: np.ndarray | None) -> SkinSettings:
    """`skin` with its chromaticity box replaced by `box` (r_min, r_max, g_min, g_max)."""
    if box is None:
        return skin
    r0, r1, g0, g1 = (float(v) for v in box)
    return replace(skin, r_min=r0, r_max=r1, g_min=g0, g_max=g1)


def body_part_mask(head_mm: np.ndarray, subject: Subject, camera,
                   image_size_px: tuple[int, int], part: str, *, margin_px: float = 0.0
                   ) -> np.ndarray:
    """(H, W) bool: one projected part of the body model, "torso" or "head", grown by
    `margin_px`."""
    outline = body_outline_points(head_mm, subject)[("torso", "head").index(part)]
    return _parts_mask([outline], camera, image_size_px, margin_px)


def face_skin_box(frame_bgr: np.ndarray, gain_bgr: np.ndarray, bbox_px: np.ndarray,
                  changed: np.ndarray, skin: SkinSettings, clothes: np.ndarray | None = None
                  ) -> np.ndarray | None:
    """(4,) r_min, r_max, g_min, g_max fitted to the subject's own face, or None.

    The face is the head blob's box; its pixels are those that changed from the background,
    are bright enough (`min_intensity`, and `min_relative_intensity` x their median: not hair)
    and whose balanced chromaticity lies within the default box widened by
    `skin.adapt_max_widening` on every side. The fitted box is their 5th..95th percentiles grown
    by `skin.adapt_margin`. An edge of the default box moves out to that only where it cuts off
    more than `_FACE_CUT_FRACTION` of the face's pixels, and never beyond the widened box. Pale
    or dark skin near an edge of the default box is then all skin; elsewhere the box stays the
    default (narrowing it to the face cost the head's centre its shaded rim, and widening an edge
    for a face's few outliers let neighbouring skin-coloured pixels join the face).

    `clothes` (H, W) bool marks pixels of the subject's clothes (the torso below the face: its
    collar is in the face's box too). An edge never moves out where that would make more than
    `_CLOTHES_MAX_FRACTION` of them skin: a maroon shirt lies just beyond g_min, and the shaded
    chin or the collar in the face's box would otherwise take the box out to it, the shirt would
    join the face, and the head would be lost. Where more than `_CLOTHES_NARROW_FRACTION` of
    the clothes lie inside the box (skin-coloured stripes), an edge moves in to the face's
    `_FACE_KEEP_PERCENTILE` where that halves their share.
    """
    x0, y0, x1, y1 = (int(v) for v in bbox_px)
    if x1 <= x0 or y1 <= y0:
        return None
    patch = frame_bgr[y0:y1, x0:x1].astype(np.float32) * np.asarray(gain_bgr, np.float32)
    r, g, c = chromaticity(patch)
    w = skin.adapt_max_widening
    lim = np.array([skin.r_min - w, skin.r_max + w, skin.g_min - w, skin.g_max + w])
    sel = ((r >= lim[0]) & (r <= lim[1]) & (g >= lim[2]) & (g <= lim[3])
           & (c >= skin.min_intensity) & changed[y0:y1, x0:x1])
    if sel.sum() < 50:
        return None
    sel &= c >= skin.min_relative_intensity * float(np.median(c[sel]))
    if sel.sum() < 50:
        return None
    rs, gs = r[sel], g[sel]
    m, cut = skin.adapt_margin, _FACE_CUT_FRACTION
    default = np.array([skin.r_min, skin.r_max, skin.g_min, skin.g_max], np.float64)
    out = default.copy()
    for k, (v, lo) in enumerate(((rs, True), (rs, False), (gs, True), (gs, False))):
        edge = out[k]
        if lo and np.mean(v < edge) > cut:
            out[k] = max(float(np.percentile(v, 5.0)) - m, lim[k])
        elif not lo and np.mean(v > edge) > cut:
            out[k] = min(float(np.percentile(v, 95.0)) + m, lim[k])
    cloth = None if clothes is None else \
        _clothes_colours(frame_bgr, gain_bgr, clothes, skin.min_intensity)
    if cloth is None:
        return out
    for k in np.flatnonzero(out != default):
        trial = default.copy()
        trial[k] = out[k]
        if _in_box(*cloth, trial).mean() > _CLOTHES_MAX_FRACTION:
            out[k] = default[k]
    # Clothes of skin colour (a shirt's pink stripes): an edge moves in towards the face where
    # that takes most of the clothes out and leaves the face whole.
    worn = _in_box(*cloth, out).mean()
    if worn > _CLOTHES_NARROW_FRACTION:
        q = _FACE_KEEP_PERCENTILE
        for k, (v, lo) in enumerate(((rs, True), (rs, False), (gs, True), (gs, False))):
            edge = float(np.percentile(v, q if lo else 100.0 - q))
            edge = edge - _NARROW_MARGIN if lo else edge + _NARROW_MARGIN
            if (edge <= out[k]) if lo else (edge >= out[k]):
                continue
            trial = out.copy()
            trial[k] = edge
            if _in_box(*cloth, trial).mean() < 0.5 * worn:
                out, worn = trial, _in_box(*cloth, trial).mean()
    return out


def _in_box(r: np.ndarray, g: np.ndarray, box: np.ndarray) -> np.ndarray:
    return (r >= box[0]) & (r <= box[1]) & (g >= box[2]) & (g <= box[3])


def _clothes_colours(frame_bgr: np.ndarray, gain_bgr: np.ndarray, clothes: np.ndarray,
                     min_intensity: float, *, min_pixels: int = 200
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """Balanced chromaticities (r, g) of the bright enough `clothes` pixels (every other row and
    column: the shirt's colours, not its every pixel), or None for too few."""
    ys, xs = np.nonzero(clothes[::2, ::2])
    if ys.size < min_pixels:
        return None
    px = frame_bgr[2 * ys, 2 * xs].astype(np.float32) * np.asarray(gain_bgr, np.float32)
    r, g, c = chromaticity(px[None])
    keep = c[0] >= min_intensity
    return (r[0][keep], g[0][keep]) if keep.sum() >= min_pixels else None


# The face's area (the projected head) is grown by this many px when it is taken out.
_FACE_MARGIN_PX = 6


# A hand found off the face must have an area within this factor of its recent median.
_HAND_AREA_FACTOR = 1.5


def _usual_area(area_px: float, history: tuple[float, ...]) -> bool:
    """Is `area_px` within `_HAND_AREA_FACTOR` of the median of `history` (of at least
    `_AREA_MIN_HISTORY` areas)?"""
    dev = off_usual(area_px, history)
    return dev is not None and dev <= np.log(_HAND_AREA_FACTOR)


def _whole_hand(blobs: SkinBlobs, index: int, history: tuple[float, ...],
                foreground: np.ndarray, seg: SegmentSettings) -> bool:
    """Is blob `index` a whole hand: of its usual area, or with an outline (`hand_outline`,
    the edge against the face left out) of that area?"""
    if _usual_area(float(blobs.areas_px[index]), history):
        return True
    if seg.hand_centre != "outline":
        return False
    part = measure_part(blobs, index, min_relative_intensity=seg.skin.min_relative_intensity)
    fit = hand_outline(part.xs, part.ys, foreground)
    return fit is not None and _usual_area(fit[1], history)


def blobs_off_the_face(blobs: tuple[SkinBlobs, SkinBlobs], frames_bgr: tuple[np.ndarray, ...],
                       head_mm: np.ndarray, templates: tuple[BodyTemplate, BodyTemplate],
                       rig: StereoRig, seg: SegmentSettings, subject: Subject,
                       faces: tuple[FaceShape | None, FaceShape | None] = (None, None)
                       ) -> tuple[SkinBlobs, SkinBlobs] | None:
    """Each view's skin blobs with the face taken out; None until both body templates are known.

    A hand in front of the face, or touching it, is one skin blob with it. The face is the
    skin of the projected head (grown by `_FACE_MARGIN_PX`) that looks as the body template has
    it; a hand over it has changed it (`template_changes`). Where a view's `faces` shape is
    known (the face's skin when it was last whole), the face is also within that shape grown
    by `_FACE_MARGIN_PX`: a hand beside the face, inside the head's outline but off its skin,
    stays whole. What is left of the skin mask is labelled again: the hand, and whatever skin
    is not the face.
    """
    out = []
    size = rig.image_size_px
    for c, cam in enumerate(CAMERAS):
        template = templates[c]
        if template.box_px is None or len(template.crops) < _TEMPLATE_MIN_CROPS:
            return None
        camera = rig.camera(cam)
        anchor = camera.project(np.asarray(head_mm, float)[None])[0]
        face = body_part_mask(head_mm, subject, camera, size, "head", margin_px=_FACE_MARGIN_PX)
        if faces[c] is not None:
            face &= face_shape_mask(faces[c], anchor, size, margin_px=_FACE_MARGIN_PX)
        crop = _head_relative_crop(_grey_half(frames_bgr[c]), anchor, template.box_px)
        change = template_changes(crop, anchor, face, template,
                                  threshold=seg.body_change_threshold,
                                  min_crops=_TEMPLATE_MIN_CROPS)
        if change is None:
            return None
        out.append(find_blobs(blobs[c].mask & ~(face & ~change), downsample=seg.downsample,
                              min_cell_fill=seg.min_cell_fill, open_cells=seg.open_cells,
                              intensity=blobs[c].intensity))
    return out[0], out[1]


def _head_projected(views: list[ViewResult], head_mm: np.ndarray, rig: StereoRig,
                    cameras: tuple[int, ...]) -> list[ViewResult]:
    """`views` with the head centre of the given cameras (0 left, 1 right) replaced by the
    projection of `head_mm`."""
    out = list(views)
    for c in cameras:
        out[c] = replace(out[c], head_px=rig.camera(CAMERAS[c]).project(head_mm[None])[0])
    return out


def subject_skin(frame_skin: np.ndarray, background: Background, changed: np.ndarray
                 ) -> np.ndarray:
    """Skin of the subject: skin pixels of the frame, less those that were skin-coloured in the
    empty room and have not `changed` (a hand next to a wooden panel is then not one blob with
    it). Skin where the room was not skin-coloured is kept even if background subtraction
    missed it.

    `changed` should be a difference from the background at the camera's noise level, not the
    silhouette's threshold: a hand in front of a panel of its own colour differs from it only
    by its shading, often by less than the silhouette threshold."""
    return frame_skin & ~(background.skin & ~changed)


def segment_frame(frame: int, frames_bgr: tuple[np.ndarray, np.ndarray],
                  backgrounds: tuple[Background, Background], rig: StereoRig,
                  state: SegmentState, *, settings: SegmentSettings, subject: Subject
                  ) -> tuple[FrameSegmentation, SegmentState]:
    """Segment one stereo pair: head and hand blobs, their 3-D points, arm silhouettes.

    Parameters
    ----------
    frame : int
        Frame index (the predictors' clock).
    frames_bgr : ((H, W, 3) uint8, (H, W, 3) uint8)
        The pair (left, right).
    backgrounds : (Background, Background)
        The empty scene of each camera (`prepare_background`).
    rig : StereoRig
        The calibration.
    state : SegmentState
        What the previous frame left; `SegmentState()` for the first.
    settings, subject
        `Settings.segment` and `Settings.subject`.

    Returns
    -------
    (FrameSegmentation, SegmentState)
        The frame's outcome (NaN for what was not found) and the state for the next frame.
    """
    seg = settings
    size = rig.image_size_px
    diffs = tuple(background_difference(f, b.bgr)
                  for f, b in zip(frames_bgr, backgrounds, strict=True))
    fg = tuple(foreground_mask(f, b.bgr, threshold=seg.background_threshold,
                               closing_kernel_px=seg.closing_kernel_px, difference=d)
               for f, b, d in zip(frames_bgr, backgrounds, diffs, strict=True))
    skins = tuple(box_settings(seg.skin, box) for box in state.skin_boxes)
    # With a learnt box the room's own skin-coloured patches are those of that box.
    backgrounds = tuple(b if box is None else replace(b, skin=skin_mask(b.bgr, sk, b.gain_bgr))
                        for b, box, sk in zip(backgrounds, state.skin_boxes, skins, strict=True))
    blobs = tuple(find_blobs(subject_skin(skin_mask(f, sk, b.gain_bgr), b,
                                          d > seg.skin_change_threshold),
                             downsample=seg.downsample, min_cell_fill=seg.min_cell_fill,
                             open_cells=seg.open_cells,
                             intensity=frame_intensity(f))
                  for f, b, d, sk in zip(frames_bgr, backgrounds, diffs, skins, strict=True))
    kw = dict(margin_px=seg.search_margin_px, growth=seg.search_growth)
    head_win = tuple(search_window(t, frame, size, **kw) for t in state.head)
    hand_win = tuple(search_window(t, frame, size, **kw) for t in state.hand)

    recent = state.agreed_frame >= 0 and frame - state.agreed_frame <= _AGREED_MAX_AGE
    # The last agreed head is a prior once it has been agreed on for a while: a session that
    # starts with the hand at the face may agree on the hand for a few frames.
    settled = recent and min(len(h) for h in state.head_areas) >= _PRIOR_MIN_AGREED
    if settled:
        prior = state.agreed_head_mm
    elif state.head_frame >= 0 and frame - state.head_frame <= _LAST_HEAD_MAX_AGE:
        prior = state.head_mm
    else:
        prior = None
    hi, hj, head_mm = _choose_head(blobs, head_win, rig, fg, seg, subject, prior)
    head_idx = (hi, hj)
    ref_head = head_mm if np.all(np.isfinite(head_mm)) else state.head_mm
    # The head pair's centres may be off where the hand meets the face (the view checks below
    # correct them): a hand within reach of the last agreed head's shoulder is in reach too.
    shoulder = np.array([body.shoulder_from_head(ref_head, subject),
                         body.shoulder_from_head(state.agreed_head_mm, subject) if recent
                         else np.full(3, np.nan)])
    di, dj = _choose_hand(blobs, hand_win, head_idx, rig, shoulder, seg, subject)
    hand_blobs = blobs
    if min(di, dj) < 0 and seg.hand_on_face and seg.body_template \
            and np.all(np.isfinite(head_mm)):
        off_face = blobs_off_the_face(blobs, frames_bgr, state.agreed_head_mm if settled
                                      else head_mm, state.body_templates, rig, seg, subject,
                                      state.face_shapes)
        if off_face is not None:
            si, sj = _choose_hand(off_face, hand_win, (-1, -1), rig, shoulder, seg, subject)
            # Only a whole hand: a piece of it, or one with pieces of the face, is no hand;
            # a hand partly hidden by the face is whole where its own outline is.
            if min(si, sj) >= 0 and all(
                    _whole_hand(b, k, h, f, seg)
                    for b, k, h, f in zip(off_face, (si, sj), state.hand_areas, fg,
                                          strict=True)):
                hand_blobs, di, dj = off_face, si, sj
    hand_idx = (di, dj)

    views, head_px, hand_px = [], [], []
    rel = seg.skin.min_relative_intensity
    # Each chosen blob's pixels, gathered once: (head, hand) per view, None where not chosen.
    parts = [tuple(measure_part(b[c], idx[c], min_relative_intensity=rel)
                   if idx[c] >= 0 else None
                   for b, idx in ((blobs, head_idx), (hand_blobs, hand_idx))) for c in range(2)]
    for c in range(2):
        head_part, hand_part = parts[c]
        h_uv, h_area = (head_part.uv_px, head_part.area_px) if head_part else \
            (np.full(2, np.nan), np.nan)
        d_uv, d_area = (hand_part.uv_px, hand_part.area_px) if hand_part else \
            (np.full(2, np.nan), np.nan)
        if hand_part and seg.hand_centre == "outline":
            fit = hand_outline_centre(hand_part.xs, hand_part.ys, fg[c])
            d_uv = d_uv if fit is None else fit
        views.append(ViewResult(h_uv, h_area, d_uv, d_area, head_idx[c], hand_idx[c]))
    for k, idx in ((0, head_idx), (1, hand_idx)):
        if min(idx) < 0:
            continue
        ext = [parts[c][k].extent_px for c in range(2)]
        uv = [views[c].head_px if k == 0 else views[c].hand_px for c in range(2)]
        for c in range(2):
            fixed = complete_cut_centre(uv[c], ext[c], uv[1 - c], ext[1 - c], size)
            views[c] = replace(views[c], **{("head_px", "hand_px")[k]: fixed})
    measured = list(views)   # what the blob predictors follow: the images, not a fix
    face_held = hand_blobs is not blobs and settled
    if face_held:
        # The hand was one blob with the face: the blob's centre is not the face's. A head moves
        # little; it is held where the two views last agreed on it.
        head_mm = np.asarray(state.agreed_head_mm, float)
        views = _head_projected(views, head_mm, rig, (0, 1))
    elif min(head_idx) < 0 <= max(head_idx):
        # A head seen in one view (`_one_view_head`): on that view's ray through the refined
        # centre, nearest the prior; the other view's centre is its projection.
        seen = 1 - head_idx.index(-1)
        head_mm = point_on_ray_near(rig.camera(CAMERAS[seen]), views[seen].head_px, prior)
        views = _head_projected(views, head_mm, rig, (1 - seen,))
    agreed = None
    if seg.head_view_check and min(head_idx) >= 0 and not face_held:
        areas = (views[0].head_area_px, views[1].head_area_px)
        ref = state.agreed_head_mm if recent else head_mm
        # Agreeing (and so becoming the reference) takes both faces within half the tolerance
        # of their usual areas: an arm sliding over a face takes its area down step by step.
        tol = seg.head_area_tolerance
        usual = all(dev is None or dev <= np.log1p(tol / 2)
                    for dev in map(off_usual, areas, state.head_areas))
        agreed = bool(usual and np.all(np.isfinite(ref))
                      and faces_agree(*areas, ref, rig, tolerance=tol / 2))
        off = None if agreed or not recent else \
            one_view_face(areas, state.head_areas, tolerance=tol)
        if off is not None:
            # A face half hidden by the arm (or merged with the hand) in one view: its centre
            # there is not the face's. The other view's ray, at the last agreed head, is.
            good = 1 - off
            X = point_on_ray_near(rig.camera(CAMERAS[good]), views[good].head_px,
                                  state.agreed_head_mm)
            views = _head_projected(views, X, rig, (off,))
        elif not agreed and settled and faces_off_usual(areas, state.head_areas, tolerance=tol):
            # Both faces, or one with nothing to borrow from, off their usual areas: merged
            # with the hand or hidden by the arm. Neither centre is the face's: hold the head.
            views = _head_projected(views, np.asarray(state.agreed_head_mm, float), rig, (0, 1))
    for v in views:
        head_px.append(v.head_px)
        hand_px.append(v.hand_px)
    tri = triangulation.triangulate(np.array([head_px[0], hand_px[0]]),
                                    np.array([head_px[1], hand_px[1]]), rig, refine=False)
    head_mm, hand_mm = tri.points_mm[0], tri.points_mm[1]

    forget = seg.forget_after_misses
    new_head = tuple(t.observed(frame, v.head_px) if v.head_blob >= 0 else t.missed(
        forget_after=forget) for t, v in zip(state.head, measured, strict=True))
    new_hand = tuple(t.observed(frame, v.hand_px) if v.hand_blob >= 0 else t.missed(
        forget_after=forget) for t, v in zip(state.hand, views, strict=True))
    boxes = list(state.skin_boxes)
    headless = 0 if min(head_idx) >= 0 else state.headless + 1
    if headless >= _BOX_RESET_MISSES:
        boxes = [None, None]
    if seg.skin.adapt_to_face and min(head_idx) >= 0 and np.all(np.isfinite(head_mm)):
        # A head both views agree on, on a torso: its colours are the subject's skin.
        for c in range(2):
            changed = diffs[c] > seg.skin_change_threshold
            # Clothes: the torso, less the hand in front of it (and its border).
            clothes = body_part_mask(head_mm, subject, rig.camera(CAMERAS[c]), size, "torso") \
                & changed
            if hand_idx[c] >= 0:
                clothes &= ~blob_cells_of(hand_blobs[c], hand_idx[c], grow=1)
            fit = face_skin_box(frames_bgr[c], backgrounds[c].gain_bgr,
                                blobs[c].bboxes_px[head_idx[c]], changed, seg.skin, clothes)
            if fit is not None:
                boxes[c] = fit if boxes[c] is None else \
                    (1.0 - _FACE_BOX_WEIGHT) * boxes[c] + _FACE_BOX_WEIGHT * fit
    sils, rois, templates = [], [], list(state.body_templates)
    for c, cam in enumerate(CAMERAS):
        if np.all(np.isfinite(head_mm)):
            camera = rig.camera(cam)
            roi = arm_roi(body.shoulder_from_head(head_mm, subject), hand_mm, subject, camera,
                          size, margin_mm=seg.roi_margin_mm)
            area = body_area_mask(head_mm, subject, camera, size,
                                  margin_px=seg.body_mask_margin_px)
            sil = arm_silhouette(fg[c], area, roi)
            if seg.body_template:
                anchor = camera.project(head_mm[None])[0]
                change, templates[c] = body_changes(
                    frames_bgr[c], anchor, area, templates[c],
                    threshold=seg.body_change_threshold, history=_TEMPLATE_HISTORY,
                    stride=_TEMPLATE_STRIDE, min_crops=_TEMPLATE_MIN_CROPS)
                if change is not None:
                    sil[change & (sil == SIL_BODY)] = SIL_ARM_ON_BODY
            sils.append(sil)
        else:
            # Without a head there is no shoulder and no body model: nothing is called arm.
            roi = (0, 0, 0, 0)
            sils.append(np.zeros(fg[c].shape, np.uint8))
        rois.append(roi)
    hand_areas = state.hand_areas
    if hand_blobs is blobs and min(hand_idx) >= 0:
        hand_areas = tuple((*h, float(v.hand_area_px))[-_AREA_HISTORY:]
                           for h, v in zip(state.hand_areas, views, strict=True))
    memory = remember_face(state, agreed, (views[0].head_area_px, views[1].head_area_px),
                           head_mm, frame)
    if agreed:
        shapes = tuple(face_shape(parts[c][0].xs, parts[c][0].ys,
                                  rig.camera(CAMERAS[c]).project(head_mm[None])[0])
                       if parts[c][0] is not None and parts[c][0].xs.size else state.face_shapes[c]
                       for c in range(2))
        memory = replace(memory, face_shapes=(shapes[0], shapes[1]))
    new_state = replace(memory, head=new_head, hand=new_hand,
                        head_mm=head_mm if np.all(np.isfinite(head_mm)) else state.head_mm,
                        head_frame=frame if np.all(np.isfinite(head_mm)) else state.head_frame,
                        skin_boxes=(boxes[0], boxes[1]),
                        body_templates=(templates[0], templates[1]), headless=headless,
                        hand_areas=hand_areas)
    windows = tuple((head_win[c], hand_win[c]) for c in range(2))
    result = FrameSegmentation((views[0], views[1]), head_mm, hand_mm, (sils[0], sils[1]),
                               tuple(rois), (blobs[0], blobs[1]), windows)
    return result, new_state



# ---------------------------------------------------------------------------- debug picture

_SIL_COLOURS = np.array([[0, 0, 0], [255, 255, 255], [200, 120, 60], [80, 220, 255]],
                        np.uint8)  # BGR


def _label_colours(n: int) -> np.ndarray:
    rng = np.random.default_rng(12345)
    colours = rng.integers(60, 256, (n + 1, 3)).astype(np.uint8)
    colours[0] = 0
    return colours


def debug_picture(frames_bgr: tuple[np.ndarray, np.ndarray], result: FrameSegmentation, *,
                  settings: SegmentSettings) -> np.ndarray:
    """One BGR picture: rows = skin mask, labelled blobs with head (+) and hand (x) and the search
    windows, arm silhouette (white arm, blue head/torso area, green ROI); columns = left, right."""
    tiles = []
    for c, cam in enumerate(CAMERAS):
        blobs, view = result.blobs[c], result.views[c]
        h, w = blobs.mask.shape
        skin = np.where(blobs.mask[..., None], frames_bgr[c], np.uint8(0)).astype(np.uint8)
        f = blobs.downsample
        lab = np.repeat(np.repeat(blobs.labels, f, axis=0), f, axis=1)[:h, :w]
        labelled = _label_colours(len(blobs))[lab]
        labelled = (0.6 * labelled + 0.4 * frames_bgr[c]).astype(np.uint8)
        for b in range(len(blobs)):
            x0, y0, x1, y1 = (int(v) for v in blobs.bboxes_px[b])
            kind = ("head" if shape_fits(blobs, settings.head)[b] else "") + \
                ("hand" if shape_fits(blobs, settings.hand)[b] else "")
            colour = (0, 255, 255) if kind else (90, 90, 90)
            cv2.rectangle(labelled, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
        for (centre, half), colour in zip(result.windows[c], ((0, 0, 255), (0, 255, 0)),
                                          strict=True):
            if centre is not None and np.isfinite(half):
                p0 = tuple(int(v) for v in np.round(centre - half))
                p1 = tuple(int(v) for v in np.round(centre + half))
                cv2.rectangle(labelled, p0, p1, colour, 1, lineType=cv2.LINE_4)
        for uv, marker, colour in ((view.head_px, cv2.MARKER_CROSS, (0, 0, 255)),
                                   (view.hand_px, cv2.MARKER_TILTED_CROSS, (0, 255, 0))):
            if np.all(np.isfinite(uv)):
                cv2.drawMarker(labelled, (int(round(uv[0])), int(round(uv[1]))), colour,
                               marker, 18, 2)
        sil = _SIL_COLOURS[result.silhouettes[c]]
        x0, y0, x1, y1 = result.rois[c]
        if x1 > x0 and y1 > y0:
            cv2.rectangle(sil, (x0, y0), (x1 - 1, y1 - 1), (0, 200, 0), 1)
        for tile, title in ((skin, "skin"), (labelled, f"blobs: {view.status}"),
                            (sil, "silhouette")):
            cv2.putText(tile, f"{cam} {title}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 255, 255), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([skin, labelled, sil], axis=0))
    return np.concatenate(tiles, axis=1)


# ---------------------------------------------------------------------------- blobs.csv

BLOBS_COLUMNS = ("frame", "camera", "head_u_px", "head_v_px", "head_area_px", "hand_u_px",
                 "hand_v_px", "hand_area_px", "status")


def _csv_field(v: float, fmt: str = "{:.3f}") -> str:
    return "" if not np.isfinite(v) else fmt.format(v)


def blobs_csv_line(frame: int, camera: str, view: ViewResult) -> str:
    """One row of blobs.csv (NaN -> empty field), newline included."""
    fields = [str(int(frame)), camera, _csv_field(view.head_px[0]), _csv_field(view.head_px[1]),
              _csv_field(view.head_area_px, "{:.0f}"), _csv_field(view.hand_px[0]),
              _csv_field(view.hand_px[1]), _csv_field(view.hand_area_px, "{:.0f}"),
              view.status]
    return ",".join(fields) + "\n"


def parse_blobs_rows(lines, where: str):
    """Yield (frame, left ViewResult, right ViewResult) from the lines of blobs.csv (header
    first); rows come in left/right pairs. Raises `StageError` naming `where` and the line."""
    from armcap_cli.errors import StageError

    lines = iter(lines)
    header = next(lines, "").strip()
    if tuple(header.split(",")) != BLOBS_COLUMNS:
        raise StageError(f"{where}: header must be {','.join(BLOBS_COLUMNS)}; re-run "
                         "`armcap segment`")

    def number(text: str, line: int) -> float:
        try:
            return float(text) if text else np.nan
        except ValueError:
            raise StageError(f"{where}:{line}: {text!r} is not a number") from None

    pending: dict[str, ViewResult] = {}
    frame_of: int | None = None
    for line_no, line in enumerate(lines, start=2):
        parts = line.rstrip("\n").split(",")
        if parts == [""]:
            continue
        if len(parts) != len(BLOBS_COLUMNS) or parts[1] not in CAMERAS:
            raise StageError(f"{where}:{line_no}: expected {len(BLOBS_COLUMNS)} fields with "
                             "camera left or right")
        frame = int(number(parts[0], line_no))
        if frame_of is not None and frame != frame_of:
            raise StageError(f"{where}:{line_no}: frame {frame_of} has no row for both cameras")
        v = [number(p, line_no) for p in parts[2:8]]
        pending[parts[1]] = ViewResult(np.array(v[0:2]), v[2], np.array(v[3:5]), v[5])
        frame_of = frame
        if len(pending) == 2:
            yield frame, pending["left"], pending["right"]
            pending, frame_of = {}, None
    if pending:
        raise StageError(f"{where}: the last frame has a row for one camera only")
