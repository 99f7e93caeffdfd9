"""Triangulation: round trips with an asymmetric distorted rig, cv2 as an oracle, points3d.csv."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from armcap_cli import geometry, triangulation
from armcap_cli.errors import StageError


def _points_in_view(rig, rng, n: int) -> np.ndarray:
    """Random 3-D points 0.6-3 m in front of the rig that both cameras see."""
    out = []
    while len(out) < n:
        p = rng.uniform([-700, -500, 600], [700, 500, 3000], (4 * n, 3))
        uv = rig.project(p)
        w, h = rig.image_size_px
        ok = np.all(np.isfinite(uv), axis=(0, 2)) & np.all(
            (uv[..., 0] > 0) & (uv[..., 0] < w) & (uv[..., 1] > 0) & (uv[..., 1] < h), axis=0)
        out.extend(p[ok])
    return np.array(out[:n])


def test_round_trip_within_a_hundredth_of_a_mm(rig, rng) -> None:
    X = _points_in_view(rig, rng, 300)
    uv = rig.project(X)
    tri = triangulation.triangulate(uv[0], uv[1], rig)
    assert np.max(np.linalg.norm(tri.points_mm - X, axis=1)) < 0.01
    assert np.max(tri.reproj_px) < 1e-4


def test_linear_agrees_with_cv2_triangulate_points(rig, rng) -> None:
    X = _points_in_view(rig, rng, 50)
    uv = rig.project(X)
    xy_l = geometry.undistort_pixels(uv[0], rig.K_left, rig.dist_left)
    xy_r = geometry.undistort_pixels(uv[1], rig.K_right, rig.dist_right)
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([rig.R_right_from_left, rig.t_right_from_left_mm.reshape(3, 1)])
    Xh = cv2.triangulatePoints(P1, P2, xy_l.T.copy(), xy_r.T.copy())
    X_cv = (Xh[:3] / Xh[3]).T
    ours = triangulation.triangulate(uv[0], uv[1], rig, refine=False).points_mm
    assert np.max(np.linalg.norm(ours - X_cv, axis=1)) < 1e-6
    assert np.max(np.linalg.norm(ours - X, axis=1)) < 0.01


def test_refinement_lowers_the_reprojection_error_of_noisy_pixels(rig, rng) -> None:
    X = _points_in_view(rig, rng, 200)
    uv = rig.project(X) + rng.normal(0.0, 1.0, (2, 200, 2))
    lin = triangulation.triangulate(uv[0], uv[1], rig, refine=False)
    ref = triangulation.triangulate(uv[0], uv[1], rig, refine=True)
    assert np.all(ref.reproj_px <= lin.reproj_px + 1e-9)
    assert np.mean(ref.reproj_px) < np.mean(lin.reproj_px)


def test_nan_rows_stay_nan_and_others_are_untouched(rig, rng) -> None:
    X = _points_in_view(rig, rng, 3)
    uv = rig.project(X)
    uv[0, 1] = np.nan
    tri = triangulation.triangulate(uv[0], uv[1], rig)
    assert np.all(np.isnan(tri.points_mm[1])) and np.isnan(tri.reproj_px[1])
    assert np.allclose(tri.points_mm[[0, 2]], X[[0, 2]], atol=0.01)
    with pytest.raises(ValueError):
        tri.points_mm[0, 0] = 1.0  # read-only


def test_status_precedence() -> None:
    st = triangulation.frame_status
    assert st(False, False, math.nan, math.nan, max_reproj_px=4) == "no_head"
    assert st(True, False, 1.0, math.nan, max_reproj_px=4) == "no_hand"
    assert st(True, True, 1.0, 9.0, max_reproj_px=4) == "high_reproj"
    assert st(True, True, 1.0, 2.0, max_reproj_px=4) == "ok"
    assert set(triangulation.STATUSES) == {"ok", "no_head", "no_hand", "high_reproj"}


def test_points3d_round_trip_with_empty_fields_and_marked_points(tmp_path) -> None:
    rows = [(0, np.array([1.0, 2.0, 1500.0]), 0.5, np.array([-3.0, 4.0, 1200.0]), 0.25, "ok"),
            (1, np.array([1.0, 2.0, 1500.0]), 0.5, np.full(3, np.nan), math.nan, "no_hand"),
            (2, np.array([1.0, 2.0, 1500.0]), 0.5, np.array([5.0, 5.0, 900.0]), 7.5,
             "high_reproj")]
    path = tmp_path / "points3d.csv"
    path.write_text(triangulation.points3d_rows_text(rows, header=True), encoding="utf-8")
    text = path.read_text().splitlines()
    assert text[0] == ",".join(triangulation.POINTS3D_COLUMNS)
    assert text[2] == "1,1.000,2.000,1500.000,0.500,,,,,no_hand"
    p = triangulation.read_points3d(path, max_reproj_px=4.0)
    assert p.status == ("ok", "no_hand", "high_reproj") and len(p) == 3
    assert np.allclose(p.hand_mm[0], [-3, 4, 1200]) and np.all(np.isnan(p.hand_mm[1]))
    # The point above the limit is not used silently; the good head of that frame is kept.
    assert np.all(np.isnan(p.hand_mm[2])) and np.allclose(p.head_mm[2], [1, 2, 1500])
    assert p.hand_reproj_px[2] == 7.5
    kept = triangulation.read_points3d(path, max_reproj_px=math.inf)
    assert np.allclose(kept.hand_mm[2], [5, 5, 900])


def test_points3d_errors_say_what_to_do(tmp_path) -> None:
    with pytest.raises(StageError, match="not found; run `armcap triangulate SESSION` first"):
        triangulation.read_points3d(tmp_path / "points3d.csv", max_reproj_px=4)
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,x\n0,1\n")
    with pytest.raises(StageError, match="header must be frame,head_x"):
        triangulation.read_points3d(bad, max_reproj_px=4)
    bad.write_text(",".join(triangulation.POINTS3D_COLUMNS) + "\n0,,,,,,,,,lost\n")
    with pytest.raises(StageError, match="bad.csv:2: unknown status 'lost'"):
        triangulation.read_points3d(bad, max_reproj_px=4)
