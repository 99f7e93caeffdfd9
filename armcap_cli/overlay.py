"""Overlay stage: tracking results drawn over the input frames (the paper's figure 6); the video.

The core draws on copies of uint8 BGR frames: the estimated and the true skeleton, the elbow
candidate circle coloured by why each alpha was rejected, the arm silhouette's outline and a text
header. The edge (`VideoSink`) streams frames into an MP4 (or AVI) that appears atomically.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from armcap_cli import outputs, tracking
from armcap_cli.errors import StageError
from armcap_cli.rig import CameraModel
from armcap_cli.trajectory import Trajectory

# BGR colours. The estimate is warm and solid, the truth cool and dashed, so the two read apart
# even where they overlap; reason colours follow the legend drawn on every frame.
ESTIMATE_BGR = (0, 215, 255)        # amber
TRUTH_BGR = (255, 255, 255)         # white, dashed
OUTLINE_ARM_BGR = (255, 160, 0)     # light blue: arm silhouette
OUTLINE_BODY_BGR = (110, 40, 20)    # navy: silhouette over the head/torso area
REASON_BGR = {
    tracking.LEGAL: (60, 220, 60),          # green
    tracking.KINEMATIC: (60, 60, 230),      # red
    tracking.COLLISION: (230, 60, 230),     # magenta
    tracking.SPEED: (0, 140, 255),          # orange
    tracking.ACCEL: (255, 255, 0),          # cyan (yellow would read as the estimate)
    tracking.NOT_TESTED: (150, 150, 150),   # grey
}
JOINT_LABELS = ("head", "shoulder", "elbow", "hand")
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class ViewData:
    """What to draw on one camera's frame; NaN (or None) where there is nothing to draw."""

    estimate_mm: np.ndarray        # (4, 3) head, shoulder, elbow, hand, world; NaN rows skipped
    has_pose: bool                 # the estimate holds an arm pose (status ok / reacquired)
    truth_mm: np.ndarray | None    # (4, 3) ground truth, or None
    circle_mm: np.ndarray | None   # (A, 3) elbow candidates at the similarity grid's alphas
    reason: np.ndarray | None      # (A,) uint8 reason codes (tracking.REASONS)
    silhouette: np.ndarray | None  # (H, W) uint8: 0 background, 1 arm, 2 body, 3 arm on it


def frame_circle(shoulder_mm: np.ndarray, hand_mm: np.ndarray, alpha_rad: np.ndarray, *,
                 upper_arm_mm: float, forearm_mm: float) -> np.ndarray | None:
    """Elbow candidates (A, 3) on the frame's circle at the grid's alphas, or None without one."""
    if not (np.all(np.isfinite(shoulder_mm)) and np.all(np.isfinite(hand_mm))):
        return None
    circle = tracking.elbow_circle(shoulder_mm, hand_mm, upper_arm_mm=upper_arm_mm,
                                   forearm_mm=forearm_mm)
    return None if circle is None else tracking.circle_points(circle, alpha_rad)


def _px(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _finite(p: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(p))) and bool(np.all(np.abs(p) < 1e5))


