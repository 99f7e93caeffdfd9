"""Does a hand candidate end an arm the silhouette shows? Drawn arms, the tracker's geometry, the
asymmetric distorted rig of conftest."""

from __future__ import annotations

import math

import cv2
import numpy as np

from armcap_cli import arm_end, body, config
from armcap_cli.foreground import SIL_ARM, SIL_BODY, body_area_mask
from armcap_cli.rig import CAMERAS, StereoRig

SETTINGS = config.load_config().settings
SUBJECT = SETTINGS.subject
LIMITS = SETTINGS.track.limits
HEAD = np.array([-60.0, -180.0, 1700.0])
SHOULDER = body.shoulder_from_head(HEAD, SUBJECT)


def _pose(theta_s, phi_s, theta_e, phi_e):
    return body.angles_to_joints(np.radians([theta_s, phi_s, theta_e, phi_e]), SHOULDER,
                                 upper_arm_mm=SUBJECT.upper_arm_mm, forearm_mm=SUBJECT.forearm_mm)


def _silhouettes(rig: StereoRig, E: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, ...]:
    """Both views: the body model's head and torso as foreground on the body area, and the arm
    S-E-H drawn 15 px thick as arm, up to the hand (the hand itself is a disc at H)."""
    out = []
    for cam in CAMERAS:
        camera = rig.camera(cam)
        sil = np.where(body_area_mask(HEAD, SUBJECT, camera, (640, 480), margin_px=0.0),
                       SIL_BODY, 0).astype(np.uint8)
        arm = np.zeros((480, 640), np.uint8)
        pts = np.rint(camera.project(np.stack([SHOULDER, E, H]))).astype(np.int32)
        cv2.polylines(arm, [pts.reshape(-1, 1, 2)], False, 1, 15)
        cv2.circle(arm, tuple(int(v) for v in pts[2]), 12, 1, -1)
        sil[(arm > 0) & (sil == 0)] = SIL_ARM
        out.append(sil)
    return tuple(out)


def _scores(rig, E, H, hands):
    return arm_end.arm_end_scores(SHOULDER, np.asarray(hands, float), HEAD,
                                  _silhouettes(rig, E, H), rig, SUBJECT, LIMITS)


def test_the_hand_at_the_end_of_the_arm_beats_points_along_it_and_on_the_body(rig) -> None:
    # The upper arm out to the side and down, the forearm hanging; the checks a skin-coloured
    # shirt could put within reach: on the forearm's sleeve, on the upper arm's, on the torso.
    E, H = _pose(120, 0, 60, 0)
    assert not body.arm_collides(SHOULDER, E, H, HEAD, SUBJECT, step_mm=20.0)
    assert body.within_limits(body.joints_to_angles(SHOULDER, E, H), LIMITS)
    forearm_check = E + 0.45 * (H - E)
    upper_arm_check = SHOULDER + 0.8 * (E - SHOULDER)
    torso_check = HEAD + np.asarray(SUBJECT.torso.centre_from_head_mm) \
        - [0.0, 0.0, SUBJECT.torso.radii_mm[1]]
    hand, fore, upper, torso = _scores(rig, E, H, [H, forearm_check, upper_arm_check,
                                                   torso_check])
    assert hand > 0.9
    # The silhouette goes on beyond a check on the sleeve: the rest of the arm.
    assert fore < hand - 0.3
    assert np.isnan(upper) or upper < hand - 0.3
    # An arm to the torso's front runs over the body area, which says nothing (0.5).
    assert np.isnan(torso) or torso < hand - 0.3


def test_a_point_nearer_the_shoulder_than_the_elbow_can_fold_has_no_legal_arm(rig) -> None:
    # Flexion stops at theta_e 145 deg: the hand comes no nearer the shoulder than
    # sqrt(L1^2 + L2^2 - 2 L1 L2 cos 35deg), about 215 mm for 290 and 360 mm segments.
    E, H = _pose(120, 0, 60, 0)
    L1, L2 = SUBJECT.upper_arm_mm, SUBJECT.forearm_mm
    nearest = math.sqrt(L1**2 + L2**2 - 2 * L1 * L2 * math.cos(math.radians(35.0)))
    out = (SHOULDER - HEAD) / np.linalg.norm(SHOULDER - HEAD)
    near, far = _scores(rig, E, H, [SHOULDER + (nearest - 30.0) * out,
                                    SHOULDER + (nearest + 30.0) * out])
    assert np.isnan(near)
    assert np.isfinite(far)


def test_only_arm_pixels_beyond_the_hand_count_against_it(rig) -> None:
    # A hand held in front of the body has the body's foreground all round it. That is no
    # arm going on beyond the hand; the same pixels labelled arm (the rest of an arm past a
    # sleeve's check) are.
    E, H = _pose(120, 90, 90, 0)
    around = []
    for cam in CAMERAS:
        camera = rig.camera(cam)
        disc = np.zeros((480, 640), np.uint8)
        u, v = np.rint(camera.project(H[None])[0]).astype(int)
        reach_px = 0.8 * SUBJECT.forearm_mm * camera.K[0, 0] / camera.depth_mm(H)  # past beyond
        cv2.circle(disc, (int(u), int(v)), int(reach_px), 1, -1)
        around.append(disc > 0)
    sils = _silhouettes(rig, E, H)
    on_body, on_arm = (tuple(np.where(d, label, s).astype(np.uint8)
                             for s, d in zip(sils, around, strict=True))
                       for label in (SIL_BODY, SIL_ARM))
    body_score, arm_score = (
        arm_end.arm_end_scores(SHOULDER, H[None], HEAD, s, rig, SUBJECT, LIMITS)[0]
        for s in (on_body, on_arm))
    assert body_score >= 0.5
    assert arm_score < body_score - 0.3


def test_a_hand_measured_just_beyond_full_reach_ends_an_arm_bent_within_the_slack(rig) -> None:
    # The arm across the front of the body, the elbow bent 25 deg; noise in the shoulder and
    # the hand puts the hand 10 mm beyond the arm's full reach, where the only pose, the
    # straight arm, runs into the torso. Within the reach test's slack the arm may bend, as
    # the real one does; farther out, no arm reaches.
    E, H = _pose(140, 115, 25, -90)
    assert body.within_limits(body.joints_to_angles(SHOULDER, E, H), LIMITS)
    assert not body.arm_collides(SHOULDER, E, H, HEAD, SUBJECT, step_mm=20.0)
    full = SUBJECT.upper_arm_mm + SUBJECT.forearm_mm
    out = (H - SHOULDER) / np.linalg.norm(H - SHOULDER)
    beyond, far = SHOULDER + (full + 10.0) * out, SHOULDER + (full + 60.0) * out
    sils = _silhouettes(rig, E, H)

    def scores(slack_mm):
        return arm_end.arm_end_scores(SHOULDER, np.stack([beyond, far]), HEAD, sils, rig,
                                      SUBJECT, LIMITS, slack_mm=slack_mm)

    assert np.all(np.isnan(scores(0.0)))
    bent, too_far = scores(50.0)
    assert bent >= arm_end.BODY_VALUE and np.isnan(too_far)   # over the body: 0.5 at best
