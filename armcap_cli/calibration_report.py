"""Calibration report: the pictures a person checks a calibration with, and the stdout table.

Takes a `CalibrationResult`, detections and view images; gives BGR uint8 images (drawn with
cv2 only) and text. Writing them is `pipeline`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from armcap_cli.calibration import DROPPED, SKIPPED, USED, Board, CalibrationResult, Detection
from armcap_cli.geometry import rotation_angle

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_WHITE = (255, 255, 255)
_GREY = (150, 150, 150)
_DARK = (40, 40, 40)
_RED = (40, 40, 220)
_GREEN = (60, 180, 60)
_BLUE = (200, 120, 40)     # left bars
_ORANGE = (40, 150, 240)   # right bars
_STATUS_COLOUR = {USED: _GREEN, DROPPED: _RED, SKIPPED: _GREY}


def _bgr(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()


def _text(img: np.ndarray, text: str, org: tuple[int, int], *, scale: float = 0.5,
          colour: tuple[int, int, int] = _WHITE, thickness: int = 1, outline: bool = True
          ) -> None:
    if outline:
        cv2.putText(img, text, org, _FONT, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, colour, thickness, cv2.LINE_AA)


def _hue_colours(n: int) -> list[tuple[int, int, int]]:
    hsv = np.zeros((1, max(n, 1), 3), np.uint8)
    hsv[0, :, 0] = (np.arange(max(n, 1)) * 180 // max(n, 1)).astype(np.uint8)
    hsv[0, :, 1:] = 255
    return [tuple(int(c) for c in px) for px in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0]]


def _outline(corners_px: np.ndarray, inner_corners: tuple[int, int]) -> np.ndarray:
    cols, rows = inner_corners
    g = corners_px.reshape(rows, cols, 2)
    return np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]], dtype=np.float64)


# ---------------------------------------------------------------------------- coverage


def coverage_fraction(corners: Sequence[np.ndarray], inner_corners: tuple[int, int],
                      image_size_px: tuple[int, int]) -> float:
    """Fraction in [0, 1] of the image inside at least one board outline."""
    w, h = image_size_px
    mask = np.zeros((h, w), np.uint8)
    for c in corners:
        cv2.fillPoly(mask, [np.round(_outline(c, inner_corners)).astype(np.int32)], 255)
    return float(np.count_nonzero(mask)) / float(w * h)


def draw_coverage(camera: str, corners: Sequence[np.ndarray], inner_corners: tuple[int, int],
                  image_size_px: tuple[int, int], background: np.ndarray | None = None, *,
                  grid: tuple[int, int] = (4, 3)) -> np.ndarray:
    """All corners of all used views of one camera over the image, so gaps show.

    Board outlines are filled faintly (overlaps get darker), corners are dots coloured by view,
    and cells of a `grid` (columns, rows) that hold no corner are marked.
    """
    w, h = image_size_px
    if background is not None:
        canvas = (_bgr(background).astype(np.float64) * 0.35).astype(np.uint8)
    else:
        canvas = np.full((h, w, 3), 30, np.uint8)
    colours = _hue_colours(len(corners))
    fill = np.zeros((h, w), np.float64)
    for c in corners:
        m = np.zeros((h, w), np.uint8)
        cv2.fillPoly(m, [np.round(_outline(c, inner_corners)).astype(np.int32)], 1)
        fill += m
    tint = np.clip(fill / max(len(corners), 1) * 2.0, 0.0, 1.0)[..., None]
    canvas = (canvas * (1 - 0.5 * tint) + np.array([90, 160, 90]) * 0.5 * tint).astype(np.uint8)
    gx, gy = grid
    counts = np.zeros((gy, gx), int)
    for c, colour in zip(corners, colours, strict=True):
        cv2.polylines(canvas, [np.round(_outline(c, inner_corners)).astype(np.int32)], True,
                      colour, 1, cv2.LINE_AA)
        for x, y in c:
            cv2.circle(canvas, (int(round(x)), int(round(y))), 2, colour, -1, cv2.LINE_AA)
            counts[min(int(y * gy / h), gy - 1), min(int(x * gx / w), gx - 1)] += 1
    for i in range(1, gx):
        cv2.line(canvas, (i * w // gx, 0), (i * w // gx, h), _GREY, 1)
    for j in range(1, gy):
        cv2.line(canvas, (0, j * h // gy), (w, j * h // gy), _GREY, 1)
    for j in range(gy):
        for i in range(gx):
            if counts[j, i] == 0:
                x0, y0 = i * w // gx, j * h // gy
                cv2.rectangle(canvas, (x0 + 3, y0 + 3), (x0 + w // gx - 3, y0 + h // gy - 3),
                              _RED, 2)
                _text(canvas, "no corners", (x0 + 10, y0 + h // gy // 2), colour=_RED)
    frac = coverage_fraction(corners, inner_corners, image_size_px)
    canvas[:30] = (canvas[:30] * 0.3).astype(np.uint8)
    _text(canvas, f"{camera}: {len(corners)} views, boards cover {frac:.0%} of the image",
          (10, 21), scale=0.6, outline=False)
    return canvas


# ---------------------------------------------------------------------------- per-view error


def _vertical_text(text: str, colour: tuple[int, int, int], scale: float = 0.45) -> np.ndarray:
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    img = np.full((th + base + 4, tw + 4, 3), 255, np.uint8)
    cv2.putText(img, text, (2, th + 2), _FONT, scale, colour, 1, cv2.LINE_AA)
    return cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE)


def draw_per_view_error(result: CalibrationResult, *, drop_factor: float,
                        drop_min_px: float) -> np.ndarray:
    """Bar chart of each view pair's RMS reprojection error (left and right bars).

    Used views in blue/orange, dropped views in red with their names in red, skipped views
    (board not found) as a grey 'n/a'. Dashed lines: the median of the used views and the
    drop limit max(drop_factor x median, drop_min_px).
    """
    views = result.views
    n = len(views)
    slot = 34
    left_m, right_m, top_m, bottom_m = 70, 20, 50, 70
    plot_w = max(n * slot, 480)
    plot_h = 300
    W, H = left_m + plot_w + right_m, top_m + plot_h + bottom_m
    img = np.full((H, W, 3), 255, np.uint8)
    values = [v for view in views for v in (view.rms_left_px, view.rms_right_px)
              if math.isfinite(v)]
    used = [max(v.rms_left_px, v.rms_right_px) for v in views if v.status == USED]
    median = float(np.median(used)) if used else math.nan
    limit = max(drop_factor * median, drop_min_px) if used else math.nan
    y_max = max(values + [limit if math.isfinite(limit) else 0.0, 1e-3]) * 1.15
    step = _nice_step(y_max / 5)

    def y_of(v: float) -> int:
        return int(round(top_m + plot_h - v / y_max * plot_h))

    for k in range(int(y_max / step) + 1):
        v = k * step
        y = y_of(v)
        cv2.line(img, (left_m, y), (left_m + plot_w, y), (225, 225, 225), 1)
        cv2.putText(img, f"{v:.2g}", (8, y + 4), _FONT, 0.4, _DARK, 1, cv2.LINE_AA)
    cv2.line(img, (left_m, top_m), (left_m, top_m + plot_h), _DARK, 1)
    cv2.line(img, (left_m, top_m + plot_h), (left_m + plot_w, top_m + plot_h), _DARK, 1)
    pitch = plot_w / max(n, 1)
    bar = max(int(pitch * 0.35), 3)
    for i, view in enumerate(views):
        x0 = int(left_m + i * pitch + pitch / 2)
        for value, dx, colour in ((view.rms_left_px, -bar, _BLUE),
                                  (view.rms_right_px, 0, _ORANGE)):
            if not math.isfinite(value):
                continue
            colour = _RED if view.status == DROPPED else colour
            cv2.rectangle(img, (x0 + dx, y_of(value)), (x0 + dx + bar - 1, top_m + plot_h),
                          colour, -1)
        if view.status == SKIPPED:
            cv2.putText(img, "n/a", (x0 - 11, top_m + plot_h - 6), _FONT, 0.35, _GREY, 1,
                        cv2.LINE_AA)
        if view.status == DROPPED:
            cv2.putText(img, "x", (x0 - 5, y_of(max(view.rms_left_px if math.isfinite(
                view.rms_left_px) else 0, view.rms_right_px if math.isfinite(
                view.rms_right_px) else 0)) - 5), _FONT, 0.5, _RED, 2, cv2.LINE_AA)
        label = _vertical_text(view.name, _STATUS_COLOUR[view.status])
        lh, lw = label.shape[:2]
        lh = min(lh, bottom_m - 8)
        xl = max(0, min(W - lw, x0 - lw // 2))
        img[top_m + plot_h + 4: top_m + plot_h + 4 + lh, xl:xl + lw] = np.minimum(
            img[top_m + plot_h + 4: top_m + plot_h + 4 + lh, xl:xl + lw], label[-lh:])
    for value, colour, name in ((median, _DARK, "median"), (limit, _RED, "drop limit")):
        if math.isfinite(value) and value <= y_max:
            y = y_of(value)
            for x in range(left_m, left_m + plot_w, 12):
                cv2.line(img, (x, y), (min(x + 6, left_m + plot_w), y), colour, 1)
            cv2.putText(img, f"{name} {value:.3g} px", (left_m + plot_w - 150, y - 4), _FONT,
                        0.4, colour, 1, cv2.LINE_AA)
    cv2.putText(img, "RMS reprojection error per view pair (px)", (left_m, 20), _FONT, 0.55,
                _DARK, 1, cv2.LINE_AA)
    x = left_m
    for colour, name in ((_BLUE, "left"), (_ORANGE, "right"), (_RED, "dropped"),
                         (_GREY, "n/a = board not found")):
        cv2.rectangle(img, (x, 30), (x + 10, 40), colour, -1)
        cv2.putText(img, name, (x + 14, 40), _FONT, 0.4, _DARK, 1, cv2.LINE_AA)
        x += 24 + cv2.getTextSize(name, _FONT, 0.4, 1)[0][0]
    return img


def _nice_step(raw: float) -> float:
    exp = math.floor(math.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if m * 10 ** exp >= raw:
            return m * 10 ** exp
    return 10 ** (exp + 1)  # pragma: no cover


# ---------------------------------------------------------------------------- one view


def draw_view(name: str, left_image: np.ndarray, right_image: np.ndarray, left: Detection,
              right: Detection, board: Board, status: str, reason: str, rms_left_px: float,
              rms_right_px: float) -> np.ndarray:
    """Both images of one view pair side by side with the detected corners and the outcome."""
    halves = []
    for cam, image, det, rms in (("left", left_image, left, rms_left_px),
                                 ("right", right_image, right, rms_right_px)):
        img = _bgr(image)
        if det.found:
            cv2.drawChessboardCorners(img, board.inner_corners,
                                      det.corners_px.reshape(-1, 1, 2).astype(np.float32), True)
            cv2.circle(img, tuple(int(round(v)) for v in det.corners_px[0]), 8, _WHITE, 2,
                       cv2.LINE_AA)
            detail = f"{det.detector}" + (f", RMS {rms:.3f} px" if math.isfinite(rms) else "")
        else:
            detail = f"no {board.label} board found"
        _text(img, f"{cam}: {detail}", (10, img.shape[0] - 12),
              colour=_WHITE if det.found else _RED)
        halves.append(img)
    h = max(a.shape[0] for a in halves)
    halves = [np.pad(a, ((0, h - a.shape[0]), (0, 0), (0, 0))) for a in halves]
    out = np.hstack([halves[0], np.full((h, 4, 3), 255, np.uint8), halves[1]])
    banner = np.full((30, out.shape[1], 3), 255, np.uint8)
    line = f"{name}: {status}" + (f" - {reason}" if reason else "")
    cv2.putText(banner, line, (8, 21), _FONT, 0.55, _STATUS_COLOUR[status], 1, cv2.LINE_AA)
    return np.vstack([banner, out])


# ---------------------------------------------------------------------------- text


def summary_table(result: CalibrationResult, where: str) -> str:
    """The stdout summary: views per camera, RMS, epipolar error, scale, baseline, focals."""
    rig, unit = result.rig, result.board.length_unit
    n = len(result.views)
    used = len(result.used_names)
    dropped = sum(v.status == DROPPED for v in result.views)
    skipped = sum(v.status == SKIPPED for v in result.views)
    s = result.scale
    rows = [
        ("", "left", "right", "stereo"),
        ("views found", f"{result.found_left}/{n}", f"{result.found_right}/{n}",
         f"{n - skipped}/{n} pairs"),
        ("views used", f"{used}", f"{used}", f"{used}"),
        ("views dropped", f"{result.dropped_left}", f"{result.dropped_right}", f"{dropped}"),
        ("RMS reproj. (px)", f"{result.left.rms_px:.3f}", f"{result.right.rms_px:.3f}",
         f"{rig.rms_px:.3f}"),
        ("fx, fy (px)", f"{rig.K_left[0, 0]:.1f}, {rig.K_left[1, 1]:.1f}",
         f"{rig.K_right[0, 0]:.1f}, {rig.K_right[1, 1]:.1f}", ""),
        ("cx, cy (px)", f"{rig.K_left[0, 2]:.1f}, {rig.K_left[1, 2]:.1f}",
         f"{rig.K_right[0, 2]:.1f}, {rig.K_right[1, 2]:.1f}", ""),
        ("k1, k2", f"{rig.dist_left[0]:+.3f}, {rig.dist_left[1]:+.3f}",
         f"{rig.dist_right[0]:+.3f}, {rig.dist_right[1]:+.3f}",
         "k3 fitted" if result.fit_k3 else "k3 held at 0"),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = [f"calibration of {where}: board {result.board.label}, square "
             f"{result.board.square_mm:g} mm" + (" (lengths in squares)" if unit == "squares"
                                                 else "")]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
              for r in rows]
    o = result.orientation
    more = [
        ("baseline", f"{rig.baseline_mm:.4g} {unit} (rotation "
         f"{math.degrees(rotation_angle(rig.R_right_from_left)):.2f} deg, "
         f"{result.stereo_method.replace('_', ' ')})"),
        ("epipolar error", f"{result.epipolar_error_px:.3f} px (mean over corners, both ways)"),
        ("scale check", f"triangulated squares {s.mean_square_mm:.4g} vs "
         f"{result.board.square_mm:g} {unit}: RMS {s.rms_error_mm:.3g}, bias "
         f"{s.bias_mm:+.3g} ({s.relative_bias:+.2%})"),
        ("orientation", f"boards in front of both cameras: {'yes' if o.boards_in_front else 'NO'};"
         f" right camera right of left: {'yes' if o.right_is_right else 'NO'}"),
    ]
    lines += [f"  {label.ljust(widths[0])}  {text}" for label, text in more]
    for v in result.views:
        if v.status != USED:
            lines.append(f"  {v.status} {v.name}: {v.reason}")
    return "\n".join(lines)
