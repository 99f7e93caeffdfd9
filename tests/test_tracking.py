"""Tracker core from the geometry itself: circle, constraints, matching, peak, never stuck."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from armcap_cli import body, config, geometry, tracking
from armcap_cli.rig import StereoRig

SETTINGS = config.load_config().settings
# Our own synthesis draws the arm to the hand centre (no sleeve over the hand): the measured
# hand is the hand centre, no skin offset to take back.
SUBJECT = dataclasses.replace(SETTINGS.subject, hand_skin_offset_mm=0.0, sleeve_sag_mm=0.0)
L1, L2 = SUBJECT.upper_arm_mm, SUBJECT.forearm_mm
HEAD = np.array([-60.0, -180.0, 1700.0])
SHOULDER = body.shoulder_from_head(HEAD, SUBJECT)


def _track(**changes) -> config.TrackSettings:
    import dataclasses
    return dataclasses.replace(SETTINGS.track, **changes)


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    R = geometry.rot_y(math.radians(-4.0)) @ geometry.rot_x(math.radians(0.7))
    centre = np.array([300.0, 6.0, -8.0])
    return StereoRig([[560, 0, 318], [0, 562, 236], [0, 0, 1]], [-0.18, 0.05, 0.001, -0.001, 0],
                     [[600, 0, 330], [0, 598, 245], [0, 0, 1]], [-0.12, 0.02, 0, 0.001, 0],
                     R, -R @ centre, (640, 480))


def _pose(theta_s, phi_s, theta_e, phi_e):
    E, H = body.angles_to_joints(np.radians([theta_s, phi_s, theta_e, phi_e]), SHOULDER,
                                 upper_arm_mm=L1, forearm_mm=L2)
    return E, H


def _true_alpha(circle: tracking.Circle, elbow: np.ndarray) -> float:
    v = elbow - circle.centre_mm
    return math.atan2(v @ circle.e2, v @ circle.e1)


# ---------------------------------------------------------------------------- circle


def test_every_circle_point_is_at_the_segment_lengths(rng) -> None:
    for _ in range(200):
        H = SHOULDER + rng.normal(size=3) * rng.uniform(80, L1 + L2 - 1)
        circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
        if circle is None:
            assert np.linalg.norm(H - SHOULDER) <= abs(L1 - L2)
            continue
        if circle.stretched:
            assert np.linalg.norm(H - SHOULDER) >= L1 + L2
            continue
        E = tracking.circle_points(circle, np.linspace(-np.pi, np.pi, 37))
        assert np.allclose(np.linalg.norm(E - SHOULDER, axis=1), L1, atol=1e-6)
        assert np.allclose(np.linalg.norm(E - H, axis=1), L2, atol=1e-6)


def test_alpha_zero_is_the_highest_point_in_the_vertical_plane() -> None:
    # Hand above and behind the shoulder too: where equations 1-5 would lose the quadrant.
    for angles in ([120, 30, 60, -30], [40, 100, 80, 0], [30, -30, 100, -60], [160, 60, 90, 20]):
        _, H = _pose(*angles)
        circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
        alphas = np.radians(np.arange(-180, 180, 0.25))
        E = tracking.circle_points(circle, alphas)
        e0 = tracking.circle_points(circle, np.array([0.0]))[0]
        assert np.argmin(E[:, 1]) in (np.argmin(np.abs(alphas)),)  # camera y is down
        normal = np.cross(H - SHOULDER, geometry.UP_CAM)
        assert abs((e0 - SHOULDER) @ normal) < 1e-6 * np.linalg.norm(normal) * L1


def test_alpha_zero_agrees_with_the_papers_equations_where_they_hold() -> None:
    # Equations 1-9 in the shoulder frame (Z up), for a hand below and in front of the shoulder.
    _, H = _pose(150, 70, 40, -20)
    h = geometry.cam_to_body(H - SHOULDER)
    sh = np.linalg.norm(h)
    tau = 0.5 * (L1 + sh + L2)
    omega = math.sqrt(tau * (tau - L1) * (tau - sh) * (tau - L2))
    theta1 = math.asin(abs(h[2]) / sh)
    theta2 = math.asin(2 * omega / (L1 * sh))
    theta_s = math.pi / 2 - (theta2 - theta1)
    phi_s = math.atan2(h[1], h[0])  # eq. 6, with the quadrant kept
    E_paper = L1 * np.array([math.sin(theta_s) * math.cos(phi_s),
                             math.sin(theta_s) * math.sin(phi_s), math.cos(theta_s)])
    circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
    E_ours = geometry.cam_to_body(tracking.circle_points(circle, np.array([0.0]))[0] - SHOULDER)
    assert np.allclose(E_ours, E_paper, atol=1e-6)


def test_stretched_too_short_and_vertical_cases() -> None:
    far = SHOULDER + np.array([0.0, 0.0, -(L1 + L2 + 30)])
    circle = tracking.elbow_circle(SHOULDER, far, upper_arm_mm=L1, forearm_mm=L2)
    assert circle.stretched and circle.radius_mm == 0.0
    assert np.allclose(circle.centre_mm, SHOULDER + (far - SHOULDER) * L1 / (L1 + L2))
    assert tracking.elbow_circle(SHOULDER, SHOULDER + [0, 0, abs(L1 - L2) * 0.5],
                                 upper_arm_mm=L1, forearm_mm=L2) is None
    below = SHOULDER + np.array([0.0, 400.0, 0.0])  # straight down: S-H along the up axis
    circle = tracking.elbow_circle(SHOULDER, below, upper_arm_mm=L1, forearm_mm=L2)
    assert np.isclose(np.linalg.norm(circle.e1), 1) and abs(circle.e1 @ [0, 1, 0]) < 1e-9
    E = tracking.circle_points(circle, np.linspace(-3, 3, 7))
    assert np.allclose(np.linalg.norm(E - below, axis=1), L2)


def test_true_elbow_lies_on_the_circle_and_angles_round_trip(rng) -> None:
    box = np.radians([[5, 175], [-45, 135], [5, 145], [-90, 45]])
    for a in rng.uniform(box[:, 0], box[:, 1], size=(300, 4)):
        E, H = body.angles_to_joints(a, SHOULDER, upper_arm_mm=L1, forearm_mm=L2)
        circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
        if circle is None or circle.radius_mm < 1e-3:
            continue
        back = tracking.circle_points(circle, np.array([_true_alpha(circle, E)]))[0]
        assert np.linalg.norm(back - E) < 1e-6
        assert np.allclose(body.joints_to_angles(SHOULDER, back, H)[[0, 2]], a[[0, 2]],
                           atol=1e-9)


# ---------------------------------------------------------------------------- constraints


def test_collision_constraint_on_hand_made_cases() -> None:
    torso_centre = HEAD + np.asarray(SUBJECT.torso.centre_from_head_mm)
    through = torso_centre + np.array([0.0, 0.0, 0.0])
    E = SHOULDER + (through - SHOULDER) / np.linalg.norm(through - SHOULDER) * L1
    H_in = E + np.array([0.0, 1.0, 0.0]) * L2
    assert body.arm_collides(SHOULDER, E, H_in, HEAD, SUBJECT, step_mm=10.0)
    E_out, H_out = _pose(90, 0, 10, 0)  # out to the side, nearly straight
    assert not body.arm_collides(SHOULDER, E_out, H_out, HEAD, SUBJECT, step_mm=10.0)


def test_speed_limit_is_measured_on_directions_near_the_poles() -> None:
    # Arm straight up: a tiny direction change can be a huge change of phi_s. That is legal.
    u0 = np.array([np.sin(0.01), 0.0, np.cos(0.01)])
    u1 = np.array([0.0, np.sin(0.01), np.cos(0.01)])   # phi_s turned by 90 deg
    f = np.array([0.0, 0.0, 1.0])
    to_cam = geometry.body_to_cam
    history = tracking.History().push(0.0, np.stack([to_cam(u0), to_cam(f)]), 0.0)
    candidates = np.stack([np.stack([to_cam(u1), to_cam(f)]),
                           np.stack([to_cam(np.array([1.0, 0, 0])), to_cam(f)])])
    reasons = tracking.temporal_reasons(candidates, 1 / 30, history,
                                        max_speed_rad_s=math.radians(400),
                                        max_accel_rad_s2=math.radians(4000), tolerance_rad=0.0)
    assert reasons.tolist() == [tracking.LEGAL, tracking.SPEED]


def test_acceleration_limit_uses_the_constant_velocity_prediction() -> None:
    def d(angle):
        return np.stack([[np.sin(angle), 0, np.cos(angle)], [0, 0, 1.0]])
    step = math.radians(10)  # 300 deg/s: allowed speed
    history = tracking.History().push(0.0, d(0.0), 0.0).push(1 / 30, d(step), 0.0)
    keep_going, stop_dead = d(2 * step), d(step)
    reasons = tracking.temporal_reasons(np.stack([keep_going, stop_dead]), 2 / 30, history,
                                        max_speed_rad_s=math.radians(400),
                                        max_accel_rad_s2=math.radians(4000), tolerance_rad=0.0)
    # Stopping from 300 deg/s in 1/30 s is 9000 deg/s^2.
    assert reasons.tolist() == [tracking.LEGAL, tracking.ACCEL]


# ---------------------------------------------------------------------------- matching


def _draw_arm(rig: StereoRig, camera: str, S, E, H, n: int = 400) -> np.ndarray:
    sil = np.zeros((480, 640), np.uint8)
    pts = rig.camera(camera).project(body.arm_samples(S, E[None], H, n)[0])
    for p in np.rint(pts).astype(int):
        if 0 <= p[0] < 640 and 0 <= p[1] < 480:
            sil[p[1], p[0]] = 1
    return sil


def test_own_synthesis_scores_one_at_its_alpha_and_less_elsewhere(rig: StereoRig) -> None:
    E, H = _pose(110, 40, 70, -30)
    circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
    true_alpha = _true_alpha(circle, E)
    alphas = true_alpha + np.radians(np.arange(-180, 180, 5.0))
    elbows = tracking.circle_points(circle, alphas)
    sil = _draw_arm(rig, "left", SHOULDER, E, H)
    values = tracking.silhouette_values(sil, body_value=0.5, soft_radius_px=0)
    px = rig.camera("left").project(body.arm_samples(SHOULDER, elbows, H, 40))
    score = tracking.silhouette_similarity(px, values, width_px=1)
    k0 = int(np.argmin(np.abs(alphas - true_alpha)))
    assert score[k0] == pytest.approx(1.0)
    far = np.abs(body.wrap_angle(alphas - true_alpha)) > np.radians(12)
    assert score[far].max() < 0.9


def test_wider_arm_sharpens_but_keeps_the_peak(rig: StereoRig) -> None:
    E, H = _pose(100, 20, 60, -20)
    circle = tracking.elbow_circle(SHOULDER, H, upper_arm_mm=L1, forearm_mm=L2)
    true_alpha = _true_alpha(circle, E)
    alphas = true_alpha + np.radians(np.arange(-90, 91, 2.0))
    sil = cv2.dilate(_draw_arm(rig, "right", SHOULDER, E, H), np.ones((9, 9), np.uint8))
    values = tracking.silhouette_values(sil, body_value=0.5, soft_radius_px=0)
    px = rig.camera("right").project(body.arm_samples(
        SHOULDER, tracking.circle_points(circle, alphas), H, 40))
    peaks = []
    for width in (1, 3, 5):
        score = tracking.silhouette_similarity(px, values, width_px=width)
        peaks.append(alphas[np.argmax(score)])
    assert np.ptp(peaks) <= np.radians(4)
    assert abs(np.mean(peaks) - true_alpha) <= np.radians(6)


def test_soft_match_prefers_the_middle_of_a_thick_sleeve() -> None:
    sil = np.zeros((100, 100), np.uint8)
    sil[40:61, 10:90] = 1
    values = tracking.silhouette_values(sil, body_value=0.5, soft_radius_px=10)
    middle = np.stack([np.linspace(15, 85, 30), np.full(30, 50.0)], axis=-1)
    edge = middle + [0.0, 8.0]
    score = tracking.silhouette_similarity(np.stack([middle, edge]), values, width_px=1)
    binary = tracking.silhouette_similarity(
        np.stack([middle, edge]), tracking.silhouette_values(sil, body_value=0.5,
                                                             soft_radius_px=0), width_px=1)
    assert binary[0] == binary[1] == 1.0
    assert score[0] > score[1]


def test_find_peak_both_ways() -> None:
    n = 90
    x = np.arange(n)
    score = np.exp(-0.5 * ((x - 60.3) / 6) ** 2) + 0.3 * np.exp(-0.5 * ((x - 20) / 3) ** 2)
    legal = np.ones(n, bool)
    i, off = tracking.find_peak(score, legal, method="exhaustive", plateau=0.0)
    assert i == 60 and 0 < off < 0.5
    legal[40:] = False  # the main peak is illegal: the best legal alpha wins
    i, _ = tracking.find_peak(score, legal, method="exhaustive", plateau=0.0)
    assert i == 20
    legal = np.zeros(n, bool)
    legal[45:80] = True  # the slope climb starts mid-arc and walks uphill
    i, _ = tracking.find_peak(score, legal, method="slope", plateau=0.0)
    assert i == 60


@pytest.mark.parametrize("vertex", [-0.45, -0.2, 0.0, 0.3, 0.49])
def test_refine_peak_finds_a_parabola_s_vertex_from_five_points_or_three(vertex: float
                                                                         ) -> None:
    x = np.arange(12, dtype=float)
    score = 1.0 - 0.01 * (x - 6 - vertex) ** 2
    legal = np.ones(12, bool)
    assert tracking.refine_peak(score, legal, 6) == pytest.approx(vertex, abs=1e-9)
    legal[8] = False          # at the arc's end: the three points there
    assert tracking.refine_peak(score, legal, 6) == pytest.approx(vertex, abs=1e-9)
    legal[7] = False          # no legal neighbour on one side: the grid point
    assert tracking.refine_peak(score, legal, 6) == 0.0
    assert tracking.refine_peak(-score, np.ones(12, bool), 6) == 0.0   # a valley is no peak


def test_refine_peak_is_steady_on_a_flat_top() -> None:
    # A top as flat as s1's frame 53 (its second difference -0.0054), each similarity
    # jittered by 0.001 (as silhouettes a few pixels apart on another CPU jitter it): the
    # offset moves 2-3x less than a three-point parabola's would.
    rng = np.random.default_rng(3)
    x = np.arange(20, dtype=float)
    top = 0.8 + 0.05 * np.exp(-0.5 * ((x - 10.2) / 3.0) ** 2)
    legal = np.ones(20, bool)
    five, three = [], []
    for _ in range(400):
        s = top + rng.normal(0.0, 0.001, 20)
        five.append(tracking.refine_peak(s, legal, 10))
        a, b, c = s[9:12]
        three.append(float(np.clip(0.5 * (a - c) / (a - 2 * b + c), -0.5, 0.5)))
    assert np.std(five) < 0.5 * np.std(three), (np.std(five), np.std(three))
    assert abs(np.mean(five) - 0.2) < 0.03


# ---------------------------------------------------------------------------- one frame


def test_track_frame_finds_a_rendered_pose_and_marks_missing_points(rig: StereoRig) -> None:
    E, H = _pose(115, 30, 75, -25)
    sils = {c: _draw_arm(rig, c, SHOULDER, E, H) for c in ("left", "right")}
    sils = {c: cv2.dilate(s, np.ones((5, 5), np.uint8)) for c, s in sils.items()}
    settings = _track(alpha_step_rad=math.radians(1.0))
    result, curve, history = tracking.track_frame(3, 0.1, HEAD, H, sils, rig, SUBJECT, settings,
                                                  tracking.History())
    assert result.status == tracking.OK
    assert np.linalg.norm(result.elbow_mm - E) < 15.0
    assert np.allclose(result.angles_rad, body.joints_to_angles(SHOULDER, result.elbow_mm, H))
    assert history.time_s == (0.1,)
    assert curve.similarity.shape == curve.reason.shape == (360,)
    assert set(np.unique(curve.reason)) <= set(range(len(tracking.REASONS)))
    nan3 = np.full(3, np.nan)
    no_hand, _, same = tracking.track_frame(4, 0.13, HEAD, nan3, sils, rig, SUBJECT, settings,
                                            history)
    assert no_hand.status == tracking.NO_HAND and np.isnan(no_hand.elbow_mm).all()
    assert np.allclose(no_hand.shoulder_mm, SHOULDER) and same == history
    no_head, _, _ = tracking.track_frame(5, 0.16, nan3, H, sils, rig, SUBJECT, settings, history)
    assert no_head.status == tracking.NO_HEAD and np.isnan(no_head.shoulder_mm).all()
    close = SHOULDER + [0.0, 0.0, -20.0]
    too_close, _, _ = tracking.track_frame(6, 0.2, HEAD, close, sils, rig, SUBJECT, settings,
                                           history)
    assert too_close.status == tracking.NO_LEGAL_POSE


def test_never_stuck_relaxes_the_temporal_limits(rig: StereoRig) -> None:
    E, H = _pose(115, 30, 75, -25)
    sils = {c: cv2.dilate(_draw_arm(rig, c, SHOULDER, E, H), np.ones((5, 5), np.uint8))
            for c in ("left", "right")}
    # A history with the arm pointing straight up a frame ago: nothing is reachable.
    up = np.stack([geometry.UP_CAM, geometry.UP_CAM])
    history = tracking.History().push(0.0, up, 0.0)
    result, curve, _ = tracking.track_frame(1, 1 / 30, HEAD, H, sils, rig, SUBJECT,
                                            SETTINGS.track, history)
    assert result.status == tracking.REACQUIRED
    assert np.linalg.norm(result.elbow_mm - E) < 30.0
    assert (curve.reason == tracking.SPEED).any()
    # Half a second later the old estimate no longer binds.
    later, _, _ = tracking.track_frame(20, 0.7, HEAD, H, sils, rig, SUBJECT, SETTINGS.track,
                                       history)
    assert later.status == tracking.OK


@pytest.mark.parametrize("offset", [8.0, 15.0])
def test_track_frame_places_the_hand_centre_behind_the_skin(rig: StereoRig, offset: float
                                                            ) -> None:
    # A nearly straight arm, where a hand point beyond the hand centre straightens the circle:
    # measured at its skin's centre `offset` along the forearm, the hand is put back, and the
    # elbow is found where it is; taken as the hand centre itself, the elbow is far off.
    E, H = _pose(100, 20, 35, -20)
    sils = {c: cv2.dilate(_draw_arm(rig, c, SHOULDER, E, H), np.ones((5, 5), np.uint8))
            for c in ("left", "right")}
    skin = H + offset * (H - E) / np.linalg.norm(H - E)
    settings = _track(alpha_step_rad=math.radians(1.0), reach_slack_mm=0.0)
    told = dataclasses.replace(SUBJECT, hand_skin_offset_mm=offset)
    found, _, _ = tracking.track_frame(0, 0.0, HEAD, skin, sils, rig, told, settings,
                                       tracking.History())
    naive, _, _ = tracking.track_frame(0, 0.0, HEAD, skin, sils, rig, SUBJECT, settings,
                                       tracking.History())
    assert found.status == naive.status == tracking.OK
    f = (H - E) / np.linalg.norm(H - E)
    n = (skin - SHOULDER) / np.linalg.norm(skin - SHOULDER)
    assert np.linalg.norm(found.hand_mm - H) <= offset * np.linalg.norm(f - (f @ n) * n) + 1e-6
    assert np.array_equal(naive.hand_mm, skin)
    err, err_naive = (np.linalg.norm(r.elbow_mm - E) for r in (found, naive))
    assert err < 8.0 and err_naive > 2 * err + 5.0
