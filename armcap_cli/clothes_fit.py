"""Track stage: what a subject's clothes do to the images, found for each session.

Two subject settings describe it, and either may be `auto`:

- `hand_skin_offset_mm`: the triangulated hand is the centre of mass of the skin the cameras
  see. A sleeve that covers the near end of the hand moves it out along the forearm: on the
  synthetic sessions by 0-4 mm with a close sleeve (easy), 4-11 mm with looser ones (standard,
  hard); README, "The hand's skin is not its centre". `body.hand_from_skin` puts it back.
- `sleeve_sag_mm`: a loose sleeve hangs below the bone, so the arm silhouette's middle is lower
  than the arm's; `body.sleeve_samples` moves the matched samples down by it.

Each value on a grid is tried on a sample of the session's frames, and the one whose legal poses
match the images best on average is the one the tracker uses. The similarity is the tracker's
own objective, so this is the value that explains the silhouettes best. It is not calibrated
(measured: README): the silhouettes prefer a slightly more bent arm, so the skin offset tends to
the top of its grid on loose sleeves and above 0 on close ones.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from armcap_cli import tracking
from armcap_cli.config import Subject, TrackSettings
from armcap_cli.rig import StereoRig

# The subject settings that may be `auto`: the values tried (mm), the artefact that records the
# choice, and the word for the value in it. The sag is found first, the skin offset with it.
GRID_MM = {"sleeve_sag_mm": (0.0, 4.0, 8.0, 12.0, 16.0, 20.0),
           "hand_skin_offset_mm": (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)}
ARTEFACT = {"sleeve_sag_mm": ("sleeve_sag.json", "sag"),
            "hand_skin_offset_mm": ("skin_offset.json", "offset")}
SAMPLE_EVERY = 4                                      # every this many frames are scored


def label(setting: str) -> str:
    """How a setting is named to a person: "sleeve_sag_mm" -> "sleeve sag"."""
    return setting.removesuffix("_mm").replace("_", " ")


@dataclass(frozen=True)
class Estimate:
    setting: str                         # the subject setting, e.g. "sleeve_sag_mm"
    value_mm: float
    values_mm: tuple[float, ...]
    mean_similarity: tuple[float, ...]   # per value, over the frames every value could pose
    frames: int                          # how many frames that mean is over


def frame_scores(setting: str, frame: int, time_s: float, head_mm: np.ndarray,
                 hand_mm: np.ndarray, silhouettes: dict[str, np.ndarray], rig: StereoRig,
                 subject: Subject, settings: TrackSettings, *,
                 grey: dict[str, np.ndarray] | None = None,
                 values_mm: Iterable[float] | None = None) -> np.ndarray:
    """The frame's best legal similarity for each value of one subject setting.

    Parameters
    ----------
    setting : a key of `GRID_MM`.
    frame, time_s, head_mm, hand_mm, silhouettes, rig, settings, grey
        As for `tracking.frame_candidates`; `hand_mm` is the triangulated skin's centre.
    subject : Subject
        The body model, with numbers for every setting but `setting` (its own value is not
        used: each value replaces it).
    values_mm : the values to try, mm (`GRID_MM[setting]` by default).

    Returns
    -------
    (K,) float64: per value the best legal similarity less its hand slide's cost (as the tracker
    weighs a slide near full reach); NaN where that value leaves no legal pose.
    """
    values = tuple(float(v) for v in (GRID_MM[setting] if values_mm is None else values_mm))
    if setting == "sleeve_sag_mm":   # the sag changes the match alone: the rest done once
        cands = tracking.frame_candidates_by_sag(frame, time_s, head_mm, hand_mm, silhouettes,
                                                 rig, subject, settings, values, grey=grey)
    else:
        cands = [tracking.frame_candidates(frame, time_s, head_mm, hand_mm, silhouettes, rig,
                                           replace(subject, **{setting: v}), settings,
                                           grey=grey) for v in values]
    out = []
    for c in cands:
        legal = (c.reason == tracking.LEGAL) & np.isfinite(c.score)
        out.append(float(np.max(c.score[legal])) - tracking.slide_cost(c.slide_residual_mm,
                                                                       settings)
                   if c.status == tracking.OK and legal.any() else np.nan)
    return np.array(out)


def choose(setting: str, scores: np.ndarray, values_mm: Iterable[float] | None = None
           ) -> Estimate:
    """The value whose frames match best on average.

    Parameters
    ----------
    setting : a key of `GRID_MM`.
    scores : (F, K) float64
        `frame_scores` of F frames; rows with a NaN (a value that left no pose) are left out
        for every value, so that each mean is over the same frames.
    values_mm : the K values the columns are for, mm (`GRID_MM[setting]` by default).

    Returns
    -------
    Estimate: the value of the highest mean (the smallest on a tie; 0, and NaN means, when no
    frame could be posed at every value), the means, and how many frames they are over.
    """
    values = tuple(float(v) for v in (GRID_MM[setting] if values_mm is None else values_mm))
    s = np.asarray(scores, float).reshape(-1, len(values))
    common = np.isfinite(s).all(axis=1)
    if not common.any():
        return Estimate(setting, 0.0, values, tuple(np.nan for _ in values), 0)
    means = s[common].mean(axis=0)
    return Estimate(setting, values[int(np.argmax(means))], values,
                    tuple(float(m) for m in means), int(common.sum()))


def as_json(estimate: Estimate) -> dict:
    """The artefact's content: the value used, the values tried, their means (null for none)."""
    word = ARTEFACT[estimate.setting][1]
    return {f"{word}_mm": estimate.value_mm, f"{word}s_mm": list(estimate.values_mm),
            "mean_similarity": [round(m, 6) if np.isfinite(m) else None
                                for m in estimate.mean_similarity],
            "frames": estimate.frames, "sampled_every": SAMPLE_EVERY}
