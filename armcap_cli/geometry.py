"""Camera geometry in pure numpy: lens distortion, projection, rays, triangulation, rotations.

Distortion is OpenCV's five-coefficient model (k1, k2, p1, p2, k3) so that rigs calibrated by
OpenCV and rigs rendered by `armcap synth` mean the same thing. Points are millimetres, pixels px.
"""

from __future__ import annotations

import numpy as np

# Body frame of the contract: X = camera +x (subject's left), Y = camera -z (towards the camera),
# Z = camera -y (up). Mirrored (det = -1), and its own inverse.
R_BODY_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
R_BODY_FROM_CAM.setflags(write=False)
R_CAM_FROM_BODY = R_BODY_FROM_CAM
UP_CAM = np.array([0.0, -1.0, 0.0])  # the body's up axis (Z) in camera coordinates
UP_CAM.setflags(write=False)


def cam_to_body(p_cam: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from camera axes to body axes."""
    return np.asarray(p_cam, dtype=np.float64) @ R_BODY_FROM_CAM.T


def body_to_cam(p_body: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from body axes to camera axes."""
    return np.asarray(p_body, dtype=np.float64) @ R_CAM_FROM_BODY.T


# ---------------------------------------------------------------------------- rotations


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Turns +Z towards +X by `a`."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Turns +X towards +Y by `a`."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rodrigues_to_matrix(rvec: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) (axis times angle, rad) -> rotation matrix (3, 3)."""
    rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
    angle = float(np.linalg.norm(rvec))
    if angle < 1e-15:
        return np.eye(3)
    k = rvec / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def _angle_and_axis_part(R: np.ndarray) -> tuple[float, np.ndarray]:
    """The rotation angle (rad) of R and w = vee(R - R^T) = 2 sin(angle) axis."""
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    # atan2 of sine and cosine: arccos of the trace alone loses half the digits near 0 and pi.
    return float(np.arctan2(np.linalg.norm(w) / 2.0, (np.trace(R) - 1.0) / 2.0)), w


def matrix_to_rodrigues(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> rotation vector (3,), angle in [0, pi]."""
    R = np.asarray(R, dtype=np.float64)
    angle, w = _angle_and_axis_part(R)
    if angle < np.pi / 2:
        n = float(np.linalg.norm(w))
        return np.zeros(3) if n == 0.0 else w / n * angle
    # Past a quarter turn read the axis off the symmetric part, (R + R^T)/2 - cos(a) I =
    # (1 - cos a) k k^T, which stays well conditioned up to a half turn; w only gives the sign.
    S = (R + R.T) / 2.0 - np.cos(angle) * np.eye(3)
    i = int(np.argmax(np.diag(S)))
    axis = S[i] / np.linalg.norm(S[i])
    if axis @ w < 0.0:
        axis = -axis
    return axis * angle


def rotation_angle(R: np.ndarray) -> float:
    """The angle (rad) of a rotation matrix."""
    return _angle_and_axis_part(np.asarray(R, dtype=np.float64))[0]


# ---------------------------------------------------------------------------- distortion


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's radial + tangential distortion to normalised coordinates (..., 2)."""
    k1, k2, p1, p2, k3 = _five(dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, *, iterations: int = 40
                         ) -> np.ndarray:
    """Invert `distort_normalized` by Newton's method on (..., 2) distorted coordinates."""
    xy_d = np.asarray(xy_d, dtype=np.float64)
    if not np.any(_five(dist)):
        return xy_d.copy()
    xy = xy_d.copy()
    eps = 1e-7
    for _ in range(iterations):
        f = distort_normalized(xy, dist) - xy_d
        # Numerical Jacobian of the 2-D map: cheap and exact enough at this step size.
        jx = (distort_normalized(xy + [eps, 0.0], dist) - distort_normalized(xy, dist)) / eps
        jy = (distort_normalized(xy + [0.0, eps], dist) - distort_normalized(xy, dist)) / eps
        a, c = jx[..., 0], jx[..., 1]
        b, d = jy[..., 0], jy[..., 1]
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        dx = (d * f[..., 0] - b * f[..., 1]) / det
        dy = (-c * f[..., 0] + a * f[..., 1]) / det
        xy = xy - np.stack([dx, dy], axis=-1)
        # NaN marks "not observed" and passes through; nanmax would warn on all-NaN or empty input.
        err = np.abs(f)[np.isfinite(f)]
        if err.size == 0 or err.max() < 1e-13:
            break
    return xy


def _five(dist: np.ndarray) -> np.ndarray:
    d = np.zeros(5)
    flat = np.asarray(dist, dtype=np.float64).ravel()
    d[: min(5, flat.size)] = flat[:5]
    return d


# ---------------------------------------------------------------------------- projection


def to_camera(points_world_mm: np.ndarray, R_cam_from_world: np.ndarray,
              t_cam_from_world_mm: np.ndarray) -> np.ndarray:
    """World points (..., 3) into a camera frame: x_cam = R x_world + t."""
    return np.asarray(points_world_mm, dtype=np.float64) @ np.asarray(R_cam_from_world).T \
        + np.asarray(t_cam_from_world_mm, dtype=np.float64).reshape(3)


def project(points_cam_mm: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) -> distorted pixels (..., 2); NaN for points not in front."""
    p = np.asarray(points_cam_mm, dtype=np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = p[..., :2] / z[..., None]
    xy = np.where((z > 1e-9)[..., None], xy, np.nan)
    xy_d = distort_normalized(xy, dist)
    return normalized_to_pixels(xy_d, K)


def normalized_to_pixels(xy: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (..., 2) -> pixels with intrinsics K (3, 3)."""
    K = np.asarray(K, dtype=np.float64)
    u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
    v = K[1, 1] * xy[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def pixels_to_normalized(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) -> normalised coordinates (still distorted) with intrinsics K."""
    K = np.asarray(K, dtype=np.float64)
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def undistort_pixels(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Distorted pixels (..., 2) -> ideal normalised coordinates (..., 2)."""
    return undistort_normalized(pixels_to_normalized(np.asarray(uv, dtype=np.float64), K), dist)


def pixel_rays(K: np.ndarray, dist: np.ndarray, image_size_px: tuple[int, int], *,
               offsets: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Ray directions (H, W, 3), z = 1, through every pixel centre of a distorted camera.

    `offsets` shifts the sample point inside each pixel (for supersampling), in px.
    """
    w, h = image_size_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float64) + offsets[0],
                       np.arange(h, dtype=np.float64) + offsets[1])
    xy = undistort_pixels(np.stack([u, v], axis=-1), K, dist)
    return np.concatenate([xy, np.ones((h, w, 1))], axis=-1)


# ---------------------------------------------------------------------------- triangulation


def projection_matrix(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """P = K [R | t] (3, 4)."""
    return np.asarray(K, dtype=np.float64) @ np.hstack([np.asarray(R, dtype=np.float64),
                                                        np.asarray(t, dtype=np.float64
                                                                   ).reshape(3, 1)])


def triangulate_linear(xy_left: np.ndarray, xy_right: np.ndarray, R_right_from_left: np.ndarray,
                       t_right_from_left_mm: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of ideal normalised coords (N, 2) -> left-frame points (N, 3).

    Works in normalised coordinates (P = [R | t]) so the system is well conditioned.
    """
    xy_left = np.atleast_2d(np.asarray(xy_left, dtype=np.float64))
    xy_right = np.atleast_2d(np.asarray(xy_right, dtype=np.float64))
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([np.asarray(R_right_from_left, dtype=np.float64),
                    np.asarray(t_right_from_left_mm, dtype=np.float64).reshape(3, 1)])
    A = np.stack([
        xy_left[:, 0:1] * P1[2] - P1[0],
        xy_left[:, 1:2] * P1[2] - P1[1],
        xy_right[:, 0:1] * P2[2] - P2[0],
        xy_right[:, 1:2] * P2[2] - P2[1],
    ], axis=1)  # (N, 4, 4)
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return X[:, :3] / X[:, 3:4]
