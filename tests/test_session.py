"""session.py: pairing by name, layout errors with their messages, video form, lazy reading."""

from __future__ import annotations

import gc
import shutil
import tracemalloc

import numpy as np
import pytest
from conftest import SIZE_PX, frame_bgr, write_image, write_video

from armcap_cli import session as session_mod
from armcap_cli.errors import SessionLayoutError
from armcap_cli.session import frame_source, open_session, pair_by_name, read_background


def _layout_error(func, *args, **kwargs) -> str:
    with pytest.raises(SessionLayoutError) as info:
        func(*args, **kwargs)
    return str(info.value)


def _source(root):
    return frame_source(open_session(root))


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return a.shape == b.shape and float(np.abs(a.astype(int) - b.astype(int)).max()) <= tol


# ---------------------------------------------------------------------------- pairing and reading


@pytest.mark.parametrize(("fmt", "tol"), [("png", 0), ("jpg", 4), ("mixed", 4)])
def test_frames_pair_by_name_and_read_back(make_session, fmt, tol):
    root = make_session(n_frames=4, fmt=fmt)
    source = _source(root)
    assert source.kind == "images"
    assert len(source) == 4
    assert source.names == ("0000", "0001", "0002", "0003")
    assert source.image_size_px == SIZE_PX
    pairs = list(source)
    assert [p.index for p in pairs] == [0, 1, 2, 3]
    for k, pair in enumerate(pairs):
        assert pair.name == f"{k:04d}"
        assert pair.left_bgr.dtype == np.uint8 and pair.left_bgr.shape == (24, 32, 3)
        assert _close(pair.left_bgr, frame_bgr(k, "left"), tol)
        assert _close(pair.right_bgr, frame_bgr(k, "right"), tol)  # left/right not swapped


def test_frames_sorted_by_name_not_by_writing_order(tmp_path):
    for cam in ("left", "right"):
        for name in ("b", "c", "a"):
            write_image(tmp_path / cam / f"{name}.png", frame_bgr(0, cam))
        (tmp_path / cam / "notes.txt").write_text("not an image")
    pairs = pair_by_name(tmp_path / "left", tmp_path / "right", what="frame")
    assert [name for name, _, _ in pairs] == ["a", "b", "c"]
    assert [p.name for _, p, _ in pairs] == ["a.png", "b.png", "c.png"]
    assert all(p.parent.name == "left" and q.parent.name == "right" for _, p, q in pairs)


def test_read_one_frame_by_index(make_session):
    source = _source(make_session(n_frames=5))
    pair = source.read(3)
    assert pair.index == 3 and pair.name == "0003"
    assert _close(pair.left_bgr, frame_bgr(3, "left"), 0)
    assert _layout_error(source.read, 5) == ("frame 5 does not exist; the session has 5 frames "
                                             "(0..4)")


def test_iter_pairs_range(make_session):
    source = _source(make_session(n_frames=5))
    assert [p.index for p in source.iter_pairs(2, 4)] == [2, 3]
    assert [p.index for p in source.iter_pairs(3, 99)] == [3, 4]


def test_grayscale_frames_are_read_as_bgr(make_session):
    root = make_session(n_frames=1)
    for cam in ("left", "right"):
        write_image(root / "frames" / cam / "0000.png", np.full((24, 32), 77, np.uint8))
    pair = _source(root).read(0)
    assert pair.left_bgr.shape == (24, 32, 3)
    assert np.all(pair.left_bgr == 77)


# ---------------------------------------------------------------------------- layout errors


def test_missing_session_folder(tmp_path):
    root = tmp_path / "nowhere"
    assert _layout_error(open_session, root) == f"{root}: no such session folder"


def test_session_path_is_a_file(tmp_path):
    path = tmp_path / "file.txt"
    path.write_text("x")
    assert _layout_error(open_session, path) == f"{path}: is a file, not a session folder"


