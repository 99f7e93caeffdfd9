"""Stage `segment` (paper 3.1, 3.4): a stereo pair -> head and hand blobs, arm silhouettes.

Pure core over numpy arrays. This module identifies head and hand and carries the state from
frame to frame (`segment_frame`); the parts are modules of their own: the skin mask and the
face-learnt skin box (`skin_colour`), blobs and their full-resolution centres (`skin_blobs`),
the per-blob predictor (`blob_prediction`), background subtraction, body masks and the arm
silhouette (`foreground`), the learnt look of the body (`body_template`), and the face's usual
areas and shape (`face_memory`). The debug picture and the blobs.csv rows are here too.

Identification uses both views at once: a head or hand hypothesis is a pair of blobs (left,
right), triangulated. A pair must reproject within `segment.pair_max_reproj_px`; a head must sit
on foreground where the body model puts the torso and, found afresh, cover a face's share of the
head's front (`segment.min_face_share`); a hand must lie within arm's reach of the shoulder the
body model derives from the head. Wall patches are far behind the subject, so they
fail the reach and torso tests in 3-D even where their image size or shape would pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from armcap_cli import arm_end, body, triangulation
from armcap_cli.arrays import frozen
from armcap_cli.blob_prediction import Track2D, in_window, search_window
from armcap_cli.body_template import (
    BodyTemplate,
    aligned_anchor,
    body_changes,
    grey_half,
    head_relative_crop,
    template_changes,
)
from armcap_cli.clothes_colour import SubjectColours, clothes_cells, learnt
from armcap_cli.config import AngleLimits, SegmentSettings, SkinSettings, Subject
from armcap_cli.edge_coverage import coverage_centroid
from armcap_cli.face_memory import (
    FaceShape,
    area_ratio,
    face_hidden_more,
    face_shape,
    face_shape_mask,
    face_share,
    faces_agree,
    faces_off_usual,
    off_usual,
    one_view_face,
    point_on_ray_near,
    view_scales,
)
from armcap_cli.face_split import face_of_merged_skin
from armcap_cli.foreground import (
    SIL_ARM_ON_BODY,
    SIL_BODY,
    arm_roi,
    arm_silhouette,
    background_difference,
    body_area_mask,
    body_part_mask,
    brightness_gain,
    foreground_mask,
    room_change,
)
from armcap_cli.hand_fit import epipolar_shifts, place_whole_hand, scaled_pixels, sure_hand
from armcap_cli.rig import CAMERAS, StereoRig
from armcap_cli.skin_blobs import (
    BlobPart,
    SkinBlobs,
    blob_at,
    blob_cells_of,
    blob_pixels,
    centre_below_hair,
    centre_from_free_edge,
    complete_cut_centre,
    cut_alike,
    cut_sides,
    find_blobs,
    hand_outline,
    hand_outline_centre,
    in_image,
    measure_part,
    no_brighter_than,
    pieces,
    remembered_cut_centre,
    shape_fits,
    split_thin_tails,
    thickest_piece,
)
from armcap_cli.skin_colour import (
    balance_gains,
    box_settings,
    clothes_colours,
    face_colours,
    face_skin_box,
    room_colours,
    room_skin_mask,
    skin_mask,
)

# Per-camera outcomes in blobs.csv (the frame-level words of points3d.csv live in triangulation).
STATUS_OK = triangulation.STATUS_OK
STATUS_NO_HEAD = triangulation.STATUS_NO_HEAD
STATUS_NO_HAND = triangulation.STATUS_NO_HAND


@dataclass(frozen=True)
class ViewResult:
    """What one camera saw of the head and hand in one frame."""

    head_px: np.ndarray         # (2,) float64 (u, v), NaN if not found
    head_area_px: float         # NaN if not found
    hand_px: np.ndarray         # (2,) float64
    hand_area_px: float
    head_blob: int = -1         # blob index, -1 = none
    hand_blob: int = -1

    @property
    def status(self) -> str:
        if not np.all(np.isfinite(self.head_px)):
            return STATUS_NO_HEAD
        if not np.all(np.isfinite(self.hand_px)):
            return STATUS_NO_HAND
        return STATUS_OK


# The frame-level words of a pair, from what the least was found in (`frame_word`).
FRAME_WORDS = (STATUS_NO_HEAD, STATUS_NO_HAND, STATUS_OK)


def frame_word(views) -> str:
    """The pair's word: `no_head` where either view has no head, else `no_hand` where either has
    no hand, else `ok`."""
    return min((v.status for v in views), key=FRAME_WORDS.index)


@dataclass(frozen=True)
class SegmentState:
    """What `segment_frame` carries from one frame to the next (`SegmentState()` to start)."""

    head: tuple[Track2D, Track2D] = (Track2D(), Track2D())
    hand: tuple[Track2D, Track2D] = (Track2D(), Track2D())
    # The last head seen whose pair agrees (`_PRIOR_MAX_REPROJ_PX`), and the last frame a head
    # was seen at all: a run of pairs that disagree keeps the point, not its age.
    head_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    head_frame: int = -1
    # Per camera (r_min, r_max, g_min, g_max) learnt from the subject's face, None = the default.
    skin_boxes: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    # Per camera the face's and the clothes' colours (see `clothes_colour`), None = not seen.
    colours: tuple[SubjectColours | None, SubjectColours | None] = (None, None)
    # Per camera the learnt look of the head/torso area (see `body_changes`).
    body_templates: tuple[BodyTemplate, BodyTemplate] = (BodyTemplate(), BodyTemplate())
    # Per camera the face's area (px) in the last frames where the two views agreed on it (see
    # `one_view_face`).
    head_areas: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    # The histories before they were last learnt again (see `remember_face`).
    earlier_head_areas: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    # (frame, head point) of the last `_AGREED_HEADS` agreed frames (see `agreed_head_mm`).
    agreed_heads: tuple[tuple[int, np.ndarray], ...] = ()
    disagreed: int = 0   # frames in a row with a face in both views that did not agree
    headless: int = 0    # frames in a row without a head pair (see `_BOX_RESET_MISSES`)
    # Per camera the hand's area (px) in the last frames it was a blob of its own.
    hand_areas: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    # Per camera (frame, centre, pixels) of the last frame the hand's blob was whole: not cut
    # by the image border, not on the face (see `remembered_cut_centre`).
    hand_whole: tuple[tuple[int, np.ndarray, BlobPart] | None,
                      tuple[int, np.ndarray, BlobPart] | None] = (None, None)
    # Per camera where the face's skin lay in the last frame the views agreed on it (or, while
    # no agreement is recent, the last frame the hand was a blob of its own in both).
    face_shapes: tuple[FaceShape | None, FaceShape | None] = (None, None)
    # (frame, (left, right) face areas, head point) of the last frame, before the views agreed,
    # with the hand a blob of its own in both views: faces that held no hand (see
    # `_grown_since_apart`).
    apart: tuple[int, tuple[float, float], np.ndarray] | None = None

    @property
    def agreed_frame(self) -> int:
        """The last frame the views agreed on the face, -1 if none."""
        return self.agreed_heads[-1][0] if self.agreed_heads else -1

    @property
    def agreed_head_mm(self) -> np.ndarray:
        """(3,) the last agreed head: the median of the agreed head points within
        `_AGREED_HEADS_SPAN` frames of the last; NaN if none."""
        if not self.agreed_heads:
            return np.full(3, np.nan)
        last = self.agreed_frame
        return np.median([X for f, X in self.agreed_heads if last - f <= _AGREED_HEADS_SPAN],
                         axis=0)


# A head pair whose centres reproject further apart than this (px; `triangulate.max_reproj_px`'s
# default, where points3d.csv marks it `high_reproj`) is not the last head seen, the prior of
# the frames after: a face partly hidden in one view moves its centre off the other's (easy
# 1776 frame 14: the right view's face a third of itself, 5 px apart and 97 mm short), and a
# head then seen in one view alone is put on its ray nearest that prior (98 mm short for 25
# frames, where no agreed head lends its depth).
_PRIOR_MAX_REPROJ_PX = 4.0

# The face- and hand-area histories' length, and how old (frames) the last agreed head point
# may be to stand in for a view.
_AREA_HISTORY = 15
_AGREED_MAX_AGE = 30
# How old (frames) the last agreed head may be to lend its depth to the ray of a view whose face
# is whole while the other's alone is off its usual area. Only the depth is borrowed (the ray
# follows the head across), and a standing subject's head keeps its depth: hard 1685's raised
# arm lies over the side of the right view's face for 40 frames, and from the 31st the pair of
# centroids was 50-67 mm too near. Such frames are no disagreement (`remember_face`), so the
# usual areas they rest on stay. Holding the whole head point, and the other rules, keep
# `_AGREED_MAX_AGE` (60 for all of them sent hard 1652's head 250 mm off).
_ONE_VIEW_MAX_AGE = 60
# A head moves about a millimetre a frame, and its depth rests on the faces' centres to a pixel
# (some 45 mm a pixel of disparity at 1.7 m): the last agreed head is the median of the last
# few agreed points, so that one face partly hidden yet agreeing (a hand over its edge takes
# little of its area but moves its centre a pixel or two) does not become the head held for
# the frames after.
_AGREED_HEADS = 5
_AGREED_HEADS_SPAN = 15


def remember_face(state: SegmentState, agreed: bool | None, areas_px: tuple[float, float],
                  head_mm: np.ndarray, frame: int, *, tolerance: float,
                  explained: bool = False) -> SegmentState:
    """`state` with the face memory updated after a frame: an agreed face (`agreed` True) adds
    its areas to each view's history and its head point to the last agreed heads (whose median
    is `agreed_head_mm`, see `_AGREED_HEADS`); a face in both views that did not agree (False)
    counts one more frame of disagreement (None: no face in both, the count starts again;
    `explained`: one view's face stands in for the other's, which is off its usual area, by far
    the more of the two: no disagreement, and the count stays). After more than
    `_AGREED_MAX_AGE` disagreeing frames in a row the histories are learnt again: longer than
    the last agreed head may stand in for the face, the usual areas were learnt from faces that
    were not whole (a session that starts with the hand at the face), or the face has changed.
    The old histories are kept aside: where the first face agreed on again is within half of
    `tolerance` (a fraction) of their usual areas in both views, it is the face they knew (a
    hand held at the face for long), and they come back."""
    if agreed:
        old = state.head_areas
        if not any(old) and all(
                dev is not None and dev <= np.log1p(tolerance / 2)
                for dev in map(off_usual, areas_px, state.earlier_head_areas)):
            old = state.earlier_head_areas
        areas = tuple((*h, float(a))[-_AREA_HISTORY:]
                      for h, a in zip(old, areas_px, strict=True))
        heads = (*state.agreed_heads, (frame, np.asarray(head_mm, float)))[-_AGREED_HEADS:]
        return replace(state, head_areas=(areas[0], areas[1]), agreed_heads=heads, disagreed=0)
    disagreed = 0 if agreed is None else state.disagreed + (not explained)
    if disagreed > _AGREED_MAX_AGE:
        earlier = state.head_areas if any(state.head_areas) else state.earlier_head_areas
        return replace(state, head_areas=((), ()), earlier_head_areas=earlier, disagreed=0)
    return replace(state, disagreed=disagreed)


@dataclass(frozen=True)
class FrameSegmentation:
    """The outcome of one stereo pair."""

    views: tuple[ViewResult, ViewResult]               # (left, right)
    head_mm: np.ndarray                                # (3,) float64 triangulated, NaN if none
    hand_mm: np.ndarray                                # (3,) float64
    silhouettes: tuple[np.ndarray, np.ndarray]         # (H, W) uint8 each, SIL_* values
    rois: tuple[tuple[int, int, int, int], ...]        # (x0, y0, x1, y1) per camera
    blobs: tuple[SkinBlobs, SkinBlobs]                 # () once `lead_in.light`
    windows: tuple[tuple, ...]                         # ((centre|None, half) head, hand) per cam


def _pair_grid(cand_l: np.ndarray, cand_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.meshgrid(cand_l, cand_r, indexing="ij")
    return i.ravel(), j.ravel()


def _torso_support(head_mm: np.ndarray, subject: Subject, rig: StereoRig,
                   changed: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(N,) fraction of changed pixels (`changed`, per view: `foreground.room_change`) at sample
    points of the torso's front, both views, for N head hypotheses; NaN where no sample falls
    in an image.

    Changed from the empty room, not the silhouette's foreground: a shirt of nearly the wall's
    colour differs from it by less than `segment.background_threshold` (easy 1788: 21 grey
    levels, the threshold 28), and the silhouette's torso is then more hole than cloth (0.36-0.44
    of the samples, no head in any frame), while a skin-coloured patch of the room has no
    changed body below it either way."""
    torso = subject.torso
    rx, _rz = torso.radii_mm
    gx, gy = np.meshgrid(np.linspace(-0.6, 0.6, 5) * rx,
                         np.linspace(-0.4, 0.3, 5) * torso.height_mm)
    centre = np.asarray(head_mm)[:, None, :] + np.asarray(torso.centre_from_head_mm)
    # Points on the front half of the ellipse (towards the camera: -z).
    z = -torso.radii_mm[1] * np.sqrt(np.clip(1.0 - (gx.ravel() / rx) ** 2, 0.0, 1.0))
    offsets = np.stack([gx.ravel(), gy.ravel(), z], axis=-1)
    pts = centre + offsets  # (N, M, 3)
    hits = np.zeros(pts.shape[:2])
    seen = np.zeros(pts.shape[:2])
    for cam, mask in zip(CAMERAS, changed, strict=True):
        uv = rig.camera(cam).project(pts)
        h, w = mask.shape
        ok = np.all(np.isfinite(uv), axis=-1)
        ui = np.where(ok, np.round(np.nan_to_num(uv[..., 0])), -1).astype(int)
        vi = np.where(ok, np.round(np.nan_to_num(uv[..., 1])), -1).astype(int)
        inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        hits += np.where(inside, mask[np.clip(vi, 0, h - 1), np.clip(ui, 0, w - 1)], 0.0)
        seen += inside
    with np.errstate(invalid="ignore", divide="ignore"):
        return hits.sum(axis=1) / seen.sum(axis=1)


