"""Calibration core: corner orderings, mono + stereo calibration, view dropping, the checks, and
a rig recovered from checkerboards rendered in code with a known asymmetric rig."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import yaml

from armcap_cli import calibration as cal
from armcap_cli import calibration_io, calibration_report, geometry, triangulation
from armcap_cli.errors import CalibrationError
from armcap_cli.rig import StereoRig, rig_from_dict

BOARD = cal.Board((9, 6), 30.0)


# ---------------------------------------------------------------------------- scene helpers


def board_poses(rig: StereoRig, n: int, seed: int, *, margin_px: float = 30.0
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """n board poses (R_world_from_board, t_world_mm) whose whole board (with its white border)
    lies inside both images, tilted up to ~35 degrees and spread over the image."""
    rng = np.random.default_rng(seed)
    cols, rows = BOARD.inner_corners
    centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * BOARD.square_mm
    border = np.array([[-2, -2, 0], [cols + 1, -2, 0], [cols + 1, rows + 1, 0],
                       [-2, rows + 1, 0]], float) * BOARD.square_mm
    w, h = rig.image_size_px
    poses = []
    while len(poses) < n:
        rvec = rng.uniform(-0.6, 0.6, 3) * np.array([1.0, 1.0, 0.5])
        R = geometry.rodrigues_to_matrix(rvec)
        target = np.array([rng.uniform(-250, 450), rng.uniform(-200, 200), rng.uniform(700, 1300)])
        t = target - R @ centre
        ok = True
        for cam in ("left", "right"):
            uv = rig.camera(cam).project(border @ R.T + t)
            if not (np.all(np.isfinite(uv)) and np.all(uv > margin_px)
                    and np.all(uv[:, 0] < w - margin_px) and np.all(uv[:, 1] < h - margin_px)):
                ok = False
        if ok:
            poses.append((R, t))
    return poses


def corners_of(rig: StereoRig, poses, noise_px: float = 0.0, seed: int = 0):
    """Projected board corners (N, 2) per pose for (left, right)."""
    rng = np.random.default_rng(seed)
    obj = BOARD.object_points_mm()
    out = {"left": [], "right": []}
    for R, t in poses:
        for cam in out:
            uv = rig.camera(cam).project(obj @ R.T + t)
            out[cam].append(uv + rng.normal(0.0, noise_px, uv.shape))
    return out["left"], out["right"]


def detections(corners, size=(640, 480)) -> list[cal.Detection]:
    return [cal.Detection(True, c, "sb", size) for c in corners]


class Renderer:
    """Renders a checkerboard (with a white border) through one distorted camera, anti-aliased
    analytically from the pixel footprint in board coordinates."""

    def __init__(self, rig: StereoRig, camera: str) -> None:
        self.model = rig.camera(camera)
        self.rays = geometry.pixel_rays(self.model.K, self.model.dist, rig.image_size_px)

    def render(self, R_world_from_board: np.ndarray, t_world_mm: np.ndarray,
               rng: np.random.Generator) -> np.ndarray:
        R_cam_board = self.model.R_cam_from_world @ R_world_from_board
        o = self.model.R_cam_from_world @ t_world_mm + self.model.t_cam_from_world_mm
        n = R_cam_board[:, 2]
        s = (n @ o) / (self.rays @ n)
        p = self.rays * s[..., None] - o
        uv = (p @ R_cam_board)[..., :2] / BOARD.square_mm   # board coords in squares
        cols, rows = BOARD.inner_corners
        dudx = np.abs(np.gradient(uv, axis=1)) + np.abs(np.gradient(uv, axis=0))
        foot = np.maximum(dudx, 1e-6)

        def soft_sign(x: np.ndarray, f: np.ndarray) -> np.ndarray:
            d = x - np.round(x)      # signed distance to the nearest grid line, in squares
            return np.clip(d / (0.5 * f), -1.0, 1.0) * np.where(np.round(x) % 2 == 0, 1, -1)

        sign = soft_sign(uv[..., 0], foot[..., 0]) * soft_sign(uv[..., 1], foot[..., 1])
        value = 0.5 + 0.5 * sign             # board squares: 0 black, 1 white
        inside = ((uv[..., 0] > -1) & (uv[..., 0] < cols) & (uv[..., 1] > -1)
                  & (uv[..., 1] < rows))
        on_card = ((uv[..., 0] > -2) & (uv[..., 0] < cols + 1) & (uv[..., 1] > -2)
                   & (uv[..., 1] < rows + 1) & (s > 0))
        grey = np.where(inside, 20 + 210 * value, np.where(on_card, 230.0, 90.0))
        grey = grey + rng.normal(0.0, 2.0, grey.shape)
        return np.clip(np.round(grey), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------- small pieces


def test_object_points_run_row_by_row_in_mm() -> None:
    obj = cal.Board((3, 2), 25.0).object_points_mm()
    assert obj.shape == (6, 3)
    np.testing.assert_allclose(obj[:4], [[0, 0, 0], [25, 0, 0], [50, 0, 0], [0, 25, 0]])


def test_neighbour_boards_try_the_squares_mistake_first() -> None:
    assert cal.neighbour_boards((9, 6))[:2] == [(8, 5), (10, 7)]
    assert len(cal.neighbour_boards((9, 6))) == 8
    assert all(min(b) >= 2 for b in cal.neighbour_boards((2, 3)))


def test_canonical_and_pair_orderings(rig) -> None:
    (left,), (right,) = corners_of(rig, board_poses(rig, 1, seed=3))
    assert np.array_equal(cal.canonical_order(left[::-1]), cal.canonical_order(left))
    np.testing.assert_array_equal(cal.orient_like(left, right[::-1]), right)
    np.testing.assert_array_equal(cal.orient_like(left, right), right)


def test_parse_board_and_square_options() -> None:
    assert calibration_io.parse_board("9x6") == (9, 6)
    assert calibration_io.parse_board(" 7 X 5 ") == (7, 5)
    for bad in ("9", "9x1", "axb", "9x6x2"):
        with pytest.raises(Exception, match="--board"):
            calibration_io.parse_board(bad)
    assert calibration_io.board_overrides("9x6", 25) == [
        "checkerboard.inner_corners=[9, 6]", "checkerboard.square_mm=25.0"]


# ---------------------------------------------------------------------------- core on corners


@pytest.fixture(scope="module")
def scene(rig):
    poses = board_poses(rig, 14, seed=11)
    left, right = corners_of(rig, poses, noise_px=0.1, seed=5)
    return rig, poses, left, right


@pytest.fixture(scope="module")
def rig() -> StereoRig:  # module scope for the scene fixtures; same rig as conftest's
    K_left = np.array([[812.0, 0.0, 341.5], [0.0, 796.0, 227.25], [0.0, 0.0, 1.0]])
    K_right = np.array([[655.0, 0.0, 300.75], [0.0, 671.5, 262.0], [0.0, 0.0, 1.0]])
    dist_left = np.array([-0.21, 0.09, 0.0012, -0.0007, -0.015])
    dist_right = np.array([0.08, -0.04, -0.0009, 0.0015, 0.006])
    R = geometry.rodrigues_to_matrix(np.array([0.02, -0.11, 0.035]))
    t = np.array([-287.0, 14.5, 21.0])
    return StereoRig(K_left, dist_left, K_right, dist_right, R, t, (640, 480))


def names(n: int) -> list[str]:
    return [f"{k:03d}" for k in range(n)]


def test_calibrate_recovers_the_rig_from_projected_corners(scene) -> None:
    rig, _, left, right = scene
    # Give the right camera the opposite numbering in some views, as SB vs classic may.
    right = [r[::-1] if k % 3 == 0 else r for k, r in enumerate(right)]
    result = cal.calibrate(names(14), detections(left), detections(right), BOARD)
    got = result.rig
    for K_got, K_true in ((got.K_left, rig.K_left), (got.K_right, rig.K_right)):
        np.testing.assert_allclose(np.diag(K_got)[:2], np.diag(K_true)[:2], rtol=2e-3)
        # The principal point trades off against tangential distortion on 14 views at 0.1 px
        # noise (exact without noise); focal lengths and the baseline are well determined.
        np.testing.assert_allclose(K_got[:2, 2], K_true[:2, 2], atol=8.0)
    assert got.baseline_mm == pytest.approx(rig.baseline_mm, rel=2e-3)
    assert geometry.rotation_angle(got.R_right_from_left.T @ rig.R_right_from_left) < 2e-3
    assert got.rms_px < 0.15
    assert result.used_names == tuple(names(14))
    assert result.epipolar_error_px < 0.25
    assert abs(result.scale.relative_bias) < 2e-3
    assert result.scale.rms_error_mm < 1.0  # per-corner depth noise: ~Z^2 / (f B) x 0.14 px
    assert result.orientation.boards_in_front and result.orientation.right_is_right
    assert result.orientation.right_centre_mm[0] == pytest.approx(
        rig.camera("right").centre_world_mm[0], rel=5e-3)
    lo, hi = result.orientation.depth_range_mm
    assert 500 < lo < hi < 1600


def test_an_outlier_view_is_dropped_with_its_reason(scene) -> None:
    rig, _, left, right = scene
    right = list(right)
    right[4] = right[4] + np.random.default_rng(1).normal(0.0, 3.0, right[4].shape)
    result = cal.calibrate(names(14), detections(left), detections(right), BOARD,
                           drop_factor=3.0, drop_min_px=0.5)
    view = result.views[4]
    assert view.status == cal.DROPPED
    assert "right camera RMS" in view.reason and "x median" in view.reason
    assert view.rms_right_px > 1.0
    assert "004" not in result.used_names and len(result.used_names) == 13
    assert result.dropped_right == 1 and result.dropped_left == 0
    assert result.rig.rms_px < 0.15
    assert result.rig.K_right[0, 0] == pytest.approx(rig.K_right[0, 0], rel=3e-3)


def test_views_not_found_in_one_camera_are_skipped_and_too_few_is_an_error(scene) -> None:
    _, _, left, right = scene
    dl, dr = detections(left), detections(right)
    missing = cal.Detection(False, np.zeros((0, 2)), "", (640, 480))
    dr[2] = missing
    result = cal.calibrate(names(14), dl, dr, BOARD)
    assert result.views[2].status == cal.SKIPPED
    assert result.views[2].reason == "no 9x6 board found in the right image (whole board needed)"
    assert result.found_right == 13 and result.found_left == 14
    with pytest.raises(CalibrationError) as err:
        cal.calibrate(names(14), dl, dr, BOARD, min_views=14, where="calibration/")
    assert str(err.value) == (
        "calibration/: only 13 of 14 view pairs show the board in both images (the 9x6 board "
        "was found in 14 left and 13 right views); calibration needs calibration.min_views = 14 "
        "pairs: add views with the whole board visible to both cameras, or lower "
        "calibration.min_views")


def test_swapped_cameras_warn(scene) -> None:
    _, _, left, right = scene
    with pytest.warns(UserWarning, match="sits to the LEFT of the left camera"):
        result = cal.calibrate(names(14), detections(right), detections(left), BOARD)
    assert not result.orientation.right_is_right


def test_joint_refinement_off_keeps_the_fixed_intrinsics_solve(scene) -> None:
    _, _, left, right = scene
    result = cal.calibrate(names(14), detections(left), detections(right), BOARD,
                           joint_refinement=False)
    assert result.stereo_method == "fixed_intrinsics"
    np.testing.assert_array_equal(result.rig.K_left, result.left.K)
    assert result.rig.rms_px == result.stereo_rms_fixed_px


def image_edge_reprojection_px(true_rig: StereoRig, rig: StereoRig) -> np.ndarray:
    """Reprojection error (px) under `rig` of exact pixel pairs of `true_rig` along the left
    image's border, 1.5 m away: how well the lens model holds beyond the boards."""
    w, h = true_rig.image_size_px
    s = np.linspace(0.0, 1.0, 40)[:, None]
    border = np.concatenate([s * [w - 10, 0] + [5, 5], s * [w - 10, 0] + [5, h - 5],
                             s * [0, h - 10] + [5, 5], s * [0, h - 10] + [w - 5, 5]])
    rays = geometry.undistort_pixels(border, true_rig.K_left, true_rig.dist_left)
    X = np.c_[rays, np.ones(len(rays))] * 1500.0
    uv_right = true_rig.camera("right").project(X)
    seen = np.all((uv_right > 0) & (uv_right < [w, h]), axis=1)
    return triangulation.triangulate(border[seen], uv_right[seen], rig).reproj_px


