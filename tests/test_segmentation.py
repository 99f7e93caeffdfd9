"""Segmentation core: skin, blobs, predictor, background subtraction, silhouettes; the stage on
rendered sessions (distractors, acceptance figures) and its bad inputs."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import write_image

from armcap_cli import (
    blob_prediction,
    body,
    body_template,
    face_memory,
    foreground,
    pipeline,
    segmentation,
    skin_blobs,
    skin_colour,
    triangulation,
)
from armcap_cli import config as config_mod
from armcap_cli.cli import main
from armcap_cli.errors import SessionLayoutError
from armcap_cli.rig import read_rig
from armcap_cli.silhouettes import SilhouetteReader

SAMPLE = Path(__file__).resolve().parent.parent / "sample_sessions" / "s1"
SKIN_BGR = (112, 142, 203)   # r 0.44, g 0.31
SHIRT_BGR = (120, 80, 50)
WALL_BGR = (180, 175, 170)   # grey
STRIPE_BGR = (126, 132, 207)  # r 0.445, g 0.284: a sleeve's skin-coloured stripe, 0.027 off in g


@pytest.fixture(scope="module")
def settings(settings):
    """The default settings without the face-sized gate (`segment.min_face_share` 0). The scenes
    here paint faces about 80 mm across (a radius of 16-18 px at 1.8 m), 0.10-0.16 of the head's
    front, a fifth of a real face's skin: small enough to keep the geometry of hands, sleeves and
    faces easy to set up, too small for the gate.
    `test_a_head_found_afresh_must_be_the_size_of_a_face` paints real-sized ones with it on."""
    return replace(settings, segment=replace(settings.segment, min_face_share=0.0))


def _image(h: int, w: int, bgr=WALL_BGR) -> np.ndarray:
    return np.full((h, w, 3), bgr, np.uint8)


# ---------------------------------------------------------------------------- skin and blobs


def test_skin_mask_thresholds_chromaticity_and_darkness(settings) -> None:
    skin = settings.segment.skin
    img = np.array([[SKIN_BGR, WALL_BGR, (11, 14, 20), (60, 150, 200), (40, 90, 230)]],
                   np.uint8)
    # skin; grey wall; skin chromaticity but too dark; too green; too red
    assert skin_colour.skin_mask(img, skin).tolist() == [[True, False, False, False, False]]


def test_channel_by_channel_arithmetic_gives_the_whole_image_formulas_to_the_bit() -> None:
    # Chromaticity, intensity and the difference from the room are worked out one channel at a
    # time (numpy is slow over a last axis of three); they must be the numbers of the float32
    # formulas on the whole image, bit for bit, gains in B, G, R order: a centre a hundredth of
    # a pixel off moves a point in depth, and the golden trajectories with it.
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    room = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    gain = np.array([1.013, 0.987, 1.021])
    g32 = gain.astype(np.float32)
    for img in (frame, frame[3:30:2, 5:50:3], frame[5, :20][None], frame[5, :20]):
        f = img.astype(np.float32) * g32
        c = f[..., 0] + f[..., 1] + f[..., 2]
        inv = 1.0 / np.maximum(c, 1.0)
        r_, g_, c_ = skin_colour.chromaticity(img, gain)
        assert np.array_equal(r_, f[..., 2] * inv) and np.array_equal(g_, f[..., 1] * inv)
        assert np.array_equal(c_, c)
        assert np.array_equal(skin_colour.frame_intensity(img),
                              img.astype(np.float32).sum(axis=-1))
    diff = foreground.background_difference(frame, room, gain=gain)
    assert diff.dtype == np.float32
    assert np.array_equal(diff, np.abs(frame.astype(np.float32) - room.astype(np.float32) * g32
                                       ).max(axis=-1))


def test_two_cameras_of_different_white_balance_see_the_same_skin(settings) -> None:
    # The same room through two white balances (the right camera warmer, a gain per channel).
    # Unbalanced, a pale wall at the box's edge is skin in the right camera only; balanced from
    # the two backgrounds, both cameras call the wall a wall and the pale skin skin.
    skin = settings.segment.skin
    rng = np.random.default_rng(3)
    left_bg = np.repeat(np.repeat(rng.integers(40, 230, (12, 16, 3)), 8, 0), 8, 1)
    ratio = np.array([0.95, 1.0, 1.05])   # right / left, B G R
    right_bg = np.clip(left_bg * ratio, 0, 255)
    gains = skin_colour.balance_gains((left_bg.astype(np.uint8), right_bg.astype(np.uint8)),
                                       max_gain=skin.balance_max_gain)
    assert gains[0] / gains[1] == pytest.approx(ratio / ratio.mean(), abs=0.01)
    left = np.array([[(120, 145, 185), (155, 165, 200)]], np.float64)   # pale skin, wall
    right = np.clip(np.round(left * ratio), 0, 255).astype(np.uint8)
    left = left.astype(np.uint8)
    assert skin_colour.skin_mask(right, skin).tolist() == [[True, True]]
    for img, g in ((left, gains[0]), (right, gains[1])):
        assert skin_colour.skin_mask(img, skin, g).tolist() == [[True, False]]
    bgs = segmentation.prepare_backgrounds((left_bg.astype(np.uint8),
                                            right_bg.astype(np.uint8)), settings.segment)
    assert np.allclose([b.gain_bgr for b in bgs], gains)


def test_a_pale_face_at_the_box_edge_is_learnt_as_skin_and_the_wall_stays_out(settings) -> None:
    # A pale face whose pixels straddle r_min (0.40): the default box takes only part of it. The
    # box fitted to the face takes all of it; the grey wall and a pinkish wall well below r_min
    # (beyond the allowed widening) stay out, and so do the unchanged room pixels in the box.
    skin = settings.segment.skin
    rng = np.random.default_rng(5)
    bg = _image(60, 80)
    bg[:, 60:] = (150, 150, 170)                 # r 0.36: pinkish wall, below r_min - widening
    frame = bg.copy()
    red = rng.uniform(178, 192, (30, 30))        # r from ~0.39 to ~0.42 at G 150, B 125
    face = np.stack([np.full((30, 30), 125.0), np.full((30, 30), 150.0), red], axis=-1)
    frame[15:45, 20:50] = np.round(face).astype(np.uint8)
    default = skin_colour.skin_mask(frame, skin)
    assert 0.1 < default[15:45, 20:50].mean() < 0.95
    changed = foreground.background_difference(frame, bg) > settings.segment.skin_change_threshold
    box = skin_colour.face_skin_box(frame, np.ones(3), np.array([10, 10, 55, 50]), changed, skin)
    assert box is not None and box[0] < skin.r_min
    assert box[0] >= skin.r_min - skin.adapt_max_widening
    learnt = skin_colour.skin_mask(frame, skin_colour.box_settings(skin, box))
    assert learnt[15:45, 20:50].mean() > 0.98
    assert not learnt[:, 50:].any() and not learnt[:15].any()
    assert skin_colour.box_settings(skin, None) is skin


def _bgr_of(r: float, g: np.ndarray, c: float = 300.0) -> np.ndarray:
    """(..., 3) BGR pixels of chromaticity (r, g) and intensity c."""
    g = np.asarray(g, float)
    return np.stack([c * (1.0 - r - g), c * g, np.full(g.shape, c * r)], axis=-1)


def test_the_box_never_widens_onto_the_room(settings) -> None:
    # The same pale face before a wall of r 0.39, just below r_min: widening r_min for the face
    # would make the whole wall skin-coloured, and wherever the light on it changed, its specks
    # would join the face. Given the room's colours, r_min stays; the room's own skin-coloured
    # patch (a wooden panel, skin under the default box too) does not hold it back.
    skin = settings.segment.skin
    rng = np.random.default_rng(5)
    bg = _image(60, 80)
    bg[:, :] = np.round(_bgr_of(0.39, np.full((60, 80), 0.31), 400.0)).astype(np.uint8)
    frame = bg.copy()
    red = rng.uniform(178, 192, (30, 30))
    face = np.stack([np.full((30, 30), 125.0), np.full((30, 30), 150.0), red], axis=-1)
    frame[15:45, 20:50] = np.round(face).astype(np.uint8)
    changed = foreground.background_difference(frame, bg) > settings.segment.skin_change_threshold
    args = (frame, np.ones(3), np.array([10, 10, 55, 50]), changed, skin)
    assert skin_colour.face_skin_box(*args)[0] < skin.r_min          # no room given: widens
    room = skin_colour.room_colours(bg, np.ones(3), skin.min_intensity)
    assert skin_colour.face_skin_box(*args, room_rg=room)[0] == skin.r_min
    panel_room = bg.copy()
    panel_room[:, 50:] = np.round(_bgr_of(0.39, np.full((60, 30), 0.31), 400.0)).astype(np.uint8)
    panel_room[:, :50] = (180, 175, 170)   # grey wall; the pink part is 3/8 of the room
    room = skin_colour.room_colours(panel_room, np.ones(3), skin.min_intensity)
    assert skin_colour.face_skin_box(*args, room_rg=room)[0] == skin.r_min
    panel_room[:, 50:] = np.round(_bgr_of(0.45, np.full((60, 30), 0.31), 400.0)).astype(np.uint8)
    room = skin_colour.room_colours(panel_room, np.ones(3), skin.min_intensity)
    assert skin_colour.face_skin_box(*args, room_rg=room)[0] < skin.r_min


def test_the_box_never_widens_onto_the_subjects_clothes(settings) -> None:
    # A face whose shaded part lies below g_min (0.25) asks the box to widen there. A maroon shirt
    # at g 0.24 lies in that widening: with the shirt marked as clothes the edge stays, and the
    # shirt stays out of the skin mask; a grey shirt does not stop the widening.
    skin = settings.segment.skin
    rng = np.random.default_rng(8)
    bg = _image(90, 80)
    frame = bg.copy()
    frame[10:40, 25:55] = np.round(_bgr_of(0.45, rng.uniform(0.235, 0.30, (30, 30))))
    changed = np.zeros(frame.shape[:2], bool)
    changed[10:90] = True
    clothes = np.zeros_like(changed)
    clothes[45:90] = True
    bbox = np.array([20, 5, 60, 44])
    for shirt, blocks in ((_bgr_of(0.45, np.full((45, 80), 0.24)), True),
                          (np.full((45, 80, 3), (90.0, 90.0, 90.0)), False)):
        frame[45:90] = np.round(shirt)
        free = skin_colour.face_skin_box(frame, np.ones(3), bbox, changed, skin)
        guarded = skin_colour.face_skin_box(frame, np.ones(3), bbox, changed, skin, clothes)
        assert free is not None and free[2] < 0.24   # the face alone would take the shirt in
        assert guarded is not None
        if blocks:
            assert guarded[2] == skin.g_min
            learnt = skin_colour.skin_mask(frame, skin_colour.box_settings(skin, guarded))
            assert not learnt[45:].any()
            assert skin_colour.skin_mask(frame, skin_colour.box_settings(skin, free))[45:].all()
        else:
            assert guarded[2] == pytest.approx(free[2])


def test_the_box_narrows_towards_the_face_where_the_clothes_are_skin_coloured(settings) -> None:
    # A shirt with pink stripes at r 0.415-0.43, inside the default box (r_min 0.40), under a
    # face at r 0.44-0.49: r_min moves in between, the stripes leave the skin mask and the face
    # stays. A grey shirt, or no clothes known, leaves the default box as it is.
    skin = settings.segment.skin
    rng = np.random.default_rng(9)
    bg = _image(90, 80)
    frame = bg.copy()
    frame[10:40, 25:55] = np.round(_bgr_of(rng.uniform(0.44, 0.49, (30, 30)),
                                           rng.uniform(0.29, 0.32, (30, 30))))
    changed = np.zeros(frame.shape[:2], bool)
    changed[10:90] = True
    clothes = np.zeros_like(changed)
    clothes[45:90] = True
    bbox = np.array([20, 5, 60, 44])
    default = np.array([skin.r_min, skin.r_max, skin.g_min, skin.g_max])
    stripes = np.where((np.arange(80) // 8) % 2 == 0, 1.0, 0.0)[None, :] * np.ones((45, 1))
    shirt = np.where(stripes[..., None] > 0,
                     _bgr_of(rng.uniform(0.415, 0.43, (45, 80)), np.full((45, 80), 0.30)),
                     np.full((45, 80, 3), 60.0))
    frame[45:90] = np.round(shirt)
    assert skin_colour.skin_mask(frame, skin)[45:].mean() > 0.4
    box = skin_colour.face_skin_box(frame, np.ones(3), bbox, changed, skin, clothes)
    assert box is not None and 0.43 < box[0] < 0.445
    learnt = skin_colour.skin_mask(frame, skin_colour.box_settings(skin, box))
    assert learnt[45:].mean() < 0.02 and learnt[10:40, 25:55].mean() > 0.9
    assert np.allclose(skin_colour.face_skin_box(frame, np.ones(3), bbox, changed, skin),
                       default)
    frame[45:90] = 90
    assert np.allclose(skin_colour.face_skin_box(frame, np.ones(3), bbox, changed, skin,
                                                  clothes), default)


def test_the_box_narrows_no_further_than_the_clothes_need(settings) -> None:
    # The face of the test above with a shaded rim (r 0.432-0.44, 5 % of it) and stripes at
    # r 0.415-0.425. Cutting at the face's 5th percentile would take most of the rim too: the
    # face's centre moves to its lit side. The loosest cut that takes out the stripes keeps it.
    skin = settings.segment.skin
    rng = np.random.default_rng(4)
    frame = _image(90, 80)
    r_face = rng.uniform(0.44, 0.49, (30, 30))
    r_face[:, :2] = rng.uniform(0.432, 0.44, (30, 2))     # the shaded rim, at its left
    r_face[:, 2] = 0.4401
    frame[10:40, 25:55] = np.round(_bgr_of(r_face, rng.uniform(0.29, 0.32, (30, 30))))
    changed = np.zeros(frame.shape[:2], bool)
    changed[10:90] = True
    clothes = np.zeros_like(changed)
    clothes[45:90] = True
    stripes = np.where((np.arange(80) // 8) % 2 == 0, 1.0, 0.0)[None, :] * np.ones((45, 1))
    frame[45:90] = np.round(np.where(
        stripes[..., None] > 0,
        _bgr_of(rng.uniform(0.415, 0.425, (45, 80)), np.full((45, 80), 0.30)),
        np.full((45, 80, 3), 60.0)))
    box = skin_colour.face_skin_box(frame, np.ones(3), np.array([20, 5, 60, 44]), changed,
                                    skin, clothes)
    assert box is not None and 0.425 < box[0] < 0.432
    learnt = skin_colour.skin_mask(frame, skin_colour.box_settings(skin, box))
    assert learnt[45:].mean() < 0.02
    assert learnt[10:40, 25:27].mean() > 0.95 and learnt[10:40, 25:55].mean() > 0.99


def test_a_learnt_box_is_forgotten_after_frames_without_a_head(settings, rig) -> None:
    # A learnt box that let the shirt join the face loses the head; after
    # `_BOX_RESET_MISSES` frames in a row without one, the default box is back.
    bg = _image(480, 640)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), settings.segment)
    box = np.array([0.40, 0.60, 0.22, 0.36])
    state = segmentation.SegmentState(skin_boxes=(box, box))
    for k in range(segmentation._BOX_RESET_MISSES):
        assert state.skin_boxes[0] is not None
        _, state = segmentation.segment_frame(k, (bg, bg), backgrounds, rig, state,
                                              settings=settings.segment,
                                              subject=settings.subject,
                                              limits=settings.track.limits)
        assert state.headless == k + 1
    assert state.skin_boxes == (None, None)


def _disc_blobs(rig, points_mm: dict[str, list[np.ndarray]], radius_px: int = 16):
    """Per camera, SkinBlobs of skin discs drawn at the projections of the given points."""
    import cv2

    out = []
    for cam in segmentation.CAMERAS:
        mask = np.zeros((480, 640), np.uint8)
        for X in points_mm[cam]:
            u, v = rig.camera(cam).project(np.asarray(X, float)[None])[0]
            cv2.circle(mask, (int(round(u)), int(round(v))), radius_px, 1, -1)
        out.append(skin_blobs.find_blobs(mask.astype(bool), downsample=4))
    return tuple(out)


def test_a_hand_raised_above_a_hidden_face_is_not_taken_for_the_head(settings, rig) -> None:
    # The face is hidden by the arm in the right view; the hand, raised 300 mm above it, is seen
    # in both. Without a prior the hand pair is the only head pair. With the last agreed head as
    # prior, the hand is too far from it to be a head, and the left view's face, on its own,
    # gives the head: on its ray, nearest the prior.
    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [60.0, -300.0, -80.0]
    blobs = _disc_blobs(rig, {"left": [head, hand], "right": [hand]})
    fg = (np.ones((480, 640), bool), np.ones((480, 640), bool))
    windows = ((None, np.inf), (None, np.inf))
    i, j, X = segmentation._choose_head(blobs, windows, rig, fg, seg, subject)
    assert i >= 0 and j >= 0 and np.linalg.norm(X - hand) < 30.0
    prior = head + [15.0, 10.0, 40.0]   # the head moved a little since
    i, j, X = segmentation._choose_head(blobs, windows, rig, fg, seg, subject, prior)
    face = int(np.argmin(np.linalg.norm(blobs[0].centroids_px
                                        - rig.camera("left").project(head[None])[0], axis=1)))
    assert (i, j) == (face, -1)
    ray = X - rig.camera("left").centre_world_mm
    to_head = head - rig.camera("left").centre_world_mm
    assert np.linalg.norm(np.cross(ray, to_head)) / np.linalg.norm(ray) < 5.0  # on the ray
    assert np.linalg.norm(X - prior) < 45.0
    # Nothing near the prior in either view: no head at all, rather than the hand.
    blobs = _disc_blobs(rig, {"left": [hand], "right": [hand]})
    assert segmentation._choose_head(blobs, windows, rig, fg, seg, subject, prior)[:2] == (-1, -1)


def test_a_head_pair_is_gated_across_the_line_of_sight_more_tightly_than_along_it(settings, rig
                                                                                  ) -> None:
    # Hard 1806 frames 69-71: a hand raised above a face the forearm hides, 160 mm above it and
    # 190 mm nearer, lay 230-249 mm off the prior: inside the 250 mm gate, and the head it gave
    # became the next frames' prior, which followed the hand 716 mm off. The grid's centres put
    # a face's depth off by up to the whole gate, but across the line of sight to a few mm: a
    # pair is a head within 120 mm across it.
    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    fg = (np.ones((480, 640), bool), np.ones((480, 640), bool))
    windows = ((None, np.inf), (None, np.inf))
    origin = 0.5 * (rig.camera("left").centre_world_mm + rig.camera("right").centre_world_mm)
    sight = (head - origin) / np.linalg.norm(head - origin)

    def found_at(point):
        blobs = _disc_blobs(rig, {"left": [point], "right": [point]})
        return segmentation._choose_head(blobs, windows, rig, fg, seg, subject, head)[:2]

    up = np.cross(sight, [1.0, 0.0, 0.0])
    up = -up / np.linalg.norm(up) if up[1] > 0 else up / np.linalg.norm(up)   # image up
    hand = head + 160.0 * up - 180.0 * sight   # 240 mm off: inside the whole gate
    assert np.linalg.norm(hand - head) < segmentation._HEAD_GATE_MM
    assert found_at(hand) == (-1, -1)
    assert min(found_at(head - 220.0 * sight)) >= 0                # depth off by 220 mm
    assert min(found_at(head + 90.0 * up - 150.0 * sight)) >= 0    # 90 mm across, 175 in all
    assert segmentation._across_the_ray(hand[None], head, rig)[0] == pytest.approx(160.0,
                                                                                   abs=0.5)


def _camouflaged_person(settings, rig, seg):
    """A person whose shirt and sleeve differ from the grey wall by 16 grey levels in each
    channel (under the silhouette's threshold, 28, over the skin's change test's, 10), the arm
    held out straight to the side, and a face-sized skin patch put into the frames above and
    beside the head: (frames, per view (foreground, changed), head, shoulder, hand, patch)."""
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    shoulder = body.shoulder_from_head(head, settings.subject)
    hand = head + [450.0, 150.0, -150.0]
    patch = head + [-420.0, -120.0, 300.0]
    wall = _image(480, 640)
    shirt = tuple(int(c) + 16 for c in WALL_BGR)
    frames, masks = [], []
    for cam in segmentation.CAMERAS:
        camera = rig.camera(cam)
        img = wall.copy()
        img[foreground.body_part_mask(head, settings.subject, camera, (640, 480), "torso")] = shirt
        (u0, v0), (u1, v1) = camera.project(np.array([shoulder, hand]))
        cv2.line(img, (int(u0), int(v0)), (int(u1), int(v1)), shirt, 18)
        for X, size_mm in ((head, 40.0), (patch, 40.0), (hand, 25.0)):
            u, v = camera.project(X[None])[0]
            cv2.ellipse(img, (int(round(u)), int(round(v))), _seen_px(camera, X, size_mm), 0, 0,
                        360, SKIN_BGR, -1)
        diff = foreground.background_difference(img, wall, gain=np.ones(3))
        masks.append((foreground.foreground_mask(img, wall, threshold=seg.background_threshold,
                                                 closing_kernel_px=seg.closing_kernel_px,
                                                 difference=diff),
                      foreground.room_change(diff, threshold=seg.skin_change_threshold,
                                             noise_factor=seg.skin_change_noise_factor)))
        frames.append(img)
    return tuple(frames), masks, head, shoulder, hand, patch


def _segment_camouflaged(settings, rig, seg, frames):
    wall = _image(480, 640)
    backgrounds = segmentation.prepare_backgrounds((wall, wall), seg)
    return segmentation.segment_frame(0, frames, backgrounds, rig, segmentation.SegmentState(),
                                      settings=seg, subject=settings.subject,
                                      limits=settings.track.limits)[0]


def test_a_shirt_of_nearly_the_walls_colour_still_holds_up_a_head(settings, rig) -> None:
    # The silhouette's foreground misses the torso; the skin's change test sees it. The face,
    # found afresh in the first frame, stands on that torso. The patch is changed too, and skin,
    # but has no body below it.
    seg = replace(settings.segment, downsample=4)
    frames, masks, head, _shoulder, hand, patch = _camouflaged_person(settings, rig, seg)
    fg, changed = (tuple(m[k] for m in masks) for k in range(2))
    support = segmentation._torso_support(np.array([head, patch]), settings.subject, rig,
                                          changed)
    assert segmentation._torso_support(head[None], settings.subject, rig, fg)[0] \
        < seg.min_torso_support <= support[0]
    assert support[1] < 0.1
    res = _segment_camouflaged(settings, rig, seg, frames)
    assert [v.status for v in res.views] == ["ok", "ok"]
    assert np.linalg.norm(res.head_mm - head) < 20.0
    assert np.linalg.norm(res.hand_mm - hand) < 20.0


def _ellipse_blobs(rig, parts_mm: dict[str, list[tuple[np.ndarray, float, float]]]):
    """Per camera, SkinBlobs of skin ellipses (point, mm across, mm down) drawn at the points'
    projections, as large as each camera sees them there."""
    import cv2

    out = []
    for cam in segmentation.CAMERAS:
        camera, mask = rig.camera(cam), np.zeros((480, 640), np.uint8)
        for X, across_mm, down_mm in parts_mm[cam]:
            u, v = camera.project(np.asarray(X, float)[None])[0]
            axes = (_seen_px(camera, X, across_mm / 2)[0], _seen_px(camera, X, down_mm / 2)[1])
            cv2.ellipse(mask, (int(round(u)), int(round(v))), axes, 0, 0, 360, 1, -1)
        out.append(skin_blobs.find_blobs(mask.astype(bool), downsample=8))
    return tuple(out)


def test_a_head_found_afresh_must_be_the_size_of_a_face(settings, rig) -> None:
    # The scene above with a real face's skin (150 x 190 mm: 0.61 of the head cylinder's
    # 160 x 230 mm front) and a real hand's (80 x 100 mm: 0.17), under the default gate.
    seg = config_mod.load_config().settings.segment
    subject = settings.subject
    assert seg.min_face_share == pytest.approx(0.35)
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [60.0, -300.0, -80.0]
    face, palm = (head, 150.0, 190.0), (hand, 80.0, 100.0)
    fg = (np.ones((480, 640), bool), np.ones((480, 640), bool))
    windows = ((None, np.inf), (None, np.inf))
    front = 2.0 * subject.head.radii_mm[0] * subject.head.height_mm
    assert front == pytest.approx(160.0 * 230.0)

    def share(blobs, X):
        k = [skin_blobs.blob_at(b, rig.camera(cam).project(X[None])[0])
             for b, cam in zip(blobs, segmentation.CAMERAS, strict=True)]
        return face_memory.face_share(blobs[0].areas_px[k[0]], blobs[1].areas_px[k[1]], X, rig,
                                      front)

    # Both faces seen: a pair's share is its skin over the front, whatever each camera's focal
    # length (the coarse cells lose a little of the small hand's rim), and the face is the head.
    blobs = _ellipse_blobs(rig, {"left": [face, palm], "right": [face, palm]})
    assert share(blobs, head) == pytest.approx(np.pi * 75 * 95 / front, rel=0.05)
    assert share(blobs, hand) == pytest.approx(np.pi * 40 * 50 / front, rel=0.12)
    i, j, X = segmentation._choose_head(blobs, windows, rig, fg, seg, subject)
    assert i >= 0 and j >= 0 and np.linalg.norm(X - head) < 30.0
    # The arm hides the right view's face: the hand is the only pair, and no head.
    blobs = _ellipse_blobs(rig, {"left": [face, palm], "right": [palm]})
    assert segmentation._choose_head(blobs, windows, rig, fg, seg, subject)[:2] == (-1, -1)
    # Without the gate it is the head (as in the scene above), and so it is with a prior near
    # it: the gate is for a head found afresh only.
    off = replace(seg, min_face_share=0.0)
    X = segmentation._choose_head(blobs, windows, rig, fg, off, subject)[2]
    assert np.linalg.norm(X - hand) < 30.0
    X = segmentation._choose_head(blobs, windows, rig, fg, seg, subject, hand + 20.0)[2]
    assert np.linalg.norm(X - hand) < 30.0
    # A face half hidden in both views (0.3) is no head found afresh either; one a third
    # with a third less skin (0.41) is.
    for scale, found in ((0.7, False), (0.82, True)):
        small = (head, 150.0 * scale, 190.0 * scale)
        blobs = _ellipse_blobs(rig, {"left": [small, palm], "right": [small, palm]})
        i, j, X = segmentation._choose_head(blobs, windows, rig, fg, seg, subject)
        assert (i >= 0 and np.linalg.norm(X - head) < 30.0) if found else i < 0


def _seen_px(camera, point_mm, size_mm: float) -> tuple[int, int]:
    """(across, down) px that `size_mm` at `point_mm` spans in `camera`'s image."""
    z = camera.depth_mm(np.asarray(point_mm, float))
    return tuple(int(round(size_mm * f / z)) for f in (camera.K[0, 0], camera.K[1, 1]))


def _sleeve_over_face(image, camera, head_mm, offset: float, *, side: int = 1,
                      half_height_px: int = 25) -> None:
    """Draw a sleeve, 40 px wide in the shirt's colour, over the face's right (`side` 1) or left
    (-1) side, from `offset` of the face's seen half-width (40 mm) off its centre outwards."""
    import cv2

    u, v = camera.project(np.asarray(head_mm, float)[None])[0]
    x = int(round(u + side * offset * _seen_px(camera, head_mm, 40.0)[0]))
    cv2.rectangle(image, (x, int(v) - half_height_px), (x + side * 40, int(v) + half_height_px),
                  SHIRT_BGR, -1)


def _segment_person(rig, settings, head_mm, hand_mm, frames: int, dress, *, arm_test=True,
                    face_mm: float = 40.0):
    """Segment `frames` frames of `_person_frames` (the face `face_mm` across, as each view sees
    it) at downsample 4, `dress(k, images)` drawing on frame k's images first: the results
    and the last state. `hand_mm` may be a function of the frame. Without `arm_test` no joint
    limits are given, and a hand no legal left arm reaches is still a hand."""
    bg = _image(480, 640)
    seg = replace(settings.segment, downsample=4)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), seg)
    state, results = segmentation.SegmentState(), []
    for k in range(frames):
        images = _person_frames(rig, settings, head_mm,
                                hand_mm(k) if callable(hand_mm) else hand_mm, face_mm=face_mm)
        dress(k, images)
        res, state = segmentation.segment_frame(k, images, backgrounds, rig, state,
                                                settings=seg, subject=settings.subject,
                                                limits=settings.track.limits if arm_test else None)
        results.append(res)
    return results, state


