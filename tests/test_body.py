"""body.py against the session contract's formulas, written out here independently."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from armcap_cli import body
from armcap_cli.config import AngleLimits

DEG = math.pi / 180.0


# ---------------------------------------------------------------------------- the contract, again


def _Rz(a: float) -> np.ndarray:  # turns +X towards +Y
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                     [0.0, 0.0, 1.0]])


def _Ry(b: float) -> np.ndarray:  # turns +Z towards +X
    return np.array([[math.cos(b), 0.0, math.sin(b)], [0.0, 1.0, 0.0],
                     [-math.sin(b), 0.0, math.cos(b)]])


def _to_body(v_cam: np.ndarray) -> np.ndarray:
    """X = camera +x, Y = camera -z, Z = camera -y."""
    return np.array([v_cam[0], -v_cam[2], -v_cam[1]])


def _to_cam(v_body: np.ndarray) -> np.ndarray:
    return np.array([v_body[0], -v_body[2], -v_body[1]])


def _contract_angles(S: np.ndarray, E: np.ndarray, H: np.ndarray) -> np.ndarray:
    u = _to_body((E - S) / np.linalg.norm(E - S))
    theta_s = math.acos(u[2])
    phi_s = math.atan2(u[1], u[0])
    R_s = _Rz(phi_s) @ _Ry(theta_s) @ _Rz(-phi_s)
    v = R_s.T @ _to_body((H - E) / np.linalg.norm(H - E))
    return np.array([theta_s, phi_s, math.acos(v[2]), math.atan2(v[1], v[0])])


def _contract_joints(angles: np.ndarray, S: np.ndarray, upper: float, fore: float):
    theta_s, phi_s, theta_e, phi_e = angles
    R_s = _Rz(phi_s) @ _Ry(theta_s) @ _Rz(-phi_s)
    u = R_s @ np.array([0.0, 0.0, 1.0])
    v = np.array([math.sin(theta_e) * math.cos(phi_e), math.sin(theta_e) * math.sin(phi_e),
                  math.cos(theta_e)])
    E = S + upper * _to_cam(u)
    return E, E + fore * _to_cam(R_s @ v)


def _random_table1_angles(rng: np.random.Generator, n: int, margin_deg: float = 1.0
                          ) -> np.ndarray:
    """Poses inside Table 1, away from the poles where a phi is undefined."""
    m = margin_deg
    lo = np.array([10 + m, -45, 10 + m, -90]) * DEG
    hi = np.array([170 - m, 135, 145, 45]) * DEG
    return rng.uniform(lo, hi, (n, 4))


def _limits(**overrides) -> AngleLimits:
    values = dict(theta_s_rad=(0.0, math.pi), phi_s_rad=(-45 * DEG, 135 * DEG),
                  theta_e_rad=(0.0, 145 * DEG), phi_e_rad=(-90 * DEG, 45 * DEG),
                  undefined_within_rad=10 * DEG)
    values.update(overrides)
    return AngleLimits(**values)


S0 = np.array([170.0, 230.0, 2070.0])  # a left shoulder 2 m in front of the left camera


# ---------------------------------------------------------------------------- angles and joints


def test_shoulder_rotation_is_the_contract_product(rng):
    for theta, phi in rng.uniform([0, -math.pi], [math.pi, math.pi], (50, 2)):
        expected = _Rz(phi) @ _Ry(theta) @ _Rz(-phi)
        got = body.shoulder_rotation(theta, phi)
        np.testing.assert_allclose(got, expected, atol=1e-14)
        u = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                      math.cos(theta)])
        np.testing.assert_allclose(got @ [0.0, 0.0, 1.0], u, atol=1e-14)  # +Z onto the arm


def test_joints_to_angles_matches_contract_on_random_poses(rng):
    for _ in range(200):
        E = S0 + rng.normal(size=3) * 200.0
        H = E + rng.normal(size=3) * 250.0
        got = body.joints_to_angles(S0, E, H)
        np.testing.assert_allclose(got, _contract_angles(S0, E, H), atol=1e-10)


def test_angles_to_joints_matches_contract(rng, settings):
    sub = settings.subject
    angles = _random_table1_angles(rng, 200)
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=sub.upper_arm_mm,
                                 forearm_mm=sub.forearm_mm)
    for a, e, h in zip(angles, E, H, strict=True):
        e_ref, h_ref = _contract_joints(a, S0, sub.upper_arm_mm, sub.forearm_mm)
        np.testing.assert_allclose(e, e_ref, atol=1e-9)
        np.testing.assert_allclose(h, h_ref, atol=1e-9)


def test_round_trip_over_the_whole_table1_box(rng):
    angles = _random_table1_angles(rng, 5000)
    # Include the box's corners and edges (still away from the poles).
    corners = np.array(np.meshgrid([11, 90, 169], [-45, 0, 135], [11, 145], [-90, 45])
                       ).reshape(4, -1).T * DEG
    angles = np.concatenate([angles, corners])
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=290.0, forearm_mm=360.0)
    back = body.joints_to_angles(S0, E, H)
    np.testing.assert_allclose(back, angles, atol=1e-9)


def test_segment_lengths_are_kept(rng):
    angles = rng.uniform([0, -math.pi, 0, -math.pi], [math.pi, math.pi, math.pi, math.pi],
                         (500, 4))
    shoulders = rng.normal(size=(500, 3)) * 100 + S0
    E, H = body.angles_to_joints(angles, shoulders, upper_arm_mm=287.5, forearm_mm=351.25)
    np.testing.assert_allclose(np.linalg.norm(E - shoulders, axis=1), 287.5, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(H - E, axis=1), 351.25, rtol=1e-12)


def test_broadcasts_over_a_grid_of_poses(rng):
    angles = _random_table1_angles(rng, 35).reshape(5, 7, 4)
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=290.0, forearm_mm=360.0)
    assert E.shape == H.shape == (5, 7, 3)
    E1, H1 = body.angles_to_joints(angles[2, 3], S0, upper_arm_mm=290.0, forearm_mm=360.0)
    np.testing.assert_allclose(E[2, 3], E1)
    np.testing.assert_allclose(H[2, 3], H1)
    assert body.joints_to_angles(S0, E, H).shape == (5, 7, 4)


def test_phi_is_wrapped_to_the_half_open_interval():
    assert body.wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert body.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert body.wrap_angle(0.5 + 4 * math.pi) == pytest.approx(0.5)
    assert body.wrap_angle(-0.5 - 2 * math.pi) == pytest.approx(-0.5)
    E = S0 + np.array([-1.0, 0.0, 1e-300])  # straight out to the right, exactly on the cut
    assert body.joints_to_angles(S0, E, E + [0, 1.0, 0])[1] == pytest.approx(math.pi)


# ---------------------------------------------------------------------------- anatomy


def _fk(theta_s, phi_s, theta_e=0.0, phi_e=0.0):
    E, H = body.angles_to_joints(np.array([theta_s, phi_s, theta_e, phi_e]) * DEG, S0,
                                 upper_arm_mm=300.0, forearm_mm=400.0)
    return E - S0, H - E


@pytest.mark.parametrize(("theta_s", "phi_s", "upper_cam"), [
    (90, 0, [300, 0, 0]),       # arm out to the subject's left: camera +x
    (90, 90, [0, 0, -300]),     # arm forward, towards the camera: camera -z
    (90, -90, [0, 0, 300]),     # arm backward
    (0, 37, [0, -300, 0]),      # arm up: camera -y, whatever phi_s
    (180, 37, [0, 300, 0]),     # arm down
    (90, 135, [-300 / 2**.5, 0, -300 / 2**.5]),  # across the chest: to the right and forward
])
def test_shoulder_angles_read_anatomically(theta_s, phi_s, upper_cam):
    upper, fore = _fk(theta_s, phi_s)
    np.testing.assert_allclose(upper, upper_cam, atol=1e-9)
    np.testing.assert_allclose(fore, np.array(upper_cam) * 400 / 300, atol=1e-9)  # straight


@pytest.mark.parametrize(("theta_s", "phi_s", "theta_e", "phi_e", "fore_cam"), [
    (0, 0, 90, 0, [400, 0, 0]),      # arm up, forearm bent to the subject's left
    (0, 0, 90, 90, [0, 0, -400]),    # arm up, forearm bent towards the camera
    (90, 0, 90, 0, [0, 400, 0]),     # arm out to the side: phi_e = 0 bends it down
    (90, 0, 90, 90, [0, 0, -400]),   # arm out to the side, forearm forward
    (90, 90, 90, 0, [400, 0, 0]),    # arm forward, phi_e = 0 bends it to the left
    (90, 0, 180, 0, [-400, 0, 0]),   # fully folded back onto the upper arm
])
def test_elbow_angles_read_anatomically(theta_s, phi_s, theta_e, phi_e, fore_cam):
    _, fore = _fk(theta_s, phi_s, theta_e, phi_e)
    np.testing.assert_allclose(fore, fore_cam, atol=1e-9)


def test_theta_e_is_the_angle_between_the_segments(rng):
    angles = _random_table1_angles(rng, 100)
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=290.0, forearm_mm=360.0)
    dirs = body.segment_directions(S0, E, H)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    np.testing.assert_allclose(body.angle_between(dirs[:, 0], dirs[:, 1]), angles[:, 2],
                               atol=1e-12)


def test_shoulder_from_head(settings):
    head = np.array([[10.0, -20.0, 1900.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(body.shoulder_from_head(head, settings.subject),
                               head + np.array([170.0, 230.0, 70.0]))


@pytest.mark.parametrize("offset", [4.0, 9.0, 15.0])
def test_hand_from_skin_is_exact_along_the_shoulder_skin_line(rng, settings, offset):
    # The skin's centre M lies `offset` beyond the hand centre H along the forearm. The estimate
    # is H exactly along S-M (what sets the circle's radius) and off it only across the line,
    # by offset * sin(beta).
    subject = dataclasses.replace(settings.subject, hand_skin_offset_mm=offset)
    S0 = np.array([150.0, 60.0, 1750.0])
    angles = _random_table1_angles(rng, 200)
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=subject.upper_arm_mm,
                                 forearm_mm=subject.forearm_mm)
    f = (H - E) / np.linalg.norm(H - E, axis=1, keepdims=True)
    M = H + offset * f
    for e, h, m, fk in zip(E, H, M, f, strict=True):
        est = body.hand_from_skin(S0, m, subject)
        n = (m - S0) / np.linalg.norm(m - S0)
        assert (est - h) @ n == pytest.approx(0.0, abs=1e-9)
        sin_beta = np.linalg.norm(fk - (fk @ n) * n)
        assert np.linalg.norm(est - h) == pytest.approx(offset * sin_beta, abs=1e-9)
        # the elbow is as far from the estimate as the forearm, up to the part across the line
        assert abs(np.linalg.norm(est - e) - subject.forearm_mm) <= offset * sin_beta + 1e-9


def test_hand_from_skin_without_offset_and_beyond_reach(settings):
    S0 = np.array([0.0, 0.0, 1800.0])
    M = S0 + np.array([300.0, 400.0, -200.0])
    none = dataclasses.replace(settings.subject, hand_skin_offset_mm=0.0)
    assert np.array_equal(body.hand_from_skin(S0, M, none), M)   # the paper's hand
    subject = dataclasses.replace(settings.subject, hand_skin_offset_mm=10.0)
    far = S0 + np.array([0.0, 800.0, 0.0])   # beyond the arm's 650 mm: the forearm along S-M
    np.testing.assert_allclose(body.hand_from_skin(S0, far, subject), S0 + [0.0, 790.0, 0.0])
    nan = np.full(3, np.nan)
    assert np.isnan(body.hand_from_skin(S0, nan, subject)).all()
    # no elbow reaches both (the skin at the shoulder, or nearer it than forearm + offset - upper
    # arm): the skin's centre is kept, not pushed through the shoulder
    np.testing.assert_array_equal(body.hand_from_skin(S0, S0, subject), S0)
    near = S0 + np.array([0.0, 60.0, 0.0])   # 60 < 370 - 290
    np.testing.assert_array_equal(body.hand_from_skin(S0, near, subject), near)
    with pytest.raises(ValueError, match="resolved"):
        body.hand_from_skin(S0, M, dataclasses.replace(subject, hand_skin_offset_mm="auto"))


def test_hand_from_skin_with_an_upper_arm_longer_than_the_forearm(rng, settings):
    # Then a folded arm's forearm points back towards the shoulder (cos(beta) < 0): the hand
    # centre lies beyond the skin's centre, still exactly on the line.
    subject = dataclasses.replace(settings.subject, upper_arm_mm=420.0, forearm_mm=250.0,
                                  hand_skin_offset_mm=10.0)
    S0 = np.array([150.0, 60.0, 1750.0])
    angles = _random_table1_angles(rng, 300)
    E, H = body.angles_to_joints(angles, S0, upper_arm_mm=420.0, forearm_mm=250.0)
    f = (H - E) / np.linalg.norm(H - E, axis=1, keepdims=True)
    M = H + 10.0 * f
    backwards = 0
    for h, m, fk in zip(H, M, f, strict=True):
        n = (m - S0) / np.linalg.norm(m - S0)
        est = body.hand_from_skin(S0, m, subject)
        assert (est - h) @ n == pytest.approx(0.0, abs=1e-9)
        backwards += fk @ n < 0
    assert backwards > 10


# ---------------------------------------------------------------------------- Table 1 limits


def _pose(*deg: float) -> np.ndarray:
    return np.array(deg) * DEG


@pytest.mark.parametrize(("pose", "legal"), [
    ((90, 0, 90, 0), True),
    ((90, -45, 0, -90), True),        # edges are inside
    ((180, 135, 145, 45), True),
    ((90, 0, 146, 0), False),         # theta_e beyond 145
    ((90, 136, 90, 0), False),        # phi_s beyond 135 ...
    ((9.9, 136, 90, 0), True),        # ... but free near the upper pole (theta_s < 10)
    ((170.1, -100, 90, 0), True),     # ... and the lower one (theta_s > 170)
    ((10.1, 136, 90, 0), False),
    ((169.9, -100, 90, 0), False),
    ((90, 0, 90, 60), False),         # phi_e beyond 45 ...
    ((90, 0, 9.9, 60), True),         # ... free for a nearly straight arm (theta_e < 10)
    ((170.1, 0, 90, 60), True),       # ... and where the elbow frame turns over (theta_s > 170)
    ((90, 0, 10.1, 60), False),
    ((9.9, 0, 90, 60), False),        # theta_s near 0 frees phi_s, not phi_e
    ((90, 360, 90, 0), True),         # phi is wrapped before the test
    ((90, -200, 90, 0), False),       # wrapped, -200 is 160: outside
    ((90, 200, 90, 0), False),        # wrapped, 200 is -160: outside
])
def test_within_limits(pose, legal):
    assert bool(body.within_limits(_pose(*pose), _limits())) is legal


def test_within_limits_nan_is_not_legal_and_broadcasts():
    poses = np.array([_pose(90, 0, 90, 0), [np.nan, 0, 0, 0], _pose(90, 0, 150, 0)])
    np.testing.assert_array_equal(body.within_limits(poses, _limits()), [True, False, False])
    assert body.within_limits(poses.reshape(3, 1, 4), _limits()).shape == (3, 1)


def test_within_limits_uses_the_configured_limits():
    narrow = _limits(theta_e_rad=(0.0, 90 * DEG), undefined_within_rad=20 * DEG)
    assert not body.within_limits(_pose(90, 0, 100, 0), narrow)
    assert body.within_limits(_pose(15, 150, 50, 0), narrow)   # 15 < 20: phi_s free


def test_within_limits_holds_for_ground_truth_style_poses(rng):
    angles = _random_table1_angles(rng, 1000, margin_deg=0.0)
    assert body.within_limits(angles, _limits()).all()


# ---------------------------------------------------------------------------- collisions


@pytest.mark.parametrize(("point", "inside"), [
    ((169, 0, 0), True), ((171, 0, 0), False),         # half width along camera x
    ((0, 0, 109), True), ((0, 0, 111), False),         # half depth along camera z
    ((0, 279, 0), True), ((0, -281, 0), False),        # height along camera y
    ((0, 0, 150), False),                              # not an x-y ellipse
    ((120, 0, 78), False), ((118, 0, 78), True),       # just outside / inside the ellipse
])
def test_inside_cylinder(point, inside):
    centre = np.array([5.0, -7.0, 2000.0])
    got = body.inside_cylinder(centre + np.array(point, float), centre, (170.0, 110.0), 560.0)
    assert bool(got) is inside


def test_body_cylinders_are_placed_at_the_head(settings):
    head = np.array([10.0, 20.0, 2000.0])
    (torso_c, torso), (head_c, head_cyl) = body.body_cylinders(head, settings.subject)
    np.testing.assert_allclose(torso_c, head + [0, 480, 90])
    np.testing.assert_allclose(head_c, head + [0, 0, 90])
    assert torso == settings.subject.torso and head_cyl == settings.subject.head


def test_arm_collides_hand_made_cases(settings):
    sub = settings.subject
    head = np.array([0.0, 0.0, 2000.0])
    S = head + np.array(sub.shoulder_from_head_mm)
    cases = {  # name: (elbow - S, hand - elbow, collides)
        "out to the side": ([290, 0, 0], [360, 0, 0], False),
        "hanging down": ([0, 290, 0], [0, 360, 0], False),
        "up": ([0, -290, 0], [0, -360, 0], False),
        "forward": ([0, 0, -290], [0, 0, -360], False),
        "through the torso": ([-290, 0, 0], [-360, 0, 0], True),
        "forearm across the chest, in front": ([0, 120, -250], [-300, 0, 0], False),
        "forearm back into the torso": ([0, 290, 0], [-150, 0, 60], True),
        "hand through the head": ([0, -290, 0], [-360, 0, 0], True),
    }
    E = np.array([S + c[0] for c in cases.values()])
    H = np.array([e + c[1] for e, c in zip(E, cases.values(), strict=True)])
    got = body.arm_collides(S, E, H, head, sub, step_mm=10.0)
    assert dict(zip(cases, got.tolist(), strict=True)) == {k: c[2] for k, c in cases.items()}


def test_arm_collides_a_torso_holding_the_shoulder_only_where_deeper_than_it(settings):
    """A shoulder measured 40 mm into the torso (a leaning body, a generous torso radius) must not
    make every pose collide: the arm straight out is free, the arm swung in across it is not."""
    sub = settings.subject
    head = np.array([0.0, 0.0, 2000.0])
    S = head + np.array(sub.shoulder_from_head_mm) - [40.0, 0.0, 0.0]  # shoulder inside torso
    (torso_c, torso), _ = body.body_cylinders(head, sub)
    assert body.inside_cylinder(S, torso_c, torso.radii_mm, torso.height_mm)
    E, H = S + [290.0, 0, 0], S + [650.0, 0, 0]
    assert not body.arm_collides(S, E, H, head, sub, step_mm=10.0)
    E_in = S + [0.0, 290.0, 0.0]
    assert body.arm_collides(S, E_in, E_in + [-150.0, 0, 60.0], head, sub, step_mm=10.0)
    assert body.arm_collides(S, S + [-290.0, 0, 0], S + [-650.0, 0, 0], head, sub, step_mm=10.0)
    # Forward and down grazes the shrunk wall from inside the measured one: still free.
    E_fwd = S + [0.0, 200.0, -210.0]
    assert not body.arm_collides(S, E_fwd, E_fwd + [0.0, 0.0, -360.0], head, sub, step_mm=10.0)


def test_arm_collides_broadcasts_heads(settings):
    sub = settings.subject
    head = np.array([0.0, 0.0, 2000.0])
    S = head + np.array(sub.shoulder_from_head_mm)
    E, H = S + [-290.0, 0, 0], S + [-650.0, 0, 0]  # through the torso
    heads = np.array([head, head + [0.0, 0.0, 5000.0]])  # the second body is far behind
    np.testing.assert_array_equal(
        body.arm_collides(S, E, H, heads, sub, step_mm=10.0), [True, False])


# ---------------------------------------------------------------------------- small angles


@pytest.mark.parametrize("angle", [1e-12, 1e-9, 1e-6, 0.3, math.pi / 2, math.pi - 1e-9])
def test_angle_between_is_accurate(angle):
    a = np.array([0.0, 0.6, 0.8])
    perp = np.array([1.0, 0.0, 0.0])
    b = math.cos(angle) * a + math.sin(angle) * perp
    assert body.angle_between(a, b) == pytest.approx(angle, rel=1e-9)
    assert body.angle_between(b, a) == pytest.approx(angle, rel=1e-9)


def test_a_sleeve_hangs_down_most_at_the_elbow():
    S = np.array([0.0, 0.0, 1000.0])
    E = np.array([[300.0, 0.0, 1000.0], [0.0, 300.0, 1000.0]])   # out sideways, hanging down
    H = np.array([300.0, -350.0, 1000.0])
    bone = body.arm_samples(S, E, H, 50)
    np.testing.assert_array_equal(body.sleeve_samples(S, E, H, 50, 0.0), bone)
    moved = body.sleeve_samples(S, E, H, 50, 10.0) - bone
    # straight down in the camera frame (+y, the frontoparallel body's -Z), whatever the pose
    assert np.all(moved[..., [0, 2]] == 0.0) and np.all(moved[..., 1] > 0.0)
    # 0.3 of the sag at the shoulder, all of it at the elbow, half at the hand
    assert moved[0, 0, 1] == pytest.approx(3.0, abs=0.1)
    assert moved[0, 49, 1] == pytest.approx(10.0, abs=0.1)
    assert moved[0, 50, 1] == pytest.approx(10.0, abs=0.1)
    assert moved[0, 99, 1] == pytest.approx(5.0, abs=0.1)
    assert np.all(np.diff(moved[0, :50, 1]) > 0) and np.all(np.diff(moved[0, 50:, 1]) < 0)
    with pytest.raises(ValueError, match="sleeve_sag_mm 'auto' must be resolved"):
        body.sleeve_samples(S, E, H, 50, "auto")
