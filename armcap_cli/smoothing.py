"""Sequence tracking (`track.peak: sequence`): the best legal alpha path over a whole session.

A recorded session can be searched as a whole: dynamic programming (Viterbi) over each frame's
legal alphas maximises the sum of similarities minus the pull towards continuity, allowing only
transitions within the velocity limit and, along each surviving path, the acceleration limit
(a second-order check on the best predecessor's own predecessor). An ambiguous frame, such as an
arm hanging in depth where two elbows project alike, is then decided by the frames around it.
Frames without candidates, or further apart than the history timeout, start a new chain.

With `track.estimate: mean` (or `auto`, the default, with one camera) each frame's elbow is
instead the one the paths expect: the forward-backward algorithm over the same states and
speed-limited transitions, every path weighed by exp((its similarities - its continuity
penalties) / `track.mean_temperature`), gives each frame's posterior over its alphas; the
elbow is the circle's point nearest the posterior mean of the elbow positions. Where the
silhouettes cannot tell the elbow's depth (an arm in the image plane matches alike over tens of
degrees of alpha), the best path's alpha lies anywhere on that flat top and the mean near its
middle: the estimate of least expected 3-D error.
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
    layer: int = 0      # which of the frame's candidate layers (hand slides near full reach)


@dataclass(frozen=True)
class _Stack:
    """A frame's candidate layers as one state vector (layer-major, alpha within a layer)."""

    layers: list[Candidates]
    score: np.ndarray    # (L * A,) float64, -inf where not legal
    legal: np.ndarray    # (L * A,) bool
    dirs: np.ndarray     # (L * A, 2, 3)
    alphas: np.ndarray   # (L * A,)

    @property
    def n_alpha(self) -> int:
        return len(self.layers[0].alphas)


def uses_mean(settings: TrackSettings) -> bool:
    """Is each frame's elbow the posterior mean (`track.estimate` mean, or auto with one camera)?
    One silhouette leaves an elbow's depth unseen more often than two with the stereo cue: with
    the left camera alone the mean lowers the elbow's 90th percentile on most sessions, with
    both it is about even (README, "Choosing the alpha")."""
    return settings.estimate == "mean" or (settings.estimate == "auto"
                                           and settings.cameras != "both")


def _position(items: list, item) -> int:
    """Index of `item` itself in `items` (candidates hold arrays: no == between them)."""
    return next(i for i, x in enumerate(items) if x is item)


def _stack(layers: list[Candidates], settings: TrackSettings) -> _Stack:
    ok = [c for c in layers if c.status == OK]
    legal = np.concatenate([(c.reason == LEGAL) & np.isfinite(c.score) for c in ok])
    scores = [c.score.astype(np.float64) - tracking.slide_cost(c.slide_residual_mm, settings)
              for c in ok]
    score = np.where(legal, np.concatenate(scores), -np.inf)
    return _Stack(ok, score, legal, np.concatenate([c.directions() for c in ok]),
                  np.concatenate([c.alphas for c in ok]))


def _within(a: np.ndarray, b: np.ndarray, limit_rad: float) -> np.ndarray:
    """(P, C) bool: do both segments turn by at most `limit_rad` between directions a (P, 2, 3)
    and b (C, 2, 3)? Compared as cosines (one matrix product per segment, no arccos)."""
    cos_limit = np.cos(min(max(limit_rad, 0.0), np.pi))
    return (a[:, 0] @ b[:, 0].T >= cos_limit) & (a[:, 1] @ b[:, 1].T >= cos_limit)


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


def _log_transition(prev: _Stack, cur: _Stack, dt: float, settings: TrackSettings
                    ) -> np.ndarray:
    """(P, C) log weight of each transition: the continuity penalty over the temperature,
    -inf beyond the speed limit."""
    reach = _within(prev.dirs, cur.dirs, settings.max_speed_rad_s * dt
                    + settings.temporal_tolerance_rad)
    penalty = tracking.prior_penalty(cur.alphas[None, :], prev.alphas[:, None],
                                     settings.prior_weight)
    return np.where(reach, -penalty / settings.mean_temperature, -np.inf)