def test_k3_is_held_at_zero_by_default_and_the_model_holds_beyond_the_boards(scene) -> None:
    # The boards stay 30 px inside the images, as a person rarely holds them in the corners.
    # Fitting k3 there bends the model off at the image's edge: 1.2 px here, and up to 48 px
    # on the synthetic rigs of armcap synth (README, calibrate).
    rig, _, left, right = scene
    default = cal.calibrate(names(14), detections(left), detections(right), BOARD)
    assert default.rig.dist_left[4] == 0.0 and default.rig.dist_right[4] == 0.0
    assert not default.fit_k3
    with_k3 = cal.calibrate(names(14), detections(left), detections(right), BOARD, fit_k3=True)
    assert with_k3.fit_k3 and with_k3.rig.dist_left[4] != 0.0
    edge_default = image_edge_reprojection_px(rig, default.rig)
    edge_k3 = image_edge_reprojection_px(rig, with_k3.rig)
    assert len(edge_default) > 60
    assert edge_default.max() < 0.2
    assert edge_k3.max() > 3 * edge_default.max()


def test_epipolar_error_is_zero_for_exact_corners_and_grows_with_a_vertical_shift(scene) -> None:
    rig, poses, _, _ = scene
    left, right = corners_of(rig, poses[:3])
    assert np.all(cal.epipolar_errors_px(rig, left, right) < 1e-6)
    shifted = [r + [0.0, 2.0] for r in right]
    err = cal.epipolar_errors_px(rig, left, shifted)
    assert np.all((err > 1.0) & (err < 4.5))


