"""Arm silhouettes of every frame and camera in one compact file (`<out>/segment/silhouettes.bin`).

Format: cropped, zlib-deflated uint8 masks with a trailing index. Each mask is cropped to the box
of its nonzero pixels, which lies inside the ROI. Why: the values (0 outside the ROI or
background, 1 arm, 2 foreground on the projected head/torso, 3 arm seen in front of it) live
in a small ROI, so cropping drops most of each image; deflate turns the long runs of a
4-level mask into a few hundred bytes (run-length in effect, at C speed, from the standard
library); one file with an index keeps a long session from becoming tens of thousands of files
and still reads any frame at random in one seek. The writer streams: each record goes to disk
as it comes, so memory is flat over any session length.

Layout (little endian): magic b"ARMSIL1\\n"; records; index; footer.
  record: zlib(crop bytes, row-major (h, w) uint8)
  index:  per record int64 frame, int64 camera (0 left, 1 right), int64 x0, y0, w, h,
          int64 offset, int64 length
  footer: int64 image width, int64 image height, int64 record count, int64 index offset,
          magic b"ARMSIDX\\n"
"""

from __future__ import annotations

import os
import zlib
from pathlib import Path

import numpy as np

from armcap_cli import outputs
from armcap_cli.errors import StageError

MAGIC = b"ARMSIL1\n"
INDEX_MAGIC = b"ARMSIDX\n"
CAMERAS = ("left", "right")
_FOOTER = 4 * 8 + len(INDEX_MAGIC)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return 0, 0, 0, 0
    cols = np.flatnonzero(mask.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1] + 1 - cols[0]), int(rows[-1] + 1 - rows[0])


class SilhouetteWriter:
    """Stream silhouettes into a file; the file appears (atomically) only on `close()`.

    Use as a context manager: an exception inside discards the partial file.
    """

    def __init__(self, path: Path | str, image_size_px: tuple[int, int]) -> None:
        self.path = Path(path)
        self.image_size_px = (int(image_size_px[0]), int(image_size_px[1]))
        self._atomic = outputs.atomic_path(self.path)
        tmp = self._atomic.__enter__()
        self._file = open(tmp, "wb")  # noqa: SIM115 - closed in close()/__exit__
        self._file.write(MAGIC)
        self._index: list[tuple[int, ...]] = []
        self._closed = False

    def add(self, frame: int, camera: str, mask: np.ndarray) -> None:
        """Append the (H, W) uint8 silhouette of one frame and camera (values 0..3)."""
        w, h = self.image_size_px
        if mask.shape != (h, w):
            raise ValueError(f"silhouette is {mask.shape[1]}x{mask.shape[0]}, expected {w}x{h}")
        x0, y0, cw, ch = _bbox(mask)
        crop = np.ascontiguousarray(mask[y0:y0 + ch, x0:x0 + cw], dtype=np.uint8)
        data = zlib.compress(crop.tobytes(), 6)
        offset = self._file.tell()
        self._file.write(data)
        self._index.append((int(frame), CAMERAS.index(camera), x0, y0, cw, ch, offset,
                            len(data)))

    def close(self) -> Path:
        """Write the index and footer and move the file into place."""
        if self._closed:
            return self.path
        index_offset = self._file.tell()
        if self._index:
            self._file.write(np.array(self._index, dtype="<i8").tobytes())
        w, h = self.image_size_px
        self._file.write(np.array([w, h, len(self._index), index_offset], dtype="<i8").tobytes())
        self._file.write(INDEX_MAGIC)
        self._file.close()
        self._closed = True
        self._atomic.__exit__(None, None, None)
        return self.path

    def abort(self) -> None:
        """Discard the partial file."""
        if not self._closed:
            self._file.close()
            self._closed = True
            self._atomic.__exit__(StageError, StageError("aborted"), None)

    def __enter__(self) -> SilhouetteWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class SilhouetteReader:
    """Random access to a silhouettes file: `.mask(frame, camera) -> (H, W) uint8`."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        try:
            size = os.path.getsize(self.path)
        except FileNotFoundError:
            raise StageError(f"{self.path}: not found; run `armcap segment SESSION` "
                             "first") from None
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
            if head != MAGIC or size < len(MAGIC) + _FOOTER:
                raise StageError(f"{self.path}: not an armcap silhouettes file; re-run "
                                 "`armcap segment`")
            f.seek(size - _FOOTER)
            footer = f.read(_FOOTER)
            if footer[-len(INDEX_MAGIC):] != INDEX_MAGIC:
                raise StageError(f"{self.path}: truncated (no index); re-run `armcap segment`")
            w, h, n, index_offset = np.frombuffer(footer[:32], dtype="<i8").tolist()
            f.seek(index_offset)
            index = np.frombuffer(f.read(n * 64), dtype="<i8").reshape(n, 8)
        self.image_size_px = (int(w), int(h))
        self._index = {(int(r[0]), int(r[1])): r for r in index}
        self._frames = sorted({int(r[0]) for r in index})

    def __len__(self) -> int:
        """Number of frames held."""
        return len(self._frames)

    @property
    def frames(self) -> list[int]:
        return list(self._frames)

    def mask(self, frame: int, camera: str) -> np.ndarray:
        """(H, W) uint8: 0 outside the ROI or background, 1 arm, 2 foreground on the
        projected head/torso (arm or body)."""
        if camera not in CAMERAS:
            raise ValueError(f"camera must be 'left' or 'right', not {camera!r}")
        rec = self._index.get((int(frame), CAMERAS.index(camera)))
        if rec is None:
            raise StageError(f"{self.path}: no silhouette for frame {frame} ({camera}); the "
                             f"file holds {len(self)} frames; re-run `armcap segment`")
        _, _, x0, y0, cw, ch, offset, length = (int(v) for v in rec)
        w, h = self.image_size_px
        out = np.zeros((h, w), np.uint8)
        if cw and ch:
            with open(self.path, "rb") as f:
                f.seek(offset)
                data = zlib.decompress(f.read(length))
            out[y0:y0 + ch, x0:x0 + cw] = np.frombuffer(data, np.uint8).reshape(ch, cw)
        return out
