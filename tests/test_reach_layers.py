"""Near full reach: the hand slid towards the shoulder (the torus of the paper's section 5), one
candidate layer per slide; and the sequence tracker choosing among the layers."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from test_tracking import _draw_arm as thin_arm

from armcap_cli import body, config, smoothing, tracking
from armcap_cli.rig import StereoRig

SETTINGS = config.load_config().settings
# Our own synthesis draws the arm to the hand centre (no sleeve over the hand): the measured
# hand is the hand centre, no skin offset to take back.
SUBJECT = dataclasses.replace(SETTINGS.subject, hand_skin_offset_mm=0.0, sleeve_sag_mm=0.0)
L1, L2 = SUBJECT.upper_arm_mm, SUBJECT.forearm_mm
REACH = L1 + L2
HEAD = np.array([-60.0, -180.0, 1700.0])
SHOULDER = body.shoulder_from_head(HEAD, SUBJECT)


def _track(**changes) -> config.TrackSettings:
    return dataclasses.replace(SETTINGS.track, **changes)


# ---------------------------------------------------------------------------- the slides


def test_no_slide_far_from_full_reach_or_without_slack() -> None:
    assert tracking.reach_slides(400.0, REACH, 40.0).tolist() == [0.0]
    assert tracking.reach_slides(REACH - 40.5, REACH, 40.0).tolist() == [0.0]
    # slack 0 turns it off, even beyond full reach
    assert tracking.reach_slides(REACH - 5.0, REACH, 0.0).tolist() == [0.0]
    assert tracking.reach_slides(REACH + 30.0, REACH, 0.0).tolist() == [0.0]


@pytest.mark.parametrize("sh_mm", [REACH - 39.0, REACH - 25.0, REACH - 3.0, REACH, REACH + 12.0,
                                   REACH + 60.0])
def test_slides_run_from_the_measured_hand_to_the_slack_below_reach(sh_mm: float) -> None:
    # The measured hand first (slide 0), the last slid hand at |SH| = reach - slack, evenly in
    # steps of at most 10 mm (and not much less, or the layers only repeat each other).
    slides = tracking.reach_slides(sh_mm, REACH, 40.0)
    assert slides[0] == 0.0
    assert slides[-1] == pytest.approx(sh_mm - (REACH - 40.0))
    steps = np.diff(slides)
    assert len(slides) >= 2 and np.allclose(steps, steps[0])
    assert steps.max() <= 10.0 + 1e-9
    if slides[-1] > 10.0:
        assert steps.min() >= 5.0


def test_exactly_at_reach_minus_slack_there_is_one_slide() -> None:
    # |SH| = reach - slack leaves nothing to slide: one layer, not the measured hand twice.
    assert tracking.reach_slides(REACH - 40.0, REACH, 40.0).tolist() == [0.0]


# ---------------------------------------------------------------------------- one frame


def _draw_arm(rig: StereoRig, camera: str, S, E, H) -> np.ndarray:
    """The arm's silhouette (1 on 0) in one camera: its segments projected, 5 px wide."""
    return cv2.dilate(thin_arm(rig, camera, S, E, H), np.ones((5, 5), np.uint8))


def _best_elbow(c: tracking.Candidates) -> tuple[np.ndarray, float]:
    legal = (c.reason == tracking.LEGAL) & np.isfinite(c.score)
    i, offset = tracking.find_peak(np.where(legal, c.score, -np.inf), legal,
                                   method="exhaustive", plateau=0.0)
    return tracking.result_for(c, i, offset).elbow_mm, float(c.score[i])


