"""The whole hand of one view placed over the other's blob of face and hand (hand_fit)."""

from __future__ import annotations

import cv2
import numpy as np

from armcap_cli import hand_fit


def _ellipse(centre, axes=(14, 22), angle=30.0, size=(640, 480)) -> np.ndarray:
    mask = np.zeros(size[::-1], np.uint8)
    cv2.ellipse(mask, tuple(int(v) for v in centre), axes, angle, 0, 360, 1, -1)
    return mask > 0


def _face(x0=300, y0=180, w=52, h=68, size=(640, 480)) -> np.ndarray:
    mask = np.zeros(size[::-1], bool)
    mask[y0:y0 + h, x0:x0 + w] = True
    return mask


def _line_shifts(dy: int, x_from: int, x_to: int) -> np.ndarray:
    xs = np.arange(x_from, x_to + 1)
    return np.stack([np.concatenate([xs] * 3), np.repeat([dy - 1, dy, dy + 1], len(xs))], axis=1)


def _place(xs, ys, merged, face, shifts):
    """`place_whole_hand` with the sure hand of `merged` off `face`, as segmentation gives it."""
    return hand_fit.place_whole_hand(xs, ys, merged, hand_fit.sure_hand(merged, face), shifts)


def test_the_whole_hand_lies_where_it_covers_the_hand_off_the_face_and_stays_on_skin() -> None:
    # A tilted hand over the face's left edge: one blob of skin with it. The other view sees
    # the same hand apart, 150 px left and 25 px up. Slid along that line, it covers all of the
    # hand off the face only from where it is (further right leaves that bare) and stays on
    # the merged skin only up to there (further left spills onto the room).
    face = _face()
    hand_here = (300, 222)
    merged = face | _ellipse(hand_here)
    whole = _ellipse((150, 197))
    ys, xs = np.nonzero(whole)
    fit = _place(xs, ys, merged, face, _line_shifts(25, 60, 220))
    assert fit is not None
    assert np.abs(fit.shift_px - (150, 25)).max() < 0.5
    assert fit.covered > 0.95 and fit.spill < 0.02
    # About half the hand lies off the face.
    assert 0.3 * whole.sum() < fit.sure_px < 0.7 * whole.sum()


def test_a_hand_wholly_inside_the_face_is_placed_nowhere() -> None:
    # Nothing of it stands off the face: no place is surer than another.
    face = _face()
    ys, xs = np.nonzero(_ellipse((150, 197), axes=(10, 14)))
    assert _place(xs, ys, face, face, _line_shifts(25, 60, 220)) is None
    # A sliver along the face's rim (its shape remembered a pixel off) is no hand either.
    rim = face.copy()
    rim[180:248, 299] = True
    assert _place(xs, ys, rim, face, _line_shifts(25, 60, 220)) is None


def test_a_placement_near_the_image_border_is_scored_on_what_lies_inside() -> None:
    face = _face(x0=20, y0=180)
    merged = face | _ellipse((14, 222))   # the hand over the face and off the image's left
    ys, xs = np.nonzero(_ellipse((150, 197)))
    fit = _place(xs, ys, merged, face, _line_shifts(25, -180, 40))
    assert fit is not None and np.abs(fit.shift_px - (-136, 25)).max() < 0.5


def test_scaled_pixels_keep_the_centre_and_scale_the_area() -> None:
    disc = _ellipse((200, 150), axes=(12, 12), angle=0.0)
    ys, xs = np.nonzero(disc)
    centre = np.array([xs.mean(), ys.mean()])
    for s in (0.8, 1.25):
        sx, sy = hand_fit.scaled_pixels(xs, ys, centre, np.array([s, s]))
        assert abs(sx.size / xs.size - s * s) < 0.08 * s * s
        assert np.linalg.norm([sx.mean() - centre[0], sy.mean() - centre[1]]) < 0.6
        assert abs((sx.max() - sx.min()) / (xs.max() - xs.min()) - s) < 0.1
    same = hand_fit.scaled_pixels(xs, ys, centre, np.array([1.0, 1.0]))
    assert np.array_equal(same[0], xs) and np.array_equal(same[1], ys)


def test_the_epipolar_shifts_hold_the_true_point_and_only_points_within_reach(rig) -> None:
    left, right = rig.camera("left"), rig.camera("right")
    shoulder = np.array([150.0, -250.0, 1800.0])
    hand = np.array([-60.0, -120.0, 1350.0])   # 490 mm from the shoulder
    uv = left.project(hand[None])[0]
    shifts = hand_fit.epipolar_shifts(uv, left, right, shoulder, 700.0)
    true = np.round(right.project(hand[None])[0] - uv).astype(int)
    assert any((shifts == true).all(axis=1))
    # Every shift lies within the band (a pixel each way, and the rounding) of the ray's image.
    ray = np.array([left.centre_world_mm + t * (hand - left.centre_world_mm)
                    for t in np.linspace(0.2, 2.5, 4000)])
    curve = right.project(ray) - uv
    gap = np.linalg.norm(shifts[:, None, :] - curve[None], axis=-1).min(axis=1)
    assert gap.max() < 1.5 * np.sqrt(2.0)
    # The ray's points within reach only: the near end of the line is not tried.
    far_off = np.round(right.project((left.centre_world_mm + 0.4 * (hand - left.centre_world_mm))
                                     [None])[0] - uv).astype(int)
    assert not any((np.abs(shifts - far_off) <= 1).all(axis=1))
    # A ray that passes further from the shoulder than the reach gives none.
    assert len(hand_fit.epipolar_shifts(uv, left, right, shoulder + [900.0, 0, 0], 700.0)) == 0
