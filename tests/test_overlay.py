"""Overlay: skeleton pixels where cv2 projects the joints, circle colours by reason, no stale
skeleton without a pose, the video's frame count and size, and the CLI's errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from tracked_artefacts import BACKGROUND_BGR, Tracked, write_tracked_session

from armcap_cli import overlay, tracking
from armcap_cli.cli import main
from armcap_cli.rig import StereoRig


@pytest.fixture
def tracked(tmp_path: Path, rig: StereoRig, settings) -> Tracked:
    return write_tracked_session(tmp_path / "s", rig, settings)


def _cv2_project(rig: StereoRig, camera: str, points_mm: np.ndarray) -> np.ndarray:
    """The independent oracle: OpenCV's own distorted projection."""
    cam = rig.camera(camera)
    rvec, _ = cv2.Rodrigues(np.asarray(cam.R_cam_from_world))
    px, _ = cv2.projectPoints(np.asarray(points_mm, np.float64).reshape(-1, 1, 3), rvec,
                              np.asarray(cam.t_cam_from_world_mm, np.float64), cam.K, cam.dist)
    return px.reshape(-1, 2)


def _grey(rig: StereoRig) -> np.ndarray:
    w, h = rig.image_size_px
    return np.full((h, w, 3), BACKGROUND_BGR, np.uint8)


def _is(pixel: np.ndarray, bgr: tuple[int, int, int], tol: int = 12) -> bool:
    return bool(np.all(np.abs(pixel.astype(int) - np.array(bgr)) <= tol))


def _view(joints: np.ndarray, *, has_pose: bool = True, **kw) -> overlay.ViewData:
    fields = dict(truth_mm=None, circle_mm=None, reason=None, silhouette=None) | kw
    return overlay.ViewData(joints, has_pose, **fields)


@pytest.mark.parametrize("camera", ["left", "right"])
def test_skeleton_is_drawn_where_opencv_projects_the_joints(tracked: Tracked, rig: StereoRig,
                                                            camera: str) -> None:
    joints = tracked.truth_mm[0]
    image = overlay.draw_view(_grey(rig), rig.camera(camera), _view(joints), header=[],
                              legend=False)
    px = _cv2_project(rig, camera, joints)
    for p in px:
        u, v = np.round(p).astype(int)
        assert _is(image[v, u], overlay.ESTIMATE_BGR), (camera, p, image[v, u])
    for a, b in zip(px[:-1], px[1:], strict=True):   # the bones between the joints
        u, v = np.round((a + b) / 2).astype(int)
        assert _is(image[v, u], overlay.ESTIMATE_BGR)
        # ... and nothing 25 px beside a bone
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
        u, v = np.round((a + b) / 2 + 25 * n).astype(int)
        assert _is(image[v, u], BACKGROUND_BGR, tol=0)


def test_draw_view_leaves_the_input_frame_alone(rig: StereoRig, tracked: Tracked) -> None:
    frame = _grey(rig)
    overlay.draw_view(frame, rig.camera("left"), _view(tracked.truth_mm[0]),
                      header=[("x", (255, 255, 255))], legend=True)
    assert np.all(frame == BACKGROUND_BGR)


