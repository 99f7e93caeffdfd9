"""Skin colour (paper 3.1): chromaticities r, g of a frame, the skin mask inside an (r, g) box,
the two cameras brought to a common colour response, and the box learnt from the subject's face
without taking in the clothes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from armcap_cli.arrays import channels_f32
from armcap_cli.clothes_colour import cell_index
from armcap_cli.config import SkinSettings


def chromaticity(frame_bgr: np.ndarray, gain_bgr: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chromatic colours r = R/c, g = G/c and the intensity c = R+G+B, each (H, W) float32, of
    `frame_bgr` (H, W, 3) with its channels times `gain_bgr` (3,) when given."""
    b, g, r = channels_f32(frame_bgr, gain_bgr)
    c = b + g + r
    inv = 1.0 / np.maximum(c, 1.0)
    return r * inv, g * inv, c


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
    b, g, r = channels_f32(frame_bgr)
    return b + g + r


def skin_mask(frame_bgr: np.ndarray, skin: SkinSettings, gain_bgr: np.ndarray | None = None,
              not_skin: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: pixels whose chromatic (r, g) fall inside the skin box (paper 3.1).

    `gain_bgr` (3,) multiplies the channels first (`balance_gains`: the box then applies in the
    pair's common colour response). Pixels with R+G+B below `skin.min_intensity` are never
    skin: there the chromaticity is dominated by noise. `not_skin` (`clothes_colour.CELLS`
    square, bool) marks chromaticity cells of the box that are the subject's clothes
    (`clothes_colour.clothes_cells`): their pixels are not skin either.
    """
    r, g, c = chromaticity(frame_bgr, gain_bgr)
    mask = ((r >= skin.r_min) & (r <= skin.r_max) & (g >= skin.g_min) & (g <= skin.g_max)
            & (c >= skin.min_intensity))
    if not_skin is not None:
        at = np.flatnonzero(mask)
        i, j = cell_index(r.ravel()[at], g.ravel()[at])
        mask.ravel()[at[not_skin[i, j]]] = False
    return mask


# An edge of the skin box moves out only where it cuts off more than this share of the face,
# and only where it takes in less than this share of the subject's clothes.
_FACE_CUT_FRACTION = 0.1
_CLOTHES_MAX_FRACTION = 0.02
# ... nor where more of the empty room than this, not skin-coloured before, would become so.
_ROOM_MAX_FRACTION = 0.02
# Where more than this share of the clothes is skin-coloured, an edge moves in towards the
# face, to one of its `_FACE_CUT_PERCENTILES` (less `_NARROW_MARGIN`), if the tightest of them
# halves the share: to the loosest that leaves at most `_CLOTHES_SHARE_SLACK` more of the
# clothes than the tightest.
_CLOTHES_NARROW_FRACTION = 0.05
_FACE_CUT_PERCENTILES = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0)
_CLOTHES_SHARE_SLACK = 0.005
_NARROW_MARGIN = 0.005


def box_settings(skin: SkinSettings, box: np.ndarray | None) -> SkinSettings:
    """`skin` with its chromaticity box replaced by `box` (r_min, r_max, g_min, g_max)."""
    if box is None:
        return skin
    r0, r1, g0, g1 = (float(v) for v in box)
    return replace(skin, r_min=r0, r_max=r1, g_min=g0, g_max=g1)


def _widened_box(skin: SkinSettings, by: float) -> np.ndarray:
    """(4,) r_min, r_max, g_min, g_max of the skin box grown by `by` on every side."""
    return np.array([skin.r_min - by, skin.r_max + by, skin.g_min - by, skin.g_max + by])


# The room's own skin-coloured patches (`room_skin_mask`) take in what lies this close to the
# skin box in chromaticity: a wall just outside the box has a speck of it in the box in every
# frame, by the camera's noise alone (easy 1607's pink wall: 1 % of the image, 0 with 0.01).
_ROOM_SKIN_MARGIN = 0.01


def room_skin_mask(background_bgr: np.ndarray, skin: SkinSettings,
                   gain_bgr: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: where the empty room is skin-coloured, or within `_ROOM_SKIN_MARGIN` of it
    in chromaticity (`skin_mask` with the box widened by that on every side)."""
    return skin_mask(background_bgr, box_settings(skin, _widened_box(skin, _ROOM_SKIN_MARGIN)),
                     gain_bgr)


def face_skin_box(frame_bgr: np.ndarray, gain_bgr: np.ndarray, bbox_px: np.ndarray,
                  changed: np.ndarray, skin: SkinSettings, clothes: np.ndarray | None = None,
                  room_rg: np.ndarray | None = None, not_skin: np.ndarray | None = None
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
    the clothes lie inside the box (skin-coloured stripes), an edge moves in to the face's 5th
    percentile where that halves their share, or less far where that takes out as many of them.
    Clothes whose chromaticities are in `not_skin` cells (`skin_mask`) do not count for that:
    they are not skin whatever the box (`clothes_colour` tells hard 1652's checks from skin in
    both dimensions at once, where an edge of the box that took them out took the shaded rim
    of the hand with them).

    `room_rg` (2, N) are chromaticities of the empty room (`room_colours`). Nor does an edge
    move out where more than `_ROOM_MAX_FRACTION` of the room, not skin under the default box,
    would become skin: a pinkish wall just beyond r_min would be skin wherever the light on it
    changes, and its specks would join the face's blob.
    """
    face = face_colours(frame_bgr, gain_bgr, bbox_px, changed, skin)
    if face is None:
        return None
    rs, gs = face
    lim = _widened_box(skin, skin.adapt_max_widening)
    m, cut = skin.adapt_margin, _FACE_CUT_FRACTION
    default = np.array([skin.r_min, skin.r_max, skin.g_min, skin.g_max], np.float64)
    out = default.copy()
    for k, (v, lo) in enumerate(((rs, True), (rs, False), (gs, True), (gs, False))):
        edge = out[k]
        if lo and np.mean(v < edge) > cut:
            out[k] = max(float(np.percentile(v, 5.0)) - m, lim[k])
        elif not lo and np.mean(v > edge) > cut:
            out[k] = min(float(np.percentile(v, 95.0)) + m, lim[k])
    if room_rg is not None and len(room_rg[0]):
        out = _held_back(out, default, room_rg, _ROOM_MAX_FRACTION,
                         already=_in_box(*room_rg, default))
    cloth = None if clothes is None else \
        clothes_colours(frame_bgr, gain_bgr, clothes, skin.min_intensity)
    if cloth is None:
        return out
    out = _held_back(out, default, cloth, _CLOTHES_MAX_FRACTION)
    if not_skin is not None:
        i, j = cell_index(*cloth)
        kept = ~not_skin[i, j]
        if not kept.any():
            return out
        cloth = (cloth[0][kept], cloth[1][kept])
    # Clothes of skin colour (a shirt's pink stripes): an edge moves in towards the face where
    # that takes most of the clothes out and leaves the face whole.
    worn = _in_box(*cloth, out).mean()
    if worn > _CLOTHES_NARROW_FRACTION:
        qs = np.asarray(_FACE_CUT_PERCENTILES)
        for k, (v, lo) in enumerate(((rs, True), (rs, False), (gs, True), (gs, False))):
            trials = []   # (box, clothes share), loosest cut first
            for edge in np.percentile(v, qs if lo else 100.0 - qs):   # one sort for all
                edge = float(edge) - _NARROW_MARGIN if lo else float(edge) + _NARROW_MARGIN
                if (edge <= out[k]) if lo else (edge >= out[k]):
                    continue
                trial = out.copy()
                trial[k] = edge
                trials.append((trial, _in_box(*cloth, trial).mean()))
            if not trials or trials[-1][1] >= 0.5 * worn:
                continue
            # The face's cut-off pixels are its shaded rim, on one side: the head's centre
            # moves away from them. The loosest cut that takes out about as many clothes as
            # the tightest one does.
            enough = trials[-1][1] + _CLOTHES_SHARE_SLACK
            out, worn = next((t, w) for t, w in trials if w <= enough)
    return out


def face_colours(frame_bgr: np.ndarray, gain_bgr: np.ndarray, bbox_px: np.ndarray,
                 changed: np.ndarray, skin: SkinSettings
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """Balanced chromaticities (r, g) of the face's skin (see `face_skin_box`), or None for too
    few pixels."""
    x0, y0, x1, y1 = (int(v) for v in bbox_px)
    if x1 <= x0 or y1 <= y0:
        return None
    r, g, c = chromaticity(frame_bgr[y0:y1, x0:x1], gain_bgr)
    lim = _widened_box(skin, skin.adapt_max_widening)
    sel = ((r >= lim[0]) & (r <= lim[1]) & (g >= lim[2]) & (g <= lim[3])
           & (c >= skin.min_intensity) & changed[y0:y1, x0:x1])
    if sel.sum() < 50:
        return None
    sel &= c >= skin.min_relative_intensity * float(np.median(c[sel]))
    if sel.sum() < 50:
        return None
    return r[sel], g[sel]


def _held_back(box: np.ndarray, default: np.ndarray, colours, max_fraction: float, *,
               already: np.ndarray | None = None) -> np.ndarray:
    """`box` with each edge that moved out of `default` put back where, moved alone, it would
    take in more than `max_fraction` of `colours` ((r, g) arrays), those `already` in aside."""
    out = box.copy()
    before = np.zeros(len(colours[0]), bool) if already is None else already
    for k in np.flatnonzero(box != default):
        trial = default.copy()
        trial[k] = box[k]
        if (_in_box(*colours, trial) & ~before).mean() > max_fraction:
            out[k] = default[k]
    return out


def room_colours(background_bgr: np.ndarray, gain_bgr: np.ndarray, min_intensity: float, *,
                 step: int = 4) -> np.ndarray:
    """(2, N) balanced chromaticities r, g of the empty room's bright enough pixels, every
    `step`-th row and column."""
    r, g, c = chromaticity(background_bgr[::step, ::step], gain_bgr)
    keep = c >= min_intensity
    return np.stack([r[keep], g[keep]])


def _in_box(r: np.ndarray, g: np.ndarray, box: np.ndarray) -> np.ndarray:
    return (r >= box[0]) & (r <= box[1]) & (g >= box[2]) & (g <= box[3])


def clothes_colours(frame_bgr: np.ndarray, gain_bgr: np.ndarray, clothes: np.ndarray,
                    min_intensity: float, *, min_pixels: int = 200
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """Balanced chromaticities (r, g) of the bright enough `clothes` pixels (every other row and
    column: the shirt's colours, not its every pixel), or None for too few."""
    ys, xs = np.nonzero(clothes[::2, ::2])
    if ys.size < min_pixels:
        return None
    r, g, c = chromaticity(frame_bgr[2 * ys, 2 * xs], gain_bgr)
    keep = c >= min_intensity
    return (r[keep], g[keep]) if keep.sum() >= min_pixels else None