def test_a_hand_measured_too_far_is_slid_back_and_the_bent_elbow_found(rig: StereoRig) -> None:
    # A nearly straight arm, bent by 25 deg: |SH| is 635 mm, 15 mm short of the 650 mm reach,
    # and the elbow is 70 mm off the shoulder-hand line. The hand measured 25 mm too far along
    # S->H (a depth error) is beyond reach: its circle is a point, the arm straight.
    E, H = body.angles_to_joints(np.radians([110, 40, 25, -20]), SHOULDER,
                                 upper_arm_mm=L1, forearm_mm=L2)
    sh = np.linalg.norm(H - SHOULDER)
    assert REACH - 20.0 < sh < REACH - 10.0
    measured = SHOULDER + (H - SHOULDER) * (sh + 25.0) / sh
    sils = {c: _draw_arm(rig, c, SHOULDER, E, H) for c in ("left", "right")}
    settings = _track(alpha_step_rad=math.radians(1.0), reach_slack_mm=40.0)

    layers = tracking.frame_candidate_layers(7, 0.2, HEAD, measured, sils, rig, SUBJECT,
                                             settings)
    # 660 mm down to 610 mm in ~10 mm steps: six circles, the measured hand's first.
    assert len(layers) >= 4
    assert np.allclose(layers[0].hand_mm, measured)
    dist = [np.linalg.norm(c.hand_mm - SHOULDER) for c in layers]
    assert dist[-1] == pytest.approx(REACH - 40.0) and np.all(np.diff(dist) < 0)
    for c in layers[1:]:
        assert c.status == tracking.OK and "slid" in c.note
        # slid along S->H: the shoulder-hand direction is kept
        assert np.allclose(np.cross(c.hand_mm - SHOULDER, measured - SHOULDER), 0.0, atol=1e-6)
    best = max(layers, key=lambda c: _best_elbow(c)[1])
    elbow, _ = _best_elbow(best)
    assert np.linalg.norm(elbow - E) < 20.0
    # frame_candidates keeps that layer (or one scoring as well) and finds the same elbow.
    chosen = tracking.frame_candidates(7, 0.2, HEAD, measured, sils, rig, SUBJECT, settings)
    assert _best_elbow(chosen)[1] >= _best_elbow(best)[1] - 0.01
    assert np.linalg.norm(_best_elbow(chosen)[0] - E) < 20.0

    # Without slack: the measured hand alone, the arm straightened, the elbow far off.
    alone = tracking.frame_candidate_layers(7, 0.2, HEAD, measured, sils, rig, SUBJECT,
                                            _track(alpha_step_rad=math.radians(1.0),
                                                   reach_slack_mm=0.0))
    assert len(alone) == 1 and alone[0].circle.stretched
    assert np.allclose(alone[0].hand_mm, measured)
    assert np.linalg.norm(_best_elbow(alone[0])[0] - E) > 40.0


def test_far_from_reach_there_is_one_layer_as_before(rig: StereoRig) -> None:
    E, H = body.angles_to_joints(np.radians([115, 30, 75, -25]), SHOULDER,
                                 upper_arm_mm=L1, forearm_mm=L2)
    sils = {c: _draw_arm(rig, c, SHOULDER, E, H) for c in ("left", "right")}
    layers = tracking.frame_candidate_layers(1, 0.0, HEAD, H, sils, rig, SUBJECT,
                                             _track(reach_slack_mm=40.0))
    off = tracking.frame_candidate_layers(1, 0.0, HEAD, H, sils, rig, SUBJECT,
                                          _track(reach_slack_mm=0.0))
    assert len(layers) == len(off) == 1
    assert np.array_equal(layers[0].score, off[0].score, equal_nan=True)
    assert layers[0].note == "" and np.allclose(layers[0].hand_mm, H)


# ---------------------------------------------------------------------------- sequences


SEQ = dataclasses.replace(SETTINGS.track, alpha_step_rad=math.radians(5.0), peak="sequence")
ALPHAS = tracking.alpha_grid(SEQ.alpha_step_rad)
_, HAND = body.angles_to_joints(np.radians([110, 40, 80, -20]), SHOULDER,
                                upper_arm_mm=L1, forearm_mm=L2)
SLID = HAND + (SHOULDER - HAND) * 20.0 / np.linalg.norm(HAND - SHOULDER)


def _bump(centre_deg: float, width_deg: float = 12.0) -> np.ndarray:
    d = np.degrees(body.wrap_angle(ALPHAS - math.radians(centre_deg)))
    return np.exp(-0.5 * (d / width_deg) ** 2)


def _cand(k: int, score: np.ndarray, hand: np.ndarray = HAND, *, status: str = tracking.OK,
          fps: float = 30.0) -> tracking.Candidates:
    circle = tracking.elbow_circle(SHOULDER, hand, upper_arm_mm=L1, forearm_mm=L2)
    reason = np.full(len(ALPHAS), tracking.LEGAL, np.uint8)
    return tracking.Candidates(k, k / fps, status, "", HEAD, SHOULDER, hand, circle, ALPHAS,
                               reason, score.astype(np.float32))


def _index(deg: float) -> int:
    return int(np.argmin(np.abs(body.wrap_angle(ALPHAS - math.radians(deg)))))


