"""Does a hand candidate end an arm the silhouette shows? (Acquiring the hand among look-alikes.)

A shirt of skin-coloured checks the size of a hand offers a dozen hand-shaped pairs within arm's
reach of the shoulder, and the largest of them (the rule without a search window) is as likely a
check as the hand. The model tells them apart: the hand is where the arm ends. From the shoulder
some legal pose of the arm (Table 1 and the collision constraint, as the tracker applies them)
lies on the arm silhouette all the way to the hand, and the silhouette does not go on beyond it
along the forearm. A check on the torso has no such pose (its arm would run over the body, whose
pixels say nothing), a check on the sleeve has the rest of the arm beyond it, and a check at the
shoulder is nearer than the elbow's flexion lets a hand come.

Pure numpy on the tracker's own geometry (`tracking.elbow_circle`, `body`).
"""

from __future__ import annotations

import numpy as np

from armcap_cli import body, tracking
from armcap_cli.config import AngleLimits, Subject
from armcap_cli.foreground import SIL_ARM, SIL_BODY
from armcap_cli.rig import CAMERAS, StereoRig

# Elbow candidates every 4 degrees: the score's peak is broad (a sleeve is tens of px wide).
_ALPHA_STEP_RAD = np.radians(4.0)
_SAMPLES_PER_SEGMENT = 40
_COLLISION_STEP_MM = 20.0
# A silhouette pixel on the body model's head and torso area: the arm may or may not be there.
# (An arm over the body scores about this.)
BODY_VALUE = 0.5
# Beyond the hand: from past the fingertips (a hand's centre is some 100 mm from them) to about
# two thirds of a forearm further, along the forearm's direction.
_BEYOND_FOREARMS = (0.35, 0.7)
_BEYOND_SAMPLES = 15


def _values(silhouette: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(along, beyond) per-pixel values (H, W) float32: along the arm, arm pixels score 1 and
    pixels on the body area `BODY_VALUE`; beyond the hand only arm pixels count, since the body
    behind a hand in front of it is no arm going on."""
    arm = (silhouette == SIL_ARM).astype(np.float32)
    return np.where(silhouette == SIL_BODY, np.float32(BODY_VALUE), arm), arm


def _legal_arm(S: np.ndarray, H: np.ndarray, head_mm: np.ndarray, subject: Subject,
               limits: AngleLimits, alphas: np.ndarray, slack_mm: float
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """(legal elbows (M, 3), the hand point they reach), None if there are none: the poses to
    H, or, where none is legal and H lies within `slack_mm` of the arm's full reach (either
    side), those to the point `slack_mm` short of full reach on SH. An arm at full reach is one
    straight pose, and noise in S and H as large as the reach test lets pass (`slack_mm`) can
    put it into the torso (hard 1742: the arm hanging straight down across the body, 6 mm
    beyond reach, the upper arm through the torso's edge); bent by as much, it passes."""
    full = subject.upper_arm_mm + subject.forearm_mm
    d = float(np.linalg.norm(H - S))
    targets = [H]
    if slack_mm > 0 and full - slack_mm < d <= full + slack_mm:
        targets.append(S + (H - S) * ((full - slack_mm) / d))
    for target in targets:
        circle = tracking.elbow_circle(S, target, upper_arm_mm=subject.upper_arm_mm,
                                       forearm_mm=subject.forearm_mm)
        if circle is None:
            continue
        E = tracking.circle_points(circle, alphas)
        Sb, Hb = np.broadcast_to(S, E.shape), np.broadcast_to(target, E.shape)
        legal = body.within_limits(body.joints_to_angles(Sb, E, Hb), limits) \
            & ~body.arm_collides(Sb, E, Hb, head_mm, subject, step_mm=_COLLISION_STEP_MM)
        if legal.any():
            return E[legal], target
    return None


def arm_end_scores(shoulder_mm: np.ndarray, hands_mm: np.ndarray, head_mm: np.ndarray,
                   silhouettes: tuple[np.ndarray, np.ndarray], rig: StereoRig,
                   subject: Subject, limits: AngleLimits, *, slack_mm: float = 0.0
                   ) -> np.ndarray:
    """(N,) how well each hand point ends an arm: the best over legal elbows of the mean
    silhouette value along the synthesised arm less the arm silhouette's share beyond the hand,
    averaged over both views; NaN where no legal pose reaches it (nor, at full reach, one that
    bends by `slack_mm`: `_legal_arm`).

    Parameters
    ----------
    shoulder_mm, head_mm : (3,)
        The shoulder and the head point of the frame (the head places the collision bodies).
    hands_mm : (N, 3)
        Hand hypotheses.
    silhouettes : ((H, W) uint8, (H, W) uint8)
        Left and right silhouette labels (`foreground.arm_silhouette`, whole image).
    """
    S = np.asarray(shoulder_mm, np.float64)
    hands = np.asarray(hands_mm, np.float64).reshape(-1, 3)
    values = [_values(s) for s in silhouettes]
    alphas = tracking.alpha_grid(_ALPHA_STEP_RAD)
    t = np.linspace(*_BEYOND_FOREARMS, _BEYOND_SAMPLES) * subject.forearm_mm
    out = np.full(len(hands), np.nan)
    for k, H in enumerate(hands):
        if not np.all(np.isfinite(H)):
            continue
        arm = _legal_arm(S, H, head_mm, subject, limits, alphas, slack_mm)
        if arm is None:
            continue
        E, reached = arm
        along = body.arm_samples(S, E, reached, _SAMPLES_PER_SEGMENT)
        fore = reached - E
        fore /= np.maximum(np.linalg.norm(fore, axis=1, keepdims=True), 1e-9)
        beyond = H + fore[:, None, :] * t[None, :, None]   # beyond the hand seen
        score = np.zeros(len(E))
        for cam, (v_along, v_beyond) in zip(CAMERAS, values, strict=True):
            camera = rig.camera(cam)
            score += tracking.silhouette_similarity(camera.project(along), v_along, width_px=1)
            score -= tracking.silhouette_similarity(camera.project(beyond), v_beyond,
                                                    width_px=1)
        out[k] = float(score.max()) / len(CAMERAS)
    return out