def test_missing_frames_folder(make_session):
    root = make_session()
    shutil.rmtree(root / "frames")
    assert _layout_error(_source, root) == (
        f"{root / 'frames'}/: missing; a session needs frames/left/ and frames/right/ "
        "(or frames/left.mp4 and frames/right.mp4)")


def test_missing_one_camera_folder(make_session):
    root = make_session()
    shutil.rmtree(root / "frames" / "right")
    assert _layout_error(_source, root) == (
        f"{root / 'frames' / 'right'}/: missing; a session needs frame images of both cameras "
        "in left/ and right/")


def test_empty_left_frames(make_session):
    root = make_session()
    for path in (root / "frames" / "left").iterdir():
        path.unlink()
    assert _layout_error(_source, root) == f"{root / 'frames' / 'left'}/: no PNG or JPEG images"


def test_names_differ_between_cameras_lists_the_first_few(make_session):
    root = make_session(n_frames=3)
    for k in range(3, 9):
        write_image(root / "frames" / "left" / f"{k:04d}.png", frame_bgr(k, "left"))
    write_image(root / "frames" / "right" / "zz.png", frame_bgr(0, "right"))
    assert _layout_error(_source, root) == (
        f"{root / 'frames'}/: 9 frame images in left/ and 4 in right/ do not pair up "
        "(only in left/: 0003, 0004, 0005 and 3 more; only in right/: zz); "
        "both cameras need the same file names")


def test_same_name_twice_in_one_folder(make_session):
    root = make_session(n_frames=2)
    write_image(root / "frames" / "left" / "0001.jpg", frame_bgr(1, "left"))
    assert _layout_error(_source, root) == (
        f"{root / 'frames' / 'left'}/: 0001.jpg and 0001.png are the same frame name; "
        "keep one of them")


def test_image_sizes_differ_between_cameras(make_session):
    root = make_session(n_frames=2)
    write_image(root / "frames" / "right" / "0000.png", frame_bgr(0, "right", (40, 24)))
    left0, right0 = root / "frames" / "left" / "0000.png", root / "frames" / "right" / "0000.png"
    assert _layout_error(_source, root) == (
        f"{right0}: 40x24 px but {left0} is 32x24; both cameras need images of one size")


def test_later_frame_of_another_size_fails_when_read(make_session):
    root = make_session(n_frames=3)
    path = root / "frames" / "left" / "0002.png"
    write_image(path, frame_bgr(2, "left", (32, 20)))
    source = _source(root)
    it = iter(source)
    assert next(it).index == 0 and next(it).index == 1
    with pytest.raises(SessionLayoutError) as info:
        next(it)
    assert str(info.value) == (f"{path}: left image of frame 2 is 32x20 px but the session's "
                               "frames are 32x24; both cameras need images of one size")


@pytest.mark.parametrize("content", [b"", b"\x89PNG\r\n\x1a\n garbage that is not a png"])
def test_corrupt_image_fails_when_that_frame_is_read(make_session, content):
    root = make_session(n_frames=4)
    bad = root / "frames" / "right" / "0002.png"
    bad.write_bytes(content)
    source = _source(root)           # the layout check reads frame 0 only
    assert len(source) == 4
    assert source.read(1).index == 1
    seen = []
    with pytest.raises(SessionLayoutError) as info:
        for pair in source:
            seen.append(pair.index)
    assert seen == [0, 1]
    assert str(info.value) == f"{bad}: unreadable or corrupt image (expected 8-bit PNG or JPEG)"
    assert _layout_error(source.read, 2) == str(info.value)


def test_corrupt_first_frame_fails_at_layout_check(make_session):
    root = make_session(n_frames=2)
    bad = root / "frames" / "left" / "0000.png"
    bad.write_bytes(b"nope")
    assert _layout_error(_source, root) == (
        f"{bad}: unreadable or corrupt image (expected 8-bit PNG or JPEG)")


