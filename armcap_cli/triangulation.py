"""Stage `triangulate` (paper 3.2): head and hand blob centres of both views -> 3-D points in mm.

Pure core: undistort with the calibration, linear (DLT) triangulation, then Gauss-Newton on the
reprojection error in the distorted images; the per-point error in px. Plus the edge helpers that
write and read `<out>/points3d.csv` (the only place that knows its columns).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armcap_cli import geometry
from armcap_cli.arrays import frozen
from armcap_cli.errors import StageError
from armcap_cli.rig import StereoRig

# Per-frame outcomes of points3d.csv, in order of precedence (the first that applies is written).
STATUS_OK = "ok"
STATUS_NO_HEAD = "no_head"            # no head in one view or both (hand may still be present)
STATUS_NO_HAND = "no_hand"            # head found, no hand in one view or both
STATUS_HIGH_REPROJ = "high_reproj"    # both found, one of them above triangulate.max_reproj_px
STATUSES = (STATUS_OK, STATUS_NO_HEAD, STATUS_NO_HAND, STATUS_HIGH_REPROJ)

POINTS3D_COLUMNS = ("frame", "head_x", "head_y", "head_z", "head_reproj_px", "hand_x", "hand_y",
                    "hand_z", "hand_reproj_px", "status")


# ---------------------------------------------------------------------------- core


@dataclass(frozen=True)
class Triangulated:
    """3-D points from pixel pairs."""

    points_mm: np.ndarray   # (N, 3) float64, left-camera (world) frame; NaN where not observed
    reproj_px: np.ndarray   # (N,) float64 RMS over both views of |projected - observed|, px

    def __post_init__(self) -> None:
        object.__setattr__(self, "points_mm", frozen(self.points_mm))
        object.__setattr__(self, "reproj_px", frozen(self.reproj_px))


def reprojection_error_px(points_mm: np.ndarray, uv_left_px: np.ndarray, uv_right_px: np.ndarray,
                          rig: StereoRig) -> np.ndarray:
    """RMS over both views of the distance between projected points (N, 3) and pixels (N, 2)."""
    uv = rig.project(np.asarray(points_mm, dtype=np.float64))
    e_left = np.linalg.norm(uv[0] - uv_left_px, axis=-1)
    e_right = np.linalg.norm(uv[1] - uv_right_px, axis=-1)
    return np.sqrt((e_left**2 + e_right**2) / 2.0)


def _residuals(X: np.ndarray, uv_left: np.ndarray, uv_right: np.ndarray, rig: StereoRig
               ) -> np.ndarray:
    uv = rig.project(X)
    return np.concatenate([uv[0] - uv_left, uv[1] - uv_right], axis=-1)  # (N, 4)


def refine_points(X0_mm: np.ndarray, uv_left_px: np.ndarray, uv_right_px: np.ndarray,
                  rig: StereoRig, *, iterations: int = 10) -> np.ndarray:
    """Gauss-Newton on the squared reprojection error of both distorted views, per point (N, 3).

    The Jacobian is numerical (central differences, 1e-3 mm): the distortion model makes the
    analytic one long, and three unknowns per point make the numerical one cheap.
    """
    X = np.array(X0_mm, dtype=np.float64)
    ok = np.all(np.isfinite(X), axis=-1)
    if not ok.any():
        return X
    Xo, uvl, uvr = X[ok], uv_left_px[ok], uv_right_px[ok]
    h = 1e-3
    for _ in range(iterations):
        r = _residuals(Xo, uvl, uvr, rig)
        J = np.empty(r.shape + (3,))
        for a in range(3):
            d = np.zeros(3)
            d[a] = h
            J[..., a] = (_residuals(Xo + d, uvl, uvr, rig) - _residuals(Xo - d, uvl, uvr, rig)) \
                / (2.0 * h)
        JtJ = np.einsum("nki,nkj->nij", J, J) + 1e-12 * np.eye(3)
        Jtr = np.einsum("nki,nk->ni", J, r)
        step = np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
        good = np.all(np.isfinite(step), axis=-1)
        Xo = np.where(good[:, None], Xo - step, Xo)
        if np.all(np.abs(step[good]) < 1e-9):
            break
    X[ok] = Xo
    return X


def triangulate(uv_left_px: np.ndarray, uv_right_px: np.ndarray, rig: StereoRig, *,
                refine: bool = True) -> Triangulated:
    """Triangulate matched pixels of the left and right images (paper 3.2).

    Parameters
    ----------
    uv_left_px, uv_right_px : (N, 2) float64
        Distorted pixel positions (e.g. blob centres of mass); NaN rows are "not observed".
    rig : StereoRig
        The calibration; world = left camera frame.
    refine : bool
        After the linear (DLT) solution on undistorted normalised coordinates, minimise the
        reprojection error in both images (Gauss-Newton).

    Returns
    -------
    Triangulated
        Points (N, 3) in mm and their RMS reprojection error (N,) in px; NaN where either
        view is NaN.
    """
    uv_l = np.atleast_2d(np.asarray(uv_left_px, dtype=np.float64))
    uv_r = np.atleast_2d(np.asarray(uv_right_px, dtype=np.float64))
    if uv_l.shape != uv_r.shape or uv_l.shape[-1] != 2:
        raise ValueError(f"pixel arrays must both be (N, 2), got {uv_l.shape} and {uv_r.shape}")
    n = uv_l.shape[0]
    points = np.full((n, 3), np.nan)
    ok = np.all(np.isfinite(uv_l), axis=-1) & np.all(np.isfinite(uv_r), axis=-1)
    if ok.any():
        xy_l = geometry.undistort_pixels(uv_l[ok], rig.K_left, rig.dist_left)
        xy_r = geometry.undistort_pixels(uv_r[ok], rig.K_right, rig.dist_right)
        X = geometry.triangulate_linear(xy_l, xy_r, rig.R_right_from_left,
                                        rig.t_right_from_left_mm)
        if refine:
            X = refine_points(X, uv_l[ok], uv_r[ok], rig)
        points[ok] = X
    err = np.full(n, np.nan)
    if ok.any():
        err[ok] = reprojection_error_px(points[ok], uv_l[ok], uv_r[ok], rig)
    return Triangulated(points, err)


def frame_status(head_found: bool, hand_found: bool, head_reproj_px: float,
                 hand_reproj_px: float, *, max_reproj_px: float) -> str:
    """The status word of one frame of points3d.csv (see STATUSES for the precedence)."""
    if not head_found:
        return STATUS_NO_HEAD
    if not hand_found:
        return STATUS_NO_HAND
    if not (head_reproj_px <= max_reproj_px and hand_reproj_px <= max_reproj_px):
        return STATUS_HIGH_REPROJ
    return STATUS_OK


# ---------------------------------------------------------------------------- points3d.csv


@dataclass(frozen=True)
class Points3D:
    """The content of points3d.csv: head and hand per frame, mm, left-camera (world) frame."""

    frames: np.ndarray          # (F,) int64 frame indices
    head_mm: np.ndarray         # (F, 3) float64, NaN where not observed (or not trusted)
    hand_mm: np.ndarray         # (F, 3) float64, NaN likewise
    head_reproj_px: np.ndarray  # (F,) float64, NaN where not observed
    hand_reproj_px: np.ndarray  # (F,) float64
    status: tuple[str, ...]     # (F,) one of STATUSES

    def __post_init__(self) -> None:
        for name in ("frames", "head_mm", "hand_mm", "head_reproj_px", "hand_reproj_px"):
            object.__setattr__(self, name, frozen(getattr(self, name)))
        object.__setattr__(self, "status", tuple(self.status))

    def __len__(self) -> int:
        return len(self.frames)


def _field(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.3f}"


def points3d_rows_text(rows: Sequence[tuple[int, np.ndarray, float, np.ndarray, float, str]],
                       *, header: bool) -> str:
    """CSV text of rows (frame, head_mm (3,), head_reproj_px, hand_mm (3,), hand_reproj_px,
    status); NaN becomes an empty field."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(POINTS3D_COLUMNS)
    for frame, head, head_err, hand, hand_err, status in rows:
        writer.writerow([int(frame), *(_field(v) for v in head), _field(head_err),
                         *(_field(v) for v in hand), _field(hand_err), status])
    return buf.getvalue()


