"""outputs.py: nothing half-written is ever left, whether the writer succeeds or fails."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcap_cli import outputs
from armcap_cli.errors import StageError


class Boom(RuntimeError):
    pass


def _names(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_atomic_path_renames_into_place_and_leaves_no_temp(tmp_path):
    target = tmp_path / "sub" / "result.csv"
    with outputs.atomic_path(target) as tmp:
        assert tmp != target and tmp.parent == target.parent
        assert tmp.suffix == ".csv"  # writers that pick a format by suffix still work
        tmp.write_text("a,b\n")
        assert not target.exists()   # not visible until the writer is done
    assert target.read_text() == "a,b\n"
    assert _names(target.parent) == ["result.csv"]


def test_atomic_path_cleans_up_on_exception(tmp_path):
    target = tmp_path / "result.csv"
    with pytest.raises(Boom), outputs.atomic_path(target) as tmp:
        tmp.write_text("half a fi")
        raise Boom
    assert _names(tmp_path) == []


def test_failed_writer_leaves_existing_file_untouched(tmp_path):
    target = tmp_path / "trajectory.csv"
    target.write_text("previous run\n")
    with pytest.raises(Boom), outputs.atomic_path(target) as tmp:
        tmp.write_text("new but broken")
        raise Boom
    assert target.read_text() == "previous run\n"
    assert _names(tmp_path) == ["trajectory.csv"]


def test_writer_that_never_creates_the_temp_is_fine_on_error(tmp_path):
    with pytest.raises(Boom), outputs.atomic_path(tmp_path / "x.txt"):
        raise Boom
    assert _names(tmp_path) == []


def test_write_text_and_bytes_replace(tmp_path):
    path = tmp_path / "a.txt"
    outputs.write_text(path, "one")
    outputs.write_text(path, "two ü")
    assert path.read_text(encoding="utf-8") == "two ü"
    outputs.write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert _names(tmp_path) == ["a.txt", "b.bin"]


def test_write_image_round_trips(tmp_path):

    image = np.arange(24 * 32 * 3, dtype=np.uint8).reshape(24, 32, 3)
    path = outputs.write_image(tmp_path / "img.png", image)
    assert np.array_equal(cv2.imread(str(path)), image)
    assert _names(tmp_path) == ["img.png"]


def test_write_image_unknown_format_is_a_stage_error(tmp_path, monkeypatch):

    monkeypatch.setattr(cv2, "imencode", lambda *a, **k: (False, None))
    with pytest.raises(StageError, match="could not encode"):
        outputs.write_image(tmp_path / "img.png", np.zeros((2, 2, 3), np.uint8))
    assert _names(tmp_path) == []


def test_remove_stale_temps(tmp_path):
    (tmp_path / "keep.csv").write_text("x")
    (tmp_path / ".keep.tmp-12345.csv").write_text("left by a killed process")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / ".v.tmp-1.mp4").write_text("")
    outputs.remove_stale_temps(tmp_path)
    assert _names(tmp_path) == ["d", "keep.csv"]
    assert _names(tmp_path / "d") == []
    outputs.remove_stale_temps(tmp_path / "absent")  # a missing folder is nothing to clean
