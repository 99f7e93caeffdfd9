"""Skin blobs (paper 3.1): connected components of a skin mask on a downsampled grid, their shape
against a head or a hand, and each chosen blob measured at full resolution: its pixels, centre of
mass, the centre of a hand's own outline, and the centre of a blob cut by the image border."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from armcap_cli.arrays import frozen
from armcap_cli.config import BlobShape
from armcap_cli.skin_colour import chromaticity, frame_intensity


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
    image_bgr: np.ndarray     # (H, W, 3) uint8 the image, or (0, 0, 3) when not given

    def __post_init__(self) -> None:
        for name in ("mask", "labels", "areas_px", "centroids_px", "bboxes_px", "elongation",
                     "fill", "intensity", "image_bgr"):
            object.__setattr__(self, name, frozen(getattr(self, name)))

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
               open_cells: bool = False, intensity: np.ndarray | None = None,
               image_bgr: np.ndarray | None = None) -> SkinBlobs:
    """Label skin blobs on the mask shrunk by `downsample` (a cell is skin when at least
    `min_cell_fill` of its pixels are), then measure each at full resolution.

    `image_bgr` (H, W, 3) is the image, whose colours `blob_pixels` compares. `intensity`
    (H, W) is its R+G+B (for `refine_centroid`; pass it to reuse it): from `image_bgr` if not
    given, else all ones.
    """
    f = int(downsample)
    coarse = _coarse(mask, f, min_cell_fill)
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
    boxes = np.stack([stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP],
                      stats[:, cv2.CC_STAT_LEFT] + stats[:, cv2.CC_STAT_WIDTH],
                      stats[:, cv2.CC_STAT_TOP] + stats[:, cv2.CC_STAT_HEIGHT]], axis=-1)
    if intensity is None:
        intensity = np.ones(mask.shape, np.float32) if image_bgr is None \
            else frame_intensity(image_bgr)
    if image_bgr is None:
        image_bgr = np.zeros((0, 0, 3), np.uint8)
    return _measured(mask, labels, boxes.reshape(n, 4), f,
                     intensity.astype(np.float32, copy=False), image_bgr)


def _measured(mask: np.ndarray, labels: np.ndarray, boxes_cells: np.ndarray, f: int,
              intensity: np.ndarray, image_bgr: np.ndarray) -> SkinBlobs:
    """`SkinBlobs` of coarse `labels` (b + 1 = blob b) whose cells span `boxes_cells` (n, 4),
    measured on the full-resolution mask."""
    n = len(boxes_cells)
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
    box = boxes_cells
    x0, y0 = box[:, 0] * f, box[:, 1] * f
    x1, y1 = np.minimum(box[:, 2] * f, w), np.minimum(box[:, 3] * f, h)
    empty = cnt == 0
    return SkinBlobs(mask, labels, f, cnt, np.stack([mx, my], axis=-1).reshape(n, 2),
                     np.stack([x0, y0, x1, y1], axis=-1).astype(np.int64).reshape(n, 4),
                     np.where(empty, np.inf, elong), np.where(empty, 0.0, fill),
                     intensity, image_bgr)


def _cell_sums(px: np.ndarray, cells_shape: tuple[int, int], f: int) -> np.ndarray:
    """(hc, wc) int: how many of `px` (full resolution, from the cells' corner) each cell holds."""
    hc, wc = cells_shape
    padded = np.zeros((hc * f, wc * f), np.int32)
    padded[: px.shape[0], : px.shape[1]] = px
    return padded.reshape(hc, f, wc, f).sum(axis=(1, 3))


def _cells_in_px(cells: np.ndarray, f: int, h: int, w: int) -> np.ndarray:
    """(h, w): each coarse cell of `cells` repeated over its f x f pixels, cropped to h x w."""
    return np.repeat(np.repeat(cells, f, axis=0), f, axis=1)[:h, :w]


def _window_rg(blobs: SkinBlobs, x0: int, y0: int, x1: int, y1: int) -> np.ndarray | None:
    """(2, y1 - y0, x1 - x0) chromaticity r, g of the blobs' image in the window, or None
    without an image."""
    if blobs.image_bgr.size == 0:
        return None
    return np.stack(chromaticity(blobs.image_bgr[y0:y1, x0:x1])[:2])


def _box_of(cells: np.ndarray) -> np.ndarray:
    """(4,) int64 x0, y0, x1, y1 (exclusive) of the True cells of `cells`."""
    ys, xs = np.nonzero(cells)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.int64)