def posteriors(stacks: list[_Stack], time_s: list[float], settings: TrackSettings
               ) -> list[np.ndarray]:
    """Per frame of one unbroken chain, the posterior weights (sum 1) of its states: the
    forward-backward algorithm, each frame's legal states weighed by exp(similarity /
    `mean_temperature`) and each transition by `_log_transition`."""
    tau = settings.mean_temperature
    emit = [np.where(st.legal, st.score / tau, -np.inf) for st in stacks]
    fwd = [emit[0] - np.logaddexp.reduce(emit[0])]
    for k in range(1, len(stacks)):
        T = _log_transition(stacks[k - 1], stacks[k], max(time_s[k] - time_s[k - 1], 1e-6),
                            settings)
        f = np.logaddexp.reduce(fwd[-1][:, None] + T, axis=0) + emit[k]
        fwd.append(f - np.logaddexp.reduce(f))
    out = [np.zeros(0)] * len(stacks)
    bwd = np.zeros(len(emit[-1]))
    for k in range(len(stacks) - 1, -1, -1):
        g = fwd[k] + bwd
        g = np.exp(g - np.logaddexp.reduce(g))
        out[k] = np.where(np.isfinite(g), g, 0.0)
        if k > 0:
            # Worked out again rather than kept from the forward pass: (L * A)^2 per frame.
            T = _log_transition(stacks[k - 1], stacks[k], max(time_s[k] - time_s[k - 1], 1e-6),
                                settings)
            b = np.logaddexp.reduce(T + (emit[k] + bwd)[None, :], axis=1)
            finite = b[np.isfinite(b)]
            bwd = b - (finite.max() if finite.size else 0.0)
    return out


def mean_choice(st: _Stack, weights: np.ndarray, layer: int) -> tuple[int, float]:
    """(alpha index, sub-step offset) on candidate layer `layer` of the stack: the legal point of
    its circle nearest the posterior mean of all states' elbows."""
    elbows = np.concatenate([tracking.circle_points(c.circle, c.alphas) for c in st.layers])
    mean = weights @ elbows / max(float(weights.sum()), 1e-300)
    c = st.layers[layer]
    own = elbows[layer * st.n_alpha:(layer + 1) * st.n_alpha]
    legal = st.legal[layer * st.n_alpha:(layer + 1) * st.n_alpha]
    a = int(np.argmin(np.where(legal, np.linalg.norm(own - mean, axis=1), np.inf)))
    d = mean - c.circle.centre_mm
    at = np.arctan2(d @ c.circle.e2, d @ c.circle.e1)
    step = 2 * np.pi / st.n_alpha
    return a, float(np.clip(body.wrap_angle(at - c.alphas[a]) / step, -0.5, 0.5))


