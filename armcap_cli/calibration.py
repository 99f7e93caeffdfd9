"""Calibration stage: checkerboard corners of paired views -> a `StereoRig` and its report.

Pure core (images and arrays in, dataclasses out): corner detection, per-camera and stereo
calibration (Zhang's method as in OpenCV), dropping of outlier views, and the checks that the
reprojection error cannot see (epipolar error, scale in mm, orientation). No file I/O here.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from armcap_cli import geometry
from armcap_cli.errors import CalibrationError
from armcap_cli.rig import StereoRig, fundamental_matrix

# SB is tried quick first, then thorough (EXHAUSTIVE | ACCURACY costs ~4x and only matters for
# finding the board: every detection is refined by cornerSubPix afterwards).
SB_FLAGS_QUICK = cv2.CALIB_CB_NORMALIZE_IMAGE
SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-7)

# Outcome words of one view pair (the `status` of a `ViewReport`).
USED = "used"
DROPPED = "dropped"
SKIPPED = "skipped"


# ---------------------------------------------------------------------------- board


@dataclass(frozen=True)
class Board:
    """A planar checkerboard: inner corners (columns, rows) and the side of a square."""

    inner_corners: tuple[int, int]
    square_mm: float

    @property
    def n_corners(self) -> int:
        return self.inner_corners[0] * self.inner_corners[1]

    @property
    def label(self) -> str:
        return f"{self.inner_corners[0]}x{self.inner_corners[1]}"

    @property
    def length_unit(self) -> str:
        """'mm', or 'squares' for `square_mm == 1` (a board of unknown size)."""
        return "squares" if self.square_mm == 1.0 else "mm"

    def object_points_mm(self) -> np.ndarray:
        """Board corners (N, 3) float64 in the board plane z = 0, row by row (OpenCV's order)."""
        cols, rows = self.inner_corners
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64)
        return np.hstack([grid * self.square_mm, np.zeros((cols * rows, 1))])


def neighbour_boards(inner_corners: tuple[int, int]) -> list[tuple[int, int]]:
    """Inner-corner counts one off in each direction, the squares-for-corners mistake first."""
    cols, rows = inner_corners
    steps = [(-1, -1), (1, 1), (-1, 0), (0, -1), (1, 0), (0, 1), (-1, 1), (1, -1)]
    out = [(cols + dc, rows + dr) for dc, dr in steps]
    return [b for b in out if min(b) >= 2]


# ---------------------------------------------------------------------------- detection


@dataclass(frozen=True)
class Detection:
    """The board corners found in one image, or not."""

    found: bool
    corners_px: np.ndarray           # (N, 2) float64, row by row; (0, 2) when not found
    detector: str                    # "sb", "classic", or "" when not found
    image_size_px: tuple[int, int]   # (width, height) of the image searched

    def __post_init__(self) -> None:
        c = np.array(self.corners_px, dtype=np.float64).reshape(-1, 2)
        c.setflags(write=False)
        object.__setattr__(self, "corners_px", c)


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def _sb_corners(grey: np.ndarray, inner_corners: tuple[int, int]) -> np.ndarray | None:
    for flags in (SB_FLAGS_QUICK, SB_FLAGS):
        ok, corners = cv2.findChessboardCornersSB(grey, inner_corners, flags=flags)
        if ok:
            return corners.reshape(-1, 2).astype(np.float64)
    return None


def _classic_corners(grey: np.ndarray, inner_corners: tuple[int, int], *,
                     fast_check: bool = False) -> np.ndarray | None:
    flags = CLASSIC_FLAGS | (cv2.CALIB_CB_FAST_CHECK if fast_check else 0)
    ok, corners = cv2.findChessboardCorners(grey, inner_corners, flags=flags)
    return corners.reshape(-1, 2).astype(np.float64) if ok else None


