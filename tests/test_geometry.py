"""geometry.py against OpenCV and by round trips: projection, distortion, rays, DLT, rotations."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from armcap_cli import geometry
from armcap_cli.rig import dump_yaml, fundamental_matrix


def _points_in_front(rng: np.random.Generator, n: int) -> np.ndarray:
    """World (left-camera) points in front of both rig cameras, spread over the image."""
    z = rng.uniform(900.0, 3500.0, n)
    x = rng.uniform(-0.35, 0.35, n) * z
    y = rng.uniform(-0.25, 0.25, n) * z
    return np.stack([x, y, z], axis=-1)


def _cv_project(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                dist: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(R)
    uv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, t.reshape(3, 1), K, dist)
    return uv.reshape(-1, 2)


# ---------------------------------------------------------------------------- projection


@pytest.mark.parametrize("camera", ["left", "right"])
def test_project_matches_cv2_project_points(rig, rng, camera):
    pts = _points_in_front(rng, 200)
    cam = rig.camera(camera)
    ours = cam.project(pts)
    theirs = _cv_project(pts, cam.R_cam_from_world, cam.t_cam_from_world_mm, cam.K, cam.dist)
    np.testing.assert_allclose(ours, theirs, atol=1e-8)


def test_rig_project_stacks_left_then_right(rig, rng):
    pts = _points_in_front(rng, 5)
    uv = rig.project(pts)
    assert uv.shape == (2, 5, 2)
    np.testing.assert_allclose(uv[0], _cv_project(pts, np.eye(3), np.zeros(3), rig.K_left,
                                                  rig.dist_left), atol=1e-8)
    np.testing.assert_allclose(uv[1], _cv_project(pts, rig.R_right_from_left,
                                                  rig.t_right_from_left_mm, rig.K_right,
                                                  rig.dist_right), atol=1e-8)


def test_project_behind_camera_is_nan(rig):
    uv = geometry.project(np.array([[10.0, 5.0, -100.0], [0.0, 0.0, 0.0], [1.0, 2.0, 500.0]]),
                          rig.K_left, rig.dist_left)
    assert np.isnan(uv[:2]).all()
    assert np.isfinite(uv[2]).all()


def test_project_broadcasts_over_leading_axes(rig, rng):
    pts = _points_in_front(rng, 12)
    flat = geometry.project(pts, rig.K_left, rig.dist_left)
    grid = geometry.project(pts.reshape(3, 4, 3), rig.K_left, rig.dist_left)
    np.testing.assert_array_equal(grid.reshape(12, 2), flat)


def test_pixels_normalized_round_trip_with_skew(rng):
    K = np.array([[700.0, 2.5, 310.0], [0.0, 690.0, 250.0], [0.0, 0.0, 1.0]])
    xy = rng.uniform(-0.5, 0.5, (50, 2))
    uv = geometry.normalized_to_pixels(xy, K)
    np.testing.assert_allclose(uv, (K @ np.c_[xy, np.ones(50)].T).T[:, :2], atol=1e-9)
    np.testing.assert_allclose(geometry.pixels_to_normalized(uv, K), xy, atol=1e-12)


def test_to_camera(rig, rng):
    pts = _points_in_front(rng, 4)
    right = geometry.to_camera(pts, rig.R_right_from_left, rig.t_right_from_left_mm)
    np.testing.assert_allclose(right, pts @ rig.R_right_from_left.T + rig.t_right_from_left_mm)


# ---------------------------------------------------------------------------- distortion


@pytest.mark.parametrize("camera", ["left", "right"])
def test_undistort_pixels_inverts_distortion(rig, rng, camera):
    cam = rig.camera(camera)
    xy = rng.uniform([-0.42, -0.3], [0.42, 0.3], (500, 2))  # the whole 640x480 image and more
    uv = geometry.normalized_to_pixels(geometry.distort_normalized(xy, cam.dist), cam.K)
    np.testing.assert_allclose(geometry.undistort_pixels(uv, cam.K, cam.dist), xy, atol=1e-9)


def test_undistort_agrees_with_cv2(rig, rng):
    uv = rng.uniform([0, 0], [640, 480], (100, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    theirs = cv2.undistortPoints(uv.reshape(-1, 1, 2), rig.K_right, rig.dist_right, None, None,
                                 None, criteria).reshape(-1, 2)
    ours = geometry.undistort_pixels(uv, rig.K_right, rig.dist_right)
    np.testing.assert_allclose(ours, theirs, atol=1e-7)


def test_distort_matches_the_opencv_formula_by_hand():
    k1, k2, p1, p2, k3 = 0.1, -0.02, 0.003, -0.004, 0.001
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    expected = [x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]
    got = geometry.distort_normalized(np.array([x, y]), np.array([k1, k2, p1, p2, k3]))
    np.testing.assert_allclose(got, expected, rtol=1e-14)


def test_undistort_passes_nan_and_empty_without_warnings(rig):
    uv = np.array([[np.nan, np.nan], [320.0, 240.0]])
    out = geometry.undistort_pixels(uv, rig.K_left, rig.dist_left)
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    assert np.isnan(geometry.undistort_pixels(uv[:1], rig.K_left, rig.dist_left)).all()
    assert geometry.undistort_pixels(np.zeros((0, 2)), rig.K_left, rig.dist_left).shape == (0, 2)


def test_no_distortion_is_identity():
    xy = np.array([[0.1, -0.2]])
    np.testing.assert_array_equal(geometry.undistort_normalized(xy, np.zeros(5)), xy)
    np.testing.assert_array_equal(geometry.distort_normalized(xy, np.zeros(5)), xy)


# ---------------------------------------------------------------------------- rays


def test_pixel_rays_reproject_onto_their_pixels(rig):
    # A tenth-scale copy of the left camera: same field of view, 64x48 pixels, fast.
    K = rig.K_left.copy()
    K[:2] /= 10.0
    w, h = 64, 48
    for offsets in ((0.0, 0.0), (0.25, -0.5)):
        rays = geometry.pixel_rays(K, rig.dist_left, (w, h), offsets=offsets)
        assert rays.shape == (h, w, 3)
        np.testing.assert_array_equal(rays[..., 2], 1.0)
        depth = np.linspace(500.0, 4000.0, w * h).reshape(h, w, 1)
        uv = geometry.project(rays * depth, K, rig.dist_left)
        u, v = np.meshgrid(np.arange(w) + offsets[0], np.arange(h) + offsets[1])
        np.testing.assert_allclose(uv[..., 0], u, atol=1e-7)
        np.testing.assert_allclose(uv[..., 1], v, atol=1e-7)


# ---------------------------------------------------------------------------- triangulation


def _ideal(rig, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    uv_left, uv_right = rig.project(pts)
    return (geometry.undistort_pixels(uv_left, rig.K_left, rig.dist_left),
            geometry.undistort_pixels(uv_right, rig.K_right, rig.dist_right))


def test_triangulate_round_trip(rig, rng):
    pts = _points_in_front(rng, 300)
    xy_left, xy_right = _ideal(rig, pts)
    got = geometry.triangulate_linear(xy_left, xy_right, rig.R_right_from_left,
                                      rig.t_right_from_left_mm)
    assert got.shape == (300, 3)
    assert np.abs(got - pts).max() < 0.01


def test_triangulate_with_swapped_views_is_wrong(rig, rng):
    pts = _points_in_front(rng, 20)
    xy_left, xy_right = _ideal(rig, pts)
    got = geometry.triangulate_linear(xy_right, xy_left, rig.R_right_from_left,
                                      rig.t_right_from_left_mm)
    assert np.abs(got - pts).max() > 10.0  # the rig is asymmetric enough to notice


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_triangulate_agrees_with_cv2(rig, rng, noise):
    pts = _points_in_front(rng, 100)
    xy_left, xy_right = _ideal(rig, pts)
    xy_left = xy_left + rng.normal(0.0, noise, xy_left.shape)
    xy_right = xy_right + rng.normal(0.0, noise, xy_right.shape)
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([rig.R_right_from_left, rig.t_right_from_left_mm.reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, xy_left.T.copy(), xy_right.T.copy())
    theirs = (X[:3] / X[3]).T
    ours = geometry.triangulate_linear(xy_left, xy_right, rig.R_right_from_left,
                                       rig.t_right_from_left_mm)
    np.testing.assert_allclose(ours, theirs, atol=1e-6 + 1e-6 * noise * 1e6)


def test_fundamental_matrix_holds_for_ideal_pixels(rig, rng):
    xy_left, xy_right = _ideal(rig, _points_in_front(rng, 50))
    left = (rig.K_left @ np.c_[xy_left, np.ones(50)].T).T
    right = (rig.K_right @ np.c_[xy_right, np.ones(50)].T).T
    residual = np.einsum("ni,ij,nj->n", right, fundamental_matrix(rig), left)
    assert np.abs(residual).max() < 1e-9
    swapped = np.einsum("ni,ij,nj->n", left, fundamental_matrix(rig), right)
    assert np.abs(swapped).max() > 1e-4


def test_projection_matrix():
    K = np.array([[500.0, 0, 320], [0, 510.0, 240], [0, 0, 1]])
    R = geometry.rot_z(0.3)
    t = np.array([1.0, 2.0, 3.0])
    P = geometry.projection_matrix(K, R, t)
    X = np.array([100.0, -50.0, 1000.0])
    x = P @ np.r_[X, 1.0]
    np.testing.assert_allclose(x, K @ (R @ X + t))


# ---------------------------------------------------------------------------- rotations


def _rvecs(rng: np.random.Generator) -> list[np.ndarray]:
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[rng.uniform(0.0, np.pi, 20), 1e-9, 1e-5, 0.5, np.pi / 2,
                   np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-6, np.pi - 1e-8, np.pi - 1e-10,
                   np.pi - 1e-4, np.pi - 1e-6, np.pi - 1e-7, np.pi - 1e-9, np.pi - 1e-3,
                   np.pi - 1e-5, np.pi - 1e-8, np.pi - 1e-6, np.pi - 2e-6, np.pi - 5e-7,
                   np.pi - 3e-6]
    return [a * k for a, k in zip(angles, axes, strict=True)]


def test_rodrigues_to_matrix_matches_cv2(rng):
    for rvec in _rvecs(rng):
        R_cv, _ = cv2.Rodrigues(rvec.reshape(3, 1))
        np.testing.assert_allclose(geometry.rodrigues_to_matrix(rvec), R_cv, atol=1e-12)


def test_matrix_to_rodrigues_inverts_and_matches_cv2(rng):
    for rvec in _rvecs(rng):
        R = geometry.rodrigues_to_matrix(rvec)
        got = geometry.matrix_to_rodrigues(R)
        # Our own truth, also within a millionth of a radian of a half turn.
        np.testing.assert_allclose(got, rvec, atol=1e-9)
        np.testing.assert_allclose(geometry.rodrigues_to_matrix(got), R, atol=1e-12)
        assert geometry.rotation_angle(R) == pytest.approx(np.linalg.norm(rvec), abs=1e-12)
        # cv2 itself loses digits nearer a half turn, and returns 0 below 1e-5 rad.
        if 1e-3 < np.linalg.norm(rvec) < np.pi - 1e-3:
            theirs, _ = cv2.Rodrigues(R)
            np.testing.assert_allclose(got, theirs.ravel(), atol=1e-9)


def test_half_turn_either_sign_is_the_same_rotation():
    for axis in (np.array([1.0, 0, 0]), np.array([0, -0.6, 0.8]), np.array([-1.0, 1, 1]) / 3**.5):
        R = geometry.rodrigues_to_matrix(np.pi * axis)
        got = geometry.matrix_to_rodrigues(R)
        assert np.linalg.norm(got) == pytest.approx(np.pi)
        np.testing.assert_allclose(geometry.rodrigues_to_matrix(got), R, atol=1e-12)


def test_identity_rotation():
    np.testing.assert_array_equal(geometry.matrix_to_rodrigues(np.eye(3)), np.zeros(3))
    np.testing.assert_array_equal(geometry.rodrigues_to_matrix(np.zeros(3)), np.eye(3))


def test_elementary_rotations_turn_the_contract_way():
    ex, ey, ez = np.eye(3)
    np.testing.assert_allclose(geometry.rot_y(np.pi / 2) @ ez, ex, atol=1e-15)  # +Z towards +X
    np.testing.assert_allclose(geometry.rot_z(np.pi / 2) @ ex, ey, atol=1e-15)  # +X towards +Y
    np.testing.assert_allclose(geometry.rot_x(np.pi / 2) @ ey, ez, atol=1e-15)  # +Y towards +Z
    for R in (geometry.rot_x(0.3), geometry.rot_y(-1.1), geometry.rot_z(2.0)):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0)


# ---------------------------------------------------------------------------- body frame


def test_body_frame_is_the_contracts():
    cam_x, cam_y, cam_z = np.eye(3)
    X, Y, Z = np.eye(3)
    np.testing.assert_array_equal(geometry.cam_to_body(cam_x), X)    # subject's left
    np.testing.assert_array_equal(geometry.cam_to_body(-cam_z), Y)   # towards the camera
    np.testing.assert_array_equal(geometry.cam_to_body(-cam_y), Z)   # up
    np.testing.assert_array_equal(geometry.R_BODY_FROM_CAM @ -cam_y, Z)
    np.testing.assert_array_equal(geometry.body_to_cam(Z), geometry.UP_CAM)
    assert np.linalg.det(geometry.R_BODY_FROM_CAM) == pytest.approx(-1.0)  # mirrored


def test_body_cam_round_trip_and_read_only(rng):
    v = rng.normal(size=(7, 3))
    np.testing.assert_allclose(geometry.body_to_cam(geometry.cam_to_body(v)), v, atol=1e-15)
    np.testing.assert_allclose(geometry.cam_to_body(v), v @ geometry.R_BODY_FROM_CAM.T)
    with pytest.raises(ValueError):
        geometry.R_BODY_FROM_CAM[0, 0] = 2.0


# ---------------------------------------------------------------------------- the rig's YAML form


def test_rig_dict_round_trip(rig):
    from armcap_cli.rig import rig_from_dict, rig_to_dict

    back = rig_from_dict(yaml.safe_load(dump_yaml(rig_to_dict(rig))))
    for name in ("K_left", "dist_left", "K_right", "dist_right", "R_right_from_left",
                 "t_right_from_left_mm"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rig, name))
    assert back.image_size_px == rig.image_size_px and np.isnan(back.rms_px)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.update(stereo=5), "rig.yaml: missing key stereo.R"),
    (lambda d: d["stereo"].update(rms_px="low"),
     "rig.yaml: stereo.rms_px must be a number or null, got 'low'"),
    (lambda d: d["left"].update(K=[1, 2]), "rig.yaml: left.K must be (3, 3) finite numbers"),
])
def test_rig_from_dict_errors_name_the_key(rig, edit, message):
    from armcap_cli.errors import CalibrationError
    from armcap_cli.rig import rig_from_dict, rig_to_dict

    data = rig_to_dict(rig)
    edit(data)
    with pytest.raises(CalibrationError) as info:
        rig_from_dict(data, "rig.yaml")
    assert str(info.value) == message