def smooth(frames: list[Candidates] | list[list[Candidates]], settings: TrackSettings
           ) -> tuple[list[Choice], list[np.ndarray]]:
    """Choose one alpha per frame by dynamic programming; also the per-alpha reasons.

    Each frame is its `Candidates`, or a list of candidate layers (`frame_candidate_layers`:
    near full reach, one circle per hand slide); the path may pass from a layer to another
    within the same limits. Returns the choices (with the chosen layer) and, per frame, the
    reason codes of the chosen layer with SPEED / ACCEL marked on legal alphas that no
    admissible path reaches.
    """
    layers = [f if isinstance(f, list) else [f] for f in frames]
    n = len(layers)
    choices: list[Choice] = [Choice(None, 0.0, f[0].status, f[0].note) for f in layers]
    marks: list[np.ndarray | None] = [None] * n   # per frame: SPEED/ACCEL over the stack
    stacks: list[_Stack | None] = [None] * n
    status = [OK if any(c.status == OK for c in f) else f[0].status for f in layers]
    time_s = [f[0].time_s for f in layers]
    k = 0
    while k < n:
        if status[k] != OK:
            k += 1
            continue
        start = k
        values, back, dirs = [], [], []
        breaks: set[int] = set()
        while k < n and status[k] == OK:
            st = stacks[k] = _stack(layers[k], settings)
            score = st.score
            if k > start and time_s[k] - time_s[k - 1] > tracking.HISTORY_TIMEOUT_S:
                break
            if k == start:
                values.append(score)
                back.append(np.full(len(score), -1))
                dirs.append(st.dirs)
                k += 1
                continue
            prev = stacks[k - 1]
            dt = max(time_s[k] - time_s[k - 1], 1e-6)
            reach = _within(dirs[-1], st.dirs, settings.max_speed_rad_s * dt
                            + settings.temporal_tolerance_rad)
            fast = ~(reach & np.isfinite(values[-1])[:, None]).any(axis=0)
            if len(dirs) >= 2:
                # The acceleration limit along each predecessor's own best path.
                grand = back[-1]
                has = grand >= 0
                d0 = np.where(has[:, None, None], dirs[-2][np.maximum(grand, 0)], dirs[-1])
                dt0 = max(time_s[k - 1] - time_s[k - 2], 1e-6)
                pred = _predicted(d0, dirs[-1], dt / dt0)
                sudden = ~_within(pred, st.dirs, settings.max_accel_rad_s2 * dt * dt
                                  + settings.temporal_tolerance_rad)
                allowed = reach & ~sudden
            else:
                allowed = reach
            penalty = tracking.prior_penalty(st.alphas[None, :], prev.alphas[:, None],
                                             settings.prior_weight)
            total = np.where(allowed, values[-1][:, None] - penalty, -np.inf)
            best_prev = np.argmax(total, axis=0)
            best = total[best_prev, np.arange(len(score))]
            reachable = np.isfinite(best) & np.isfinite(score)
            m = np.zeros(len(score), np.uint8)
            m[st.legal & fast] = SPEED
            m[st.legal & ~fast & ~reachable & np.isfinite(score)] = ACCEL
            marks[k] = m
            if not reachable.any():
                # Nothing continues a path: a new chain starts here (re-acquisition).
                breaks.add(k)
                values.append(score)
                back.append(np.full(len(score), -1))
            else:
                values.append(np.where(reachable, best + score, -np.inf))
                back.append(np.where(reachable, best_prev, -1))
            dirs.append(st.dirs)
            k += 1
        # Trace back from the best end state, chain piece by chain piece.
        end = start + len(values)
        i = int(np.argmax(values[-1]))
        weights: dict[int, np.ndarray] = {}
        if uses_mean(settings):
            cuts = [start, *sorted(b for b in breaks if start < b < end), end]
            for a, b in zip(cuts[:-1], cuts[1:], strict=True):
                weights.update(zip(range(a, b), posteriors(stacks[a:b], time_s[a:b], settings),
                                   strict=True))
        for j in range(end - 1, start - 1, -1):
            st = stacks[j]
            layer, a = divmod(i, st.n_alpha)
            c = st.layers[layer]
            if j in weights and weights[j].sum() > 0:
                a, offset = mean_choice(st, weights[j], layer)
            else:
                legal_scored = np.isfinite(c.score) & (c.reason == LEGAL)
                offset = tracking.refine_peak(np.where(legal_scored, c.score, -np.inf),
                                              legal_scored, a)
            word = REACQUIRED if j in breaks else OK
            note = c.note or ("re-acquired: no admissible path from the previous frame"
                              if j in breaks else "")
            choices[j] = Choice(a, offset, word, note, _position(layers[j], c))
            if j > start:
                prev_i = int(back[j - start][i])
                i = prev_i if prev_i >= 0 else int(np.argmax(values[j - 1 - start]))
    reasons = []
    for f, ch, st, m in zip(layers, choices, stacks, marks, strict=True):
        r = f[ch.layer].reason.copy()
        if st is not None and m is not None and ch.index is not None:
            lo = _position(st.layers, f[ch.layer]) * st.n_alpha
            part = m[lo:lo + st.n_alpha]
            r[part > 0] = part[part > 0]
        reasons.append(r)
    return choices, reasons


def chosen_directions(c: Candidates, index: int) -> np.ndarray:
    """Segment directions (2, 3) of one chosen alpha (for tests and logs)."""
    e = tracking.circle_points(c.circle, np.array([c.alphas[index]]))[0]
    return body.segment_directions(c.shoulder_mm, e, c.hand_mm)

