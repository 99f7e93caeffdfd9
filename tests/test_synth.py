"""armcap synth: determinism, contract layout, and ground truth that agrees with the pictures."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from armcap_cli import body, config, motion, synth_render, synth_scene, synth_writer
from armcap_cli.rig import read_rig
from armcap_cli.session import frame_source, open_session, pair_by_name, read_image

SAMPLE = Path(__file__).resolve().parent.parent / "sample_sessions" / "s1"


def _quiet(it, total, desc):
    return it


def _render(out: Path, seed: int, frames: int, variant: str = "standard", views: int = 2
            ) -> Path:
    synth_writer.write_session(out, seed=seed, n_frames=frames, variant=variant,
                               image_format="png", force=True, progress=_quiet, workers=1,
                               n_views=views)
    return out


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


def _gt(session: Path) -> dict[str, np.ndarray]:
    header, data = _read_csv(session / "ground_truth.csv")
    return {name: data[:, i] for i, name in enumerate(header)}


def _joint(gt: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.stack([gt[f"{name}_{a}"] for a in "xyz"], axis=-1)


# ---------------------------------------------------------------------------- determinism


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path: Path) -> None:
    a = _digest(_render(tmp_path / "a", seed=5, frames=2))
    b = _digest(_render(tmp_path / "b", seed=5, frames=2))
    c = _digest(_render(tmp_path / "c", seed=6, frames=2))
    assert a == b
    assert a.keys() == c.keys()
    assert a["frames/left/000000.png"] != c["frames/left/000000.png"]


def test_worker_count_does_not_change_bytes(tmp_path: Path) -> None:
    one = _render(tmp_path / "one", seed=8, frames=2)
    two = tmp_path / "two"
    synth_writer.write_session(two, seed=8, n_frames=2, variant="standard", image_format="png",
                               force=True, progress=_quiet, workers=2, n_views=2)
    assert _digest(one) == _digest(two)


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "s"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    from armcap_cli.errors import SessionLayoutError
    with pytest.raises(SessionLayoutError, match="exists and is not empty; pass --force"):
        synth_writer.write_session(out, seed=1, n_frames=1, variant="easy", image_format="png",
                                   force=False, progress=_quiet, workers=1, n_views=1)
    assert (out / "keep.txt").read_text() == "mine"


# ---------------------------------------------------------------------------- the contract


def test_session_follows_the_contract(tmp_path: Path) -> None:
    out = _render(tmp_path / "s", seed=9, frames=3, views=2)
    session = open_session(out)
    source = frame_source(session)
    assert len(source) == 3 and source.image_size_px == (640, 480)
    assert len(pair_by_name(out / "calibration" / "left", out / "calibration" / "right",
                            what="calibration")) == 2
    assert read_image(out / "background" / "left.png").shape == (480, 640, 3)
    # session.yaml validates against the real config schema, with nothing unknown.
    resolved = config.load_config(session_yaml=out / "session.yaml")
    assert resolved.settings.checkerboard.inner_corners == (9, 6)
    header, data = _read_csv(out / "ground_truth.csv")
    assert header == ["frame", "head_x", "head_y", "head_z", "shoulder_x", "shoulder_y",
                      "shoulder_z", "elbow_x", "elbow_y", "elbow_z", "hand_x", "hand_y",
                      "hand_z", "theta_s", "phi_s", "theta_e", "phi_e"]
    assert data[:, 0].tolist() == [0, 1, 2]
    rig = read_rig(out / "truth" / "cameras.yaml")
    assert 200 <= rig.baseline_mm <= 400
    assert np.all(rig.dist_left != 0) and np.all(rig.dist_right != 0)


# ---------------------------------------------------------------------------- ground truth


def _skin(image_bgr: np.ndarray) -> np.ndarray:
    f = image_bgr.astype(np.float64)
    s = f.sum(axis=2) + 1e-9
    r, g = f[..., 2] / s, f[..., 1] / s
    return (r > 0.36) & (r < 0.65) & (g > 0.22) & (g < 0.38) & (s > 90)


def test_ground_truth_head_and_hand_land_on_rendered_skin() -> None:
    rig = read_rig(SAMPLE / "truth" / "cameras.yaml")
    gt = _gt(SAMPLE)
    _, vis = _read_csv(SAMPLE / "truth" / "visibility.csv")
    checked = 0
    for k in range(0, len(gt["frame"]), 6):
        for c, cam in enumerate(("left", "right")):
            image = read_image(SAMPLE / "frames" / cam / f"{k:06d}.jpg")
            skin = _skin(image)
            for name, col in (("head", 1 + c), ("hand", 3 + c)):
                if vis[k, col] < 0.8:
                    continue
                u, v = np.rint(rig.camera(cam).project(_joint(gt, name)[k])).astype(int)
                window = skin[v - 2:v + 3, u - 2:u + 3]
                assert window.mean() > 0.5, f"frame {k} {cam} {name} at ({u}, {v}) not on skin"
                checked += 1
    assert checked > 40


def test_forward_kinematics_of_gt_angles_reproduces_gt_joints() -> None:
    gt = _gt(SAMPLE)
    subject = config.load_config(session_yaml=SAMPLE / "session.yaml").settings.subject
    angles = np.radians(np.stack([gt[a] for a in body.ANGLE_NAMES], axis=-1))
    E, H = body.angles_to_joints(angles, _joint(gt, "shoulder"),
                                 upper_arm_mm=subject.upper_arm_mm, forearm_mm=subject.forearm_mm)
    assert np.abs(E - _joint(gt, "elbow")).max() < 0.5
    assert np.abs(H - _joint(gt, "hand")).max() < 0.5


def test_sample_session_is_small_and_long_enough() -> None:
    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size < 15 * 2**20
    assert len(list((SAMPLE / "frames" / "left").glob("*.jpg"))) >= 90


# ---------------------------------------------------------------------------- motion


@pytest.fixture(scope="module", params=[("easy", 21), ("standard", 22), ("hard", 23),
                                        ("standard", 31)])
def scene(request) -> synth_scene.Scene:
    variant, seed = request.param
    return synth_scene.draw_scene(seed, 150, variant, n_views=1, n_out_of_frame=0)


def _arm(scene: synth_scene.Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    S, E, H = zip(*(scene.arm_world(k) for k in range(scene.n_frames)), strict=True)
    return np.array(S), np.array(E), np.array(H)


def test_motion_inside_table1(scene: synth_scene.Scene) -> None:
    S, E, H = _arm(scene)
    angles = body.joints_to_angles(S, E, H)
    assert body.within_limits(angles, synth_scene.TABLE1).all()


def test_motion_speed_and_acceleration_below_the_limits(scene: synth_scene.Scene) -> None:
    S, E, H = _arm(scene)
    speed, accel = motion.angular_rates(body.segment_directions(S, E, H), 1.0 / scene.fps)
    assert np.degrees(speed).max() < 400.0
    assert np.degrees(accel).max() < 4000.0
    assert np.degrees(speed).max() > 60.0  # it does move


def test_motion_never_enters_torso_or_head(scene: synth_scene.Scene) -> None:
    b = scene.body
    S, E, H = _arm(scene)
    # Into body coordinates (the subject may lean), then test the untilted model.
    to_body = [(p - scene.body_origin_mm) @ scene.R_world_from_body for p in (S, E, H)]
    model = synth_scene.subject_model(b, np.zeros(3))
    assert not body.arm_collides(*to_body, np.zeros(3), model, step_mm=5.0).any()


def test_motion_includes_hand_before_torso_and_arm_above_shoulder(scene) -> None:
    b = scene.body
    S, E, H = _arm(scene)
    Sb, Hb = ((p - scene.body_origin_mm) @ scene.R_world_from_body for p in (S, H))
    c = b.torso_centre
    before_torso = ((np.abs(Hb[:, 0] - c[0]) < b.torso_radii[0])
                    & (Hb[:, 2] < c[2] - b.torso_radii[1])
                    & (np.abs(Hb[:, 1] - c[1]) < b.torso_height / 2))
    raised = Hb[:, 1] < Sb[:, 1] - 150
    assert before_torso.any()
    assert raised.any()


def test_session_yaml_matches_the_rendered_body() -> None:
    data = yaml.safe_load((SAMPLE / "session.yaml").read_text())
    gt = _gt(SAMPLE)
    offset = _joint(gt, "shoulder") - _joint(gt, "head")
    # Frontoparallel model vs the (slightly leaning, swaying) truth: within a few mm.
    assert np.abs(offset - data["subject"]["shoulder_from_head_mm"]).max() < 20.0
    lengths = np.linalg.norm(_joint(gt, "elbow") - _joint(gt, "shoulder"), axis=1)
    assert np.allclose(lengths, data["subject"]["upper_arm_mm"], atol=0.01)


def test_hand_covers_the_face_only_where_the_variant_allows(scene) -> None:
    b = scene.body
    _, _, H = _arm(scene)
    Hb = (H - scene.body_origin_mm) @ scene.R_world_from_body
    c = b.head_centre
    before_face = ((np.abs(Hb[:, 0] - c[0]) < b.head_radii[0] + 70)
                   & (np.abs(Hb[:, 1] - c[1]) < b.head_height / 2 + 70) & (Hb[:, 2] < c[2]))
    if not scene.variant.hand_may_cover_face:
        assert not before_face.any()
    else:
        assert scene.variant.name == "hard"


def test_hand_seen_by_both_cameras_in_the_sample() -> None:
    # Easy and standard motion keeps the hand in the line of sight of both cameras.
    _, vis = _read_csv(SAMPLE / "truth" / "visibility.csv")
    seen = (vis[:, 3] > 0.5) & (vis[:, 4] > 0.5)
    assert seen.mean() >= 0.95


def _rays_and_in_frame_hand_px(scene: synth_scene.Scene, k: int) -> tuple[object, int]:
    rays = synth_render.camera_rays(scene, "left")
    frame = synth_render._Frame(rays.dirs.shape[0])
    _, E, H = scene.arm_world(k)
    R_hand = synth_render._hand_frame((H - E) / np.linalg.norm(H - E), scene.hand_roll_rad[k])
    synth_render._draw_hand(scene, rays, frame, "left", H, R_hand, synth_render.HAND)
    return rays, int(np.count_nonzero(frame.label == synth_render.HAND))


def test_a_hand_half_out_of_the_frame_counts_as_half_visible() -> None:
    # The visibility truth divides by what the hand would cover on a sensor without edges: a hand
    # cut by the image border is not wholly visible just because nothing stands in front of it.
    scene = synth_scene.draw_scene(22, 3, "standard", n_views=1, n_out_of_frame=0)
    pinhole = dataclasses.replace(scene.rig, dist_left=np.zeros(5), dist_right=np.zeros(5))
    scene = dataclasses.replace(scene, rig=pinhole)
    rays, whole = _rays_and_in_frame_hand_px(scene, 0)
    assert whole > 500
    assert synth_render.unoccluded_hand_px(scene, 0, "left", rays) == whole
    # Move the sensor (not the hand) by whole pixels so the hand's centre lands on the left edge.
    u = scene.rig.camera("left").project(scene.arm_world(0)[2][None])[0, 0]
    K = scene.rig.K_left.copy()
    K[0, 2] -= np.round(u)
    edged = dataclasses.replace(scene, rig=dataclasses.replace(pinhole, K_left=K))
    rays, in_frame = _rays_and_in_frame_hand_px(edged, 0)
    assert 0.35 * whole < in_frame < 0.65 * whole
    assert synth_render.unoccluded_hand_px(edged, 0, "left", rays) == whole