# How far (mm) from the last agreed head a head pair may be for the cost of one search window,
# and how far it may be at all (a head moves little within `_AGREED_MAX_AGE` frames).
_HEAD_PRIOR_MM = 100.0
_HEAD_GATE_MM = 250.0
# How far (mm) across the line of sight from the prior a head pair may be. The grid's centres
# put a face's depth off by up to the whole gate (45 mm a pixel of disparity at 1.7 m), but
# where it lies across the line of sight to a few mm: of 3048 head pairs found against a prior
# in 27 session runs at 4 and 8, 2953 of the 2955 whose head was measured within 40 mm lay
# within 75 mm across the left camera's line of sight (hard 1733, 1796: a hand over the face's
# edge). A hand raised above a face the forearm hides lay 172-174 mm across and 230-249 mm off
# in all (hard 1806 frames 69-71, at 4 and at 8), and was taken for the head; the prior, the
# last head found, then followed it, 716 mm off. (The other two are its frame 69, where the
# view checks put the head right after.)
_HEAD_ACROSS_GATE_MM = 120.0


def _across_the_ray(points_mm: np.ndarray, prior_mm: np.ndarray, rig: StereoRig) -> np.ndarray:
    """(N,) how far (mm) each point lies from the line of sight through `prior_mm` from the
    midpoint of the two cameras' centres, along which a pair's error in disparity moves it."""
    origin = 0.5 * (rig.camera(CAMERAS[0]).centre_world_mm
                    + rig.camera(CAMERAS[1]).centre_world_mm)
    ray = prior_mm - origin
    ray = ray / np.linalg.norm(ray)
    d = np.asarray(points_mm, np.float64) - prior_mm
    return np.linalg.norm(d - (d @ ray)[:, None] * ray, axis=-1)


# The head's centre leaves out pixels brighter than this x the head blob's median R+G+B: a pale
# skin-coloured wall's specks around the head (`no_brighter_than`). A lit face's own highlights
# stay under it: over the 72 sessions measured (every 30th frame, downsample 8) it moved only
# heads with such a ring, hard 1733's 3.8 px and standard 1720's 2.1 px nearer the face's own
# centre in v, and the rest by at most 0.1 px.
_FACE_MAX_RELATIVE_INTENSITY = 1.8
# ... once the two views have agreed on the head in this many frames.
_PRIOR_MIN_AGREED = 10
# Before that, the last head seen is the prior for this many frames.
_LAST_HEAD_MAX_AGE = 5


def _window_cost(uv: np.ndarray, window: tuple[np.ndarray | None, float]) -> np.ndarray:
    centre, half = window
    if centre is None:
        return np.zeros(len(uv))
    return np.linalg.norm(uv - centre, axis=-1) / half


def _window_costs(blobs: tuple[SkinBlobs, SkinBlobs], idx: tuple[int, int], windows) -> float:
    """The pair `idx`'s `_window_cost` summed over the views (0 in a view without a window)."""
    return float(sum(_window_cost(b.centroids_px[[k]], w)[0]
                     for b, k, w in zip(blobs, idx, windows, strict=True)))


# A pair whose centres lie further than this off the windows' centres (in half-widths, summed
# over the views) competes with a hand placed over the face (hard 1775 frame 42 at 8: a skin-
# coloured check of the sleeve at 2.2, the hand on the left face and whole in the right view at
# its window's centre; the check's track then lost the hand in frame 43).
_OFF_WINDOWS = 1.0


def _off_windows(blobs: tuple[SkinBlobs, SkinBlobs], idx: tuple[int, int], windows) -> bool:
    """Is the pair `idx` further than `_OFF_WINDOWS` off the centres of both views' windows?"""
    return all(w[0] is not None for w in windows) \
        and _window_costs(blobs, idx, windows) > _OFF_WINDOWS


# A hand pair whose blob in one view is more than this times the other's, as the optics make
# the other's there (`area_ratio`), holds more than the hand in that view.
_JOINED_AREA_RATIO = 1.5


def _face_joined_hand(blobs: tuple[SkinBlobs, SkinBlobs], idx: tuple[int, int], rig: StereoRig,
                      seg: SegmentSettings) -> int | None:
    """The view (0 left, 1 right) whose hand blob of the pair `idx` is over `_JOINED_AREA_RATIO`
    times the other's, as each camera sees a hand at the pair's point, or None. Where no face is
    found in either view, that blob holds what the hand leaves of the face: hard 1760 frames
    18-27 at 4, the hand over 65-80 % of the face, the right view's blob 2275 px against the
    left view's hand of 1464 (the optics 0.9), its centre 18 px off the hand's, 144-254 mm off."""
    rel = seg.skin.min_relative_intensity
    areas = [measure_part(b, k, min_relative_intensity=rel, follow_thick=True).area_px
             for b, k in zip(blobs, idx, strict=True)]
    pair = triangulation.triangulate(blobs[0].centroids_px[[idx[0]]],
                                     blobs[1].centroids_px[[idx[1]]], rig, refine=False)
    if min(areas) <= 0 or not np.all(np.isfinite(pair.points_mm[0])):
        return None
    ratio = area_ratio(areas[0], areas[1], pair.points_mm[0], rig)
    if abs(ratio) <= np.log(_JOINED_AREA_RATIO):
        return None
    return 0 if ratio > 0 else 1


def _choose_head(blobs: tuple[SkinBlobs, SkinBlobs], windows, rig: StereoRig,
                 changed: tuple[np.ndarray, np.ndarray], seg: SegmentSettings,
                 subject: Subject, prior_mm: np.ndarray | None = None
                 ) -> tuple[int, int, np.ndarray]:
    """(left blob, right blob, 3-D point) of the head, (-1, -1, NaN) if none.

    `prior_mm` is where the head was last seen: the last agreed head once it is settled, before
    that the last head found, a few frames old at most (see `segment_frame`). A person's head
    moves little, a hand raised above it moves a lot, so each pair pays its distance from
    there in units of `_HEAD_PRIOR_MM` on top of the search windows' cost, and no pair farther
    than `_HEAD_GATE_MM` is a head. Without a pair, a face in one view whose ray passes within
    `_HEAD_PRIOR_MM` of the prior is the head, at the point of that ray nearest the prior
    (`_one_view_head`, from the blob's coarse centre; `segment_frame` puts it on the ray
    through the refined centre): the other view's face is hidden by the hand, or merged with
    it.
    """
    has_prior = prior_mm is not None and np.all(np.isfinite(prior_mm))
    found = _head_pair(blobs, windows, rig, changed, seg, subject,
                       prior_mm if has_prior else None)
    if found[0] < 0 and has_prior:
        return _one_view_head(blobs, rig, seg, prior_mm)
    return found


def _one_view_head(blobs: tuple[SkinBlobs, SkinBlobs], rig: StereoRig, seg: SegmentSettings,
                   prior_mm: np.ndarray) -> tuple[int, int, np.ndarray]:
    """(left blob or -1, right blob or -1, 3-D point) of a head seen in one view only, near
    `prior_mm`; (-1, -1, NaN) if no face-shaped blob's ray passes within `_HEAD_PRIOR_MM`."""
    best = (np.inf, -1, -1, np.full(3, np.nan))
    for c, (cam, b) in enumerate(zip(CAMERAS, blobs, strict=True)):
        camera = rig.camera(cam)
        for k in np.flatnonzero(shape_fits(b, seg.head)):
            X = point_on_ray_near(camera, b.centroids_px[k], prior_mm)
            d = float(np.linalg.norm(X - prior_mm))
            if d <= _HEAD_PRIOR_MM and d < best[0]:
                best = (d, int(k) if c == 0 else -1, int(k) if c == 1 else -1, X)
    return best[1], best[2], best[3]


def _head_pair(blobs: tuple[SkinBlobs, SkinBlobs], windows, rig: StereoRig,
               changed: tuple[np.ndarray, np.ndarray], seg: SegmentSettings,
               subject: Subject, prior_mm: np.ndarray | None) -> tuple[int, int, np.ndarray]:
    cands = [np.flatnonzero(shape_fits(b, seg.head) & in_window(b, *win))
             for b, win in zip(blobs, windows, strict=True)]
    if not all(len(c) for c in cands):
        return -1, -1, np.full(3, np.nan)
    i, j = _pair_grid(*cands)
    uv_l, uv_r = blobs[0].centroids_px[i], blobs[1].centroids_px[j]
    tri = triangulation.triangulate(uv_l, uv_r, rig, refine=False)
    support = _torso_support(tri.points_mm, subject, rig, changed)
    ok = (tri.reproj_px <= seg.pair_max_reproj_px) & (tri.points_mm[:, 2] > 0) \
        & (support >= seg.min_torso_support)
    if prior_mm is not None:
        away = np.linalg.norm(tri.points_mm - prior_mm, axis=-1)
        ok &= (away <= _HEAD_GATE_MM) & (_across_the_ray(tri.points_mm, prior_mm, rig)
                                         <= _HEAD_ACROSS_GATE_MM)
    tracked = windows[0][0] is not None or windows[1][0] is not None
    if not tracked and prior_mm is None and seg.min_face_share > 0:
        # Found afresh, a head must be face-sized: a hand raised above a face the arm hides
        # is otherwise the only pair, and so "the larger, upper blob" (hard 1736).
        front = 2.0 * subject.head.radii_mm[0] * subject.head.height_mm
        for n in np.flatnonzero(ok):
            ok[n] = face_share(blobs[0].areas_px[i[n]], blobs[1].areas_px[j[n]],
                               tri.points_mm[n], rig, front) >= seg.min_face_share
    if not ok.any():
        return -1, -1, np.full(3, np.nan)
    if tracked:
        cost = _window_cost(uv_l, windows[0]) + _window_cost(uv_r, windows[1])
    else:
        # Acquisition: the larger, upper blob (paper 3.1), well supported by a torso below.
        area = blobs[0].areas_px[i] + blobs[1].areas_px[j]
        h = blobs[0].mask.shape[0]
        cost = -area / area.max() * (1.5 - (uv_l[:, 1] + uv_r[:, 1]) / (2 * h)) - support
    if prior_mm is not None:
        cost = cost + away / _HEAD_PRIOR_MM
    cost = np.where(ok, cost, np.inf)
    k = int(np.argmin(cost))
    return int(i[k]), int(j[k]), tri.points_mm[k]


# A hand pair ends an arm no worse than this below the best of the frame's candidates does
# (`arm_end.arm_end_scores`; a score is about 1 for a hand at the end of an arm seen whole, 0.5
# for one over the body, and the hand of hard 1652 beat its shirt's checks by 0.28) ...
_ARM_END_MARGIN = 0.1
# ... where the best ends an arm seen off the body: over the head and torso every pair scores
# about `arm_end.BODY_VALUE`, and what is left to tell them apart is noise (hard 1624: a hand
# over the face 0.40, a piece of the forehead beside it 0.50).
_ARM_END_SEEN = arm_end.BODY_VALUE + _ARM_END_MARGIN


def _reach_shoulders(head_mm: np.ndarray, state: SegmentState, *, recent: bool, last: bool,
                     subject: Subject) -> np.ndarray:
    """(3, 3) the shoulders a hand must be within an arm's reach of one of (`_choose_hand`):
    that of `head_mm` (this frame's head pair, or the last head seen where it has none), of the
    last agreed head where it is `recent` (`_AGREED_MAX_AGE`), and of the last frame's head
    (`SegmentState.head_mm`) where it is `last` (at most `_LAST_HEAD_MAX_AGE` frames old); NaN
    rows where not.

    The head pair's centres may be off where the hand meets the face (the view checks correct
    them later). The last frame's head is the one measured, checked and held: 46 frames after
    the views last agreed, easy 1628's pair of faces, one merged with the hand, put the head
    240 mm too deep, and the hand split off the face was out of reach of its shoulder.
    """
    none = np.full(3, np.nan)
    return np.array([body.shoulder_from_head(head_mm, subject),
                     body.shoulder_from_head(state.agreed_head_mm, subject) if recent else none,
                     body.shoulder_from_head(state.head_mm, subject) if last else none])