def test_no_pose_shows_no_skeleton(tracked: Tracked, rig: StereoRig) -> None:
    joints = tracked.truth_mm[0]
    header = overlay.header_lines(frame=2, time_s=0.0667, status="no_hand", similarity=np.nan,
                                  note="", camera="left")
    image = overlay.draw_view(_grey(rig), rig.camera("left"), _view(joints, has_pose=False),
                              header=header, legend=False)
    for p in _cv2_project(rig, "left", joints):
        u, v = np.round(p).astype(int)
        patch = image[v - 3:v + 4, u - 3:u + 4].reshape(-1, 3)
        assert not any(_is(q, overlay.ESTIMATE_BGR, tol=40) for q in patch)
    # the reason is written instead (a red banner near the top centre)
    w = rig.image_size_px[0]
    top = image[:40, w // 4: 3 * w // 4].reshape(-1, 3)
    assert any(_is(q, (80, 80, 255), tol=30) for q in top)


def test_circle_is_coloured_by_each_alphas_reason(tracked: Tracked, rig: StereoRig) -> None:
    result = tracked.results[0]
    curve = tracked.curves[0]
    circle_mm = overlay.frame_circle(result.shoulder_mm, result.hand_mm, tracked.alphas_rad,
                                     upper_arm_mm=290, forearm_mm=360)
    view = _view(np.full((4, 3), np.nan), has_pose=False, circle_mm=circle_mm,
                 reason=curve.reason)
    image = overlay.draw_view(_grey(rig), rig.camera("left"), view, header=[], legend=False)
    px = rig.camera("left").project(circle_mm)
    checked = set()
    for i in range(len(px) - 1):
        code = int(curve.reason[i])
        # the middle of a segment whose neighbours share its reason has that reason's colour,
        # unless the (foreshortened) circle passes close by with another reason
        mid = (px[i] + px[i + 1]) / 2
        others = px[curve.reason != code]
        clear = len(others) == 0 or np.min(np.linalg.norm(others - mid, axis=1)) > 6
        if code == curve.reason[i - 1] == curve.reason[i + 1] and clear:
            u, v = np.round(mid).astype(int)
            assert _is(image[v, u], overlay.REASON_BGR[code], tol=60), (i, code, image[v, u])
            checked.add(code)
    assert {tracking.LEGAL, tracking.KINEMATIC} <= checked


def test_frame_circle_is_the_trackers_circle(tracked: Tracked, settings) -> None:
    """The overlay's circle, rebuilt from trajectory values, holds the tracker's elbow."""
    r = tracked.results[1]
    sub = settings.subject
    pts = overlay.frame_circle(r.shoulder_mm, r.hand_mm, tracked.alphas_rad,
                               upper_arm_mm=sub.upper_arm_mm, forearm_mm=sub.forearm_mm)
    step_mm = np.linalg.norm(pts[1] - pts[0])
    assert np.min(np.linalg.norm(pts - r.elbow_mm, axis=1)) <= step_mm
    assert overlay.frame_circle(r.shoulder_mm, np.full(3, np.nan), tracked.alphas_rad,
                                upper_arm_mm=290, forearm_mm=360) is None


def _video_info(path: Path) -> tuple[int, int, int, list[np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    return count, w, h, frames


@pytest.mark.parametrize("camera, width_factor", [("left", 1), ("both", 2)])
def test_render_overlay_video_has_every_frame_at_the_right_size(
        tracked: Tracked, rig: StereoRig, camera: str, width_factor: int) -> None:
    result = CliRunner().invoke(main, ["render-overlay", str(tracked.root), "--camera", camera])
    assert result.exit_code == 0, result.output
    videos = sorted(tracked.out.glob(f"overlay_{camera}.*"))
    assert len(videos) == 1 and videos[0].suffix in (".mp4", ".avi")
    assert str(videos[0]) in result.output and "(" in result.output  # names the codec
    assert not list(tracked.out.glob(".*tmp*"))                        # renamed into place
    count, w, h, frames = _video_info(videos[0])
    W, H = rig.image_size_px
    assert (count, w, h) == (6, W * width_factor, H)
    assert len(frames) == 6
    # decoded frame 0 still shows the skeleton at the projected hand (lossy codec: loose)
    u, v = np.round(_cv2_project(rig, "left", tracked.results[0].hand_mm[None])[0]).astype(int)
    assert _is(frames[0][v, u], overlay.ESTIMATE_BGR, tol=70), frames[0][v, u]


def test_render_overlay_output_option(tracked: Tracked, tmp_path: Path) -> None:
    target = tmp_path / "videos" / "mine.mp4"
    result = CliRunner().invoke(main, ["-q", "render-overlay", str(tracked.root), "-o",
                                       str(target)])
    assert result.exit_code == 0, result.output
    assert result.output == ""
    assert len(list(target.parent.glob("mine.*"))) == 1


def test_video_sink_falls_back_to_the_next_codec(tmp_path: Path) -> None:
    codecs = (("ZZZZ", ".mp4", "no such codec"), *overlay.CODECS[1:])
    with overlay.VideoSink(tmp_path / "v.mp4", fps=10, size_px=(64, 48), codecs=codecs) as sink:
        for k in range(3):
            sink.write(np.full((48, 64, 3), 40 * k, np.uint8))
    assert sink.codec != "no such codec"
    assert _video_info(sink.path)[:3] == (3, 64, 48)
    assert sorted(p.name for p in tmp_path.iterdir()) == [sink.path.name]


def test_video_sink_leaves_nothing_when_the_writer_fails(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="frame is 10x10"), \
            overlay.VideoSink(tmp_path / "v.mp4", fps=10, size_px=(64, 48)) as sink:
        sink.write(np.zeros((10, 10, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_render_overlay_without_trajectory_says_run_track(make_session) -> None:
    root = make_session()
    result = CliRunner().invoke(main, ["render-overlay", str(root)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {root / 'armcap' / 'trajectory.csv'}: not found; run `armcap track {root}` "
        "first")


def test_render_overlay_missing_session_and_bad_camera(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["render-overlay", str(tmp_path / "nope")])
    assert result.exit_code == 1
    assert f"Error: {tmp_path / 'nope'}: no such session folder" in result.output
    result = CliRunner().invoke(main, ["render-overlay", str(tmp_path), "--camera", "middle"])
    assert result.exit_code == 2


def test_render_overlay_without_calibration(tracked: Tracked) -> None:
    (tracked.out / "calibration.yaml").unlink()
    result = CliRunner().invoke(main, ["render-overlay", str(tracked.root)])
    assert result.exit_code == 1
    assert "calibration.yaml: not found; run `armcap calibrate` first" in result.output
