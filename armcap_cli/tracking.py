"""Track stage core: elbow candidates on a circle, constraints, analysis-by-synthesis matching.

Per frame it takes the head and hand points (mm, world), the arm silhouettes of both cameras and
the previous estimates, and returns a `FrameResult` plus the similarity curve over alpha with the
reason each alpha was rejected (the paper's sections 3.3 and 4). Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from armcap_cli import body, geometry, photo_consistency
from armcap_cli.config import Subject, TrackSettings
from armcap_cli.rig import CAMERAS, StereoRig

# Per-frame statuses (the CSV's status words).
OK = "ok"
REACQUIRED = "reacquired"      # a pose, found only after relaxing the velocity/acceleration limits
NO_HEAD = "no_head"
NO_HAND = "no_hand"
NO_LEGAL_POSE = "no_legal_pose"
STATUSES = (OK, REACQUIRED, NO_HEAD, NO_HAND, NO_LEGAL_POSE)
POSE_STATUSES = (OK, REACQUIRED)

# Why an alpha was rejected (stored per alpha in the similarity artefact).
LEGAL, KINEMATIC, COLLISION, SPEED, ACCEL, NOT_TESTED = range(6)
REASONS = ("legal", "kinematic", "collision", "speed", "acceleration", "not_tested")

# How long without an estimate before the temporal limits no longer mean anything.
HISTORY_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class Circle:
    """Elbow candidates: E(alpha) = centre + radius (cos alpha e1 + sin alpha e2).

    alpha = 0 is the paper's choice: the highest point (body Z = camera -y) in the plane of S, H
    and the up axis. alpha turns right-handedly about S->H in camera (world) axes.
    """

    centre_mm: np.ndarray   # (3,)
    radius_mm: float
    e1: np.ndarray          # (3,) unit, towards alpha = 0
    e2: np.ndarray          # (3,) unit, n x e1
    stretched: bool         # |SH| was longer than the arm: straightened


def elbow_circle(shoulder_mm: np.ndarray, hand_mm: np.ndarray, *, upper_arm_mm: float,
                 forearm_mm: float) -> Circle | None:
    """The circle of elbow positions about the shoulder-hand line, or None if no triangle exists.

    Built from vectors, not the paper's equations 1-5, whose arcsin/arctan lose the quadrant when
    the hand is above or behind the shoulder.
    """
    S = np.asarray(shoulder_mm, float)
    H = np.asarray(hand_mm, float)
    sh = H - S
    d = float(np.linalg.norm(sh))
    if d < 1e-6 or d <= abs(upper_arm_mm - forearm_mm):
        return None
    n = sh / d
    stretched = d >= upper_arm_mm + forearm_mm
    if stretched:
        a, r = upper_arm_mm / (upper_arm_mm + forearm_mm) * d, 0.0
    else:
        a = (upper_arm_mm**2 - forearm_mm**2 + d * d) / (2.0 * d)
        r = math.sqrt(max(upper_arm_mm**2 - a * a, 0.0))
    up = geometry.UP_CAM
    e1 = up - (up @ n) * n
    if np.linalg.norm(e1) < 1e-6:
        # S-H vertical: "highest" is undefined; use the body's forward axis (camera -z).
        ref = np.array([0.0, 0.0, -1.0])
        e1 = ref - (ref @ n) * n
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return Circle(S + a * n, r, e1, e2, stretched)


def circle_points(circle: Circle, alpha_rad: np.ndarray) -> np.ndarray:
    """Elbow positions (A, 3) for angles alpha (A,)."""
    a = np.asarray(alpha_rad, float)[:, None]
    return circle.centre_mm + circle.radius_mm * (np.cos(a) * circle.e1 + np.sin(a) * circle.e2)


# ---------------------------------------------------------------------------- temporal state


@dataclass(frozen=True)
class History:
    """The last estimated segment directions, for the velocity and acceleration limits."""

    time_s: tuple[float, ...] = ()                 # up to two most recent estimate times
    directions: tuple[np.ndarray, ...] = ()        # each (2, 3): upper arm, forearm unit vectors
    alpha_rad: float = math.nan

    def push(self, time_s: float, directions: np.ndarray, alpha_rad: float) -> History:
        times = (self.time_s + (time_s,))[-2:]
        dirs = (self.directions + (directions,))[-2:]
        return History(times, dirs, alpha_rad)

    def usable(self, time_s: float) -> History:
        """Forget estimates too old to constrain this frame."""
        keep = [i for i, t in enumerate(self.time_s) if time_s - t <= HISTORY_TIMEOUT_S]
        if len(keep) == len(self.time_s):
            return self
        return History(tuple(self.time_s[i] for i in keep),
                       tuple(self.directions[i] for i in keep),
                       self.alpha_rad if keep else math.nan)


def _rotate(v: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    return v @ geometry.rodrigues_to_matrix(axis_angle).T


def temporal_reasons(directions: np.ndarray, time_s: float, history: History, *,
                     max_speed_rad_s: float, max_accel_rad_s2: float, tolerance_rad: float
                     ) -> np.ndarray:
    """SPEED / ACCEL / LEGAL per candidate from its segment directions (A, 2, 3).

    Limits are on the angle between segment directions (pole-free), with `tolerance_rad` of
    slack per frame for the noise of the measured head and hand.
    """
    reason = np.full(directions.shape[0], LEGAL, np.uint8)
    if not history.time_s:
        return reason
    t1, d1 = history.time_s[-1], history.directions[-1]
    dt = max(time_s - t1, 1e-6)
    moved = body.angle_between(directions, d1[None])          # (A, 2)
    too_fast = (moved > max_speed_rad_s * dt + tolerance_rad).any(axis=1)
    reason[too_fast] = SPEED
    if len(history.time_s) == 2:
        t0, d0 = history.time_s[0], history.directions[0]
        dt0 = max(t1 - t0, 1e-6)
        # Constant angular velocity from the last two estimates predicts this frame's direction;
        # the deviation from it is the change of velocity over dt.
        axis = np.cross(d0, d1)
        norm = np.linalg.norm(axis, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            omega = np.where(norm > 1e-12, axis / norm, 0.0) * body.angle_between(d0, d1)[:, None]
        predicted = np.stack([_rotate(d1[s], omega[s] * dt / dt0) for s in range(2)])
        deviation = body.angle_between(directions, predicted[None])
        too_sudden = (deviation > max_accel_rad_s2 * dt * dt + tolerance_rad).any(axis=1)
        reason[too_sudden & (reason == LEGAL)] = ACCEL
    return reason


# ---------------------------------------------------------------------------- matching


def silhouette_values(silhouette: np.ndarray, *, body_value: float, soft_radius_px: float
                      ) -> np.ndarray:
    """Per-pixel match value (H, W) float32 for a silhouette label image.

    0 background, 1 arm, 2 head/torso area (scores `body_value`: the arm may be in front of
    the body or not), 3 arm seen in front of the head/torso (segmentation's body template).
    With `soft_radius_px` > 0 an arm pixel scores min(1, d / radius), d its distance to the
    background (for value 3: to what is not arm, and never below `body_value`), so that a line
    along the middle of a thick sleeve beats one that grazes its edge (equation 13's binary AND
    has a flat top as wide as the sleeve).
    """
    fg = silhouette > 0
    values = np.where(silhouette == 2, np.float32(body_value), fg.astype(np.float32))
    if soft_radius_px > 0 and fg.any():
        dist = _distance_to_background(fg)
        arm = silhouette == 1
        values[arm] = np.minimum(dist[arm] / np.float32(soft_radius_px), 1.0)
        on_body = silhouette == 3
        if on_body.any():
            # The arm seen in front of the body: its depth is to the body around it, and it
            # never scores below the body itself (seeing the arm there is more than not knowing).
            seen = _distance_to_background((silhouette == 1) | on_body)
            values[on_body] = np.clip(seen[on_body] / np.float32(soft_radius_px),
                                      body_value, 1.0)
    return values


def _distance_to_background(fg: np.ndarray) -> np.ndarray:
    import cv2  # only the distance transform; the rest of the core is numpy
    return cv2.distanceTransform(fg.astype(np.uint8), cv2.DIST_L2, 3)


def silhouette_similarity(points_px: np.ndarray, values: np.ndarray, *, width_px: int
                          ) -> np.ndarray:
    """Equation 13: the mean silhouette value under the synthesised arm, per candidate (A,).

    `points_px` (A, N, 2) are projected samples in order along the arm; a width above 1 adds
    samples across the arm's image direction. `values` (H, W) from `silhouette_values`.
    """
    h, w = values.shape
    pts = points_px
    if width_px > 1:
        tangent = np.gradient(pts, axis=1)
        normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
        offsets = np.arange(width_px) - (width_px - 1) / 2.0
        pts = (pts[:, :, None, :] + offsets[None, None, :, None] * normal[:, :, None, :]
               ).reshape(pts.shape[0], -1, 2)
    u = np.rint(pts[..., 0])
    v = np.rint(pts[..., 1])
    inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ui = np.where(inside, u, 0).astype(np.int64)
    vi = np.where(inside, v, 0).astype(np.int64)
    return np.where(inside, values[vi, ui], 0.0).mean(axis=1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous True runs of a circular mask as (start, length), wrapping at the end."""
    n = len(mask)
    if mask.all():
        return [(0, n)]
    if not mask.any():
        return []
    start = int(np.argmin(mask))  # begin at a False so no run is split by the wrap
    rolled = np.roll(mask, -start)
    runs, k = [], 0
    while k < n:
        if rolled[k]:
            j = k
            while j < n and rolled[j]:
                j += 1
            runs.append(((k + start) % n, j - k))
            k = j
        else:
            k += 1
    return runs


def refine_peak(score: np.ndarray, legal: np.ndarray, i: int) -> float:
    """Sub-step offset of a peak at i, in grid steps within +-0.5: the vertex of the
    least-squares parabola through i-2..i+2 where all five are legal, else of the parabola
    through i-1..i+1; 0 where i-1 or i+1 is not legal or the fit is not a peak.

    Five points, not three: the similarity's top is often flat over several steps (s1's frame
    53: 0.80325, 0.80454, 0.80042), and there a 0.001 change in one neighbour (another CPU's
    OpenCV kernels move silhouettes by a few pixels) moves the three-point vertex 0.09 step.
    The five-point fit is 2-3x steadier on such broad tops, and biased towards the grid point
    by at most 0.14 step on a peak one step wide.
    """
    n = len(score)
    idx = [(i + k) % n for k in range(-2, 3)]
    if not (legal[idx[1]] and legal[idx[3]]):
        return 0.0
    if legal[idx[0]] and legal[idx[4]]:
        y = score[idx]
        x = np.arange(-2.0, 3.0)
        slope = float(x @ y) / 10.0                   # sum x^2 = 10
        curve = float((x * x - 2.0) @ y) / 14.0       # sum (x^2 - 2)^2 = 14
    else:
        a, b, c = score[idx[1]], score[i], score[idx[3]]
        slope, curve = 0.5 * (c - a), 0.5 * (a - 2.0 * b + c)
    if curve >= -1e-12:
        return 0.0
    return float(np.clip(-slope / (2.0 * curve), -0.5, 0.5))


def find_peak(score: np.ndarray, legal: np.ndarray, *, method: str, plateau: float
              ) -> tuple[int, float]:
    """Index of the chosen alpha on the grid and a sub-step offset in grid steps.

    exhaustive: the global maximum over the legal grid; where the top is flat (within
    `plateau`), the middle of the flat run that holds the maximum.
    slope: the paper's climb, from the middle of the largest legal arc uphill to a local peak.
    """
    n = len(score)
    if method == "slope":
        runs = _runs(legal)
        start, length = max(runs, key=lambda r: r[1])
        i = (start + length // 2) % n
        while True:
            nbrs = [j % n for j in (i - 1, i + 1) if legal[j % n]]
            best = max(nbrs, key=lambda j: score[j], default=i)
            if score[best] <= score[i]:
                break
            i = best
        return i, refine_peak(score, legal, i)
    masked = np.where(legal, score, -np.inf)
    i = int(np.argmax(masked))
    top = legal & (score >= score[i] - plateau)
    for start, length in _runs(top):
        if (i - start) % n < length:
            i = (start + length // 2) % n
            break
    return i, refine_peak(score, legal, i) if plateau <= 0 else 0.0


# ---------------------------------------------------------------------------- one frame


@dataclass(frozen=True)
class FrameResult:
    frame: int
    time_s: float
    status: str
    head_mm: np.ndarray       # (3,) NaN where not observed
    shoulder_mm: np.ndarray   # (3,)
    elbow_mm: np.ndarray      # (3,)
    hand_mm: np.ndarray       # (3,)
    angles_rad: np.ndarray    # (4,) theta_s, phi_s, theta_e, phi_e
    alpha_rad: float
    similarity: float         # equation 13 at the chosen alpha, in [0, 1]
    note: str = ""            # e.g. "stretched", "relaxed speed"


@dataclass(frozen=True)
class Curve:
    """Similarity over the alpha grid and why each alpha was rejected (LEGAL = kept)."""

    similarity: np.ndarray    # (A,) float32, NaN where not scored
    reason: np.ndarray        # (A,) uint8
    circle: Circle | None = field(default=None, compare=False)


def alpha_grid(step_rad: float) -> np.ndarray:
    n = max(int(round(2 * np.pi / step_rad)), 4)
    return -np.pi + np.arange(n) * (2 * np.pi / n)


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


def _empty(frame: int, time_s: float, status: str, head: np.ndarray, shoulder: np.ndarray,
           hand: np.ndarray, n_alpha: int, note: str = "",
           reason: int = NOT_TESTED) -> tuple[FrameResult, Curve]:
    return (FrameResult(frame, time_s, status, head, shoulder, _nan3(), hand, np.full(4, np.nan),
                        math.nan, math.nan, note),
            Curve(np.full(n_alpha, np.nan, np.float32), np.full(n_alpha, reason, np.uint8)))


@dataclass(frozen=True)
class Candidates:
    """One frame's elbow candidates after the static constraints, scored against the images."""

    frame: int
    time_s: float
    status: str               # OK when there are candidates to choose from, else the reason
    note: str
    head_mm: np.ndarray       # (3,)
    shoulder_mm: np.ndarray   # (3,)
    hand_mm: np.ndarray       # (3,)
    circle: Circle | None
    alphas: np.ndarray        # (A,)
    reason: np.ndarray        # (A,) uint8: LEGAL, KINEMATIC, COLLISION or NOT_TESTED
    score: np.ndarray         # (A,) float32 similarity, NaN where not scored
    # How far the hand was slid towards the shoulder beyond what brings |SH| within the arm's
    # reach (reach layers): a residual of the measured hand, which `slide_cost` charges.
    slide_residual_mm: float = 0.0

    def directions(self) -> np.ndarray:
        """Unit directions (A, 2, 3) of upper arm and forearm for every alpha."""
        elbows = circle_points(self.circle, self.alphas)
        return body.segment_directions(np.broadcast_to(self.shoulder_mm, elbows.shape), elbows,
                                       np.broadcast_to(self.hand_mm, elbows.shape))


def frame_candidates(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                     silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                     settings: TrackSettings, *, grey: dict[str, np.ndarray] | None = None
                     ) -> Candidates:
    """Elbow circle, Table 1 and collision constraints, and equation 13 for every legal alpha;
    near full reach, of the circle whose best match is best (see `frame_candidate_layers`)."""
    return _best_layer(frame_candidate_layers(frame, time_s, head_mm, hand_mm, silhouettes,
                                              rig, subject, settings, grey=grey), settings)


def _best_layer(layers: list[Candidates], settings: TrackSettings) -> Candidates:
    """Of a frame's circles (`frame_candidate_layers`), the one whose best match is best."""
    best = layers[0]
    for cand in layers[1:]:
        if _better(cand, best, settings):
            best = cand
    return best


def slide_cost(residual_mm: float, settings: TrackSettings) -> float:
    """What sliding the hand costs, in similarity: `track.slide_cost` per (residual / 20 mm)^2.

    The measured hand is a measurement (its depth good to ~20 mm): a slide is a residual of it,
    except the part that only brings an impossible |SH| (longer than the arm) within reach.
    Without a cost the silhouette's slight preference for a more bent arm takes the largest
    slide the slack allows (sample s1, frames 66-79: theta_e 40 deg where it is 27)."""
    return settings.slide_cost * (residual_mm / SLIDE_SCALE_MM) ** 2


SLIDE_SCALE_MM = 20.0


def frame_candidate_layers(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                           silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                           settings: TrackSettings, *, grey: dict[str, np.ndarray] | None = None
                           ) -> list[Candidates]:
    """The candidates of one frame: one circle, or near full reach one per hand slide.

    Near full reach the circle's radius changes fast with |SH|: a centimetre of hand depth error
    straightens a bent arm. The hand slid towards the shoulder by `reach_slides` gives the
    circles of the torus of the paper's section 5; each is a layer of candidates (the sequence
    tracker chooses among all of them, the causal one takes the best match). Layers other than
    the first are those with status OK only.

    Parameters
    ----------
    head_mm, hand_mm : (3,) float64
        Triangulated head point and hand (its visible skin's centre: the hand centre is placed
        back from it by `body.hand_from_skin`), world (left camera) frame; NaN if not found.
    silhouettes : {"left"|"right": (H, W) uint8}
        Arm silhouettes (0 background, 1 arm, 2 head/torso area, 3 arm in front of it) of the
        cameras to match in.
    grey : {"left", "right": (H, W) float32} or None
        The frame's grey images, for the stereo cue (`track.photo_weight`); None leaves it out.
    """
    return [layer[0] for layer in _candidate_layers(
        frame, time_s, head_mm, hand_mm, silhouettes, rig, subject, settings,
        (subject.sleeve_sag_mm,), grey)]


def frame_candidates_by_sag(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                            silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                            settings: TrackSettings, sags_mm: tuple[float, ...], *,
                            grey: dict[str, np.ndarray] | None = None) -> list[Candidates]:
    """`frame_candidates` for each sleeve sag of `sags_mm` (`subject.sleeve_sag_mm` is not
    used): the circles, the constraints and the stereo cue, which the sag leaves alone, are
    computed once (`clothes_fit`'s estimate tries six)."""
    layers = _candidate_layers(frame, time_s, head_mm, hand_mm, silhouettes, rig, subject,
                               settings, tuple(sags_mm), grey)
    return [_best_layer([layer[k] for layer in layers], settings) for k in range(len(sags_mm))]


def _candidate_layers(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                      silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                      settings: TrackSettings, sags_mm: tuple[float, ...],
                      grey: dict[str, np.ndarray] | None) -> list[list[Candidates]]:
    """`frame_candidate_layers`, each layer for every sleeve sag of `sags_mm`: [layer][sag]."""
    alphas = alpha_grid(settings.alpha_step_rad)
    n_alpha = len(alphas)
    head = np.asarray(head_mm, float)
    hand = np.asarray(hand_mm, float)
    untested = np.full(n_alpha, NOT_TESTED, np.uint8)
    no_score = np.full(n_alpha, np.nan, np.float32)

    def failed(status: str, shoulder, hand_, note="", reason=untested, circle=None):
        return [[Candidates(frame, time_s, status, note, head if status != NO_HEAD else _nan3(),
                            shoulder, hand_, circle, alphas, reason, no_score)] * len(sags_mm)]

    if not np.all(np.isfinite(head)):
        return failed(NO_HEAD, _nan3(), hand if np.all(np.isfinite(hand)) else _nan3())
    shoulder = body.shoulder_from_head(head, subject)
    if not np.all(np.isfinite(hand)):
        return failed(NO_HAND, shoulder, _nan3())
    skin = hand
    hand = body.hand_from_skin(shoulder, skin, subject)
    reach = subject.upper_arm_mm + subject.forearm_mm
    sh = float(np.linalg.norm(hand - shoulder))
    layers = []
    values = match_values_by_camera(silhouettes, hand, rig, settings)
    slides = reach_slides(sh, reach, settings.reach_slack_mm)
    if hand_at_border(skin, rig):
        # Cut by the image border in both views, the hand's centre of mass lies towards the
        # inside of the image, where the arm comes from: it may be farther out than measured.
        slides = np.concatenate([slides, -away_slides(sh, reach, settings.reach_slack_mm)[1:]])
    for slide in slides:
        h = hand + (shoulder - hand) * (slide / sh) if slide != 0 else hand
        cands = _circle_candidates(frame, time_s, head, shoulder, h, values, rig, subject,
                                   settings, alphas, grey, sags_mm)
        if slide != 0 and cands[0].status != OK:
            continue
        if slide > 0:
            cands = [replace(c, note=f"hand slid {slide:.0f} mm towards the shoulder "
                             "(near full reach)",
                             slide_residual_mm=float(max(slide - max(sh - reach, 0.0), 0.0)))
                     for c in cands]
        elif slide < 0:
            cands = [replace(c, note=f"hand slid {-slide:.0f} mm away from the shoulder "
                             "(cut by the image border)", slide_residual_mm=float(-slide))
                     for c in cands]
        layers.append(cands)
    if layers[0][0].status != OK and len(layers) > 1:
        layers = layers[1:]   # the measured hand leaves no pose, a slid one does
    return layers


def reach_slides(sh_mm: float, reach_mm: float, slack_mm: float) -> np.ndarray:
    """Distances (mm) to slide the hand towards the shoulder: 0 alone unless |SH| is within
    `slack_mm` of the arm's reach (or beyond it); then up to `slack_mm` below the reach, in
    steps of about 10 mm."""
    if slack_mm <= 0 or sh_mm < reach_mm - slack_mm:
        return np.zeros(1)
    top = sh_mm - (reach_mm - slack_mm)
    if top <= 0:
        return np.zeros(1)
    return _slide_steps(top)


def _slide_steps(top_mm: float) -> np.ndarray:
    """0 .. `top_mm` in steps of about 10 mm."""
    return np.linspace(0.0, top_mm, max(2, int(math.ceil(top_mm / 10.0)) + 1))


# A hand whose centre projects within this (mm at its depth) of the image border in both views
# is cut by it there (`hand_at_border`).
HAND_BORDER_MM = 60.0


def hand_at_border(hand_mm: np.ndarray, rig: StereoRig, within_mm: float = HAND_BORDER_MM
                   ) -> bool:
    """Does the hand centre project within `within_mm` (converted to px at its depth) of the
    image border, or outside it, in both views?"""
    w, h = rig.image_size_px
    X = np.asarray(hand_mm, float)
    for cam in CAMERAS:
        camera = rig.camera(cam)
        z = float(camera.depth_mm(X))
        if z <= 0:
            return False
        u, v = camera.project(X[None])[0]
        m = camera.K[0, 0] * within_mm / z
        if m <= u <= w - 1 - m and m <= v <= h - 1 - m:
            return False
    return True


def away_slides(sh_mm: float, reach_mm: float, slack_mm: float) -> np.ndarray:
    """Distances (mm) to slide the hand away from the shoulder: 0 alone unless |SH| is within
    twice `slack_mm` of the reach; then up to `slack_mm` in ~10 mm steps, never beyond the
    reach."""
    top = min(slack_mm, reach_mm - sh_mm)
    if slack_mm <= 0 or sh_mm < reach_mm - 2 * slack_mm or top < 5.0:
        return np.zeros(1)
    return _slide_steps(top)


def _better(a: Candidates, b: Candidates, settings: TrackSettings) -> bool:
    """Is candidate set `a` a better match than `b` (by its best legal similarity less its
    `slide_cost`, by more than a plateau's worth; a tie keeps the earlier, less slid one)?"""
    if a.status != OK:
        return False
    if b.status != OK:
        return True
    return float(np.nanmax(a.score)) - slide_cost(a.slide_residual_mm, settings) > \
        float(np.nanmax(b.score)) - slide_cost(b.slide_residual_mm, settings) + 0.01


def uses_photo(settings: TrackSettings) -> bool:
    """Is the stereo cue on? It needs both views (`track.cameras` both) and a weight."""
    return settings.photo_weight > 0 and settings.cameras == "both"


def match_values_by_camera(silhouettes: dict[str, np.ndarray], hand_mm: np.ndarray,
                           rig: StereoRig, settings: TrackSettings) -> dict[str, np.ndarray]:
    """Per camera matched (`track.cameras`), the per-pixel match values of its silhouette; the
    soft match's radius is the arm's at the hand's depth."""
    cams = CAMERAS if settings.cameras == "both" else (settings.cameras,)
    out = {}
    for cam in cams:
        camera = rig.camera(cam)
        depth_mm = float(camera.depth_mm(hand_mm))
        soft = settings.arm_radius_mm * camera.K[0, 0] / max(depth_mm, 1.0) \
            if settings.match == "soft" else 0.0
        out[cam] = silhouette_values(silhouettes[cam], body_value=settings.body_region_value,
                                     soft_radius_px=soft)
    return out


def _circle_candidates(frame: int, time_s: float, head: np.ndarray, shoulder: np.ndarray,
                       hand: np.ndarray, match_values: dict[str, np.ndarray], rig: StereoRig,
                       subject: Subject, settings: TrackSettings, alphas: np.ndarray,
                       grey: dict[str, np.ndarray] | None, sags_mm: tuple[float, ...]
                       ) -> list[Candidates]:
    """`frame_candidates` for one shoulder and hand point, matched against `match_values`
    (`match_values_by_camera`, computed once for all the layers of a frame), for each sleeve
    sag of `sags_mm`."""
    n_alpha = len(alphas)
    no_score = np.full(n_alpha, np.nan, np.float32)

    def failed(status: str, note: str, reason: np.ndarray, circle=None):
        return [Candidates(frame, time_s, status, note, head, shoulder, hand, circle, alphas,
                           reason, no_score)] * len(sags_mm)

    circle = elbow_circle(shoulder, hand, upper_arm_mm=subject.upper_arm_mm,
                          forearm_mm=subject.forearm_mm)
    if circle is None:
        return failed(NO_LEGAL_POSE, "hand too close to the shoulder for the arm",
                      np.full(n_alpha, KINEMATIC, np.uint8))
    elbows = circle_points(circle, alphas)
    S = np.broadcast_to(shoulder, elbows.shape)
    Hh = np.broadcast_to(hand, elbows.shape)
    reason = np.full(n_alpha, LEGAL, np.uint8)
    reason[~body.within_limits(body.joints_to_angles(S, elbows, Hh), settings.limits)] = KINEMATIC
    collide = body.arm_collides(S, elbows, Hh, head, subject, step_mm=settings.collision_step_mm)
    reason[(reason == LEGAL) & collide] = COLLISION
    legal = reason == LEGAL
    if not legal.any():
        return failed(NO_LEGAL_POSE, "no alpha passes the kinematic and collision constraints",
                      reason, circle)
    photo = photo_scores(shoulder, elbows[legal], hand, rig, settings, grey)
    out = []
    for sag in sags_mm:
        score = no_score.copy()
        score[legal] = pose_scores(shoulder, elbows[legal], hand, match_values, rig, settings,
                                   grey, sag_mm=sag, photo=photo)
        out.append(Candidates(frame, time_s, OK, "stretched" if circle.stretched else "", head,
                              shoulder, hand, circle, alphas, reason, score))
    return out


def pose_scores(shoulder_mm: np.ndarray, elbows_mm: np.ndarray, hand_mm: np.ndarray,
                match_values: dict[str, np.ndarray], rig: StereoRig, settings: TrackSettings,
                grey: dict[str, np.ndarray] | None = None, *, sag_mm: float = 0.0,
                photo: np.ndarray | None = None) -> np.ndarray:
    """The objective of each candidate elbow (A,): equation 13 averaged over the matched cameras
    (at the middle of a sleeve that hangs `sag_mm` low: `body.sleeve_samples`), plus the stereo
    cue (`photo_scores`; `photo` when already computed for these elbows)."""
    samples = body.sleeve_samples(shoulder_mm, elbows_mm, hand_mm, settings.samples_per_segment,
                                  sag_mm)
    total = np.zeros(len(samples))
    for cam, values in match_values.items():
        total += silhouette_similarity(rig.camera(cam).project(samples), values,
                                       width_px=settings.arm_width_px)
    total /= len(match_values)
    if photo is None:
        photo = photo_scores(shoulder_mm, elbows_mm, hand_mm, rig, settings, grey)
    return total + photo


def photo_scores(shoulder_mm: np.ndarray, elbows_mm: np.ndarray, hand_mm: np.ndarray,
                 rig: StereoRig, settings: TrackSettings,
                 grey: dict[str, np.ndarray] | None) -> np.ndarray:
    """`track.photo_weight` times the stereo correlation of the arm's front surface of each
    candidate elbow (A,) when the frame's grey images are given (`uses_photo`), else 0."""
    if not (uses_photo(settings) and grey is not None):
        return np.zeros(len(elbows_mm))
    # Half as many samples: neighbouring patches overlap by more than half anyway.
    return settings.photo_weight * photo_consistency.arm_photo_consistency(
        np.stack(np.broadcast_arrays(shoulder_mm, elbows_mm, hand_mm), axis=1), grey, rig,
        n_per_segment=max(2, settings.samples_per_segment // 2),
        radius_mm=settings.arm_radius_mm, half_px=settings.photo_patch_px,
        min_contrast=settings.photo_min_contrast, skip_ends=(1, 2),
        behind_mm=settings.photo_behind_mm)


def result_for(c: Candidates, index: int | None, offset: float = 0.0, *,
               status: str | None = None, note: str | None = None) -> FrameResult:
    """The FrameResult of candidates `c` with alpha index `index` (+ sub-step offset) chosen."""
    status = c.status if status is None else status
    note = c.note if note is None else note
    if index is None or status not in POSE_STATUSES:
        return FrameResult(c.frame, c.time_s, status, c.head_mm, c.shoulder_mm, _nan3(),
                           c.hand_mm, np.full(4, np.nan), math.nan, math.nan, note)
    n = len(c.alphas)
    alpha = float(body.wrap_angle(c.alphas[index] + offset * (2 * np.pi / n)))
    elbow = circle_points(c.circle, np.array([alpha]))[0]
    return FrameResult(c.frame, c.time_s, status, c.head_mm, c.shoulder_mm, elbow, c.hand_mm,
                       body.joints_to_angles(c.shoulder_mm, elbow, c.hand_mm), alpha,
                       float(c.score[index]), note)


def prior_penalty(alphas: np.ndarray, previous_alpha_rad: float, weight: float) -> np.ndarray:
    """A weak pull towards the last alpha: decides between equally good matches (an arm in front
    of the torso) without overruling a clearly better one."""
    return weight * 0.5 * (1 - np.cos(alphas - previous_alpha_rad))


def track_frame(frame: int, time_s: float, head_mm: np.ndarray, hand_mm: np.ndarray,
                silhouettes: dict[str, np.ndarray], rig: StereoRig, subject: Subject,
                settings: TrackSettings, history: History, *,
                grey: dict[str, np.ndarray] | None = None) -> tuple[FrameResult, Curve, History]:
    """Estimate the arm pose of one frame from its candidates and the earlier estimates.

    The causal tracker (`track.peak` exhaustive or slope): velocity and acceleration limits
    against `history`, relaxed (status `reacquired`) when they leave nothing.

    Returns
    -------
    The frame's result, its similarity curve, and the history for the next frame.
    """
    cand = frame_candidates(frame, time_s, head_mm, hand_mm, silhouettes, rig, subject, settings,
                            grey=grey)
    history = history.usable(time_s)
    if cand.status != OK:
        return result_for(cand, None), Curve(cand.score, cand.reason, cand.circle), history
    static_ok = cand.reason == LEGAL
    temporal = temporal_reasons(cand.directions(), time_s, history,
                                max_speed_rad_s=settings.max_speed_rad_s,
                                max_accel_rad_s2=settings.max_accel_rad_s2,
                                tolerance_rad=settings.temporal_tolerance_rad)
    reason = cand.reason.copy()
    reason[static_ok] = temporal[static_ok]
    status, note = OK, cand.note
    legal = reason == LEGAL
    if not legal.any():
        # Lost the thread (a bad estimate or a gap): relax the temporal limits and re-acquire.
        no_accel = static_ok & (temporal != SPEED)
        legal = no_accel if no_accel.any() else static_ok
        status = REACQUIRED
        note = "relaxed acceleration" if no_accel.any() else "relaxed speed and acceleration"
    objective = np.where(np.isfinite(cand.score), cand.score, -np.inf)
    if math.isfinite(history.alpha_rad) and settings.prior_weight > 0:
        objective = objective - prior_penalty(cand.alphas, history.alpha_rad,
                                              settings.prior_weight)
    method = "exhaustive" if settings.peak == "sequence" else settings.peak
    i, offset = find_peak(objective, legal, method=method, plateau=settings.plateau_tolerance)
    result = result_for(cand, i, offset, status=status, note=note)
    new_history = history.push(time_s, body.segment_directions(result.shoulder_mm,
                                                               result.elbow_mm, result.hand_mm),
                               result.alpha_rad)
    return result, Curve(cand.score, reason, cand.circle), new_history


def naive_elbow(shoulder_mm: np.ndarray, hand_mm: np.ndarray, *, upper_arm_mm: float,
                forearm_mm: float) -> np.ndarray:
    """The elbow at alpha = 0 (no silhouette cue), NaN where no circle exists."""
    circle = elbow_circle(shoulder_mm, hand_mm, upper_arm_mm=upper_arm_mm, forearm_mm=forearm_mm)
    if circle is None:
        return _nan3()
    return circle_points(circle, np.array([0.0]))[0]