def _choose_hand(blobs: tuple[SkinBlobs, SkinBlobs], windows, exclude: tuple[int, int],
                 rig: StereoRig, shoulder_mm: np.ndarray, seg: SegmentSettings,
                 subject: Subject, ends_arm=None) -> tuple[int, int]:
    """(left blob, right blob) of the hand, (-1, -1) if none: a hand-shaped pair that
    triangulates, within arm's reach of a shoulder in `shoulder_mm` ((3,) or (k, 3): where
    the head might be, each row a shoulder; NaN rows are none), nearest the search windows,
    or the largest without them.

    Given `ends_arm` (hand points (N, 3) -> (N,) scores, `arm_end.arm_end_scores` at this
    frame, NaN where no legal arm reaches), a pair no legal arm reaches is no hand; and of more
    than one pair, where the best score is that of an arm seen off the body (`_ARM_END_SEEN`),
    only those within `_ARM_END_MARGIN` of it compete, on the windows or on size: a hand-sized
    skin-coloured check of a shirt is within reach, but no arm ends at it, and a window that
    holds the hand and a check alike would otherwise keep to whichever lies nearer its
    centre."""
    cands = []
    for b, win, ex in zip(blobs, windows, exclude, strict=True):
        sel = shape_fits(b, seg.hand) & in_window(b, *win)
        if ex >= 0:
            sel[ex] = False
        cands.append(np.flatnonzero(sel))
    shoulders = np.asarray(shoulder_mm, np.float64).reshape(-1, 3)
    shoulders = shoulders[np.all(np.isfinite(shoulders), axis=1)]
    if not all(len(c) for c in cands) or not len(shoulders):
        return -1, -1
    i, j = _pair_grid(*cands)
    uv_l, uv_r = blobs[0].centroids_px[i], blobs[1].centroids_px[j]
    tri = triangulation.triangulate(uv_l, uv_r, rig, refine=False)
    reach = np.linalg.norm(tri.points_mm[:, None] - shoulders[None], axis=-1).min(axis=1)
    ok = (tri.reproj_px <= seg.pair_max_reproj_px) & (tri.points_mm[:, 2] > 0) \
        & (reach <= subject.upper_arm_mm + subject.forearm_mm + seg.reach_tolerance_mm)
    if not ok.any():
        return -1, -1
    tracked = windows[0][0] is not None or windows[1][0] is not None
    if ends_arm is not None:
        # No legal arm reaches it: no hand (a piece of the face split off as one, hard 1658).
        ends = np.full(len(ok), np.nan)
        ends[ok] = ends_arm(tri.points_mm[ok])
        ok &= np.isfinite(ends)
        if ok.sum() > 1 and np.nanmax(ends) >= _ARM_END_SEEN:
            ok &= ends >= np.nanmax(ends) - _ARM_END_MARGIN
        if not ok.any():
            return -1, -1
    cost = (_window_cost(uv_l, windows[0]) + _window_cost(uv_r, windows[1])) if tracked else \
        -(blobs[0].areas_px[i] + blobs[1].areas_px[j])
    # Of equal costs (one view's window only, `_one_window_hand`), the pair nearer its epipolar
    # line.
    k = int(np.lexsort((tri.reproj_px, np.where(ok, cost, np.inf)))[0])
    return int(i[k]), int(j[k])


def _arm_end_elsewhere(blobs: tuple[SkinBlobs, SkinBlobs], chosen: tuple[int, int],
                       exclude: tuple[int, int], rig: StereoRig, shoulder_mm: np.ndarray,
                       seg: SegmentSettings, subject: Subject, ends_arm) -> tuple[int, int]:
    """`chosen`, the pair the hand windows gave, or one anywhere in the image that ends an arm
    seen off the body (`_ARM_END_SEEN`) by `_ARM_END_MARGIN` better, where `chosen` does not
    end one so: a window that settled on a skin-coloured check of the shirt finds it again
    in every frame, never misses, and so never grows back to the whole image (hard 1652 at
    downsample 4: 70 frames on one check while the hand moved about)."""
    def score(i: int, j: int) -> float:
        tri = triangulation.triangulate(blobs[0].centroids_px[[i]], blobs[1].centroids_px[[j]],
                                        rig, refine=False)
        v = float(ends_arm(tri.points_mm)[0])
        return v if np.isfinite(v) else -np.inf

    here = score(*chosen)
    if here >= _ARM_END_SEEN:
        return chosen
    anywhere = ((None, 0.0), (None, 0.0))
    other = _choose_hand(blobs, anywhere, exclude, rig, shoulder_mm, seg, subject, ends_arm)
    if min(other) < 0 or other == chosen:
        return chosen
    there = score(*other)
    return other if there >= max(_ARM_END_SEEN, here + _ARM_END_MARGIN) else chosen


def _one_window_hand(blobs: tuple[SkinBlobs, SkinBlobs], windows, exclude: tuple[int, int],
                     rig: StereoRig, shoulder_mm: np.ndarray, seg: SegmentSettings,
                     subject: Subject, ends_arm) -> tuple[int, int]:
    """The hand pair (`_choose_hand`) with one view's window kept and the other view searched
    whole; (-1, -1) if neither view's window finds one. For a frame whose windows found no
    hand: one view's track can be led off the hand by a frame measured wrong while the other's
    still holds it (hard 1775 frame 22 at downsample 4: the frame before, the hand was on the
    face and the right view's centre 22 px below it, and the window predicted from it lay
    below the hand). The other view's blob must still agree with the kept one: the epipolar
    line, the reach, and a legal arm that ends at it. Where each view's window gives a pair,
    the two compete as `_choose_hand`'s do: on `ends_arm` where one ends an arm seen off the
    body, then each on its kept window."""
    anywhere = (None, 0.0)
    pairs, costs = [], []
    for c in range(2):
        if windows[c][0] is None:
            continue
        kept = (windows[0], anywhere) if c == 0 else (anywhere, windows[1])
        pair = _choose_hand(blobs, kept, exclude, rig, shoulder_mm, seg, subject, ends_arm)
        if min(pair) >= 0 and pair not in pairs:
            pairs.append(pair)
            costs.append(float(_window_cost(blobs[c].centroids_px[[pair[c]]], windows[c])[0]))
    if not pairs:
        return -1, -1
    tri = triangulation.triangulate(blobs[0].centroids_px[[i for i, _ in pairs]],
                                    blobs[1].centroids_px[[j for _, j in pairs]], rig,
                                    refine=False)
    ends = ends_arm(tri.points_mm)
    cost = np.array(costs)
    if np.max(ends) >= _ARM_END_SEEN:
        cost = np.where(ends >= np.max(ends) - _ARM_END_MARGIN, cost, np.inf)
    return pairs[int(np.argmin(cost))]


def _pixel_centred(blobs: SkinBlobs, window: tuple[np.ndarray | None, float], exclude: int,
                   seg: SegmentSettings) -> SkinBlobs:
    """`blobs` with the centroid and area of each blob in `window` (but `exclude`) that could
    be a hand those of its full-resolution pixels, as the hand's own will be measured
    (`measure_part`). Could be: a hand's shape with half its least area, since a small hand
    the grid cuts into cells less than half full keeps fewer of its pixels in them (hard 1648:
    a hand half hidden by its sleeve, 250 px, kept 116; the least is 120)."""
    small = replace(seg.hand, min_area_px=seg.hand.min_area_px / 2)
    cand = np.flatnonzero(shape_fits(blobs, small) & in_window(blobs, *window)
                          & (np.arange(len(blobs)) != exclude))
    if not cand.size:
        return blobs
    uv, area = blobs.centroids_px.copy(), blobs.areas_px.copy()
    for k in cand:
        part = measure_part(blobs, int(k), min_relative_intensity=seg.skin.min_relative_intensity,
                            follow_thick=True)
        uv[k], area[k] = part.uv_px, part.area_px
    return replace(blobs, centroids_px=uv, areas_px=area)


def _neck_cut_centred(blobs: SkinBlobs, window: tuple[np.ndarray | None, float], exclude: int,
                      seg: SegmentSettings) -> SkinBlobs:
    """`blobs` with the centroid and area of each blob in `window` (but `exclude`) that could
    be a hand those of its thickest piece (`thickest_piece`): the hand of two that touch in
    this view. Their one blob's centre lies between them, off the epipolar line of the other
    view's hand and so in no pair (hard 1721 at 4, frames 92-96: the right view's, 2200 px,
    18 px from the hand's centre); `_agreeing_pieces` then measures the piece."""
    cand = np.flatnonzero(shape_fits(blobs, seg.hand) & in_window(blobs, *window)
                          & (np.arange(len(blobs)) != exclude))
    uv, area = blobs.centroids_px.copy(), blobs.areas_px.copy()
    for k in cand:
        part = thickest_piece(measure_part(
            blobs, int(k), min_relative_intensity=seg.skin.min_relative_intensity,
            follow_thick=True))
        if part.xs.size:
            uv[k], area[k] = part.uv_px, part.area_px
    return replace(blobs, centroids_px=uv, areas_px=area)


@dataclass(frozen=True)
class Background:
    """The empty scene of one camera and where it is already skin-coloured."""

    bgr: np.ndarray    # (H, W, 3) uint8
    skin: np.ndarray   # (H, W) bool: skin-coloured patches of the room (wooden panels, posters)
    gain_bgr: np.ndarray = field(default_factory=lambda: np.ones(3))  # (3,) see balance_gains
    room_rg: np.ndarray | None = None   # (2, N) the room's chromaticities (`room_colours`)

    def __post_init__(self) -> None:
        object.__setattr__(self, "bgr", frozen(self.bgr))
        object.__setattr__(self, "skin", frozen(self.skin))
        object.__setattr__(self, "gain_bgr", frozen(np.asarray(self.gain_bgr, np.float64)))
        if self.room_rg is not None:
            object.__setattr__(self, "room_rg", frozen(self.room_rg))


def prepare_background(background_bgr: np.ndarray, skin: SkinSettings,
                       gain_bgr: np.ndarray | None = None) -> Background:
    """A `Background` for `segment_frame`: the image, its channel gains and its own skin mask
    (in the same balanced colours as the frames will be)."""
    gain = np.ones(3) if gain_bgr is None else np.asarray(gain_bgr, np.float64)
    return Background(background_bgr, room_skin_mask(background_bgr, skin, gain), gain,
                      room_colours(background_bgr, gain, skin.min_intensity))


def prepare_backgrounds(backgrounds_bgr: tuple[np.ndarray, np.ndarray], seg: SegmentSettings
                        ) -> tuple[Background, Background]:
    """Both cameras' `Background`s; with `segment.skin.balance_cameras` each gets the gains
    that bring the pair to a common colour response (`balance_gains`)."""
    if seg.skin.balance_cameras:
        gains = balance_gains(backgrounds_bgr, max_gain=seg.skin.balance_max_gain,
                              min_intensity=seg.skin.min_intensity)
    else:
        gains = np.ones((2, 3))
    left, right = (prepare_background(b, seg.skin, g)
                   for b, g in zip(backgrounds_bgr, gains, strict=True))
    return left, right


# The body template: crops kept, one every this many frames, and how many before it is used.
_TEMPLATE_HISTORY = 15
_TEMPLATE_STRIDE = 3
_TEMPLATE_MIN_CROPS = 5
# Where the face is split from a hand over it, the template is matched this many
# half-resolution pixels each way about the projected head (`aligned_anchor`): hard 1676 frame
# 42, the head held 2-4 full-resolution px off the face, whose eyes and hairline then seeded the
# hand. Only the template moves: the face's outline is grown by `_FACE_MARGIN_PX` for that, and
# its remembered skin shrunk before it seeds the face.
_TEMPLATE_SHIFT_HALF_PX = 3
# Weight of the newest face in the learnt skin box (the rest is the box learnt so far).
_FACE_BOX_WEIGHT = 0.3
# A learnt box goes back to the default after this many frames in a row without a head pair: a
# box that let something else join the face (clothes, a panel) must not keep it lost for good.
_BOX_RESET_MISSES = 15
# The face's area (the projected head) is grown by this many px when it is taken out.
_FACE_MARGIN_PX = 6
# A hand found off the face must have an area within this factor of its recent median or its
# last area (`_usual_area`): a piece of it is smaller, one with the face larger. Not much
# tighter: a hand grows as it comes towards the camera while it is one blob with the face, and
# the split along its edge keeps most of the face out.
_HAND_AREA_FACTOR = 2.0
# The hand's usual area is that of its last few frames as a blob of its own: it grows tenfold as
# it comes out from behind the body, and a longer memory would call the whole hand a piece.
_HAND_AREA_HISTORY = 5


def _usual_area(area_px: float, history: tuple[float, ...]) -> bool:
    """Is `area_px` within `_HAND_AREA_FACTOR` of the median of `history` (long enough for
    `off_usual`), or of its last area? A hand that turns towards the camera as it reaches the
    face doubles its area in a few frames, and the median lags behind (hard 1670's, 448 px
    five frames before it met the face, 810 px the frame before, 906 px off the face)."""
    dev = off_usual(area_px, history)
    if dev is None:
        return False
    last = abs(float(np.log(area_px / history[-1])))
    return min(dev, last) <= np.log(_HAND_AREA_FACTOR)


