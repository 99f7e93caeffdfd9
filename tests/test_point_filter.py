"""The robust temporal filter of triangulated points (`triangulate.smooth_frames`)."""

from __future__ import annotations

import numpy as np
import pytest

from armcap_cli import point_filter


def _path(frames: np.ndarray) -> np.ndarray:
    t = frames / 30.0
    # Constant acceleration in x, linear in y, still in z (mm).
    return np.stack([100 + 400 * t + 900 * t * t, -50 + 300 * t, 1500 + 0 * t], axis=-1)


def test_a_constant_acceleration_path_passes_unchanged() -> None:
    # A moving average would lag a moving hand; a quadratic does not.
    frames = np.arange(40)
    truth = _path(frames)
    assert point_filter.filter_track(frames, truth, 3) == pytest.approx(truth, abs=1e-6)


def test_noise_shrinks_and_one_wrong_blob_does_not_pull_its_neighbours() -> None:
    rng = np.random.default_rng(7)
    frames = np.arange(60)
    truth = _path(frames)
    noisy = truth + rng.normal(0.0, 8.0, truth.shape)
    noisy[30] += [0.0, 0.0, 250.0]          # one blob paired wrongly: a quarter metre in depth
    out = point_filter.filter_track(frames, noisy, 3)
    err_in = np.linalg.norm(noisy - truth, axis=1)
    err_out = np.linalg.norm(out - truth, axis=1)
    keep = np.abs(frames - 30) > 3
    assert np.median(err_out[keep]) < 0.75 * np.median(err_in[keep])
    # The neighbours of the outlier stay near the truth (a least-squares fit would move them
    # by ~250 / 7 mm and more).
    near = (np.abs(frames - 30) <= 3) & (frames != 30)
    assert err_out[near].max() < 20.0
    assert err_out[30] < 30.0


def test_gaps_stay_gaps_and_short_windows_keep_their_point() -> None:
    frames = np.arange(20)
    pts = _path(frames) + np.where(frames % 2 == 0, 5.0, -5.0)[:, None]
    pts[8:12] = np.nan
    out = point_filter.filter_track(frames, pts, 2)
    assert np.isnan(out[8:12]).all()
    # Frame 7 has only 5, 6 (and itself) in reach: three points, too few; it keeps its own.
    assert out[7] == pytest.approx(pts[7])
    assert not np.allclose(out[3], pts[3])


def test_streaming_equals_the_whole_array_and_off_is_a_pass_through() -> None:
    rng = np.random.default_rng(3)
    frames = np.array([0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 14, 15, 16, 17, 18, 19])  # gaps
    pts = np.stack([_path(frames), _path(frames)[:, ::-1]], axis=1)   # (F, 2, 3): head, hand
    pts = pts + rng.normal(0, 6.0, pts.shape)
    pts[4, 1] = np.nan
    rows = list(zip(frames, pts, strict=True))
    got = list(point_filter.filter_rows(iter(rows), 2, frame_of=lambda r: int(r[0]),
                                        points_of=lambda r: r[1],
                                        with_points=lambda r, new: (r[0], new)))
    assert [int(f) for f, _ in got] == list(frames)
    for k in range(2):
        want = point_filter.filter_track(frames, pts[:, k], 2)
        have = np.array([p[k] for _, p in got])
        fitted = np.isfinite(have).all(axis=1)
        assert fitted.sum() >= len(frames) // 2
        # NaN from the stream = "keep the row's own value", which is what the array form does.
        kept = np.where(fitted[:, None], have, pts[:, k])
        assert np.allclose(kept, want, atol=1e-9, equal_nan=True)
    same = list(point_filter.filter_rows(iter(rows), 0, frame_of=lambda r: int(r[0]),
                                         points_of=lambda r: r[1],
                                         with_points=lambda r, new: (r[0], new)))
    assert same == rows