def test_scale_check_sees_a_wrong_square_size(scene) -> None:
    rig, poses, _, _ = scene
    left, right = corners_of(rig, poses[:4])
    exact = cal.scale_check(rig, BOARD, left, right)
    assert exact.rms_error_mm < 1e-6 and exact.mean_square_mm == pytest.approx(30.0)
    wrong = cal.scale_check(rig, cal.Board((9, 6), 25.0), left, right)
    assert wrong.bias_mm == pytest.approx(5.0, abs=1e-6)
    assert wrong.relative_bias == pytest.approx(0.2, abs=1e-6)


def test_a_board_behind_a_camera_is_reported(scene) -> None:
    rig, poses, _, _ = scene
    left, right = corners_of(rig, poses[:2])
    flipped = StereoRig(rig.K_left, rig.dist_left, rig.K_right, rig.dist_right,
                        rig.R_right_from_left, -rig.t_right_from_left_mm, rig.image_size_px)
    check = cal.orientation_check(flipped, ["a", "b"], left, right)
    assert not check.boards_in_front and check.pairs_behind == ("a", "b")
    assert not check.right_is_right


# ---------------------------------------------------------------------------- files


def test_yaml_round_trips_through_the_one_loader_and_toml_parses(scene) -> None:
    _, _, left, right = scene
    result = cal.calibrate(names(14), detections(left), detections(right), BOARD)
    data = yaml.safe_load(calibration_io.calibration_yaml(result))
    back = rig_from_dict(data)
    np.testing.assert_allclose(back.K_left, result.rig.K_left)
    np.testing.assert_allclose(back.t_right_from_left_mm, result.rig.t_right_from_left_mm)
    for key in ("K", "dist", "rms_px"):
        assert key in data["left"] and key in data["right"]
    for key in ("R", "T_mm", "E", "F", "rms_px", "baseline_mm", "epipolar_error_px"):
        assert key in data["stereo"]
    assert set(data["rectification"]) == {"R1", "R2", "P1", "P2", "Q"}
    assert np.array(data["rectification"]["P2"]).shape == (3, 4)
    assert data["board"] == {"inner_corners": [9, 6], "square_mm": 30.0, "length_unit": "mm"}
    assert data["image_size_px"] == [640, 480] and "opencv_version" in data
    assert [v["status"] for v in data["views"]] == ["used"] * 14
    assert "mm" in data["units"]

    toml = tomllib.loads(calibration_io.calibration_toml(result))
    assert toml["cam_0"]["name"] == "left" and toml["cam_1"]["name"] == "right"
    assert toml["cam_1"]["size"] == [640, 480]
    np.testing.assert_allclose(toml["cam_1"]["matrix"], result.rig.K_right)
    np.testing.assert_allclose(geometry.rodrigues_to_matrix(np.array(toml["cam_1"]["rotation"])),
                               result.rig.R_right_from_left, atol=1e-12)
    np.testing.assert_allclose(toml["cam_1"]["translation"], result.rig.t_right_from_left_mm)
    assert toml["cam_0"]["rotation"] == [0.0, 0.0, 0.0]
    assert len(toml["cam_0"]["distortions"]) == 5
    assert toml["metadata"]["units"] == "mm"


