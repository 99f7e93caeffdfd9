"""Skin-coloured clothes told from the subject's skin by colour (a shirt of pink or brown checks).

The skin box (paper 3.1, `skin_colour`) is one rectangle of chromaticities for every subject. A
shirt whose checks fall inside it offers a dozen hand-sized blobs on the torso, and a hand in
front of it is one blob with them (hard 1652: 27 hand-shaped pairs within reach in frame 0).
Once the head is found, the subject's own skin and clothes are both in view: the face is the
head blob, the clothes are the torso below it. Each is learnt as a histogram over chromaticity
cells (a running mean over frames), and a cell is clothes, not skin, where the clothes fill more
of theirs than the face fills of its own. That is the two-class colour likelihood ratio of
histogram skin detectors (Jones and Rehg, 2002), with both classes learnt from the subject in
front of the cameras. The face's histogram is smoothed first: the hand is the face's skin under
other light, a little off the face's own cells.

Nothing changes unless the clothes are skin-coloured (more than `_CLOTHES_MIN_SHARE` of them in
the box), and nothing where the cells that would go hold more than `_FACE_MAX_LOSS` of the face:
clothes of the face's own colour cannot be told from it by colour.

Pure numpy (and one OpenCV blur) on chromaticities; the pixels come from `skin_colour`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Cells CELL wide in r and in g, over [0, 1) x [0, 1).
CELL = 0.005
CELLS = 200
# The face's histogram is blurred by this many cells (sigma) before it is compared.
_FACE_SMOOTH_CELLS = 1.5
# A cell is the clothes' where their share of it is more than this times the face's ...
_CLOTHES_OVER_FACE = 1.0
# ... and at least this (a few pixels: one pixel of noise is no colour of the shirt).
_MIN_CELL_SHARE = 5e-4
_CLOTHES_MIN_SHARE = 0.05
# The most of the face the clothes' cells may hold. The face is learnt from its blob's box, and a
# skin-coloured check of the collar joined to the face in the first frame is a tenth of it (hard
# 1652's right view at downsample 4: 0.105 of the face in the check's cells, the left view's
# 0.095). Then the views never agree on the face, nothing is learnt again, and the checks stay
# skin for good (the hand one blob with them, 37 mm median off, the head 22). Once the checks
# are out the face's box is the face's, and the share falls to 0.02-0.05 in a few frames; a
# shirt of the face's own colour would take most of it.
_FACE_MAX_LOSS = 0.15


@dataclass(frozen=True)
class SubjectColours:
    """One camera's running histograms (CELLS, CELLS) float32 of the face's and the clothes'
    chromaticities, each a share of its pixels per cell (r along axis 0, g along axis 1)."""

    face: np.ndarray
    clothes: np.ndarray


def cell_index(r: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cell (i, j) of each chromaticity."""
    def idx(v):
        return np.clip((np.asarray(v, np.float32) * (1.0 / CELL)).astype(np.int32), 0, CELLS - 1)
    return idx(r), idx(g)


def histogram(r: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(CELLS, CELLS) float32: the share of the chromaticities (r, g) in each cell."""
    i, j = cell_index(r, g)
    h = np.bincount(i * CELLS + j, minlength=CELLS * CELLS).astype(np.float32)
    return (h / max(len(i), 1)).reshape(CELLS, CELLS)


def learnt(old: SubjectColours | None, face_rg: tuple[np.ndarray, np.ndarray],
           clothes_rg: tuple[np.ndarray, np.ndarray], weight: float) -> SubjectColours:
    """`old` moved towards this frame's face and clothes by `weight` (this frame's alone if
    `old` is None)."""
    face, clothes = histogram(*face_rg), histogram(*clothes_rg)
    if old is None:
        return SubjectColours(face, clothes)
    return SubjectColours((1.0 - weight) * old.face + weight * face,
                          (1.0 - weight) * old.clothes + weight * clothes)


def _inside(box: np.ndarray) -> np.ndarray:
    """(CELLS, CELLS) bool: cells whose centre lies in the box (r_min, r_max, g_min, g_max)."""
    centres = (np.arange(CELLS) + 0.5) * CELL
    in_r = (centres >= box[0]) & (centres <= box[1])
    in_g = (centres >= box[2]) & (centres <= box[3])
    return in_r[:, None] & in_g[None, :]


def clothes_cells(colours: SubjectColours, box: np.ndarray) -> np.ndarray | None:
    """(CELLS, CELLS) bool: the cells inside the skin box that are the clothes' colour, not the
    skin's; None where the clothes are not skin-coloured or cannot be told from the face."""
    inside = _inside(np.asarray(box, float))
    if float(colours.clothes[inside].sum()) <= _CLOTHES_MIN_SHARE:
        return None
    face = cv2.GaussianBlur(colours.face, (0, 0), _FACE_SMOOTH_CELLS)
    cells = inside & (colours.clothes > _CLOTHES_OVER_FACE * face) \
        & (colours.clothes >= _MIN_CELL_SHARE)
    if not cells.any() or float(colours.face[cells].sum()) > _FACE_MAX_LOSS:
        return None
    return cells
