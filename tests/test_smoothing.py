"""Sequence tracking: the best admissible alpha path, decided by the frames around a doubt."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from armcap_cli import body, config, smoothing, tracking

SETTINGS = config.load_config().settings
SUBJECT = SETTINGS.subject
TRACK = dataclasses.replace(SETTINGS.track, alpha_step_rad=math.radians(5.0), peak="sequence")
SHOULDER = np.array([110.0, 50.0, 1770.0])
_, HAND = body.angles_to_joints(np.radians([110, 40, 80, -20]), SHOULDER,
                                upper_arm_mm=SUBJECT.upper_arm_mm, forearm_mm=SUBJECT.forearm_mm)
CIRCLE = tracking.elbow_circle(SHOULDER, HAND, upper_arm_mm=SUBJECT.upper_arm_mm,
                               forearm_mm=SUBJECT.forearm_mm)
ALPHAS = tracking.alpha_grid(TRACK.alpha_step_rad)


def _bump(centre_deg: float, width_deg: float = 12.0) -> np.ndarray:
    d = np.degrees(body.wrap_angle(ALPHAS - math.radians(centre_deg)))
    return np.exp(-0.5 * (d / width_deg) ** 2)


def _cand(k: int, score: np.ndarray, *, status: str = tracking.OK, fps: float = 30.0
          ) -> tracking.Candidates:
    reason = np.full(len(ALPHAS), tracking.LEGAL, np.uint8)
    return tracking.Candidates(k, k / fps, status, "", SHOULDER, SHOULDER, HAND, CIRCLE, ALPHAS,
                               reason, score.astype(np.float32))


def _chosen_deg(choices) -> list[float]:
    return [round(math.degrees(ALPHAS[c.index])) if c.index is not None else None
            for c in choices]


def test_an_ambiguous_first_frame_is_decided_by_the_frames_after_it() -> None:
    # Frame 0 has two equal peaks 150 deg apart; from frame 1 on only the one near +60 exists.
    first = np.maximum(_bump(60), _bump(-90) * 1.0001)  # the wrong one a hair higher
    cands = [_cand(0, first)] + [_cand(k, _bump(60 + 2 * k)) for k in range(1, 12)]
    choices, _ = smoothing.smooth(cands, TRACK)
    chosen = _chosen_deg(choices)
    assert chosen[0] == 60
    assert all(abs(a - (60 + 2 * k)) <= 5 for k, a in enumerate(chosen))
    # The causal tracker, by contrast, takes the higher peak of frame 0.
    i, _ = tracking.find_peak(first, np.ones(len(first), bool), method="exhaustive", plateau=0)
    assert round(math.degrees(ALPHAS[i])) == -90


def _only_near(c: tracking.Candidates, centre_deg: float, half_deg: float = 30.0
               ) -> tracking.Candidates:
    far = np.abs(body.wrap_angle(ALPHAS - math.radians(centre_deg))) > math.radians(half_deg)
    c.reason[far] = tracking.KINEMATIC
    c.score[far] = np.nan
    return c


def test_chosen_path_respects_the_speed_limit() -> None:
    # The evidence favours +-150 deg jumps every frame; an arm cannot follow at 30 fps.
    cands = [_cand(k, _bump(0 if k % 2 else 150)) for k in range(8)]
    choices, _ = smoothing.smooth(cands, TRACK)
    limit = TRACK.max_speed_rad_s / 30 + TRACK.temporal_tolerance_rad + 1e-9
    for a, b in zip(choices[:-1], choices[1:], strict=True):
        da = smoothing.chosen_directions(cands[0], a.index)
        db = smoothing.chosen_directions(cands[0], b.index)
        assert body.angle_between(da, db).max() <= limit
    assert all(c.status == tracking.OK for c in choices)


def test_no_admissible_path_reacquires_and_marks_the_unreachable() -> None:
    cands = [_only_near(_cand(k, _bump(0)), 0) for k in range(5)]
    cands += [_only_near(_cand(k, _bump(150)), 150) for k in range(5, 7)]
    choices, reasons = smoothing.smooth(cands, TRACK)
    assert [c.status for c in choices] == ["ok"] * 5 + ["reacquired", "ok"]
    assert (reasons[5] == tracking.SPEED).sum() == (cands[5].reason == tracking.LEGAL).sum()
    assert abs(_chosen_deg(choices)[5] - 150) <= 5 and abs(_chosen_deg(choices)[4]) <= 5


def test_frames_without_candidates_and_long_gaps_split_the_chains() -> None:
    cands = [_cand(0, _bump(10)), _cand(1, _bump(12)),
             _cand(2, np.full(len(ALPHAS), np.nan), status=tracking.NO_HAND),
             _cand(30, _bump(-120)), _cand(31, _bump(-118))]  # 1 s later: a fresh start
    choices, _ = smoothing.smooth(cands, TRACK)
    assert choices[2].index is None and choices[2].status == tracking.NO_HAND
    assert _chosen_deg(choices)[3:] == [-120, -120] or abs(_chosen_deg(choices)[3] + 120) <= 5
    assert choices[3].status == tracking.OK


def _plateau(lo_deg: float, hi_deg: float, tilt: float = 0.0) -> np.ndarray:
    """A flat top from lo to hi (score 0.9, rising by `tilt` towards hi), 0.2 elsewhere: an
    arm in the image plane, whose elbow's depth the silhouettes cannot tell."""
    d = np.degrees(body.wrap_angle(ALPHAS))
    top = (d >= lo_deg) & (d <= hi_deg)
    return np.where(top, 0.9 + tilt * (d - lo_deg) / (hi_deg - lo_deg), 0.2)


