"""Robust temporal filtering of the triangulated head and hand (`triangulate.smooth_frames`).

A blob centre is off by a pixel or two in a way that changes from frame to frame (a sleeve or the
image border hiding a different part of the hand, noise at its edge), and across the stereo
baseline that is centimetres in depth. The hand itself moves smoothly: within the paper's
acceleration limit its path over a fifth of a second is close to a parabola. Each point is
therefore replaced by the value at its own frame of a quadratic in time fitted to the points
within `half_window` frames of it, with Tukey's biweight so that a single wrong blob does not
pull its neighbours. A quadratic follows constant acceleration exactly, so the filter does not
lag a moving hand as a moving average would.

Frames without a point stay without one (nothing is invented across a gap), and a point is left
as it was when fewer than `MIN_POINTS` points lie in its window. Streaming: `filter_rows` holds
one window of rows, so memory does not grow with the session.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from itertools import combinations
from typing import TypeVar

import numpy as np

MIN_POINTS = 4           # a quadratic needs three; one more so that an outlier can be outvoted
NOISE_FLOOR_MM = 3.0     # the biweight's scale never goes below this (a perfectly still hand)
TUKEY_C = 4.685          # biweight tuning constant (95 % efficiency for Gaussian noise)
ITERATIONS = 3           # reweighting rounds

Row = TypeVar("Row")


def robust_quadratic_at(t: np.ndarray, points: np.ndarray, t0: float) -> np.ndarray | None:
    """(3,) value at `t0` of a biweighted least-squares quadratic through (t (N,), points (N, 3));
    None for fewer than `MIN_POINTS` finite points."""
    ok = np.all(np.isfinite(points), axis=-1)
    t, y = np.asarray(t, np.float64)[ok] - t0, points[ok]
    if len(t) < MIN_POINTS:
        return None
    design = np.stack([np.ones_like(t), t, t * t], axis=-1)
    # Start from the quadratic through three of the points with the least median residual: a
    # least-squares start lets an outlier at the window's edge, where a quadratic bends most
    # easily, pull the fit far enough to keep its weight.
    triples = np.array(list(combinations(range(len(t)), 3)))
    coefs = np.linalg.solve(design[triples], y[triples])                   # (T, 3, 3)
    resid = np.linalg.norm(y[None] - np.einsum("nk,tkd->tnd", design, coefs), axis=-1)
    # The h-th smallest residual (h = (n + p + 1) // 2, Rousseeuw & Leroy 1987) rather than the
    # median: a fit through three of five points would always have a median residual of zero.
    h = (len(t) + 3 + 1) // 2
    order = np.sort(resid, axis=1)[:, h - 1]
    best = int(np.argmin(order))
    r, start_scale = resid[best], float(order[best])
    coef = np.zeros((3, 3))
    for it in range(ITERATIONS):
        scale = max(1.4826 * (start_scale if it == 0 else float(np.median(r))), NOISE_FLOOR_MM)
        u = r / (TUKEY_C * scale)
        w = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
        if np.count_nonzero(w) < MIN_POINTS:
            return None
        sw = np.sqrt(w)[:, None]
        coef = np.linalg.lstsq(design * sw, y * sw, rcond=None)[0]
        r = np.linalg.norm(y - design @ coef, axis=-1)
    return coef[0]


def filter_track(frames: np.ndarray, points: np.ndarray, half_window: int) -> np.ndarray:
    """(F, 3) every finite point of `points` (F, 3) at `frames` (F,) replaced by its window's
    robust quadratic (see the module); the whole-array form of `filter_rows`."""
    frames = np.asarray(frames)
    out = np.array(points, np.float64)
    if half_window <= 0:
        return out
    for i in range(len(frames)):
        if not np.all(np.isfinite(points[i])):
            continue
        near = np.abs(frames - frames[i]) <= half_window
        fit = robust_quadratic_at(frames[near], points[near], float(frames[i]))
        if fit is not None:
            out[i] = fit
    return out


def filter_rows(rows: Iterable[Row], half_window: int, *, frame_of: Callable[[Row], int],
                points_of: Callable[[Row], np.ndarray],
                with_points: Callable[[Row, np.ndarray], Row]) -> Iterator[Row]:
    """The rows, in order, each with its points (K, 3) filtered over `half_window` frames either
    side (one robust quadratic per point k); rows whose points are NaN stay so.

    `points_of(row)` gives the points a row contributes (NaN = none or not to be used: a point
    over the reprojection limit must not pull its neighbours); `with_points(row, new)` builds the
    row with the filtered points, where a NaN in `new` means "keep the row's own value".
    """
    if half_window <= 0:
        yield from rows
        return
    window: deque = deque()
    pending: deque = deque()   # rows read but not yet given out

    def emit(row):
        f = frame_of(row)
        near = [r for r in window if abs(frame_of(r) - f) <= half_window]
        t = np.array([frame_of(r) for r in near], np.float64)
        pts = np.stack([points_of(r) for r in near])           # (N, K, 3)
        own = points_of(row)
        new = np.full(own.shape, np.nan)
        for k in range(own.shape[0]):
            if np.all(np.isfinite(own[k])):
                fit = robust_quadratic_at(t, pts[:, k], float(f))
                if fit is not None:
                    new[k] = fit
        return with_points(row, new)

    for row in rows:
        window.append(row)
        pending.append(row)
        now = frame_of(row)
        # Frames increase: a row is complete once a row half a window later has been read.
        while pending and now - frame_of(pending[0]) >= half_window:
            yield emit(pending.popleft())
        oldest_needed = (frame_of(pending[0]) if pending else now + 1) - half_window
        while window and frame_of(window[0]) < oldest_needed:
            window.popleft()
    while pending:
        yield emit(pending.popleft())