def _person_frames(rig, settings, head_mm, hand_mm, *, faces=(True, True), face_mm=None):
    """Per camera a frame of a grey room with a shirt where the body model puts the torso, a
    skin disc where the face is (where `faces` says it is seen) and one where the hand is:
    18 px across each, or the face `face_mm` across as each camera sees it at its depth."""
    import cv2

    frames = []
    for c, cam in enumerate(segmentation.CAMERAS):
        camera = rig.camera(cam)
        img = _image(480, 640)
        torso = foreground.body_part_mask(head_mm, settings.subject, camera, (640, 480),
                                            "torso")
        img[torso] = SHIRT_BGR
        face_px = (18, 18) if face_mm is None else _seen_px(camera, head_mm, face_mm)
        for X, seen, axes in ((head_mm, faces[c], face_px), (hand_mm, True, (18, 18))):
            u, v = camera.project(np.asarray(X, float)[None])[0]
            colour = SKIN_BGR if seen else SHIRT_BGR   # hidden: the sleeve is over it
            cv2.ellipse(img, (int(round(u)), int(round(v))), axes, 0, 0, 360, colour, -1)
        frames.append(img)
    return tuple(frames)


def test_a_head_seen_in_one_view_stays_the_head_before_the_views_ever_agree(settings, rig
                                                                             ) -> None:
    # A session that starts with the hand raised above the head, the forearm over the face in
    # the right view: no agreed head exists yet to be a prior. The head pair of the first
    # frame is. As the right view's search window grows, the hand pair (head-shaped, on the
    # torso) falls into it; the hand moved 300 mm from the head and is not taken for it. The
    # left view's face alone gives the head, on its ray through the refined centre: the right
    # view's head is that point's projection, so the pair triangulates back onto it (a coarse
    # centre there made the head drift 70 mm in depth over six frames).
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [60.0, -300.0, -80.0]
    bg = _image(480, 640)
    seg = replace(settings.segment, downsample=4)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), seg)
    state = segmentation.SegmentState()
    run = []
    for k in range(6):
        frames = _person_frames(rig, settings, head, hand, faces=(True, k == 0))
        res, state = segmentation.segment_frame(k, frames, backgrounds, rig, state,
                                                settings=seg, subject=settings.subject,
                                                limits=settings.track.limits)
        run.append(res)
    assert np.linalg.norm(run[0].head_mm - head) < 20.0
    assert run[-1].windows[1][0][1] > 100.0   # the right view's window has grown past the hand
    for res in run[1:]:
        assert res.views[0].head_blob >= 0 and res.views[1].head_blob == -1
        assert np.linalg.norm(res.head_mm - run[0].head_mm) < 2.0
        tri = triangulation.triangulate(res.views[0].head_px[None], res.views[1].head_px[None],
                                        rig, refine=False)
        assert np.linalg.norm(tri.points_mm[0] - res.head_mm) < 1.0
        assert np.linalg.norm(res.hand_mm - hand) < 30.0


def test_the_head_is_held_where_both_faces_are_partly_hidden_soon_after_the_start(
        settings, rig) -> None:
    # Hard 1615: the views agree on the face in frames 0-6 only (too few for a settled prior);
    # then the arm slides over the face's side in both views, by more in the right (to 0.84
    # and 0.65 of the usual areas). Both faces are off their usual areas, so neither view can
    # lend its ray, and they do not match each other; each blob's centre moves away from the
    # arm by a different amount, and the pair's depth with them (the head drifted 150 mm in 20
    # frames; 37 mm here). The head is held at the last agreed head.
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -150.0]

    def sleeve(k, images):
        for c, cover in enumerate((0.4, 0.75) if k >= 7 else ()):   # over the face's right
            _sleeve_over_face(images[c], rig.camera(segmentation.CAMERAS[c]), head, 1.0 - cover,
                              half_height_px=20)

    results, state = _segment_person(rig, settings, head, hand, 10, sleeve)
    for k, res in enumerate(results):
        assert res.views[0].head_blob >= 0 and res.views[1].head_blob >= 0
        assert np.linalg.norm(res.head_mm - head) < 10.0, k
    assert state.agreed_frame == 6 and [len(h) for h in state.head_areas] == [7, 7]


@pytest.mark.parametrize("side", [1, -1])
def test_a_face_the_arm_hides_a_side_of_before_the_views_ever_agree_keeps_its_centre(
        settings, rig, side: int) -> None:
    # Standard 1502 starts with the raised arm over the right side of the right view's face:
    # the views never agree, so no agreed head lends its depth, and the face's centroid lies
    # off towards its free side (8 px; the head 150 mm short for 25 frames). The hand is a blob
    # of its own in both views, so neither face has taken it in: the smaller face is the hidden
    # one, on the side towards the hand, and its centre lies the whole view's offset from the
    # free edge beyond that edge. The same mirrored: the hand and the sleeve on the left.
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [side * 250.0, -250.0, -150.0]    # raised, beside the face in both images

    def sleeve(k, images):
        _sleeve_over_face(images[1], rig.camera("right"), head, 0.45, side=side)

    # Mirrored, the left hand raised beside the face's far side is where no legal left arm
    # reaches (stretched across, it would pass through the head and break Table 1), so no hand
    # to the arm test; that test is not what this one is about.
    results, state = _segment_person(rig, settings, head, hand, 6, sleeve, arm_test=side > 0)
    for k, res in enumerate(results):
        assert res.views[0].hand_blob >= 0 and res.views[1].hand_blob >= 0, k
        assert np.linalg.norm(res.head_mm - head) < 10.0, (k, res.head_mm - head)
    assert state.agreed_frame < 0


def test_a_head_pair_that_disagrees_is_no_prior_for_the_frames_after_it(settings, rig
                                                                        ) -> None:
    # Easy 1776: the raised arm hides a side of the right view's face from the start, so the
    # views never agree. Then it slides down over the face: in frame 14 the right view's face is
    # a third of itself, its centre 6 px high, and the pair reprojects 5 px apart (marked
    # `high_reproj`) and lies 97 mm short. From frame 15 the right view has no face and the head
    # is taken on the left view's ray at its point nearest the last head: that pair, so the
    # head stayed 98 mm short for 25 frames, and the shoulder and elbow with it. A pair that
    # disagrees by more than 4 px (`triangulate.max_reproj_px`) is not the last head.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, -250.0, -150.0]    # raised, beside the face in both images
    camera = rig.camera("right")
    u, v = camera.project(head[None])[0]
    half_w, half_h = _seen_px(camera, head, 60.0)

    def dress(k, images):
        _sleeve_over_face(images[1], camera, head, 0.8)
        if k >= 5:      # the face's lower part (frame 5), then all of it, under the sleeve
            top = int(v) if k == 5 else int(v) - 2 * half_h
            cv2.rectangle(images[1], (int(u) - 2 * half_w, top),
                          (int(u) + 2 * half_w, int(v) + 2 * half_h), SHIRT_BGR, -1)

    results, state = _segment_person(rig, settings, head, hand, 9, dress, face_mm=60.0)
    tri = triangulation.triangulate(results[5].views[0].head_px[None],
                                    results[5].views[1].head_px[None], rig, refine=False)
    assert tri.reproj_px[0] > settings.triangulate.max_reproj_px    # the scene is easy 1776's
    for k, res in enumerate(results):
        if k != 5:
            assert np.linalg.norm(res.head_mm - head) < 10.0, (k, res.head_mm - head)
    assert all(res.views[1].head_blob == -1 for res in results[6:])
    assert state.agreed_frame < 0


def test_a_hand_that_joins_both_faces_before_the_views_ever_agree_leaves_the_head_held(
        settings, rig) -> None:
    # Hard 1618: the arm hides a side of the right view's face, so the views never agree; the
    # hand, apart from the faces at first, comes onto the face in both views. The two merged
    # blobs grew by 1.7x and 1.9x, their pair lay 90 mm short (a hand before the face is
    # nearer), and they even agreed. Both faces grown since the hand was last apart: the head
    # is held where it was then, and they do not agree (here 69 mm off without the hold).
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    on_face = head + [30.0, 40.0, -60.0]

    def hand(k):
        return head + [250.0, -250.0, -150.0] if k < 4 else on_face

    def dress(k, images):
        _sleeve_over_face(images[1], rig.camera("right"), head, 0.45)
        for c, cam in enumerate(segmentation.CAMERAS if k >= 4 else ()):
            cam_ = rig.camera(cam)
            uv = cam_.project(on_face[None])[0]
            cv2.ellipse(images[c], (int(round(uv[0])), int(round(uv[1]))),
                        _seen_px(cam_, on_face, 30.0), 0, 0, 360, SKIN_BGR, -1)

    results, state = _segment_person(rig, settings, head, hand, 10, dress)
    for k, res in enumerate(results):
        assert np.linalg.norm(res.head_mm - head) < 15.0, (k, res.head_mm - head)
    assert state.agreed_frame < 0


def _hand_onto_one_face(rig, settings, frames: int):
    """Hard 1618's start: the arm hides a side of the right view's face, so the views never
    agree; the hand, apart from the faces in frames 0-3, then lies on the right view's face
    (below it, touching it) and beside the left's, apart from it. The results, the last state,
    the head and the hand's point per frame."""
    from armcap_cli.face_memory import point_on_ray_near

    head = np.array([0.0, -150.0, 1800.0])
    right = rig.camera("right")
    on_face = point_on_ray_near(right, right.project(head[None])[0] + [-5.0, 25.0],
                                head + [0.0, 0.0, -500.0])

    def hand(k):
        return head + [250.0, -250.0, -150.0] if k < 4 else on_face

    def dress(k, images):
        _sleeve_over_face(images[1], right, head, 0.45)

    results, state = _segment_person(rig, settings, head, hand, frames, dress)
    return results, state, head, hand


def test_a_hand_that_joins_one_face_before_the_views_ever_agree_leaves_the_other_s_ray(
        settings, rig) -> None:
    # Hard 1618: the pair of a whole face and a merged one was 237-265 mm too deep for 11
    # frames (the merged blob's centre moved towards the hand; here 107 mm off). Only the right
    # face has grown since the hand was apart: the head lies on the left view's ray, at the
    # depth it had then.
    results, state, head, _ = _hand_onto_one_face(rig, settings, 10)
    for k, res in enumerate(results):
        assert np.linalg.norm(res.head_mm - head) < 15.0, (k, res.head_mm - head)
    assert state.agreed_frame < 0


def test_a_hand_on_one_face_before_the_views_ever_agree_is_split_off_by_its_shape_then(
        settings, rig) -> None:
    # Hard 1618 again: with no face shape remembered (the views never agreed) and the body
    # template learning the face with the hand on it, the hand on the right view's face was
    # never split off (frames 17-28 missed or 90-153 mm off). The faces' shapes where the hand
    # was a blob of its own in both views, taken out at the last head seen, leave it.
    results, _, _, hand = _hand_onto_one_face(rig, settings, 16)
    for k, res in enumerate(results[8:], start=8):
        assert res.views[1].hand_blob >= 0, k
        assert np.linalg.norm(res.hand_mm - hand(k)) < 25.0, (k, res.hand_mm - hand(k))


def test_the_pieces_of_a_hand_are_tried_only_where_it_is_a_blob_of_its_own(settings, rig,
                                                                           monkeypatch) -> None:
    # A hand split off the face is left whole: the split's pieces can agree with the other view
    # and lie along the epipolar line (hard 1682 frame 119, 28-74 mm off). Frames 0-3 of the
    # scene above have the hand apart from both faces, frames 8-15 split off the right one.
    frame, tried = [-1], []
    real_frame, real_pieces = segmentation.segment_frame, segmentation._agreeing_pieces

    def counted(k, *args, **kwargs):
        frame[0] = k
        return real_frame(k, *args, **kwargs)

    def spied(hands, rig_):
        tried.append(frame[0])
        return real_pieces(hands, rig_)

    monkeypatch.setattr(segmentation, "segment_frame", counted)
    monkeypatch.setattr(segmentation, "_agreeing_pieces", spied)
    results, _, _, _ = _hand_onto_one_face(rig, settings, 16)
    assert all(min(v.hand_blob for v in results[k].views) >= 0 for k in range(4))
    assert set(range(4)) <= set(tried)
    assert all(results[k].views[1].hand_blob >= 0 for k in range(8, 16))
    assert not set(tried) & set(range(8, 16))


def test_whole_faces_off_the_usual_areas_of_a_merged_face_are_not_held(settings, rig) -> None:
    # Hard 1618: the hand lies on the face in both views in the first agreed frames, so the
    # usual areas and the agreed head are the merged blob's; then the hand leaves. Both whole
    # faces are far off those areas, but they match each other: they are whole, and the head
    # is theirs (held at the merged head, it was 90 mm off for 26 frames).
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -150.0]
    on_face = head + [45.0, 40.0, -40.0]

    def hand_on_face(k, images):
        for c, cam in enumerate(segmentation.CAMERAS if k < 6 else ()):
            camera = rig.camera(cam)
            u, v = camera.project(on_face[None])[0]
            cv2.ellipse(images[c], (int(round(u)), int(round(v))),
                        _seen_px(camera, on_face, 30.0), 0, 0, 360, SKIN_BGR, -1)

    results, state = _segment_person(rig, settings, head, hand, 10, hand_on_face)
    for k, res in enumerate(results):
        error = np.linalg.norm(res.head_mm - head)
        assert error > 15.0 if k < 6 else error < 5.0, (k, error)
    assert state.agreed_frame == 5


def test_whole_faces_that_match_are_not_re_centred_by_a_merged_face_s_usual_area(settings, rig
                                                                                ) -> None:
    # Hard 1676: the session starts with the hand on the face in the right view, one blob
    # 10 % larger than the face, and the views agree on it for three frames: the usual areas
    # and the agreed head are the merged blob's (26 mm off). Then the hand leaves. The right
    # face is 10 % under its usual area, the left is at its own: one view's face looks half
    # hidden, and its centre was taken from the left view's ray at the agreed head's depth,
    # 26 mm off for as long as the prior stayed (70 mm for 20 frames in hard 1676). The two
    # whole faces match each other: before the prior is settled, that is the head.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -150.0]
    on_face = head + [30.0, 0.0, -30.0]

    def hand_on_face(k, images):
        if k < 3:
            camera = rig.camera("right")
            u, v = camera.project(on_face[None])[0]
            cv2.ellipse(images[1], (int(round(u)), int(round(v))),
                        _seen_px(camera, on_face, 24.0), 0, 0, 360, SKIN_BGR, -1)

    results, state = _segment_person(rig, settings, head, hand, 8, hand_on_face)
    for k, res in enumerate(results):
        error = np.linalg.norm(res.head_mm - head)
        assert error > 15.0 if k < 3 else error < 5.0, (k, error)
    assert state.agreed_frame == 2   # the whole faces are off the usual areas still


def test_a_face_merged_with_the_hand_in_one_view_is_not_taken_for_the_hand(settings, rig
                                                                          ) -> None:
    # Hard 1618: a hand 500 mm before the face comes towards it from the side. In the right
    # view it meets the face on the same image row and the two are one blob; in the left view
    # it is still apart. The merged blob pairs with neither view's face (its centre makes the
    # pair 300 mm deep), so the head is the left face alone, and the merged blob was free to
    # pair with the left view's hand: its centre on the hand's epipolar line, the "hand" 105-121
    # mm off in depth. The blob over the head's projection is that view's face: no hand. Once
    # the body templates have learnt the face, taking it out leaves the hand.
    from armcap_cli.face_memory import point_on_ray_near

    head = np.array([0.0, -150.0, 1800.0])
    right = rig.camera("right")
    merged = point_on_ray_near(right, right.project(head[None])[0] + [30.0, 0.0],
                               head + [0.0, 0.0, -500.0])

    def hand(k):
        return merged + [max(0, 10 - k) * 10.0, 0.0, 0.0]

    results, _ = _segment_person(rig, settings, head, hand, 16, lambda k, images: None)
    for k, res in enumerate(results):
        assert np.linalg.norm(res.head_mm - head) < 5.0, k
        merged_blob = res.views[1].head_blob < 0
        assert merged_blob == (k >= 9), k
        if merged_blob and res.views[1].hand_blob >= 0:
            assert np.linalg.norm(res.hand_mm - hand(k)) < 15.0, k
    assert all(res.views[1].hand_blob >= 0 for res in results[13:])


def _shirted_room(camera, head_mm, settings) -> np.ndarray:
    """The grey room with a shirt where the body model puts the torso, as `camera` sees it."""
    img = _image(480, 640)
    img[foreground.body_part_mask(head_mm, settings.subject, camera, (640, 480), "torso")] = \
        SHIRT_BGR
    return img


def _paint_face(img: np.ndarray, camera, head_mm: np.ndarray, *, radius_px: int = 18) -> None:
    """A face: a disc of skin where `camera` sees the head point."""
    import cv2

    cv2.circle(img, tuple(int(round(t)) for t in camera.project(head_mm[None])[0]), radius_px,
               SKIN_BGR, -1)


def _painted_rooms(rig, head_mm, settings, paint) -> tuple[list[np.ndarray], list]:
    """Per camera the shirted room with `paint(image, camera)` drawn into it, and what `paint`
    returned (the shapes it drew)."""
    frames, drawn = [], []
    for cam in segmentation.CAMERAS:
        camera = rig.camera(cam)
        img = _shirted_room(camera, head_mm, settings)
        drawn.append(paint(img, camera))
        frames.append(img)
    return frames, drawn


def _segment_first_frame(frames, rig, settings) -> segmentation.FrameSegmentation:
    """`segment_frame` on frame 0 of a session with the plain grey room as its background."""
    bg = _image(480, 640)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), settings.segment)
    res, _ = segmentation.segment_frame(0, tuple(frames), backgrounds, rig,
                                        segmentation.SegmentState(), settings=settings.segment,
                                        subject=settings.subject,
                                        limits=settings.track.limits)
    return res


def test_with_no_face_in_either_view_a_hand_twice_its_usual_size_is_none(settings, rig
                                                                          ) -> None:
    # Hard 1694 frames 34-35: no face found in either view, the "hand" in one view the face and
    # the hand in one blob, over twice the hand's usual area, and the pair's point between
    # them. A hand of its usual area is still the hand; so is the big one while a face is seen.
    import cv2


    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 150.0, -100.0]
    bg = _image(480, 640)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), settings.segment)

    def paint_with(face: bool):
        def paint(img, camera):
            if face:
                _paint_face(img, camera, head)
            u, v = camera.project(hand[None])[0]
            mask = np.zeros((480, 640), np.uint8)
            cv2.circle(mask, (int(u), int(v)), 16, 1, -1)
            img[mask > 0] = SKIN_BGR
            return int(mask.sum())
        return paint

    def hand_found(face: bool, usual_px: float, tracked: bool = False) -> bool:
        frames, areas = _painted_rooms(rig, head, settings, paint_with(face))
        # The head was found in the last frame; the hand's last five areas were `usual_px`.
        state = replace(segmentation.SegmentState(), head_mm=head, head_frame=2,
                        hand_areas=((usual_px,) * 5, (usual_px,) * 5))
        if tracked:   # and the hand's windows on it, with the arm test
            state = replace(state, hand=tuple(
                blob_prediction.Track2D((2,), (tuple(rig.camera(cam).project(hand[None])[0]),))
                for cam in segmentation.CAMERAS))
        res, _ = segmentation.segment_frame(3, tuple(frames), backgrounds, rig, state,
                                            settings=settings.segment,
                                            subject=settings.subject,
                                            limits=settings.track.limits if tracked else None)
        assert (min(v.head_blob for v in res.views) >= 0) == face
        return all(v.hand_blob >= 0 for v in res.views)

    area = np.pi * 16 ** 2   # about 800 px in each view
    assert hand_found(False, area)
    assert not hand_found(False, area / 2.5)
    assert hand_found(True, area / 2.5)
    # Nor does the search with one view's window kept (`_one_window_hand`) bring it back
    # (hard 1784 frame 30 at 8: 346 mm off, at the face).
    assert hand_found(False, area, tracked=True)
    assert not hand_found(False, area / 2.5, tracked=True)