def test_calibration_pairs_by_name(make_session):
    root = make_session(n_calibration=3)
    cal = root / "calibration"
    assert [n for n, _, _ in pair_by_name(cal / "left", cal / "right", what="calibration")] == \
        ["000", "001", "002"]
    (cal / "right" / "002.png").unlink()
    assert _layout_error(pair_by_name, cal / "left", cal / "right", what="calibration") == (
        f"{cal}/: 3 calibration images in left/ and 2 in right/ do not pair up "
        "(only in left/: 002); both cameras need the same file names")


# ---------------------------------------------------------------------------- video form


def test_video_form_reads_the_same_frames(make_session):
    root = make_session(n_frames=6, video=True)
    source = _source(root)
    assert source.kind == "video"
    assert len(source) == 6
    assert source.names == tuple(f"{k:06d}" for k in range(6))
    assert source.image_size_px == SIZE_PX
    pairs = list(source)
    assert [p.index for p in pairs] == list(range(6))
    for k, pair in enumerate(pairs):
        # Lossy codecs: each frame must be much nearer its own image than its neighbours'.
        assert _close(pair.left_bgr, frame_bgr(k, "left"), 12)
        assert _close(pair.right_bgr, frame_bgr(k, "right"), 12)
    assert _close(source.read(4).left_bgr, frame_bgr(4, "left"), 12)


def test_forward_reader_decodes_a_video_once_for_increasing_frames(make_session, monkeypatch):
    # The track stage reads its frames in order (every fourth first, for a skin offset
    # estimate): one pass through the video, not one from its start per frame as `read` makes.
    from armcap_cli.session import FrameSource
    root = make_session(n_frames=6, video=True)
    source = _source(root)
    passes = []
    plain = FrameSource.iter_pairs

    def counted(self, start=0, stop=None):
        passes.append(start)
        return plain(self, start, stop)

    monkeypatch.setattr(FrameSource, "iter_pairs", counted)
    read = source.forward_reader()
    for k in (0, 2, 3, 5):
        pair = read(k)
        assert pair.index == k and _close(pair.left_bgr, frame_bgr(k, "left"), 12)
    assert passes == [0]
    assert read(1).index == 1 and passes == [0, 1]   # going back starts a new pass
    with pytest.raises(SessionLayoutError, match="frame 6 does not exist"):
        read(6)


def test_video_frame_counts_differ(tmp_path):
    root = tmp_path / "s"
    write_video(root / "frames" / "left.mp4", [frame_bgr(k, "left") for k in range(5)])
    write_video(root / "frames" / "right.mp4", [frame_bgr(k, "right") for k in range(3)])
    assert _layout_error(_source, root) == (
        f"{root / 'frames'}/: left.mp4 has 5 frames but right.mp4 has 3; frame k of one must be "
        "frame k of the other")


def test_video_sizes_differ(tmp_path):
    root = tmp_path / "s"
    write_video(root / "frames" / "left.mp4", [frame_bgr(k, "left") for k in range(2)])
    write_video(root / "frames" / "right.mp4",
                [frame_bgr(k, "right", (48, 32)) for k in range(2)])
    assert _layout_error(_source, root) == (
        f"{root / 'frames'}/: left.mp4 is 32x24 px but right.mp4 is 48x32; both cameras need "
        "one size")


def test_video_without_partner(tmp_path):
    root = tmp_path / "s"
    write_video(root / "frames" / "left.mp4", [frame_bgr(0, "left")])
    assert _layout_error(_source, root) == (
        f"{root / 'frames'}/: left.mp4 has no partner video right.mp4 (both cameras are needed)")


def test_unreadable_video(tmp_path):
    root = tmp_path / "s"
    (root / "frames").mkdir(parents=True)
    for cam in ("left", "right"):
        (root / "frames" / f"{cam}.mp4").write_bytes(b"not a video at all")
    msg = _layout_error(_source, root)
    assert msg.startswith(str(root / "frames" / "left.mp4") + ": ")


# ---------------------------------------------------------------------------- laziness


