"""`armcap synth`: write a synthetic session folder per the session contract, with ground truth.

The session is built in a temporary folder beside OUT and moved into place at the end, so a
failed or interrupted run never leaves a half-written session. Images of different frames are
rendered in parallel processes; every image has its own noise seed, so the bytes do not depend
on the number of processes.
"""

from __future__ import annotations

import contextlib
import csv
import io
import multiprocessing
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import yaml

from armcap_cli import body, geometry, outputs, synth_render
from armcap_cli.errors import SessionLayoutError
from armcap_cli.rig import dump_yaml, rig_to_dict
from armcap_cli.synth_scene import Scene, draw_scene, subject_model

CAMERAS = ("left", "right")
GT_COLUMNS = ("frame", "head_x", "head_y", "head_z", "shoulder_x", "shoulder_y", "shoulder_z",
              "elbow_x", "elbow_y", "elbow_z", "hand_x", "hand_y", "hand_z", "theta_s", "phi_s",
              "theta_e", "phi_e")
VIS_COLUMNS = ("frame", "head_visible_left", "head_visible_right", "hand_visible_left",
               "hand_visible_right", "hand_px_left", "hand_px_right")
Progress = Callable[[Iterable, int, str], Iterator]

_WORKER: dict = {}


def _noise_seed(seed: int, kind: int, index: int, camera: str) -> int:
    return int(np.random.SeedSequence([seed, kind, index, CAMERAS.index(camera)])
               .generate_state(1)[0])


def _encode(image: np.ndarray, image_format: str) -> bytes:
    params = [cv2.IMWRITE_JPEG_QUALITY, 92] if image_format == "jpg" else \
        [cv2.IMWRITE_PNG_COMPRESSION, 6]
    ok, buf = cv2.imencode("." + image_format, image, params)
    if not ok:  # pragma: no cover
        raise RuntimeError("image encoding failed")
    return buf.tobytes()


def _init_worker(scene: Scene, rays: dict, image_format: str) -> None:
    cv2.setNumThreads(1)
    _WORKER.update(scene=scene, rays=rays, image_format=image_format)


def _render_frame_job(k: int) -> tuple[int, list[bytes], list[float], list[int]]:
    scene, rays, fmt = _WORKER["scene"], _WORKER["rays"], _WORKER["image_format"]
    encoded, head_vis, hand_vis, hand_px = [], [], [], []
    for cam in CAMERAS:
        image, labels = synth_render.render_frame(scene, k, cam, rays[cam],
                                                  _noise_seed(scene.seed, 1, k, cam))
        encoded.append(_encode(image, fmt))
        face_alone = synth_render.face_mask(scene, k, cam, rays[cam]).sum()
        head_vis.append(float(np.count_nonzero(labels == synth_render.FACE)) /
                        max(int(face_alone), 1))
        visible = int(np.count_nonzero(labels == synth_render.HAND))
        hand_vis.append(visible / max(synth_render.unoccluded_hand_px(scene, k, cam, rays[cam]),
                                      1))
        hand_px.append(visible)
    return k, encoded, head_vis + hand_vis, hand_px


def _render_view_job(view: int) -> tuple[int, list[bytes]]:
    scene, rays, fmt = _WORKER["scene"], _WORKER["rays"], _WORKER["image_format"]
    return view, [_encode(synth_render.render_board_view(scene, view, cam, rays[cam],
                                                         _noise_seed(scene.seed, 2, view, cam)),
                          fmt) for cam in CAMERAS]


def head_point_body(scene: Scene, rays: dict) -> np.ndarray:
    """The contract's head point, in body coordinates: the triangulated face-blob centroid."""
    xy = []
    for cam in CAMERAS:
        mask = synth_render.face_mask(scene, 0, cam, rays[cam])
        v, u = np.nonzero(mask)
        cam_model = scene.rig.camera(cam)
        xy.append(geometry.undistort_pixels(np.array([[u.mean(), v.mean()]]), cam_model.K,
                                            cam_model.dist))
    P = geometry.triangulate_linear(xy[0], xy[1], scene.rig.R_right_from_left,
                                    scene.rig.t_right_from_left_mm)[0]
    return scene.R_world_from_body.T @ (P - scene.body_origin_mm[0])


def ground_truth_rows(scene: Scene, head_body: np.ndarray) -> list[list[float]]:
    """One row per frame: head, shoulder, elbow, hand (mm) and the four angles (degrees)."""
    rows = []
    for k in range(scene.n_frames):
        head = scene.to_world(k, head_body)
        S, E, H = scene.arm_world(k)
        angles = np.degrees(body.joints_to_angles(S, E, H))
        rows.append([k, *head, *S, *E, *H, *angles])
    return rows