def _min_spacing_px(corners_px: np.ndarray, inner_corners: tuple[int, int]) -> float:
    cols, rows = inner_corners
    g = corners_px.reshape(rows, cols, 2)
    along = np.linalg.norm(np.diff(g, axis=1), axis=2)
    across = np.linalg.norm(np.diff(g, axis=0), axis=2)
    return float(min(along.min(), across.min()))


def _refine_subpix(grey: np.ndarray, corners_px: np.ndarray, inner_corners: tuple[int, int],
                   window_fraction: float) -> np.ndarray:
    # The search window must stay inside the four squares around each corner: a fixed 11x11
    # window (OpenCV's samples) reaches the next corner on small or foreshortened boards and
    # pulls the estimate by pixels. Half-size = fraction of the smallest corner spacing.
    half = int(np.clip(window_fraction * _min_spacing_px(corners_px, inner_corners), 2, 15))
    refined = cv2.cornerSubPix(grey, corners_px.reshape(-1, 1, 2).astype(np.float32),
                               (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return refined.reshape(-1, 2).astype(np.float64)


def find_corners(image: np.ndarray, inner_corners: tuple[int, int], *,
                 detector: str = "sb_then_classic", subpix_window_fraction: float = 0.35
                 ) -> Detection:
    """Find the inner corners of a checkerboard in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        A calibration view, grey or BGR.
    inner_corners : (columns, rows) of inner corners.
    detector : "sb_then_classic" (findChessboardCornersSB, the classic detector if it fails),
        "sb" or "classic".
    subpix_window_fraction : cornerSubPix half-window as a fraction of the smallest corner
        spacing (both detectors are refined: on blurred or moire views SB's own sub-pixel
        estimate is worse than the gradient-based one).

    Returns
    -------
    Detection
        Corners (N, 2) in px, row by row, in the detector's ordering (see `orient_like`).
    """
    grey = _grey(image)
    size = (int(grey.shape[1]), int(grey.shape[0]))
    corners, used = None, ""
    if detector in ("sb_then_classic", "sb"):
        corners, used = _sb_corners(grey, inner_corners), "sb"
    if corners is None and detector in ("sb_then_classic", "classic"):
        corners, used = _classic_corners(grey, inner_corners), "classic"
    if corners is None:
        return Detection(False, np.zeros((0, 2)), "", size)
    corners = _refine_subpix(grey, corners, inner_corners, subpix_window_fraction)
    return Detection(True, canonical_order(corners), used, size)


def board_found(image: np.ndarray, inner_corners: tuple[int, int]) -> bool:
    """A quick yes/no for one board size (classic detector with its fast check)."""
    return _classic_corners(_grey(image), inner_corners, fast_check=True) is not None


def canonical_order(corners_px: np.ndarray) -> np.ndarray:
    """Corners in the ordering whose first-to-last diagonal points down-right, not up-left.

    SB and the classic detector may number one board from opposite ends (a half turn in the
    board plane, which a single camera cannot tell apart); a fixed rule makes the numbering
    independent of the detector that happened to find it.
    """
    d = corners_px[-1] - corners_px[0]
    return corners_px[::-1].copy() if d[0] + d[1] < 0 else corners_px.copy()


def orient_like(reference_px: np.ndarray, corners_px: np.ndarray) -> np.ndarray:
    """`corners_px`, reversed if needed, so that it runs the same way as `reference_px`.

    Stereo needs corner k to be the same board point in both views; the two cameras look the
    same way, so the first-to-last diagonal points the same way in both images.
    """
    a = reference_px[-1] - reference_px[0]
    b = corners_px[-1] - corners_px[0]
    return corners_px[::-1].copy() if float(a @ b) < 0 else corners_px.copy()


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class MonoCalibration:
    """Intrinsics of one camera."""

    K: np.ndarray                  # (3, 3) float64, px
    dist: np.ndarray               # (5,) float64 k1 k2 p1 p2 k3
    rms_px: float                  # RMS reprojection error over all used views
    view_rms_px: np.ndarray        # (V,) float64 per used view


@dataclass(frozen=True)
class ViewReport:
    """What happened to one view pair."""

    name: str
    status: str                    # USED, DROPPED or SKIPPED
    reason: str                    # empty for USED
    detector_left: str             # "sb", "classic" or "" (not found)
    detector_right: str
    rms_left_px: float             # final (used) or at the time of dropping; NaN if skipped
    rms_right_px: float


@dataclass(frozen=True)
class ScaleCheck:
    """Triangulated board squares against the true square size."""

    n_pairs: int
    mean_square_mm: float          # mean triangulated adjacent-corner spacing
    rms_error_mm: float            # RMS of (spacing - square_mm)
    bias_mm: float                 # mean of (spacing - square_mm)
    max_abs_error_mm: float
    relative_bias: float           # bias_mm / square_mm


@dataclass(frozen=True)
class OrientationCheck:
    boards_in_front: bool          # every used board in front of both cameras
    pairs_behind: tuple[str, ...]  # names of pairs with a board point behind a camera
    right_centre_mm: tuple[float, float, float]  # right camera centre in the left frame
    right_is_right: bool           # the right camera sits at +x of the left one
    depth_range_mm: tuple[float, float]          # nearest and farthest board point (left z)


@dataclass(frozen=True)
class Rectification:
    R1: np.ndarray                 # (3, 3)
    R2: np.ndarray                 # (3, 3)
    P1: np.ndarray                 # (3, 4)
    P2: np.ndarray                 # (3, 4)
    Q: np.ndarray                  # (4, 4)


@dataclass(frozen=True)
class CalibrationResult:
    """Everything `armcap calibrate` found: the rig, per-view outcomes and the checks."""

    rig: StereoRig
    board: Board
    left: MonoCalibration
    right: MonoCalibration
    stereo_method: str             # "joint_refinement" or "fixed_intrinsics"
    stereo_rms_fixed_px: float     # stereo RMS with the intrinsics fixed
    views: tuple[ViewReport, ...]
    epipolar_error_px: float
    scale: ScaleCheck
    orientation: OrientationCheck
    rectification: Rectification
    found_left: int
    found_right: int
    dropped_left: int = 0
    dropped_right: int = 0
    notes: tuple[str, ...] = field(default=())  # the warnings issued
    fit_k3: bool = False           # k3 fitted (else fixed at 0)

    @property
    def used_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.views if v.status == USED)


# ---------------------------------------------------------------------------- OpenCV wrappers


def _f32(points: Sequence[np.ndarray], dim: int) -> list[np.ndarray]:
    return [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, dim) for p in points]