# `split_thin_tails`: skin thinner than this share of a blob's own largest inscribed radius
# is a tail when it runs at least `_TAIL_MIN_LENGTH` of those radii, or runs at least one and is
# not of the rest's colour (`_REACH_MAX_CHROMA`). A shirt's skin-coloured stripe is 0.2-0.25 of
# a hand's radius and runs the length of the forearm, in pieces where the grid breaks it; an
# edge-on hand is as thick along its length, and its tapered ends and a real hand's fingers are
# shorter and of its colour. Bits of the outline shorter than a radius are never tails: their
# colour is the background's, mixed in (easy 1628 lost 3-10 % of its hands' pixels to them).
_TAIL_THICKNESS = 0.5
_TAIL_MIN_LENGTH = 3.0


def _thin_tails(skin: np.ndarray, cut_sides: tuple[bool, bool, bool, bool],
                rg: np.ndarray | None = None, *, keep_root: bool = False) -> np.ndarray:
    """(h, w) bool: the thin tails of the skin `skin` (h, w) bool (`split_thin_tails`).
    `cut_sides` (left, top, right, bottom): sides the image border cuts, where the skin is taken
    to go on (its inscribed radius is not the border's). `rg` (2, h, w): the chromaticity, or
    None to judge by length alone. `keep_root`: a tail's pixels within a quarter radius of the
    thick parts are not returned."""
    # Pinholes are closed first: a hand before a skin-coloured wall is speckled along its edge
    # (hard 1630), thin to the opening below but no tail.
    own = cv2.morphologyEx(skin.astype(np.uint8), cv2.MORPH_CLOSE,
                           cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))).astype(bool)
    if not own.any():
        return np.zeros(own.shape, bool)
    # Beyond a cut side all is skin, beyond the others none: distances are to the skin's edges
    # inside the image.
    pad = [max(own.shape) if c else 1 for c in cut_sides]
    grown = np.zeros((own.shape[0] + pad[1] + pad[3], own.shape[1] + pad[0] + pad[2]), np.uint8)
    for side, cut in enumerate(cut_sides):
        if cut:
            grown[(np.s_[:, :pad[0]], np.s_[:pad[1]], np.s_[:, -pad[2]:],
                   np.s_[-pad[3]:])[side]] = 1
    inside = np.s_[pad[1]:pad[1] + own.shape[0], pad[0]:pad[0] + own.shape[1]]
    grown[inside] = own
    radius = float(cv2.distanceTransform(grown, cv2.DIST_L2, 3)[inside][own].max())
    k = 2 * int(round(_TAIL_THICKNESS * radius)) + 1
    if k < 3:
        return np.zeros(own.shape, bool)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    core = cv2.morphologyEx(grown, cv2.MORPH_OPEN, disc)[inside].astype(bool)
    n, pieces, stats, _ = cv2.connectedComponentsWithStats((own & ~core).astype(np.uint8),
                                                           connectivity=8)
    # The rest's colour is that of its largest thick part.
    m, parts, part_stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8),
                                                               connectivity=8)
    if m > 2:
        core = parts == 1 + int(np.argmax(part_stats[1:, cv2.CC_STAT_AREA]))
    colour = None if rg is None or not core.any() else np.median(rg[:, core], axis=1)
    tails = np.zeros(n, bool)
    for p in range(1, n):
        if stats[p, cv2.CC_STAT_AREA] < k:
            continue
        on = pieces == p
        ys, xs = np.nonzero(on)
        cov = np.cov(np.stack([xs, ys]).astype(np.float64)) + np.eye(2) / 12.0
        # A bar of length L has variance L^2 / 12 along itself.
        length = float(np.sqrt(12.0 * np.linalg.eigvalsh(cov)[-1]))
        tails[p] = length >= _TAIL_MIN_LENGTH * radius or (
            colour is not None and length >= radius
            and np.abs(np.median(rg[:, on], axis=1) - colour).max() > _REACH_MAX_CHROMA)
    out = tails[pieces] & skin
    if keep_root:
        q = 2 * int(round(0.25 * radius)) + 1
        out &= ~cv2.dilate(core.astype(np.uint8),
                           cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (q, q))).astype(bool)
    return out


