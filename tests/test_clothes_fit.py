"""What the clothes do to the images, found per session (`subject.hand_skin_offset_mm: auto`,
`subject.sleeve_sag_mm: auto`)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from test_tracking import HEAD, SHOULDER, SUBJECT, _pose, _track
from test_tracking import rig as rig  # noqa: F401  (the fixture)

from armcap_cli import body, clothes_fit


def test_choose_takes_the_best_mean_over_frames_every_offset_could_pose() -> None:
    offsets = (0.0, 4.0, 8.0)
    scores = np.array([[0.50, 0.60, 0.55],
                       [0.70, 0.72, 0.71],
                       [0.90, np.nan, 0.10]])   # not posed at 4 mm: left out for all
    est = clothes_fit.choose("hand_skin_offset_mm", scores, offsets)
    assert est.value_mm == 4.0 and est.frames == 2
    assert est.mean_similarity == pytest.approx((0.60, 0.66, 0.63))
    # a tie keeps the smaller offset; no common frame leaves the paper's hand
    assert clothes_fit.choose("hand_skin_offset_mm", np.array([[0.5, 0.7, 0.7]]),
                              offsets).value_mm == 4.0
    none = clothes_fit.choose("hand_skin_offset_mm", np.array([[np.nan, 0.5, 0.5]]), offsets)
    assert none.value_mm == 0.0 and none.frames == 0


def _sleeve(rig, camera: str, S, E, H, radius_mm: float = 45.0, sag_mm: float = 0.0
            ) -> np.ndarray:
    """A silhouette of the arm as a sleeve of `radius_mm` (discs along both segments) that
    hangs `sag_mm` below the elbow."""
    sil = np.zeros((480, 640), np.uint8)
    cam = rig.camera(camera)
    pts = body.sleeve_samples(S, E[None], H, 60, sag_mm)[0]
    for p, z in zip(cam.project(pts), cam.depth_mm(pts), strict=True):
        cv2.circle(sil, tuple(int(v) for v in np.rint(p)), int(round(cam.K[0, 0] * radius_mm / z)),
                   1, -1)
    return sil


# Nearly straight arms, where the circle is most sensitive to |SH|: one frame alone may be off by
# a grid step (the silhouette slightly prefers a more bent arm), a few frames together are not.
POSES = [(90, 10, 20, 0), (100, 20, 25, -20), (80, 0, 30, 10), (95, 30, 20, -30),
         (110, 15, 30, 0), (85, 25, 25, -10)]


def _estimate(rig, setting: str, values: tuple[float, ...], scenes, subject=SUBJECT):
    """clothes_fit's estimate of `setting` over frames [(silhouettes, measured hand), ...]."""
    settings = _track(reach_slack_mm=0.0, alpha_step_rad=np.radians(1.0))
    rows = [clothes_fit.frame_scores(setting, 0, 0.0, HEAD, hand, sils, rig, subject, settings,
                                     values_mm=values) for sils, hand in scenes]
    return clothes_fit.choose(setting, np.array(rows), values)


@pytest.mark.parametrize("true_mm", [0.0, 4.0, 8.0, 12.0])
def test_the_offset_the_skin_was_measured_with_explains_the_silhouettes_best(rig, true_mm
                                                                             ) -> None:
    # Our own synthesis draws the arm to the hand centre; the measured hand is its skin's
    # centre `true_mm` out along the forearm.
    offsets = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
    scenes = []
    for pose in POSES:
        E, H = _pose(*pose)
        scenes.append(({c: _sleeve(rig, c, SHOULDER, E, H) for c in ("left", "right")},
                       H + true_mm * (H - E) / np.linalg.norm(H - E)))
    est = _estimate(rig, "hand_skin_offset_mm", offsets, scenes)
    assert est.setting == "hand_skin_offset_mm" and est.frames == len(POSES)
    assert est.value_mm == true_mm
    # the subject's own offset plays no part: each offset is tried as given
    other = dataclasses.replace(SUBJECT, hand_skin_offset_mm=12.0)
    assert _estimate(rig, "hand_skin_offset_mm", offsets, scenes[:1], other
                     ).mean_similarity == _estimate(rig, "hand_skin_offset_mm", offsets,
                                                    scenes[:1]).mean_similarity


@pytest.mark.parametrize("true_mm", [0.0, 8.0, 16.0])
def test_the_sag_the_sleeve_hangs_by_explains_the_silhouettes_best(rig, true_mm) -> None:
    # The measured hand is the hand itself; the sleeve's silhouette hangs `true_mm` low.
    sags = clothes_fit.GRID_MM["sleeve_sag_mm"]
    scenes = []
    for pose in POSES:
        E, H = _pose(*pose)
        scenes.append(({c: _sleeve(rig, c, SHOULDER, E, H, sag_mm=true_mm)
                        for c in ("left", "right")}, H))
    est = _estimate(rig, "sleeve_sag_mm", sags, scenes)
    assert est.setting == "sleeve_sag_mm" and est.frames == len(POSES)
    assert est.value_mm == true_mm


@pytest.mark.parametrize("photo_weight", [0.0, 0.2])
def test_candidates_by_sag_are_those_of_each_sag_alone(rig, photo_weight) -> None:
    # The estimate's shortcut (the circles, constraints and stereo cue once for all sags) must
    # give exactly what the tracker computes with each sag, near full reach too (layers).
    from armcap_cli import tracking

    settings = dataclasses.replace(_track(alpha_step_rad=np.radians(2.0)),
                                   photo_weight=photo_weight, cameras="both")
    noise = np.random.default_rng(3).normal(120.0, 40.0, (2, 480, 640)).astype(np.float32)
    grey = {"left": cv2.blur(noise[0], (5, 5)), "right": cv2.blur(noise[1], (5, 5))}
    sags = (0.0, 6.0, 14.0)
    for pose in POSES[:3]:
        E, H = _pose(*pose)
        sils = {c: _sleeve(rig, c, SHOULDER, E, H, sag_mm=10.0) for c in ("left", "right")}
        got = tracking.frame_candidates_by_sag(0, 0.0, HEAD, H, sils, rig, SUBJECT, settings,
                                               sags, grey=grey)
        for sag, c in zip(sags, got, strict=True):
            alone = tracking.frame_candidates(0, 0.0, HEAD, H, sils, rig,
                                              dataclasses.replace(SUBJECT, sleeve_sag_mm=sag),
                                              settings, grey=grey)
            np.testing.assert_array_equal(c.score, alone.score)
            assert (c.status, c.note, c.slide_residual_mm) == \
                (alone.status, alone.note, alone.slide_residual_mm)
        assert not np.array_equal(got[0].score, got[2].score)