def _dashed_line(image: np.ndarray, a: np.ndarray, b: np.ndarray, colour: tuple[int, int, int],
                 thickness: int, dash_px: float = 7.0) -> None:
    length = float(np.linalg.norm(b - a))
    n = max(int(length // dash_px), 1)
    for k in range(0, n, 2):
        p = a + (b - a) * (k / n)
        q = a + (b - a) * (min(k + 1, n) / n)
        cv2.line(image, _px(p), _px(q), colour, thickness, cv2.LINE_AA)


def draw_skeleton(image: np.ndarray, joints_px: np.ndarray, *, dashed: bool,
                  colour: tuple[int, int, int]) -> None:
    """Draw head-shoulder-elbow-hand (4, 2) px into `image` in place; NaN joints are skipped."""
    thickness = 1 if dashed else 3
    for i in range(3):
        a, b = joints_px[i], joints_px[i + 1]
        if not (_finite(a) and _finite(b)):
            continue
        if dashed:
            _dashed_line(image, a, b, colour, 1)
        else:
            cv2.line(image, _px(a), _px(b), colour, thickness, cv2.LINE_AA)
    for p in joints_px:
        if _finite(p):
            if dashed:
                cv2.circle(image, _px(p), 6, colour, 1, cv2.LINE_AA)
            else:
                cv2.circle(image, _px(p), 5, colour, -1, cv2.LINE_AA)
                cv2.circle(image, _px(p), 5, (0, 0, 0), 1, cv2.LINE_AA)


def draw_circle(image: np.ndarray, circle_px: np.ndarray, reason: np.ndarray) -> None:
    """The elbow circle (A, 2) px as arcs coloured by each alpha's reason code, in place."""
    n = len(circle_px)
    for i in range(n):
        a, b = circle_px[i], circle_px[(i + 1) % n]
        if _finite(a) and _finite(b):
            colour = REASON_BGR.get(int(reason[i]), REASON_BGR[tracking.NOT_TESTED])
            cv2.line(image, _px(a), _px(b), colour, 2, cv2.LINE_AA)


def draw_outline(image: np.ndarray, silhouette: np.ndarray) -> None:
    """Outline the arm silhouette (values 1, and 3 where seen in front of the body) and the
    foreground over head/torso (value 2), in place."""
    for values, colour in (((2,), OUTLINE_BODY_BGR), ((1, 3), OUTLINE_ARM_BGR)):
        mask = np.isin(silhouette, values).astype(np.uint8)
        if not mask.any():
            continue
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(image, contours, -1, colour, 1, cv2.LINE_AA)


def draw_text_box(image: np.ndarray, lines: list[tuple[str, tuple[int, int, int]]], *,
                  origin_px: tuple[int, int], scale: float = 0.45) -> None:
    """Lines of coloured text on a dark box whose top-left is `origin_px`, in place."""
    if not lines:
        return
    sizes = [cv2.getTextSize(text, _FONT, scale, 1)[0] for text, _ in lines]
    line_h = max(h for _, h in sizes) + 6
    w = max(w for w, _ in sizes) + 10
    x0, y0 = origin_px
    x0 = min(max(x0, 0), max(image.shape[1] - w, 0))
    y0 = min(max(y0, 0), max(image.shape[0] - line_h * len(lines) - 4, 0))
    box = image[y0:y0 + line_h * len(lines) + 4, x0:x0 + w]
    box[:] = (box * 0.35).astype(np.uint8)
    for k, (text, colour) in enumerate(lines):
        cv2.putText(image, text, (x0 + 5, y0 + (k + 1) * line_h - 2), _FONT, scale, colour, 1,
                    cv2.LINE_AA)


def legend_lines(*, truth: bool) -> list[tuple[str, tuple[int, int, int]]]:
    lines = [("estimate", ESTIMATE_BGR)]
    if truth:
        lines.append(("ground truth (thin, dashed)", TRUTH_BGR))
    lines.append(("arm silhouette", OUTLINE_ARM_BGR))
    lines.append(("silhouette on head/torso", OUTLINE_BODY_BGR))
    lines += [(f"alpha: {name}", REASON_BGR[code]) for code, name in enumerate(tracking.REASONS)
              if code != tracking.NOT_TESTED]
    return lines


def header_lines(*, frame: int, time_s: float, status: str, similarity: float, note: str,
                 camera: str) -> list[tuple[str, tuple[int, int, int]]]:
    """Frame number, time, status and similarity (white; the status red without a pose)."""
    sim = "n/a" if not np.isfinite(similarity) else f"{similarity:.3f}"
    good = status in tracking.POSE_STATUSES
    lines = [(f"{camera}  frame {frame}  t {time_s:.3f} s", (255, 255, 255)),
             (f"status {status}" + (f" ({note})" if note else ""),
              (255, 255, 255) if good else (80, 80, 255)),
             (f"similarity {sim}", (255, 255, 255))]
    return lines


def draw_view(frame_bgr: np.ndarray, camera: CameraModel, view: ViewData, *,
              header: list[tuple[str, tuple[int, int, int]]], legend: bool) -> np.ndarray:
    """One camera's frame with everything drawn on it: a new (H, W, 3) uint8 image.

    Without a pose (`view.has_pose` False) no arm skeleton is drawn: a banner names the status
    instead, so that a stale or partial estimate is never shown as if it were one.
    """
    image = np.array(frame_bgr, dtype=np.uint8, copy=True)
    if view.silhouette is not None:
        draw_outline(image, view.silhouette)
    if view.circle_mm is not None and view.reason is not None:
        draw_circle(image, camera.project(view.circle_mm), view.reason)
    if view.has_pose:
        draw_skeleton(image, camera.project(view.estimate_mm), dashed=False,
                      colour=ESTIMATE_BGR)
    if view.truth_mm is not None:
        # Thin and on top, so it stays visible where it coincides with the estimate.
        draw_skeleton(image, camera.project(view.truth_mm), dashed=True, colour=TRUTH_BGR)
    draw_text_box(image, header, origin_px=(4, 4))
    if not view.has_pose:
        status = header[1][0] if len(header) > 1 else "no estimate"
        text = "no arm pose: " + status.removeprefix("status ")
        width = cv2.getTextSize(text, _FONT, 0.6, 1)[0][0]
        draw_text_box(image, [(text, (80, 80, 255))],
                      origin_px=((image.shape[1] - width) // 2, 8), scale=0.6)
    if legend:
        draw_legend(image, legend_lines(truth=view.truth_mm is not None))
    return image


def draw_legend(image: np.ndarray, entries: list[tuple[str, tuple[int, int, int]]], *,
                scale: float = 0.4) -> None:
    """Colour swatches with white labels on a mid-grey box in the bottom-left corner, in place.

    Mid-grey, so that dark (navy) and light (white) swatches both show.
    """
    sizes = [cv2.getTextSize(text, _FONT, scale, 1)[0] for text, _ in entries]
    line_h = max(h for _, h in sizes) + 7
    w = max(w for w, _ in sizes) + 40
    h = line_h * len(entries) + 6
    y0 = max(image.shape[0] - h - 4, 0)
    box = image[y0:y0 + h, 4:4 + w]
    box[:] = (box * 0.25 + 85).astype(np.uint8)
    for k, (text, colour) in enumerate(entries):
        y = y0 + (k + 1) * line_h - 1
        cv2.line(image, (10, y - 4), (30, y - 4), colour, 3, cv2.LINE_AA)
        cv2.putText(image, text, (36, y), _FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)


@dataclass(frozen=True)
class FrameData:
    """One frame's results, for every view: header values, skeletons, circle and reasons."""

    frame: int
    time_s: float
    status: str
    similarity: float
    estimate_mm: np.ndarray        # (4, 3) head, shoulder, elbow, hand; NaN where not estimated
    truth_mm: np.ndarray | None    # (4, 3) or None without ground truth
    circle_mm: np.ndarray | None   # (A, 3) elbow candidates, or None without a circle
    reason: np.ndarray | None      # (A,) uint8

    @property
    def has_pose(self) -> bool:
        return self.status in tracking.POSE_STATUSES and bool(np.all(np.isfinite(
            self.estimate_mm[1:])))


def frame_data(trajectory: Trajectory, row: int | None, *, frame: int, fps: float,
               truth: Trajectory | None, truth_row: int | None, alpha_rad: np.ndarray,
               reason: np.ndarray | None, upper_arm_mm: float, forearm_mm: float) -> FrameData:
    """Gather what to draw for one frame from the trajectory (row None: frame not tracked).

    The circle is rebuilt from the row's shoulder and hand exactly as the tracker built it, and
    sampled at the similarity grid's alphas so that `reason` (A,) colours it point by point.
    """
    truth_mm = None
    if truth is not None and truth_row is not None:
        truth_mm = np.stack([truth.joint(j)[truth_row] for j in JOINT_LABELS])
    if row is None:
        return FrameData(frame, frame / fps, "not_tracked", float("nan"),
                         np.full((4, 3), np.nan), truth_mm, None, None)
    estimate = np.stack([trajectory.joint(j)[row] for j in JOINT_LABELS])
    circle = frame_circle(estimate[1], estimate[3], alpha_rad, upper_arm_mm=upper_arm_mm,
                          forearm_mm=forearm_mm)
    time_s = float(trajectory.time_s[row])
    return FrameData(frame, time_s if np.isfinite(time_s) else frame / fps,
                     trajectory.status[row], float(trajectory.similarity[row]), estimate,
                     truth_mm, circle, None if circle is None or reason is None else
                     np.asarray(reason, np.uint8))


def compose(frames_bgr: list[np.ndarray], cameras: list[CameraModel], names: list[str],
            data: FrameData, silhouettes: list[np.ndarray | None]) -> np.ndarray:
    """All views of one frame drawn and put side by side (left to right): (H, W * V, 3) uint8."""
    views = []
    for k, (image, camera, name, sil) in enumerate(zip(frames_bgr, cameras, names, silhouettes,
                                                       strict=True)):
        view = ViewData(data.estimate_mm, data.has_pose, data.truth_mm, data.circle_mm,
                        data.reason, sil)
        header = header_lines(frame=data.frame, time_s=data.time_s, status=data.status,
                              similarity=data.similarity, note="", camera=name)
        views.append(draw_view(image, camera, view, header=header, legend=k == 0))
    return np.hstack(views) if len(views) > 1 else views[0]


# ---------------------------------------------------------------------------- video (edge)

# (fourcc, container suffix, name) in order of preference.
CODECS = (("avc1", ".mp4", "H.264"), ("mp4v", ".mp4", "MPEG-4 Part 2"),
          ("MJPG", ".avi", "Motion JPEG"))


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence fd 2 while probing codecs: FFmpeg logs every encoder it fails to open."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _open_writer(path: Path, fourcc: str, fps: float, size_px: tuple[int, int]
                 ) -> cv2.VideoWriter | None:
    with _quiet_stderr():
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps),
                                 (int(size_px[0]), int(size_px[1])))
    if writer.isOpened():
        return writer
    writer.release()
    return None


class VideoSink:
    """Stream BGR frames into a video: H.264 if this OpenCV offers it, else MPEG-4 Part 2, else
    MJPG in .avi. The file appears under its final name only when the block completes.

    `path`'s suffix is replaced by the chosen codec's container; `.path` and `.codec` tell which.
    """

    def __init__(self, path: Path | str, *, fps: float, size_px: tuple[int, int],
                 codecs: tuple[tuple[str, str, str], ...] = CODECS) -> None:
        self.size_px = (int(size_px[0]), int(size_px[1]))
        self.frames = 0
        self._writer = None
        for fourcc, suffix, name in codecs:
            target = Path(path).with_suffix(suffix)
            atomic = outputs.atomic_path(target)
            tmp = atomic.__enter__()
            writer = _open_writer(tmp, fourcc, fps, self.size_px)
            if writer is not None:
                self.path, self.codec, self.fourcc = target, name, fourcc
                self._writer, self._atomic = writer, atomic
                return
            atomic.__exit__(StageError, StageError("codec unavailable"), None)
        tried = ", ".join(f"{f} ({n}, {s})" for f, s, n in codecs)
        raise StageError(f"{path}: this OpenCV build can write none of {tried}; install an "
                         "opencv-python build with FFmpeg (pip install opencv-python-headless)")

    def write(self, frame_bgr: np.ndarray) -> None:
        h, w = frame_bgr.shape[:2]
        if (w, h) != self.size_px:
            raise ValueError(f"frame is {w}x{h}, the video is {self.size_px[0]}x"
                             f"{self.size_px[1]}")
        self._writer.write(np.ascontiguousarray(frame_bgr, dtype=np.uint8))
        self.frames += 1

    def __enter__(self) -> VideoSink:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._writer.release()
        self._atomic.__exit__(exc_type, exc, tb)