def split_thin_tails(blobs: SkinBlobs, indices) -> SkinBlobs:
    """`blobs` with the long thin tails of each blob in `indices` made blobs of their own.

    A shirt's skin-coloured stripe along the sleeve joins the hand where the grid is fine (at
    downsample 4 and 1 it is two or more cells wide and survives the opening): the joined blob
    is too long for a hand, or its centre and extent lie up the sleeve (easy 1634, 80 % of the
    hands at downsample 4). A tail is skin thinner than half the blob's largest inscribed radius
    (the opening with a disc of that radius removes it) that runs at least three such radii, or
    at least one and differs from the rest in chromaticity by more than `_REACH_MAX_CHROMA`.
    The coarse cells holding more of a tail's pixels than of the rest go to new blobs, one per
    8-connected group. Blob indices are kept; the tails come after them.
    """
    f = blobs.downsample
    h, w = blobs.mask.shape
    labels = blobs.labels.copy()
    boxes = [np.array([x0 // f, y0 // f, -(-x1 // f), -(-y1 // f)])
             for x0, y0, x1, y1 in blobs.bboxes_px]
    changed = False
    for i in indices:
        cx0, cy0, cx1, cy1 = (int(v) for v in boxes[i])
        x0, y0, x1, y1 = cx0 * f, cy0 * f, min(cx1 * f, w), min(cy1 * f, h)
        cells = labels[cy0:cy1, cx0:cx1] == i + 1
        own = _cells_in_px(cells, f, y1 - y0, x1 - x0) & blobs.mask[y0:y1, x0:x1]
        away = _thin_tails(own, (x0 <= 0, y0 <= 0, x1 >= w, y1 >= h),
                           _window_rg(blobs, x0, y0, x1, y1))
        if not away.any():
            continue
        moved = cells & (_cell_sums(away, cells.shape, f) > _cell_sums(own & ~away, cells.shape, f))
        if not moved.any() or moved.sum() == cells.sum():
            continue
        n_new, groups = cv2.connectedComponents(moved.astype(np.uint8), connectivity=8)
        window = labels[cy0:cy1, cx0:cx1]
        for g in range(1, n_new):
            boxes.append(_box_of(groups == g) + [cx0, cy0, cx0, cy0])
            window[groups == g] = len(boxes)
        boxes[i] = _box_of(window == i + 1) + [cx0, cy0, cx0, cy0]
        changed = True
    if not changed:
        return blobs
    return _measured(blobs.mask, labels, np.array(boxes, np.int64).reshape(-1, 4), f,
                     blobs.intensity, blobs.image_bgr)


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


def measure_part(blobs: SkinBlobs, index: int, *, min_relative_intensity: float = 0.0,
                 follow: bool = False, follow_thick: bool = False) -> BlobPart:
    """The pixels of blob `index` in its window, gathered once, with their centre of mass, area
    and extent; without any (all too dark), the coarse blob's centroid, area and box. `follow`,
    `follow_thick`: see `blob_pixels`."""
    xs, ys = blob_pixels(blobs, index, min_relative_intensity=min_relative_intensity,
                         follow=follow, follow_thick=follow_thick)
    if ys.size == 0:
        x0, y0, x1, y1 = blobs.bboxes_px[index]
        return BlobPart(xs, ys, blobs.centroids_px[index].copy(), float(blobs.areas_px[index]),
                        np.array([x0, y0, x1 - 1, y1 - 1], np.float64))
    return pixels_part(xs, ys)


def centre_below_hair(part: BlobPart, intensity: np.ndarray, *, darker_than: float,
                      min_rows: int = 3) -> np.ndarray:
    """(2,) centre of mass of a head blob's pixels less the band of hair on top of the face.

    Brown hair can have the chromaticity of skin and more than half its brightness, so the
    relative-intensity test keeps it, and the head's centre rises by half the band's height.
    Its place tells it apart: a band of rows at the top of the blob, each darker (by its median
    R+G+B) than `darker_than` x the blob's median. The band ends at the row of the upper half
    that has the most dark rows above it and the fewest bright ones (a stray bright first row,
    the hair's lit edge, does not end it); it must be `min_rows` rows or more. Shading within
    the face is gentler and runs across it, and light from above brightens the brow.
    """
    if part.ys.size == 0:
        return part.uv_px
    lum = intensity[part.ys, part.xs]
    rows = part.ys - part.ys.min()
    n_top = (int(rows.max()) + 1) // 2
    if n_top < min_rows:
        return part.uv_px
    median = float(np.median(lum))
    vote = np.zeros(n_top)
    for r in range(n_top):
        on_row = lum[rows == r]
        if on_row.size:
            vote[r] = 1.0 if float(np.median(on_row)) < darker_than * median else -1.0
    score = np.cumsum(vote)
    end = int(np.argmax(score))
    if score[end] < min_rows:
        return part.uv_px
    keep = rows > end
    return np.array([part.xs[keep].mean(), part.ys[keep].mean()])


def no_brighter_than(part: BlobPart, intensity: np.ndarray, times: float) -> BlobPart:
    """The part less its pixels brighter (R+G+B, `intensity`) than `times` x its median; the
    part itself where that leaves nothing out, or nothing.

    A pale wall of skin chromaticity behind the head is speckled with skin pixels wherever the
    camera's noise lifts it over the room's own mask, and at downsample 8 the head's coarse
    cells hold a ring of them around it, twice as bright as the face (hard 1733: the head 5 px
    high in both views, and the band of hair on top not found under them)."""
    if part.ys.size == 0:
        return part
    lum = intensity[part.ys, part.xs]
    keep = lum <= times * float(np.median(lum))
    if keep.all() or not keep.any():
        return part
    return pixels_part(part.xs[keep], part.ys[keep])


def pixels_part(xs: np.ndarray, ys: np.ndarray) -> BlobPart:
    """The `BlobPart` of a non-empty set of full-resolution pixels."""
    return BlobPart(xs, ys, np.array([xs.mean(), ys.mean()]), float(xs.size),
                    np.array([xs.min(), ys.min(), xs.max(), ys.max()], np.float64))


def _part_mask(part: BlobPart, pad: int = 0) -> tuple[np.ndarray, int, int]:
    """(mask, x0, y0): the part's pixels as a uint8 mask over their box, `pad` px around it."""
    x0, y0 = int(part.xs.min()) - pad, int(part.ys.min()) - pad
    mask = np.zeros((int(part.ys.max()) - y0 + 1 + pad, int(part.xs.max()) - x0 + 1 + pad),
                    np.uint8)
    mask[part.ys - y0, part.xs - x0] = 1
    return mask, x0, y0


def pieces(part: BlobPart) -> list[BlobPart]:
    """The 8-connected pieces of a part's pixels, the largest first; `[part]` itself when it is
    one piece (or has no pixels). The coarse grid joins what lies a cell apart: at downsample 4
    and 8, a hand that touches the subject's other hand is one blob with it, 2 px apart at full
    resolution (easy 1698's right view, frames 90-95)."""
    if part.xs.size == 0:
        return [part]
    mask, x0, y0 = _part_mask(part)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    if n <= 2:
        return [part]
    ids = labels[part.ys - y0, part.xs - x0]
    counts = np.bincount(ids, minlength=n)
    order = np.argsort(-counts[1:], kind="stable") + 1
    return [pixels_part(part.xs[ids == j], part.ys[ids == j]) for j in order]


# How far (px) beyond the disc's reach `thickest_piece` still takes a part's pixels: the tips of
# an ellipse more curved than the disc.
_NECK_SLACK_PX = 2.0


def thickest_piece(part: BlobPart) -> BlobPart:
    """The part cut at its necks: the largest piece of what a disc of half its largest
    inscribed radius fits in (an opening), with the pixels within
    `_NECK_SLACK_PX` of it; `part` itself when nothing is cut off. Two hands that touch are
    one piece joined by a neck a fifth as thick as the hand (easy 1698's right view, frames
    96-102: 8 px of a 44 px hand); the other hand may be thinner than the disc and vanish. It
    trims what the disc does not reach anywhere, not only necks: a square's corners, a thin
    ellipse's tips (a few per cent of the part), so it is one option among others, for the
    stereo check to choose (`segmentation._agreeing_pieces`)."""
    if part.xs.size == 0:
        return part
    mask, x0, y0 = _part_mask(part, pad=1)
    disc = _half_inscribed_disc(mask)
    # The discs' centres, one piece per part the disc fits through; each piece's discs are
    # what of the part it covers.
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cv2.erode(mask, disc),
                                                           connectivity=8)
    if n <= 1:
        return part
    centres = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    core = cv2.dilate(centres, disc) & mask
    near = cv2.distanceTransform(1 - core, cv2.DIST_L2, 3) <= _NECK_SLACK_PX
    keep = near[part.ys - y0, part.xs - x0]
    return part if keep.all() else pixels_part(part.xs[keep], part.ys[keep])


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


def blob_at(blobs: SkinBlobs, uv_px: np.ndarray) -> int:
    """Index of the blob whose coarse cell holds the full-resolution point `uv_px`; -1 where
    none does (no skin there, outside the image or not finite)."""
    uv = np.asarray(uv_px, np.float64)
    if not np.all(np.isfinite(uv)):
        return -1
    x, y = (np.floor(uv) // blobs.downsample).astype(np.int64)
    h, w = blobs.labels.shape
    return int(blobs.labels[y, x]) - 1 if 0 <= x < w and 0 <= y < h else -1


def blob_cells_of(blobs: SkinBlobs, index: int, *, grow: int = 0) -> np.ndarray:
    """(H, W) bool: the full-resolution area of blob `index`'s coarse cells, grown by `grow`
    cells."""
    cells = (blobs.labels == index + 1).astype(np.uint8)
    if grow > 0:
        cells = cv2.dilate(cells, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    f = blobs.downsample
    h, w = blobs.mask.shape
    return _cells_in_px(cells.astype(bool), f, h, w)


# How many coarse cells beyond a blob's ring of empty cells `blob_pixels` follows its skin: a
# face's or a cut hand's, and a hand's inside the image (an edge-on hand 60 px long keeps three
# of its columns of cells at downsample 8, and its fingertips lie three cells further out).
_REACH_CELLS = 2
_HAND_REACH_CELLS = 3


# A part followed beyond a cut blob's cells must have the blob's chromaticity within this: a
# bare forearm is 0.01 off its hand in r, a sleeve's mauve stripe 0.046.
_REACH_MAX_CHROMA = 0.02


def _half_inscribed_disc(own: np.ndarray, min_px: int = 1) -> np.ndarray:
    """The structuring element of a disc of half the largest inscribed radius of `own` (h, w),
    `min_px` across at least."""
    radius = float(cv2.distanceTransform(own.astype(np.uint8), cv2.DIST_L2, 3).max())
    k = max(min_px, 2 * int(round(0.5 * radius)) + 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def _as_thick_as(own: np.ndarray, skin: np.ndarray, min_px: int) -> np.ndarray:
    """(h, w) bool: the part of `skin` that a disc of half the largest inscribed radius of
    `own` (h, w) bool, and `min_px` across at least, fits in (an opening), with the skin within
    the disc's reach of it: the tips of a hand more curved than the disc, which the opening
    drops (standard 1792 frame 36 at downsample 8: 40 px of fingertip, 1.3 px in u, 36 mm in
    depth). A thinner stripe keeps no more than that reach of its root."""
    disc = _half_inscribed_disc(own, min_px)
    thick = cv2.morphologyEx(skin.astype(np.uint8), cv2.MORPH_OPEN, disc)
    return cv2.dilate(thick, disc).astype(bool) & skin


def _same_colour(blobs: SkinBlobs, own: np.ndarray, far: np.ndarray,
                 origin: tuple[int, int]) -> np.ndarray:
    """(h, w) bool over the window at `origin` (x, y): the pieces of `far` (4-connected) whose
    median chromaticity (r, g) is within `_REACH_MAX_CHROMA` of that of the blob's `own` pixels
    (those of its cells: its ring may hold a stripe's); all of `far` when the blobs have no
    image."""
    if blobs.image_bgr.size == 0 or not own.any():
        return far
    x0, y0 = origin
    hw, ww = own.shape
    r, g, _ = chromaticity(blobs.image_bgr[y0:y0 + hw, x0:x0 + ww])
    ref = np.array([np.median(r[own]), np.median(g[own])])
    n, pieces = cv2.connectedComponents(far.astype(np.uint8), connectivity=4)
    keep = np.zeros(n, bool)
    for k in range(1, n):
        on = pieces == k
        colour = np.array([np.median(r[on]), np.median(g[on])])
        keep[k] = np.abs(colour - ref).max() <= _REACH_MAX_CHROMA
    return keep[pieces]


def _pieces_touching(mask: np.ndarray, seeds: np.ndarray, *, connectivity: int) -> np.ndarray:
    """(h, w) bool: the pieces of `mask` (h, w) bool, `connectivity` 4 or 8, that hold a pixel
    of `seeds` (h, w) bool."""
    n, pieces = cv2.connectedComponents(mask.astype(np.uint8), connectivity=connectivity)
    hit = np.zeros(n, bool)
    hit[pieces[seeds]] = True
    hit[0] = False
    return hit[pieces]


def blob_pixels(blobs: SkinBlobs, index: int, *, min_relative_intensity: float = 0.0,
                follow: bool = False, follow_thick: bool = False
                ) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution skin pixels (xs, ys) (N,) int64 of blob `index` in its window.

    The window takes the skin pixels of the blob's cells and of the empty cells around them
    (the blob's ragged edge, which the coarse grid dropped), never those of another blob.
    Pixels darker than `min_relative_intensity` times the blob's median R+G+B are left out:
    dark hair has the chromaticity of skin, and only its darkness relative to the face tells it
    apart.

    A blob the image border cuts is followed further: its inner edge must be the object's own
    (`complete_cut_centre` measures from it). A hand raised out of the image keeps only its
    fist in the coarse blob: the forearm below, two cells wide, does not survive the opening,
    or fills none of its cells by half when edge-on. Its skin is followed (4-connected) for
    `_REACH_CELLS` more cells, where it is thicker than half a cell (see below) and of the
    blob's colour (`_same_colour`: a sleeve's skin-coloured stripe is not). A face is followed
    the same way (`follow`): what joins it beyond its cells is its own, a corner or a chin the
    opening took (easy 1101's head sat 0.5 px off in one view, 19 mm in depth, without them).
    A hand inside the image (`follow_thick`) is followed for `_HAND_REACH_CELLS` cells, only
    through skin at least half as thick as its own (a disc of half its largest inscribed
    radius fits, partly over its ring) and what lies within that disc's reach of it (the
    tips): what joins it there is as often a shirt's skin-coloured stripe, thinner than the
    hand, that the opening cut off; a hand seen edge-on, two or three cells thick, loses its
    tapered ends to the opening, and they are as thick as that (easy 1607's right view kept 5
    of its cells, 57 % of the hand). What of a stripe lies in the ring is cut off as in
    `split_thin_tails` (easy 1634 at downsample 8: hand median 15.8 -> 8.7 mm). Its ring's
    skin counts only where it is joined (4-connected) to the skin of its cells.
    """
    f = blobs.downsample
    h, w = blobs.mask.shape
    hc, wc = blobs.labels.shape
    x0, y0, x1, y1 = (int(v) for v in blobs.bboxes_px[index])
    cut = x0 <= 0 or y0 <= 0 or x1 >= w or y1 >= h
    followed = follow or follow_thick or cut
    pad = 1 + (_REACH_CELLS if follow or cut else _HAND_REACH_CELLS) if followed else 1
    cx0, cy0 = max(x0 // f - pad, 0), max(y0 // f - pad, 0)
    cx1, cy1 = min(-(-x1 // f) + pad, wc), min(-(-y1 // f) + pad, hc)
    lab = blobs.labels[cy0:cy1, cx0:cx1]
    own = (lab == index + 1).astype(np.uint8)
    # Empty neighbours include cells the opening removed: the corners of a face go with them.
    ring = cv2.dilate(own, np.ones((3, 3), np.uint8)).astype(bool) & ((lab == 0) | (own > 0))
    fy0, fx0 = cy0 * f, cx0 * f
    fy1, fx1 = min(cy1 * f, h), min(cx1 * f, w)

    def full(cells: np.ndarray) -> np.ndarray:
        return _cells_in_px(cells, f, fy1 - fy0, fx1 - fx0)

    skin = blobs.mask[fy0:fy1, fx0:fx1]
    own_skin = full(own > 0) & skin
    sel = full(ring) & skin
    if follow_thick and not follow:
        # A hand's ragged edge is joined to its skin; specks of a skin-coloured panel behind it
        # that changed with the camera's noise are not (hard 1793 frames 72-85 at 8: 146 of
        # them beside the left view's fingertips, 1 px in u, 30-50 mm in depth).
        sel = _pieces_touching(sel, own_skin, connectivity=4)
    if followed and sel.any():
        reach = cv2.dilate(own, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)).astype(bool) \
            & (lab == 0) & ~ring
        if follow_thick and not (follow or cut):
            far = _as_thick_as(own_skin, full(reach | ring) & skin, f // 2 + 1) & full(reach)
        else:
            # Only skin thicker than half a cell, which a cell would keep had it fallen within
            # one: not the 1-2 px skin-coloured rims that JPEG and antialiasing leave along a
            # sleeve.
            k = f // 2 + 1
            far = cv2.morphologyEx((full(reach) & skin).astype(np.uint8), cv2.MORPH_OPEN,
                                   np.ones((k, k), np.uint8)).astype(bool)
        touching = far & _pieces_touching(sel | far, sel, connectivity=4)
        sel |= _same_colour(blobs, own_skin, touching, (fx0, fy0))
    if follow_thick and not follow and sel.any():
        # A stripe's first cell or two lie in the ring: judged as in `split_thin_tails`, on
        # all the skin the window holds joined to the blob's, they go. Within the blob's own
        # cells a tail's root is the hand's wrist as often as not (the sample's sleeve edges).
        joined = _pieces_touching(skin, sel, connectivity=8)
        sel &= ~(_thin_tails(joined, (fx0 <= 0, fy0 <= 0, fx1 >= w, fy1 >= h),
                             _window_rg(blobs, fx0, fy0, fx1, fy1), keep_root=True)
                 & ~full(own > 0))
    if min_relative_intensity > 0 and sel.any():
        lum = blobs.intensity[fy0:fy1, fx0:fx1]
        sel &= lum >= min_relative_intensity * float(np.median(lum[sel]))
    ys, xs = np.nonzero(sel)
    return xs.astype(np.int64) + fx0, ys.astype(np.int64) + fy0


# The share of a cut blob's visible length, on the border's side, that `_centre_by_profile`
# matches: a sleeve can hide the wrist differently in each view, so the inner end is left out.
_PROFILE_OUTER = 0.7


def _centre_by_profile(cut_xy: tuple[np.ndarray, np.ndarray], cut_centre: np.ndarray,
                       other_xy: tuple[np.ndarray, np.ndarray], other_centre: np.ndarray,
                       axis: int, hi: bool) -> np.ndarray:
    """(2,) centre of a blob the border cuts on the high (`hi`) or low side of `axis` (0: u,
    1: v), measured at `cut_centre`, from the same blob whole in the other view, centred at
    `other_centre` there.

    `cut_xy` and `other_xy` are the two blobs' pixel coordinates (xs, ys), (N,) int each. The
    width profile (pixels per column along `axis`) of the cut blob's visible part is slid along
    the other's, and the shift whose window looks most like it (cosine similarity: the two views
    may see the object at different widths, a palm from the front and from the side) places the
    other's centre in this view. Only the outer `_PROFILE_OUTER` of the visible part is matched:
    its inner end may be a sleeve's edge rather than the object's own.

    Across `axis` the centroid of what is left lies off the centre too where the object slants
    (standard 1714's hand, cut by the bottom border in the right view only: 1-6 px towards its
    wrist, 40-80 mm of depth). It moves as far as the other view's centroid moves when the part
    this view does not see is taken away: the object slants alike in two views of it from
    nearby, and a blob the border took nothing from stays where it is.
    """
    s = 1 if hi else -1
    u, ou = s * np.asarray(cut_xy[axis]), s * np.asarray(other_xy[axis])
    lo, olo = int(u.min()), int(ou.min())
    p = np.bincount(u - lo).astype(np.float64)
    q = np.bincount(ou - olo).astype(np.float64)
    x = np.arange(int(p.size * (1.0 - _PROFILE_OUTER)), p.size)
    shifts = np.arange(-p.size, q.size + 1)
    at = shifts[:, None] + x[None, :]
    windows = np.where((at >= 0) & (at < q.size), q[np.clip(at, 0, q.size - 1)], 0.0)
    score = (windows @ p[x]) / np.maximum(np.linalg.norm(windows, axis=1), 1e-12)
    shift = int(shifts[np.argmax(score)])
    out = np.array(cut_centre, np.float64)
    out[axis] = s * (lo + s * float(other_centre[axis]) - olo - shift)
    seen = (ou - olo >= shift) & (ou - olo < p.size + shift)   # what this view sees of it
    out[1 - axis] -= _seen_shift(other_xy[1 - axis], seen)
    return out


def _seen_shift(coords: np.ndarray, seen: np.ndarray) -> float:
    """How far the centroid of `coords` (N,) moves when only the `seen` (N,) bool of them are
    left; 0 where that is none or all of them."""
    if not seen.any() or seen.all():
        return 0.0
    c = np.asarray(coords, np.float64)
    return float(c[seen].mean() - c.mean())


# The percentile of a blob's pixel columns taken as its edge: a speck of noise is no edge.
_EDGE_PERCENTILE = 1.0


def centre_from_free_edge(cut_u: np.ndarray, whole_u: np.ndarray, whole_centre: float, *,
                          cut_hi: bool, scale: float) -> float:
    """Centre along u of a blob something hides on its high-u (`cut_hi`) or low-u side, from the
    same blob whole in the other view, seen `scale` times as wide there as here.

    `cut_u` and `whole_u` (N,) are the two blobs' pixel columns. The free edge is the object's
    own in both views: the centre lies the whole view's offset from that edge, scaled, beyond it.
    """
    q = _EDGE_PERCENTILE if cut_hi else 100.0 - _EDGE_PERCENTILE
    free, whole_free = float(np.percentile(cut_u, q)), float(np.percentile(whole_u, q))
    return free + (whole_centre - whole_free) / scale


def cut_sides(part: BlobPart, image_size_px: tuple[int, int]) -> np.ndarray:
    """(4,) bool: does the image border cut the blob at u0, v0, u1, v1 (its extent's sides)?"""
    w, h = image_size_px
    e = part.extent_px
    return np.array([e[0] <= 0, e[1] <= 0, e[2] >= w - 1, e[3] >= h - 1])


def cut_alike(part: BlobPart, other_part: BlobPart, image_size_px: tuple[int, int]) -> bool:
    """Does the image border cut both views' blobs on the same side of an axis (and neither on
    the other side of it)?"""
    a, b = cut_sides(part, image_size_px), cut_sides(other_part, image_size_px)
    return any(a[i] == b[i] and a[i + 2] == b[i + 2] and a[i] != a[i + 2] for i in range(2))


def in_image(uv_px: np.ndarray, image_size_px: tuple[int, int]) -> bool:
    """Is the point inside the image (pixel centres 0 .. size - 1)?"""
    w, h = image_size_px
    return bool(0.0 <= uv_px[0] <= w - 1 and 0.0 <= uv_px[1] <= h - 1)


def centre_reach(uv_px: np.ndarray, part: BlobPart) -> np.ndarray:
    """(4,) the centre's distances to the blob's extent's sides u0, v0, u1, v1, px."""
    e = part.extent_px
    return np.array([uv_px[0] - e[0], uv_px[1] - e[1], e[2] - uv_px[0], e[3] - uv_px[1]])


_REACH_MAX_AGE = 30   # frames a whole hand stands in for its cut part (`remembered_cut_centre`)


def _seen_share_shift(whole: BlobPart, axis: int, length_px: float, far: bool,
                      across: int) -> float:
    """How far the centroid of `whole` moves across (`across`) when only its `length_px` along
    `axis` from its inner edge is left: the far (`far`) side or the near side cut away."""
    along = (whole.xs, whole.ys)[axis]
    e = whole.extent_px
    seen = along <= e[axis] + length_px if far else along >= e[axis + 2] - length_px
    return _seen_shift((whole.xs, whole.ys)[across], seen)


def remembered_cut_centre(uv_px: np.ndarray, part: BlobPart,
                          whole: tuple[int, np.ndarray, BlobPart] | None, frame: int,
                          image_size_px: tuple[int, int]) -> np.ndarray | None:
    """(2,) centre of a blob the image border cuts, from the same view's last whole one.

    `whole` is (frame, centre, pixels) of the last frame the view saw the blob whole. On each
    axis the border cuts on one side, the centre is as far from the blob's inner edge as it was
    then, if that is further out than `uv_px` (the border took something): possibly beyond the
    border. Across that axis the centroid of what is left lies off the centre where the object
    slants; it moves as far as the whole one's would, cut to the same length from its inner
    edge (standard 1714's right view: 4-6 px towards the wrist, 90-120 mm of depth). An axis the
    border cuts too keeps its own. None without a `whole` of at most `_REACH_MAX_AGE` frames
    before `frame`.

    The object must keep its size and turn little while it leaves the image; a hand leaving at
    arm's length mostly does. `complete_cut_centre` is what a blob cut in one view has instead
    (the other view sees it whole now), and one cut alike in both without this.
    """
    if whole is None or frame - whole[0] > _REACH_MAX_AGE:
        return None
    cut = cut_sides(part, image_size_px)
    e, d = part.extent_px, centre_reach(whole[1], whole[2])
    out = np.array(uv_px, np.float64)
    for a in range(2):
        if cut[a] == cut[a + 2]:
            continue
        if cut[a + 2]:   # cut on the far side: measured from the near one
            out[a] = max(out[a], e[a] + d[a])
        else:
            out[a] = min(out[a], e[a + 2] - d[a + 2])
        b = 1 - a
        if not (cut[b] or cut[b + 2]):
            out[b] -= _seen_share_shift(whole[2], a, e[a + 2] - e[a], bool(cut[a + 2]), b)
    return out


def complete_cut_centre(uv_px: np.ndarray, part: BlobPart, other_uv_px: np.ndarray,
                        other_part: BlobPart, image_size_px: tuple[int, int]) -> np.ndarray:
    """(2,) centre of a blob the image border cuts, from the same blob in the other view.

    `uv_px` and `other_uv_px` are the centres measured in each view; `part` and `other_part`
    the blobs' pixels and extents. The centroid of what is left inside the image lies off the
    object's centre, towards the inside; across a stereo pair that becomes a depth error of
    decimetres. An axis cut on both sides, or where the cut blob is no shorter than the other
    view's, keeps the centroid.

    Cut in this view only, the other view shows the whole object, and `_centre_by_profile`
    finds where the visible part lies on it by the shape of its width along the cut, and what
    the cut took across it where the object slants (unless the border cuts that axis too). The
    other view's offset from the inner edge, taken as it is, puts the centre 6-14 px too far
    out when the two views see the object differently foreshortened, or a sleeve hides its
    wrist in one of them (easy 1604's left view sees the hand 0.7 times as long); it is what a
    blob without pixels (all too dark) takes.

    Cut on the same side in both views (a hand below the bottom of both images, and not seen
    whole lately: else `remembered_cut_centre`), neither view has the centre; the two centroids
    would then lie on different points of the hand, and the pair would not triangulate (8-11 px
    of reprojection error). The view that sees less of it takes the other's offset from the
    inner edge: both then name the same point of the hand, a little inside its centre. An axis
    cut on opposite sides in the two views keeps both.
    """
    out = np.array(uv_px, np.float64)
    extent, other_extent = part.extent_px, other_part.extent_px
    cut, other_cut = cut_sides(part, image_size_px), cut_sides(other_part, image_size_px)
    for a in range(2):
        lo, hi = cut[a], cut[a + 2]
        other_lo, other_hi = other_cut[a], other_cut[a + 2]
        if lo == hi or ((other_lo or other_hi) and (other_lo, other_hi) != (lo, hi)):
            continue
        if extent[a + 2] - extent[a] >= other_extent[a + 2] - other_extent[a]:
            # As long as the whole one: the border took nothing (the blob only touches it), or
            # the blob has taken in something else (skin-coloured checks of the sleeve).
            continue
        if not (other_lo or other_hi) and part.xs.size and other_part.xs.size:
            centre = _centre_by_profile((part.xs, part.ys), out, (other_part.xs, other_part.ys),
                                        np.asarray(other_uv_px, np.float64), a, hi)
            out[a] = centre[a]
            b = 1 - a
            if not (cut[b] or cut[b + 2] or other_cut[b] or other_cut[b + 2]):
                out[b] = centre[b]   # not cut across: the slant's offset too
        elif hi:
            out[a] = extent[a] + (other_uv_px[a] - other_extent[a])
        else:
            out[a] = extent[a + 2] - (other_extent[a + 2] - other_uv_px[a])
    return out
