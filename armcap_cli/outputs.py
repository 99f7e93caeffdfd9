"""Writing artefacts so that nothing half-written is ever left: a temporary name, then a rename.

Every stage writes through these helpers; a crash or an error leaves the previous artefact (or
none), never a truncated one.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from armcap_cli.errors import StageError


def _temp_name(path: Path) -> Path:
    # Keep the suffix last so that writers that choose a format by extension (cv2) still work.
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it into place, else delete it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: Path | str, text: str) -> Path:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: Path | str, data: bytes) -> Path:
    """Write a binary file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_image(path: Path | str, image: np.ndarray, params: list[int] | None = None) -> Path:
    """Write a PNG or JPEG (by suffix) atomically; `params` as for cv2.imwrite."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix, image, params or [])
    if not ok:
        raise StageError(f"{path}: OpenCV could not encode this image")
    return write_bytes(path, buf.tobytes())


def remove_stale_temps(folder: Path) -> None:
    """Delete temporaries left by a process that was killed (not by an error: those clean up)."""
    if folder.is_dir():
        for tmp in folder.rglob(".*.tmp-*"):
            with contextlib.suppress(OSError):
                tmp.unlink()
