"""Face memory: whether the two views' face areas agree with one face, how far an area is off its
usual size, which view's face is not whole, and where the face's skin lay when it was."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from armcap_cli.arrays import frozen
from armcap_cli.rig import CAMERAS, StereoRig


@dataclass(frozen=True)
class FaceShape:
    """Where a whole face's skin lay in one view: a mask placed relative to the projected head
    point, so that it moves with the head."""

    mask: np.ndarray        # (h, w) bool
    offset_px: np.ndarray   # (2,) int64: the mask's top-left corner minus the head point

    def __post_init__(self) -> None:
        object.__setattr__(self, "mask", frozen(self.mask))
        object.__setattr__(self, "offset_px", frozen(np.asarray(self.offset_px, np.int64)))


def face_shape(xs: np.ndarray, ys: np.ndarray, anchor_px: np.ndarray) -> FaceShape:
    """The `FaceShape` of a face's pixels (xs, ys) with the head point at `anchor_px`."""
    x0, y0 = int(xs.min()), int(ys.min())
    mask = np.zeros((int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1), bool)
    mask[ys - y0, xs - x0] = True
    a = np.round(np.asarray(anchor_px, float)).astype(np.int64)
    return FaceShape(mask, np.array([x0, y0]) - a)


def face_shape_mask(shape: FaceShape, anchor_px: np.ndarray, image_size_px: tuple[int, int],
                    *, margin_px: int) -> np.ndarray:
    """(H, W) bool: `shape` placed at the head point `anchor_px`, grown by `margin_px`."""
    w_img, h_img = image_size_px
    out = np.zeros((h_img, w_img), bool)
    if not np.all(np.isfinite(anchor_px)):
        return out
    m = margin_px
    grown = cv2.dilate(np.pad(shape.mask, m).astype(np.uint8),
                       cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1)))
    x0, y0 = np.round(np.asarray(anchor_px, float)).astype(np.int64) + shape.offset_px - m
    h, w = grown.shape
    gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x0 + w, w_img), min(y0 + h, h_img)
    if gx1 > gx0 and gy1 > gy0:
        out[gy0:gy1, gx0:gx1] = grown[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] > 0
    return out


# An area history is usable from this many areas on.
_AREA_MIN_HISTORY = 3


def view_scales(head_mm: np.ndarray, rig: StereoRig) -> np.ndarray:
    """(2, 2) per camera (left, right) how many px a millimetre at `head_mm` spans across and
    down: fx / depth and fy / depth."""
    out = []
    for cam in CAMERAS:
        camera = rig.camera(cam)
        z = max(float(camera.depth_mm(head_mm)), 1.0)
        out.append((camera.K[0, 0] / z, camera.K[1, 1] / z))
    return np.array(out)


def area_ratio(area_left_px: float, area_right_px: float, head_mm: np.ndarray,
               rig: StereoRig) -> float:
    """log of the left face's area over the right's, each as its camera would see a face at
    `head_mm` (proportional to fx * fy / depth^2): 0 for one whole face in both views."""
    scale = np.prod(view_scales(head_mm, rig), axis=1)
    return float(np.log((area_left_px / area_right_px) / (scale[0] / scale[1])))


def face_share(area_left_px: float, area_right_px: float, head_mm: np.ndarray,
               rig: StereoRig, front_mm2: float) -> float:
    """How much of a head's front (`front_mm2`, in mm^2) a face pair's skin covers at `head_mm`:
    each view's area in mm^2 there, their geometric mean over `front_mm2`. Of the head
    cylinder's front (2 x its x-radius x its height), whole faces cover 0.55-1.0 and hands
    0.13-0.39 (`segment.min_face_share`)."""
    scale = np.prod(view_scales(head_mm, rig), axis=1)   # px per mm^2, per view
    return float(np.sqrt(area_left_px / scale[0] * area_right_px / scale[1]) / front_mm2)


def faces_agree(area_left_px: float, area_right_px: float, head_mm: np.ndarray,
                rig: StereoRig, *, tolerance: float) -> bool:
    """Do the two views' face areas agree with one face at `head_mm`? A face half hidden by the
    arm, or merged with the hand, in one view breaks `area_ratio` by more than `tolerance` (a
    fraction)."""
    return bool(abs(area_ratio(area_left_px, area_right_px, head_mm, rig))
                <= np.log1p(tolerance))


def point_on_ray_near(camera, uv_px: np.ndarray, near_mm: np.ndarray) -> np.ndarray:
    """(3,) the point of the viewing ray of pixel `uv_px` (distorted) closest to `near_mm`."""
    d = camera.ray_direction(uv_px)
    o = camera.centre_world_mm
    return o + d * float(np.dot(near_mm - o, d) / np.dot(d, d))


def off_usual(area_px: float, history: tuple[float, ...]) -> float | None:
    """|log(area / median of `history`)|: how far an area is off its usual size; None while
    `history` is shorter than `_AREA_MIN_HISTORY`."""
    if len(history) < _AREA_MIN_HISTORY:
        return None
    return abs(float(np.log(area_px / float(np.median(history)))))


def one_view_face(areas_px: tuple[float, float], history: tuple[tuple[float, ...], ...],
                  *, tolerance: float) -> int | None:
    """Which view's face is not whole (0 left, 1 right), or None: the one whose area is off its
    own recent median by more than half `tolerance` (and twice as much as the other's) while
    the other's is within half of it."""
    dev = [off_usual(a, h) for a, h in zip(areas_px, history, strict=True)]
    if None in dev:
        return None
    for c in (0, 1):
        if dev[c] > np.log1p(tolerance / 2) and dev[1 - c] <= np.log1p(tolerance / 2) \
                and dev[c] > 2 * dev[1 - c]:
            return c
    return None


def face_hidden_more(areas_px: tuple[float, float], history: tuple[tuple[float, ...], ...],
                     *, tolerance: float) -> int | None:
    """Of two faces both may be off their usual areas, the view (0 left, 1 right) whose face is
    off its own recent median by more than `tolerance` (a fraction) and by over twice as much
    as the other's; None otherwise, and while a history is shorter than `_AREA_MIN_HISTORY`."""
    dev = [off_usual(a, h) for a, h in zip(areas_px, history, strict=True)]
    if None in dev:
        return None
    for c in (0, 1):
        if dev[c] > np.log1p(tolerance) and dev[c] > 2 * dev[1 - c]:
            return c
    return None


def faces_off_usual(areas_px: tuple[float, float], history: tuple[tuple[float, ...], ...],
                    *, tolerance: float) -> bool:
    """Is either view's face area off its own recent median by more than `tolerance` (a
    fraction)? False while a history is shorter than `_AREA_MIN_HISTORY`."""
    dev = [off_usual(a, h) for a, h in zip(areas_px, history, strict=True)]
    return None not in dev and max(dev) > np.log1p(tolerance)
