"""Skin-coloured clothes told from skin by the subject's own face and clothes colours."""

from __future__ import annotations

import numpy as np
import pytest

from armcap_cli import clothes_colour as cc
from armcap_cli import skin_colour
from armcap_cli.config import SkinSettings

BOX = np.array([0.40, 0.60, 0.25, 0.36])
FACE = (0.450, 0.311)    # hard 1652's face and hand (r, g)
CHECK = (0.420, 0.293)   # ... and its shirt's skin-coloured checks
BLUE = (0.20, 0.30)      # a shirt colour outside the skin box


def _colours(rng, centre, sigma, n):
    return (rng.normal(centre[0], sigma, n), rng.normal(centre[1], sigma, n))


def _mix(*parts):
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(2))


def _at(cells, rg) -> bool:
    i, j = cc.cell_index(np.array([rg[0]]), np.array([rg[1]]))
    return bool(cells[i[0], j[0]])


def test_a_histogram_holds_each_chromaticity_in_its_cell_as_a_share() -> None:
    h = cc.histogram(np.array([0.4475, 0.4475, 0.101, 0.999]), np.array([0.3125, 0.3125, 0.2, 0.0]))
    assert h.shape == (cc.CELLS, cc.CELLS)
    assert h.sum() == pytest.approx(1.0)
    assert h[89, 62] == pytest.approx(0.5)   # 0.4475 / 0.005 = 89.5, 0.3125 / 0.005 = 62.5
    assert h[20, 40] == pytest.approx(0.25)
    assert h[199, 0] == pytest.approx(0.25)


def test_the_checks_colour_is_the_clothes_and_the_faces_is_skin() -> None:
    rng = np.random.default_rng(3)
    face = _colours(rng, FACE, 0.004, 2000)
    # The hand is the face's skin in other light, a little off the face's own cells; a few of
    # its pixels (its shadow's rim) are among the clothes. One pixel is a stray colour.
    hand = (FACE[0] - 0.02, FACE[1] - 0.004)
    stray = (0.55, 0.34)
    clothes = _mix(_colours(rng, BLUE, 0.01, 3000), _colours(rng, CHECK, 0.005, 2000),
                   _colours(rng, hand, 0.0, 5), _colours(rng, stray, 0.0, 1))
    cells = cc.clothes_cells(cc.learnt(None, face, clothes, 0.3), BOX)
    assert cells is not None
    assert _at(cells, CHECK)
    assert not _at(cells, FACE)
    assert not _at(cells, hand)    # where the face, unsmoothed, has no pixel
    assert not _at(cells, stray)
    # Nothing outside the skin box is marked: there nothing is skin anyway.
    assert not cells[~cc._inside(BOX)].any()


def test_a_check_of_the_collar_in_the_faces_box_does_not_hide_the_checks() -> None:
    # The face is learnt from its blob's box; a skin-coloured check of the collar joined to the
    # face in the first frame is an eighth of it here (hard 1652's right view at downsample 4:
    # 0.105 of the face in the check's cells). The
    # check's cells are still the clothes', and the face's own are not.
    rng = np.random.default_rng(7)
    face = _mix(_colours(rng, FACE, 0.004, 1750), _colours(rng, CHECK, 0.005, 250))
    clothes = _mix(_colours(rng, BLUE, 0.01, 3000), _colours(rng, CHECK, 0.005, 2000))
    colours = cc.learnt(None, face, clothes, 0.3)
    cells = cc.clothes_cells(colours, BOX)
    assert cells is not None
    assert 0.1 < float(colours.face[cells].sum()) < cc._FACE_MAX_LOSS
    assert _at(cells, CHECK)
    assert not _at(cells, FACE)


def test_clothes_not_of_skin_colour_change_nothing() -> None:
    rng = np.random.default_rng(4)
    face = _colours(rng, FACE, 0.004, 2000)
    # 4 % of the clothes in the box: the shaded collar, a few pixels of the neck.
    clothes = _mix(_colours(rng, BLUE, 0.01, 4800), _colours(rng, CHECK, 0.005, 200))
    assert cc.clothes_cells(cc.learnt(None, face, clothes, 0.3), BOX) is None


def test_clothes_of_the_faces_own_colour_cannot_be_told_from_it() -> None:
    # A beige shirt the colour of the face: every cell it would take is the face's too, and
    # the face (and the hand) would go with it.
    rng = np.random.default_rng(5)
    face = _colours(rng, FACE, 0.004, 2000)
    clothes = _colours(rng, FACE, 0.004, 3000)
    assert cc.clothes_cells(cc.learnt(None, face, clothes, 0.3), BOX) is None


def test_the_colours_are_a_running_mean_over_frames() -> None:
    rng = np.random.default_rng(6)
    face = _colours(rng, FACE, 0.004, 1000)
    first = cc.learnt(None, face, _colours(rng, BLUE, 0.01, 1000), 0.3)
    second = cc.learnt(first, face, _colours(rng, CHECK, 0.005, 1000), 0.3)
    inside = cc._inside(BOX)
    assert first.clothes[inside].sum() < 0.01
    assert second.clothes[inside].sum() == pytest.approx(0.3, abs=0.01)
    assert second.face.sum() == pytest.approx(1.0)


def test_the_skin_mask_leaves_out_pixels_of_the_clothes_cells() -> None:
    skin = SkinSettings(r_min=0.40, r_max=0.60, g_min=0.25, g_max=0.36, min_intensity=90,
                        min_relative_intensity=0.5, hair_relative_intensity=0.75,
                        balance_cameras=True, balance_max_gain=1.15, adapt_to_face=True,
                        adapt_max_widening=0.03, adapt_margin=0.015, adapt_to_clothes=True)

    def bgr(rg, total=400.0):
        r, g = rg
        return [total * (1.0 - r - g), total * g, total * r]

    img = np.array([[bgr(FACE), bgr(CHECK), bgr(BLUE), bgr(FACE, 60.0)]], np.float32)
    img = np.round(img).astype(np.uint8)
    cells = np.zeros((cc.CELLS, cc.CELLS), bool)
    i, j = cc.cell_index(np.array([CHECK[0]]), np.array([CHECK[1]]))
    cells[i[0] - 1:i[0] + 2, j[0] - 1:j[0] + 2] = True
    assert skin_colour.skin_mask(img, skin).tolist() == [[True, True, False, False]]
    assert skin_colour.skin_mask(img, skin, not_skin=cells).tolist() == \
        [[True, False, False, False]]
