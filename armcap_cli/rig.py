"""The calibrated stereo rig every later stage uses, and its plain-YAML form (calibration.yaml).

World = the left camera frame (contract). The right camera is x_right = R x_left + T (mm).
`rig_to_dict`/`rig_from_dict` define the keys; `read_rig` is the one loader of the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from armcap_cli import geometry
from armcap_cli.errors import CalibrationError

CAMERAS = ("left", "right")   # the names `StereoRig.camera` knows


def _frozen(a: Any, shape: tuple[int, ...]) -> np.ndarray:
    out = np.array(a, dtype=np.float64).reshape(shape)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class CameraModel:
    """One calibrated camera placed in the world (left-camera) frame."""

    K: np.ndarray                   # (3, 3) float64 intrinsics, px
    dist: np.ndarray                # (5,) float64 k1 k2 p1 p2 k3
    R_cam_from_world: np.ndarray    # (3, 3) float64
    t_cam_from_world_mm: np.ndarray  # (3,) float64

    def project(self, points_world_mm: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> distorted pixels (..., 2); NaN behind the camera."""
        return geometry.project(geometry.to_camera(points_world_mm, self.R_cam_from_world,
                                                   self.t_cam_from_world_mm), self.K, self.dist)

    def ray_direction(self, uv_px: np.ndarray) -> np.ndarray:
        """(3,) world direction (not of unit length) of the viewing ray through the distorted
        pixel `uv_px`; the ray starts at `centre_world_mm`."""
        xy = geometry.undistort_pixels(np.asarray(uv_px, np.float64)[None], self.K, self.dist)[0]
        return self.R_cam_from_world.T @ np.array([xy[0], xy[1], 1.0])

    def depth_mm(self, points_world_mm: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> their depth (...,) along this camera's optical axis, mm."""
        return geometry.to_camera(points_world_mm, self.R_cam_from_world,
                                  self.t_cam_from_world_mm)[..., 2]

    @property
    def centre_world_mm(self) -> np.ndarray:
        return -self.R_cam_from_world.T @ self.t_cam_from_world_mm


@dataclass(frozen=True)
class StereoRig:
    K_left: np.ndarray                # (3, 3) float64
    dist_left: np.ndarray             # (5,) float64
    K_right: np.ndarray               # (3, 3) float64
    dist_right: np.ndarray            # (5,) float64
    R_right_from_left: np.ndarray     # (3, 3) float64
    t_right_from_left_mm: np.ndarray  # (3,) float64
    image_size_px: tuple[int, int]    # (width, height)
    rms_px: float = math.nan          # stereo RMS reprojection error; NaN for a true rig

    def __post_init__(self) -> None:
        for name, shape in (("K_left", (3, 3)), ("dist_left", (5,)), ("K_right", (3, 3)),
                            ("dist_right", (5,)), ("R_right_from_left", (3, 3)),
                            ("t_right_from_left_mm", (3,))):
            object.__setattr__(self, name, _frozen(getattr(self, name), shape))
        object.__setattr__(self, "image_size_px", tuple(int(v) for v in self.image_size_px))

    def camera(self, name: str) -> CameraModel:
        """The left or right camera as a `CameraModel` in the world (left) frame."""
        if name == "left":
            return CameraModel(self.K_left, self.dist_left, np.eye(3), np.zeros(3))
        if name == "right":
            return CameraModel(self.K_right, self.dist_right, self.R_right_from_left,
                               self.t_right_from_left_mm)
        raise ValueError(f"camera must be 'left' or 'right', not {name!r}")

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.t_right_from_left_mm))

    def project(self, points_world_mm: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> pixels (2, ..., 2) in (left, right)."""
        return np.stack([self.camera(c).project(points_world_mm) for c in ("left", "right")])


def essential_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """E = [t]x R for x_right = R x_left + t."""
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    return tx @ R


def fundamental_matrix(rig: StereoRig) -> np.ndarray:
    """F with x_right^T F x_left = 0 in (undistorted) pixels, scaled to |F| = 1."""
    E = essential_matrix(rig.R_right_from_left, rig.t_right_from_left_mm)
    F = np.linalg.inv(rig.K_right).T @ E @ np.linalg.inv(rig.K_left)
    return F / np.linalg.norm(F)


def _list(a: np.ndarray) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def rig_to_dict(rig: StereoRig) -> dict[str, Any]:
    """The core keys of calibration.yaml for a rig (calibration adds its report keys)."""
    E = essential_matrix(rig.R_right_from_left, rig.t_right_from_left_mm)
    return {
        "units": "lengths in mm (T_mm, baseline_mm, board square_mm); image coordinates in px",
        "image_size_px": list(rig.image_size_px),
        "left": {"K": _list(rig.K_left), "dist": _list(rig.dist_left)},
        "right": {"K": _list(rig.K_right), "dist": _list(rig.dist_right)},
        "stereo": {
            "R": _list(rig.R_right_from_left),
            "T_mm": _list(rig.t_right_from_left_mm),
            "E": _list(E),
            "F": _list(fundamental_matrix(rig)),
            "rms_px": None if math.isnan(rig.rms_px) else float(rig.rms_px),
            "baseline_mm": rig.baseline_mm,
        },
    }


def rig_from_dict(data: dict[str, Any], source: str = "calibration.yaml") -> StereoRig:
    """Build a `StereoRig` from the calibration.yaml mapping; errors name the key."""
    def get(path: str) -> Any:
        node: Any = data
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                raise CalibrationError(f"{source}: missing key {path}")
            node = node[part]
        return node

    def array(path: str, shape: tuple[int, ...]) -> np.ndarray:
        try:
            a = np.array(get(path), dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationError(f"{source}: {path} must be numbers") from None
        if a.size != int(np.prod(shape)) or not np.all(np.isfinite(a)):
            raise CalibrationError(f"{source}: {path} must be {shape} finite numbers")
        return a.reshape(shape)

    size = array("image_size_px", (2,))
    arrays = (array("left.K", (3, 3)), array("left.dist", (5,)), array("right.K", (3, 3)),
              array("right.dist", (5,)), array("stereo.R", (3, 3)), array("stereo.T_mm", (3,)))
    # Read after the arrays: by then `stereo` is known to be a mapping.
    rms = data["stereo"].get("rms_px")
    if rms is not None and (isinstance(rms, bool) or not isinstance(rms, int | float)):
        raise CalibrationError(f"{source}: stereo.rms_px must be a number or null, got {rms!r}")
    return StereoRig(*arrays, (int(size[0]), int(size[1])),
                     math.nan if rms is None else float(rms))


def read_rig(path: Path) -> StereoRig:
    """Load calibration.yaml (or truth/cameras.yaml) into a `StereoRig`."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"{path}: not found; run `armcap calibrate` first") from None
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: must hold a mapping")
    return rig_from_dict(data, str(path))


def dump_yaml(data: dict[str, Any]) -> str:
    """YAML with matrices as nested flow lists, readable by any YAML library."""
    class _Dumper(yaml.SafeDumper):
        pass

    def represent_list(dumper: yaml.SafeDumper, value: list) -> yaml.Node:
        flow = all(not isinstance(v, dict) for v in value) and len(value) <= 16
        return dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=flow)

    _Dumper.add_representer(list, represent_list)
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=100)