def _distortion_flags(fit_k3: bool) -> int:
    # Without k3 the model is k1 k2 p1 p2 (k3 stays 0 in the five-term vector).
    return 0 if fit_k3 else cv2.CALIB_FIX_K3


def calibrate_mono(object_points_mm: np.ndarray, image_points_px: Sequence[np.ndarray],
                   image_size_px: tuple[int, int], *, fit_k3: bool = False) -> MonoCalibration:
    """Zhang's calibration of one camera (cv2.calibrateCameraExtended).

    The distortion is k1 k2 p1 p2, with k3 fitted too only if `fit_k3`. The r^6 term is
    pinned down only by corners near the image's corners; where the boards do not reach there,
    it bends the model far off beyond them (calibration.fit_k3 in configs/default.yaml).

    Parameters
    ----------
    object_points_mm : (N, 3) board corners, the same for every view.
    image_points_px : V arrays (N, 2) of detected corners.
    image_size_px : (width, height).
    """
    obj = _f32([object_points_mm] * len(image_points_px), 3)
    out = cv2.calibrateCameraExtended(obj, _f32(image_points_px, 2), tuple(image_size_px),
                                      None, None, flags=_distortion_flags(fit_k3),
                                      criteria=_CALIB_CRITERIA)
    rms, K, dist, per_view = out[0], out[1], out[2], out[7]
    return MonoCalibration(np.asarray(K, np.float64), np.asarray(dist, np.float64).ravel()[:5],
                           float(rms), np.asarray(per_view, np.float64).ravel())