def test_unknown_square_size_says_lengths_are_in_squares(scene) -> None:
    _, _, left, right = scene
    result = cal.calibrate(names(14), detections(left), detections(right), cal.Board((9, 6), 1.0))
    data = yaml.safe_load(calibration_io.calibration_yaml(result))
    assert data["board"]["length_unit"] == "squares"
    assert "in squares" in data["board"]["note"] and "squares" in data["units"]
    assert result.rig.baseline_mm == pytest.approx(
        np.linalg.norm([-287.0, 14.5, 21.0]) / 30.0, rel=3e-3)
    assert 'units = "squares"' in calibration_io.calibration_toml(result)


def test_report_pictures_and_table(scene) -> None:
    _, _, left, right = scene
    dl, dr = detections(left), detections(right)
    dr[1] = cal.Detection(False, np.zeros((0, 2)), "", (640, 480))
    result = cal.calibrate(names(14), dl, dr, BOARD)
    cover = calibration_report.draw_coverage("left", left, BOARD.inner_corners, (640, 480))
    assert cover.shape == (480, 640, 3) and cover.dtype == np.uint8
    frac = calibration_report.coverage_fraction(left, BOARD.inner_corners, (640, 480))
    assert 0.2 < frac < 1.0
    chart = calibration_report.draw_per_view_error(result, drop_factor=3.0, drop_min_px=0.5)
    assert chart.ndim == 3 and chart.shape[1] >= 480
    grey = np.full((480, 640), 128, np.uint8)
    view = calibration_report.draw_view("001", grey, grey, dl[1], dr[1], BOARD, "skipped",
                                        "no board", math.nan, math.nan)
    assert view.shape == (510, 1284, 3)
    table = calibration_report.summary_table(result, "calibration/")
    for words in ("views found", "14/14", "13/14", "RMS reproj.", "fx, fy", "baseline",
                  "epipolar error", "scale check", "orientation", "skipped 001: no 9x6"):
        assert words in table


