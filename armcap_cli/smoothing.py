"""Sequence tracking (`track.peak: sequence`): the best legal alpha path over a whole session.

A recorded session can be searched as a whole: dynamic programming (Viterbi) over each frame's
legal alphas maximises the sum of similarities minus the pull towards continuity, allowing only
transitions within the velocity limit and, along each surviving path, the acceleration limit
(a second-order check on the best predecessor's own predecessor). An ambiguous frame, such as an
arm hanging in depth where two elbows project alike, is then decided by the frames around it.
Frames without candidates, or further apart than the history timeout, start a new chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armcap_cli import body, tracking
from armcap_cli.config import TrackSettings
from armcap_cli.tracking import ACCEL, LEGAL, OK, REACQUIRED, SPEED, Candidates


@dataclass(frozen=True)
class Choice:
    index: int | None   # chosen alpha index, None for frames without a pose
    offset: float       # sub-step refinement, in grid steps
    status: str
    note: str


def _max_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest angle (P, C) over the two segments between directions a (P, 2, 3), b (C, 2, 3)."""
    dots = np.clip(np.einsum("psk,csk->pcs", a, b), -1.0, 1.0)
    return np.arccos(dots.min(axis=-1))


def _predicted(d0: np.ndarray, d1: np.ndarray, ratio: float) -> np.ndarray:
    """Directions (P, 2, 3) continued from d0 to d1 at constant angular velocity for `ratio`."""
    axis = np.cross(d0, d1)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = body.angle_between(d0, d1)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(norm > 1e-12, axis / norm, 0.0)
    theta = (angle * ratio)[..., None]
    # Rodrigues' rotation of d1 about k by theta (k is perpendicular to d1).
    return d1 * np.cos(theta) + np.cross(k, d1) * np.sin(theta)


def smooth(cands: list[Candidates], settings: TrackSettings
           ) -> tuple[list[Choice], list[np.ndarray]]:
    """Choose one alpha per frame by dynamic programming; also the per-alpha reasons.

    Returns the choices and, per frame, the reason codes with SPEED / ACCEL marked on legal
    alphas that no admissible path reaches.
    """
    n = len(cands)
    choices: list[Choice] = [Choice(None, 0.0, c.status, c.note) for c in cands]
    reasons = [c.reason.copy() for c in cands]
    k = 0
    while k < n:
        if cands[k].status != OK:
            k += 1
            continue
        start = k
        values, back, dirs = [], [], []
        breaks: set[int] = set()
        while k < n and cands[k].status == OK:
            c = cands[k]
            legal = c.reason == LEGAL
            score = np.where(legal & np.isfinite(c.score), c.score, -np.inf).astype(np.float64)
            d = c.directions()
            if k > start and c.time_s - cands[k - 1].time_s > tracking.HISTORY_TIMEOUT_S:
                break
            if k == start:
                values.append(score)
                back.append(np.full(len(score), -1))
                dirs.append(d)
                k += 1
                continue
            prev = cands[k - 1]
            dt = max(c.time_s - prev.time_s, 1e-6)
            reach = _max_angle(dirs[-1], d) <= settings.max_speed_rad_s * dt + \
                settings.temporal_tolerance_rad
            fast = ~(reach & np.isfinite(values[-1])[:, None]).any(axis=0)
            if len(dirs) >= 2:
                # The acceleration limit along each predecessor's own best path.
                grand = back[-1]
                has = grand >= 0
                d0 = np.where(has[:, None, None], dirs[-2][np.maximum(grand, 0)], dirs[-1])
                dt0 = max(prev.time_s - cands[k - 2].time_s, 1e-6)
                pred = _predicted(d0, dirs[-1], dt / dt0)
                sudden = _max_angle(pred, d) > settings.max_accel_rad_s2 * dt * dt + \
                    settings.temporal_tolerance_rad
                allowed = reach & ~sudden
            else:
                allowed = reach
                sudden = np.zeros_like(reach)
            penalty = tracking.prior_penalty(c.alphas[None, :], prev.alphas[:, None],
                                             settings.prior_weight)
            total = np.where(allowed, values[-1][:, None] - penalty, -np.inf)
            best_prev = np.argmax(total, axis=0)
            best = total[best_prev, np.arange(len(score))]
            reachable = np.isfinite(best) & np.isfinite(score)
            r = reasons[k]
            r[legal & fast] = SPEED
            r[legal & ~fast & ~reachable & np.isfinite(score)] = ACCEL
            if not reachable.any():
                # Nothing continues a path: a new chain starts here (re-acquisition).
                breaks.add(k)
                values.append(score)
                back.append(np.full(len(score), -1))
            else:
                values.append(np.where(reachable, best + score, -np.inf))
                back.append(np.where(reachable, best_prev, -1))
            dirs.append(d)
            k += 1
        # Trace back from the best end state, chain piece by chain piece.
        end = start + len(values)
        i = int(np.argmax(values[-1]))
        for j in range(end - 1, start - 1, -1):
            c = cands[j]
            legal_scored = np.isfinite(c.score) & (c.reason == LEGAL)
            offset = tracking.refine_peak(np.where(legal_scored, c.score, -np.inf), legal_scored, i)
            status = REACQUIRED if j in breaks else OK
            note = c.note or ("re-acquired: no admissible path from the previous frame"
                              if j in breaks else "")
            choices[j] = Choice(i, offset, status, note)
            if j > start:
                prev_i = int(back[j - start][i])
                i = prev_i if prev_i >= 0 else int(np.argmax(values[j - 1 - start]))
    return choices, reasons


def chosen_directions(c: Candidates, index: int) -> np.ndarray:
    """Segment directions (2, 3) of one chosen alpha (for tests and logs)."""
    e = tracking.circle_points(c.circle, np.array([c.alphas[index]]))[0]
    return body.segment_directions(c.shoulder_mm, e, c.hand_mm)

