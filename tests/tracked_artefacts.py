"""A tracked session built by hand in well under a second, for the overlay, plot and export tests.

Known arm poses are drawn as silhouettes, the real tracker (`tracking.track_frame`) runs on them
and its results are written the way `armcap track` writes them: trajectory.csv, similarity/,
segment/silhouettes.bin and calibration.yaml under SESSION/armcap/, plus ground_truth.csv and
plain grey frames. `from tracked_artefacts import ...` (tests/ is on sys.path).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from armcap_cli import body, tracking
from armcap_cli.config import Settings
from armcap_cli.rig import StereoRig, dump_yaml, rig_to_dict
from armcap_cli.silhouettes import SilhouetteWriter
from armcap_cli.similarity_store import SimilarityWriter
from armcap_cli.trajectory import GROUND_TRUTH_COLUMNS, result_row, trajectory_writer

BACKGROUND_BGR = (96, 96, 96)
FPS = 30.0


@dataclass(frozen=True)
class Tracked:
    root: Path
    out: Path
    results: list[tracking.FrameResult]
    curves: list[tracking.Curve]
    truth_mm: np.ndarray        # (F, 4, 3) head, shoulder, elbow, hand
    alphas_rad: np.ndarray      # (A,)


def true_poses(n_frames: int, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    """Joints (F, 4, 3) and angles (F, 4) of a smooth, legal arm motion in front of the rig."""
    sub = settings.subject
    k = np.arange(n_frames)
    head = np.stack([-60.0 + 2.0 * k, -150.0 + 1.0 * k, 1900.0 + 0 * k], axis=1)
    shoulder = body.shoulder_from_head(head, sub)
    angles = np.radians(np.stack([150.0 - 4.0 * k, 20.0 + 5.0 * k, 45.0 + 3.0 * k,
                                  -30.0 + 2.0 * k], axis=1))
    elbow, hand = body.angles_to_joints(angles, shoulder, upper_arm_mm=sub.upper_arm_mm,
                                        forearm_mm=sub.forearm_mm)
    return np.stack([head, shoulder, elbow, hand], axis=1), angles


def arm_mask(rig: StereoRig, camera: str, joints_mm: np.ndarray, *, width_px: int = 18
             ) -> np.ndarray:
    """(H, W) uint8 silhouette: the true arm as a thick polyline (value 1)."""
    w, h = rig.image_size_px
    mask = np.zeros((h, w), np.uint8)
    t = np.linspace(0.0, 1.0, 30)[:, None]
    S, E, H = joints_mm[1], joints_mm[2], joints_mm[3]
    pts = np.concatenate([S + t * (E - S), E + t * (H - E)])
    px = rig.camera(camera).project(pts)
    cv2.polylines(mask, [np.round(px).astype(np.int32).reshape(-1, 1, 2)], False, 1, width_px)
    return mask


def write_tracked_session(root: Path, rig: StereoRig, settings: Settings, *, n_frames: int = 6,
                          no_hand: tuple[int, ...] = (2,), ground_truth: bool = True) -> Tracked:
    """Write a session folder and its `armcap track` outputs; frames in `no_hand` lose the hand."""
    root = Path(root)
    out = root / "armcap"
    w, h = rig.image_size_px
    (root / "session.yaml").parent.mkdir(parents=True, exist_ok=True)
    # Tracked here without the stage: no sag estimate, so the session says what was used.
    (root / "session.yaml").write_text(f"fps: {FPS}\nsubject:\n  sleeve_sag_mm: 0\n",
                                       encoding="utf-8")
    subject = replace(settings.subject, sleeve_sag_mm=0.0)
    grey = np.full((h, w, 3), BACKGROUND_BGR, np.uint8)
    for cam in ("left", "right"):
        (root / "frames" / cam).mkdir(parents=True, exist_ok=True)
        for k in range(n_frames):
            cv2.imwrite(str(root / "frames" / cam / f"{k:04d}.png"), grey)
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.yaml").write_text(dump_yaml(rig_to_dict(rig)), encoding="utf-8")

    joints, angles = true_poses(n_frames, settings)
    alphas = tracking.alpha_grid(settings.track.alpha_step_rad)
    history = tracking.History()
    results, curves = [], []
    sims = SimilarityWriter(out / "similarity", n_frames, alphas)
    with SilhouetteWriter(out / "segment" / "silhouettes.bin", (w, h)) as sil, \
            trajectory_writer(out / "trajectory.csv") as rows:
        for k in range(n_frames):
            masks = {c: arm_mask(rig, c, joints[k]) for c in ("left", "right")}
            for c in ("left", "right"):
                sil.add(k, c, masks[c])
            hand = np.full(3, np.nan) if k in no_hand else joints[k, 3]
            result, curve, history = tracking.track_frame(
                k, k / FPS, joints[k, 0], hand, masks, rig, subject, settings.track, history)
            rows.writerow(result_row(result))
            sims.write(k, curve)
            results.append(result)
            curves.append(curve)
    sims.commit()
    if ground_truth:
        with open(root / "ground_truth.csv", "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(GROUND_TRUTH_COLUMNS)
            for k in range(n_frames):
                writer.writerow([k, *(f"{v:.4f}" for v in joints[k].ravel()),
                                 *(f"{np.degrees(a):.5f}" for a in angles[k])])
    return Tracked(root, out, results, curves, joints, alphas)