def test_iteration_reads_one_pair_at_a_time(make_session, monkeypatch):
    source = _source(make_session(n_frames=6))
    calls: list[str] = []
    real = session_mod.read_image

    def counting(path, **kwargs):
        calls.append(path.name)
        return real(path, **kwargs)

    monkeypatch.setattr(session_mod, "read_image", counting)
    it = iter(source)
    assert calls == []                    # opening the iterator reads nothing
    for k in range(6):
        pair = next(it)
        assert pair.index == k
        assert calls == [f"{k:04d}.png", f"{k:04d}.png"]  # this pair only, left then right
        calls.clear()
    calls.clear()
    source.read(4)
    assert calls == ["0004.png", "0004.png"]  # reading frame k decodes no other frame


def test_frame_source_reads_only_the_first_pair(make_session, monkeypatch):
    root = make_session(n_frames=5)
    calls: list[str] = []
    real = session_mod.read_image

    def counting(path, **kwargs):
        calls.append(f"{path.parent.name}/{path.name}")
        return real(path, **kwargs)

    monkeypatch.setattr(session_mod, "read_image", counting)
    _source(root)
    assert calls == ["left/0000.png", "right/0000.png"]


def _traced_growth(source, *, keep: bool) -> int:
    kept = []
    gc.collect()
    tracemalloc.start()
    try:
        it = iter(source)
        for _ in range(20):
            kept.append(next(it)) if keep else next(it)
        gc.collect()
        after_warmup = tracemalloc.get_traced_memory()[0]
        for pair in it:
            if keep:
                kept.append(pair)
        gc.collect()
        return tracemalloc.get_traced_memory()[0] - after_warmup
    finally:
        tracemalloc.stop()


def test_memory_stays_flat_over_a_long_session(tmp_path):
    size = (64, 48)
    root = tmp_path / "long"
    for cam in ("left", "right"):
        for k in range(300):
            write_image(root / "frames" / cam / f"{k:05d}.png", frame_bgr(k % 30, cam, size))
    source = _source(root)
    frame_bytes = 2 * 64 * 48 * 3
    flat = _traced_growth(source, keep=False)
    assert flat < 20 * frame_bytes            # nothing grows with the number of frames read
    held = _traced_growth(source, keep=True)  # the measure sees frames that are kept
    assert held > 250 * frame_bytes


# ---------------------------------------------------------------------------- background


def test_read_background(make_session):
    root = make_session()
    left, right = read_background(open_session(root), SIZE_PX)
    assert _close(left, frame_bgr(99, "left"), 0)
    assert _close(right, frame_bgr(99, "right"), 0)


def test_background_may_be_jpeg(make_session):
    root = make_session(background=False)
    for cam in ("left", "right"):
        write_image(root / "background" / f"{cam}.jpg", frame_bgr(99, cam))
    left, _ = read_background(open_session(root), SIZE_PX)
    assert _close(left, frame_bgr(99, "left"), 4)


def test_background_missing(make_session):
    root = make_session()
    (root / "background" / "right.png").unlink()
    path = root / "background" / "right.png"
    assert _layout_error(read_background, open_session(root), SIZE_PX) == (
        f"{path}: missing; background subtraction needs an image of the empty scene from the "
        "right camera")


def test_background_size_mismatch(make_session):
    root = make_session()
    path = write_image(root / "background" / "left.png", frame_bgr(99, "left", (30, 24)))
    assert _layout_error(read_background, open_session(root), SIZE_PX) == (
        f"{path}: 30x24 px but the frames are 32x24; the background must be shot with the same "
        "camera settings")


def test_session_paths(make_session):
    root = make_session(ground_truth=True, name="mysession")
    s = open_session(root)
    assert s.name == "mysession"
    assert s.session_yaml == root / "session.yaml"
    assert s.ground_truth_csv.is_file()
    assert s.default_out == root / "armcap"
    assert s.background_path("left") == root / "background" / "left.png"
