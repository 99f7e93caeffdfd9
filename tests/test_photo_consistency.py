"""The stereo cue: patches about matching pixels correlate, and only on the real surface."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from armcap_cli import geometry, photo_consistency
from armcap_cli.rig import StereoRig, read_rig
from armcap_cli.session import frame_source, open_session
from armcap_cli.trajectory import read_csv_trajectory

WALL_Z_MM = 1700.0


def _texture(x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    # Incommensurate waves 20-45 mm long: many pixels each, no repeat within a few disparities.
    return (128 + 35 * np.sin(x_mm / 7.1) + 30 * np.sin(y_mm / 5.3 + x_mm / 11.0)
            + 25 * np.sin((x_mm - 2 * y_mm) / 4.1))


def _broad_stripes(x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    # A shirt's wide stripes: waves 100-210 mm long correlate across a wide range of depths.
    return 128 + 45 * np.sin(x_mm / 21.0) + 35 * np.sin(y_mm / 16.0 + x_mm / 33.0)


def _wall_images(rig: StereoRig, gain_right: float = 1.0, texture=_texture
                 ) -> dict[str, np.ndarray]:
    """Both cameras' grey images of a textured wall at z = WALL_Z_MM (left camera frame)."""
    out = {}
    for cam in ("left", "right"):
        c = rig.camera(cam)
        rays_cam = geometry.pixel_rays(c.K, c.dist, rig.image_size_px)
        dirs = rays_cam @ c.R_cam_from_world          # world directions
        origin = c.centre_world_mm
        t = (WALL_Z_MM - origin[2]) / dirs[..., 2]
        p = origin + t[..., None] * dirs
        grey = texture(p[..., 0], p[..., 1])
        out[cam] = (grey * (gain_right if cam == "right" else 1.0) +
                    (12.0 if cam == "right" else 0.0)).astype(np.float32)
    return out


def _arm_on_wall(z_mm: float) -> np.ndarray:
    """Shoulder, elbow and hand (3, 3) on one straight line across the wall, at depth z_mm."""
    x = np.array([-150.0, 0.0, 150.0])
    return np.stack([x, 0.4 * x - 20.0, np.full_like(x, z_mm)], axis=-1)


def test_points_on_the_surface_correlate_and_points_in_front_of_it_do_not(rig) -> None:
    # The right camera has another focal length, toe-in and exposure: its patches are scaled and
    # turned, so even the true depth correlates below 1, but it correlates best.
    grey = _wall_images(rig, gain_right=0.7)
    depths = np.array([0.0, -10.0, -20.0, -40.0, -80.0, 80.0])
    poses = np.stack([_arm_on_wall(WALL_Z_MM + dz) for dz in depths])
    score = photo_consistency.arm_photo_consistency(poses, grey, rig, n_per_segment=15,
                                                    radius_mm=0.0, half_px=5, min_contrast=3.0)
    assert score[0] > 0.85
    assert np.all(np.diff(score[:5]) < 0)
    assert score[4] < 0.3 and score[5] < 0.3


def test_an_arm_before_broad_stripes_must_beat_the_stripes_themselves(rig) -> None:
    grey = _wall_images(rig, gain_right=0.8, texture=_broad_stripes)
    poses = np.stack([_arm_on_wall(WALL_Z_MM + dz) for dz in (0.0, -50.0, -100.0)])
    kw = dict(n_per_segment=15, radius_mm=0.0, half_px=5, min_contrast=3.0)
    plain = photo_consistency.arm_photo_consistency(poses, grey, rig, **kw)
    assert plain.min() > 0.7          # 10 cm before the wall still correlates
    contrast = photo_consistency.arm_photo_consistency(poses, grey, rig, behind_mm=100.0, **kw)
    assert np.all(np.diff(contrast) < -0.05) and contrast[2] < 0.0