@dataclass(frozen=True)
class _Stereo:
    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    rms_px: float
    view_rms_px: np.ndarray        # (V, 2) left, right


def _stereo_calibrate(object_points_mm: np.ndarray, left_px: Sequence[np.ndarray],
                      right_px: Sequence[np.ndarray], left: tuple[np.ndarray, np.ndarray],
                      right: tuple[np.ndarray, np.ndarray], image_size_px: tuple[int, int],
                      *, fix_intrinsics: bool, fit_k3: bool,
                      guess: tuple[np.ndarray, np.ndarray] | None = None) -> _Stereo:
    obj = _f32([object_points_mm] * len(left_px), 3)
    flags = cv2.CALIB_FIX_INTRINSIC if fix_intrinsics else cv2.CALIB_USE_INTRINSIC_GUESS
    R0 = np.eye(3) if guess is None else guess[0].copy()
    T0 = np.zeros((3, 1)) if guess is None else guess[1].reshape(3, 1).copy()
    if guess is not None:
        flags |= cv2.CALIB_USE_EXTRINSIC_GUESS
    flags |= _distortion_flags(fit_k3)
    out = cv2.stereoCalibrateExtended(
        obj, _f32(left_px, 2), _f32(right_px, 2), left[0].copy(), left[1].copy(),
        right[0].copy(), right[1].copy(), tuple(image_size_px), R0, T0, flags=flags,
        criteria=_CALIB_CRITERIA)
    rms, K1, d1, K2, d2, R, T = out[:7]
    per_view = np.asarray(out[11], np.float64).reshape(-1, 2)
    return _Stereo(np.asarray(K1, np.float64), np.asarray(d1, np.float64).ravel()[:5],
                   np.asarray(K2, np.float64), np.asarray(d2, np.float64).ravel()[:5],
                   np.asarray(R, np.float64), np.asarray(T, np.float64).ravel(), float(rms),
                   per_view)


def rectify(rig: StereoRig) -> Rectification:
    """cv2.stereoRectify for a rig (zero disparity, alpha = -1: OpenCV's default scaling)."""
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, tuple(rig.image_size_px),
        np.array(rig.R_right_from_left), np.array(rig.t_right_from_left_mm).reshape(3, 1))
    return Rectification(*(np.asarray(m, np.float64) for m in (R1, R2, P1, P2, Q)))


# ---------------------------------------------------------------------------- checks


def epipolar_errors_px(rig: StereoRig, left_px: Sequence[np.ndarray],
                       right_px: Sequence[np.ndarray]) -> np.ndarray:
    """Mean epipolar distance per pair (V,), as OpenCV's stereo_calib sample reports it.

    Corners are undistorted (kept in pixels of their own K); for each corner the distance of the
    right point to the epipolar line of the left one and vice versa are summed, then averaged
    over the pair's corners: the sample's "average epipolar err".
    """
    F = fundamental_matrix(rig)
    out = []
    for a, b in zip(left_px, right_px, strict=True):
        xa = geometry.normalized_to_pixels(geometry.undistort_pixels(a, rig.K_left,
                                                                     rig.dist_left), rig.K_left)
        xb = geometry.normalized_to_pixels(geometry.undistort_pixels(b, rig.K_right,
                                                                     rig.dist_right), rig.K_right)
        ha = np.hstack([xa, np.ones((len(xa), 1))])
        hb = np.hstack([xb, np.ones((len(xb), 1))])
        lines_b = ha @ F.T          # epipolar lines in the right image of the left points
        lines_a = hb @ F            # ... in the left image of the right points
        d_b = np.abs(np.sum(lines_b * hb, axis=1)) / np.linalg.norm(lines_b[:, :2], axis=1)
        d_a = np.abs(np.sum(lines_a * ha, axis=1)) / np.linalg.norm(lines_a[:, :2], axis=1)
        out.append(float(np.mean(d_a + d_b)))
    return np.array(out, dtype=np.float64)