def test_a_part_in_detached_pieces_is_split_largest_first() -> None:
    # Two discs a few px apart, as the subject's two hands can be, the smaller one first in
    # raster order: two pieces, the larger first, that together are the part. One disc is the
    # part itself; so are two squares that touch only at a corner (8-connected).
    h, w = 90, 120
    small, big = _ellipse(h, w, (40, 18), (10, 10)), _ellipse(h, w, (40, 50), (14, 14))
    assert not (big & small).any() and not (np.roll(big, -2, axis=0) & small).any()
    part = _part_of(big | small)
    split = skin_blobs.pieces(part)
    assert [p.area_px for p in split] == [big.sum(), small.sum()]
    assert split[0].uv_px == pytest.approx(_part_of(big).uv_px)
    assert split[1].extent_px.tolist() == _part_of(small).extent_px.tolist()
    whole = _part_of(big)
    assert skin_blobs.pieces(whole) == [whole]
    assert skin_blobs.thickest_piece(whole) is whole
    corners = np.zeros((h, w), bool)
    corners[10:13, 10:13] = corners[13:16, 13:16] = True
    touching = _part_of(corners)
    assert skin_blobs.pieces(touching) == [touching]


def test_a_part_cut_at_its_neck_keeps_its_thickest_piece() -> None:
    # Two discs joined by a bar 6 px thick (two hands that touch): one 8-connected piece. Cut
    # where a disc of half the big one's inscribed radius does not fit, the big disc remains,
    # with no more of the bar than lies within that radius of it and none of the small disc.
    h, w = 100, 120
    big, small = _ellipse(h, w, (40, 30), (20, 20)), _ellipse(h, w, (40, 78), (12, 12))
    bar = np.zeros((h, w), bool)
    bar[45:70, 37:43] = True
    part = _part_of(big | small | bar)
    assert len(skin_blobs.pieces(part)) == 1
    cut = skin_blobs.thickest_piece(part)
    mask = np.zeros((h, w), bool)
    mask[cut.ys, cut.xs] = True
    assert (mask & big).sum() == big.sum() and not (mask & small).any()
    assert (mask & bar & ~big).sum() <= 6 * 3
    assert cut.uv_px == pytest.approx(_part_of(big).uv_px, abs=1.0)
    # An ellipse as long as the two, with no neck, is not cut.
    long = _part_of(_ellipse(h, w, (40, 50), (20, 40)))
    assert skin_blobs.thickest_piece(long) is long
    # A part that fills its box (the disc must not fit by reaching beyond it): a square loses
    # only the corners the disc does not reach; a 2 x 2 one is whole.
    square = np.zeros((h, w), bool)
    square[20:60, 30:70] = True
    trimmed = skin_blobs.thickest_piece(_part_of(square))
    assert 0.95 * square.sum() < trimmed.area_px < square.sum()
    assert trimmed.uv_px == pytest.approx(_part_of(square).uv_px, abs=0.01)
    tiny = np.zeros((h, w), bool)
    tiny[5:7, 5:7] = True
    assert skin_blobs.thickest_piece(_part_of(tiny)).area_px == 4


def _disc_part(camera, X: np.ndarray, radius_px: int, shift_px=(0, 0)) -> np.ndarray:
    """(480, 640) bool: a disc where `camera` sees X, moved by `shift_px`."""
    import cv2

    u, v = camera.project(np.asarray(X, float)[None])[0] + shift_px
    img = np.zeros((480, 640), np.uint8)
    cv2.circle(img, (int(round(u)), int(round(v))), radius_px, 1, -1)
    return img.astype(bool)


def test_a_hand_joined_by_a_detached_piece_in_one_view_keeps_the_piece_that_agrees(rig
                                                                                   ) -> None:
    # Easy 1698 at 8, frames 90-104: the right view's hand 2 px from the subject's other hand,
    # one coarse blob; the centre of mass of both lies 8 px below the hand's, off the epipolar
    # line (4.4-4.8 px of reprojection error). Its largest piece agrees with the left view.
    hand = np.array([150.0, 100.0, 1300.0])
    left, right = rig.camera("left"), rig.camera("right")
    hand_l, hand_r = _disc_part(left, hand, 24), _disc_part(right, hand, 24)
    other = _disc_part(right, hand, 12, (0, 38))
    assert not (hand_r & other).any()
    whole = (_part_of(hand_l), _part_of(hand_r | other))
    chosen = segmentation._agreeing_pieces(whole, rig)
    assert chosen[0] is whole[0]
    assert chosen[1].area_px == hand_r.sum()
    assert chosen[1].uv_px == pytest.approx(right.project(hand[None])[0], abs=0.5)
    # The left view's hand so joined (4 px apart), the right's whole: the left view's piece.
    other_l = _disc_part(left, hand, 12, (0, 40))
    chosen = segmentation._agreeing_pieces((_part_of(hand_l | other_l), _part_of(hand_r)), rig)
    assert chosen[0].area_px == hand_l.sum() and chosen[1].area_px == hand_r.sum()
    # Where the whole pair agrees, the whole stays: a speck beside the hand moves its centre
    # less than the limit, and the same piece below the hand in both views moves both alike.
    beside = _disc_part(right, hand, 3, (0, 30))
    near = (_part_of(hand_l), _part_of(hand_r | beside))
    assert segmentation._agreeing_pieces(near, rig) == near
    both = (_part_of(hand_l | other_l), whole[1])
    assert segmentation._agreeing_pieces(both, rig) == both
    # So it does where even the best pair of pieces is more than `_PIECE_AGREES_PX` off (the
    # left view's hand 3 px above where the right's puts it).
    high = (_part_of(_disc_part(left, hand, 24, (0, -3))), whole[1])
    assert segmentation._pair_reproj_px([(high[0], _part_of(hand_r))], rig)[0] > 1.0
    assert segmentation._agreeing_pieces(high, rig) == high
    # Touching the hand, joined by a neck a fifth as thick as it: the same.
    neck = _disc_part(right, hand, 3, (0, 26)) | _disc_part(right, hand, 3, (0, 29))
    touching = (_part_of(hand_l), _part_of(hand_r | neck | other))
    chosen = segmentation._agreeing_pieces(touching, rig)
    assert chosen[1].area_px < hand_r.sum() + neck.sum()
    assert chosen[1].uv_px == pytest.approx(right.project(hand[None])[0], abs=0.5)
    # A largest piece that holds less than half of the part is no hand.
    torn = (_part_of(hand_l), _part_of(_disc_part(right, hand, 12) | _disc_part(right, hand, 12,
                                                                                (0, 30))))
    assert segmentation._agreeing_pieces(torn, rig) == torn


def test_a_second_hand_beside_the_hand_in_one_view_does_not_move_it(settings, rig) -> None:
    # The same at segment_frame's level, at downsample 8: in the right view a smaller skin disc
    # (the other hand) lies 2 px below the hand, and the grid's cells join them into one blob.
    # The hand's centre there is its own disc's, and the pair triangulates to the hand.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -500.0]
    seg = replace(settings.segment, downsample=8)

    def paint(img, camera):
        _paint_face(img, camera, head)
        u, v = (int(round(t)) for t in camera.project(hand[None])[0])
        cv2.circle(img, (u, v), 16, SKIN_BGR, -1)
        if camera.K[0, 0] == rig.K_right[0, 0]:
            cv2.circle(img, (u - 4, v + 16 + 3 + 9), 9, SKIN_BGR, -1)
        return camera.project(hand[None])[0]

    frames, seen = _painted_rooms(rig, head, settings, paint)
    res = _segment_first_frame(frames, rig, replace(settings, segment=seg))
    assert min(v.hand_blob for v in res.views) >= 0
    assert res.views[1].hand_area_px < 1.1 * np.pi * 16 ** 2
    assert res.views[1].hand_px == pytest.approx(seen[1], abs=0.6)
    assert np.linalg.norm(res.hand_mm - hand) < 8.0


def test_the_face_is_followed_beyond_its_cells_and_the_hand_not_into_a_strip(settings, rig
                                                                              ) -> None:
    # A face and a hand, each with a 6 px strip of its skin 22 px long below it: too thin for
    # the coarse grid (the opening drops it), so past the blob's ring of empty cells only
    # following the blob's skin brings it in. A face's pixels beyond its cells are its own (a
    # corner or a chin the opening took: easy 1101's head was 19 mm off without them); what
    # joins a hand there is as often a shirt's skin-coloured stripe, thinner than the hand.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 150.0, -100.0]

    def paint(img, camera):
        shape = []
        for X in (head, hand):
            u, v = (int(round(t)) for t in camera.project(X[None])[0])
            mask = np.zeros((480, 640), np.uint8)
            cv2.circle(mask, (u, v), 18, 1, -1)
            mask[v + 10:v + 40, u - 3:u + 3] = 1
            img[mask > 0] = SKIN_BGR
            shape.append(mask > 0)
        return shape

    frames, shapes = _painted_rooms(rig, head, settings, paint)
    res = _segment_first_frame(frames, rig, settings)
    for c in range(2):
        face, hand_shape = shapes[c]
        ys, xs = np.nonzero(face)
        assert res.views[c].head_area_px == face.sum()
        assert res.views[c].head_px == pytest.approx([xs.mean(), ys.mean()])
        assert res.views[c].hand_area_px < hand_shape.sum() - 6 * 5


def test_a_thin_hands_tapered_ends_the_grid_drops_are_followed(settings, rig) -> None:
    # A hand seen edge-on, 24 px thick and 96 px long, held out beside the body: at downsample 8
    # its cells towards either end are less than half skin and the grid's opening keeps only
    # its middle. Its ends are as thick as half the hand, so following the blob's skin brings
    # them back and the centre is the hand's; without them it moves to wherever the grid cut.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [420.0, 160.0, -80.0]

    def paint(img, camera):
        _paint_face(img, camera, head)
        u, v = camera.project(hand[None])[0]
        mask = np.zeros((480, 640), np.uint8)
        # Off the grid: the cut falls at a different place along the hand in each view.
        cv2.ellipse(mask, (int(round(u)) + 3, int(round(v)) + 5), (48, 12), 4.0, 0, 360, 1, -1)
        img[mask > 0] = SKIN_BGR
        return mask > 0

    frames, shapes = _painted_rooms(rig, head, settings, paint)
    res = _segment_first_frame(frames, rig, settings)
    for c in range(2):
        ys, xs = np.nonzero(shapes[c])
        assert res.views[c].hand_blob >= 0
        assert res.views[c].hand_area_px > 0.97 * xs.size
        assert res.views[c].hand_px == pytest.approx([xs.mean(), ys.mean()], abs=0.3)


@pytest.mark.parametrize("downsample", [1, 4, 8])
def test_a_skin_coloured_stripe_up_the_sleeve_is_no_part_of_the_hand(settings, rig,
                                                                      downsample: int) -> None:
    # A shirt's skin-coloured stripe, 9 px wide, runs from the hand 120 px up the sleeve in the
    # right view only (easy 1634). At downsample 4 and 1 it survives the grid's opening and
    # joins the hand into an arm-shaped blob, too long for a hand or with its centre up the
    # sleeve (80 % of the hands found at 4, 35 % at 1); it is split off, and the hand's centre
    # and area are the disc's in both views. At 8 the stripe's first cell lies in the hand's
    # ring and is cut there, all but its root (a quarter of the hand's radius): 0.7 px.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [300.0, 260.0, -100.0]
    discs = []

    def paint(img, camera):
        _paint_face(img, camera, head, radius_px=20)
        u, v = (int(round(t)) for t in camera.project(hand[None])[0])
        disc = np.zeros((480, 640), np.uint8)
        cv2.circle(disc, (u, v), 18, 1, -1)
        if len(discs) == 1:                    # the right view
            cv2.line(img, (u, v), (u - 35, v - 115), STRIPE_BGR, 9)
        img[disc > 0] = SKIN_BGR
        discs.append(disc > 0)

    frames, _ = _painted_rooms(rig, head, settings, paint)
    seg = replace(settings.segment, downsample=downsample)
    res = _segment_first_frame(frames, rig, replace(settings, segment=seg))
    for c in range(2):
        ys, xs = np.nonzero(discs[c])
        assert res.views[c].hand_blob >= 0, c
        assert abs(res.views[c].hand_area_px - xs.size) <= 0.05 * xs.size, c
        assert res.views[c].hand_px == pytest.approx([xs.mean(), ys.mean()],
                                                     abs=0.6 if downsample < 8 else 1.0), c


def _learnt_face(rig, settings, head, rng):
    """Per camera an image of a shaded face with eyes at `head` on the grey room, its head
    point's pixel and the face's mask, and the body templates that have learnt it."""
    import cv2

    seg, subject = settings.segment, settings.subject
    bg = _image(480, 640)
    faces, anchors, masks = [], [], []
    for cam in segmentation.CAMERAS:
        camera = rig.camera(cam)
        u, v = camera.project(head[None])[0]
        img = bg.astype(np.float32)
        face = np.zeros((480, 640), np.uint8)
        cv2.ellipse(face, (int(u), int(v)), (26, 34), 0, 0, 360, 1, -1)
        shade = 0.85 + 0.3 * (np.arange(640)[None, :] - (u - 26)) / 52.0   # lit from one side
        img[face > 0] = (np.array(SKIN_BGR, np.float32) * shade[..., None]
                         * np.ones((480, 1, 1)))[face > 0]
        for dx in (-10, 10):   # the eyes
            cv2.circle(img, (int(u) + dx, int(v) - 8), 3, (40, 50, 70), -1)
        faces.append(img)
        anchors.append(np.array([u, v]))
        masks.append(face > 0)
    templates = [body_template.BodyTemplate(), body_template.BodyTemplate()]
    for _ in range(15):
        for c, cam in enumerate(segmentation.CAMERAS):
            frame = np.clip(faces[c] + rng.normal(0, 2, faces[c].shape), 0, 255).astype(np.uint8)
            area = foreground.body_area_mask(head, subject, rig.camera(cam), (640, 480),
                                               margin_px=4)
            _, templates[c] = body_template.body_changes(
                frame, anchors[c], area, templates[c], threshold=seg.body_change_threshold,
                history=15, stride=3, min_crops=5)
    return faces, anchors, masks, tuple(templates)


def _hand_at_the_edge_of_reach(settings, rig, head: np.ndarray):
    """The shoulder of `head`, the skin blobs of a hand 20 mm inside its reach straight towards
    the cameras, and search windows that are the whole image."""
    seg, subject = settings.segment, settings.subject
    shoulder = head + np.asarray(subject.shoulder_from_head_mm)
    reach = subject.upper_arm_mm + subject.forearm_mm
    hand = shoulder + [0.0, 0.0, -(reach + seg.reach_tolerance_mm - 20.0)]
    blobs = _disc_blobs(rig, {"left": [hand], "right": [hand]})
    return shoulder, blobs, ((None, np.inf), (None, np.inf))


def test_a_hand_is_in_reach_of_the_last_agreed_heads_shoulder_too(settings, rig) -> None:
    # Where the hand meets the face, the head pair's centres may put the head 90 mm too deep
    # (the view checks correct it later); the shoulder from it puts a hand in front of the
    # body out of reach. Within reach of the last agreed head's shoulder, it is the hand.
    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 2000.0])
    shoulder, blobs, windows = _hand_at_the_edge_of_reach(settings, rig, head)
    too_deep = shoulder + [0.0, 0.0, 90.0]
    assert segmentation._choose_hand(blobs, windows, (-1, -1), rig, too_deep, seg,
                                     subject) == (-1, -1)
    both = np.array([too_deep, shoulder])
    assert segmentation._choose_hand(blobs, windows, (-1, -1), rig, both, seg,
                                     subject) == (0, 0)
    no_agreed = np.array([too_deep, np.full(3, np.nan)])
    assert segmentation._choose_hand(blobs, windows, (-1, -1), rig, no_agreed, seg,
                                     subject) == (-1, -1)


def test_a_hand_is_in_reach_of_the_last_frames_head_long_after_the_last_agreement(settings,
                                                                                 rig) -> None:
    # Easy 1628 frames 91-93: the views last agreed 46 frames before, too long ago for the
    # agreed head to count; this frame's pair of faces, one merged with the hand, is 240 mm too
    # deep. The last frame's head, held on one view's ray, still says where the shoulder is.
    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    shoulder, blobs, windows = _hand_at_the_edge_of_reach(settings, rig, head)
    too_deep = head + [0.0, 0.0, 240.0]
    state = segmentation.SegmentState(head_mm=head, head_frame=90,
                                      agreed_heads=((45, head + [0.0, 0.0, 400.0]),))
    rows = segmentation._reach_shoulders(too_deep, state, recent=False, last=True,
                                         subject=subject)
    np.testing.assert_allclose(rows[0], shoulder + [0.0, 0.0, 240.0])
    assert np.all(np.isnan(rows[1]))                 # the agreed head, too old, is none
    np.testing.assert_allclose(rows[2], shoulder)
    assert segmentation._choose_hand(blobs, windows, (-1, -1), rig, rows, seg,
                                     subject) == (0, 0)
    stale = segmentation._reach_shoulders(too_deep, state, recent=False, last=False,
                                          subject=subject)
    assert segmentation._choose_hand(blobs, windows, (-1, -1), rig, stale, seg,
                                     subject) == (-1, -1)
    # While recent, the agreed head's row is its shoulder.
    np.testing.assert_allclose(segmentation._reach_shoulders(
        too_deep, state, recent=True, last=False, subject=subject)[1],
        shoulder + [0.0, 0.0, 400.0])


