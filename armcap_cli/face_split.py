"""Segment: where a hand in front of the face lies, when the two are one skin blob.

Takes the frame, the skin mask, where the face may be and where it surely is, where it no
longer looks as it did, and where the hand may be expected; gives the skin the face keeps,
split from the hand along the image's edges.
"""

from __future__ import annotations

import cv2
import numpy as np

# Skin closer to the sure hand than this fraction of the face's size (the square root of its
# area) is no sure face: the hand's edge over the face may lie there (and a hand's middle that
# looks like the face, within its changed rim), and seeding the face up to it would put the
# split on the seed's border, not on the edge.
_HAND_BAND = 0.5
# The changed area seeds the hand this far (px) inside its border: its blocks and closing
# reach that far past the hand's edge, and a seed on the face's side of the edge floods the face.
_CHANGE_INSIDE_PX = 4
# The face's remembered skin is shrunk by this (px) before it seeds the face: its edge is where
# the face meets the room, and a shade off there is no sure face.
_CORE_SHRINK_PX = 2
# The window about the face the split works in grows the face's box by this (px) each side.
_WINDOW_MARGIN_PX = 40
# Of the hand's expected outline, the pixels deeper inside it than this fraction of its
# greatest depth seed the hand: the outline is the hand's last whole one, moved to where the
# hand is predicted, and its rim may lie a few pixels off the hand's.
_PRIOR_INSIDE = 0.5
# With the hand's outline expected, the sure face keeps this far (px) from it and the hand's
# seeds, in place of the band about the sure hand.
_PRIOR_MARGIN_PX = 3


def _distance_px(mask: np.ndarray) -> np.ndarray:
    """(h, w) float32: each pixel of `mask`'s distance to the nearest pixel outside it."""
    return cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)


def _watershed(image_bgr: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """(h, w) int32 labels of a marker-controlled watershed of `image_bgr` (a copy of the
    markers; -1 on the lines between regions)."""
    labels = np.array(markers, dtype=np.int32)   # a copy: cv2.watershed writes into it
    cv2.watershed(np.ascontiguousarray(image_bgr, dtype=np.uint8), labels)
    return labels


def face_of_merged_skin(frame_bgr: np.ndarray, skin: np.ndarray, face: np.ndarray,
                        face_core: np.ndarray, changed: np.ndarray,
                        hand_prior: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the skin that is the face's, where a hand may lie over it.

    A hand over the face has the face's colour, and a template of the face sees it change only
    where its shading differs. Where it ends there is an edge: its rim is shaded, and the face's
    features stop at it. A marker-controlled watershed of the frame floods from the sure hand
    (skin off the face, or well inside where the face changed) and from the sure face (skin of
    `face_core` away from the sure hand) and meets along that edge; the rest of the image is a
    third seed, so that neither floods through the room.

    Parameters
    ----------
    frame_bgr : (H, W, 3) uint8
    skin : (H, W) bool
        The skin mask.
    face : (H, W) bool
        Where the face may be (its projected outline, grown): skin outside it is never the
        face's.
    face_core : (H, W) bool
        Where the face is when nothing covers it (its remembered skin); shrunk here by
        `_CORE_SHRINK_PX`.
    changed : (H, W) bool
        Where the face does not look as it did (`template_changes`): blocky and a few pixels
        wider than what changed it, so only its inside seeds the hand.
    hand_prior : (H, W) bool, optional
        Where the hand is expected: its outline when last seen whole, moved to where it is
        predicted. Its inner half (`_PRIOR_INSIDE`) seeds the hand too, and the sure face keeps
        `_PRIOR_MARGIN_PX` from it and the hand's seeds, in place of the band about the sure
        hand. A hand over most of the face leaves no face beyond that band, or leaves it on the
        hand's part over the face, whose change the template misses: the face then floods the
        hand (hard 1754 frames 18-24 at 8, a fifth of the right view's face showing, the hand
        cut to 300 px of its 1130).

    Returns
    -------
    (H, W) bool
        Skin within `face` that the face keeps. Without a sure face or a sure hand to flood
        from, that is the skin within `face` that has not changed.
    """
    out = np.zeros(skin.shape, bool)
    ys, xs = np.nonzero(face)
    if ys.size == 0:
        return out
    h_img, w_img = skin.shape
    m = _WINDOW_MARGIN_PX
    y0, y1 = max(int(ys.min()) - m, 0), min(int(ys.max()) + m + 1, h_img)
    x0, x1 = max(int(xs.min()) - m, 0), min(int(xs.max()) + m + 1, w_img)
    win = np.s_[y0:y1, x0:x1]
    s, f, ch = skin[win], face[win], changed[win]
    k = 2 * _CORE_SHRINK_PX + 1
    core = cv2.erode(face_core[win].astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    hand = s & (~f | (_distance_px(ch) > _CHANGE_INSIDE_PX))
    if hand_prior is None:
        band_px = _HAND_BAND * np.sqrt(float(core.sum()))
        sure_face = s & f & core & (_distance_px(~hand) > band_px)
    else:
        prior = hand_prior[win]
        depth = _distance_px(prior)
        hand |= s & (depth > _PRIOR_INSIDE * max(float(depth.max()), 1.0))
        sure_face = s & f & core & (_distance_px(~(hand | prior)) > _PRIOR_MARGIN_PX)
    if not (sure_face.any() and hand.any()):
        # Nothing to flood from: the face is what has not changed.
        out[win] = s & f & ~ch
        return out
    markers = np.zeros(s.shape, np.int32)
    markers[~s] = 1
    markers[sure_face] = 2
    markers[hand] = 3
    labels = _watershed(frame_bgr[win], markers)
    # Skin the room's seed reached (next to the eyes, say) is the face's too: only the hand's
    # flood is the hand.
    out[win] = (labels != 3) & s & f
    return out
