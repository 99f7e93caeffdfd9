"""The frames a session starts with, before head and hand are first found, segmented again.

Segmentation learns as it goes: where the head is, the face's usual areas and colours, the
hand's track and size. A session that starts with the face hidden behind the raised forearm
(hard 1736: a tenth to a half of each view's face seen in frames 0-5) or with the hand on the face
(hard 1676, frames 0-3) has learnt none of it in its first frames, and finds no head, or a head
and no hand, where the same frames met after the later ones would be measured like them. So once
a frame has head and hand in both views, the frames before it are segmented once more, in
reverse, from a fresh state that first learns on the `WARM_UP_FRAMES` after them; of the two
outcomes of each leading frame, the one that found more is kept (`found_more`).

Only `LEAD_MAX_FRAMES` leading frames are held for this, and each without its blobs' images
(`light`: what is held is the two views' silhouettes, 0.6 MB a frame at 640 x 480), so memory
stays bounded; a session that finds nothing in them keeps its forward outcomes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from armcap_cli.segmentation import FRAME_WORDS, FrameSegmentation, SegmentState, frame_word

# A session whose first frame with head and hand lies further in keeps what it found before.
LEAD_MAX_FRAMES = 30
# Frames the backward pass learns on before it reaches the leading ones: at least
# `segmentation._PRIOR_MIN_AGREED` (10) agreed frames settle the head prior, and the hand's
# predictor and usual area want a few frames of their own.
WARM_UP_FRAMES = 15

Frames = tuple[np.ndarray, np.ndarray]
Segment = Callable[[int, Frames, SegmentState], tuple[FrameSegmentation, SegmentState]]


def light(result: FrameSegmentation) -> FrameSegmentation:
    """`result` without its blobs (each view's image, skin mask and intensities, some 2.5 MB),
    which only the debug picture draws: what blobs.csv and the silhouettes are written from."""
    return replace(result, blobs=())


def found_rank(result: FrameSegmentation) -> int:
    """2 for head and hand in both views, 1 for the head in both, 0 otherwise."""
    return FRAME_WORDS.index(frame_word(result.views))


def found_both(result: FrameSegmentation) -> bool:
    return found_rank(result) == 2


def found_more(forward: FrameSegmentation, backward: FrameSegmentation) -> FrameSegmentation:
    """The backward outcome where it found more than the forward one, else the forward one."""
    return backward if found_rank(backward) > found_rank(forward) else forward


def segment_backward(first_found: int, n_frames: int, read: Callable[[int], Frames],
                     segment: Segment, *, whole: int | None = None) -> list[FrameSegmentation]:
    """The outcomes of frames 0 .. `first_found` - 1, segmented in reverse from frame
    `first_found` + `WARM_UP_FRAMES` - 1 (or the session's last) down, from `SegmentState()`.

    `read(k)` gives frame k's pair (left, right); `segment(clock, pair, state)` is
    `segmentation.segment_frame` with its settings bound. The clock runs forward as the frames
    run back (the predictors and the ages of what was learnt count in it), so the frames after
    `first_found` are the past that the leading frames are predicted from.
    """
    top = min(first_found + WARM_UP_FRAMES, n_frames) - 1
    state = SegmentState()
    results: list[FrameSegmentation] = []
    for frame in range(top, -1, -1):
        result, state = segment(top - frame, read(frame), state)
        if frame < first_found:
            results.append(result if frame == whole else light(result))
    return results[::-1]