def test_the_path_passes_between_layers_to_the_good_match() -> None:
    # Each frame: the measured hand (layer 0) and the hand slid 20 mm (layer 1). The arm's true
    # peak moves steadily, 5 deg a frame, and is in layer 1 in frames 0-2 and 6-7, in layer 0
    # in frames 3-5; the other layer has a weaker peak 150 deg away. Staying in layer 0, or
    # taking the best of each frame's layers alone, breaks the path or picks the wrong peak.
    # The layers' circles also exclude different arcs (as Table 1 would for two circles).
    good = [1, 1, 1, 0, 0, 0, 1, 1]
    arcs = (ALPHAS < math.radians(-150), ALPHAS >= math.radians(150))
    frames = []
    for k, g in enumerate(good):
        true, other = _bump(60 + 5 * k), 0.6 * _bump(-90)
        scores = (true, other) if g == 0 else (other, true)
        layers = [_cand(k, scores[0], HAND), _cand(k, scores[1], SLID)]
        for c, arc in zip(layers, arcs, strict=True):
            c.reason[arc] = tracking.KINEMATIC
            c.score[arc] = np.nan
        frames.append(layers)
    choices, reasons = smoothing.smooth(frames, SEQ)
    assert [c.layer for c in choices] == good
    assert [c.index for c in choices] == [_index(60 + 5 * k) for k in range(len(good))]
    assert all(c.status == tracking.OK for c in choices)
    assert all(abs(c.offset) < 0.05 for c in choices)   # symmetric peaks on the grid
    # The reasons are those of the chosen layer: one per alpha, its own arc excluded.
    for r, g in zip(reasons, good, strict=True):
        assert r.shape == ALPHAS.shape
        assert np.array_equal(r == tracking.KINEMATIC, arcs[g])


def test_a_layer_switch_obeys_the_speed_limit_on_that_layers_own_directions() -> None:
    # A second circle from a hand 150 mm nearer the shoulder: at any alpha its segments point
    # more than 20 deg away from the first circle's at 60 deg, beyond one frame's reach at
    # 30 fps. Its better match in frame 2 cannot be taken; the arm stays on the first circle.
    near = HAND + (SHOULDER - HAND) * 150.0 / np.linalg.norm(HAND - SHOULDER)
    frames = [_cand(0, _bump(60)), _cand(1, _bump(60)),
              [_cand(2, 0.5 * _bump(60)), _cand(2, _bump(60), near)]]
    choices, _ = smoothing.smooth(frames, SEQ)
    assert [c.layer for c in choices] == [0, 0, 0]
    assert [c.index for c in choices] == [_index(60)] * 3
    assert all(c.status == tracking.OK for c in choices)


def _plain_cases() -> list[list[tracking.Candidates]]:
    """The sequences of test_smoothing: an ambiguous first frame, alternating peaks the speed
    limit forbids, a jump with no admissible path, and a frame without a hand and a gap."""
    def only_near(c, centre_deg, half_deg=30.0):
        far = np.abs(body.wrap_angle(ALPHAS - math.radians(centre_deg))) > math.radians(half_deg)
        c.reason[far] = tracking.KINEMATIC
        c.score[far] = np.nan
        return c

    first = np.maximum(_bump(60), _bump(-90) * 1.0001)
    return [
        [_cand(0, first)] + [_cand(k, _bump(60 + 2 * k)) for k in range(1, 12)],
        [_cand(k, _bump(0 if k % 2 else 150)) for k in range(8)],
        [only_near(_cand(k, _bump(0)), 0) for k in range(5)]
        + [only_near(_cand(k, _bump(150)), 150) for k in range(5, 7)],
        [_cand(0, _bump(10)), _cand(1, _bump(12)),
         _cand(2, np.full(len(ALPHAS), np.nan), status=tracking.NO_HAND),
         _cand(30, _bump(-120)), _cand(31, _bump(-118))],
    ]


def test_plain_candidates_and_single_layers_choose_the_same() -> None:
    for cands in _plain_cases():
        plain, plain_reasons = smoothing.smooth(cands, SEQ)
        wrapped, wrapped_reasons = smoothing.smooth([[c] for c in cands], SEQ)
        assert plain == wrapped
        assert all(c.layer == 0 for c in plain)
        for a, b in zip(plain_reasons, wrapped_reasons, strict=True):
            assert np.array_equal(a, b)
    # the known answers still hold: the reacquisition and its SPEED marks, the NO_HAND frame
    cands = _plain_cases()[2]
    choices, reasons = smoothing.smooth(cands, SEQ)
    assert [c.status for c in choices] == ["ok"] * 5 + ["reacquired", "ok"]
    assert (reasons[5] == tracking.SPEED).sum() == (cands[5].reason == tracking.LEGAL).sum()
    gap = smoothing.smooth(_plain_cases()[3], SEQ)[0]
    assert gap[2].index is None and gap[2].status == tracking.NO_HAND


