"""Session folders (see the session contract): paths, paired left/right images, lazy frame reading.

Frames are read one stereo pair at a time, from image folders or from two videos, so memory
stays flat however long a session is. Every layout fault is a `SessionLayoutError` naming the path.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from armcap_cli.errors import SessionLayoutError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
CAMERAS = ("left", "right")


@dataclass(frozen=True)
class Session:
    """Paths of one session folder; nothing is read until asked."""

    root: Path

    @property
    def name(self) -> str:
        return self.root.resolve().name

    @property
    def session_yaml(self) -> Path:
        return self.root / "session.yaml"

    @property
    def calibration_dir(self) -> Path:
        return self.root / "calibration"

    @property
    def frames_dir(self) -> Path:
        return self.root / "frames"

    @property
    def ground_truth_csv(self) -> Path:
        return self.root / "ground_truth.csv"

    @property
    def default_out(self) -> Path:
        return self.root / "armcap"

    def background_path(self, camera: str) -> Path:
        """The background image of one camera (any of the accepted image suffixes)."""
        for suffix in IMAGE_SUFFIXES:
            path = self.root / "background" / f"{camera}{suffix}"
            if path.exists():
                return path
        return self.root / "background" / f"{camera}.png"


def open_session(root: Path | str) -> Session:
    """A `Session` for a folder that exists; raises `SessionLayoutError` otherwise."""
    root = Path(root)
    if not root.exists():
        raise SessionLayoutError(f"{root}: no such session folder")
    if not root.is_dir():
        raise SessionLayoutError(f"{root}: is a file, not a session folder")
    return Session(root)


# ---------------------------------------------------------------------------- images


def read_image(path: Path, *, color: bool = True) -> np.ndarray:
    """Read an 8-bit image: (H, W, 3) uint8 BGR if `color`, else (H, W) uint8 grey."""
    flag = cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise SessionLayoutError(f"{path}: cannot be read ({exc.strerror})") from None
    image = cv2.imdecode(data, flag) if data.size else None
    if image is None:
        raise SessionLayoutError(f"{path}: unreadable or corrupt image "
                                 "(expected 8-bit PNG or JPEG)")
    if image.dtype != np.uint8:
        raise SessionLayoutError(f"{path}: {image.dtype} image; armcap reads 8-bit images only")
    return image


def list_images(folder: Path) -> list[Path]:
    """Image files of a folder, sorted by file name."""
    return sorted((p for p in folder.iterdir() if p.is_file()
                   and p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: p.name)


def _sample(names: Sequence[str], n: int = 3) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" and {len(names) - n} more" if len(names) > n else "")


def _by_stem(folder: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for path in list_images(folder):
        if path.stem in out:
            # 001.png and 001.jpg would otherwise be one frame, silently read from either file.
            raise SessionLayoutError(f"{folder}/: {out[path.stem].name} and {path.name} are the "
                                     "same frame name; keep one of them")
        out[path.stem] = path
    return out


def pair_by_name(left_dir: Path, right_dir: Path, *, what: str) -> list[tuple[str, Path, Path]]:
    """Pair the images of two camera folders by file name (stem, so .png may pair with .jpg).

    Raises `SessionLayoutError` for a missing folder, no images, or names that differ.
    """
    for folder in (left_dir, right_dir):
        if not folder.is_dir():
            raise SessionLayoutError(f"{folder}/: missing; a session needs {what} images of both "
                                     "cameras in left/ and right/")
    left = _by_stem(left_dir)
    right = _by_stem(right_dir)
    if not left:
        raise SessionLayoutError(f"{left_dir}/: no PNG or JPEG images")
    if not right:
        raise SessionLayoutError(f"{right_dir}/: no PNG or JPEG images")
    only_left = sorted(set(left) - set(right))
    only_right = sorted(set(right) - set(left))
    if only_left or only_right:
        parts = []
        if only_left:
            parts.append(f"only in {left_dir.name}/: {_sample(only_left)}")
        if only_right:
            parts.append(f"only in {right_dir.name}/: {_sample(only_right)}")
        raise SessionLayoutError(
            f"{left_dir.parent}/: {len(left)} {what} images in left/ and {len(right)} in right/ "
            f"do not pair up ({'; '.join(parts)}); both cameras need the same file names")
    return [(stem, left[stem], right[stem]) for stem in sorted(left)]


# ---------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class FramePair:
    """One moment seen by both cameras."""

    index: int
    name: str
    left_bgr: np.ndarray   # (H, W, 3) uint8
    right_bgr: np.ndarray  # (H, W, 3) uint8

    def grey(self) -> dict[str, np.ndarray]:
        """{"left", "right": (H, W) float32} grey levels, for correlating the two views."""
        return {c: cv2.cvtColor(im, cv2.COLOR_BGR2GRAY).astype(np.float32)
                for c, im in (("left", self.left_bgr), ("right", self.right_bgr))}


@dataclass(frozen=True)
class FrameSource:
    """The recording of a session: paired image files or two videos, read lazily."""

    kind: str                               # "images" or "video"
    names: tuple[str, ...]                  # frame names (file stems, or zero-padded indices)
    left_paths: tuple[Path, ...]            # per frame for images; one video for video
    right_paths: tuple[Path, ...]
    image_size_px: tuple[int, int]          # (width, height)

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[FramePair]:
        return self.iter_pairs()

    def iter_pairs(self, start: int = 0, stop: int | None = None) -> Iterator[FramePair]:
        """Yield frame pairs in order, one at a time; each is checked for size."""
        stop = len(self) if stop is None else min(stop, len(self))
        if self.kind == "images":
            for k in range(start, stop):
                yield self._check(FramePair(k, self.names[k], read_image(self.left_paths[k]),
                                            read_image(self.right_paths[k])))
            return
        caps = [cv2.VideoCapture(str(p)) for p in (self.left_paths[0], self.right_paths[0])]
        try:
            # Decode forward to `start` rather than seek: with inter-frame codecs (mp4v, H.264)
            # CAP_PROP_POS_FRAMES can land on a nearby key frame instead.
            for cap, path in zip(caps, (self.left_paths[0], self.right_paths[0]), strict=True):
                for k in range(start):
                    if not cap.grab():
                        raise SessionLayoutError(f"{path}: frame {k} cannot be decoded "
                                                 f"(the video reports {len(self)} frames)")
            for k in range(start, stop):
                images = []
                for cap, path in zip(caps, (self.left_paths[0], self.right_paths[0]),
                                     strict=True):
                    ok, image = cap.read()
                    if not ok or image is None:
                        raise SessionLayoutError(f"{path}: frame {k} cannot be decoded "
                                                 f"(the video reports {len(self)} frames)")
                    images.append(image)
                yield self._check(FramePair(k, self.names[k], images[0], images[1]))
        finally:
            for cap in caps:
                cap.release()

    def forward_reader(self) -> Callable[[int], FramePair]:
        """`read` for indices that mostly increase (the track stage's frames, or every fourth of
        them): a video is decoded in one pass, each frame once, where `read` decodes from the
        start for every frame (quadratic in the session's length). An index behind the last one
        read starts a new pass; image files are read as `read` reads them."""
        if self.kind == "images":
            return self.read
        state: dict[str, Any] = {"pairs": None, "next": 0}

        def read(index: int) -> FramePair:
            if not 0 <= index < len(self):
                return self.read(index)   # its error names the frame
            if state["pairs"] is None or index < state["next"]:
                state["pairs"], state["next"] = self.iter_pairs(index), index
            while state["next"] < index:
                next(state["pairs"])
                state["next"] += 1
            state["next"] += 1
            return next(state["pairs"])

        return read

    def read(self, index: int) -> FramePair:
        """One frame pair by index."""
        if not 0 <= index < len(self):
            raise SessionLayoutError(f"frame {index} does not exist; the session has "
                                     f"{len(self)} frames (0..{len(self) - 1})")
        return next(self.iter_pairs(index, index + 1))

    def _check(self, pair: FramePair) -> FramePair:
        w, h = self.image_size_px
        for cam, image, paths in (("left", pair.left_bgr, self.left_paths),
                                  ("right", pair.right_bgr, self.right_paths)):
            if image.shape[:2] != (h, w):
                path = paths[pair.index] if self.kind == "images" else paths[0]
                raise SessionLayoutError(
                    f"{path}: {cam} image of frame {pair.index} is {image.shape[1]}x"
                    f"{image.shape[0]} px but the session's frames are {w}x{h}; both cameras "
                    "need images of one size")
        return pair


def _video_paths(frames_dir: Path) -> tuple[Path, Path] | None:
    found = {}
    for cam in CAMERAS:
        for suffix in VIDEO_SUFFIXES:
            path = frames_dir / f"{cam}{suffix}"
            if path.is_file():
                found[cam] = path
                break
    if not found:
        return None
    for cam in CAMERAS:
        if cam not in found:
            other = found[next(iter(found))]
            raise SessionLayoutError(f"{frames_dir}/: {other.name} has no partner video "
                                     f"{cam}.mp4 (both cameras are needed)")
    return found["left"], found["right"]


def _video_info(path: Path) -> tuple[int, tuple[int, int]]:
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise SessionLayoutError(f"{path}: cannot be opened as a video")
        count = int(round(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        ok, image = cap.read()
        if not ok or image is None:
            raise SessionLayoutError(f"{path}: no frame can be decoded")
        if count <= 0:
            # Some containers and streams do not report a count: count by reading through.
            count = 1
            while cap.grab():
                count += 1
        return count, (image.shape[1], image.shape[0])
    finally:
        cap.release()


def frame_source(session: Session) -> FrameSource:
    """The session's recording, checked for layout; frames themselves are read later."""
    frames_dir = session.frames_dir
    if not frames_dir.is_dir():
        raise SessionLayoutError(f"{frames_dir}/: missing; a session needs frames/left/ and "
                                 "frames/right/ (or frames/left.mp4 and frames/right.mp4)")
    videos = _video_paths(frames_dir)
    if videos is not None and not (frames_dir / "left").is_dir():
        (n_left, size_left), (n_right, size_right) = (_video_info(p) for p in videos)
        if n_left != n_right:
            raise SessionLayoutError(f"{frames_dir}/: {videos[0].name} has {n_left} frames but "
                                     f"{videos[1].name} has {n_right}; frame k of one must be "
                                     "frame k of the other")
        if size_left != size_right:
            raise SessionLayoutError(
                f"{frames_dir}/: {videos[0].name} is {size_left[0]}x{size_left[1]} px but "
                f"{videos[1].name} is {size_right[0]}x{size_right[1]}; both cameras need one size")
        names = tuple(f"{k:06d}" for k in range(n_left))
        return FrameSource("video", names, (videos[0],), (videos[1],), size_left)
    pairs = pair_by_name(frames_dir / "left", frames_dir / "right", what="frame")
    first_left = read_image(pairs[0][1])
    first_right = read_image(pairs[0][2])
    if first_left.shape != first_right.shape:
        raise SessionLayoutError(
            f"{pairs[0][2]}: {first_right.shape[1]}x{first_right.shape[0]} px but "
            f"{pairs[0][1]} is {first_left.shape[1]}x{first_left.shape[0]}; both cameras need "
            "images of one size")
    size = (first_left.shape[1], first_left.shape[0])
    return FrameSource("images", tuple(n for n, _, _ in pairs), tuple(p for _, p, _ in pairs),
                       tuple(p for _, _, p in pairs), size)


def read_background(session: Session, image_size_px: tuple[int, int]) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """Both background images, checked against the frame size."""
    out = []
    for cam in CAMERAS:
        path = session.background_path(cam)
        if not path.exists():
            raise SessionLayoutError(f"{path}: missing; background subtraction needs an image "
                                     f"of the empty scene from the {cam} camera")
        image = read_image(path)
        w, h = image_size_px
        if image.shape[:2] != (h, w):
            raise SessionLayoutError(f"{path}: {image.shape[1]}x{image.shape[0]} px but the "
                                     f"frames are {w}x{h}; the background must be shot with the "
                                     "same camera settings")
        out.append(image)
    return out[0], out[1]
