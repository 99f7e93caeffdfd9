"""The leading frames segmented again backward: the pass's order and clock, which outcome is kept,
and the stage on a session that starts with one view's face hidden."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from armcap_cli import lead_in, pipeline, segmentation
from armcap_cli.rig import read_rig

SAMPLE = Path(__file__).resolve().parent.parent / "sample_sessions" / "s1"
NAN2 = np.full(2, np.nan)


def _view(head: bool, hand: bool) -> segmentation.ViewResult:
    return segmentation.ViewResult(np.zeros(2) if head else NAN2, 1.0 if head else np.nan,
                                   np.zeros(2) if hand else NAN2, 1.0 if hand else np.nan)


def _result(left: tuple[bool, bool], right: tuple[bool, bool], tag: int = 0
            ) -> segmentation.FrameSegmentation:
    empty = np.zeros((2, 2), np.uint8)
    return segmentation.FrameSegmentation((_view(*left), _view(*right)), np.full(3, float(tag)),
                                          np.full(3, np.nan), (empty, empty), (), (), ())


def test_the_pass_runs_back_from_the_warm_up_with_its_clock_running_forward() -> None:
    # Frames are read from `first_found` + WARM_UP_FRAMES - 1 down to 0, each segmented at a
    # clock that counts up from 0, each from the state the one before left, the first from a
    # fresh state; the outcomes of the frames before `first_found` come back in frame order.
    calls = []

    def read(k):
        return (np.full(1, k), np.full(1, -k))

    def segment(clock, frames, state):
        calls.append((clock, int(frames[0][0]), int(frames[1][0]), state))
        return _result((True, True), (True, True), tag=int(frames[0][0])), ("after", clock)

    got = lead_in.segment_backward(3, 100, read, segment)
    top = 3 + lead_in.WARM_UP_FRAMES - 1
    assert [c[1] for c in calls] == list(range(top, -1, -1))
    assert [c[2] for c in calls] == [-k for k in range(top, -1, -1)]
    assert [c[0] for c in calls] == list(range(top + 1))
    first = calls[0][3]
    assert isinstance(first, segmentation.SegmentState) and first.head_frame == -1 \
        and not first.agreed_heads and not np.isfinite(first.head_mm).any()
    assert [c[3] for c in calls[1:]] == [("after", k) for k in range(top)]
    assert [r.head_mm[0] for r in got] == [0.0, 1.0, 2.0]
    # A short session starts from its last frame.
    calls.clear()
    got = lead_in.segment_backward(2, 5, read, segment)
    assert [c[1] for c in calls] == [4, 3, 2, 1, 0] and len(got) == 2


def test_the_outcome_that_found_more_is_kept() -> None:
    both = ((True, True), (True, True))
    head_only = ((True, True), (True, False))
    one_face = ((True, True), (False, False))
    nothing = ((False, False), (False, False))
    ranks = [lead_in.found_rank(_result(*v)) for v in (both, head_only, one_face, nothing)]
    assert ranks == [2, 1, 0, 0]
    fwd, back = _result(*head_only, tag=1), _result(*both, tag=2)
    assert lead_in.found_more(fwd, back) is back
    assert lead_in.found_more(back, fwd) is back
    # Alike: the forward outcome stays (it saw the frames in their own order).
    fwd, back = _result(*nothing, tag=1), _result(*one_face, tag=2)
    assert lead_in.found_more(fwd, back) is fwd


def _session_with_a_hidden_face(tmp_path: Path, n_frames: int, hidden: int) -> Path:
    """The sample session's first `n_frames` frames, the right view's face under a dark sleeve
    in the first `hidden` of them."""
    root = tmp_path / "hidden"
    for cam in ("left", "right"):
        (root / "frames" / cam).mkdir(parents=True)
        for k in range(n_frames):
            src = SAMPLE / "frames" / cam / f"{k:06d}.jpg"
            if cam == "right" and k < hidden:
                img = cv2.imread(str(src))
                cv2.rectangle(img, (225, 115), (300, 220), (38, 36, 40), -1)
                cv2.imwrite(str(root / "frames" / cam / f"{k:06d}.png"), img)
            else:
                shutil.copy(src, root / "frames" / cam / f"{k:06d}.jpg")
    shutil.copytree(SAMPLE / "background", root / "background")
    shutil.copy(SAMPLE / "session.yaml", root / "session.yaml")
    (root / "armcap").mkdir()
    shutil.copy(SAMPLE / "truth" / "cameras.yaml", root / "armcap" / "calibration.yaml")
    return root


def _blobs(root: Path) -> dict[tuple[int, str], list[str]]:
    lines = (root / "armcap" / "segment" / "blobs.csv").read_text().splitlines()[1:]
    return {(int(f[0]), f[1]): f for f in (line.split(",") for line in lines)}


def _uv(row: list[str], first: int) -> np.ndarray:
    return np.array([float(row[first]), float(row[first + 1])])


def test_a_session_that_starts_with_one_face_hidden_finds_head_and_hand_from_the_frames_after(
        tmp_path, monkeypatch) -> None:
    # The sample session's right face is under a sleeve in frames 0-2. Met first, those frames
    # have no head to follow and no prior to put a head seen in one view on its ray: no head,
    # and so no shoulder to reach a hand from. Met again after the frames that follow, the left
    # face is the head, on its ray nearest the head they agreed on, and the hand is found.
    n, hidden = 20, 3
    clean = tmp_path / "clean"
    clean.mkdir()
    clean_root = _session_with_a_hidden_face(clean, n, 0)
    rig = read_rig(clean_root / "armcap" / "calibration.yaml")
    pipeline.run_segment(clean_root, quiet=True, rig=rig)
    root = _session_with_a_hidden_face(tmp_path, n, hidden)
    with monkeypatch.context() as m:
        m.setattr(lead_in, "LEAD_MAX_FRAMES", 0)   # the forward pass alone
        pipeline.run_segment(root, quiet=True, rig=rig)
    forward = _blobs(root)
    assert all(forward[k, cam][-1] == "no_head" for k in range(hidden)
               for cam in segmentation.CAMERAS)
    # The debug picture of a leading frame is drawn from the outcome kept.
    summary = pipeline.run_segment(root, quiet=True, rig=rig, debug_frame=1)
    assert summary.startswith(f"segmented: {n} of {n} frames")
    picture = cv2.imread(str(root / "armcap" / "segment" / "debug_000001.png"))
    assert picture is not None and picture.shape == (3 * 480, 2 * 640, 3)
    got, want = _blobs(root), _blobs(clean_root)
    assert sorted(got) == sorted(want)
    for k in range(hidden):
        for cam in segmentation.CAMERAS:
            assert got[k, cam][-1] == "ok"
            assert np.linalg.norm(_uv(got[k, cam], 5) - _uv(want[k, cam], 5)) < 1.0
        assert np.linalg.norm(_uv(got[k, "left"], 2) - _uv(want[k, "left"], 2)) < 1.0
        # The right view's head is the projection of the point on the left ray.
        assert np.linalg.norm(_uv(got[k, "right"], 2) - _uv(want[k, "right"], 2)) < 4.0
    # The frames from the first one found on are the forward pass's.
    for k in range(hidden, n):
        for cam in segmentation.CAMERAS:
            assert got[k, cam] == forward[k, cam]


@pytest.mark.parametrize("lead", [0, 1])
def test_nothing_is_redone_without_a_lead(tmp_path, monkeypatch, lead: int) -> None:
    # A session whose first frame finds head and hand is not segmented again; one that starts
    # with a frame that does not is, once.
    calls = []
    real = lead_in.segment_backward

    def spy(*args, **kw):
        calls.append(args[0])
        return real(*args, **kw)

    monkeypatch.setattr(lead_in, "segment_backward", spy)
    root = _session_with_a_hidden_face(tmp_path, 6, lead)
    pipeline.run_segment(root, quiet=True, rig=read_rig(root / "armcap" / "calibration.yaml"))
    assert calls == ([] if lead == 0 else [1])
