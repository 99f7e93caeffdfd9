"""Track stage: how far beyond the hand centre the hand's visible skin has its centre.

The triangulated hand is the centre of mass of the skin the cameras see. A sleeve that covers the
near end of the hand moves it out along the forearm: on the synthetic sessions by 0-4 mm with a
close sleeve (easy), 4-11 mm with looser ones (standard, hard), the part of points3d's hand error
along the forearm (README, "The hand's skin is not its centre"). That belongs to the clothes, not
the body, so with `subject.hand_skin_offset_mm: auto` it is found for each session: each offset
on a grid is tried on a sample of its frames, and the one whose legal poses match the images
best on average is the one the tracker uses (`body.hand_from_skin` puts the hand centre back by
it). The similarity is the tracker's own objective, so this is the offset that explains the
silhouettes best, as the paper's torus of hand positions does frame by frame near full reach.
It is not calibrated: the silhouettes prefer a slightly more bent arm, so it tends to the top of
its grid on loose sleeves and above 0 on close ones (measured: README), which is why `auto` is
not the default.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from armcap_cli import tracking
from armcap_cli.config import Subject, TrackSettings
from armcap_cli.rig import StereoRig

OFFSETS_MM = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)   # the offsets tried
SAMPLE_EVERY = 4                                      # every this many frames are scored


@dataclass(frozen=True)
class Estimate:
    offset_mm: float
    offsets_mm: tuple[float, ...]
    mean_similarity: tuple[float, ...]   # per offset, over the frames every offset could pose
    frames: int                          # how many frames that mean is over


def frame_scores(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                 silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                 settings: TrackSettings, *, grey: dict[str, np.ndarray] | None = None,
                 offsets_mm: Iterable[float] = OFFSETS_MM) -> np.ndarray:
    """The frame's best legal similarity for each skin offset tried.

    Parameters
    ----------
    frame, time_s, head_mm, hand_mm, silhouettes, rig, settings, grey
        As for `tracking.frame_candidates`; `hand_mm` is the triangulated skin's centre.
    subject : Subject
        The body model; its own `hand_skin_offset_mm` is not used (each offset replaces it).
    offsets_mm : the offsets to try, mm.

    Returns
    -------
    (K,) float64: per offset the best legal similarity less its hand slide's cost (as the
    tracker weighs a slide near full reach); NaN where that offset leaves no legal pose.
    """
    out = []
    for off in offsets_mm:
        c = tracking.frame_candidates(frame, time_s, head_mm, hand_mm, silhouettes, rig,
                                      replace(subject, hand_skin_offset_mm=float(off)),
                                      settings, grey=grey)
        legal = (c.reason == tracking.LEGAL) & np.isfinite(c.score)
        out.append(float(np.max(c.score[legal])) - tracking.slide_cost(c.slide_residual_mm,
                                                                       settings)
                   if c.status == tracking.OK and legal.any() else np.nan)
    return np.array(out)


def choose(scores: np.ndarray, offsets_mm: Iterable[float] = OFFSETS_MM) -> Estimate:
    """The offset whose frames match best on average.

    Parameters
    ----------
    scores : (F, K) float64
        `frame_scores` of F frames; rows with a NaN (an offset that left no pose) are left out
        for every offset, so that each mean is over the same frames.
    offsets_mm : the K offsets the columns are for, mm.

    Returns
    -------
    Estimate: the offset of the highest mean (the smallest on a tie; 0, and NaN means, when no
    frame could be posed at every offset), the means, and how many frames they are over.
    """
    offsets = tuple(float(o) for o in offsets_mm)
    s = np.asarray(scores, float).reshape(-1, len(offsets))
    common = np.isfinite(s).all(axis=1)
    if not common.any():
        return Estimate(0.0, offsets, tuple(np.nan for _ in offsets), 0)
    means = s[common].mean(axis=0)
    return Estimate(offsets[int(np.argmax(means))], offsets, tuple(float(m) for m in means),
                    int(common.sum()))
