"""A blob's centre with its edge pixels weighed by their share of skin (`edge_coverage`): the
room behind a hand must not move its centre, and what is not room behind it must not either."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcap_cli import edge_coverage, skin_colour

SKIN_BGR = (112, 142, 203)     # r 0.44, g 0.31
WALL_BGR = (180, 175, 170)     # grey: a mixed pixel of it and skin is not skin-coloured
POSTER_BGR = (70, 75, 190)     # red: a mixed pixel of it and skin is
SLEEVE_BGR = (140, 40, 90)     # purple fabric
H, W = 90, 140
CENTRE = (70.3, 44.6)          # off the pixel grid
AXES = (24.0, 13.0)
SS = 8                         # supersampling: each pixel the mean of SS x SS samples


def _coverage(draw) -> np.ndarray:
    """(H, W) float share of each pixel inside what `draw(img, scale)` fills, antialiased and
    blurred as a lens does (the renderer's and a camera's edges spread over 2-3 px)."""
    big = np.zeros((H * SS, W * SS), np.uint8)
    draw(big, SS)
    small = cv2.resize(big.astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (0, 0), 0.8)


def _hand(img: np.ndarray, s: int) -> None:
    centre = (int(round((CENTRE[0] + 0.5) * s - 0.5)), int(round((CENTRE[1] + 0.5) * s - 0.5)))
    cv2.ellipse(img, centre, (int(AXES[0] * s), int(AXES[1] * s)), 8.0, 0, 360, 1, -1)


def _scene(room: np.ndarray, hand: np.ndarray, seed: int = 0) -> np.ndarray:
    """A camera image: the hand (with a little shading along it) over the room, blended by
    coverage, with sensor noise."""
    rng = np.random.default_rng(seed)
    u = np.arange(W)[None, :, None]
    skin = np.asarray(SKIN_BGR, np.float32) * (1.0 - 0.002 * (u - CENTRE[0]))
    img = hand[..., None] * skin + (1.0 - hand[..., None]) * room
    return np.clip(img + rng.normal(0, 2.5, img.shape), 0, 255).astype(np.uint8)


def _room(left_bgr, right_bgr, split_u: int) -> np.ndarray:
    room = np.empty((H, W, 3), np.float32)
    room[:, :split_u] = left_bgr
    room[:, split_u:] = right_bgr
    return room


def _blob(frame: np.ndarray, room: np.ndarray, settings) -> tuple[np.ndarray, np.ndarray]:
    """The skin pixels that changed from the room: what `segment` would take for the blob."""
    skin = skin_colour.skin_mask(frame, settings.segment.skin)
    changed = np.abs(frame.astype(np.float32) - room).max(axis=-1) > 12
    ys, xs = np.nonzero(skin & changed)
    return xs.astype(np.int64), ys.astype(np.int64)


def test_a_poster_behind_one_side_of_the_hand_leaves_its_centre(settings) -> None:
    # The hand's tip over a red poster, the rest over a grey wall: the mixed pixels at the tip
    # are skin-coloured, those along the rest are not, and the plain centroid moves tipwards.
    hand = _coverage(_hand)
    truth = np.array([(hand * np.arange(W)).sum(), (hand * np.arange(H)[:, None]).sum()]) \
        / hand.sum()
    room = _room(WALL_BGR, POSTER_BGR, int(CENTRE[0] + 12))
    frame = _scene(room, hand)
    xs, ys = _blob(frame, room, settings)
    plain = np.array([xs.mean(), ys.mean()])
    fit = edge_coverage.coverage_centroid(xs, ys, frame, room.astype(np.uint8), np.ones(3))
    assert plain[0] - truth[0] > 0.3                       # the binary blob is biased
    assert fit == pytest.approx(truth, abs=0.1)
    # Over the plain wall, both agree with the truth: nothing is gained or lost on one side.
    room = _room(WALL_BGR, WALL_BGR, 0)
    frame = _scene(room, hand, seed=1)
    xs, ys = _blob(frame, room, settings)
    fit = edge_coverage.coverage_centroid(xs, ys, frame, room.astype(np.uint8), np.ones(3))
    assert fit == pytest.approx(truth, abs=0.1)


def test_the_room_is_taken_in_the_frames_brightness(settings) -> None:
    # The frame is 8 % brighter than the empty room was: with the gain undone the share is
    # right; without it the whole band reads as part skin and the centre moves to the poster.
    hand = _coverage(_hand)
    truth = np.array([(hand * np.arange(W)).sum(), (hand * np.arange(H)[:, None]).sum()]) \
        / hand.sum()
    room = _room(WALL_BGR, POSTER_BGR, int(CENTRE[0] + 12))
    frame = _scene(room * 1.08, hand)
    xs, ys = _blob(frame, room * 1.08, settings)
    fit = edge_coverage.coverage_centroid(xs, ys, frame, room.astype(np.uint8),
                                          np.full(3, 1.08))
    assert fit == pytest.approx(truth, abs=0.1)


def test_a_sleeve_edge_and_a_room_of_skin_colour_keep_their_binary_weights() -> None:
    # Where the hand meets a sleeve, a mixed pixel is skin and fabric, not skin and room: its
    # colour is off the skin-room line and it keeps its binary weight (in if skin, out if not).
    hand = _coverage(_hand)
    sleeve = np.zeros((H, W), bool)
    sleeve[:, : int(CENTRE[0] - 18)] = True
    room = _room(WALL_BGR, WALL_BGR, 0)
    seen = np.where(sleeve[..., None], np.asarray(SLEEVE_BGR, np.float32), room)
    frame = _scene(seen, np.where(sleeve, 0.0, hand))
    mask = (hand > 0.5) & ~sleeve
    w = edge_coverage.coverage_weights(mask, frame, room)
    edge = sleeve & (np.abs(np.arange(W) - (CENTRE[0] - 18)) <= 2)[None, :]
    assert np.array_equal(w[edge], mask[edge].astype(float))
    # Along the free outline the weights are shares, not 0/1.
    free = (w > 0.05) & (w < 0.95)
    assert free.sum() > 40
    # A room of the skin's own colour: no share can be read, every weight stays binary.
    skin_room = _room(SKIN_BGR, SKIN_BGR, 0) * 0.97
    frame = _scene(skin_room, hand)
    mask = hand > 0.5
    w = edge_coverage.coverage_weights(mask, frame, skin_room)
    assert np.array_equal(w, mask.astype(float))


def test_a_sleeve_of_a_colour_between_skin_and_room_is_told_by_the_foreground() -> None:
    # A sleeve halfway between skin and wall in colour: its mixed pixels with the hand lie on
    # the skin-room line and read as part skin. The silhouette says it is not the room: next
    # to foreground beyond the band, the weights stay binary.
    hand = _coverage(_hand)
    cut = int(CENTRE[0] - 18)
    sleeve = np.zeros((H, W), bool)
    sleeve[:, :cut] = True
    room = _room(WALL_BGR, WALL_BGR, 0)
    between = 0.5 * (np.asarray(SKIN_BGR, np.float32) + np.asarray(WALL_BGR, np.float32))
    seen = np.where(sleeve[..., None], between, room)
    frame = _scene(seen, np.where(sleeve, 0.0, hand))
    mask = (hand > 0.5) & ~sleeve
    silhouette = sleeve | (hand > 0.02)
    edge = (np.abs(np.arange(W) - cut) <= 2)[None, :] & (hand > 0.5)
    fooled = edge_coverage.coverage_weights(mask, frame, room)
    assert not np.array_equal(fooled[edge], mask[edge].astype(float))
    w = edge_coverage.coverage_weights(mask, frame, room, silhouette)
    assert np.array_equal(w[edge], mask[edge].astype(float))
    # Away from the sleeve the outline still takes shares.
    assert ((w > 0.05) & (w < 0.95)).sum() > 40


def test_a_blob_without_inner_pixels_keeps_its_plain_centroid() -> None:
    mask = np.zeros((H, W), bool)
    mask[40, 30:60] = True                         # a line one pixel thick
    ys, xs = np.nonzero(mask)
    frame = np.full((H, W, 3), WALL_BGR, np.uint8)
    fit = edge_coverage.coverage_centroid(xs, ys, frame, frame, np.ones(3))
    assert fit == pytest.approx([xs.mean(), ys.mean()])