def session_yaml_text(scene: Scene, head_body: np.ndarray) -> str:
    subj = subject_model(scene.body, head_body)

    def cyl(c) -> dict:
        return {"centre_from_head_mm": [round(v, 3) for v in c.centre_from_head_mm],
                "radii_mm": [round(v, 3) for v in c.radii_mm], "height_mm": round(c.height_mm, 3)}

    data = {
        "fps": scene.fps,
        "checkerboard": {"inner_corners": list(scene.board.inner_corners),
                         "square_mm": scene.board.square_mm},
        "subject": {
            "upper_arm_mm": round(subj.upper_arm_mm, 3),
            "forearm_mm": round(subj.forearm_mm, 3),
            "shoulder_from_head_mm": [round(v, 3) for v in subj.shoulder_from_head_mm],
            "torso": cyl(subj.torso),
            "head": cyl(subj.head),
        },
    }
    header = (f"# armcap synth --seed {scene.seed} --frames {scene.n_frames} --variant "
              f"{scene.variant.name}\n# Subject as rendered: offsets from the head point (the "
              "triangulated face centroid), camera axes, mm.\n")
    return header + dump_yaml(data)


def _csv_text(columns: Iterable[str], rows: Iterable[Iterable[float]], fmt: str) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([int(row[0])] + [fmt % v for v in row[1:]])
    return buf.getvalue()


@contextlib.contextmanager
def _pool(workers: int, scene: Scene, rays: dict, image_format: str):
    if workers <= 1:
        _init_worker(scene, rays, image_format)
        yield None
        return
    # Not fork: a process that has already used OpenCV's thread pool can deadlock its children.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("forkserver"),
                             initializer=_init_worker,
                             initargs=(scene, rays, image_format)) as pool:
        yield pool


def _run(pool, job, items: list[int]) -> Iterator:
    if pool is None:
        return map(job, items)
    return pool.map(job, items, chunksize=2)


def write_session(out: Path, *, seed: int, n_frames: int, variant: str, image_format: str,
                  force: bool, progress: Progress, workers: int | None = None,
                  n_views: int = 16) -> str:
    """Render a whole session into `out`; returns a summary line.

    `n_views` calibration views are drawn, two of them partly out of one camera's frame.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise SessionLayoutError(f"{out}: exists and is not empty; pass --force to replace it")
    workers = workers if workers is not None else min(os.cpu_count() or 1, 4)
    scene = draw_scene(seed, n_frames, variant, n_views=n_views,
                       n_out_of_frame=min(2, max(n_views - 8, 0)))
    rays = {cam: synth_render.camera_rays(scene, cam) for cam in CAMERAS}
    head_body = head_point_body(scene, rays)

    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for sub in ("calibration/left", "calibration/right", "background", "frames/left",
                    "frames/right", "truth"):
            (tmp / sub).mkdir(parents=True)
        (tmp / "session.yaml").write_text(session_yaml_text(scene, head_body), encoding="utf-8")
        truth = rig_to_dict(scene.rig)
        truth["note"] = ("the true cameras this session was rendered with (same keys as "
                         "calibration.yaml); armcap itself never reads truth/")
        truth["out_of_frame_views"] = [f"{v:02d}" for v in scene.out_of_frame_views]
        (tmp / "truth" / "cameras.yaml").write_text(dump_yaml(truth), encoding="utf-8")
        for cam in CAMERAS:
            image = synth_render.render_background(scene, cam, rays[cam],
                                                   _noise_seed(seed, 3, 0, cam))
            (tmp / "background" / f"{cam}.{image_format}").write_bytes(
                _encode(image, image_format))
        vis_rows: list[list[float]] = []
        with _pool(workers, scene, rays, image_format) as pool:
            views = list(range(len(scene.board_poses)))
            for view, images in progress(_run(pool, _render_view_job, views), len(views),
                                         "synth calibration"):
                for cam, data in zip(CAMERAS, images, strict=True):
                    (tmp / "calibration" / cam / f"{view:02d}.{image_format}").write_bytes(data)
            frames = list(range(n_frames))
            for k, images, vis, px in progress(_run(pool, _render_frame_job, frames), n_frames,
                                               "synth frames"):
                for cam, data in zip(CAMERAS, images, strict=True):
                    (tmp / "frames" / cam / f"{k:06d}.{image_format}").write_bytes(data)
                vis_rows.append([k, *vis, *px])
        (tmp / "ground_truth.csv").write_text(
            _csv_text(GT_COLUMNS, ground_truth_rows(scene, head_body), "%.3f"), encoding="utf-8")
        (tmp / "truth" / "visibility.csv").write_text(
            _csv_text(VIS_COLUMNS, vis_rows, "%.3f"), encoding="utf-8")
        (tmp / "truth" / "scene.yaml").write_text(yaml.safe_dump({
            "seed": seed, "variant": variant, "frames": n_frames,
            "out_of_frame_views": [f"{v:02d}" for v in scene.out_of_frame_views],
            "sleeve_radius_mm": {"upper": float(scene.body.sleeve_upper_mm),
                                 "fore": float(scene.body.sleeve_fore_mm)},
            "body_tilt_deg": float(np.degrees(geometry.rotation_angle(scene.R_world_from_body))),
        }, sort_keys=False), encoding="utf-8")
        _replace_dir(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    outputs.remove_stale_temps(out)
    return (f"synth: wrote {out} ({n_frames} frames, {len(scene.board_poses)} calibration views, "
            f"variant {variant}, seed {seed})")


def _replace_dir(new: Path, target: Path) -> None:
    """Move a finished folder into place; an old one is removed only after the move."""
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.exists():
        os.replace(target, old)
    os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)