def test_a_layer_worse_everywhere_changes_nothing() -> None:
    # A second circle from the same hand that matches half as well: never on the best path.
    for cands in _plain_cases():
        plain, plain_reasons = smoothing.smooth(cands, SEQ)
        worse = [dataclasses.replace(c, score=c.score * np.float32(0.5)) for c in cands]
        layered, layered_reasons = smoothing.smooth(
            [[c, w] for c, w in zip(cands, worse, strict=True)], SEQ)
        assert layered == plain
        for a, b in zip(plain_reasons, layered_reasons, strict=True):
            assert np.array_equal(a, b)


# ---------------------------------------------------------------------------- the slide's cost


def test_a_slide_costs_its_residual_squared_and_bringing_sh_within_reach_is_free(
        rig: StereoRig) -> None:
    settings = _track(slide_cost=0.03, reach_slack_mm=40.0, alpha_step_rad=math.radians(2.0))
    assert tracking.slide_cost(0.0, settings) == 0.0
    assert tracking.slide_cost(20.0, settings) == pytest.approx(0.03)
    assert tracking.slide_cost(40.0, settings) == pytest.approx(0.12)
    # A hand measured 10 mm beyond reach: the first 10 mm of any slide are free.
    E, H = body.angles_to_joints(np.radians([110, 40, 25, -20]), SHOULDER,
                                 upper_arm_mm=L1, forearm_mm=L2)
    measured = SHOULDER + (H - SHOULDER) / np.linalg.norm(H - SHOULDER) * (REACH + 10.0)
    sils = {c: _draw_arm(rig, c, SHOULDER, E, H) for c in ("left", "right")}
    layers = tracking.frame_candidate_layers(3, 0.1, HEAD, measured, sils, rig, SUBJECT,
                                             settings)
    assert len(layers) >= 4 and layers[0].slide_residual_mm == 0.0
    for c in layers[1:]:
        slide = np.linalg.norm(measured - SHOULDER) - np.linalg.norm(c.hand_mm - SHOULDER)
        assert c.slide_residual_mm == pytest.approx(max(slide - 10.0, 0.0), abs=1e-6)


def test_the_sequence_keeps_the_measured_hand_unless_a_slide_matches_clearly_better() -> None:
    # Two layers a frame: the measured hand, and one slid 30 mm that matches 0.02 better
    # everywhere (a silhouette's slight liking for a more bent arm). The cost of 30 mm
    # (0.03 * 1.5^2 = 0.0675) outweighs it; without a cost the slide wins every frame.
    frames = []
    for k in range(6):
        base = _bump(40 + 3 * k)
        slid = dataclasses.replace(_cand(k, base + 0.02, SLID), slide_residual_mm=30.0)
        frames.append([_cand(k, base, HAND), slid])
    costly = dataclasses.replace(SEQ, slide_cost=0.03)
    assert [c.layer for c in smoothing.smooth(frames, costly)[0]] == [0] * 6
    free = dataclasses.replace(SEQ, slide_cost=0.0)
    assert [c.layer for c in smoothing.smooth(frames, free)[0]] == [1] * 6
    # A slide that matches much better (0.2) is still taken.
    frames = [[_cand(k, _bump(40 + 3 * k), HAND),
               dataclasses.replace(_cand(k, _bump(40 + 3 * k) + 0.2, SLID),
                                   slide_residual_mm=30.0)] for k in range(6)]
    assert [c.layer for c in smoothing.smooth(frames, costly)[0]] == [1] * 6


# ---------------------------------------------------------------------------- cut by the border


def _point_at_pixel(rig: StereoRig, uv, depth_mm: float) -> np.ndarray:
    """The 3-D point the left camera sees at pixel `uv` (distorted) at `depth_mm`."""
    from armcap_cli import geometry

    cam = rig.camera("left")
    xy = geometry.undistort_pixels(np.array([uv], float), cam.K, cam.dist)[0]
    Xc = np.array([xy[0], xy[1], 1.0]) * depth_mm
    return cam.R_cam_from_world.T @ (Xc - cam.t_cam_from_world_mm)