def _larger_than_usual(area_px: float, history: tuple[float, ...]) -> bool:
    """Is `area_px` more than `_HAND_AREA_FACTOR` times the hand's usual area, both the median
    of `history` and its last? False while `history` is too short to say (`off_usual`)."""
    if off_usual(area_px, history) is None:
        return False
    return area_px > _HAND_AREA_FACTOR * max(float(np.median(history)), history[-1])


def _holds_the_face(blobs: tuple[SkinBlobs, SkinBlobs], pair: tuple[int, int],
                    head_idx: tuple[int, int], hand_areas: tuple[tuple[float, ...], ...],
                    seg: SegmentSettings) -> bool:
    """Whether the hand pair `pair` holds the face too: no face found in either view
    (`head_idx`), and the hand more than twice its usual size in one (`_larger_than_usual`).
    The face is then one blob with it there, and the pair's point lies between them (hard 1694
    frames 34-35 at 8: the left view's 3400 px, its usual 1450; 319-335 mm off, at the face).
    A hand truly grown that much (out from behind the body) is lost only while no face is
    found, where no pose is made anyway; the usual area is its own frames' again after."""
    rel = seg.skin.min_relative_intensity
    return max(head_idx) < 0 and any(
        _larger_than_usual(measure_part(b, k, min_relative_intensity=rel,
                                        follow_thick=True).area_px, h)
        for b, k, h in zip(blobs, pair, hand_areas, strict=True))


def _apart_from_face(off_face: SkinBlobs, index: int, blobs: SkinBlobs, face_index: int
                     ) -> bool:
    """Is blob `index` of the blobs left with the face taken out (`blobs_off_the_face`) one that
    lay apart from the face (`face_index` of `blobs`) before: no coarse cell of it on or next to
    the face's? Then it is no piece split off the face, nor hair over it, and it is whole
    whatever its area: a hand that turns towards the camera while it is on one view's face
    grows there, and is more than twice its last area apart when the other view still sees it
    on the face (hard 1715 frames 55-56 at 8: 1675 px, its last 788 from 13 frames before)."""
    if face_index < 0:
        return False
    return not (blob_cells_of(off_face, index) & blob_cells_of(blobs, face_index, grow=1)).any()


def _whole_hand(blobs: SkinBlobs, index: int, history: tuple[float, ...],
                foreground: np.ndarray, seg: SegmentSettings) -> bool:
    """Is blob `index` a whole hand: are its skin pixels of the usual area, or its outline
    (`hand_outline`, the edge against the face left out)? Pixels, not coarse cells: the cells
    of a hand cut from the face along its edge are partly filled; followed as a hand's part is,
    so that its area is that of the history's."""
    part = measure_part(blobs, index, min_relative_intensity=seg.skin.min_relative_intensity,
                        follow_thick=True)
    if _usual_area(part.area_px, history):
        return True
    fit = hand_outline(part.xs, part.ys, foreground)
    return fit is not None and _usual_area(fit[1], history)


# A hand pair whose centres disagree by more than this (the reprojection error of their linear
# triangulation, px; a whole hand's pair is off by 0.1-0.3) is tried piece by piece, and a pair
# with a piece is taken only where it agrees as a whole hand's does, within `_PIECE_AGREES_PX`.
# Agreeing says nothing of a piece's shift along the epipolar line, which is depth: a hand split
# off the face is left whole (hard 1682 frame 119, the left view's hand before the face: its
# thickest piece 9 px along the line from the hand's centre, the pair agreeing within 1.4 px at
# 8 and 0.7 at 4, 74 and 28 mm off where the whole was 32 and 4).
_PIECES_REPROJ_PX = 2.0
_PIECE_AGREES_PX = 1.0


def _whole_or_pieces(part: BlobPart) -> tuple[BlobPart, ...]:
    """The part, then its largest piece and its thickest (`pieces`, `thickest_piece`) where they
    are less than it and hold most of it."""
    out = [part]
    for piece in (pieces(part)[0], thickest_piece(part)):
        if 2 * piece.area_px > part.area_px and all(piece.area_px != p.area_px for p in out):
            out.append(piece)
    return tuple(out)


def _pair_reproj_px(pairs: list[tuple[BlobPart, BlobPart]], rig: StereoRig) -> np.ndarray:
    """(P,) the reprojection error (px) of each pair of centres, triangulated linearly."""
    return triangulation.triangulate(np.array([p.uv_px for p, _ in pairs]),
                                     np.array([q.uv_px for _, q in pairs]), rig,
                                     refine=False).reproj_px


def _agreeing_pieces(hands: tuple[BlobPart, BlobPart], rig: StereoRig
                     ) -> tuple[BlobPart, BlobPart]:
    """The hand's pixels in each view: the whole part, or a piece of it (`_whole_or_pieces`)
    where the whole pair's centres disagree (`_PIECES_REPROJ_PX`) and a pair with the piece
    agrees (`_PIECE_AGREES_PX`); of several that do, the one that agrees best. What the coarse
    grid joined to the hand (the other hand, 2 px from it at full resolution, or touching it)
    moves the centre of mass off the epipolar line: easy 1698 at 8, frames 90-104, 4.2-4.8 px
    and 25-30 mm, which the triangulate stage marked `high_reproj` and the tracker left out.
    Blind where that piece lies along the epipolar line: the whole pair then agrees."""
    if not _pair_reproj_px([hands], rig)[0] > _PIECES_REPROJ_PX:
        return hands
    options = [(p, q) for p in _whole_or_pieces(hands[0]) for q in _whole_or_pieces(hands[1])]
    err = _pair_reproj_px(options, rig)
    best = int(np.argmin(np.where(np.isfinite(err), err, np.inf)))
    return options[best] if err[best] <= _PIECE_AGREES_PX else hands


def _lit_as_face(blobs: SkinBlobs, index: int, faces: SkinBlobs, face_index: int,
                 seg: SegmentSettings) -> bool:
    """Is blob `index` as bright as skin: its median R+G+B at least `min_relative_intensity`
    x that of the face (blob `face_index` of `faces`; True without one)? Brown hair can have
    the chromaticity of skin, and a band of it above the face's remembered skin is left over
    when the face is taken out (hard 1661's, a quarter as bright as the face: a hand on its
    head in both views)."""
    if face_index < 0:
        return True
    rel = seg.skin.min_relative_intensity
    part = measure_part(blobs, index, follow_thick=True)
    face = measure_part(faces, face_index, min_relative_intensity=rel, follow=True)
    if not (part.xs.size and face.xs.size):
        return True
    lum = float(np.median(blobs.intensity[part.ys, part.xs]))
    return lum >= rel * float(np.median(faces.intensity[face.ys, face.xs]))


# The hand's last whole outline is expected where its track predicts it for this many frames
# after (hard 1733's hand was over the right view's face for 19 frames, 72-90 at 8).
_HAND_PRIOR_MAX_AGE = 30