def _shading(x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    # A plain sleeve's smooth shading: waves 300-400 mm long, about as contrasted within a patch
    # as the gate (a grey level or less per pixel), so that some patches pass it and some not.
    return 128 + 24 * np.sin(x_mm / 48.0) + 16 * np.sin(y_mm / 64.0 + 1.0)


def test_smooth_shading_about_as_contrasted_as_the_gate_says_nothing_of_depth(rig) -> None:
    """Easy 1755: patches of smooth shading pass the contrast gate here and fail it a few pixels
    away. Shading correlates at any depth; a point whose patch behind it failed the gate kept its
    whole correlation, and an arm laid over the shading won at every depth."""
    grey = _wall_images(rig, gain_right=0.8, texture=_shading)
    noise = np.random.default_rng(5)
    grey = {c: g + noise.normal(0.0, 0.8, g.shape).astype(np.float32) for c, g in grey.items()}
    poses = np.stack([_arm_on_wall(WALL_Z_MM + dz) for dz in (0.0, -50.0, -100.0, 60.0)])
    kw = dict(n_per_segment=40, radius_mm=0.0, half_px=5, min_contrast=3.0)
    uv = rig.camera("left").project(photo_consistency.arm_samples(
        poses[:, 0, None], poses[:, 1], poses[:, 2, None], 40))
    _, usable = photo_consistency.patch_ncc(grey["left"], grey["left"], uv, uv, half_px=5,
                                            min_contrast=3.0)
    assert 0.2 < usable.mean() < 0.8     # the gate cuts through the shading
    plain = photo_consistency.arm_photo_consistency(poses, grey, rig, **kw)
    assert plain.min() > 0.5              # shading alone correlates at every depth
    contrast = photo_consistency.arm_photo_consistency(poses, grey, rig, behind_mm=100.0, **kw)
    assert np.abs(contrast).max() < 0.03  # was 0.13 at 100 mm before the wall


def test_a_flat_patch_is_not_used_and_a_patch_off_the_image_neither(rig) -> None:
    flat = {"left": np.full((480, 640), 90.0, np.float32),
            "right": np.full((480, 640), 90.0, np.float32)}
    uv = np.array([[320.0, 240.0], [2.0, 240.0], [320.0, np.nan]])
    ncc, usable = photo_consistency.patch_ncc(flat["left"], flat["right"], uv, uv, half_px=5,
                                              min_contrast=3.0)
    assert not usable.any() and np.all(ncc == 0.0)
    grey = _wall_images(rig)
    ncc, usable = photo_consistency.patch_ncc(grey["left"], grey["left"], uv, uv, half_px=5,
                                              min_contrast=3.0)
    assert usable.tolist() == [True, False, False]
    assert ncc[0] == pytest.approx(1.0)


def test_each_patch_is_the_square_of_the_image_about_its_rounded_pixel() -> None:
    grey = np.random.default_rng(2).integers(0, 256, (40, 60)).astype(np.float32)
    uv = np.array([[[10.4, 7.6], [54.0, 34.0]], [[5.0, 5.0], [56.0, 20.0]],
                   [[np.nan, 20.0], [30.0, np.inf]]])   # (3, 2, 2)
    patches, inside = photo_consistency._patches(grey, uv, 5)
    assert patches.shape == (3, 2, 11, 11)
    # u = 56 reaches past column 59; a point that does not project is outside too.
    assert inside.tolist() == [[True, True], [True, False], [False, False]]
    np.testing.assert_array_equal(patches[0, 0], grey[3:14, 5:16])
    np.testing.assert_array_equal(patches[0, 1], grey[29:40, 49:60])
    np.testing.assert_array_equal(patches[1, 0], grey[0:11, 0:11])


def test_front_surface_points_lie_on_the_sleeve_towards_the_viewpoint() -> None:
    view = np.zeros(3)
    axis = np.array([[0.0, 0.0, 2000.0]] * 3)
    tilt = np.radians([90.0, 30.0, 5.0])      # the arm's angle to the line of sight
    direction = np.stack([np.sin(tilt), np.zeros(3), np.cos(tilt)], axis=-1)
    front = photo_consistency.front_surface_points(axis, direction, 50.0, view)
    np.testing.assert_allclose(front[:, :2], 0.0, atol=1e-9)    # on the line of sight
    off_axis = np.linalg.norm(np.cross(front - axis, direction), axis=-1)
    np.testing.assert_allclose(off_axis[:2], 50.0)              # on the cylinder: side-on, 30 deg
    assert 2000.0 - front[2, 2] == pytest.approx(125.0)         # end-on: cut at 2.5 radii


SAMPLE = Path(__file__).resolve().parent.parent / "sample_sessions" / "s1"


@pytest.mark.parametrize("behind_mm", [0.0, 100.0])
def test_the_true_arm_correlates_and_its_mirror_image_does_not(behind_mm) -> None:
    """The silhouette's blind spot: the elbow reflected through the plane of the shoulder-hand
    line and the cameras projects almost where the true one does. In the sample's rendered
    frames, the true arm's front surface correlates between the views and the reflection's not."""
    rig = read_rig(SAMPLE / "truth" / "cameras.yaml")
    frames = frame_source(open_session(SAMPLE))
    truth = read_csv_trajectory(SAMPLE / "ground_truth.csv", ground_truth=True)
    view = 0.5 * (rig.camera("left").centre_world_mm + rig.camera("right").centre_world_mm)
    margins = []
    for i in range(0, len(truth.frame), 8):
        S, E, H = truth.shoulder_mm[i], truth.elbow_mm[i], truth.hand_mm[i]
        normal = np.cross(H - S, view - S)
        normal /= np.linalg.norm(normal)
        mirrored = E - 2.0 * ((E - S) @ normal) * normal
        joints = np.stack([np.stack([S, E, H]), np.stack([S, mirrored, H])])
        score = photo_consistency.arm_photo_consistency(
            joints, frames.read(int(truth.frame[i])).grey(), rig, n_per_segment=20,
            radius_mm=50.0, half_px=5, min_contrast=3.0, skip_ends=(1, 2), behind_mm=behind_mm)
        margins.append(score[0] - score[1])
    assert len(margins) == 12
    assert min(margins) > 0.05 and np.mean(margins) > 0.4


def test_segment_distance_agrees_with_a_dense_search(rng) -> None:
    p0, p1, q0, q1 = (rng.normal(0.0, 100.0, (200, 3)) for _ in range(4))
    q1[:20] = q0[:20] + 0.5 * (p1[:20] - p0[:20])       # parallel pairs
    got = photo_consistency._segment_distance(p0, p1, q0, q1)
    s = np.linspace(0.0, 1.0, 401)
    a = p0[:, None] + s[None, :, None] * (p1 - p0)[:, None]
    b = q0[:, None] + s[None, :, None] * (q1 - q0)[:, None]
    dense = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))
    assert np.all(got <= dense + 1e-9) and np.all(got >= dense - 1.0)


def test_a_forearm_in_front_of_the_upper_arm_hides_it_and_a_sideways_one_nothing() -> None:
    camera = np.zeros(3)
    S, E = np.array([0.0, 0.0, 2000.0]), np.array([0.0, 300.0, 2000.0])
    t = np.linspace(0.05, 0.95, 10)[:, None]

    def hidden(H):
        axis = np.concatenate([S + t * (E - S), E + t * (H - E)])
        direction = np.concatenate([np.broadcast_to(E - S, (10, 3)),
                                    np.broadcast_to(H - E, (10, 3))])
        direction = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
        pts = photo_consistency.front_surface_points(axis, direction, 45.0, camera)
        return photo_consistency.hidden_by_the_arm(pts[None], camera, np.stack([S, E, H])[None],
                                                   45.0)[0]

    crossing = hidden(E + np.array([0.0, -300.0, -300.0]))  # the forearm comes back up, nearer
    assert crossing[3:7].all()                   # the upper arm's middle is behind it
    assert not crossing[10:].any()               # the forearm itself is in full view
    assert not hidden(E + np.array([350.0, 0.0, 0.0])).any()