def test_the_mean_estimate_takes_the_middle_of_a_flat_top_the_best_path_takes_its_edge(
) -> None:
    # Every frame matches alike from -30 to +30 deg, a hair better at +30: the best path runs
    # along that edge, the expected elbow lies near the middle (least expected error).
    cands = [_cand(k, _plateau(-30.0, 30.0, tilt=0.005)) for k in range(10)]
    best, _ = smoothing.smooth(cands, TRACK)
    mean, _ = smoothing.smooth(cands, dataclasses.replace(TRACK, estimate="mean"))
    assert all(abs(a - 30) <= 5 for a in _chosen_deg(best))
    for c in mean:
        alpha = math.degrees(ALPHAS[c.index] + c.offset * TRACK.alpha_step_rad)
        assert abs(alpha) <= 6.0
        assert c.status == tracking.OK


def test_the_auto_estimate_is_the_mean_with_one_camera_and_the_best_path_with_both() -> None:
    # The default (`auto`): one silhouette leaves an elbow's depth unseen more often.
    cands = [_cand(k, _plateau(-30.0, 30.0, tilt=0.005)) for k in range(10)]
    assert TRACK.estimate == "auto" and TRACK.cameras == "both"
    picks = {}
    for estimate, cameras in (("best", "both"), ("mean", "both"), ("auto", "both"),
                              ("auto", "left"), ("auto", "right"), ("best", "left")):
        chosen, _ = smoothing.smooth(cands, dataclasses.replace(TRACK, estimate=estimate,
                                                                 cameras=cameras))
        picks[estimate, cameras] = [(c.index, round(c.offset, 9)) for c in chosen]
    assert picks["best", "both"] != picks["mean", "both"]
    assert picks["auto", "both"] == picks["best", "both"] == picks["best", "left"]
    assert picks["auto", "left"] == picks["auto", "right"] == picks["mean", "both"]


def test_the_posteriors_sum_to_one_and_give_nothing_beyond_the_speed_limit() -> None:
    # Frames 0-3 allow only alphas near 0, frame 4 only near 60: a path can turn 400 deg/s
    # (13.3 deg at 30 fps, + 6 deg of tolerance) per frame, so frame 3's far side (beyond
    # about 41 deg from frame 4's nearest) carries no weight.
    cands = [_only_near(_cand(k, _bump(0)), 0) for k in range(4)]
    cands.append(_only_near(_cand(4, _bump(60)), 60))
    stacks = [smoothing._stack([c], TRACK) for c in cands]
    weights = smoothing.posteriors(stacks, [c.time_s for c in cands],
                                   dataclasses.replace(TRACK, estimate="mean"))
    assert all(abs(w.sum() - 1.0) < 1e-9 for w in weights)
    assert all((w[~s.legal] == 0).all() for w, s in zip(weights, stacks, strict=True))
    d = np.degrees(body.wrap_angle(ALPHAS))
    # Frame 3 must reach frame 4's arc (30..90 deg): its weight is on its own arc's far end.
    assert weights[3][d < 0].sum() < 1e-6
    assert (weights[3] * d).sum() > 10.0
    # Without frame 4, frame 3 is symmetric about 0.
    alone = smoothing.posteriors(stacks[:4], [c.time_s for c in cands[:4]],
                                 dataclasses.replace(TRACK, estimate="mean"))
    assert abs((alone[3] * d).sum()) < 1.0