def _top_point(rig: StereoRig, highest_v_px: float) -> np.ndarray:
    """A point at 1.7 m that both views see at rows above `highest_v_px` (the rig is not
    symmetric: the right view sees it some 50 rows lower)."""
    for v in range(40, -200, -1):
        X = _point_at_pixel(rig, (420, v), 1700.0)
        if max(rig.camera(c).project(X[None])[0][1] for c in ("left", "right")) < highest_v_px:
            return X
    raise AssertionError("no such point")


def test_a_hand_is_at_the_border_only_where_both_views_cut_it(rig: StereoRig) -> None:
    assert not tracking.hand_at_border(_point_at_pixel(rig, (320, 240), 1700.0), rig)
    top = _top_point(rig, 12.0)                           # the top rows of both images
    assert min(rig.camera(c).project(top[None])[0][1] for c in ("left", "right")) > -80
    assert tracking.hand_at_border(top, rig)
    above = _top_point(rig, -10.0)                        # outside both images
    assert tracking.hand_at_border(above, rig)
    # In the top rows of the left image only: the right view sees it whole.
    left_top = _point_at_pixel(rig, (420, 5), 1700.0)
    assert rig.camera("right").project(left_top[None])[0][1] > 50
    assert not tracking.hand_at_border(left_top, rig)
    # At the left image's right edge, but well inside the right image (the baseline).
    side = _point_at_pixel(rig, (635, 240), 1700.0)
    assert rig.camera("right").project(side[None])[0][0] < 540
    assert not tracking.hand_at_border(side, rig)


def test_away_slides_stop_at_the_reach_and_come_only_near_it() -> None:
    assert tracking.away_slides(REACH - 100.0, REACH, 40.0).tolist() == [0.0]
    assert tracking.away_slides(REACH - 2.0, REACH, 40.0).tolist() == [0.0]   # nothing to gain
    assert tracking.away_slides(REACH - 50.0, REACH, 0.0).tolist() == [0.0]   # slack 0: off
    for sh in (REACH - 70.0, REACH - 50.0, REACH - 20.0):
        slides = tracking.away_slides(sh, REACH, 40.0)
        assert slides[0] == 0.0 and slides[-1] == pytest.approx(min(40.0, REACH - sh))
        assert np.diff(slides).max() <= 10.0 + 1e-9


def test_a_hand_cut_by_the_border_in_both_views_is_also_slid_outwards(rig: StereoRig) -> None:
    # A hand 50 mm short of the reach, high in the top rows of both images: besides the measured
    # hand, layers with the hand slid away from the shoulder, each charged its whole slide.
    settings = _track(slide_cost=0.03, reach_slack_mm=40.0, alpha_step_rad=math.radians(2.0))
    hand = _top_point(rig, 12.0)
    offset = body.shoulder_from_head(np.zeros(3), SUBJECT)
    shoulder = hand + [0.0, REACH - 50.0, 0.0]           # the arm straight up, 50 mm short
    head = shoulder - offset
    assert np.allclose(body.shoulder_from_head(head, SUBJECT), shoulder)
    assert tracking.hand_at_border(hand, rig)
    sils = {c: np.zeros((480, 640), np.uint8) for c in ("left", "right")}
    layers = tracking.frame_candidate_layers(3, 0.1, head, hand, sils, rig, SUBJECT, settings)
    out = [c for c in layers if np.linalg.norm(c.hand_mm - shoulder) > REACH - 50.0 + 1.0]
    assert len(out) >= 3
    for c in out:
        slide = np.linalg.norm(c.hand_mm - shoulder) - (REACH - 50.0)
        assert c.slide_residual_mm == pytest.approx(slide, abs=1e-6)
        assert "away from the shoulder" in c.note
        assert np.linalg.norm(c.hand_mm - shoulder) <= REACH + 1e-6
    # The same hand in the middle of the images: no such layers.
    mid = _point_at_pixel(rig, (320, 240), 1700.0)
    shift = mid - hand
    layers = tracking.frame_candidate_layers(3, 0.1, head + shift, mid, sils, rig, SUBJECT,
                                             settings)
    assert all(np.linalg.norm(c.hand_mm - (shoulder + shift)) <= REACH - 50.0 + 1e-6
               for c in layers)