# ---------------------------------------------------------------------------- rendered images


@pytest.fixture(scope="module")
def rendered(rig):
    """14 rendered view pairs plus 2 with the board partly out of the left frame."""
    renderers = {cam: Renderer(rig, cam) for cam in ("left", "right")}
    rng = np.random.default_rng(21)
    poses = board_poses(rig, 14, seed=7)
    images = [(renderers["left"].render(R, t, rng), renderers["right"].render(R, t, rng))
              for R, t in poses]
    cols, rows = BOARD.inner_corners
    centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * BOARD.square_mm
    R, t = poses[0]
    c = R @ centre + t
    for cam, u in (("left", 0.0), ("right", 640.0)):
        # Slide the board sideways until its centre sits on the image edge of one camera.
        model = rig.camera(cam)
        c_cam = model.R_cam_from_world @ c + model.t_cam_from_world_mm
        x_edge = (u - model.K[0, 2]) / model.K[0, 0] * c_cam[2]
        shift = model.R_cam_from_world.T @ np.array([x_edge - c_cam[0], 0.0, 0.0])
        images.append((renderers["left"].render(R, t + shift, rng),
                       renderers["right"].render(R, t + shift, rng)))
    return images


def test_rig_recovered_from_rendered_checkerboards(rig, rendered) -> None:
    dl = [cal.find_corners(a, BOARD.inner_corners) for a, _ in rendered]
    dr = [cal.find_corners(b, BOARD.inner_corners) for _, b in rendered]
    assert all(d.found for d in dl[:14]) and all(d.found for d in dr[:14])
    assert not dl[14].found and not dr[15].found
    result = cal.calibrate(names(len(rendered)), dl, dr, BOARD)
    got = result.rig
    for K_got, K_true in ((got.K_left, rig.K_left), (got.K_right, rig.K_right)):
        assert K_got[0, 0] == pytest.approx(K_true[0, 0], rel=5e-3)
        assert K_got[1, 1] == pytest.approx(K_true[1, 1], rel=5e-3)
    assert got.baseline_mm == pytest.approx(rig.baseline_mm, rel=1e-2)
    assert got.rms_px < 0.3
    assert [v.status for v in result.views[14:]] == [cal.SKIPPED, cal.SKIPPED]
    assert result.views[14].reason.startswith("no 9x6 board found in the left")
    assert "right image" in result.views[15].reason
    assert abs(result.scale.relative_bias) < 5e-3


def test_sb_and_classic_detections_agree_after_ordering(rendered) -> None:
    image = rendered[3][0]
    sb = cal.find_corners(image, BOARD.inner_corners, detector="sb")
    classic = cal.find_corners(image, BOARD.inner_corners, detector="classic")
    assert sb.detector == "sb" and classic.detector == "classic"
    assert np.max(np.abs(sb.corners_px - classic.corners_px)) < 0.3