def triangulate_corners(rig: StereoRig, left_px: np.ndarray, right_px: np.ndarray
                        ) -> np.ndarray:
    """Board corners of one pair (N, 2) x 2 -> left-frame points (N, 3) in mm."""
    xa = geometry.undistort_pixels(left_px, rig.K_left, rig.dist_left)
    xb = geometry.undistort_pixels(right_px, rig.K_right, rig.dist_right)
    return geometry.triangulate_linear(xa, xb, rig.R_right_from_left, rig.t_right_from_left_mm)


def _adjacent_spacings(points: np.ndarray, inner_corners: tuple[int, int]) -> np.ndarray:
    cols, rows = inner_corners
    g = points.reshape(rows, cols, 3)
    return np.concatenate([np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(),
                           np.linalg.norm(np.diff(g, axis=0), axis=2).ravel()])


def scale_check(rig: StereoRig, board: Board, left_px: Sequence[np.ndarray],
                right_px: Sequence[np.ndarray]) -> ScaleCheck:
    """Triangulate each pair's corners and compare adjacent spacings with `board.square_mm`."""
    spacings = np.concatenate([
        _adjacent_spacings(triangulate_corners(rig, a, b), board.inner_corners)
        for a, b in zip(left_px, right_px, strict=True)])
    err = spacings - board.square_mm
    return ScaleCheck(len(left_px), float(np.mean(spacings)), float(np.sqrt(np.mean(err ** 2))),
                      float(np.mean(err)), float(np.max(np.abs(err))),
                      float(np.mean(err) / board.square_mm))


def orientation_check(rig: StereoRig, names: Sequence[str], left_px: Sequence[np.ndarray],
                      right_px: Sequence[np.ndarray]) -> OrientationCheck:
    """Every board in front of both cameras, and the right camera to the right of the left."""
    behind = []
    z_all = []
    for name, a, b in zip(names, left_px, right_px, strict=True):
        p = triangulate_corners(rig, a, b)
        z_left = p[:, 2]
        z_right = (p @ rig.R_right_from_left.T + rig.t_right_from_left_mm)[:, 2]
        z_all.append(z_left)
        if not (np.all(z_left > 0) and np.all(z_right > 0)):
            behind.append(name)
    centre = rig.camera("right").centre_world_mm
    z = np.concatenate(z_all)
    return OrientationCheck(not behind, tuple(behind), tuple(float(v) for v in centre),
                            bool(centre[0] > 0), (float(np.min(z)), float(np.max(z))))


# ---------------------------------------------------------------------------- the stage


def _threshold_px(errors: np.ndarray, drop_factor: float, drop_min_px: float) -> float:
    return max(drop_factor * float(np.median(errors)), drop_min_px)


def _drop_reason(error_px: float, median_px: float, threshold_px: float, drop_factor: float,
                 stage: str) -> str:
    return (f"{stage} RMS {error_px:.3f} px above the limit {threshold_px:.3f} px "
            f"({drop_factor:g} x median {median_px:.3f} px)")


def _too_few(n_usable: int, n_pairs: int, found_left: int, found_right: int, min_views: int,
             where: str, board: Board, stage: str) -> CalibrationError:
    return CalibrationError(
        f"{where}: only {n_usable} of {n_pairs} view pairs {stage} (the {board.label} board was "
        f"found in {found_left} left and {found_right} right views); calibration needs "
        f"calibration.min_views = {min_views} pairs: add views with the whole board visible to "
        "both cameras, or lower calibration.min_views")


