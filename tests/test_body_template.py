"""The body template: the torso's own look learnt as it moves with the head, the arm in front of
it found as what differs (body_template.body_changes); and how the match scores those pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcap_cli import body_template, foreground, tracking

H, W = 240, 320
TORSO = (slice(60, 220), slice(80, 240))   # rows, columns of the body area (the shirt)
ANCHOR_PX = np.array([160.0, 40.0])        # the projected head point above it
WALL = 120.0
# As segment_frame uses it: a crop every 3rd frame and every frame until 5 are kept (it is in
# use from then on); the last 15 kept.
TEMPLATE = dict(threshold=10.0, history=15, stride=3, min_crops=5)
# The body's 1 px jitter; a period prime to the stride, so the kept crops see every offset.
SWAY_PX = [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)]


def _shirt() -> np.ndarray:
    """A check shirt (16 px checks, grey 80 / 160) with a fixed weave texture, larger than the
    image so that it can be shifted; grey levels within 60-180."""
    rng = np.random.default_rng(11)
    yy, xx = np.mgrid[0:H + 64, 0:W + 64]
    check = np.where((yy // 16 + xx // 16) % 2 == 0, 80.0, 160.0)
    weave = rng.normal(0.0, 6.0, check.shape)
    weave = (weave + np.roll(weave, 1, 0) + np.roll(weave, 1, 1)) / np.sqrt(3.0)
    return np.clip(check + weave, 60.0, 180.0)


SHIRT = _shirt()


def _area(dx: int = 0, dy: int = 0) -> np.ndarray:
    area = np.zeros((H, W), bool)
    area[TORSO[0].start + dy:TORSO[0].stop + dy, TORSO[1].start + dx:TORSO[1].stop + dx] = True
    return area


def _scene(dx: int = 0, dy: int = 0) -> np.ndarray:
    """Grey image (float): a flat wall and the shirt in the body area, both shifted by (dx, dy)."""
    grey = np.full((H, W), WALL)
    area = _area(dx, dy)
    grey[area] = SHIRT[32 - dy:32 - dy + H, 32 - dx:32 - dx + W][area]
    return grey


def _bgr(grey: np.ndarray, rng: np.random.Generator, noise: float = 3.0) -> np.ndarray:
    """The camera's view: sensor noise (sigma `noise` grey levels), uint8, three equal channels."""
    g = np.clip(np.rint(grey + rng.normal(0.0, noise, grey.shape)), 0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


def _bar(rows: slice, cols: slice) -> np.ndarray:
    mask = np.zeros((H, W), bool)
    mask[rows, cols] = True
    return mask


def _diagonal_sleeve() -> np.ndarray:
    mask = np.zeros((H, W), np.uint8)
    cv2.line(mask, (70, 80), (250, 200), 1, 22)
    return mask.astype(bool)


def _learnt(rng: np.random.Generator, n_frames: int = 20) -> body_template.BodyTemplate:
    """A template after `n_frames` of the still torso, swaying by 1 px, with sensor noise."""
    template = body_template.BodyTemplate()
    for k in range(n_frames):
        dx, dy = SWAY_PX[k % len(SWAY_PX)]
        _, template = body_template.body_changes(_bgr(_scene(dx, dy), rng), ANCHOR_PX,
                                                _area(), template, **TEMPLATE)
    return template


def _changes(grey: np.ndarray, rng: np.random.Generator, template: body_template.BodyTemplate,
             anchor_px: np.ndarray = ANCHOR_PX, area: np.ndarray | None = None) -> np.ndarray:
    """The change mask of one frame against `template` (which must already be in use)."""
    change, _ = body_template.body_changes(_bgr(grey, rng), anchor_px,
                                          _area() if area is None else area, template,
                                          **TEMPLATE)
    assert change is not None and change.shape == (H, W) and change.dtype == bool
    return change


# ---------------------------------------------------------------------------- learning


def test_nothing_is_known_until_min_crops_crops_are_kept(rng) -> None:
    # A crop every frame until five are kept (frames 0-4), and one every 3rd frame from the
    # first (0, 3, 6, ...): frames 0-4, 6, 9, 12, 15. The 5th is kept at frame 4 after that
    # frame is judged, so the first answer comes at frame 5; a crop every 3rd frame alone would
    # answer at frame 13 (hard 1682's hand is over the face from frame 5).
    template = body_template.BodyTemplate()
    answers = []
    for _ in range(16):
        change, template = body_template.body_changes(_bgr(_scene(), rng), ANCHOR_PX, _area(),
                                                     template, **TEMPLATE)
        answers.append(change is not None)
    assert answers == [False] * 5 + [True] * 11
    assert len(template.crops) == 9   # frames 0-4, 6, 9, 12, 15


def test_a_still_torso_shows_no_change_through_sway_and_noise(rng) -> None:
    # A pixel's 1 px sway and the check pattern's edges are not change; neither is noise.
    template = body_template.BodyTemplate()
    area = _area()
    for k in range(20):
        dx, dy = SWAY_PX[k % len(SWAY_PX)]
        change, template = body_template.body_changes(_bgr(_scene(dx, dy), rng), ANCHOR_PX,
                                                     area, template, **TEMPLATE)
        if change is not None:
            assert change[area].mean() < 0.01, k


def test_an_arm_across_the_torso_is_found_and_little_else(rng) -> None:
    template = _learnt(rng)
    area = _area()
    # A darker sleeve across the torso and beyond it (into the wall).
    dark = _bar(slice(130, 152), slice(40, 280))
    grey = _scene()
    grey[dark] = 35.0
    # A sleeve of the same shirt, its pattern one check out of step: every pixel is a
    # grey level the template has near it somewhere, only not at that place.
    sleeve = _diagonal_sleeve()
    same = _scene()
    same[sleeve] = np.roll(SHIRT, 16, axis=1)[32:32 + H, 32:32 + W][sleeve]
    for image, arm in ((grey, dark), (same, sleeve)):
        change = _changes(image, rng, template)
        assert change[arm & area].mean() > 0.7
        assert change[area & ~arm].mean() < 0.02
        assert not change[~area].any()   # only the body area is judged


def test_the_template_moves_with_the_head(rng) -> None:
    # The body steps 6 px right and 6 px down, the head point with it: the crop is placed
    # relative to the anchor, so the torso still matches; and a sleeve drawn on the moved
    # torso is found where it is in the image.
    template = _learnt(rng)
    moved = _area(6, 6)
    shift = np.array([6.0, 6.0])
    change = _changes(_scene(6, 6), rng, template, ANCHOR_PX + shift, moved)
    assert change[moved].mean() < 0.01
    dark = _bar(slice(136, 158), slice(46, 286))
    grey = _scene(6, 6)
    grey[dark] = 35.0
    change = _changes(grey, rng, template, ANCHOR_PX + shift, moved)
    assert change[dark & moved].mean() > 0.7 and change[moved & ~dark].mean() < 0.02
    # The same moved torso judged against a template left where it was (the anchor not
    # followed): the check edges have moved, and that is seen as change.
    stuck = _changes(_scene(6, 6), rng, template, ANCHOR_PX, moved)
    assert stuck[moved].mean() > 0.05


def test_the_anchor_is_aligned_to_where_the_body_is(rng) -> None:
    # The body 4 px right and 6 px up of where the projected head point says (a head held while
    # a hand is over the face): the aligned anchor finds it, even with a sleeve over a quarter
    # of the torso, and the body then shows no change; at the unaligned anchor it does.
    template = _learnt(rng)
    grey = _scene(4, -6)
    sleeve = _bar(slice(70, 110), slice(84, 244))
    grey[sleeve] = 35.0
    half = body_template.grey_half(_bgr(grey, rng))
    at = body_template.aligned_anchor(half, ANCHOR_PX, template, max_shift_half_px=3, min_crops=5)
    np.testing.assert_array_equal(at, ANCHOR_PX + np.array([4.0, -6.0]))
    moved = _area(4, -6)
    aligned = body_template.template_changes(
        body_template.head_relative_crop(half, at, template.box_px), at, moved, template,
        threshold=10.0, min_crops=5)
    stuck = body_template.template_changes(
        body_template.head_relative_crop(half, ANCHOR_PX, template.box_px), ANCHOR_PX, moved,
        template, threshold=10.0, min_crops=5)
    assert aligned[moved & ~sleeve].mean() < 0.02 < stuck[moved & ~sleeve].mean()
    # From an odd anchor (half a half-resolution pixel off the grid the crops are cut on) it
    # lands where the crop is the body's own.
    odd = body_template.aligned_anchor(half, ANCHOR_PX + 1.0, template, max_shift_half_px=3,
                                       min_crops=5)
    np.testing.assert_array_equal(body_template.head_relative_crop(half, odd, template.box_px),
                                  body_template.head_relative_crop(half, at, template.box_px))
    # Where it already is, it stays; before the template is in use, nothing moves.
    here = body_template.grey_half(_bgr(_scene(), rng))
    np.testing.assert_array_equal(body_template.aligned_anchor(
        here, ANCHOR_PX, template, max_shift_half_px=3, min_crops=5), ANCHOR_PX)
    np.testing.assert_array_equal(body_template.aligned_anchor(
        half, ANCHOR_PX, body_template.BodyTemplate(), max_shift_half_px=3, min_crops=5), ANCHOR_PX)


def test_the_lamps_flicker_is_not_change(rng) -> None:
    # The template learnt under a lamp whose brightness wanders by a few per cent a frame; then
    # a frame 8 % brighter, and one 8 % darker, each with a sleeve across the torso. Grey 160
    # checks are then 13 levels off, over the threshold of 10: uncorrected, the whole torso is
    # change and the sleeve is lost in it. The frame's gain is taken out first.
    template = body_template.BodyTemplate()
    for k in range(20):
        dx, dy = SWAY_PX[k % len(SWAY_PX)]
        gain = 1.0 + 0.03 * np.sin(1.7 * k)
        _, template = body_template.body_changes(_bgr(gain * _scene(dx, dy), rng), ANCHOR_PX,
                                                _area(), template, **TEMPLATE)
    area = _area()
    dark = _bar(slice(130, 152), slice(40, 280))
    for gain in (1.08, 0.92):
        grey = _scene()
        grey[dark] = 35.0
        change = _changes(gain * grey, rng, template)
        assert change[dark & area].mean() > 0.7, gain
        assert change[area & ~dark].mean() < 0.02, gain


def test_an_arm_passing_while_learning_stays_out_of_the_template(rng) -> None:
    # The arm crosses the torso from top to bottom while the template is learnt, and a bright
    # logo sits still on the shirt in every frame. The median keeps the logo and drops the arm:
    # the logo is never change, the arm is found wherever it is, and once it has gone nothing
    # is left behind. Comparing with the first frame would find the arm's first place; a mean
    # would keep a dark trail of it. In its first frame of use the template is the five frames
    # before it, three of them with the arm on the rows just behind it: those may still be
    # change then (the arm's place a frame before), nothing farther and nothing later.
    logo = _bar(slice(60, 220), slice(150, 162))
    area = _area()
    template = body_template.BodyTemplate()
    seen = 0
    for k in range(22):
        dx, dy = SWAY_PX[k % len(SWAY_PX)]
        arm = _bar(slice(60 + 8 * k, 80 + 8 * k), slice(40, 280))
        grey = _scene(dx, dy)
        grey[logo] = 200.0
        grey[arm] = 35.0
        change, template = body_template.body_changes(_bgr(grey, rng), ANCHOR_PX, area,
                                                     template, **TEMPLATE)
        if change is None:
            continue
        seen += 1
        on_torso = arm & area
        if on_torso.sum() > 20 * 80:   # the arm wholly on the torso
            assert change[on_torso].mean() > 0.7, k
        behind = _bar(slice(60 + 8 * (k - 1), 60 + 8 * k), slice(0, W)) if seen == 1 else \
            np.zeros((H, W), bool)
        assert change[area & ~arm & ~behind].mean() < 0.02, k
        # Within a few px of the arm the closing may join it to a sliver of change (the
        # torso's edge swaying by 1 px next to the logo): the logo beyond that, never.
        near = _bar(slice(52 + 8 * k, 88 + 8 * k), slice(0, W))
        assert not change[logo & ~near].any(), k
    assert seen == 22 - 5
    grey = _scene()
    grey[logo] = 200.0
    assert _changes(grey, rng, template)[area].mean() < 0.01


# ---------------------------------------------------------------------------- matching


def _labels() -> np.ndarray:
    """A 5 px thick arm (1) entering the body area (2) from the left, seen there (3)."""
    A, B, O, S = (foreground.SIL_ARM, foreground.SIL_BODY, foreground.SIL_OUTSIDE,
                  foreground.SIL_ARM_ON_BODY)
    sil = np.full((9, 12), B, np.uint8)
    sil[:, :6] = O
    sil[2:7, :6] = A
    sil[2:7, 6:10] = S
    return sil


def test_arm_seen_on_the_body_scores_like_the_arm_but_never_below_the_body() -> None:
    assert foreground.SIL_ARM_ON_BODY == 3
    # Soft radius 2.5 px, body 0.5. An arm pixel (1) scores min(1, d / 2.5), d its distance to
    # the background (0); an arm-on-body pixel (3) the same with d its distance to the nearest
    # pixel that is neither 1 nor 3, and at least 0.5. So the arm's own edge row scores 0.4
    # but the same row on the body 0.5; column 6 counts the arm to its left as arm (a
    # distance to anything but 3 would give it 0.5); column 9 is next to body pixels.
    values = tracking.silhouette_values(_labels(), body_value=0.5, soft_radius_px=2.5)
    o, b = 0.0, 0.5
    edge = [0.4] * 6 + [b, b, b, b] + [b, b]
    inner = [0.8] * 6 + [0.8, 0.8, 0.8, b] + [b, b]
    middle = [1.0] * 6 + [1.0, 1.0, 0.8, b] + [b, b]
    outside = [o] * 6 + [b] * 6
    expected = np.array([outside, outside, edge, inner, middle, inner, edge, outside, outside])
    assert values.dtype == np.float32 and values.shape == (9, 12)
    # Distances are Euclidean in pixel steps; cv2's 3x3 chamfer counts a step as 0.955.
    assert values == pytest.approx(expected, rel=0.05, abs=1e-6)


def test_binary_match_scores_arm_on_body_as_arm() -> None:
    values = tracking.silhouette_values(_labels(), body_value=0.5, soft_radius_px=0)
    sil = _labels()
    assert np.all(values[sil == 1] == 1.0) and np.all(values[sil == 3] == 1.0)
    assert np.all(values[sil == 2] == 0.5) and np.all(values[sil == 0] == 0.0)
