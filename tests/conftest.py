"""Shared fixtures: tiny session folders in tmp_path, an asymmetric stereo rig, settings.

The image helpers (frame_bgr, write_image, write_video) are plain functions: test modules use
`from conftest import ...` (tests/ is not a package, so pytest puts it on sys.path).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from armcap_cli import config as config_mod
from armcap_cli import geometry
from armcap_cli.rig import StereoRig

SIZE_PX = (32, 24)  # (width, height): tiny, and not square so a transpose shows


def frame_bgr(k: int, camera: str, size_px: tuple[int, int] = SIZE_PX) -> np.ndarray:
    """A distinct, JPEG-friendly image for frame k of one camera (flat colours, one per channel)."""
    w, h = size_px
    base = 20 + 7 * k if camera == "left" else 200 - 7 * k
    image = np.empty((h, w, 3), dtype=np.uint8)
    image[..., 0] = base % 256
    image[..., 1] = (3 * k + 40) % 256
    image[..., 2] = 128 if camera == "left" else 60
    return image


def write_image(path: Path, image: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise RuntimeError(f"cv2 could not write {path}")
    return path


def video_writer(path: Path, size_px: tuple[int, int], fps: float = 30.0) -> cv2.VideoWriter:
    """An OpenCV writer for `path`: MJPG or mp4v, whichever this OpenCV writes in its container."""
    for fourcc in ("mp4v", "MJPG") if path.suffix == ".mp4" else ("MJPG", "mp4v"):
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size_px)
        if writer.isOpened():
            return writer
        writer.release()
    pytest.skip("this OpenCV build writes no MJPG or mp4v video")


def write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    writer = video_writer(path, (w, h), fps)
    try:
        for frame in frames:
            writer.write(frame)
    finally:
        writer.release()
    return path


SessionFactory = Callable[..., Path]


@pytest.fixture
def make_session(tmp_path: Path) -> SessionFactory:
    """Write a tiny session folder per the session contract and return its path.

    Options: n_frames, size_px, fmt ("png" | "jpg" | "mixed": left png, right jpg),
    video (frames/left.mp4 + right.mp4 instead of image folders), n_calibration (0 = no
    calibration/), background, session_yaml (a mapping, a text, or None for no file),
    ground_truth, name.
    """
    counter = iter(range(10**6))

    def make(*, n_frames: int = 3, size_px: tuple[int, int] = SIZE_PX, fmt: str = "png",
             video: bool = False, n_calibration: int = 2, background: bool = True,
             session_yaml: dict | str | None = None, ground_truth: bool = False,
             name: str | None = None) -> Path:
        root = tmp_path / (name or f"session{next(counter)}")
        root.mkdir(parents=True)
        for cam in ("left", "right"):
            suffix = {"png": "png", "jpg": "jpg", "mixed": "png" if cam == "left" else "jpg"}[fmt]
            frames = [frame_bgr(k, cam, size_px) for k in range(n_frames)]
            if video:
                write_video(root / "frames" / f"{cam}.mp4", frames)
            else:
                (root / "frames" / cam).mkdir(parents=True)
                for k, image in enumerate(frames):
                    write_image(root / "frames" / cam / f"{k:04d}.{suffix}", image)
            for k in range(n_calibration):
                grey = np.full(size_px[::-1], 30 * k + (0 if cam == "left" else 10), np.uint8)
                write_image(root / "calibration" / cam / f"{k:03d}.png", grey)
            if background:
                write_image(root / "background" / f"{cam}.png", frame_bgr(99, cam, size_px))
        if isinstance(session_yaml, dict):
            (root / "session.yaml").write_text(yaml.safe_dump(session_yaml), encoding="utf-8")
        elif isinstance(session_yaml, str):
            (root / "session.yaml").write_text(session_yaml, encoding="utf-8")
        if ground_truth:
            (root / "ground_truth.csv").write_text("frame,head_x\n0,1.0\n", encoding="utf-8")
        return root

    return make


@pytest.fixture
def rig() -> StereoRig:
    """An asymmetric, distorted stereo pair: a left/right swap or a transpose fails loudly."""
    K_left = np.array([[812.0, 0.0, 341.5], [0.0, 796.0, 227.25], [0.0, 0.0, 1.0]])
    K_right = np.array([[655.0, 0.0, 300.75], [0.0, 671.5, 262.0], [0.0, 0.0, 1.0]])
    dist_left = np.array([-0.21, 0.09, 0.0012, -0.0007, -0.015])
    dist_right = np.array([0.08, -0.04, -0.0009, 0.0015, 0.006])
    R = geometry.rodrigues_to_matrix(np.array([0.02, -0.11, 0.035]))  # slight toe-in and roll
    t = np.array([-287.0, 14.5, 21.0])                                  # mostly along -x, not only
    return StereoRig(K_left, dist_left, K_right, dist_right, R, t, (640, 480))


@pytest.fixture(scope="session")
def settings() -> config_mod.Settings:
    """The default settings (configs/default.yaml, no session, no overrides)."""
    return config_mod.load_config().settings


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="Rewrite tests/golden/ from this run (review the diff).")


@pytest.fixture(scope="session")
def regen_golden(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--regen-golden"))


@pytest.fixture(scope="session")
def tracked_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of sample_sessions/s1 after one full `armcap track` (shared by slow-ish tests)."""
    import shutil

    from armcap_cli import pipeline

    src = Path(__file__).resolve().parent.parent / "sample_sessions" / "s1"
    dst = tmp_path_factory.mktemp("tracked") / "s1"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("armcap"))
    pipeline.track_session(dst, quiet=True)
    return dst