def _number(text: str, where: str) -> float:
    if text.strip() == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise StageError(f"{where}: {text!r} is not a number") from None


def read_points3d(path: Path | str, *, max_reproj_px: float) -> Points3D:
    """Read points3d.csv.

    A point whose reprojection error exceeds `max_reproj_px` (pass
    `settings.triangulate.max_reproj_px`; `math.inf` keeps everything) becomes NaN in `head_mm`
    / `hand_mm`: its numbers stay in the file and its error in `*_reproj_px`, but a later stage
    must not use it silently.

    Raises
    ------
    StageError
        Missing file (run `armcap triangulate`), wrong header, or a malformed field.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StageError(f"{path}: not found; run `armcap triangulate SESSION` first") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(header) != POINTS3D_COLUMNS:
        raise StageError(f"{path}: header must be {','.join(POINTS3D_COLUMNS)}; got "
                         f"{','.join(header or [])!r}. Re-run `armcap triangulate`")
    frames, head, hand, head_err, hand_err, status = [], [], [], [], [], []
    for line, row in enumerate(reader, start=2):
        where = f"{path}:{line}"
        if len(row) != len(POINTS3D_COLUMNS):
            raise StageError(f"{where}: {len(row)} fields, expected {len(POINTS3D_COLUMNS)}")
        if row[-1] not in STATUSES:
            raise StageError(f"{where}: unknown status {row[-1]!r} (expected one of "
                             f"{', '.join(STATUSES)})")
        frames.append(int(_number(row[0], where)))
        h = [_number(v, where) for v in row[1:4]]
        d = [_number(v, where) for v in row[5:8]]
        eh, ed = _number(row[4], where), _number(row[8], where)
        if eh > max_reproj_px:
            h = [math.nan] * 3
        if ed > max_reproj_px:
            d = [math.nan] * 3
        head.append(h)
        hand.append(d)
        head_err.append(eh)
        hand_err.append(ed)
        status.append(row[-1])
    n = len(frames)
    return Points3D(np.array(frames, dtype=np.int64), np.array(head, float).reshape(n, 3),
                    np.array(hand, float).reshape(n, 3), np.array(head_err, float),
                    np.array(hand_err, float), tuple(status))