def test_a_hand_in_front_of_the_face_is_found_once_the_face_is_taken_out(settings, rig) -> None:
    # A face learnt by the body template; then a hand, a brighter skin, over its right side:
    # one skin blob with the face. Taking out the head's skin that looks as the template has it
    # leaves the hand: a blob at the hand, none at the face's centre.
    import cv2

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    rng = np.random.default_rng(21)
    faces, anchors, _, templates = _learnt_face(rig, settings, head, rng)
    frames, hands = [], []
    for c in range(2):
        img = faces[c].copy()
        hand = (int(anchors[c][0]) + 22, int(anchors[c][1]) + 6)
        cv2.ellipse(img, hand, (17, 22), 20, 0, 360, tuple(1.3 * np.array(SKIN_BGR)), -1)
        frames.append(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
        hands.append(np.array(hand, float))
    blobs = tuple(skin_blobs.find_blobs(skin_colour.skin_mask(f, seg.skin),
                                          downsample=seg.downsample, open_cells=True)
                  for f in frames)
    assert [len(b) for b in blobs] == [1, 1]    # face and hand: one blob in each view
    off = segmentation.blobs_off_the_face(blobs, tuple(frames), head, templates, rig,
                                          seg, subject)
    assert off is not None
    for c in range(2):
        near = np.linalg.norm(off[c].centroids_px - hands[c], axis=1)
        k = int(np.argmin(near))
        assert near[k] < 6.0 and off[c].areas_px[k] > 0.6 * np.pi * 17 * 22
        assert off[c].labels[int(anchors[c][1]) // 8, int(anchors[c][0]) // 8] == 0
    # Until the templates have learnt the face, nothing is taken out.
    assert segmentation.blobs_off_the_face(blobs, tuple(frames), head,
                                           (body_template.BodyTemplate(),) * 2, rig, seg,
                                           subject) is None


def test_a_hand_beside_the_face_stays_whole_where_the_face_was_not(settings, rig) -> None:
    # A hand beside the face, inside the head's outline, as bright as the wall behind it: the
    # body template cannot tell it from the wall it had there. The face's own shape, from when
    # it was last whole, can: what lies off it is no face. Without the shape, the edge between
    # the bright hand and the shaded face splits them.
    import cv2

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    rng = np.random.default_rng(22)
    faces, anchors, masks, templates = _learnt_face(rig, settings, head, rng)
    hand_bgr = tuple(float(v) * 1.1 for v in SKIN_BGR)   # the wall's grey level
    frames, hands, shapes = [], [], []
    for c in range(2):
        img = faces[c].copy()
        hand = np.zeros((480, 640), np.uint8)
        cv2.ellipse(hand, (int(anchors[c][0]) + 46, int(anchors[c][1])), (12, 18), 0, 0, 360,
                    1, -1)
        img[hand > 0] = hand_bgr
        frames.append(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
        hands.append(hand > 0)
        ys, xs = np.nonzero(masks[c])
        shapes.append(face_memory.face_shape(xs, ys, anchors[c]))
    blobs = tuple(skin_blobs.find_blobs(skin_colour.skin_mask(f, seg.skin),
                                          downsample=4, open_cells=True) for f in frames)
    seg4 = replace(seg, downsample=4)
    for faces_known in ((None, None), tuple(shapes)):
        off = segmentation.blobs_off_the_face(blobs, tuple(frames), head, templates, rig,
                                              seg4, subject, faces_known)
        for c in range(2):
            k = int(np.argmax(off[c].areas_px))
            kept = skin_blobs.measure_part(off[c], k).area_px / hands[c].sum()
            assert 0.9 < kept < 1.1, (faces_known[0] is None, c, kept)


def test_a_hand_over_the_face_in_its_colour_is_split_from_it_along_its_edge(settings, rig
                                                                            ) -> None:
    # A hand in front of the face, of the face's own colour and shading: the body template sees
    # it change only along its shaded rim, and taking the unchanged face out would leave a ring.
    # From the hand off the face and from the face's far side the split floods the image and
    # meets at the rim: the hand comes out whole, its centre where it is.
    import cv2

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    rng = np.random.default_rng(23)
    faces, anchors, masks, templates = _learnt_face(rig, settings, head, rng)
    frames, hands, shapes = [], [], []
    for c in range(2):
        img = faces[c].copy()
        centre = (int(anchors[c][0]) - 24, int(anchors[c][1]) + 8)
        hand = np.zeros((480, 640), np.uint8)
        cv2.ellipse(hand, centre, (14, 20), 15, 0, 360, 1, -1)
        inside = (hand > 0) & masks[c]
        outside = (hand > 0) & ~masks[c]
        img[outside] = faces[c][masks[c]].mean(axis=0)   # the face's colour, off the face
        rim = np.zeros((480, 640), np.uint8)
        cv2.ellipse(rim, centre, (14, 20), 15, 0, 360, 1, 2)
        img[(rim > 0) & inside] *= 0.8   # shaded where it curves away
        frames.append(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
        hands.append((hand > 0, np.array(centre, float)))
        assert inside.sum() > 0.3 * hand.sum()   # a third of it over the face at least
        ys, xs = np.nonzero(masks[c])
        shapes.append(face_memory.face_shape(xs, ys, anchors[c]))
    blobs = tuple(skin_blobs.find_blobs(skin_colour.skin_mask(f, seg.skin),
                                          downsample=4, open_cells=True) for f in frames)
    assert [len(b) for b in blobs] == [1, 1]
    off = segmentation.blobs_off_the_face(blobs, tuple(frames), head, templates, rig,
                                          replace(seg, downsample=4), subject, tuple(shapes))
    for c in range(2):
        mask, centre = hands[c]
        k = int(np.argmin(np.linalg.norm(off[c].centroids_px - centre, axis=1)))
        part = skin_blobs.measure_part(off[c], k)
        assert 0.85 < part.area_px / mask.sum() < 1.15, (c, part.area_px / mask.sum())
        assert np.linalg.norm(part.uv_px - centre) < 2.0, (c, part.uv_px, centre)


def _hand_onto_the_left_face(rig, settings, monkeypatch=None, *, check_from=None,
                             check_off_mm=(0.0, 0.0, 0.0)):
    """A hand apart from both faces (frames 0-5), then moving (6-9) onto the left view's face,
    half over its edge, where it stays (10-15); the right view, further round, sees it apart.
    Hand and face are one plain skin: nothing but their outline tells them apart. From frame
    `check_from` on, a skin-coloured check of the sleeve, smaller than the hand, lies
    `check_off_mm` from where the hand stays. The results, and the hand's point per frame."""
    import cv2

    from armcap_cli.face_memory import point_on_ray_near

    head = np.array([0.0, -150.0, 1800.0])
    left = rig.camera("left")
    face_uv = left.project(head[None])[0]
    on_face = point_on_ray_near(left, face_uv + [-20.0, 8.0], head + [0.0, 0.0, -400.0])
    apart = on_face + [-110.0, 0.0, 0.0]

    def hand(k):
        w = min(max((k - 5) / 5.0, 0.0), 1.0)
        return (1.0 - w) * apart + w * on_face

    def dress(k, images):
        for c, cam in enumerate(segmentation.CAMERAS):
            camera = rig.camera(cam)
            u, v = camera.project(hand(k)[None])[0]
            cv2.ellipse(images[c], (int(round(u)), int(round(v))),
                        (_seen_px(camera, hand(k), 30.0)[0], _seen_px(camera, hand(k), 42.0)[1]),
                        0, 0, 360, SKIN_BGR, -1)
            if check_from is not None and k >= check_from:
                check = on_face + np.asarray(check_off_mm, float)
                u, v = camera.project(check[None])[0]
                cv2.ellipse(images[c], (int(round(u)), int(round(v))),
                            _seen_px(camera, check, 18.0), 0, 0, 360, SKIN_BGR, -1)

    # The scene's own hand disc is put out of sight: this hand is drawn to its size per view.
    results, _ = _segment_person(rig, settings, head, np.array([5000.0, 0.0, 1000.0]), 16,
                                 dress)
    return results, hand


def test_a_first_head_the_views_disagree_on_leaves_no_face_to_find_the_hand_on(rig) -> None:
    # A hand beside the face from the first frame, as large as the face: under the default
    # face-sized gate the head pair is the left view's face and the right view's hand, 1.1 m too
    # deep and off the epipolar line, so no head is kept. The hand was then looked for on a face
    # at that unkept head (NaN), and once the body templates had learnt the face (frame 5)
    # segment_frame raised ValueError.
    import cv2

    from armcap_cli.face_memory import point_on_ray_near

    head = np.array([0.0, -150.0, 1800.0])
    left = rig.camera("left")
    hand = point_on_ray_near(left, left.project(head[None])[0] + [20.0, 8.0],
                             head + [0.0, 0.0, -400.0]) + [110.0, 0.0, 0.0]

    def dress(k, images):
        for c, cam in enumerate(segmentation.CAMERAS):
            camera = rig.camera(cam)
            u, v = camera.project(hand[None])[0]
            cv2.ellipse(images[c], (int(round(u)), int(round(v))),
                        (_seen_px(camera, hand, 30.0)[0], _seen_px(camera, hand, 42.0)[1]),
                        0, 0, 360, SKIN_BGR, -1)

    settings = config_mod.load_config().settings
    results, state = _segment_person(rig, settings, head, np.array([5000.0, 0.0, 1000.0]), 10,
                                     dress)
    # The case itself: a head seen in every frame, none kept.
    assert state.head_frame == 9 and np.all(np.isnan(state.head_mm))
    assert all(min(r.views[0].head_blob, r.views[1].head_blob) >= 0 for r in results)
    assert np.all(np.isnan(results[-1].hand_mm))


def test_a_hand_on_one_face_is_placed_there_from_the_other_view_that_sees_it_whole(
        settings, rig, monkeypatch) -> None:
    # Hard 1790 frames 87-95: the hand over the left face's edge, one blob of skin with it,
    # apart from the face in the right view. The split along the image's edges left the hand
    # with a third of the face (8-10 px towards it, 45-84 mm off) or found none. The right
    # view's hand, slid along its epipolar line, covers the skin off the face and stays on the
    # blob at one place: there.
    results, hand = _hand_onto_the_left_face(rig, settings)
    for k in range(10, 16):
        res = results[k]
        assert res.views[0].hand_blob >= 0 and res.views[1].hand_blob >= 0, k
        assert np.linalg.norm(res.hand_mm - hand(k)) < 6.0, (k, res.hand_mm - hand(k))
    # Without the placement the hand there is lost or off by centimetres.
    monkeypatch.setattr(segmentation, "_hand_fitted_over_face", lambda *a, **k: None)
    without, _ = _hand_onto_the_left_face(rig, settings)
    errors = [np.linalg.norm(r.hand_mm - hand(k)) for k, r in enumerate(without)][10:]
    assert max(errors) > 25.0, errors


def test_a_check_of_the_sleeve_off_the_windows_loses_to_the_hand_placed_over_the_face(
        settings, rig, monkeypatch) -> None:
    # Hard 1775 frame 42 at 8: the hand on the left view's face, whole at the right view's
    # window centre; a skin-coloured check of the sleeve in both views, within their windows
    # but well off their centres, made the only pair and was taken. The hand's track followed
    # it, and in frame 43 the hand split off the face lay outside the windows. The hand placed
    # over the face from the right view's whole one lies nearer the windows: it is the hand.
    off = (40.0, 60.0, 0.0)   # from where the hand comes to rest, in front of the shirt
    results, hand = _hand_onto_the_left_face(rig, settings, check_from=8, check_off_mm=off)
    for k in range(8, 16):
        res = results[k]
        assert np.linalg.norm(res.hand_mm - hand(k)) < 6.0, (k, res.hand_mm - hand(k))
    # Without the contest the check is taken as the hand reaches the face, and followed.
    monkeypatch.setattr(segmentation, "_OFF_WINDOWS", np.inf)
    without, _ = _hand_onto_the_left_face(rig, settings, check_from=8, check_off_mm=off)
    for k in range(9, 16):
        error = np.linalg.norm(without[k].hand_mm - hand(k))
        assert np.isnan(error) or error > 60.0, (k, error)


def _disc_mask(camera, X, radius_mm):
    """(480, 640) bool: a disc `radius_mm` across at X as `camera` sees it."""
    import cv2

    mask = np.zeros((480, 640), np.uint8)
    u, v = camera.project(X[None])[0]
    cv2.ellipse(mask, (int(round(u)), int(round(v))), _seen_px(camera, X, radius_mm), 0, 0, 360,
                1, -1)
    return mask > 0


def _fitted_point(got, rig, *, view: int):
    """The 3-D point of a `_hand_fitted_over_face` result placed in `view`, or None."""
    if got is None:
        return None
    blobs, i, j, placed_in, _ = got
    assert placed_in == view
    return triangulation.triangulate(blobs[0].centroids_px[i][None],
                                     blobs[1].centroids_px[j][None], rig,
                                     refine=False).points_mm[0]


def test_a_hand_split_off_one_face_is_placed_over_the_other_though_it_is_a_piece(settings, rig
                                                                                 ) -> None:
    # Hard 1751 frames 88-94 at 4: the hand on the face in both views, split off it whole (by
    # its outline) in the left view only, 660-810 px of its usual 1000-1200; the right view's
    # split took a sliver. Laid over the right view's face, the piece covers only half of the
    # hand there off the face, short of the 60 % asked of a whole hand; it need cover its share.
    from armcap_cli.face_memory import face_shape, point_on_ray_near

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    right = rig.camera("right")
    hand = point_on_ray_near(right, right.project(head[None])[0] + [-30.0, 6.0],
                             head + [0.0, 0.0, -400.0])

    left_hand = _disc_mask(rig.camera("left"), hand, 40.0)
    face, right_hand = _disc_mask(right, head, 75.0), _disc_mask(right, hand, 40.0)
    fy, fx = np.nonzero(face)
    state = replace(segmentation.SegmentState(),
                    face_shapes=(None, face_shape(fx, fy, right.project(head[None])[0])),
                    hand_areas=((float(left_hand.sum()),) * 5, (float(right_hand.sum()),) * 5))
    merged = skin_blobs.find_blobs(face | right_hand, downsample=4)
    assert len(merged) == 1

    def placed(piece, split):
        own = skin_blobs.find_blobs(piece, downsample=4)
        got = segmentation._hand_fitted_over_face(
            (own, merged), (own, merged), (-1, 0), ((None, np.inf), (None, np.inf)), head,
            state, rig, seg, subject, body.shoulder_from_head(head, subject), split=split)
        return _fitted_point(got, rig, view=1)

    # The upper half of the left view's hand: its lower half stayed with the face.
    ys, xs = np.nonzero(left_hand)
    low = ys > np.median(ys)
    piece = left_hand.copy()
    piece[ys[low], xs[low]] = False
    assert placed(piece, split=False) is None
    X = placed(piece, split=True)
    assert X is not None and np.linalg.norm(X - hand) < 40.0, X - hand   # a piece's centre
    # A whole hand is placed alike either way (its centre a pixel off the drawn disc's here).
    whole = placed(left_hand, split=False)
    np.testing.assert_allclose(placed(left_hand, split=True), whole)
    assert np.linalg.norm(whole - hand) < 20.0, whole - hand


def test_a_whole_hand_grown_since_it_was_last_measured_is_placed_over_the_other_face(settings,
                                                                                   rig) -> None:
    # Hard 1784 frame 67 at 4 and 8: the hand turned towards the cameras while on a face, its
    # area not measured there; apart from the right view's face again, 2341 px, more than twice
    # its last 909 (2377 in truth), and one blob with the left view's face. A blob of its own is
    # no piece, larger or not: it is placed. A hand split off the face that large is not: a
    # piece of the face came with it.
    from armcap_cli.face_memory import face_shape, point_on_ray_near

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    left = rig.camera("left")
    hand = point_on_ray_near(left, left.project(head[None])[0] + [-30.0, 6.0],
                             head + [0.0, 0.0, -400.0])

    face, left_hand = _disc_mask(left, head, 75.0), _disc_mask(left, hand, 40.0)
    right_hand = _disc_mask(rig.camera("right"), hand, 40.0)
    fy, fx = np.nonzero(face)
    merged = skin_blobs.find_blobs(face | left_hand, downsample=4)
    own = skin_blobs.find_blobs(right_hand, downsample=4)
    assert len(merged) == 1 and len(own) == 1

    def placed(last_area, split):
        state = replace(segmentation.SegmentState(),
                        face_shapes=(face_shape(fx, fy, left.project(head[None])[0]), None),
                        hand_areas=((last_area,) * 5, (last_area,) * 5))
        got = segmentation._hand_fitted_over_face(
            (merged, own), (merged, own), (0, -1), ((None, np.inf), (None, np.inf)), head,
            state, rig, seg, subject, body.shoulder_from_head(head, subject), split=split)
        return _fitted_point(got, rig, view=0)

    area = float(right_hand.sum())
    usual = placed(area, split=False)
    assert usual is not None and np.linalg.norm(usual - hand) < 20.0, usual - hand
    grown = placed(area / 2.6, split=False)
    assert grown is not None
    np.testing.assert_allclose(grown, usual)
    assert placed(area / 2.6, split=True) is None
    assert placed(area * 2.6, split=False) is None   # a piece of the hand is still no hand


def test_a_hand_blob_far_larger_than_the_other_views_is_joined_by_the_face(settings, rig
                                                                           ) -> None:
    # Hard 1760 frames 18-27 at 4: no face found in either view, the hand over most of it; the
    # right view's blob held the face's remnant too (2275 px against the left view's 1464, the
    # optics 0.9). Each view's hand is measured against the other's as its camera sees a hand
    # at the pair's point: the distorted, asymmetric rig gives the views different sizes.
    from armcap_cli.face_memory import point_on_ray_near

    seg = settings.segment
    head = np.array([0.0, -150.0, 1800.0])
    left, right = rig.camera("left"), rig.camera("right")
    hand = point_on_ray_near(left, left.project(head[None])[0] + [-20.0, 10.0],
                             head + [0.0, 0.0, -400.0])
    remnant = hand + [25.0, -30.0, 350.0]   # what the hand leaves of the face, behind it

    def blobs(mask):
        return skin_blobs.find_blobs(mask, downsample=4)

    whole = (blobs(_disc_mask(left, hand, 40.0)), blobs(_disc_mask(right, hand, 40.0)))
    assert segmentation._face_joined_hand(whole, (0, 0), rig, seg) is None
    for c, camera in enumerate((left, right)):
        joined = list(whole)
        joined[c] = blobs(_disc_mask(camera, hand, 40.0) | _disc_mask(camera, remnant, 65.0))
        assert len(joined[c]) == 1
        assert segmentation._face_joined_hand((joined[0], joined[1]), (0, 0), rig, seg) == c
    # A hand a fifth larger in one view (turned, or a wrist more bare) is the hand alone.
    larger = (whole[0], blobs(_disc_mask(right, hand, 44.0)))
    assert segmentation._face_joined_hand(larger, (0, 0), rig, seg) is None


def test_a_split_is_kept_unless_it_lies_well_off_the_hand_placed_from_the_other_view(settings
                                                                                    ) -> None:
    # The split measures the hand in its own view; the placement carries the other view's shape
    # over. Where the split is the placed hand (give or take its rim) it stays; where a third
    # of the face came with it, the placement is taken.
    import cv2

    seg = settings.segment

    def blobs_of(mask):
        return skin_blobs.find_blobs(mask, downsample=seg.downsample)

    hand = np.zeros((480, 640), np.uint8)
    cv2.ellipse(hand, (300, 220), (16, 24), 20, 0, 360, 1, -1)
    rim = cv2.dilate(hand, np.ones((3, 3), np.uint8)) > 0   # a pixel more all round
    with_face = (hand > 0).copy()
    with_face[200:250, 310:345] = True
    apart = blobs_of(np.zeros((480, 640), bool))
    placed = ((apart, blobs_of(hand > 0)), 0, 0, 1, np.zeros(2))
    for split, took in ((rim, False), (hand > 0, False), (with_face, True)):
        found = (apart, blobs_of(split))
        assert segmentation._split_took_face(found, (0, 0), placed, seg) is took


@pytest.mark.parametrize("cut_hi", [True, False])
def test_a_face_hidden_on_one_side_is_centred_from_its_free_edge(cut_hi: bool) -> None:
    # A face 60 px across in one view, 0.8 times as wide in the other with its far 35 % hidden:
    # the centroid lies 7 px off towards the free side, the free edge names the centre.
    ys, xs = np.mgrid[0:80, 0:120]
    whole = (xs - 40.0) ** 2 / 30.0 ** 2 + (ys - 40.0) ** 2 / 36.0 ** 2 <= 1.0
    seen = (xs - 70.0) ** 2 / 24.0 ** 2 + (ys - 40.0) ** 2 / 28.8 ** 2 <= 1.0
    seen &= (xs < 70.0 + 0.3 * 24.0) if cut_hi else (xs > 70.0 - 0.3 * 24.0)
    u = skin_blobs.centre_from_free_edge(xs[seen], xs[whole], 40.0, cut_hi=cut_hi, scale=1.25)
    assert abs(xs[seen].mean() - 70.0) > 4.0
    assert abs(u - 70.0) < 1.0


def test_blob_at_names_the_blob_under_a_point_and_none_off_the_skin() -> None:
    mask = np.zeros((48, 64), bool)
    mask[4:20, 4:20] = True
    mask[28:44, 40:60] = True
    blobs = skin_blobs.find_blobs(mask, downsample=4)
    for uv in ([11.5, 11.5], [50.0, 36.0]):
        k = skin_blobs.blob_at(blobs, np.array(uv))
        assert k >= 0 and np.linalg.norm(blobs.centroids_px[k] - uv) < 1.0
    assert skin_blobs.blob_at(blobs, np.array([11.5, 11.5])) != skin_blobs.blob_at(
        blobs, np.array([50.0, 36.0]))
    for uv in ([30.0, 10.0], [np.nan, 5.0], [70.0, 10.0], [-3.0, 10.0], [10.0, 48.0]):
        assert skin_blobs.blob_at(blobs, np.array(uv)) == -1, uv


def test_a_face_shape_moves_with_the_head_point() -> None:
    mask = _ellipse(60, 80, (40, 30), (20, 25), 0.0)
    ys, xs = np.nonzero(mask)
    shape = face_memory.face_shape(xs + 100, ys + 50, np.array([140.4, 80.2]))
    placed = face_memory.face_shape_mask(shape, np.array([150.4, 70.2]), (320, 240), margin_px=0)
    assert placed.sum() == mask.sum()
    assert np.array_equal(np.argwhere(placed), np.argwhere(mask) + [40, 110])
    grown = face_memory.face_shape_mask(shape, np.array([150.4, 70.2]), (320, 240), margin_px=3)
    assert grown[placed].all() and grown.sum() > placed.sum()
    assert not grown[70 + 30 + 25 + 4, :].any()            # grown by 3 px, not more
    off_image = face_memory.face_shape_mask(shape, np.array([-500.0, 70.0]), (320, 240),
                                             margin_px=3)
    assert not off_image.any()


def test_a_hand_off_the_face_must_have_its_usual_area() -> None:
    history = (1400.0, 1380.0, 1450.0, 1420.0, 1390.0)
    assert segmentation._usual_area(1200.0, history)
    assert segmentation._usual_area(2500.0, history)     # come closer while one with the face
    assert not segmentation._usual_area(600.0, history)     # a piece of the hand
    assert not segmentation._usual_area(3200.0, history)    # the hand with pieces of the face
    assert not segmentation._usual_area(1400.0, history[:2])  # too little history to tell


def test_a_hand_growing_as_it_turns_towards_the_camera_keeps_its_usual_area() -> None:
    # Hard 1670: the hand's area doubles in the five frames before it meets the face; the
    # median lags behind, the last area does not. Pieces and the face still are no hand.
    history = (448.0, 422.0, 440.0, 558.0, 810.0)
    assert face_memory.off_usual(960.0, history) > np.log(2.0)   # over twice the median
    assert segmentation._usual_area(960.0, history)
    assert segmentation._usual_area(300.0, history)           # against the median
    assert not segmentation._usual_area(200.0, history)       # a piece
    assert not segmentation._usual_area(1700.0, history)      # with the face


def test_a_hand_over_twice_its_usual_size_holds_more_than_the_hand() -> None:
    # Hard 1694 frame 34: no face in either view, the left view's "hand" 3400 px against its
    # usual 1450 (the face one blob with it). Twice the median and the last area, not either.
    history = (1404.0, 1486.0, 1457.0, 1467.0, 1486.0)
    assert segmentation._larger_than_usual(3400.0, history)
    assert not segmentation._larger_than_usual(2900.0, history)
    assert not segmentation._larger_than_usual(600.0, history)       # smaller is no "more"
    growing = (448.0, 422.0, 440.0, 558.0, 810.0)                    # hard 1670's, turning
    assert not segmentation._larger_than_usual(1500.0, growing)      # 3.4x the median
    assert segmentation._larger_than_usual(1700.0, growing)
    assert not segmentation._larger_than_usual(3400.0, history[:2])  # too little to tell


def test_hair_left_over_above_the_face_is_no_hand(settings) -> None:
    # Brown hair of skin chromaticity, a quarter as bright as the face, is what is left above
    # the face's remembered skin once it is taken out (hard 1661); a hand is lit as skin.
    h, w = 160, 200
    seg = settings.segment
    img = np.zeros((h, w, 3), np.uint8)
    face = np.zeros((h, w), bool)
    face[50:120, 40:100] = True
    hair = np.zeros((h, w), bool)
    hair[38:50, 40:100] = True
    hand = _ellipse(h, w, (150, 80), (14, 26), 0.0)
    img[face] = (140, 165, 205)
    img[hair] = (32, 40, 50)
    img[hand] = (120, 145, 185)
    faces = skin_blobs.find_blobs(face | hair | hand, downsample=4, image_bgr=img)
    fk = int(np.argmax(faces.areas_px))
    rest = skin_blobs.find_blobs(hair | hand, downsample=4, image_bgr=img)
    assert len(rest) == 2
    k_hair = int(np.argmin(rest.centroids_px[:, 1]))   # the upper one
    k_hand = 1 - k_hair
    assert not segmentation._lit_as_face(rest, k_hair, faces, fk, seg)
    assert segmentation._lit_as_face(rest, k_hand, faces, fk, seg)
    assert segmentation._lit_as_face(rest, k_hair, faces, -1, seg)   # no face to compare


def test_a_face_off_its_usual_area_in_either_view_is_noticed() -> None:
    usual = ((3600.0,) * 6, (3500.0,) * 6)
    assert not face_memory.faces_off_usual((3500.0, 3600.0), usual, tolerance=0.2)
    assert face_memory.faces_off_usual((3600.0, 2700.0), usual, tolerance=0.2)   # hidden
    assert face_memory.faces_off_usual((5000.0, 3500.0), usual, tolerance=0.2)   # + the hand
    assert not face_memory.faces_off_usual((5000.0, 3500.0), ((3600.0,) * 2, usual[1]),
                                            tolerance=0.2)   # too little history to tell


def test_a_face_half_hidden_soon_after_the_start_is_noticed_in_its_view() -> None:
    # Standard 1412: the views agree on the face in frames 0-3, then the forearm slides over the
    # right view's face. Four agreed frames are enough to tell which view's face is not whole.
    usual = ((3904.0, 3905.0, 3910.0, 3918.0), (3615.0, 3627.0, 3633.0, 3559.0))
    assert face_memory.one_view_face((3897.0, 3041.0), usual, tolerance=0.2) == 1
    assert face_memory.one_view_face((3100.0, 3620.0), usual, tolerance=0.2) == 0
    assert face_memory.one_view_face((3897.0, 3600.0), usual, tolerance=0.2) is None   # whole
    assert face_memory.one_view_face((3100.0, 2900.0), usual, tolerance=0.2) is None   # both
    short = (usual[0][:2], usual[1][:2])
    assert face_memory.one_view_face((3897.0, 3041.0), short, tolerance=0.2) is None


def test_of_two_faces_off_their_usual_areas_the_one_hidden_far_more_is_named() -> None:
    # Hard 1685 frames 83-85: a tenth of the left face hidden, a quarter of the right.
    usual = ((3180.0,) * 6, (2870.0,) * 6)
    assert face_memory.face_hidden_more((2868.0, 2175.0), usual, tolerance=0.2) == 1
    assert face_memory.face_hidden_more((2175.0, 2800.0), usual, tolerance=0.2) == 0
    assert face_memory.face_hidden_more((2700.0, 2300.0), usual, tolerance=0.2) is None   # alike
    assert face_memory.face_hidden_more((3180.0, 2500.0), usual, tolerance=0.2) is None   # little
    short = (usual[0][:2], usual[1][:2])
    assert face_memory.face_hidden_more((2868.0, 2175.0), short, tolerance=0.2) is None


def test_the_last_agreed_head_is_the_median_of_the_last_few() -> None:
    # Hard 1615 frame 56: a hand over the face's edge takes 8 % of its area in one view, the
    # faces still agree, but the centre moved 3 px and the head 70 mm in depth; held for the 16
    # frames after, it stayed 90 mm off. One such point among the last five does not move the
    # head held; a head that has moved for three of them has moved. Points older than 15
    # frames before the last are left out.
    state = segmentation.SegmentState()
    head = np.array([10.0, -150.0, 1700.0])
    tol = dict(tolerance=0.2)
    for k in range(5):
        state = segmentation.remember_face(state, True, (3600.0, 3500.0), head + [0, 0, k], k,
                                           **tol)
    assert np.allclose(state.agreed_head_mm, head + [0, 0, 2])
    state = segmentation.remember_face(state, True, (3600.0, 3500.0), head + [0, 0, 90], 5,
                                       **tol)
    assert state.agreed_frame == 5 and np.allclose(state.agreed_head_mm, head + [0, 0, 3])
    for k in (6, 7):
        state = segmentation.remember_face(state, True, (3600.0, 3500.0), head + [0, 0, 90],
                                           k, **tol)
    assert np.allclose(state.agreed_head_mm, head + [0, 0, 90])
    state = segmentation.remember_face(state, True, (3600.0, 3500.0), head, 30, **tol)
    assert np.allclose(state.agreed_head_mm, head)   # the others are 23 frames older


def test_the_face_memory_outlasts_an_arm_over_the_face_for_as_long_as_the_head_is_held() -> None:
    # Agreed faces fill the area histories and set the last agreed head. An arm over the face
    # for 30 frames (faces seen, not agreeing) keeps them: the head is held at that point all
    # the while. One frame more and the histories are learnt again, the old ones kept aside.
    state = segmentation.SegmentState()
    head = np.array([10.0, -150.0, 1700.0])
    tol = dict(tolerance=0.2)
    for k in range(20):
        state = segmentation.remember_face(state, True, (3600.0 + k, 3500.0), head, k, **tol)
    assert [len(h) for h in state.head_areas] == [15, 15]
    assert state.agreed_frame == 19 and np.allclose(state.agreed_head_mm, head)
    assert state.head_areas[0][-1] == 3619.0
    for k in range(20, 50):
        state = segmentation.remember_face(state, False, (2800.0, 2700.0), head + 40.0, k,
                                             **tol)
        assert [len(h) for h in state.head_areas] == [15, 15]
    assert state.disagreed == 30 and state.agreed_frame == 19
    assert np.allclose(state.agreed_head_mm, head)
    state = segmentation.remember_face(state, False, (2800.0, 2700.0), head, 50, **tol)
    assert state.head_areas == ((), ()) and state.disagreed == 0
    # The first face agreed on again is the one they knew (a hand held at the face for long):
    # the histories come back, and the head may be held again at once.
    relearnt = state
    state = segmentation.remember_face(state, True, (3610.0, 3490.0), head, 51, **tol)
    assert [len(h) for h in state.head_areas] == [15, 15]
    assert state.head_areas[0][-2:] == (3619.0, 3610.0)
    # A face of other areas (the first faces were not whole, or the face has changed) is
    # learnt afresh.
    other = segmentation.remember_face(relearnt, True, (4400.0, 4300.0), head, 51, **tol)
    assert other.head_areas == ((4400.0,), (4300.0,))
    # No face in both views: the count of disagreement starts again, nothing is forgotten.
    state = segmentation.remember_face(other, False, (2800.0, 2700.0), head, 52, **tol)
    state = segmentation.remember_face(state, None, (np.nan, np.nan), head, 53, **tol)
    assert state.disagreed == 0 and [len(h) for h in state.head_areas] == [1, 1]


def test_blobs_measure_area_centroid_and_shape_at_full_resolution() -> None:
    mask = np.zeros((96, 128), bool)
    mask[10:30, 20:60] = True        # 20 x 40 rectangle
    mask[60:64, 10:120] = True       # a thin bar
    for f in (1, 4, 8):
        b = skin_blobs.find_blobs(mask, downsample=f, min_cell_fill=0.5)
        order = np.argsort(b.areas_px)[::-1]
        rect, bar = order[0], order[1]
        uv, area = skin_blobs.refine_centroid(b, rect)
        assert np.allclose(uv, [39.5, 19.5]) and area == 800
        assert b.elongation[rect] == pytest.approx(2.0, rel=0.1)  # coarse cells at the edge
        assert b.fill[rect] == pytest.approx(0.955, abs=0.03)   # a rectangle is ~0.955
        assert b.elongation[bar] > 20


def test_refinement_takes_the_ragged_edge_but_not_a_neighbour() -> None:
    mask = np.zeros((64, 64), bool)
    mask[8:27, 8:27] = True          # ends 3 px into a cell: the coarse grid drops that cell
    mask[8:27, 41:48] = True         # another blob one empty cell away
    b = skin_blobs.find_blobs(mask, downsample=8, min_cell_fill=0.5)
    assert len(b) == 2
    big = int(np.argmax(b.areas_px))
    assert b.areas_px[big] == 16 * 16
    uv, area = skin_blobs.refine_centroid(b, big)
    assert area == 19 * 19 and np.allclose(uv, [17.0, 17.0])


def test_a_hand_the_border_cuts_is_measured_by_its_pixels_beyond_its_cells() -> None:
    # A hand raised out of the top of the image: its fist fills 3x2 coarse cells, and its
    # edge-on part below, 6 px wide across two cell columns, fills none of its cells by half.
    # The inner edge of a cut blob must be the object's own (`complete_cut_centre`), so its
    # skin is followed for a few cells; a speck three rows of empty cells further down, not
    # touching it, stays out, and so does a 2 px rim (JPEG's along a sleeve) beyond the fist's
    # ring of empty cells.
    mask = np.zeros((80, 64), bool)
    mask[0:16, 8:32] = True          # the fist: 24 x 16
    mask[16:40, 13:19] = True        # the edge-on part, cells (x 8-15, 16-23) 3 and 3 px full
    mask[16:34, 28:30] = True        # a rim, 2 px wide: rows 16-23 in the ring, 24-33 beyond
    mask[64:68, 14:18] = True        # a speck of skin
    b = skin_blobs.find_blobs(mask, downsample=8, min_cell_fill=0.5)
    hand = int(np.argmax(b.areas_px))
    assert b.bboxes_px[hand][3] == 16        # the coarse blob ends with the fist
    part = skin_blobs.measure_part(b, hand)
    assert part.area_px == 24 * 16 + 24 * 6 + 2 * 8
    want = (np.array([20.0 - 0.5, 8.0 - 0.5]) * 384 + np.array([16.0 - 0.5, 28.0 - 0.5]) * 144
            + np.array([29.0 - 0.5, 20.0 - 0.5]) * 16)
    assert part.uv_px == pytest.approx(want / 544)
    assert part.extent_px[3] == 39
    # With the image: a forearm of about the fist's colour (0.012 off in r) is followed, a
    # sleeve's mauve stripe in its place (0.046 off in r, 0.066 in g) is not.
    for fist_bgr, part_bgr, followed in (((100, 175, 230), (100, 170, 215), True),
                                         ((70, 150, 200), (120, 125, 185), False)):
        image = np.zeros((80, 64, 3), np.uint8)
        image[mask] = fist_bgr
        image[16:40, 13:19] = part_bgr
        bc = skin_blobs.find_blobs(mask, downsample=8, min_cell_fill=0.5, image_bgr=image)
        coloured = skin_blobs.measure_part(bc, int(np.argmax(bc.areas_px)))
        assert (coloured.extent_px[3] == 39) == followed, part_bgr
        assert coloured.area_px == 24 * 16 + 2 * 8 + (24 * 6 if followed else 8 * 6)
    # The same blob inside the image is not followed: there, what joins it beyond its ring of
    # cells is as often a shirt's skin-coloured stripe that the opening cut off.
    inside = np.zeros((96, 64), bool)
    inside[16:96 - 16] = mask[:64]
    b2 = skin_blobs.find_blobs(inside, downsample=8, min_cell_fill=0.5)
    part2 = skin_blobs.measure_part(b2, int(np.argmax(b2.areas_px)))
    assert part2.extent_px[3] == 16 + 23     # the ring of empty cells below the fist, no more
    assert part2.area_px == 24 * 16 + 8 * 6 + 2 * 8
    # Unless asked to (a face's): then as the cut one.
    part3 = skin_blobs.measure_part(b2, int(np.argmax(b2.areas_px)), follow=True)
    assert part3.extent_px[3] == 16 + 39
    assert part3.area_px == part.area_px


def test_a_band_of_skin_coloured_hair_on_top_of_the_face_leaves_its_centre() -> None:
    # Brown hair of skin chromaticity at 0.55 of the face's brightness: over half, so the
    # relative-intensity test keeps it. A band of rows on top of the face is hair; a stray bright
    # first row (the hair's lit edge) does not end it.
    mask = np.zeros((60, 50), bool)
    mask[4:56, 10:40] = True
    lum = np.full((60, 50), 400.0, np.float32)
    lum[4:16] = 220.0                # 12 rows of hair
    lum[4] = 390.0
    b = skin_blobs.find_blobs(mask, downsample=1, intensity=lum)
    part = skin_blobs.measure_part(b, 0, min_relative_intensity=0.5)
    assert part.uv_px[1] == pytest.approx(29.5)        # the hair in: 4 px above the face's
    uv = skin_blobs.centre_below_hair(part, lum, darker_than=0.75)
    assert uv == pytest.approx([24.5, 35.5])          # rows 16-55: the face alone
    # Shading across the face (its left half at 0.7), or a darker chin, is not hair.
    lum2 = np.full((60, 50), 400.0, np.float32)
    lum2[:, 10:25] = 280.0
    lum2[44:56] = 250.0
    b2 = skin_blobs.find_blobs(mask, downsample=1, intensity=lum2)
    part2 = skin_blobs.measure_part(b2, 0, min_relative_intensity=0.5)
    assert skin_blobs.centre_below_hair(part2, lum2, darker_than=0.75) == \
        pytest.approx(part2.uv_px)
    # Two dark rows are not a band.
    lum3 = np.full((60, 50), 400.0, np.float32)
    lum3[4:6] = 220.0
    b3 = skin_blobs.find_blobs(mask, downsample=1, intensity=lum3)
    part3 = skin_blobs.measure_part(b3, 0)
    assert skin_blobs.centre_below_hair(part3, lum3, darker_than=0.75) == \
        pytest.approx(part3.uv_px)


def test_a_hand_apart_from_the_face_is_whole_whatever_its_area() -> None:
    # With the face taken out, a hand that lay apart from the face before is no piece of it
    # (hard 1715 frame 55: grown to 2.1 x its last area while the other view saw it on the
    # face). One that was a blob with the face (touching it) is not known to be whole, nor is
    # anything where no face was found.
    mask = np.zeros((120, 200), bool)
    mask[16:80, 40:88] = True                    # the face
    mask[40:72, 120:152] = True                  # a hand, two cells clear of it at 8
    mask[50:78, 88:104] = True                   # another, touching the face's side
    blobs = skin_blobs.find_blobs(mask, downsample=8)
    face = skin_blobs.blob_at(blobs, np.array([60.0, 40.0]))
    assert skin_blobs.blob_at(blobs, np.array([95.0, 60.0])) == face
    off = mask.copy()
    off[16:80, 40:88] = False                    # the face taken out
    off_blobs = skin_blobs.find_blobs(off, downsample=8)
    apart = skin_blobs.blob_at(off_blobs, np.array([135.0, 55.0]))
    touching = skin_blobs.blob_at(off_blobs, np.array([95.0, 60.0]))
    assert min(apart, touching) >= 0 and apart != touching
    assert segmentation._apart_from_face(off_blobs, apart, blobs, face)
    assert not segmentation._apart_from_face(off_blobs, touching, blobs, face)
    assert not segmentation._apart_from_face(off_blobs, apart, blobs, -1)


def test_a_pale_walls_specks_around_the_head_leave_its_centre_and_its_hair_band() -> None:
    # Hard 1733 at downsample 8: a pale wall of skin chromaticity, twice as bright as the face,
    # is speckled with skin pixels around the head, and the head's coarse cells hold those above
    # its band of hair: the centre rises, and the band is not found under them (its first rows
    # are bright). Without the specks both are the face's own; a lit cheek at 1.5 x stays.
    mask = np.zeros((70, 50), bool)
    mask[14:66, 10:40] = True                    # hair rows 14-25, the face 26-65
    lum = np.full((70, 50), 400.0, np.float32)
    lum[14:26] = 220.0
    lum[26:66, 30:40] = 600.0                    # a lit cheek
    specks = np.zeros_like(mask)
    specks[2:14, 8:42:3] = True
    lum[specks] = 850.0
    ys, xs = np.nonzero(mask | specks)
    part = skin_blobs.pixels_part(xs.astype(np.int64), ys.astype(np.int64))
    assert skin_blobs.centre_below_hair(part, lum, darker_than=0.75)[1] < 45.5 - 8.0
    face = skin_blobs.no_brighter_than(part, lum, 1.8)
    assert face.area_px == mask.sum()
    assert skin_blobs.centre_below_hair(face, lum, darker_than=0.75) == \
        pytest.approx([24.5, 45.5])                  # rows 26-65, the cheek kept
    # Nothing brighter: the part itself.
    own = skin_blobs.pixels_part(*[a.astype(np.int64) for a in np.nonzero(mask.T)])
    assert skin_blobs.no_brighter_than(own, lum, 1.8) is own


def test_relative_intensity_drops_dark_hair_from_the_centroid() -> None:
    mask = np.ones((40, 40), bool)
    lum = np.full((40, 40), 400.0, np.float32)
    lum[:10] = 120.0                 # dark "hair" of skin chromaticity along the top
    b = skin_blobs.find_blobs(mask, downsample=4, intensity=lum)
    uv, area = skin_blobs.refine_centroid(b, 0, min_relative_intensity=0.5)
    assert area == 30 * 40 and uv[1] == pytest.approx(24.5)


def test_open_cells_cuts_a_face_from_checks_and_keeps_a_small_hand() -> None:
    mask = np.zeros((128, 128), bool)
    yy, xx = np.mgrid[0:80, 0:128]
    mask[48:] = ((yy // 8 + xx // 8) % 2 == 0)   # skin-coloured checks below the chin
    mask[8:48, 40:80] = True                     # a face touching them
    mask[2:18, 100:116] = True                   # a small hand: 2x2 cells, erased by opening
    plain = skin_blobs.find_blobs(mask, downsample=8)
    opened = skin_blobs.find_blobs(mask, downsample=8, open_cells=True)
    assert plain.areas_px.max() > 2500           # face and checks are one blob
    face = int(np.argmax(opened.areas_px))
    uv, area = skin_blobs.refine_centroid(opened, face)
    # The refinement takes the checks right under the chin back (its edge cells): close, not
    # exact; without the opening the face's centre is pulled far down the shirt.
    off = np.linalg.norm(uv - [59.5, 27.5])
    assert abs(area - 1600) < 500 and off < 8
    uv_plain, _ = skin_blobs.refine_centroid(plain, int(np.argmax(plain.areas_px)))
    assert np.linalg.norm(uv_plain - [59.5, 27.5]) > 2 * off
    small = [b for b in range(len(opened)) if opened.centroids_px[b][0] > 100]
    assert len(small) == 1 and skin_blobs.refine_centroid(opened, small[0])[1] == 256


@pytest.mark.parametrize("downsample", [1, 2, 4, 8])
def test_a_shirts_thin_stripes_never_join_the_face_at_any_downsample(downsample: int) -> None:
    # 3 px skin-coloured stripes every 16 px down a shirt, one of them up the neck into the
    # face: at every downsample the face is a blob of its own (at 1 a 3x3 cross kept them).
    mask = np.zeros((160, 160), bool)
    mask[64:, 8:152] = (np.arange(8, 152) % 16 < 3)[None, :]
    mask[16:56, 60:100] = True                   # the face, 40 x 40
    mask[56:64, 64:67] = True                    # a stripe up the neck
    blobs = skin_blobs.find_blobs(mask, downsample=downsample, open_cells=True)
    face = int(np.argmax(blobs.areas_px))
    x0, y0, x1, y1 = blobs.bboxes_px[face]
    assert y1 <= 72 and 1400 <= blobs.areas_px[face] <= 1800
    assert np.linalg.norm(blobs.centroids_px[face] - [79.5, 35.5]) < 2.0


def _hand_blob(mask: np.ndarray, downsample: int, image=None) -> skin_blobs.SkinBlobs:
    """Blobs of `mask` with `split_thin_tails` applied to all of them."""
    blobs = skin_blobs.find_blobs(mask, downsample=downsample, open_cells=True, image_bgr=image)
    return skin_blobs.split_thin_tails(blobs, range(len(blobs)))


def _blob_over(blobs: skin_blobs.SkinBlobs, uv) -> int:
    b = skin_blobs.blob_at(blobs, np.asarray(uv, float))
    assert b >= 0
    return b


@pytest.mark.parametrize("downsample", [1, 4])
def test_an_edge_on_hand_and_a_short_finger_of_its_colour_stay_whole(downsample: int) -> None:
    # An edge-on hand (elongation 5.7) is as thick all along: no part of it is a tail. A finger
    # 14 px wide and 30 px long on a palm of radius 22 is thin but short and of the palm's
    # colour: it stays. The same finger 0.05 off in r (a sleeve's stripe) is split off.
    import cv2

    mask = np.zeros((240, 320), np.uint8)
    cv2.ellipse(mask, (90, 120), (80, 14), 20.0, 0, 360, 1, -1)
    cv2.circle(mask, (240, 120), 22, 1, -1)
    mask[68:110, 233:247] = 1                   # the finger, 30 px up from the palm
    mask = mask > 0
    plain = skin_blobs.find_blobs(mask, downsample=downsample, open_cells=True)
    split = _hand_blob(mask, downsample)
    for uv in ((90, 120), (240, 120)):
        b0, b1 = _blob_over(plain, uv), _blob_over(split, uv)
        assert split.areas_px[b1] == plain.areas_px[b0]
    rg = np.full((240, 320), 0.31)
    r = np.where(mask, 0.44, 0.33)
    r[68:98, 233:247] = 0.49                    # the finger's colour differs
    image = np.clip(_bgr_of(r, rg), 0, 255).astype(np.uint8)
    coloured = _hand_blob(mask, downsample, image)
    palm = _blob_over(coloured, (240, 120))
    assert coloured.areas_px[palm] <= np.pi * 22 ** 2 + 0.2 * 420
    assert coloured.centroids_px[palm][1] == pytest.approx(120.0, abs=1.5)
    assert split.centroids_px[_blob_over(split, (240, 120))][1] < 118.0


@pytest.mark.parametrize("axes, offset", [((30, 9), (3, 5)), ((32, 10), (5, 3)),
                                          ((34, 9), (2, 2)), ((30, 8), (5, 3)),
                                          ((36, 11), (0, 0))])
def test_an_edge_on_hands_fingertips_beyond_its_ring_are_followed(axes, offset) -> None:
    # Standard 1792 frames 27-37 at downsample 8: an edge-on hand 60-72 px long and 16-22 px
    # thick keeps three or four columns of cells after the grid's opening (a third of it in
    # the last case). Its tapered ends lie up to three cells past them, beyond the ring (two
    # cells of reach leave 30 px of the last), and are thinner than the half-hand disc
    # that the hand's skin is followed through there; an opening by that disc dropped the
    # fingertips (1-3 % of the hand, up to 0.4 px here, 1.3 px and 36 mm in depth in 1792).
    # All of the hand's pixels are its own.
    import cv2

    mask = np.zeros((240, 320), np.uint8)
    cv2.ellipse(mask, (160 + offset[0], 120 + offset[1]), axes, 3.0, 0, 360, 1, -1)
    mask = mask > 0
    blobs = skin_blobs.find_blobs(mask, downsample=8, open_cells=True)
    hand = _blob_over(blobs, (160 + offset[0], 120 + offset[1]))
    assert blobs.areas_px[hand] < 0.8 * mask.sum()        # the grid kept only its middle
    xs, ys = skin_blobs.blob_pixels(blobs, hand, follow_thick=True)
    got = np.zeros_like(mask)
    got[ys, xs] = True
    assert np.array_equal(got, mask)


def test_specks_of_skin_colour_beside_a_hand_are_not_its_edge() -> None:
    # Hard 1793 frames 72-85 at downsample 8: the left view's fingertips lie over a
    # skin-coloured panel, and specks of it that changed with the camera's noise fall in the
    # hand's ring of empty cells (146 of them, 1 px in u, 30-50 mm in depth). The hand's own
    # ragged edge, 1-2 px bumps joined to it, is its skin; the specks, not joined, are not.
    import cv2

    rng = np.random.default_rng(5)
    hand = np.zeros((160, 200), np.uint8)
    cv2.circle(hand, (100, 80), 22, 1, -1)
    hand = hand > 0
    yy, xx = np.mgrid[:160, :200]
    dist = np.hypot(xx - 100, yy - 80)
    bumps = (dist > 22) & (dist <= 24) & (xx > 110) & (rng.random(hand.shape) < 0.5)
    _, pieces = cv2.connectedComponents((hand | bumps).astype(np.uint8), connectivity=4)
    edge = pieces == pieces[80, 100]
    bumps &= edge
    specks = (dist >= 26) & (dist <= 34) & (xx > 100) & (rng.random(hand.shape) < 0.2)
    blobs = skin_blobs.find_blobs(edge | specks, downsample=8, open_cells=True)
    b = _blob_over(blobs, (100, 80))
    xs, ys = skin_blobs.blob_pixels(blobs, b, follow_thick=True)
    got = np.zeros_like(hand)
    got[ys, xs] = True
    assert bumps.sum() > 20 and specks.sum() > 100
    assert np.array_equal(got, edge)
    # A face's ring keeps what its cells' ring holds: only hands are held to it.
    xs, ys = skin_blobs.blob_pixels(blobs, b, follow=True)
    assert np.count_nonzero(specks[ys, xs]) > 0


@pytest.mark.parametrize("downsample", [1, 4, 8])
def test_a_speckled_edge_and_an_off_colour_rim_stay_with_the_hand(downsample: int) -> None:
    # A hand before a skin-coloured wall (hard 1630): along its upper edge the skin mask is
    # pitted where the wall's colour meets the skin's, and that band's colour is 0.03 off the
    # rest. Thin to an opening, but no tail: it is the hand (the split took up to 70 % of
    # such hands, and their centres up to 10 px with them). Nor is a short bump of the
    # outline whose colour JPEG mixed with the room's (easy 1628 lost 3-10 % of its hands).
    import cv2

    rng = np.random.default_rng(3)
    disc = np.zeros((240, 320), np.uint8)
    cv2.circle(disc, (160, 120), 26, 1, -1)
    cv2.ellipse(disc, (187, 120), (9, 5), 0.0, 0, 360, 1, -1)      # the bump, 9 px out
    disc = disc > 0
    yy, xx = np.mgrid[:240, :320]
    band = disc & (yy < 104)
    mask = disc & ~(band & (rng.random(disc.shape) < 0.25))
    r = np.where(mask, 0.44, 0.33)
    r[band] = 0.47
    r[disc & (xx > 184)] = 0.49
    image = np.clip(_bgr_of(r, np.full(r.shape, 0.31)), 0, 255).astype(np.uint8)
    plain = skin_blobs.find_blobs(mask, downsample=downsample, open_cells=True)
    split = _hand_blob(mask, downsample, image)
    b0, b1 = _blob_over(plain, (160, 120)), _blob_over(split, (160, 120))
    assert split.areas_px[b1] == plain.areas_px[b0]
    assert np.array_equal(split.centroids_px[b1], plain.centroids_px[b0])


@pytest.mark.parametrize("downsample", [1, 4])
def test_a_hand_cut_by_the_border_keeps_its_pixels_and_loses_its_stripe(downsample: int
                                                                         ) -> None:
    # A hand half below the image's bottom edge, with a stripe up the sleeve: its inscribed
    # radius is measured to its own edges, not the border's (which would halve it) nor as if
    # it went on for ever below (which would make most of the hand thin).
    import cv2

    mask = np.zeros((240, 320), np.uint8)
    cv2.circle(mask, (160, 236), 24, 1, -1)
    cv2.line(mask, (160, 236), (100, 120), 1, 7)
    mask = mask > 0
    disc = np.zeros((240, 320), np.uint8)
    cv2.circle(disc, (160, 236), 24, 1, -1)
    hand = disc > 0
    split = _hand_blob(mask, downsample)
    b = _blob_over(split, (160, 230))
    ys, xs = np.nonzero(hand)
    assert abs(split.areas_px[b] - hand.sum()) <= 0.05 * hand.sum()
    assert split.centroids_px[b] == pytest.approx([xs.mean(), ys.mean()], abs=1.0)
    stripe = _blob_over(split, (115, 149))
    assert stripe != b


# ---------------------------------------------------------------------------- prediction


def test_predictor_is_exact_on_constant_acceleration_and_widens_after_misses() -> None:
    t = blob_prediction.Track2D()
    for k in range(3):
        t = t.observed(k, np.array([10.0 + 2.0 * k + 0.5 * k * k, 50.0 - 3.0 * k]))
    assert np.allclose(t.predict(3), [10 + 6 + 4.5, 41.0])
    # After a miss the last centre, not the curve: one wrong observation (a hand's fragment)
    # bent it off the image, and the hand was lost for four frames (hard 1013, frames 89-93).
    assert np.allclose(t.predict(4), [10.0 + 4.0 + 2.0, 44.0])
    kw = dict(margin_px=10.0, growth=2.0)
    centre, half = blob_prediction.search_window(t, 3, (640, 480), **kw)
    assert half == 10.0 and np.allclose(centre, [20.5, 41.0])
    halves = []
    for _ in range(6):
        t = t.missed(forget_after=10)
        halves.append(blob_prediction.search_window(t, 3, (640, 480), **kw)[1])
    assert halves[:5] == [20.0, 40.0, 80.0, 160.0, 320.0] and halves[5] == np.inf
    assert t.missed(forget_after=t.misses + 1) == blob_prediction.Track2D()   # starts afresh
    assert blob_prediction.search_window(blob_prediction.Track2D(), 0, (640, 480), **kw) == \
        (None, np.inf)


def test_predictor_takes_no_velocity_across_a_miss() -> None:
    # Standard 1780 at 8: the other hand at the image's bottom in frame 0, then three misses,
    # then the hand itself in frame 4. The line through frames 0 and 4 put frame 5's window
    # 100 px above the hand, off the image, and lost it there. (Here the track sees the other
    # hand in frames 0 and 1: one sighting alone it forgets at the miss.)
    t = blob_prediction.Track2D().observed(0, np.array([230.0, 470.0]))
    t = t.observed(1, np.array([233.0, 474.0]))
    for _ in range(3):
        t = t.missed(forget_after=10)
    t = t.observed(4, np.array([475.0, 91.0]))
    assert np.allclose(t.predict(5), [475.0, 91.0])
    # From the second frame after it, the run since the miss: linear through frames 4 and 5.
    t = t.observed(5, np.array([480.0, 95.0]))
    assert np.allclose(t.predict(6), [485.0, 99.0])
    t = t.observed(6, np.array([486.0, 98.0]))
    assert np.allclose(t.predict(7), [493.0, 100.0])   # second order through 4, 5 and 6


def test_a_track_seen_in_one_frame_only_is_forgotten_at_its_first_miss() -> None:
    # Standard 1780 at 8: frame 0, with nothing to go by, took the other hand at the image's
    # bottom; the hand's window stayed about it, growing, for three frames while the hand was
    # at the top. A find the next frame does not confirm leaves the whole image to search.
    kw = dict(margin_px=48.0, growth=2.0)
    once = blob_prediction.Track2D().observed(0, np.array([233.0, 474.0])).missed(forget_after=4)
    assert once == blob_prediction.Track2D()
    assert blob_prediction.search_window(once, 1, (640, 480), **kw) == (None, np.inf)
    # Seen in two frames, a miss (frame 2) widens the window about it.
    twice = blob_prediction.Track2D().observed(0, np.array([233.0, 474.0])).observed(
        1, np.array([235.0, 470.0])).missed(forget_after=4)
    centre, half = blob_prediction.search_window(twice, 3, (640, 480), **kw)
    assert half == 96.0 and np.allclose(centre, [235.0, 470.0])


# ---------------------------------------------------------------------------- silhouette


def test_background_subtraction_ignores_a_global_brightness_change() -> None:
    rng = np.random.default_rng(3)
    bg = rng.integers(60, 200, (60, 80, 3)).astype(np.uint8)
    frame = np.clip(bg.astype(float) * 1.25, 0, 255).astype(np.uint8)
    frame[20:40, 30:50] = (20, 200, 40)
    fg = foreground.foreground_mask(frame, bg, threshold=28, closing_kernel_px=5)
    assert fg[20:40, 30:50].all()
    assert fg.sum() == 400
    naive = np.abs(frame.astype(int) - bg).max(axis=-1) > 28
    assert naive.sum() > 1000   # without the gain the whole room would be foreground


def test_a_hand_before_a_panel_of_its_colour_is_kept_by_its_shading(settings) -> None:
    # A wooden panel with the chromaticity of skin; the hand before it is only darker (shading),
    # by less than the silhouette threshold: it must still be skin, the panel itself not.
    panel = (100, 130, 185)
    bg = _image(40, 60)
    bg[:, 30:] = panel
    frame = bg.copy()
    frame[10:30, 20:45] = (88, 115, 163)   # same r, g; at most 22 levels darker
    background = segmentation.prepare_background(bg, settings.segment.skin)
    diff = foreground.background_difference(frame, bg)
    skin = skin_colour.skin_mask(frame, settings.segment.skin)
    assert not (diff[10:30, 30:45] > 28).any()   # the silhouette misses it before the panel
    changed = diff > settings.segment.skin_change_threshold
    kept = segmentation.subject_skin(skin, background, changed)
    assert kept[10:30, 20:45].all()
    assert not kept[:, 45:].any() and not kept[:8, 30:].any()


def test_a_hand_barely_darker_than_its_panel_keeps_the_pixels_it_encloses(settings) -> None:
    # The same panel; the hand before it is darker by about the camera's noise level, so only
    # some of its pixels pass `changed` (hard 1630: the speckle fills too few of the grid's
    # cells and the hand falls apart). The unchanged holes it encloses are its own; the panel
    # around it, unchanged, stays out right up to the hand's edges: no more than the noise's
    # own specks (1.4 % of it changed), far from the hand or near it.
    import cv2

    rng = np.random.default_rng(11)
    panel = np.array([100.0, 130.0, 185.0])

    def shot(dark=None) -> np.ndarray:
        img = np.tile(panel, (60, 90, 1))
        if dark is not None:
            img[dark] *= 0.94
        return np.clip(img + rng.normal(0.0, 2.5, img.shape), 0, 255).astype(np.uint8)

    hand = np.zeros((60, 90), bool)
    hand[15:45, 25:60] = True
    bg, frame = shot(), shot(hand)
    background = segmentation.prepare_background(bg, settings.segment.skin)
    changed = foreground.background_difference(frame, bg) > settings.segment.skin_change_threshold
    assert 0.5 < changed[hand].mean() < 0.75          # speckled
    skin = skin_colour.skin_mask(frame, settings.segment.skin)
    assert skin.mean() > 0.95                          # all of it skin-coloured
    kept = segmentation.subject_skin(skin, background, changed)
    inner = np.zeros_like(hand)
    inner[17:43, 27:58] = True
    assert kept[inner].mean() > 0.97
    near = cv2.dilate(hand.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool) & ~hand
    assert kept[near].mean() < 0.03
    assert kept[~hand & ~near].mean() < 0.025


def test_the_change_threshold_is_the_cameras_measured_noise_capped_by_the_config() -> None:
    # Median difference of pure noise, times the factor; a subject over a third of the image
    # hardly moves it; never above `at_most`, never below 3 grey levels; factor 0: `at_most`.
    rng = np.random.default_rng(3)

    def difference(sigma: float) -> np.ndarray:
        bg = rng.normal(128.0, sigma, (240, 320, 3))
        return np.abs(bg - rng.normal(128.0, sigma, bg.shape)).max(axis=-1).astype(np.float32)

    quiet, noisy = difference(1.0), difference(3.0)
    assert foreground.change_threshold(quiet, at_most=10.0, noise_factor=3.0) == \
        pytest.approx(3.0 * np.median(quiet), rel=0.03)
    assert 4.5 < foreground.change_threshold(quiet, at_most=10.0, noise_factor=3.0) < 6.0
    with_subject = quiet.copy()
    with_subject[:, :110] = 90.0
    assert foreground.change_threshold(with_subject, at_most=10.0, noise_factor=3.0) < 8.0
    assert foreground.change_threshold(noisy, at_most=10.0, noise_factor=3.0) == 10.0
    assert foreground.change_threshold(quiet, at_most=10.0, noise_factor=0.0) == 10.0
    assert foreground.change_threshold(np.zeros((48, 64), np.float32), at_most=10.0,
                                       noise_factor=3.0) == 3.0


def test_a_hand_before_its_panel_in_a_quiet_camera_is_whole(settings, rig) -> None:
    # Easy 1637: the hand held up before a wooden panel of its own colour differs from it by
    # 8 grey levels at most, in a camera whose noise is half the hard sessions'. The fixed 10
    # grey levels of `skin_change_threshold` keep a speck of it in ten: the hand falls apart on
    # the grid (84 % found at downsample 8, p90 35 mm). Three times this camera's measured
    # noise, where most of a pixel's neighbours changed as much, keeps it, and leaves the panel
    # around it out.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 150.0, -100.0]
    panel_bgr = np.array([100.0, 130.0, 185.0])
    rng = np.random.default_rng(17)

    def noisy(img: np.ndarray) -> np.ndarray:
        return np.clip(img + rng.normal(0.0, 1.0, img.shape), 0, 255).astype(np.uint8)

    frames, backgrounds, shapes = [], [], []
    for cam in segmentation.CAMERAS:
        camera = rig.camera(cam)
        u, v = (int(round(t)) for t in camera.project(hand[None])[0])
        room = _image(480, 640).astype(np.float64)
        room[v - 60:v + 60, u - 45:u + 70] = panel_bgr
        backgrounds.append(noisy(room))
        room[foreground.body_part_mask(head, settings.subject, camera, (640, 480), "torso")] = \
            SHIRT_BGR
        _paint_face(room, camera, head)
        mask = np.zeros((480, 640), np.uint8)
        cv2.ellipse(mask, (u, v), (24, 16), 10.0, 0, 360, 1, -1)
        room[mask > 0] = panel_bgr - [5.0, 6.0, 8.0]
        frames.append(noisy(room))
        shapes.append(mask > 0)

    def segment(noise_factor: float) -> segmentation.FrameSegmentation:
        seg = replace(settings.segment, skin_change_noise_factor=noise_factor)
        res, _ = segmentation.segment_frame(
            0, tuple(frames), segmentation.prepare_backgrounds(tuple(backgrounds), seg), rig,
            segmentation.SegmentState(), settings=seg, subject=settings.subject)
        return res

    res = segment(3.0)
    for c in range(2):
        ys, xs = np.nonzero(shapes[c])
        assert res.views[c].hand_blob >= 0, c
        # Less its rim, 2-3 px (the price of keeping JPEG's streaks out), and nothing more.
        assert 0.65 * xs.size < res.views[c].hand_area_px <= xs.size, c
        assert res.views[c].hand_px == pytest.approx([xs.mean(), ys.mean()], abs=0.5), c
    assert np.linalg.norm(res.hand_mm - hand) < 10.0
    fixed = segment(0.0)
    assert any(v.hand_blob < 0 or v.hand_area_px < 0.8 * s.sum()
               for v, s in zip(fixed.views, shapes, strict=True))


def test_a_wall_just_outside_the_skin_box_leaves_no_specks_of_skin(settings) -> None:
    # A pink wall at r = 0.396, just below the box's 0.40: the camera's noise puts a speck of
    # it in the box in every frame, unchanged from the empty room at the noise level. Those
    # specks joined the face's ragged edge (easy 1607's head sat 2 px off in one view). The
    # room's skin-coloured patches take in what lies within 0.01 of the box; a hand before the
    # wall has changed and stays skin.
    rng = np.random.default_rng(5)
    wall = np.array([137.0, 135.0, 178.0])

    def shot() -> np.ndarray:
        return np.clip(wall + rng.normal(0.0, 2.0, (80, 120, 3)), 0, 255).astype(np.uint8)

    bg, frame = shot(), shot()
    frame[20:60, 40:80] = SKIN_BGR
    skin_settings = settings.segment.skin
    skin = skin_colour.skin_mask(frame, skin_settings)
    on_wall = np.ones((80, 120), bool)
    on_wall[18:62, 38:82] = False
    assert skin[on_wall].mean() > 0.05          # the noise alone makes the wall "skin"
    changed = foreground.background_difference(frame, bg) > settings.segment.skin_change_threshold
    background = segmentation.prepare_background(bg, skin_settings)
    kept = segmentation.subject_skin(skin, background, changed)
    assert kept[20:60, 40:80].all()
    assert kept[on_wall].mean() < 0.01
    # The room's skin as the box alone gives it keeps the specks.
    strict = replace(background, skin=skin_colour.skin_mask(bg, skin_settings))
    assert segmentation.subject_skin(skin, strict, changed)[on_wall].mean() > 0.1


def _ellipse(h: int, w: int, centre, axes, angle_deg: float = 0.0) -> np.ndarray:
    import cv2

    img = np.zeros((h, w), np.uint8)
    cv2.ellipse(img, (int(centre[0]), int(centre[1])), axes, angle_deg, 0, 360, 1, -1)
    return img.astype(bool)


@pytest.mark.parametrize("hand_centre, max_mm", [("coverage", 3.0), ("centroid", None)])
def test_a_poster_behind_the_hand_in_one_view_does_not_move_it_in_depth(settings, rig,
                                                                       hand_centre, max_mm
                                                                       ) -> None:
    # A hand held out sideways, its tip beside a red poster that only the left camera sees
    # behind it: the tip's mixed pixels there are skin-coloured, along the grey wall they are
    # not. The centre of mass moves towards the poster in the left view only, which is depth;
    # weighing the edge by its share of skin (`coverage`) does not move it.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [520.0, 120.0, 60.0]
    seg = replace(settings.segment, downsample=4, hand_centre=hand_centre)
    rooms, frames = [], []
    for c, cam in enumerate(segmentation.CAMERAS):
        camera = rig.camera(cam)
        frame = _person_frames(rig, settings, head, hand + [0.0, 0.0, 1e6])[c]
        room = _image(480, 640)
        u, v = camera.project(hand[None])[0]
        if c == 0:
            for img in (room, frame):
                cv2.rectangle(img, (int(u) + 14, int(v) - 60), (int(u) + 90, int(v) + 60),
                              (70, 75, 190), -1)
        axes = _seen_px(camera, hand, 80.0)[0], _seen_px(camera, hand, 40.0)[1]
        cv2.ellipse(frame, (int(round(u * 16)), int(round(v * 16))), (axes[0] * 16, axes[1] * 16),
                    0, 0, 360, SKIN_BGR, -1, cv2.LINE_AA, 4)
        blur = [cv2.GaussianBlur(img, (0, 0), 0.8) for img in (room, frame)]
        rooms.append(blur[0])
        frames.append(blur[1])
    backgrounds = segmentation.prepare_backgrounds(tuple(rooms), seg)
    state = segmentation.SegmentState()
    for k in range(3):
        res, state = segmentation.segment_frame(k, tuple(frames), backgrounds, rig, state,
                                                settings=seg, subject=settings.subject)
    assert res.views[0].hand_blob >= 0 and res.views[1].hand_blob >= 0
    error = float(np.linalg.norm(res.hand_mm - hand))
    if max_mm is None:
        assert error > 8.0       # the binary blob's centre (11 mm): the test tells them apart
    else:
        assert error < max_mm


def test_hand_centre_comes_from_its_own_outline_not_the_sleeve_or_the_wrist() -> None:
    h, w, centre = 120, 160, (80, 60)
    hand = _ellipse(h, w, centre, (30, 12), 10.0)
    # A sleeve (foreground, not skin) hides the hand's wrist end: the centre of mass moves
    # towards the fingers, the fitted outline does not.
    sleeve = np.zeros((h, w), bool)
    sleeve[:, :62] = True
    skin = hand & ~sleeve
    ys, xs = np.nonzero(skin)
    fit = skin_blobs.hand_outline_centre(xs, ys, skin | sleeve)
    assert np.hypot(xs.mean() - 80, ys.mean() - 60) > 3
    assert fit == pytest.approx(centre, abs=1.0)
    # A strip of bare wrist between sleeve and hand joins the blob: dropped as too thin.
    wrist = np.zeros((h, w), bool)
    wrist[57:64, 30:55] = True
    sleeve2 = np.zeros((h, w), bool)
    sleeve2[50:72, :30] = True
    skin = hand | wrist
    ys, xs = np.nonzero(skin)
    fit = skin_blobs.hand_outline_centre(xs, ys, skin | sleeve2)
    assert np.hypot(xs.mean() - 80, ys.mean() - 60) > 3
    assert fit == pytest.approx(centre, abs=1.0)
    # A hand in front of the torso: nothing tells sleeve from body, so no fit (centroid).
    ys, xs = np.nonzero(hand)
    assert skin_blobs.hand_outline_centre(xs, ys, np.ones((h, w), bool)) is None


def test_a_hand_partly_behind_the_face_is_whole_by_its_outline(settings) -> None:
    # A hand beside the face, its inner half behind the face's edge: the skin left once the
    # face is taken out is under half the usual hand. Its own outline (the edge against the
    # face left out) is a whole hand. A hand cut short against the background is not whole.
    h, w = 160, 200
    seg = settings.segment
    hand = _ellipse(h, w, (115, 80), (16, 30), 0.0)
    face = _ellipse(h, w, (78, 80), (40, 50), 0.0)
    usual = (float(hand.sum()),) * 6
    piece = hand & ~face
    assert piece.sum() < 0.5 * hand.sum()
    blobs = skin_blobs.find_blobs(piece, downsample=4)
    k = int(np.argmax(blobs.areas_px))
    assert not segmentation._usual_area(skin_blobs.measure_part(blobs, k).area_px, usual)
    assert segmentation._whole_hand(blobs, k, usual, piece | face, seg)
    assert not segmentation._whole_hand(blobs, k, usual, piece, seg)   # cut against the room


def _part_of(mask: np.ndarray) -> skin_blobs.BlobPart:
    ys, xs = np.nonzero(mask)
    return skin_blobs.pixels_part(xs.astype(np.int64), ys.astype(np.int64))


def _complete(this: np.ndarray, other: np.ndarray) -> np.ndarray:
    p, o = _part_of(this), _part_of(other)
    return skin_blobs.complete_cut_centre(p.uv_px, p, o.uv_px, o, (this.shape[1], this.shape[0]))


def test_a_blob_cut_by_the_border_takes_its_centre_from_the_other_view() -> None:
    # The other view sees a hand 40 px long whole (centre u = 40). In this view its centre is
    # at u = 90 and the right border (u = 99) cuts it; this view sees it wider, and shorter
    # (foreshortened), and a sleeve may hide its inner end. The centroid of what is left lies
    # inside; the other's offset from the inner edge is right only when both views see it
    # alike (the first case) and puts it 5-11 px too far out otherwise.
    h, w = 60, 100
    other = _ellipse(h, w, (40, 30), (20, 8))
    for length, sleeve in ((20, 0), (14, 0), (14, 5), (20, 5)):
        this = _ellipse(h, w, (90, 32), (length, 11))
        this[:, : 90 - length + sleeve] = False
        fixed = _complete(this, other)
        assert abs(fixed[0] - 90.0) <= 3.0, (length, sleeve, fixed)
        assert fixed[1] == pytest.approx(32.0, abs=0.5)
        # Its mirror image, cut by the left border, the same.
        mirrored = _complete(this[:, ::-1], other[:, ::-1])
        assert mirrored == pytest.approx([w - 1 - fixed[0], fixed[1]])
    # The same with the roles turned: the whole one keeps its centroid; so does a blob cut in
    # both views on the same axis where it is no shorter than the other (it only touches).
    this = _ellipse(h, w, (90, 32), (20, 11))
    assert _complete(other, this) == pytest.approx(_part_of(other).uv_px)
    assert _complete(this, this) == pytest.approx(_part_of(this).uv_px)
    # Cut on the same side in both views (a hand below the bottom of both images): the view
    # that sees less of it takes the other's offset from the inner edge, so both name the same
    # point of the hand; the one that sees more keeps its centroid.
    more, less = np.zeros((h, w), bool), np.zeros((h, w), bool)
    more[35:, 20:41] = True
    less[48:, 50:71] = True
    assert _complete(less, more) == pytest.approx([60.0, 48.0 + (47.0 - 35.0)])
    assert _complete(more, less) == pytest.approx(_part_of(more).uv_px)
    # Cut on opposite sides (the top in one view, the bottom in the other): both stay.
    top = np.zeros((h, w), bool)
    top[:11, 50:71] = True
    assert _complete(top, more) == pytest.approx(_part_of(top).uv_px)
    # Touching the border but as long as the whole one (here it took in something else
    # above): nothing was cut, the centroid stays.
    long = np.zeros((h, w), bool)
    long[:41, 50:71] = True
    assert _complete(long, _ellipse(h, w, (40, 30), (10, 20))) \
        == pytest.approx(_part_of(long).uv_px)


def test_a_slanting_blob_cut_in_one_view_takes_its_centre_across_the_cut_too() -> None:
    # A hand slanting 30 deg from the vertical, seen whole in the other view (centre (40, 60))
    # and with its centre at (70, 93) here, where the bottom border (v = 99) cuts off its lower
    # 20 px. What is left leans towards its top end's side: its centroid lies 3-4 px off the
    # centre in u, 40-80 mm of depth across a stereo pair. Along the cut and across it the fixed
    # centre is within a pixel; the same mirrored in v (the top border), and transposed (the
    # right border cutting a hand slanting from the horizontal).
    h, w = 100, 120
    other = _ellipse(h, w, (40, 60), (10, 28), 30.0)
    this = _ellipse(h, w, (70, 93), (10, 28), 30.0)
    centroid = _part_of(this).uv_px
    assert abs(centroid[0] - 70.0) > 3.0 and abs(centroid[1] - 93.0) > 6.0
    assert _complete(this, other) == pytest.approx([70.0, 93.0], abs=1.0)
    assert _complete(this[::-1], other[::-1]) == pytest.approx([70.0, h - 1 - 93.0], abs=1.0)
    wide = np.zeros((w, w), bool)
    wide[:, :h] = this.T
    wide_other = np.zeros((w, w), bool)
    wide_other[:, :h] = other.T
    assert _complete(wide[:, :h], wide_other[:, :h]) == pytest.approx([93.0, 70.0], abs=1.0)
    # Cut across as well (a corner): each axis has only its own cut's fix, not the other's.
    corner = _part_of(_ellipse(h, w, (112, 93), (10, 28), 30.0))
    whole = _part_of(other)
    along = [skin_blobs._centre_by_profile((corner.xs, corner.ys), corner.uv_px,
                                           (whole.xs, whole.ys), whole.uv_px, a, True)[a]
             for a in range(2)]
    assert skin_blobs.complete_cut_centre(corner.uv_px, corner, whole.uv_px, whole, (w, h)) \
        == pytest.approx(along)


def test_a_blob_cut_alike_in_both_views_takes_its_centre_from_its_last_whole_self() -> None:
    # A hand 60 px long, its centre 30 px below its top, seen whole at frame 10; at frame 14
    # the bottom border leaves its top 25 px: the centroid of that lies 17 px above the centre.
    h, w = 100, 120
    whole = _part_of(_ellipse(h, w, (60, 50), (12, 30)))
    assert skin_blobs.centre_reach(whole.uv_px, whole) == \
        pytest.approx([12.0, 30.0, 12.0, 30.0], abs=0.5)
    reach = (10, whole.uv_px, whole)
    low = _ellipse(h, w, (62, 105), (12, 30))     # its centre 6 px below the image
    cut = _part_of(low)
    assert skin_blobs.cut_sides(cut, (w, h)).tolist() == [False, False, False, True]
    assert cut.uv_px[1] < 105 - 15
    got = skin_blobs.remembered_cut_centre(cut.uv_px, cut, reach, 14, (w, h))
    assert got == pytest.approx([cut.uv_px[0], 105.0], abs=1.0)
    assert not skin_blobs.in_image(got, (w, h)) and skin_blobs.in_image(whole.uv_px, (w, h))
    # the same cut by the top border (mirrored), and by the left one (transposed)
    flipped = _part_of(low[::-1])
    assert skin_blobs.remembered_cut_centre(flipped.uv_px, flipped, reach, 14, (w, h)) == \
        pytest.approx([cut.uv_px[0], h - 1 - 105.0], abs=1.0)
    # lying across, leaving by the left border: from the inner (right) edge
    across = _part_of(_ellipse(h, w, (60, 50), (30, 12)))
    left = _part_of(_ellipse(h, w, (-6, 50), (30, 12)))
    assert skin_blobs.cut_sides(left, (w, h)).tolist() == [True, False, False, False]
    assert skin_blobs.remembered_cut_centre(
        left.uv_px, left, (10, across.uv_px, across), 14, (w, h)) == \
        pytest.approx([-6.0, 50.0], abs=1.0)
    # slanting 30 deg: the centroid of what is left lies 3-4 px off across the cut too
    slant = _part_of(_ellipse(h, w, (60, 50), (10, 28), 30.0))
    slant_cut = _part_of(_ellipse(h, w, (70, 93), (10, 28), 30.0))
    assert abs(slant_cut.uv_px[0] - 70.0) > 3.0
    assert skin_blobs.remembered_cut_centre(slant_cut.uv_px, slant_cut, (10, slant.uv_px, slant),
                                            14, (w, h)) == pytest.approx([70.0, 93.0], abs=1.0)
    # too long ago, or nothing taken (a blob that only touches the border): no change
    assert skin_blobs.remembered_cut_centre(cut.uv_px, cut, reach, 41, (w, h)) is None
    assert skin_blobs.remembered_cut_centre(cut.uv_px, cut, None, 14, (w, h)) is None
    small = _part_of(_ellipse(h, w, (60, 50), (12, 5), 30.0))
    assert skin_blobs.remembered_cut_centre(cut.uv_px, cut, (10, small.uv_px, small), 14,
                                            (w, h)) == pytest.approx(cut.uv_px)
    # both views cut at the bottom are alike; the bottom in one and the top in the other not
    assert skin_blobs.cut_alike(cut, cut, (w, h))
    assert not skin_blobs.cut_alike(cut, flipped, (w, h))
    assert not skin_blobs.cut_alike(whole, cut, (w, h))


def test_silhouette_values_roi_and_body_area(settings, rig) -> None:
    head = np.array([0.0, -150.0, 1600.0])
    cam = rig.camera("left")
    area = foreground.body_area_mask(head, settings.subject, cam, rig.image_size_px,
                                       margin_px=2)
    u, v = cam.project(head + [0, 400, 0])   # the chest
    assert area[int(v), int(u)]
    hand = np.array([-400.0, -100.0, 1300.0])
    shoulder = head + np.array(settings.subject.shoulder_from_head_mm)
    roi = foreground.arm_roi(shoulder, hand, settings.subject, cam, rig.image_size_px,
                               margin_mm=100)
    for p in (shoulder, hand):
        pu, pv = cam.project(p)
        assert roi[0] <= pu < roi[2] and roi[1] <= pv < roi[3]
    fg = np.ones(area.shape, bool)
    sil = foreground.arm_silhouette(fg, area, roi)
    assert set(np.unique(sil)) == {0, 1, 2}
    assert sil[int(v), int(u)] == 2
    assert not sil[:, : roi[0]].any() and not sil[roi[3]:].any()


# ---------------------------------------------------------------------------- the stage


def _truth_errors(out: Path, session: Path) -> dict[str, np.ndarray]:
    """Per-frame 3-D errors (mm) of head and hand against ground truth, NaN where not found,
    and which frames have each visible (> half its pixels) in both views."""
    p = triangulation.read_points3d(out / "points3d.csv", max_reproj_px=np.inf)
    gt = np.genfromtxt(session / "ground_truth.csv", delimiter=",", names=True)
    vis = np.genfromtxt(session / "truth" / "visibility.csv", delimiter=",", names=True)
    out_d = {}
    for part in ("head", "hand"):
        truth = np.stack([gt[f"{part}_{a}"] for a in "xyz"], axis=1)
        out_d[part] = np.linalg.norm(getattr(p, f"{part}_mm") - truth, axis=1)
        out_d[f"{part}_visible"] = (vis[f"{part}_visible_left"] > 0.5) & \
            (vis[f"{part}_visible_right"] > 0.5)
    return out_d


def _figures(e: dict[str, np.ndarray], part: str) -> tuple[float, float, float]:
    """Found rate where visible in both views, median and 90th percentile error (mm)."""
    err = e[part][e[f"{part}_visible"]]
    found = np.isfinite(err)
    return float(found.mean()), float(np.median(err[found])), float(np.percentile(err[found], 90))


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory) -> tuple[Path, dict]:
    """segment + triangulate on the committed sample session with its true cameras."""
    out = tmp_path_factory.mktemp("s1_out")
    rig = read_rig(SAMPLE / "truth" / "cameras.yaml")
    pipeline.run_segment(SAMPLE, out=out, quiet=True, rig=rig)
    pipeline.run_triangulate(SAMPLE, out=out, quiet=True, rig=rig)
    return out, _truth_errors(out, SAMPLE)


def test_sample_session_artefacts(sample_run) -> None:
    out, _ = sample_run
    lines = (out / "segment" / "blobs.csv").read_text().splitlines()
    assert lines[0] == ",".join(segmentation.BLOBS_COLUMNS)
    assert len(lines) == 1 + 2 * 96
    assert lines[1].startswith("0,left,") and lines[2].startswith("0,right,")
    sil = SilhouetteReader(out / "segment" / "silhouettes.bin")
    assert len(sil) == 96 and sil.image_size_px == (640, 480)
    values = set(np.unique(sil.mask(40, "left")))
    assert {0, 1, 2} <= values <= {0, 1, 2, 3}
    # Frame 71 has the hand in front of the torso: the body template sees it there.
    assert (sil.mask(71, "left") == foreground.SIL_ARM_ON_BODY).any()
    assert (out / "config.used.yaml").exists()


def test_sample_session_never_takes_a_distractor(sample_run) -> None:
    # The wall's bar, disc and wooden panel are ~1 m behind the subject; the resting right hand
    # is beside the torso. No head or hand reported may be on the wall or at the right hand.
    from armcap_cli.synth_scene import draw_scene

    out, _ = sample_run
    scene = draw_scene(1, 96, "standard")  # the sample's scene (the renderer's own record)
    p = triangulation.read_points3d(out / "points3d.csv", max_reproj_px=np.inf)
    right_hand = np.array([scene.to_world(k, scene.body.right_hand) for k in range(96)])
    for part in ("head", "hand"):
        pts = getattr(p, f"{part}_mm")
        seen = np.all(np.isfinite(pts), axis=1)
        assert seen.sum() > 85, part
        assert np.all(pts[seen, 2] < scene.wall_z_mm - 500), part
        assert np.all(np.linalg.norm(pts[seen] - right_hand[seen], axis=1) > 200), part


def test_sample_session_acceptance_met(sample_run) -> None:
    # Issue 4: found in >= 98 % of the frames where visible in both views, 3-D error median
    # <= 15 mm and 90th percentile <= 30 mm, for head and hand. Measured: head 100 % 7.0/9.7,
    # hand 100 % 9.5/23.7 (hand p90 was 30.3 with the centre of mass and no temporal filter).
    _, e = sample_run
    for part in ("head", "hand"):
        found, med, p90 = _figures(e, part)
        assert found >= 0.98 and med <= 15 and p90 <= 30, (part, found, med, p90)


@pytest.mark.slow
@pytest.mark.parametrize("variant,seed", [("easy", 2), ("standard", 2)])
def test_rendered_session_meets_the_acceptance_figures(tmp_path, settings, variant, seed
                                                       ) -> None:
    from armcap_cli.synth_writer import write_session

    session = tmp_path / "s"
    write_session(session, seed=seed, n_frames=40, variant=variant, image_format="png",
                  force=True, progress=lambda it, total, desc: it, workers=1, n_views=2)
    out = tmp_path / "out"
    rig = read_rig(session / "truth" / "cameras.yaml")
    pipeline.run_segment(session, out=out, quiet=True, rig=rig)
    pipeline.run_triangulate(session, out=out, quiet=True, rig=rig)
    e = _truth_errors(out, session)
    for part in ("head", "hand"):
        found, med, p90 = _figures(e, part)
        assert found >= 0.98 and med <= 15 and p90 <= 30, (part, found, med, p90)


def _tiny_session(tmp_path: Path, n_frames: int = 4) -> Path:
    """The first frames of the sample session, its background and true cameras."""
    root = tmp_path / "tiny"
    for cam in ("left", "right"):
        (root / "frames" / cam).mkdir(parents=True)
        for k in range(n_frames):
            shutil.copy(SAMPLE / "frames" / cam / f"{k:06d}.jpg",
                        root / "frames" / cam / f"{k:06d}.jpg")
    shutil.copytree(SAMPLE / "background", root / "background")
    shutil.copy(SAMPLE / "session.yaml", root / "session.yaml")
    (root / "armcap").mkdir()
    shutil.copy(SAMPLE / "truth" / "cameras.yaml", root / "armcap" / "calibration.yaml")
    return root



def test_painted_distractors_are_rejected_by_shape_and_size(tmp_path, settings) -> None:
    # Skin patches painted into the frames only (so they are foreground, not room): a bar
    # (wrong shape), a small disc (wrong size) and a big panel (too big). Results must not move.
    root = _tiny_session(tmp_path)
    rig = read_rig(root / "armcap" / "calibration.yaml")
    pipeline.run_segment(root, quiet=True, rig=rig)
    clean = (root / "armcap" / "segment" / "blobs.csv").read_text()
    import cv2

    for cam in ("left", "right"):
        for k in range(4):
            path = root / "frames" / cam / f"{k:06d}.jpg"
            img = cv2.imread(str(path))
            cv2.rectangle(img, (380, 40), (470, 47), SKIN_BGR, -1)      # bar 90 x 8
            cv2.circle(img, (420, 300), 8, SKIN_BGR, -1)                # disc, ~200 px
            cv2.rectangle(img, (0, 0), (110, 330), SKIN_BGR, -1)        # panel ~37 000 px
            write_image(path.with_suffix(".png"), img)
            path.unlink()
    pipeline.run_segment(root, quiet=True, rig=rig)
    painted = (root / "armcap" / "segment" / "blobs.csv").read_text()
    for a, b in zip(clean.splitlines()[1:], painted.splitlines()[1:], strict=True):
        va = np.array([float(x) if x else np.nan for x in a.split(",")[2:8]])
        vb = np.array([float(x) if x else np.nan for x in b.split(",")[2:8]])
        assert a.split(",")[-1] == b.split(",")[-1] == "ok"
        assert np.allclose(va[[0, 1, 3, 4]], vb[[0, 1, 3, 4]], atol=1.0), (a, b)


def test_a_frame_without_skin_gets_statuses_and_the_run_goes_on(tmp_path) -> None:
    root = _tiny_session(tmp_path)
    for cam in ("left", "right"):
        bg = root / "background" / f"{cam}.jpg"
        shutil.copy(bg, root / "frames" / cam / "000002.jpg")   # the empty room: no skin
    result = CliRunner().invoke(main, ["-q", "triangulate", str(root)])
    assert result.exit_code == 0, result.output
    lines = (root / "armcap" / "points3d.csv").read_text().splitlines()
    assert len(lines) == 5
    assert lines[3] == "2,,,,,,,,,no_head"
    assert lines[1].endswith(",ok") and lines[4].endswith(",ok")
    blobs = (root / "armcap" / "segment" / "blobs.csv").read_text().splitlines()
    assert blobs[5] == "2,left,,,,,,,no_head"
    sil = SilhouetteReader(root / "armcap" / "segment" / "silhouettes.bin")
    assert len(sil) == 4 and not sil.mask(2, "right").any()


def test_a_session_without_a_head_in_any_frame_is_warned_of_on_stderr(tmp_path) -> None:
    # Every frame the empty room: the run succeeds and marks them, and says on stderr what to
    # look at; one frame with a head is no reason to warn.
    import warnings

    root = _tiny_session(tmp_path)
    for k in (0, 1, 2):
        for cam in ("left", "right"):
            shutil.copy(root / "background" / f"{cam}.jpg",
                        root / "frames" / cam / f"{k:06d}.jpg")
    with warnings.catch_warnings():   # the CLI prints warnings itself as "Warning: ..."
        warnings.simplefilter("always")
        result = CliRunner().invoke(main, ["segment", str(root)])
    assert result.exit_code == 0, result.output
    assert "segmented: 1 of 4 frames" in result.stdout and "Warning" not in result.output
    for cam in ("left", "right"):
        shutil.copy(root / "background" / f"{cam}.jpg", root / "frames" / cam / "000003.jpg")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        result = CliRunner().invoke(main, ["segment", str(root)])
    assert result.exit_code == 0, result.output
    assert "segmented: 0 of 4 frames" in result.stdout
    assert "no frame has a head in both views" not in result.stdout
    assert f"Warning: {root}: no frame has a head in both views" in result.stderr
    assert "segment.skin's box (r 0.4..0.6, g 0.25..0.36)" in result.stderr
    lines = (root / "armcap" / "segment" / "blobs.csv").read_text().splitlines()
    assert len(lines) == 9 and all(line.endswith(",no_head") for line in lines[1:])


def test_missing_calibration_is_an_error_that_says_what_to_do(tmp_path) -> None:
    root = _tiny_session(tmp_path)
    (root / "armcap" / "calibration.yaml").unlink()
    result = CliRunner().invoke(main, ["segment", str(root)])
    assert result.exit_code == 1
    assert result.output.strip() == (f"Error: {root / 'armcap' / 'calibration.yaml'}: not found; "
                                     "run `armcap calibrate` first")


def test_missing_background_names_the_file(tmp_path) -> None:
    root = _tiny_session(tmp_path)
    (root / "background" / "right.jpg").unlink()
    with pytest.raises(SessionLayoutError, match=r"background/right\.png: missing; background "
                       "subtraction needs an image of the empty scene from the right camera"):
        pipeline.run_segment(root, quiet=True)
    assert not (root / "armcap" / "segment" / "blobs.csv").exists()


def test_background_of_another_size_is_an_error(tmp_path) -> None:
    import cv2

    root = _tiny_session(tmp_path)
    bg = root / "background" / "left.jpg"
    cv2.imwrite(str(bg), cv2.resize(cv2.imread(str(bg)), (320, 240)))
    result = CliRunner().invoke(main, ["segment", str(root)])
    assert result.exit_code == 1
    assert "background/left.jpg: 320x240 px but the frames are 640x480" in result.output


def test_debug_frame_writes_the_picture(tmp_path) -> None:
    root = _tiny_session(tmp_path, n_frames=3)
    result = CliRunner().invoke(main, ["segment", str(root), "--debug-frame", "1"])
    assert result.exit_code == 0, result.output
    import cv2

    pic = cv2.imread(str(root / "armcap" / "segment" / "debug_000001.png"))
    assert pic.shape == (3 * 480, 2 * 640, 3)
    result = CliRunner().invoke(main, ["segment", str(root), "--debug-frame", "7"])
    assert result.exit_code == 1 and "--debug-frame 7: the session has 3 frames" in result.output


def test_settings_schema_knows_the_new_keys() -> None:
    keys = config_mod.known_keys()
    for k in ("segment.open_cells", "segment.pair_max_reproj_px", "segment.reach_tolerance_mm",
              "segment.min_torso_support", "segment.min_face_share",
              "segment.skin.min_relative_intensity",
              "segment.skin_change_threshold", "segment.skin_change_noise_factor",
              "segment.skin.balance_cameras",
              "segment.skin.balance_max_gain", "segment.skin.adapt_to_face",
              "segment.skin.adapt_max_widening", "segment.skin.adapt_margin",
              "segment.skin.hair_relative_intensity", "segment.skin.adapt_to_clothes"):
        assert k in keys


def _frozen_frame(name: str, frame: int):
    """A one-frame session of tests/data/NAME (see its SOURCE.md): its settings, the stereo
    pair, the prepared backgrounds, the rendering rig and the frame's true joints (name ->
    (3,) mm)."""
    import csv

    from armcap_cli.session import open_session, read_background, read_image

    root = Path(__file__).parent / "data" / name
    s = config_mod.load_config(session_yaml=root / "session.yaml").settings
    frames = tuple(read_image(root / "frames" / cam / f"{frame:06d}.jpg")
                   for cam in segmentation.CAMERAS)
    backgrounds = segmentation.prepare_backgrounds(
        tuple(read_background(open_session(root), (640, 480))), s.segment)
    with open(root / "ground_truth.csv", encoding="utf-8") as f:
        row = next(csv.DictReader(f))
    truth = {j: np.array([float(row[f"{j}_{a}"]) for a in "xyz"])
             for j in ("head", "shoulder", "elbow", "hand")}
    return s, frames, backgrounds, read_rig(root / "truth" / "cameras.yaml"), truth


def test_a_hand_the_grid_cut_is_paired_on_its_pixels_centres(settings) -> None:
    # Hard 1639, frame 17 (tests/data/hard1639_frame17/SOURCE.md): the grid keeps half of an
    # edge-on hand in the left view, its centre 14 px off, and the pair lies beyond the arm's
    # reach. Paired on the centres of the blobs' full-resolution pixels, as the hand's will be
    # measured, it is in reach, and the hand is found.
    s, frames, backgrounds, rig, truth = _frozen_frame("hard1639_frame17", 17)
    res, _ = segmentation.segment_frame(17, frames, backgrounds, rig, segmentation.SegmentState(),
                                        settings=s.segment, subject=s.subject,
                                        limits=s.track.limits)
    hand, head = truth["hand"], truth["head"]
    assert np.linalg.norm(res.head_mm - head) < 20.0
    assert all(v.hand_blob >= 0 for v in res.views)
    assert np.linalg.norm(res.hand_mm - hand) < 30.0


@pytest.mark.parametrize("offset_px", [(0, 0), (2, 3), (5, 1), (3, 6)])
def test_a_small_hand_is_found_whichever_way_the_grid_falls_on_it(settings, rig, offset_px
                                                                   ) -> None:
    # A hand of 197 px, above `hand.min_area_px` (120, full-resolution px), half hidden by
    # its sleeve as in hard 1648 (frames 90-97). Where the downsample-8 grid cuts it into
    # cells less than half full, the blob's pixels in its cells are fewer than 120, and the
    # hand went unfound at three of these four offsets. Measured at full resolution it is whole.
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 150.0, -100.0]

    def paint(img, camera):
        _paint_face(img, camera, head)
        u, v = camera.project(hand[None])[0]
        mask = np.zeros((480, 640), np.uint8)
        cv2.circle(mask, (int(u) + offset_px[0], int(v) + offset_px[1]), 8, 1, -1)
        img[mask > 0] = SKIN_BGR
        return mask > 0

    frames, shapes = _painted_rooms(rig, head, settings, paint)
    res = _segment_first_frame(frames, rig, settings)
    for c in range(2):
        ys, xs = np.nonzero(shapes[c])
        assert res.views[c].hand_blob >= 0, c
        assert res.views[c].hand_area_px == xs.size
        assert res.views[c].hand_px == pytest.approx([xs.mean(), ys.mean()], abs=0.3)


def test_a_hand_among_skin_coloured_checks_is_the_one_an_arm_ends_at(settings) -> None:
    # Hard 1652, frame 0 (tests/data/hard1652_frame0/SOURCE.md): a shirt of hand-sized,
    # skin-coloured checks offers 27 hand-shaped pairs within reach of the shoulder. Without a
    # search window the largest was the hand, a check at the shoulder. The hand is the pair
    # at which a legal arm lying on the arm silhouette ends (`arm_end`).
    s, frames, backgrounds, rig, truth = _frozen_frame("hard1652_frame0", 0)
    hand = truth["hand"]
    errors = {}
    for name, limits in (("arm", s.track.limits), ("largest", None)):
        res, _ = segmentation.segment_frame(0, frames, backgrounds, rig,
                                            segmentation.SegmentState(), settings=s.segment,
                                            subject=s.subject, limits=limits)
        errors[name] = float(np.linalg.norm(res.hand_mm - hand))
    assert errors["arm"] < 30.0
    assert errors["largest"] > 300.0   # the rule without the arm: a check


def test_a_shirt_of_skin_coloured_checks_is_no_skin_once_face_and_shirt_are_seen(settings
                                                                                  ) -> None:
    # Hard 1652, frame 0 again, segmented as a session that stands still. Once the head is
    # found the subject's face and clothes colours are learnt (`clothes_colour`): the checks'
    # chromaticities (r 0.42, g 0.29) are the shirt's, not skin. The hand-shaped blobs go from
    # 23 and 22 to a few, and even the rule without the arm test (the largest pair) takes the
    # hand. The hand keeps its area from frame to frame: its shaded rim is not taught as the
    # shirt's (with the box's own narrowing for skin-coloured clothes it lost 10 % in 5
    # frames).
    from armcap_cli.skin_blobs import shape_fits

    s, frames, backgrounds, rig, truth = _frozen_frame("hard1652_frame0", 0)

    def run(adapt: bool, n: int):
        seg = replace(s.segment, skin=replace(s.segment.skin, adapt_to_clothes=adapt))
        state, out = segmentation.SegmentState(), []
        for k in range(n):
            res, state = segmentation.segment_frame(k, frames, backgrounds, rig, state,
                                                    settings=seg, subject=s.subject,
                                                    limits=s.track.limits)
            out.append(res)
        return out, state

    def hand_shaped(res):
        return [int(shape_fits(b, s.segment.hand).sum()) for b in res.blobs]

    seen, state = run(True, 6)
    assert min(hand_shaped(seen[0])) > 15        # frame 0: nothing learnt yet
    assert max(hand_shaped(seen[-1])) <= 5
    for c in range(2):
        areas = [r.views[c].hand_area_px for r in seen[1:]]
        assert min(areas) >= 0.97 * areas[0], (c, areas)
    assert all(np.linalg.norm(r.hand_mm - truth["hand"]) < 30.0 for r in seen)
    res, _ = segmentation.segment_frame(0, frames, backgrounds, rig,
                                        replace(segmentation.SegmentState(),
                                                colours=state.colours),
                                        settings=s.segment, subject=s.subject, limits=None)
    assert np.linalg.norm(res.hand_mm - truth["hand"]) < 30.0
    unseen, _ = run(False, 2)
    assert min(hand_shaped(unseen[1])) > 15


def _hand_and_check_frames(rig, settings, check_from_head_mm):
    """A painted pair: the face, a hand disc and a hand-sized check of the shirt at
    `check_from_head_mm` from the head. (head, hand, check (mm), the frames)."""
    import cv2

    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -100.0]
    check = head + np.asarray(check_from_head_mm, float)

    def paint(img, camera):
        _paint_face(img, camera, head)
        for point in (hand, check):
            cv2.circle(img, tuple(int(round(t)) for t in camera.project(point[None])[0]), 11,
                       SKIN_BGR, -1)

    frames, _ = _painted_rooms(rig, head, settings, paint)
    return head, hand, check, frames


def _a_hand_and_a_check(rig, settings, check_from_head_mm):
    """Frame 0 of `_hand_and_check_frames`'s session. (hand, check, blobs, the head's blob per
    view, the shoulder), mm and blob indices."""
    head, hand, check, frames = _hand_and_check_frames(rig, settings, check_from_head_mm)
    res = _segment_first_frame(frames, rig, settings)
    return (hand, check, res.blobs, tuple(v.head_blob for v in res.views),
            body.shoulder_from_head(head, settings.subject))


def _ends_at(hand_mm, at_hand: float, elsewhere: float):
    """A stand-in for `arm_end` scores: `at_hand` within 40 mm of the hand, else `elsewhere`."""
    def ends_arm(points_mm):
        return np.where(np.linalg.norm(points_mm - hand_mm, axis=1) < 40.0, at_hand, elsewhere)
    return ends_arm


def test_a_hand_window_holding_a_check_too_keeps_to_the_hand_an_arm_ends_at(settings, rig
                                                                            ) -> None:
    # Tracked, the hand window's nearest pair wins. A check of the shirt nearer the window's
    # centre than the hand, which moved, is no hand where an arm ends at the hand and not at
    # it: the arm test holds in the window too, or the window would stay on the check.
    hand, check, blobs, exclude, shoulder = _a_hand_and_a_check(rig, settings,
                                                                 [200.0, 150.0, -60.0])
    centres = [rig.camera(cam).project(check[None])[0] for cam in segmentation.CAMERAS]
    windows = tuple((c, 80.0) for c in centres)
    ends_arm = _ends_at(hand, 0.95, 0.45)   # an arm ends at the hand, none at the check

    def chosen(test):
        i, j = segmentation._choose_hand(blobs, windows, exclude, rig, shoulder,
                                         settings.segment, settings.subject, test)
        uv = blobs[0].centroids_px[i]
        return float(np.linalg.norm(uv - rig.camera("left").project(hand[None])[0]))

    assert chosen(ends_arm) < 3.0
    assert chosen(None) > 20.0   # nearest the window's centre: the check

    # A pair no legal arm reaches is no hand, even alone: hard 1658 took a piece of the face
    # split off the merged blob for the hand, 400-470 mm off, for 14 frames.
    no_arm_reaches_it = _ends_at(hand, np.nan, 0.45)

    on_hand = tuple((rig.camera(cam).project(hand[None])[0], 15.0)
                    for cam in segmentation.CAMERAS)
    assert segmentation._choose_hand(blobs, on_hand, exclude, rig, shoulder, settings.segment,
                                     settings.subject, no_arm_reaches_it) == (-1, -1)
    assert min(segmentation._choose_hand(blobs, on_hand, exclude, rig, shoulder,
                                         settings.segment, settings.subject)) >= 0


def test_a_hand_window_settled_on_a_check_lets_go_of_it_for_an_arm_that_ends_elsewhere(
        settings, rig) -> None:
    # A window holding only a check of the shirt finds it in every frame, so it never misses
    # and never grows back to the whole image (hard 1652 at downsample 4: 70 frames on one
    # check). Where no arm seen off the body ends at the window's pair, a pair anywhere in the
    # image at which one does, clearly better, is the hand; else the window's pair stays.
    hand, check, blobs, exclude, shoulder = _a_hand_and_a_check(rig, settings,
                                                                 [150.0, 120.0, -60.0])
    seg, subject = settings.segment, settings.subject
    on_check = tuple((rig.camera(cam).project(check[None])[0], 15.0)
                     for cam in segmentation.CAMERAS)
    held = segmentation._choose_hand(blobs, on_check, exclude, rig, shoulder, seg, subject)
    assert min(held) >= 0

    def left_px(pair):
        return blobs[0].centroids_px[pair[0]]

    assert np.linalg.norm(left_px(held) - rig.camera("left").project(check[None])[0]) < 3.0

    def outcome(at_hand, at_check):
        pair = segmentation._arm_end_elsewhere(blobs, held, exclude, rig, shoulder, seg,
                                               subject, _ends_at(hand, at_hand, at_check))
        return "hand" if pair != held else "check"

    assert outcome(0.95, 0.45) == "hand"
    assert outcome(0.95, np.nan) == "hand"    # no legal arm ends at the check
    assert outcome(0.95, 0.70) == "check"     # an arm seen ending at the check too
    assert outcome(0.55, 0.45) == "check"     # none seen off the body: nothing to go on
    assert outcome(0.62, 0.58) == "check"     # not clearly better


def test_a_hand_gone_from_one_views_window_is_paired_from_the_other_views(settings, rig
                                                                          ) -> None:
    # Hard 1775 frame 22 at downsample 4: the frame before, the hand was on the face and the
    # right view's centre 22 px below it, and the right window predicted from it lay below the
    # hand. The left window held the hand, the pair of windows nothing, and the frame had no
    # hand. One view's window kept and the other view searched whole, the other view's blob
    # must still agree with the kept one (the epipolar line, the reach, an arm that ends at it).
    hand, check, blobs, exclude, shoulder = _a_hand_and_a_check(rig, settings,
                                                                 [150.0, 120.0, -60.0])
    seg, subject = settings.segment, settings.subject
    at = {cam: rig.camera(cam).project(hand[None])[0] for cam in segmentation.CAMERAS}
    check_at = {cam: rig.camera(cam).project(check[None])[0] for cam in segmentation.CAMERAS}
    below = np.array([30.0, 45.0])   # off both the hand and the check
    ends_arm = _ends_at(hand, 0.95, 0.45)

    def px_off(pair, points):
        return max(float(np.linalg.norm(blobs[c].centroids_px[pair[c]] - points[cam]))
                   for c, cam in enumerate(segmentation.CAMERAS))

    def one_window(windows, test=ends_arm):
        return segmentation._one_window_hand(blobs, windows, exclude, rig, shoulder, seg,
                                             subject, test)

    led_off = ((at["left"], 15.0), (at["right"] + below, 15.0))
    assert segmentation._choose_hand(blobs, led_off, exclude, rig, shoulder, seg, subject,
                                     ends_arm) == (-1, -1)
    assert px_off(one_window(led_off), at) < 3.0
    assert px_off(one_window(((at["left"] + below, 15.0), (at["right"], 15.0))), at) < 3.0
    # Neither window on a hand-shaped pair: none (the windows grow back with the misses).
    assert one_window(((at["left"] + below, 15.0), (at["right"] + below, 15.0))) == (-1, -1)
    # The kept view's blob agrees with no blob an arm ends at: none.
    assert one_window(led_off, _ends_at(hand, np.nan, 0.45)) == (-1, -1)
    # One window on the hand, the other on the check: each gives a pair. The hand's, which ends
    # an arm seen off the body, is taken; where no arm is seen ending at either, the pair
    # nearer its kept window's centre.
    split = ((at["left"] + [4.0, 0.0], 15.0), (check_at["right"], 15.0))
    assert px_off(one_window(split), at) < 3.0
    assert px_off(one_window(split, _ends_at(hand, 0.5, 0.45)), check_at) < 3.0


def test_a_frame_whose_windows_hold_the_hand_in_one_view_only_finds_it(settings, rig) -> None:
    # `_one_window_hand` in `segment_frame`: the left track on the hand, the right one led
    # 60 px below it. The frame finds the hand (without it: none), and the right view's track
    # takes it up again.
    head, hand, _, frames = _hand_and_check_frames(rig, settings, [150.0, 120.0, -60.0])
    bg = _image(480, 640)
    backgrounds = segmentation.prepare_backgrounds((bg, bg), settings.segment)
    at = [rig.camera(cam).project(hand[None])[0] for cam in segmentation.CAMERAS]
    tracks = (blob_prediction.Track2D((0,), (tuple(at[0]),)),
              blob_prediction.Track2D((0,), (tuple(at[1] + [0.0, 60.0]),)))
    state = replace(segmentation.SegmentState(), hand=tracks)
    res, after = segmentation.segment_frame(1, tuple(frames), backgrounds, rig, state,
                                            settings=settings.segment, subject=settings.subject,
                                            limits=settings.track.limits)
    assert np.linalg.norm(res.hand_mm - hand) < 30.0
    assert np.linalg.norm(np.array(after.hand[1].uv_px[-1]) - at[1]) < 3.0


def test_a_hand_meeting_the_face_in_one_view_before_the_templates_know_the_face_is_found(
        settings, rig) -> None:
    # Hard 1648 starts with the hand raised beside the face; in frames 7 and 8 it touches the
    # face in the right view (one blob) and is apart in the left. The body templates learn the
    # face from a crop every third frame and know it after five (frame 12), and until then the
    # face was not taken out of the merged blob: no hand. The face's own shape, remembered
    # from the frames both views agreed on it, is enough to take it out.
    head = np.array([0.0, -150.0, 1800.0])

    def hand(k):
        return head + ([200.0, 50.0, -500.0] if k < 7 else [120.0, 50.0, -500.0])

    def apart(k, images):
        pass

    results, state = _segment_person(rig, settings, head, hand, 8, apart)
    right = rig.camera("right")
    face_r, hand_r = (right.project(np.asarray(X)[None])[0] for X in (head, hand(7)))
    assert np.linalg.norm(face_r - hand_r) < 18 + _seen_px(right, head, 40.0)[0]  # touching
    assert all(min(v.hand_blob for v in r.views) >= 0 for r in results[:7])
    assert state.face_shapes[1] is not None
    last = results[7]
    assert min(v.hand_blob for v in last.views) >= 0
    assert np.linalg.norm(last.hand_mm - hand(7)) < 30.0
    assert np.linalg.norm(last.head_mm - head) < 15.0



def test_a_face_merged_with_the_hand_in_one_view_is_no_hand_though_its_point_is_a_hole(
        settings, rig) -> None:
    # Hard 1679, frames 93-101: the hand, nearer the cameras, comes before the left view's face
    # and is one blob with what it leaves of it, apart from the face in the right view. No face
    # pair (the merged blob's centre is far off the face's), so the head is the right view's;
    # its projection into the left view fell in a hole of the merged blob (there the hand's
    # edge; here the eyes, a dark patch), so that blob was not known for the face's and was
    # taken for the hand whole: 70-169 mm off (here 103 mm). A blob covering the face's shape
    # there is the face's: it is split, and the hand is what is left.
    import cv2

    from armcap_cli.face_memory import point_on_ray_near

    head = np.array([0.0, -150.0, 1800.0])
    left = rig.camera("left")
    before = point_on_ray_near(left, left.project(head[None])[0] + [-36.0, 4.0],
                               head + [0.0, 0.0, -400.0])

    def hand(k):
        t = min(max(k - 9, 0), 3) / 3.0   # beside the face to frame 9, before it from 12
        return (1 - t) * (head + [250.0, -250.0, -150.0]) + t * before

    def dress(k, images):
        for c, cam in enumerate(segmentation.CAMERAS):
            u, v = np.round(rig.camera(cam).project(head[None])[0]).astype(int)
            cv2.rectangle(images[c], (u - 4, v - 3), (u + 4, v + 3), SHIRT_BGR, -1)
        u, v = np.round(left.project(hand(k)[None])[0]).astype(int)
        cv2.ellipse(images[0], (u, v), (24, 24), 0, 0, 360, SKIN_BGR, -1)   # nearer: larger

    results, state = _segment_person(rig, settings, head, hand, 16, dress)
    assert state.agreed_frame >= 0
    for k, res in enumerate(results[12:], start=12):
        assert res.views[0].head_blob < 0 <= res.views[1].head_blob, k   # as in hard 1679
        assert np.linalg.norm(res.head_mm - head) < 10.0, (k, res.head_mm - head)
        assert np.linalg.norm(res.hand_mm - hand(k)) < 25.0, (k, res.hand_mm - hand(k))


def test_the_last_agreed_head_lends_its_depth_while_the_arm_hides_a_little_of_one_face(
        settings, rig) -> None:
    # Hard 1685: after the views agree, the raised arm lies over the side of the right view's
    # face for 40 frames and takes 13-20 % of its area: too little for the free-edge centre,
    # enough to be off its usual area while the left face is whole. The left view's ray at the
    # last agreed head's depth is the head. Those frames are explained, not disagreements that
    # should make the face's usual areas be learnt again after 30 of them, and the depth may be
    # borrowed for 60: the pair of centroids was 50-67 mm too near from the 31st frame on
    # (7 mm here, where the face is smaller in the image).
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -150.0]

    def sleeve(k, images):
        if k >= 12:
            _sleeve_over_face(images[1], rig.camera("right"), head, 0.58)

    results, state = _segment_person(rig, settings, head, hand, 56, sleeve)
    assert state.agreed_frame == 11
    assert [len(h) for h in state.head_areas] == [12, 12]   # the usual areas were kept
    areas = [res.views[1].head_area_px / results[5].views[1].head_area_px for res in results]
    assert all(0.8 < a < 0.9 for a in areas[12:]), areas   # off its usual area, little
    for k, res in enumerate(results):
        assert np.linalg.norm(res.head_mm - head) < 3.0, (k, res.head_mm - head)


def test_the_last_agreed_head_lends_its_depth_to_the_face_hidden_the_least(settings, rig
                                                                           ) -> None:
    # Hard 1685 frames 83-85, 34 frames after the last agreement: the arm covers the side of
    # the right view's face by a quarter and now the left one's by a tenth, both off their
    # usual areas. Too late to hold the head point; the face hidden far the least lends its
    # ray, at the last agreed head's depth (the pair of centroids was 44-51 mm too near).
    head = np.array([0.0, -150.0, 1800.0])
    hand = head + [250.0, 250.0, -150.0]

    def sleeve(k, images):
        if k >= 12:
            _sleeve_over_face(images[1], rig.camera("right"), head, 0.58 if k < 45 else 0.4)
        if k >= 45:
            _sleeve_over_face(images[0], rig.camera("left"), head, 0.68)

    results, state = _segment_person(rig, settings, head, hand, 52, sleeve)
    assert state.agreed_frame == 11
    areas = [[res.views[c].head_area_px / results[5].views[c].head_area_px for c in (0, 1)]
             for res in results]
    assert all(0.85 < a[0] < 0.93 and 0.7 < a[1] < 0.78 for a in areas[45:]), areas[45:]
    for k, res in enumerate(results):
        # The depth from the left view's ray at the agreed head's; across, its centroid moved
        # away from the sleeve by 4 mm (the old code: the same, and 6 mm too near).
        assert abs(res.head_mm[2] - head[2]) < 2.0, (k, res.head_mm - head)
        assert np.linalg.norm(res.head_mm - head) < 6.0, (k, res.head_mm - head)


def test_a_settled_head_lets_a_frame_that_finds_no_face_look_for_the_hand_on_it(
        settings, rig, monkeypatch) -> None:
    # Hard 1709 at 4, frames 38-48: the hand hides most of the face in both views, no pair of
    # blobs is face-shaped, and the one blob of hand and face's rest is refused as a hand. Once
    # the head is settled the face lies at the last agreed head: taken out there, it leaves the
    # hand. (Here the faces are hidden from `_choose_head` in the last frames.)
    head = np.array([0.0, -150.0, 1800.0])
    on_face = head + np.array([22.0, 18.0, -120.0])

    def hand(k):   # apart from the face, then on it (the face found there, then not)
        return head + [250.0, -250.0, -150.0] if k < 12 else on_face

    frame = [-1]
    real_frame, real_head = segmentation.segment_frame, segmentation._choose_head

    def counted(k, *args, **kwargs):
        frame[0] = k
        return real_frame(k, *args, **kwargs)

    def no_face_late(blobs, *args, **kwargs):
        if frame[0] >= 16:
            return -1, -1, np.full(3, np.nan)
        return real_head(blobs, *args, **kwargs)

    monkeypatch.setattr(segmentation, "segment_frame", counted)
    monkeypatch.setattr(segmentation, "_choose_head", no_face_late)

    def brighter_hand(k, images):   # a brighter skin than the face's: the template sees it
        import cv2

        for c, cam in enumerate(segmentation.CAMERAS):   # a face larger than the hand
            camera = rig.camera(cam)
            u, v = camera.project(head[None])[0]
            cv2.ellipse(images[c], (int(round(u)), int(round(v))),
                        _seen_px(camera, head, 60.0), 0, 0, 360, SKIN_BGR, -1)
        if k >= 12:
            for c, cam in enumerate(segmentation.CAMERAS):
                u, v = rig.camera(cam).project(on_face[None])[0]
                cv2.ellipse(images[c], (int(round(u)), int(round(v))), (18, 18), 0, 0, 360,
                            tuple(1.3 * np.array(SKIN_BGR)), -1)

    results, state = _segment_person(rig, settings, head, hand, 20, brighter_hand)
    assert all(min(v.head_blob for v in results[k].views) >= 0 for k in range(12))
    # Agreed while it was found (not in frames 14-15, the hand found on it): settled when not.
    assert state.agreed_frame == 13
    # The one blob of face and hand is twice the hand's usual area, refused as a hand; without
    # a face found no hand was looked for on it (none in frames 16-19), now it is taken out.
    for k in range(16, 20):
        assert min(v.hand_blob for v in results[k].views) >= 0, k
        assert np.linalg.norm(results[k].hand_mm - on_face) < 12.0, (k, results[k].hand_mm)


def test_a_hand_leaving_the_bottom_of_both_images_keeps_its_centre_then_is_not_measured(
        settings, rig) -> None:
    # Easy 1713 frames 87-107: the hand goes down out of both images. The centroids of what is
    # left lie on the hand's top, 43 mm from its centre; each view saw the hand whole a few
    # frames before, and its centre is that far from the blob's top. Once the centre is beyond
    # the border the hand is followed but not measured.
    head = np.array([0.0, -150.0, 1800.0])
    left = rig.camera("left")
    top = 480 - 1 - 18          # the disc (18 px in radius) just whole
    # depths along the left view's ray through (380, v): from whole to its centre 12 px out
    vs = [top - 20.0, top - 10.0] + [top + d for d in (6.0, 11.0, 13.0, 15.0, 17.0, 24.0, 30.0)]

    def hand(k):
        x, y = (np.array([380.0, vs[k]]) - left.K[:2, 2]) / np.diag(left.K)[:2]
        return 1500.0 * np.array([x, y, 1.0])

    results, _ = _segment_person(rig, settings, head, hand, len(vs), lambda k, im: None,
                                 arm_test=False)
    cut = 0
    for k, res in enumerate(results):
        # where each view drew the disc's centre
        drawn = [np.round(rig.camera(c).project(hand(k)[None])[0]) for c in segmentation.CAMERAS]
        assert min(v.hand_blob for v in res.views) >= 0, k        # followed throughout
        if all(v <= 479 for _, v in drawn):
            cut += drawn[0][1] > top and drawn[1][1] > top
            for c in range(2):
                assert np.abs(res.views[c].hand_px - drawn[c]).max() <= 1.0, (k, c)
            assert np.linalg.norm(res.hand_mm - hand(k)) < 10.0, k
        else:
            assert np.isnan(res.hand_mm).all(), k
            assert all(v.status == segmentation.STATUS_NO_HAND for v in res.views)
    assert cut >= 2 and np.isnan(results[-1].hand_mm).all()


def test_a_hand_touching_the_other_hand_is_offered_for_pairing_at_its_thickest_piece(
        settings) -> None:
    # Hard 1721 at 4, frames 92-96: in the right view the subject's other hand touches the
    # hand; their one blob's centre lies between them, 14 px off the epipolar line of the left
    # view's hand, and no pair was found. Cut at its neck the blob has the hand's centre.
    import cv2

    mask = np.zeros((200, 240), np.uint8)
    cv2.ellipse(mask, (100, 80), (24, 34), 0, 0, 360, 1, -1)    # the hand
    cv2.circle(mask, (100, 131), 18, 1, -1)                     # the other hand, touching
    blobs = skin_blobs.find_blobs(mask.astype(bool), downsample=4)
    k = int(np.argmax(blobs.areas_px))
    assert blobs.centroids_px[k][1] > 80 + 10                  # between the two
    got = segmentation._neck_cut_centred(blobs, (None, 0.0), -1, settings.segment)
    assert got.centroids_px[k] == pytest.approx([100.0, 80.0], abs=1.5)
    assert got.areas_px[k] < 0.8 * blobs.areas_px[k]
    # an excluded blob (the face) keeps its centre
    kept = segmentation._neck_cut_centred(blobs, (None, 0.0), k, settings.segment)
    assert kept.centroids_px[k] == pytest.approx(blobs.centroids_px[k])


def test_a_hand_over_most_of_the_face_is_split_off_where_it_is_expected(settings, rig
                                                                        ) -> None:
    # Hard 1754 frames 18-24: a hand of the face's colour over its upper part, sticking out
    # above it, and the sleeve over its lower part; a third of the face shows. The band about
    # the sure hand leaves the sure face on the hand, and the face floods it: the hand comes
    # out a fraction of itself. Where the hand's last whole outline is expected (a few pixels
    # off, as a prediction is), it seeds the hand and keeps the sure face off it.
    import cv2

    seg, subject = settings.segment, settings.subject
    head = np.array([0.0, -150.0, 1800.0])
    rng = np.random.default_rng(24)
    faces, anchors, masks, templates = _learnt_face(rig, settings, head, rng)
    frames, hands, shapes, priors = [], [], [], []
    for c in range(2):
        img = faces[c].copy()
        u, v = int(anchors[c][0]), int(anchors[c][1])
        centre = (u + 6, v - 22)
        hand = np.zeros((480, 640), np.uint8)
        cv2.ellipse(hand, centre, (19, 27), 15, 0, 360, 1, -1)
        img[hand > 0] = faces[c][masks[c]].mean(axis=0)   # the face's colour
        rim = np.zeros((480, 640), np.uint8)
        cv2.ellipse(rim, centre, (19, 27), 15, 0, 360, 1, 2)
        img[(rim > 0) & masks[c]] *= 0.8   # shaded where it curves away
        sleeve = (np.arange(480)[:, None] > v + 2) & (np.abs(np.arange(640)[None, :] - u) < 40)
        img[sleeve & ~(hand > 0)] = (40, 45, 50)
        frames.append(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
        hands.append((hand > 0, np.array(centre, float)))
        seen = masks[c] & ~(hand > 0) & ~sleeve
        assert seen.sum() < 0.35 * masks[c].sum()   # a third of the face shows at most
        ys, xs = np.nonzero(masks[c])
        shapes.append(face_memory.face_shape(xs, ys, anchors[c]))
        prior = np.zeros((480, 640), np.uint8)
        cv2.ellipse(prior, (centre[0] + 2, centre[1] - 2), (19, 27), 15, 0, 360, 1, -1)
        priors.append(prior > 0)
    blobs = tuple(skin_blobs.find_blobs(skin_colour.skin_mask(f, seg.skin),
                                          downsample=4, open_cells=True) for f in frames)
    seg4 = replace(seg, downsample=4)

    def split(expected):
        off = segmentation.blobs_off_the_face(blobs, tuple(frames), head, templates, rig, seg4,
                                              subject, tuple(shapes), expected)
        out = []
        for c in range(2):
            mask, centre = hands[c]
            k = int(np.argmin(np.linalg.norm(off[c].centroids_px - centre, axis=1)))
            part = skin_blobs.measure_part(off[c], k)
            out.append((part.area_px / mask.sum(), float(np.linalg.norm(part.uv_px - centre))))
        return out

    unexpected = split((None, None))   # (0.79, 4.6 px) and (0.49, 9.6 px) when written
    assert min(share for share, _ in unexpected) < 0.6
    assert max(off_px for _, off_px in unexpected) > 4.0
    for share, off_px in split(tuple(priors)):
        assert 0.85 < share < 1.15 and off_px < 2.5, (share, off_px)


def test_the_hand_is_expected_where_its_track_predicts_it_with_its_last_whole_outline() -> None:
    ys, xs = np.mgrid[100:120, 200:210]
    part = skin_blobs.pixels_part(xs.ravel(), ys.ravel())
    state = segmentation.SegmentState(hand_whole=((40, part.uv_px, part), None))
    moved = np.array([224.5, 95.5])
    windows = ((moved, 60.0), (np.array([300.0, 100.0]), 60.0))
    left, right = segmentation._hand_priors(state, windows, 50, (640, 480))
    assert right is None                       # never seen whole in that view
    assert left.sum() == part.area_px
    cy, cx = np.nonzero(left)
    np.testing.assert_allclose([cx.mean(), cy.mean()], moved, atol=0.51)
    too_old = 40 + segmentation._HAND_PRIOR_MAX_AGE + 1
    assert segmentation._hand_priors(state, windows, too_old, (640, 480)) == (None, None)
    lost = ((None, np.inf), windows[1])        # no prediction: the whole image is searched
    assert segmentation._hand_priors(state, lost, 50, (640, 480)) == (None, None)
    # Moved partly off the image, what is left of it.
    edge = ((np.array([3.0, 95.0]), 60.0), windows[1])
    assert 0 < segmentation._hand_priors(state, edge, 50, (640, 480))[0].sum() < part.area_px


def test_a_hand_split_off_the_face_is_short_of_its_expected_outline_below_its_share(settings
                                                                               ) -> None:
    # The hand's blob in each view is a 20 x 20 square (400 px); the left view expects 500 px.
    mask = np.zeros((64, 64), bool)
    mask[8:28, 8:28] = True
    hand = skin_blobs.find_blobs(mask, downsample=4)
    found = ((hand, hand), 0, 0)
    expected = np.zeros((64, 64), bool)
    expected[:25, :20] = True
    share = segmentation._EXPECTED_SHARE
    assert not segmentation._short_of_expected(found, (expected, None), settings.segment)
    big = np.zeros((64, 64), bool)
    big.ravel()[:int(400 / share) + 20] = True
    assert segmentation._short_of_expected(found, (None, big), settings.segment)
    assert not segmentation._short_of_expected(found, (None, None), settings.segment)
