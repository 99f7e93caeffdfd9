"""The hand's skin offset, found per session (`subject.hand_skin_offset_mm: auto`)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from test_tracking import HEAD, SHOULDER, SUBJECT, _pose, _track
from test_tracking import rig as rig  # noqa: F401  (the fixture)

from armcap_cli import skin_offset


def test_choose_takes_the_best_mean_over_frames_every_offset_could_pose() -> None:
    offsets = (0.0, 4.0, 8.0)
    scores = np.array([[0.50, 0.60, 0.55],
                       [0.70, 0.72, 0.71],
                       [0.90, np.nan, 0.10]])   # not posed at 4 mm: left out for all
    est = skin_offset.choose(scores, offsets)
    assert est.offset_mm == 4.0 and est.frames == 2
    assert est.mean_similarity == pytest.approx((0.60, 0.66, 0.63))
    # a tie keeps the smaller offset; no common frame leaves the paper's hand
    assert skin_offset.choose(np.array([[0.5, 0.7, 0.7]]), offsets).offset_mm == 4.0
    none = skin_offset.choose(np.array([[np.nan, 0.5, 0.5]]), offsets)
    assert none.offset_mm == 0.0 and none.frames == 0


def _sleeve(rig, camera: str, S, E, H, radius_mm: float = 45.0) -> np.ndarray:
    """A silhouette of the arm as a sleeve of `radius_mm` (discs along both segments)."""
    from armcap_cli import tracking
    sil = np.zeros((480, 640), np.uint8)
    cam = rig.camera(camera)
    pts = tracking.arm_samples(S, E[None], H, 60)[0]
    for p, z in zip(cam.project(pts), cam.depth_mm(pts), strict=True):
        cv2.circle(sil, tuple(int(v) for v in np.rint(p)), int(round(cam.K[0, 0] * radius_mm / z)),
                   1, -1)
    return sil


# Nearly straight arms, where the circle is most sensitive to |SH|: one frame alone may be off by
# a grid step (the silhouette slightly prefers a more bent arm), a few frames together are not.
POSES = [(90, 10, 20, 0), (100, 20, 25, -20), (80, 0, 30, 10), (95, 30, 20, -30),
         (110, 15, 30, 0), (85, 25, 25, -10)]


@pytest.mark.parametrize("true_mm", [0.0, 4.0, 8.0, 12.0])
def test_the_offset_the_skin_was_measured_with_explains_the_silhouettes_best(rig, true_mm
                                                                             ) -> None:
    # Our own synthesis draws the arm to the hand centre; the measured hand is its skin's
    # centre `true_mm` out along the forearm.
    offsets = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
    settings = _track(reach_slack_mm=0.0, alpha_step_rad=np.radians(1.0))
    rows = []
    for pose in POSES:
        E, H = _pose(*pose)
        sils = {c: _sleeve(rig, c, SHOULDER, E, H) for c in ("left", "right")}
        skin = H + true_mm * (H - E) / np.linalg.norm(H - E)
        rows.append(skin_offset.frame_scores(0, 0.0, HEAD, skin, sils, rig, SUBJECT, settings,
                                             offsets_mm=offsets))
    est = skin_offset.choose(np.array(rows), offsets)
    assert est.frames == len(POSES)
    assert est.offset_mm == true_mm
    # the subject's own offset plays no part: each offset is tried as given
    E, H = _pose(*POSES[0])
    sils = {c: _sleeve(rig, c, SHOULDER, E, H) for c in ("left", "right")}
    other = dataclasses.replace(SUBJECT, hand_skin_offset_mm=12.0)
    np.testing.assert_array_equal(
        skin_offset.frame_scores(0, 0.0, HEAD, H, sils, rig, other, settings,
                                 offsets_mm=offsets),
        skin_offset.frame_scores(0, 0.0, HEAD, H, sils, rig, SUBJECT, settings,
                                 offsets_mm=offsets))