def calibrate(names: Sequence[str], left: Sequence[Detection], right: Sequence[Detection],
              board: Board, *, min_views: int = 8, drop_factor: float = 3.0,
              drop_min_px: float = 0.5, joint_refinement: bool = True, fit_k3: bool = False,
              warn_rms_px: float = 1.0, where: str = "calibration/") -> CalibrationResult:
    """Calibrate a stereo rig from the detections of paired views.

    Intrinsics per camera (every view where that camera saw the board), views whose RMS error
    exceeds `drop_factor` x median (and `drop_min_px`) dropped and the calibration redone; then
    the stereo extrinsics with the intrinsics fixed on the pairs seen by both cameras, the same
    dropping; then, if `joint_refinement`, everything refined together (kept only where it
    lowers the stereo RMS). The distortion model is k1 k2 p1 p2, and k3 if `fit_k3`.

    Parameters
    ----------
    names : V view-pair names (file stems).
    left, right : V detections each, in the same order as `names`.
    board : the checkerboard (lengths of the result are in its unit).
    where : how the views are named in messages (a folder or the glob given).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Fewer usable pairs than `min_views`, naming how many and where.
    """
    names = list(names)
    n = len(names)
    if not (len(left) == len(right) == n):
        raise ValueError("names, left and right must have one entry per view pair")
    size = left[0].image_size_px
    obj = board.object_points_mm()
    found_left = sum(d.found for d in left)
    found_right = sum(d.found for d in right)
    status = {name: USED for name in names}
    reason = {name: "" for name in names}
    errors = {name: [math.nan, math.nan] for name in names}
    for name, dl, dr in zip(names, left, right, strict=True):
        if not (dl.found and dr.found):
            missing = [c for c, d in (("left", dl), ("right", dr)) if not d.found]
            status[name] = SKIPPED
            reason[name] = (f"no {board.label} board found in the {' and '.join(missing)} "
                            f"image{'s' if len(missing) == 2 else ''} (whole board needed)")
    pairs = [k for k in range(n) if status[names[k]] == USED]
    if len(pairs) < min_views:
        raise _too_few(len(pairs), n, found_left, found_right, min_views, where, board,
                       "show the board in both images")

    # Right orderings follow the left ones, pair by pair.
    corners_left = {k: left[k].corners_px for k in range(n) if left[k].found}
    corners_right = {k: right[k].corners_px for k in range(n) if right[k].found}
    for k in pairs:
        corners_right[k] = orient_like(corners_left[k], corners_right[k])

    dropped_mono = {"left": 0, "right": 0}
    mono: dict[str, MonoCalibration] = {}
    for cam, corners in (("left", corners_left), ("right", corners_right)):
        views = sorted(corners)
        while True:
            result = calibrate_mono(obj, [corners[k] for k in views], size, fit_k3=fit_k3)
            med = float(np.median(result.view_rms_px))
            limit = _threshold_px(result.view_rms_px, drop_factor, drop_min_px)
            bad = [k for k, e in zip(views, result.view_rms_px, strict=True) if e > limit]
            if not bad or len(views) - len(bad) < min_views:
                break
            for k in bad:
                e = float(result.view_rms_px[views.index(k)])
                dropped_mono[cam] += 1
                if status[names[k]] == USED:
                    status[names[k]] = DROPPED
                    reason[names[k]] = _drop_reason(e, med, limit, drop_factor, f"{cam} camera")
                    errors[names[k]][0 if cam == "left" else 1] = e
            views = [k for k in views if k not in bad]
        mono[cam] = result

    pairs = [k for k in pairs if status[names[k]] == USED]
    if len(pairs) < min_views:
        raise _too_few(len(pairs), n, found_left, found_right, min_views, where, board,
                       "are left after dropping outlier views")
    intr_l = (mono["left"].K, mono["left"].dist)
    intr_r = (mono["right"].K, mono["right"].dist)
    while True:
        st = _stereo_calibrate(obj, [corners_left[k] for k in pairs],
                               [corners_right[k] for k in pairs], intr_l, intr_r, size,
                               fix_intrinsics=True, fit_k3=fit_k3)
        worst = st.view_rms_px.max(axis=1)
        med = float(np.median(worst))
        limit = _threshold_px(worst, drop_factor, drop_min_px)
        bad = [k for k, e in zip(pairs, worst, strict=True) if e > limit]
        if not bad or len(pairs) - len(bad) < min_views:
            break
        for k in bad:
            i = pairs.index(k)
            status[names[k]] = DROPPED
            reason[names[k]] = _drop_reason(float(worst[i]), med, limit, drop_factor, "stereo")
            errors[names[k]] = [float(v) for v in st.view_rms_px[i]]
        pairs = [k for k in pairs if k not in bad]
    fixed = st
    method = "fixed_intrinsics"
    if joint_refinement:
        joint = _stereo_calibrate(obj, [corners_left[k] for k in pairs],
                                  [corners_right[k] for k in pairs],
                                  (fixed.K_left, fixed.dist_left),
                                  (fixed.K_right, fixed.dist_right), size,
                                  fix_intrinsics=False, fit_k3=fit_k3,
                                  guess=(fixed.R, fixed.T))
        # A joint solve on few views can wander off; keep it only where it fits better.
        if math.isfinite(joint.rms_px) and joint.rms_px <= fixed.rms_px + 1e-9:
            st, method = joint, "joint_refinement"
    for i, k in enumerate(pairs):
        errors[names[k]] = [float(v) for v in st.view_rms_px[i]]

    rig = StereoRig(st.K_left, st.dist_left, st.K_right, st.dist_right, st.R, st.T, size,
                    st.rms_px)
    used_names = [names[k] for k in pairs]
    lpx = [corners_left[k] for k in pairs]
    rpx = [corners_right[k] for k in pairs]
    epi = float(np.mean(epipolar_errors_px(rig, lpx, rpx)))
    scale = scale_check(rig, board, lpx, rpx)
    orient = orientation_check(rig, used_names, lpx, rpx)
    notes = _warnings(rig, orient, len(pairs), min_views, warn_rms_px, where)
    for note in notes:
        warnings.warn(note, stacklevel=2)

    dl = {k: left[k].detector for k in range(n)}
    dr = {k: right[k].detector for k in range(n)}
    views = tuple(ViewReport(names[k], status[names[k]], reason[names[k]], dl[k], dr[k],
                             errors[names[k]][0], errors[names[k]][1]) for k in range(n))
    return CalibrationResult(rig, board, mono["left"], mono["right"], method, fixed.rms_px, views,
                             epi, scale, orient, rectify(rig), found_left, found_right,
                             dropped_mono["left"], dropped_mono["right"], tuple(notes), fit_k3)


def _warnings(rig: StereoRig, orient: OrientationCheck, n_used: int, min_views: int,
              warn_rms_px: float, where: str) -> list[str]:
    notes = []
    if not orient.right_is_right:
        x = orient.right_centre_mm[0]
        notes.append(f"{where}: the right camera sits to the LEFT of the left camera "
                     f"(x = {x:.1f}); the left and right views may be swapped")
    if not orient.boards_in_front:
        notes.append(f"{where}: the board lies behind a camera in pairs "
                     f"{', '.join(orient.pairs_behind)}; their corner orderings may not match")
    if rig.rms_px > warn_rms_px:
        notes.append(f"{where}: stereo RMS reprojection error {rig.rms_px:.2f} px is above "
                     f"{warn_rms_px:g} px; check for blurred views or a bent board")
    if n_used < min_views + 2:
        notes.append(f"{where}: only {n_used} view pairs used; 15 or more views covering the "
                     "whole image give steadier intrinsics")
    return notes