def _hand_priors(state: SegmentState, hand_win, frame: int, size: tuple[int, int]
                 ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per view, (H, W) bool where the hand is expected: its pixels the last frame it was
    whole (`SegmentState.hand_whole`, at most `_HAND_PRIOR_MAX_AGE` frames ago), moved so that
    their centre lies at the predicted one (`hand_win`'s centre); None without either."""
    out: list[np.ndarray | None] = []
    for c in range(2):
        whole, centre = state.hand_whole[c], hand_win[c][0]
        if whole is None or centre is None or frame - whole[0] > _HAND_PRIOR_MAX_AGE \
                or not whole[2].xs.size:
            out.append(None)
            continue
        part = whole[2]
        du, dv = np.rint(np.asarray(centre, float) - part.uv_px).astype(np.int64)
        xs, ys = part.xs + du, part.ys + dv
        inside = (xs >= 0) & (xs < size[0]) & (ys >= 0) & (ys < size[1])
        mask = np.zeros(size[::-1], bool)
        mask[ys[inside], xs[inside]] = True
        out.append(mask)
    return out[0], out[1]


# A hand split off the face with less than this share of its expected outline's area in a view
# is split again from that outline (hard 1727 at 4: hand p90 19.2 -> 15.5 mm). Hard 1733 frames
# 109-119 at 8, the right view's hand cut to 880-1180 px of its 1560-1950, are not mended: the
# outline it last had whole (frame 105) is as small.
_EXPECTED_SHARE = 0.7


def _short_of_expected(found: tuple[tuple[SkinBlobs, SkinBlobs], int, int],
                       priors: tuple[np.ndarray | None, np.ndarray | None],
                       seg: SegmentSettings) -> bool:
    """Is the hand split off the face (`found`: the blobs and the hand's index in each view)
    less than `_EXPECTED_SHARE` of its expected outline (`priors`) in a view that has one?"""
    blobs, idx = found[0], found[1:]
    return any(prior is not None and measure_part(
        b, k, min_relative_intensity=seg.skin.min_relative_intensity,
        follow_thick=True).area_px < _EXPECTED_SHARE * float(prior.sum())
        for b, k, prior in zip(blobs, idx, priors, strict=True))


# A whole hand laid over the other view's blob of face and hand (`place_whole_hand`) is taken
# where at least this share of its pixels stands off the face (fewer pin it nowhere), where it
# covers this share of them, and where at most this share of it lies off that blob's skin (a
# sleeve may hide the wrist differently in each view: hard 1790 frames 88-94, 15-18 %).
_FIT_MIN_SURE = 0.1
_FIT_MIN_COVERED = 0.6
_FIT_MAX_SPILL = 0.25


# The views see a hand turned towards one of them at different sizes, beyond their optics: the
# placement is tried at these times the optics' ratio too (hard 1691 frames 32-38: the left view
# saw the hand 1.26-1.31 times the right's area, the optics 1.05; hand p90 at 8 19.3 -> 18.3).
_FIT_SCALES = (0.85, 0.92, 1.0, 1.08, 1.17)


def _placed_from(part: BlobPart, c: int, merged: np.ndarray, sure: np.ndarray,
                 shoulder_mm: np.ndarray, reach_mm: float, rig: StereoRig):
    """View `c`'s whole hand `part` laid over the other view's `merged` blob of face and hand
    (`sure`: its skin off the face, `sure_hand`), along the epipolar line of its centre within
    `reach_mm` of `shoulder_mm`: (placement, the laid pixels (xs, ys) before their shift, the
    pair's triangulation), or None where it lies nowhere.

    The other view sees the hand larger as its scale there is (`view_scales`, and
    `_FIT_SCALES` about that): first at the ray's point nearest the shoulder, then again at the
    point the first placement gave."""
    o = 1 - c
    cam, other = rig.camera(CAMERAS[c]), rig.camera(CAMERAS[o])
    shifts = epipolar_shifts(part.uv_px, cam, other, shoulder_mm, reach_mm)
    at = point_on_ray_near(cam, part.uv_px, shoulder_mm)
    for _ in range(2):
        scales = view_scales(at, rig)
        best = None
        for k in _FIT_SCALES:
            pixels = scaled_pixels(part.xs, part.ys, part.uv_px, k * scales[o] / scales[c])
            fit = place_whole_hand(*pixels, merged, sure, shifts)
            if fit is not None and (best is None or fit.score > best[0].score):
                best = (fit, pixels)
        if best is None:
            return None
        fit, (xs, ys) = best
        uv = [part.uv_px, part.uv_px]
        uv[o] = part.uv_px + fit.shift_px
        tri = triangulation.triangulate(uv[0][None], uv[1][None], rig, refine=False)
        at = tri.points_mm[0]
    return fit, (xs, ys), tri


def _hand_fitted_over_face(blobs: tuple[SkinBlobs, SkinBlobs],
                           own_blobs: tuple[SkinBlobs, SkinBlobs], face_blobs: tuple[int, int],
                           hand_win, face_mm: np.ndarray, state: SegmentState, rig: StereoRig,
                           seg: SegmentSettings, subject: Subject, shoulder_mm: np.ndarray,
                           ends_arm=None, *, split: bool = False):
    """A hand one view sees whole and apart from the face, found in the other where it is one
    blob with that face: (blobs, left index, right index, that view, shift px), or None.

    `face_blobs` are each view's blob of the face (-1 for none), `face_mm` where the face is
    (its remembered skin is placed at its projection). The whole hand is a hand-shaped blob in
    its window of the usual area or larger: a blob of its own, apart from the face, is no piece
    of the hand, and one that turned towards the camera while on the face grew there unmeasured
    (hard 1784 frame 67: 2341 px, its last area 909 from before it met the face, 2377 in
    truth). Its pixels are laid along the epipolar line of its centre over the other view's
    face blob (`_placed_from`), and taken where they fit and the pair is within arm's reach of
    a shoulder (and, given `ends_arm`, ends a legal arm). The other view's blob is the placed
    hand on its skin; its centre is the whole one's moved by the shift.

    With `split`, the whole hand is one split off the face (`blobs_off_the_face`): whole by its
    outline, it may have left a part of its skin with the face, and it need cover only its
    share of the usual area of what of the other view's hand lies off the face. It is not
    larger than usual: that would be a piece of the face come with it.
    """
    size = rig.image_size_px
    shoulders = np.asarray(shoulder_mm, np.float64).reshape(-1, 3)
    shoulders = shoulders[np.all(np.isfinite(shoulders), axis=1)]
    reach = subject.upper_arm_mm + subject.forearm_mm + seg.reach_tolerance_mm
    rel = seg.skin.min_relative_intensity
    best = None
    for c in range(2):
        o, m = 1 - c, face_blobs[1 - c]
        if m < 0 or state.face_shapes[o] is None or not len(shoulders):
            continue
        anchor = rig.camera(CAMERAS[o]).project(np.asarray(face_mm, float)[None])[0]
        face = face_shape_mask(state.face_shapes[o], anchor, size, margin_px=1)
        merged = np.zeros(size[::-1], bool)
        mx, my = blob_pixels(blobs[o], m)
        merged[my, mx] = True
        sure = sure_hand(merged, face)
        cands = shape_fits(own_blobs[c], seg.hand) & in_window(own_blobs[c], *hand_win[c])
        if 0 <= face_blobs[c] < len(cands):
            cands[face_blobs[c]] = False
        for k in np.flatnonzero(cands):
            part = measure_part(own_blobs[c], int(k), min_relative_intensity=rel,
                                follow_thick=True)
            if not part.xs.size or not (_usual_area(part.area_px, state.hand_areas[c]) or (
                    not split and _larger_than_usual(part.area_px, state.hand_areas[c]))):
                continue
            min_covered = _FIT_MIN_COVERED * (
                min(1.0, part.area_px / float(np.median(state.hand_areas[c]))) if split else 1.0)
            for s in shoulders:
                got = _placed_from(part, c, merged, sure, s, reach, rig)
                if got is None:
                    continue
                fit, pixels, tri = got
                X = tri.points_mm[0]
                if fit.sure_px < _FIT_MIN_SURE * part.area_px or fit.covered < min_covered \
                        or fit.spill > _FIT_MAX_SPILL:
                    continue
                if not (tri.reproj_px[0] <= seg.pair_max_reproj_px and X[2] > 0
                        and np.linalg.norm(X[None] - shoulders, axis=1).min() <= reach):
                    continue
                if ends_arm is not None and not np.isfinite(ends_arm(X[None])[0]):
                    continue
                if best is None or fit.score > best[0]:
                    best = (fit.score, c, int(k), pixels, fit)
                break
    if best is None:
        return None
    _, c, k, (xs, ys), fit = best
    o = 1 - c
    step = np.round(fit.shift_px).astype(np.int64)
    xs, ys = xs + step[0], ys + step[1]
    inside = (xs >= 0) & (xs < size[0]) & (ys >= 0) & (ys < size[1])
    placed = np.zeros(size[::-1], bool)
    placed[ys[inside], xs[inside]] = True
    placed &= blobs[o].mask
    image = blobs[o].image_bgr if blobs[o].image_bgr.size else None
    found = find_blobs(placed, downsample=seg.downsample, min_cell_fill=seg.min_cell_fill,
                       intensity=blobs[o].intensity, image_bgr=image)
    if not len(found):
        return None
    out, idx = [own_blobs[0], own_blobs[1]], [k, k]
    out[o], idx[o] = found, int(np.argmax(found.areas_px))
    return (out[0], out[1]), idx[0], idx[1], o, fit.shift_px


# A hand split off the face lies well off the whole hand placed there from the other view where
# more than this share of either lies off the other grown by `_PLACED_GROWTH_PX` (a split that
# follows the hand's edge: at most 9 % in hard 1679 frames 92-105).
_SPLIT_OFF_PLACED = 0.2
_PLACED_GROWTH_PX = 1


def _share_off(mask: np.ndarray, other: np.ndarray) -> float:
    """Share of `mask`'s pixels off `other` grown by `_PLACED_GROWTH_PX` (0 for an empty one)."""
    n = int(mask.sum())
    if n == 0:
        return 0.0
    grown = cv2.dilate(other.astype(np.uint8), np.ones((2 * _PLACED_GROWTH_PX + 1,) * 2,
                                                       np.uint8)).astype(bool)
    return float((mask & ~grown).sum()) / n


def _split_took_face(split: tuple[SkinBlobs, SkinBlobs], idx: tuple[int, int], fitted,
                     seg: SegmentSettings) -> bool:
    """Does the hand split off the face (`split`, `idx`) in the view where `fitted` (from
    `_hand_fitted_over_face`) placed it lie well off that placement (`_SPLIT_OFF_PLACED`)? A
    split along the edges measures the hand there itself, where it finds the edge; where it
    follows the face's features instead, a third of the face can come with it (hard 1790 frames
    91-94: 1744 px for a hand of 1063, 8-10 px towards the face), or a quarter of the hand stay
    with the face."""
    blobs, _, _, o, _ = fitted
    placed = blobs[o].mask
    part = measure_part(split[o], idx[o], min_relative_intensity=seg.skin.min_relative_intensity,
                        follow_thick=True)
    if not part.xs.size:
        return True
    mine = np.zeros(placed.shape, bool)
    mine[part.ys, part.xs] = True
    return max(_share_off(mine, placed), _share_off(placed, mine)) > _SPLIT_OFF_PLACED


def blobs_off_the_face(blobs: tuple[SkinBlobs, SkinBlobs], frames_bgr: tuple[np.ndarray, ...],
                       head_mm: np.ndarray, templates: tuple[BodyTemplate, BodyTemplate],
                       rig: StereoRig, seg: SegmentSettings, subject: Subject,
                       faces: tuple[FaceShape | None, FaceShape | None] = (None, None),
                       hand_priors: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
                       ) -> tuple[SkinBlobs, SkinBlobs] | None:
    """Each view's skin blobs with the face taken out; None while a view has neither its body
    template learnt nor its face's shape remembered.

    A hand in front of the face, or touching it, is one skin blob with it. The face lies within
    the projected head (grown by `_FACE_MARGIN_PX`) and, where a view's `faces` shape is known
    (the face's skin when it was last whole), within that shape grown as much: a hand beside the
    face, inside the head's outline but off its skin, stays whole. Skin outside it, and skin
    that no longer looks as the body template has it (`template_changes`), is surely the hand;
    the face's remembered skin away from that is surely the face. Between them, a hand over the
    face looks much like it: the split follows the image's edges (`face_of_merged_skin`). What
    is left of the skin mask is labelled again: the hand, and whatever skin is not the face.
    Before the template knows the face (five crops, one a frame at first) no skin is known
    to have changed, and the face's shape alone takes it out: a hand beside the face in the
    first frames, one blob with it in a view. Where a view's `hand_priors` says where the hand
    is expected (`_hand_priors`), the split floods from there too (`face_of_merged_skin`).
    """
    out = []
    size = rig.image_size_px
    for c, cam in enumerate(CAMERAS):
        template = templates[c]
        ready = template.box_px is not None and len(template.crops) >= _TEMPLATE_MIN_CROPS
        if not ready and faces[c] is None:
            return None
        camera = rig.camera(cam)
        anchor = camera.project(np.asarray(head_mm, float)[None])[0]
        face = body_part_mask(head_mm, subject, camera, size, "head", margin_px=_FACE_MARGIN_PX)
        if faces[c] is not None:
            face &= face_shape_mask(faces[c], anchor, size, margin_px=_FACE_MARGIN_PX)
        if ready:
            grey = grey_half(frames_bgr[c])
            at = aligned_anchor(grey, anchor, template, max_shift_half_px=_TEMPLATE_SHIFT_HALF_PX,
                                min_crops=_TEMPLATE_MIN_CROPS)
            crop = head_relative_crop(grey, at, template.box_px)
            change = template_changes(crop, at, face, template,
                                      threshold=seg.body_change_threshold,
                                      min_crops=_TEMPLATE_MIN_CROPS)
        else:
            change = np.zeros(size[::-1], bool)
        if change is None:
            return None
        skin = blobs[c].mask
        core = face_shape_mask(faces[c], anchor, size, margin_px=0) if faces[c] is not None \
            else body_part_mask(head_mm, subject, camera, size, "head")
        kept = face_of_merged_skin(frames_bgr[c], skin, face, core, change, hand_priors[c])
        out.append(find_blobs(skin & ~kept, downsample=seg.downsample,
                              min_cell_fill=seg.min_cell_fill, open_cells=seg.open_cells,
                              intensity=blobs[c].intensity, image_bgr=frames_bgr[c]))
    return out[0], out[1]


# Of the face's area (its remembered shape, else the projected head), how much a blob must cover
# to be the face's, merged with the hand, where the head's point falls in none.
_FACE_COVER = 0.2


def _blob_over_face(blobs: SkinBlobs, uv_px: np.ndarray, head_mm: np.ndarray, camera,
                    subject: Subject, shape: FaceShape | None) -> int:
    """The blob at a head's projection `uv_px` in a view that saw no face: the one whose cell
    holds it, else the one covering at least `_FACE_COVER` of the face there (its remembered
    `shape`, else the projected head); -1 for none. The face merged with a hand before it may
    leave the head's point in a hole of the blob: the eyes, or the hand's edge (hard 1679,
    frames 93-101 at 8: the blob was taken for the hand, 70-169 mm off)."""
    k = blob_at(blobs, uv_px)
    if k >= 0 or not np.all(np.isfinite(uv_px)):
        return k
    size = blobs.mask.shape[::-1]
    face = face_shape_mask(shape, uv_px, size, margin_px=0) if shape is not None else \
        body_part_mask(head_mm, subject, camera, size, "head")
    ys, xs = np.nonzero(face)
    if ys.size == 0:
        return -1
    f = blobs.downsample
    h, w = blobs.labels.shape
    cells = blobs.labels[np.minimum(ys // f, h - 1), np.minimum(xs // f, w - 1)]
    counts = np.bincount(cells, minlength=2)
    counts[0] = 0
    best = int(np.argmax(counts))
    return best - 1 if counts[best] > 0 and counts[best] >= _FACE_COVER * ys.size else -1


def _head_projected(views: list[ViewResult], head_mm: np.ndarray, rig: StereoRig,
                    cameras: tuple[int, ...]) -> list[ViewResult]:
    """`views` with the head centre of the given cameras (0 left, 1 right) replaced by the
    projection of `head_mm`."""
    out = list(views)
    for c in cameras:
        out[c] = replace(out[c], head_px=rig.camera(CAMERAS[c]).project(head_mm[None])[0])
    return out


# How far the two views' face heights may differ (a fraction, scaled to one depth) for one face
# to be hidden from the side.
_SIDE_HIDDEN_HEIGHT = 0.1


def _height(part: BlobPart) -> float:
    """A blob's height in px, between its pixels' 1st and 99th percentile rows."""
    return max(float(np.percentile(part.ys, 99.0) - np.percentile(part.ys, 1.0)), 1.0)


def _side_hidden_face(views: list[ViewResult], faces: tuple[BlobPart, BlobPart],
                      head_mm: np.ndarray, rig: StereoRig, tolerance: float
                      ) -> list[ViewResult]:
    """`views` with the centre of a face the arm hides a side of, in one view, taken from its
    free edge (`centre_from_free_edge`); unchanged where the areas agree within `tolerance`.

    For the views that have not agreed yet: no agreed head lends its depth, and the face's
    centroid lies off towards its free side (standard 1502 starts with the raised arm over the
    right view's face, the head 150 mm short for 25 frames). The hand is a blob of its own in
    both views, so neither face has taken it in: the smaller is the hidden one, and the arm hides
    its side towards the hand. Hidden from the side, it is as tall as the whole one (within
    `_SIDE_HIDDEN_HEIGHT`, the two scaled to one depth): faces of sizes the rig cannot see
    together, or cut at the top or bottom, keep their centroids.
    """
    r = area_ratio(views[0].head_area_px, views[1].head_area_px, head_mm, rig)
    if not abs(r) > np.log1p(tolerance):
        return views
    hidden = 1 if r > 0 else 0
    whole = 1 - hidden
    side = views[hidden].hand_px[0] - views[hidden].head_px[0]
    if not (np.isfinite(side) and side != 0 and faces[hidden].xs.size and faces[whole].xs.size):
        return views
    scales = view_scales(head_mm, rig)
    tall = _height(faces[hidden]) / _height(faces[whole]) * scales[whole, 1] / scales[hidden, 1]
    if abs(np.log(tall)) > np.log1p(_SIDE_HIDDEN_HEIGHT):
        return views
    u = centre_from_free_edge(faces[hidden].xs, faces[whole].xs, views[whole].head_px[0],
                              cut_hi=side > 0, scale=scales[whole, 0] / scales[hidden, 0])
    out = list(views)
    out[hidden] = replace(views[hidden], head_px=np.array([u, views[hidden].head_px[1]]))
    return out


def _grown_since_apart(areas_px: tuple[float, float], state: SegmentState, frame: int,
                       tolerance: float) -> tuple[bool, bool]:
    """Per view, has the face grown by more than `tolerance` (a fraction) since the hand was
    last apart from both faces (`SegmentState.apart`, at most `_AGREED_MAX_AGE` frames ago)?
    Then the hand lies on that view's face. In both views the two merged blobs may even agree
    (hard 1618's did, its head 90 mm short for 12 frames: a hand in front of the face is nearer
    the cameras); in one, the pair of a whole face and a merged one is far off in depth (hard
    1618 again, 237 mm too deep for 11 frames)."""
    if state.apart is None or frame - state.apart[0] > _AGREED_MAX_AGE:
        return False, False
    grown = tuple(bool(a > (1.0 + tolerance) * b)
                  for a, b in zip(areas_px, state.apart[1], strict=True))
    return grown[0], grown[1]


def _merged_in_one_view(areas_px: tuple[float, float], state: SegmentState,
                        grown: tuple[bool, bool], tolerance: float) -> int | None:
    """The view (0 left, 1 right) whose face alone has grown since the hand was apart
    (`_grown_since_apart`), the other's within `tolerance` of its area then; None if not so."""
    if grown[0] == grown[1] or state.apart is None:
        return None
    merged = 0 if grown[0] else 1
    other = 1 - merged
    whole = abs(float(np.log(areas_px[other] / state.apart[1][other]))) <= np.log1p(tolerance)
    return merged if whole else None


# `subject_skin`: the largest hole in the changed pixels that is taken for a speckle.
_PINHOLE_MAX_PX = 100


def subject_skin(frame_skin: np.ndarray, background: Background, changed: np.ndarray
                 ) -> np.ndarray:
    """Skin of the subject: skin pixels of the frame, less those that were skin-coloured in the
    empty room and have not `changed` (a hand next to a wooden panel is then not one blob with
    it). Skin where the room was not skin-coloured is kept even if background subtraction
    missed it.

    `changed` should be a difference from the background at the camera's noise level, not the
    silhouette's threshold: a hand in front of a panel of its own colour differs from it only
    by its shading, often by less than the silhouette threshold. So little, at times, that only
    some of its pixels pass: the unchanged holes it encloses (4-connected, up to
    `_PINHOLE_MAX_PX`) count as changed, or the speckled hand fills too few of the grid's cells
    and falls apart (hard 1630's hand p90 41.2 -> 25.9 mm at downsample 8). Unlike a closing,
    this never grows the skin into the panel along its outline (a 5-px closing cost the sample
    session's hand 3 mm of p90)."""
    n, holes, stats, _ = cv2.connectedComponentsWithStats((~changed).astype(np.uint8),
                                                          connectivity=4)
    small = stats[:, cv2.CC_STAT_AREA] <= _PINHOLE_MAX_PX
    small[0] = False   # label 0: the changed pixels themselves
    return frame_skin & ~(background.skin & ~(changed | small[holes]))


def _arm_end_test(head_mm: np.ndarray, fg: tuple[np.ndarray, np.ndarray], rig: StereoRig,
                  seg: SegmentSettings, subject: Subject, limits: AngleLimits, *,
                  unreachable_is_no_hand: bool = True):
    """Hand points (N, 3) -> `arm_end.arm_end_scores` of this frame, for a head at `head_mm`;
    the whole-image silhouettes are made on first use, and each point is scored once (the
    pair `_choose_hand` chose is weighed again by `_arm_end_elsewhere`, and the retries see the
    same pairs). A point no legal arm reaches scores NaN (no hand, `_choose_hand`) if
    `unreachable_is_no_hand`, else 0: a head not yet measured at full resolution may put the
    shoulder too far off to tell."""
    size = rig.image_size_px
    shoulder = body.shoulder_from_head(head_mm, subject)
    sils: list[np.ndarray] = []
    scored: dict[bytes, float] = {}

    def ends_arm(hands_mm: np.ndarray) -> np.ndarray:
        keys = [np.round(np.asarray(p, np.float64), 3).tobytes()
                for p in np.asarray(hands_mm).reshape(-1, 3)]
        new = [k for k, key in enumerate(keys) if key not in scored]
        if new:
            if not sils:
                sils.extend(arm_silhouette(f, body_area_mask(head_mm, subject, rig.camera(cam),
                                                             size,
                                                             margin_px=seg.body_mask_margin_px),
                                           (0, 0, *size))
                            for f, cam in zip(fg, CAMERAS, strict=True))
            points = np.asarray(hands_mm, np.float64).reshape(-1, 3)[new]
            scores = arm_end.arm_end_scores(shoulder, points, head_mm, (sils[0], sils[1]), rig,
                                            subject, limits, slack_mm=seg.reach_tolerance_mm)
            scored.update((keys[k], float(v)) for k, v in zip(new, scores, strict=True))
        out = np.array([scored[key] for key in keys])
        return out if unreachable_is_no_hand else np.nan_to_num(out, nan=0.0)
    return ends_arm


# Clothes colours are learnt away from the hand: not within this of its 3-D point (a hand's
# centre is some 100 mm from its fingertips), in each view.
_HAND_CLEAR_MM = 150.0


def _colours_learnt(colours: list[SubjectColours | None],
                    frames_bgr: tuple[np.ndarray, np.ndarray],
                    backgrounds: tuple[Background, Background],
                    blobs: tuple[SkinBlobs, SkinBlobs], head_idx: tuple[int, int],
                    head_mm: np.ndarray, hand_mm: np.ndarray,
                    changed: tuple[np.ndarray, np.ndarray], on_body: list[np.ndarray | None],
                    torsos: list[np.ndarray], rig: StereoRig, seg: SegmentSettings
                    ) -> list[SubjectColours | None]:
    """Each view's face and clothes colours (`clothes_colour.SubjectColours`) moved towards
    this frame's: the face is the head blob's skin (`face_colours`), the clothes the pixels of
    the torso (`torsos`, the body model's, per view) that changed from the empty room, less the
    arm in front of the body (`on_body`, the body template's change, where known) and the
    surroundings of the hand: the hand's colours are the face's, and its shaded rim, taught as
    the shirt's, would be taken from it."""
    out = list(colours)
    size = rig.image_size_px
    for c, cam in enumerate(CAMERAS):
        camera = rig.camera(cam)
        gain = backgrounds[c].gain_bgr
        face_rg = face_colours(frames_bgr[c], gain, blobs[c].bboxes_px[head_idx[c]], changed[c],
                               seg.skin)
        clothes = torsos[c] & changed[c]
        if on_body[c] is not None:
            clothes &= ~on_body[c]
        if np.all(np.isfinite(hand_mm)):
            (u, v), z = camera.project(hand_mm[None])[0], camera.depth_mm(hand_mm[None])[0]
            radius = camera.K[0, 0] * _HAND_CLEAR_MM / max(float(z), 1.0)
            ys, xs = np.ogrid[:size[1], :size[0]]
            clothes &= (xs - u) ** 2 + (ys - v) ** 2 > radius ** 2
        cloth_rg = clothes_colours(frames_bgr[c], gain, clothes, seg.skin.min_intensity)
        if face_rg is not None and cloth_rg is not None:
            out[c] = learnt(out[c], face_rg, cloth_rg, _FACE_BOX_WEIGHT)
    return out


def segment_frame(frame: int, frames_bgr: tuple[np.ndarray, np.ndarray],
                  backgrounds: tuple[Background, Background], rig: StereoRig,
                  state: SegmentState, *, settings: SegmentSettings, subject: Subject,
                  limits: AngleLimits | None = None) -> tuple[FrameSegmentation, SegmentState]:
    """Segment one stereo pair: head and hand blobs, their 3-D points, arm silhouettes.

    Parameters
    ----------
    frame : int
        Frame index (the predictors' clock).
    frames_bgr : ((H, W, 3) uint8, (H, W, 3) uint8)
        The pair (left, right).
    backgrounds : (Background, Background)
        The empty scene of each camera (`prepare_background`).
    rig : StereoRig
        The calibration.
    state : SegmentState
        What the previous frame left; `SegmentState()` for the first.
    settings, subject
        `Settings.segment` and `Settings.subject`.
    limits : AngleLimits, optional
        `Settings.track.limits` (Table 1): with them, of several hand candidates only those
        that end an arm a legal pose reaches compete (`_choose_hand`); without them every pair
        within reach does.

    Returns
    -------
    (FrameSegmentation, SegmentState)
        The frame's outcome (NaN for what was not found) and the state for the next frame.
    """
    seg = settings
    size = rig.image_size_px
    gains = tuple(brightness_gain(f, b.bgr) for f, b in zip(frames_bgr, backgrounds, strict=True))
    diffs = tuple(background_difference(f, b.bgr, gain=g)
                  for f, b, g in zip(frames_bgr, backgrounds, gains, strict=True))
    fg = tuple(foreground_mask(f, b.bgr, threshold=seg.background_threshold,
                               closing_kernel_px=seg.closing_kernel_px, difference=d)
               for f, b, d in zip(frames_bgr, backgrounds, diffs, strict=True))
    skins = tuple(box_settings(seg.skin, box) for box in state.skin_boxes)
    # Chromaticities of the box that are the subject's clothes, not skin.
    not_skin = tuple(None if cl is None or not seg.skin.adapt_to_clothes else clothes_cells(
        cl, (sk.r_min, sk.r_max, sk.g_min, sk.g_max)) for cl, sk in zip(state.colours, skins,
                                                                         strict=True))
    # With a learnt box the room's own skin-coloured patches are those of that box.
    backgrounds = tuple(b if box is None else replace(b, skin=room_skin_mask(b.bgr, sk,
                                                                             b.gain_bgr))
                        for b, box, sk in zip(backgrounds, state.skin_boxes, skins, strict=True))
    # Changed from the empty room at the camera's noise level (see `subject_skin`).
    changed = tuple(room_change(d, threshold=seg.skin_change_threshold,
                                noise_factor=seg.skin_change_noise_factor) for d in diffs)
    blobs = tuple(find_blobs(subject_skin(skin_mask(f, sk, b.gain_bgr, ns), b, ch),
                             downsample=seg.downsample, min_cell_fill=seg.min_cell_fill,
                             open_cells=seg.open_cells, image_bgr=f)
                  for f, b, ch, sk, ns in zip(frames_bgr, backgrounds, changed, skins, not_skin,
                                              strict=True))
    kw = dict(margin_px=seg.search_margin_px, growth=seg.search_growth)
    head_win = tuple(search_window(t, frame, size, **kw) for t in state.head)
    hand_win = tuple(search_window(t, frame, size, **kw) for t in state.hand)

    recent = state.agreed_frame >= 0 and frame - state.agreed_frame <= _AGREED_MAX_AGE
    last = state.head_frame >= 0 and frame - state.head_frame <= _LAST_HEAD_MAX_AGE
    # The last agreed head is a prior once it has been agreed on for a while: a session that
    # starts with the hand at the face may agree on the hand for a few frames.
    settled = recent and min(len(h) for h in state.head_areas) >= _PRIOR_MIN_AGREED
    if settled:
        prior = state.agreed_head_mm
    elif last:
        prior = state.head_mm
    else:
        prior = None
    hi, hj, head_mm = _choose_head(blobs, head_win, rig, changed, seg, subject, prior)
    head_idx = (hi, hj)
    ref_head = head_mm if np.all(np.isfinite(head_mm)) else state.head_mm
    shoulder = _reach_shoulders(ref_head, state, recent=recent, last=last, subject=subject)
    # A head seen in one view only: the other view's blob over its projection is that view's
    # face, merged with the hand (so no face-shaped pair), and no hand by itself.
    not_hand = head_idx
    if min(head_idx) < 0 <= max(head_idx):
        unseen = head_idx.index(-1)
        uv = rig.camera(CAMERAS[unseen]).project(np.asarray(head_mm, float)[None])[0]
        not_hand = tuple(_blob_over_face(blobs[c], uv, head_mm, rig.camera(CAMERAS[c]),
                                         subject, state.face_shapes[c])
                         if c == unseen else head_idx[c] for c in range(2))
    # A shirt's skin-coloured stripe joined to the hand is no part of it.
    own_blobs = tuple(split_thin_tails(b, np.flatnonzero(
        (b.areas_px >= seg.hand.min_area_px) & in_window(b, *win)
        & (np.arange(len(b)) != ex))) for b, win, ex in zip(blobs, hand_win, not_hand,
                                                             strict=True))
    # The arm test's head: the last frame's, measured at full resolution, while it is recent;
    # this frame's pair from the grid's centres can be 100 mm off in depth (easy 1607, frame 0),
    # too far to say that no legal arm reaches a hand.
    arm_head = state.head_mm if last else ref_head
    ends_arm = None if limits is None or not np.all(np.isfinite(arm_head)) else \
        _arm_end_test(arm_head, fg, rig, seg, subject, limits, unreachable_is_no_hand=last)
    di, dj = _choose_hand(own_blobs, hand_win, not_hand, rig, shoulder, seg, subject, ends_arm)
    if min(di, dj) >= 0 and ends_arm is not None \
            and (hand_win[0][0] is not None or hand_win[1][0] is not None):
        di, dj = _arm_end_elsewhere(own_blobs, (di, dj), not_hand, rig, shoulder, seg, subject,
                                    ends_arm)
    if min(di, dj) < 0:
        # The grid's centre of a hand it cut (edge-on, or speckled before a panel) can be 15
        # px off its pixels', and the pair then out of reach or off the epipolar line; a
        # small hand's area in the grid's cells can be below the least a hand's may be.
        di, dj = _choose_hand(tuple(_pixel_centred(b, win, ex, seg) for b, win, ex in
                                    zip(own_blobs, hand_win, not_hand, strict=True)),
                              hand_win, not_hand, rig, shoulder, seg, subject, ends_arm)
    if min(di, dj) < 0:
        di, dj = _choose_hand(tuple(_neck_cut_centred(b, win, ex, seg) for b, win, ex in
                                    zip(own_blobs, hand_win, not_hand, strict=True)),
                              hand_win, not_hand, rig, shoulder, seg, subject, ends_arm)
    rel = seg.skin.min_relative_intensity
    in_windows = min(di, dj) >= 0
    if in_windows and _holds_the_face(own_blobs, (di, dj), head_idx, state.hand_areas, seg):
        di, dj = -1, -1
    hand_blobs, on_face = own_blobs, False
    # The face lies at the last agreed head once it is settled; before that at the last head
    # found, as for the arm test (measured at full resolution, its views checked): this frame's
    # pair of faces merged with the hand is off (hard 1618's by 237-265 mm). Settled, it is
    # looked for in a frame that found no face too: the hand may hide most of it (hard 1709 at
    # 4, frames 38-48: 13-45 % of the face seen, no face-shaped pair, and the one blob of hand
    # and face twice the hand's usual area). Nowhere while no head has been kept: the first
    # head found may be a pair the views disagree on (`_PRIOR_MAX_REPROJ_PX`).
    face_mm = state.agreed_head_mm if settled else arm_head
    face_known = seg.hand_on_face and (settled or bool(np.all(np.isfinite(head_mm)))) \
        and bool(np.all(np.isfinite(face_mm)))
    half_split: list = [None, None]   # (view, its blobs off the face) of a one-view split
    if min(di, dj) < 0 and face_known and seg.body_template:

        def split_off(expected):
            """(blobs, left index, right index) of a whole hand split off the face, or None;
            where the split leaves a whole hand in one view only, that view's blobs are kept
            in `half_split`."""
            off_face = blobs_off_the_face(blobs, frames_bgr, face_mm, state.body_templates, rig,
                                          seg, subject, state.face_shapes, expected)
            if off_face is None:
                return None
            si, sj = _choose_hand(off_face, hand_win, (-1, -1), rig, shoulder, seg, subject,
                                  ends_arm)
            if min(si, sj) < 0:
                return None
            # Only a whole hand as bright as skin: a piece of it, one with pieces of the face,
            # or hair left over above the face is no hand; a hand partly hidden by the face is
            # whole where its own outline is.
            whole = [(_apart_from_face(b, k, fb, fk) or _whole_hand(b, k, h, f, seg))
                     and _lit_as_face(b, k, fb, fk, seg)
                     for b, k, h, f, fb, fk in zip(off_face, (si, sj), state.hand_areas, fg,
                                                   blobs, head_idx, strict=True)]
            if all(whole):
                return off_face, si, sj
            if any(whole) and half_split[0] is None:
                half_split[:] = [whole.index(True), off_face]
            return None

        # The split along the image's edges first; where it leaves no whole hand, or one well
        # short of its expected outline, again with the hand expected where its track predicts
        # it (`_hand_priors`): a hand over most of a face, whose change the template misses, is
        # flooded by the face (hard 1754, 1757, 1733).
        found = split_off((None, None))
        priors = _hand_priors(state, hand_win, frame, size)
        if any(p is not None for p in priors) and (
                found is None or _short_of_expected(found, priors, seg)):
            found = split_off(priors) or found
        if found is not None:
            hand_blobs, di, dj = found
            on_face = True
    # A hand on one view's face that the other view sees apart: that whole hand, laid along the
    # epipolar line over the face's blob, where no hand was found or where the split took in
    # some of the face (hard 1790 frames 87-95: lost in 3, 45-84 mm off in 5).
    fitted = None   # (view, shift px): the hand there is the other view's whole one, moved
    # A pair found well off both windows may be a check of the sleeve while the hand is on the
    # face in one view and whole in the other: the placed hand competes, on the windows.
    far = min(di, dj) >= 0 and not on_face and _off_windows(own_blobs, (di, dj), hand_win)
    # No face in either view: the hand may hide most of it, and what is left of it be one blob
    # with the hand in one view; that blob is then the face's.
    joined = _face_joined_hand(own_blobs, (di, dj), rig, seg) \
        if face_known and min(di, dj) >= 0 and max(head_idx) < 0 and not on_face else None
    if face_known and (min(di, dj) < 0 or on_face or far or joined is not None):
        face_blobs = tuple(head_idx[c] if head_idx[c] >= 0 else not_hand[c] for c in range(2))
        if joined is not None:
            face_blobs = tuple((di, dj)[c] if c == joined else -1 for c in range(2))
        got = _hand_fitted_over_face(blobs, own_blobs, face_blobs, hand_win, face_mm, state,
                                     rig, seg, subject, shoulder, ends_arm)
        if got is None and min(di, dj) < 0 and half_split[0] is not None:
            # On the face in both views, and split off it whole in one only: that view's whole
            # hand, laid over the other's face (hard 1751 frames 88-94 at 4: the right view's
            # split took a sliver of the hand, 310 px or none of its 1000).
            c, off_face = half_split
            own, faces = list(own_blobs), list(face_blobs)
            own[c], faces[c] = off_face[c], -1
            got = _hand_fitted_over_face(blobs, (own[0], own[1]), (faces[0], faces[1]),
                                         hand_win, face_mm, state, rig, seg, subject, shoulder,
                                         ends_arm, split=True)
        if got is not None and (min(di, dj) < 0 or joined is not None or (
                far and _window_costs(got[0], got[1:3], hand_win)
                < _window_costs(own_blobs, (di, dj), hand_win))
                or (on_face and _split_took_face(hand_blobs, (di, dj), got, seg))):
            hand_blobs, di, dj = got[:3]
            fitted = got[3:]
            on_face = True
    if not in_windows and min(di, dj) < 0 and ends_arm is not None \
            and hand_win[0][0] is not None and hand_win[1][0] is not None:
        # No pair in the windows, none on the face: the hand may have left one view's window.
        pair = _one_window_hand(own_blobs, hand_win, not_hand, rig, shoulder, seg, subject,
                                ends_arm)
        if min(pair) >= 0 and not _holds_the_face(own_blobs, pair, head_idx, state.hand_areas,
                                                  seg):
            di, dj = pair
    hand_idx = (di, dj)

    views, head_px, hand_px = [], [], []
    # Each chosen blob's pixels, gathered once: (head, hand) per view, None where not chosen.
    parts = [tuple(measure_part(b[c], idx[c], min_relative_intensity=rel, follow=is_head,
                                follow_thick=not is_head)
                   if idx[c] >= 0 else None
                   for b, idx, is_head in ((blobs, head_idx, True), (hand_blobs, hand_idx, False)))
             for c in range(2)]
    if min(hand_idx) >= 0 and not on_face:
        # A hand blob that holds something else too (the other hand) in one view: the piece
        # of it that agrees with the other view (not for a hand split off the face: its pieces
        # are the split's, see `_PIECES_REPROJ_PX`).
        hands = _agreeing_pieces((parts[0][1], parts[1][1]), rig)
        parts = [(parts[c][0], hands[c]) for c in range(2)]
    for c in range(2):
        head_part, hand_part = parts[c]
        h_uv, h_area = (head_part.uv_px, head_part.area_px) if head_part else \
            (np.full(2, np.nan), np.nan)
        if head_part:
            face = no_brighter_than(head_part, blobs[c].intensity, _FACE_MAX_RELATIVE_INTENSITY)
            h_uv = face.uv_px
            if seg.skin.hair_relative_intensity > 0:
                h_uv = centre_below_hair(face, blobs[c].intensity,
                                         darker_than=seg.skin.hair_relative_intensity)
        d_uv, d_area = (hand_part.uv_px, hand_part.area_px) if hand_part else \
            (np.full(2, np.nan), np.nan)
        if hand_part and seg.hand_centre == "outline":
            fit = hand_outline_centre(hand_part.xs, hand_part.ys, fg[c])
            d_uv = d_uv if fit is None else fit
        elif hand_part and hand_part.xs.size and seg.hand_centre == "coverage":
            d_uv = coverage_centroid(hand_part.xs, hand_part.ys, frames_bgr[c],
                                     backgrounds[c].bgr, gains[c], fg[c])
        views.append(ViewResult(h_uv, h_area, d_uv, d_area, head_idx[c], hand_idx[c]))
    hand_outside = False   # the hand's centre beyond the image border in a view
    for k, idx in ((0, head_idx), (1, hand_idx)):
        if min(idx) < 0:
            continue
        part = [parts[c][k] for c in range(2)]
        uv = [views[c].head_px if k == 0 else views[c].hand_px for c in range(2)]
        if k == 1 and cut_alike(part[0], part[1], size):
            # Cut on the same side in both views (a hand below the bottom of both images):
            # neither view shows its centre, but each did when it last saw the hand whole. A
            # centre beyond the border is followed, and not measured (easy 1713 frames 91-101:
            # a third of the hand in the images, its centroids' point 43 mm off).
            done = [remembered_cut_centre(uv[c], part[c], state.hand_whole[c], frame, size)
                    for c in range(2)]
            if all(d is not None for d in done):
                views = [replace(views[c], hand_px=done[c]) for c in range(2)]
                hand_outside = not all(in_image(d, size) for d in done)
                continue
        for c in range(2):
            fixed = complete_cut_centre(uv[c], part[c], uv[1 - c], part[1 - c], size)
            views[c] = replace(views[c], **{("head_px", "hand_px")[k]: fixed})
    if fitted is not None:
        o, shift = fitted
        views[o] = replace(views[o], hand_px=np.asarray(views[1 - o].hand_px, float) + shift)
    measured = list(views)   # what the blob predictors follow: the images, not a fix
    face_held = on_face and settled
    if face_held:
        # The hand was one blob with the face: the blob's centre is not the face's. A head moves
        # little; it is held where the two views last agreed on it.
        head_mm = np.asarray(state.agreed_head_mm, float)
        views = _head_projected(views, head_mm, rig, (0, 1))
    elif min(head_idx) < 0 <= max(head_idx):
        # A head seen in one view (`_one_view_head`): on that view's ray through the refined
        # centre, nearest the prior; the other view's centre is its projection.
        seen = 1 - head_idx.index(-1)
        head_mm = point_on_ray_near(rig.camera(CAMERAS[seen]), views[seen].head_px, prior)
        views = _head_projected(views, head_mm, rig, (1 - seen,))
    agreed, off = None, None
    apart = not on_face and min(hand_idx) >= 0   # the hand a blob of its own in both
    watch_apart = False
    if seg.head_view_check and min(head_idx) >= 0 and not face_held:
        areas = (views[0].head_area_px, views[1].head_area_px)
        ref = state.agreed_head_mm if recent else head_mm
        # Agreeing (and so becoming the reference) takes both faces within half the tolerance
        # of their usual areas: an arm sliding over a face takes its area down step by step.
        tol = seg.head_area_tolerance
        usual = all(dev is None or dev <= np.log1p(tol / 2)
                    for dev in map(off_usual, areas, state.head_areas))
        matched = bool(np.all(np.isfinite(ref)) and faces_agree(*areas, ref, rig,
                                                                  tolerance=tol / 2))
        watch_apart = not recent and apart
        grown = (False, False) if recent or apart else \
            _grown_since_apart(areas, state, frame, tol)
        merged = all(grown)
        merged_one = _merged_in_one_view(areas, state, grown, tol)
        agreed = usual and matched and not merged
        # Before the prior is settled the usual areas may be a merged face and hand's (hard
        # 1676 starts with the hand on the right view's face): two faces that match each other
        # are whole, though one is off its usual area.
        lends = state.agreed_frame >= 0 and frame - state.agreed_frame <= _ONE_VIEW_MAX_AGE
        off = None if agreed or not lends or (matched and not settled) else \
            one_view_face(areas, state.head_areas, tolerance=tol)
        if off is None and lends and not recent and not agreed and not matched:
            # Both faces off, too long after the last agreement to hold the head point: the
            # face hidden far the least (by under half as much) lends its ray, at the last
            # agreed head's depth. Hard 1685 frames 83-85: the arm over a tenth of the left
            # face and a quarter of the right; the pair of centroids was 44-51 mm too near.
            off = face_hidden_more(areas, state.head_areas, tolerance=tol)
        if off is not None:
            # A face half hidden by the arm (or merged with the hand) in one view: its centre
            # there is not the face's. The other view's ray, at its point nearest the last
            # agreed head (at most `_ONE_VIEW_MAX_AGE` frames old: in effect its depth), is.
            good = 1 - off
            X = point_on_ray_near(rig.camera(CAMERAS[good]), views[good].head_px,
                                  state.agreed_head_mm)
            views = _head_projected(views, X, rig, (off,))
        elif not agreed and (settled or (recent and not matched)) \
                and faces_off_usual(areas, state.head_areas, tolerance=tol):
            # Both faces, or one with nothing to borrow from, off their usual areas: merged
            # with the hand or hidden by the arm. Neither centre is the face's: hold the head.
            # Before the prior is settled the usual areas may be a merged face and hand's (the
            # views agree on that too); two faces off them that match each other are whole.
            views = _head_projected(views, np.asarray(state.agreed_head_mm, float), rig, (0, 1))
        elif not recent and not agreed and apart:
            # No agreed head to borrow a ray at: a face the arm hides a side of, and a hand
            # apart from both faces, is centred from its free edge.
            views = _side_hidden_face(views, (parts[0][0], parts[1][0]), head_mm, rig, tol)
        elif merged:
            # The hand has joined both faces: the head is held where it was while apart.
            views = _head_projected(views, np.asarray(state.apart[2], float), rig, (0, 1))
        elif merged_one is not None and not agreed:
            # The hand has joined one view's face: the other view's ray, at the head of the
            # last frame the hand was apart, is the head's.
            good = 1 - merged_one
            X = point_on_ray_near(rig.camera(CAMERAS[good]), views[good].head_px,
                                  np.asarray(state.apart[2], float))
            views = _head_projected(views, X, rig, (merged_one,))
    for v in views:
        head_px.append(v.head_px)
        hand_px.append(v.hand_px)
    tri = triangulation.triangulate(np.array([head_px[0], hand_px[0]]),
                                    np.array([head_px[1], hand_px[1]]), rig, refine=False)
    head_mm, hand_mm = tri.points_mm[0], tri.points_mm[1]
    last_apart = state.apart
    if watch_apart and np.all(np.isfinite(head_mm)):
        last_apart = (frame, (float(views[0].head_area_px), float(views[1].head_area_px)),
                      head_mm)

    forget = seg.forget_after_misses
    new_head = tuple(t.observed(frame, v.head_px) if v.head_blob >= 0 else t.missed(
        forget_after=forget) for t, v in zip(state.head, measured, strict=True))
    new_hand = tuple(t.observed(frame, v.hand_px) if v.hand_blob >= 0 else t.missed(
        forget_after=forget) for t, v in zip(state.hand, views, strict=True))
    boxes, colours = list(state.skin_boxes), list(state.colours)
    headless = 0 if min(head_idx) >= 0 else state.headless + 1
    if headless >= _BOX_RESET_MISSES:
        boxes, colours = [None, None], [None, None]
    torsos: list[np.ndarray] = []   # the body model's torso per view, for the clothes
    if seg.skin.adapt_to_face and min(head_idx) >= 0 and np.all(np.isfinite(head_mm)):
        # A head both views agree on, on a torso: its colours are the subject's skin.
        for c in range(2):
            torsos.append(body_part_mask(head_mm, subject, rig.camera(CAMERAS[c]), size,
                                         "torso"))
            # Clothes: the torso, less the hand in front of it (and its border).
            clothes = torsos[c] & changed[c]
            if hand_idx[c] >= 0:
                clothes &= ~blob_cells_of(hand_blobs[c], hand_idx[c], grow=1)
            gain, face_box = backgrounds[c].gain_bgr, blobs[c].bboxes_px[head_idx[c]]
            fit = face_skin_box(frames_bgr[c], gain, face_box, changed[c], seg.skin, clothes,
                                backgrounds[c].room_rg, not_skin[c])
            if fit is not None:
                boxes[c] = fit if boxes[c] is None else \
                    (1.0 - _FACE_BOX_WEIGHT) * boxes[c] + _FACE_BOX_WEIGHT * fit
    sils, rois, templates = [], [], list(state.body_templates)
    on_body: list[np.ndarray | None] = [None, None]   # the arm in front of the body, per view
    for c, cam in enumerate(CAMERAS):
        if np.all(np.isfinite(head_mm)):
            camera = rig.camera(cam)
            roi = arm_roi(body.shoulder_from_head(head_mm, subject), hand_mm, subject, camera,
                          size, margin_mm=seg.roi_margin_mm)
            area = body_area_mask(head_mm, subject, camera, size,
                                  margin_px=seg.body_mask_margin_px)
            sil = arm_silhouette(fg[c], area, roi)
            if seg.body_template:
                anchor = camera.project(head_mm[None])[0]
                change, templates[c] = body_changes(
                    frames_bgr[c], anchor, area, templates[c],
                    threshold=seg.body_change_threshold, history=_TEMPLATE_HISTORY,
                    stride=_TEMPLATE_STRIDE, min_crops=_TEMPLATE_MIN_CROPS)
                if change is not None:
                    sil[change & (sil == SIL_BODY)] = SIL_ARM_ON_BODY
                on_body[c] = change
            sils.append(sil)
        else:
            # Without a head there is no shoulder and no body model: nothing is called arm.
            roi = (0, 0, 0, 0)
            sils.append(np.zeros(fg[c].shape, np.uint8))
        rois.append(roi)
    if seg.skin.adapt_to_face and seg.skin.adapt_to_clothes and min(head_idx) >= 0 \
            and np.all(np.isfinite(head_mm)) and agreed is not False:
        # Not from a face the views disagree on: the hand over it, or skin-coloured checks of
        # the collar joined to it, would be taught as the face's colours.
        colours = _colours_learnt(colours, frames_bgr, backgrounds, blobs, head_idx, head_mm,
                                  hand_mm, changed, on_body, torsos, rig, seg)
    hand_areas, hand_whole = state.hand_areas, list(state.hand_whole)
    for c in range(2):
        part = parts[c][1]
        if not on_face and part is not None and not cut_sides(part, size).any():
            hand_whole[c] = (frame, np.array(views[c].hand_px, np.float64), part)
    if not on_face and min(hand_idx) >= 0:
        hand_areas = tuple((*h, float(v.hand_area_px))[-_HAND_AREA_HISTORY:]
                           for h, v in zip(state.hand_areas, views, strict=True))
    memory = remember_face(state, agreed, (views[0].head_area_px, views[1].head_area_px),
                           head_mm, frame, tolerance=seg.head_area_tolerance,
                           explained=off is not None)
    if agreed or (watch_apart and np.all(np.isfinite(head_mm))):
        # A face both views agree on is whole: remember where its skin lies. So is, while no
        # agreement is recent, a face the hand is apart from in both views (`watch_apart`): hard
        # 1618 never agrees (the arm hides a side of the right view's face), and without a
        # shape the hand on that face was never split off, the template having learnt the two.
        shapes = list(state.face_shapes)
        for c, cam in enumerate(CAMERAS):
            face = parts[c][0]
            if face is not None and face.xs.size:
                shapes[c] = face_shape(face.xs, face.ys, rig.camera(cam).project(head_mm[None])[0])
        memory = replace(memory, face_shapes=(shapes[0], shapes[1]))
    seen = bool(np.all(np.isfinite(head_mm)))
    kept = seen and not tri.reproj_px[0] > _PRIOR_MAX_REPROJ_PX
    new_state = replace(memory, head=new_head, hand=new_hand,
                        head_mm=head_mm if kept else state.head_mm,
                        head_frame=frame if seen else state.head_frame,
                        skin_boxes=(boxes[0], boxes[1]), colours=(colours[0], colours[1]),
                        body_templates=(templates[0], templates[1]), headless=headless,
                        hand_areas=hand_areas, hand_whole=(hand_whole[0], hand_whole[1]),
                        apart=last_apart)
    windows = tuple((head_win[c], hand_win[c]) for c in range(2))
    if hand_outside:
        # Followed as found, but not measured: what the views see is not the hand's centre.
        views = [replace(v, hand_px=np.full(2, np.nan)) for v in views]
        hand_mm = np.full(3, np.nan)
    result = FrameSegmentation((views[0], views[1]), head_mm, hand_mm, (sils[0], sils[1]),
                               tuple(rois), (own_blobs[0], own_blobs[1]), windows)
    return result, new_state


_SIL_COLOURS = np.array([[0, 0, 0], [255, 255, 255], [200, 120, 60], [80, 220, 255]],
                        np.uint8)  # BGR


def _label_colours(n: int) -> np.ndarray:
    rng = np.random.default_rng(12345)
    colours = rng.integers(60, 256, (n + 1, 3)).astype(np.uint8)
    colours[0] = 0
    return colours


def debug_picture(frames_bgr: tuple[np.ndarray, np.ndarray], result: FrameSegmentation, *,
                  settings: SegmentSettings) -> np.ndarray:
    """One BGR picture: rows = skin mask, labelled blobs with head (+) and hand (x) and the search
    windows, arm silhouette (white arm, blue head/torso area, green ROI); columns = left, right."""
    tiles = []
    for c, cam in enumerate(CAMERAS):
        blobs, view = result.blobs[c], result.views[c]
        h, w = blobs.mask.shape
        skin = np.where(blobs.mask[..., None], frames_bgr[c], np.uint8(0)).astype(np.uint8)
        f = blobs.downsample
        lab = np.repeat(np.repeat(blobs.labels, f, axis=0), f, axis=1)[:h, :w]
        labelled = _label_colours(len(blobs))[lab]
        labelled = (0.6 * labelled + 0.4 * frames_bgr[c]).astype(np.uint8)
        for b in range(len(blobs)):
            x0, y0, x1, y1 = (int(v) for v in blobs.bboxes_px[b])
            kind = ("head" if shape_fits(blobs, settings.head)[b] else "") + \
                ("hand" if shape_fits(blobs, settings.hand)[b] else "")
            colour = (0, 255, 255) if kind else (90, 90, 90)
            cv2.rectangle(labelled, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
        for (centre, half), colour in zip(result.windows[c], ((0, 0, 255), (0, 255, 0)),
                                          strict=True):
            if centre is not None and np.isfinite(half):
                p0 = tuple(int(v) for v in np.round(centre - half))
                p1 = tuple(int(v) for v in np.round(centre + half))
                cv2.rectangle(labelled, p0, p1, colour, 1, lineType=cv2.LINE_4)
        for uv, marker, colour in ((view.head_px, cv2.MARKER_CROSS, (0, 0, 255)),
                                   (view.hand_px, cv2.MARKER_TILTED_CROSS, (0, 255, 0))):
            if np.all(np.isfinite(uv)):
                cv2.drawMarker(labelled, (int(round(uv[0])), int(round(uv[1]))), colour,
                               marker, 18, 2)
        sil = _SIL_COLOURS[result.silhouettes[c]]
        x0, y0, x1, y1 = result.rois[c]
        if x1 > x0 and y1 > y0:
            cv2.rectangle(sil, (x0, y0), (x1 - 1, y1 - 1), (0, 200, 0), 1)
        for tile, title in ((skin, "skin"), (labelled, f"blobs: {view.status}"),
                            (sil, "silhouette")):
            cv2.putText(tile, f"{cam} {title}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 255, 255), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([skin, labelled, sil], axis=0))
    return np.concatenate(tiles, axis=1)


BLOBS_COLUMNS = ("frame", "camera", "head_u_px", "head_v_px", "head_area_px", "hand_u_px",
                 "hand_v_px", "hand_area_px", "status")


def _csv_field(v: float, fmt: str = "{:.3f}") -> str:
    return "" if not np.isfinite(v) else fmt.format(v)


def blobs_csv_line(frame: int, camera: str, view: ViewResult) -> str:
    """One row of blobs.csv (NaN -> empty field), newline included."""
    fields = [str(int(frame)), camera, _csv_field(view.head_px[0]), _csv_field(view.head_px[1]),
              _csv_field(view.head_area_px, "{:.0f}"), _csv_field(view.hand_px[0]),
              _csv_field(view.hand_px[1]), _csv_field(view.hand_area_px, "{:.0f}"),
              view.status]
    return ",".join(fields) + "\n"


def parse_blobs_rows(lines, where: str):
    """Yield (frame, left ViewResult, right ViewResult) from the lines of blobs.csv (header
    first); rows come in left/right pairs. Raises `StageError` naming `where` and the line."""
    from armcap_cli.errors import StageError

    lines = iter(lines)
    header = next(lines, "").strip()
    if tuple(header.split(",")) != BLOBS_COLUMNS:
        raise StageError(f"{where}: header must be {','.join(BLOBS_COLUMNS)}; re-run "
                         "`armcap segment`")

    def number(text: str, line: int) -> float:
        try:
            return float(text) if text else np.nan
        except ValueError:
            raise StageError(f"{where}:{line}: {text!r} is not a number") from None

    pending: dict[str, ViewResult] = {}
    frame_of: int | None = None
    for line_no, line in enumerate(lines, start=2):
        parts = line.rstrip("\n").split(",")
        if parts == [""]:
            continue
        if len(parts) != len(BLOBS_COLUMNS) or parts[1] not in CAMERAS:
            raise StageError(f"{where}:{line_no}: expected {len(BLOBS_COLUMNS)} fields with "
                             "camera left or right")
        frame = int(number(parts[0], line_no))
        if frame_of is not None and frame != frame_of:
            raise StageError(f"{where}:{line_no}: frame {frame_of} has no row for both cameras")
        v = [number(p, line_no) for p in parts[2:8]]
        pending[parts[1]] = ViewResult(np.array(v[0:2]), v[2], np.array(v[3:5]), v[5])
        frame_of = frame
        if len(pending) == 2:
            yield frame, pending["left"], pending["right"]
            pending, frame_of = {}, None
    if pending:
        raise StageError(f"{where}: the last frame has a row for one camera only")
