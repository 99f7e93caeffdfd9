"""Export: the BVH round trip (joints from the file's own channels = trajectory.csv), held frames,
TRC and joint-angle CSV contents, the export axes, and the CLI's errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tracked_artefacts import Tracked, write_tracked_session

from armcap_cli import body, export, geometry
from armcap_cli.cli import main
from armcap_cli.errors import StageError
from armcap_cli.rig import StereoRig
from armcap_cli.trajectory import Trajectory, read_csv_trajectory


@pytest.fixture
def tracked(tmp_path: Path, rig: StereoRig, settings) -> Tracked:
    return write_tracked_session(tmp_path / "s", rig, settings, n_frames=6, no_hand=(0, 3))


def _run(*args: str):
    return CliRunner().invoke(main, list(args))


def _bvh_joints_cam(path: Path) -> dict[str, np.ndarray]:
    bvh = export.read_bvh(path.read_text(encoding="utf-8"))
    return {k: export.export_to_cam(v) for k, v in export.bvh_positions(bvh).items()}


def test_bvh_round_trip_matches_trajectory_csv(tracked: Tracked) -> None:
    result = _run("export", str(tracked.root), "--format", "bvh")
    assert result.exit_code == 0, result.output
    path = tracked.out / "export" / "arm.bvh"
    traj = read_csv_trajectory(tracked.out / "trajectory.csv")
    joints = _bvh_joints_cam(path)
    ok = export.has_pose(traj)
    assert ok.sum() == 4
    for bvh_name, joint in (("shoulder", "shoulder"), ("elbow", "elbow"),
                            ("elbow_end", "hand")):
        err = np.linalg.norm(joints[bvh_name][ok] - traj.joint(joint)[ok], axis=1)
        assert err.max() < 0.5, (joint, err)


def test_bvh_holds_the_last_pose_and_lists_held_frames(tracked: Tracked) -> None:
    assert _run("export", str(tracked.root), "--format", "bvh").exit_code == 0
    traj = read_csv_trajectory(tracked.out / "trajectory.csv")
    joints = _bvh_joints_cam(tracked.out / "export" / "arm.bvh")
    hand = joints["elbow_end"]
    # frame 0 has no pose before it: it shows the first pose (frame 1); frame 3 holds frame 2
    assert np.allclose(hand[0], traj.hand_mm[1], atol=0.5)
    assert np.allclose(hand[3], hand[2], atol=1e-9)
    held = (tracked.out / "export" / "arm.held.csv").read_text(encoding="utf-8")
    assert held == "frame,status,held_pose_of_frame\n0,no_hand,1\n3,no_hand,2\n"


def test_bvh_text_is_standard_syntax(tracked: Tracked) -> None:
    assert _run("export", str(tracked.root), "--format", "bvh").exit_code == 0
    text = (tracked.out / "export" / "arm.bvh").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert lines[:2] == ["HIERARCHY", "ROOT shoulder"]
    assert "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" in lines
    assert "\t\tCHANNELS 3 Zrotation Yrotation Xrotation" in lines
    assert "\t\tEnd Site" in lines
    m = lines.index("MOTION")
    assert lines[m + 1] == "Frames: 6"
    assert lines[m + 2] == "Frame Time: 0.03333333"
    motion = lines[m + 3:]
    assert len(motion) == 6 and all(len(row.split()) == 9 for row in motion)
    assert text.count("{") == text.count("}") == 3
    bvh = export.read_bvh(text)
    assert [j.name for j in bvh.joints] == ["shoulder", "elbow", "elbow_end"]
    assert bvh.frame_time_s == pytest.approx(1 / 30, abs=1e-8)


def _random_trajectory(rng: np.random.Generator, n: int, *, upper_mm: float = 290.0,
                       fore_mm: float = 360.0) -> Trajectory:
    """Random arms in all directions, including the poles (straight up / straight down)."""
    angles = np.stack([rng.uniform(0, np.pi, n), rng.uniform(-np.pi, np.pi, n),
                       rng.uniform(0, np.radians(145), n), rng.uniform(-np.pi, np.pi, n)], 1)
    angles[:4, 0] = [0.0, np.pi, 1e-7, np.pi - 1e-7]   # the Euler singularity lies here
    angles[4, 2] = 0.0                                  # a straight arm
    shoulder = rng.uniform(-300, 300, (n, 3)) + [0, 0, 2000]
    elbow, hand = body.angles_to_joints(angles, shoulder, upper_arm_mm=upper_mm,
                                        forearm_mm=fore_mm)
    nan = np.full(n, np.nan)
    return Trajectory(np.arange(n), ("ok",) * n, shoulder - [170, 230, 70], shoulder, elbow,
                      hand, angles, np.arange(n) / 30, nan, nan)


def test_bvh_round_trip_for_any_pose(rng: np.random.Generator) -> None:
    traj = _random_trajectory(rng, 300)
    text = export.bvh_text(traj, export.hold_last_pose(traj), fps=30)
    joints = {k: export.export_to_cam(v)
              for k, v in export.bvh_positions(export.read_bvh(text)).items()}
    assert np.abs(joints["shoulder"] - traj.shoulder_mm).max() < 1e-3
    assert np.linalg.norm(joints["elbow"] - traj.elbow_mm, axis=1).max() < 0.01
    assert np.linalg.norm(joints["elbow_end"] - traj.hand_mm, axis=1).max() < 0.01


def test_bvh_channels_are_the_contracts_rotations(rng: np.random.Generator) -> None:
    """Channels = R_s and R_e of session_format.md, written in the Y-up export axes."""
    traj = _random_trajectory(rng, 50)
    filled = export.hold_last_pose(traj)
    R_s, R_e = export.bvh_rotations(filled.joints_mm)
    assert np.allclose(np.linalg.det(R_s), 1) and np.allclose(np.linalg.det(R_e), 1)
    up = np.array([0.0, 1.0, 0.0])   # the rest pose: the arm straight up
    u_cam = (traj.elbow_mm - traj.shoulder_mm) / 290.0
    assert np.allclose(R_s @ up, export.cam_to_export(u_cam), atol=1e-6)
    # the elbow's local rotation turns the rest direction onto the forearm in the elbow frame
    f_cam = (traj.hand_mm - traj.elbow_mm) / 360.0
    assert np.allclose(np.einsum("fij,fjk,k->fi", R_s, R_e, up), export.cam_to_export(f_cam),
                       atol=1e-6)


def test_export_axes_are_right_handed_y_up() -> None:
    R = export.R_EXPORT_FROM_CAM
    assert np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ geometry.UP_CAM, [0, 1, 0])          # up
    assert np.allclose(R @ [0, 0, -1], [0, 0, 1])               # towards the cameras
    assert np.allclose(R @ [1, 0, 0], [1, 0, 0])                # the subject's left
    p = np.array([[1.0, 2.0, 3.0]])
    assert np.allclose(export.export_to_cam(export.cam_to_export(p)), p)


def test_trc_has_units_markers_and_the_trajectory(tracked: Tracked) -> None:
    result = _run("export", str(tracked.root), "--format", "trc")
    assert result.exit_code == 0, result.output
    lines = (tracked.out / "export" / "arm.trc").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\tarm.trc"
    head = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))
    assert head["Units"] == "mm" and head["NumFrames"] == "6" and head["NumMarkers"] == "4"
    assert head["DataRate"] == "30"
    assert lines[3].split("\t")[:3] == ["Frame#", "Time", "head"]
    assert [t for t in lines[3].split("\t") if t][2:] == ["head", "shoulder", "elbow", "hand"]
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"]
    rows = [r.split("\t") for r in lines[6:]]
    assert [r[0] for r in rows] == ["1", "2", "3", "4", "5", "6"]
    traj = read_csv_trajectory(tracked.out / "trajectory.csv")
    markers = export.export_to_cam(np.array([[float(v) for v in r[2:]] for r in rows]
                                            ).reshape(6, 4, 3))
    assert np.allclose(markers[1, 2], traj.elbow_mm[1], atol=1e-3)
    assert np.allclose(markers[3], markers[2])                          # held
    assert (tracked.out / "export" / "arm.held.csv").exists()


def test_csv_angles_keeps_gaps_empty(tracked: Tracked) -> None:
    out = tracked.root / "angles_out.csv"
    result = _run("export", str(tracked.root), "--format", "csv-angles", "-o", str(out))
    assert result.exit_code == 0, result.output
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == ("frame,time_s,status,theta_s_deg,phi_s_deg,theta_e_deg,phi_e_deg,"
                        "alpha_deg,similarity")
    assert lines[1].startswith("0,0.000000,no_hand,,,,,,")
    traj = read_csv_trajectory(tracked.out / "trajectory.csv")
    values = [float(v) for v in lines[2].split(",")[3:7]]
    assert np.allclose(values, np.degrees(traj.angles_rad[1]), atol=1e-3)


def test_nothing_to_hold_is_an_error(rng: np.random.Generator) -> None:
    traj = _random_trajectory(rng, 5)
    bad = Trajectory(traj.frame, ("no_hand",) * 5, *(getattr(traj, f) for f in (
        "head_mm", "shoulder_mm", "elbow_mm", "hand_mm", "angles_rad", "time_s", "alpha_rad",
        "similarity")))
    with pytest.raises(StageError, match="no frame with an arm pose"):
        export.hold_last_pose(bad)


def test_export_without_trajectory_says_run_track(make_session) -> None:
    root = make_session()
    result = _run("export", str(root), "--format", "bvh")
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {root / 'armcap' / 'trajectory.csv'}: not found; run `armcap track {root}` "
        "first")


def test_export_needs_a_known_format(tracked: Tracked) -> None:
    assert _run("export", str(tracked.root)).exit_code == 2
    assert _run("export", str(tracked.root), "--format", "fbx").exit_code == 2


def test_export_results_option_names_the_folder(tracked: Tracked, tmp_path: Path) -> None:
    result = _run("export", str(tracked.root), "--format", "bvh", "--results",
                  str(tmp_path / "elsewhere"))
    assert result.exit_code == 1
    assert (f"Error: {tmp_path / 'elsewhere' / 'trajectory.csv'}: not found; run `armcap track "
            f"{tracked.root}` first (with -o {tmp_path / 'elsewhere'})") in result.output
