"""The silhouette store: exact round trips, random access, atomic writing, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from armcap_cli.errors import StageError
from armcap_cli.silhouettes import SilhouetteReader, SilhouetteWriter

SIZE = (64, 48)


def _mask(rng: np.random.Generator, k: int) -> np.ndarray:
    m = np.zeros(SIZE[::-1], np.uint8)
    x0, y0 = 3 + k % 20, 5 + k % 11
    m[y0:y0 + 20, x0:x0 + 30] = rng.integers(0, 3, (20, 30))
    return m


def test_round_trip_any_order(tmp_path, rng) -> None:
    path = tmp_path / "segment" / "silhouettes.bin"
    masks = {}
    with SilhouetteWriter(path, SIZE) as w:
        for k in range(25):
            for cam in ("left", "right"):
                masks[k, cam] = _mask(rng, k + (cam == "right"))
                w.add(k, cam, masks[k, cam])
    r = SilhouetteReader(path)
    assert len(r) == 25 and r.image_size_px == SIZE and r.frames == list(range(25))
    for k in (24, 0, 13):
        for cam in ("right", "left"):
            got = r.mask(k, cam)
            assert got.dtype == np.uint8 and got.shape == (48, 64)
            assert np.array_equal(got, masks[k, cam])


def test_empty_masks_and_compactness(tmp_path) -> None:
    path = tmp_path / "s.bin"
    big = np.zeros((480, 640), np.uint8)
    big[100:300, 200:260] = 1
    big[150:250, 220:240] = 2
    with SilhouetteWriter(path, (640, 480)) as w:
        w.add(0, "left", np.zeros((480, 640), np.uint8))
        w.add(0, "right", big)
    r = SilhouetteReader(path)
    assert not r.mask(0, "left").any()
    assert np.array_equal(r.mask(0, "right"), big)
    assert path.stat().st_size < 2000  # vs 614 400 bytes raw


def test_failed_writer_leaves_no_file(tmp_path) -> None:
    path = tmp_path / "s.bin"
    with pytest.raises(RuntimeError), SilhouetteWriter(path, SIZE) as w:
        w.add(0, "left", np.zeros((48, 64), np.uint8))
        raise RuntimeError("boom")
    assert not path.exists() and not list(tmp_path.iterdir())


def test_errors(tmp_path) -> None:
    with pytest.raises(StageError, match="not found; run `armcap segment SESSION` first"):
        SilhouetteReader(tmp_path / "none.bin")
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"hello world, not a silhouette file at all" * 3)
    with pytest.raises(StageError, match="not an armcap silhouettes file"):
        SilhouetteReader(junk)
    path = tmp_path / "s.bin"
    with SilhouetteWriter(path, SIZE) as w:
        w.add(3, "left", np.zeros((48, 64), np.uint8))
        with pytest.raises(ValueError, match="expected 64x48"):
            w.add(3, "right", np.zeros((64, 48), np.uint8))
    truncated = tmp_path / "t.bin"
    truncated.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(StageError, match="truncated"):
        SilhouetteReader(truncated)
    r = SilhouetteReader(path)
    with pytest.raises(StageError, match="no silhouette for frame 4 \\(right\\)"):
        r.mask(4, "right")
    with pytest.raises(ValueError):
        r.mask(3, "middle")
