"""Render a `Scene` into camera images: ray casting per pixel, then a camera's imperfections.

Each image is traced through the distorted pinhole model of its camera, shaded (Lambert, one
light), z-buffered, then blurred (lens), vignetted, given the camera's colour response and the
frame's brightness flicker, and sensor noise. Labels say which part each pixel shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from armcap_cli import geometry, raycast
from armcap_cli.raycast import Hit
from armcap_cli.synth_scene import Scene

# Pixel labels.
WALL, TORSO, NECK, HAIR, FACE, FEATURE, UPPER, FORE, WRIST, HAND, RIGHT_ARM, RIGHT_HAND, BOARD = \
    range(13)
SKIN_LABELS = (FACE, WRIST, HAND, RIGHT_HAND)


@dataclass(frozen=True)
class CameraRays:
    origin: np.ndarray    # (3,) camera centre, world
    dirs: np.ndarray      # (H*W, 3) world directions (camera z = 1)
    shape: tuple[int, int]
    image_size_px: tuple[int, int]
    footprint: np.ndarray  # (H*W,) ray spread per pixel at unit depth (for anti-aliasing)


def camera_rays(scene: Scene, camera: str) -> CameraRays:
    cam = scene.rig.camera(camera)
    w, h = scene.rig.image_size_px
    rays_cam = geometry.pixel_rays(cam.K, cam.dist, (w, h)).reshape(-1, 3)
    R_world_from_cam = cam.R_cam_from_world.T
    dirs = rays_cam @ R_world_from_cam.T
    # Distance between neighbouring rays at unit depth, for the board's box filter.
    step = np.linalg.norm(np.gradient(rays_cam.reshape(h, w, 3)[..., :2], axis=1), axis=-1)
    return CameraRays(cam.centre_world_mm, dirs, (h, w), (w, h), step.ravel())


class _Frame:
    """Depth, colour and label buffers; primitives are composited by nearest hit."""

    def __init__(self, n: int) -> None:
        self.depth = np.full(n, np.inf)
        self.colour = np.zeros((n, 3), np.float32)
        self.label = np.zeros(n, np.uint8)

    def put(self, idx: np.ndarray, hit: Hit, colour: np.ndarray, label: np.ndarray | int) -> None:
        closer = hit.t < self.depth[idx]
        sel = idx[closer]
        self.depth[sel] = hit.t[closer]
        self.colour[sel] = colour[closer]
        self.label[sel] = label if np.isscalar(label) else np.asarray(label)[closer]


def _bbox_indices(rays: CameraRays, scene: Scene, camera: str, points: np.ndarray,
                  margin_px: float) -> np.ndarray:
    """Indices of the rays whose pixels fall in the projected box of `points` (M, 3)."""
    h, w = rays.shape
    uv = scene.rig.camera(camera).project(points)
    if not np.all(np.isfinite(uv)):
        return np.arange(h * w)
    u0, v0 = np.floor(uv.min(axis=0) - margin_px).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0) + margin_px).astype(int)
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, w - 1), min(v1, h - 1)
    if u0 > u1 or v0 > v1:
        return np.zeros(0, int)
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    return (vv * w + uu).ravel()


def _box_corners(centre: np.ndarray, half: np.ndarray, R: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return centre + (signs * half) @ R.T


def _segment_box(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    return np.concatenate([_box_corners(a, np.full(3, r), np.eye(3)),
                           _box_corners(b, np.full(3, r), np.eye(3))])


def _shade(scene: Scene, hit: Hit, albedo: np.ndarray) -> np.ndarray:
    lk = scene.looks
    return albedo * raycast.lambert(hit.normal, lk.light_dir, ambient=lk.ambient,
                                    diffuse=lk.diffuse)[:, None]


def _draw_wall(scene: Scene, rays: CameraRays, frame: _Frame, idx: np.ndarray) -> None:
    lk = scene.looks
    d = rays.dirs[idx]
    hit = raycast.hit_plane(rays.origin, d, np.array([0.0, 0.0, scene.wall_z_mm]),
                            np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    # Wall coordinates (u, v) = world (x, -y)... keep world (x, y) for the decals.
    xy = np.stack([hit.uv_mm[:, 0], -hit.uv_mm[:, 1]], axis=-1)
    albedo = raycast.sample_texture(lk.wall_texture, xy, lk.wall_mm_per_texel)
    for decal in lk.decals:
        rel = (xy - decal.centre_mm) / (np.asarray(decal.size_mm) / 2)
        inside = (np.abs(rel) <= 1).all(axis=1) if decal.shape == "rect" else \
            (rel**2).sum(axis=1) <= 1
        if inside.any():
            texture = raycast.sample_texture(lk.wall_texture, xy[inside] * 3.1, 2.0)
            mod = 1.0 + decal.texture_amp * (texture / texture.mean() - 1.0) * 4.0
            albedo[inside] = np.asarray(decal.colour_bgr, np.float32) * mod
    # The wall is lit more softly than the subject, brighter towards the top.
    gradient = 1.0 - 0.15 * np.clip(xy[:, 1] / 1500.0, -1.0, 1.0)
    frame.put(idx, hit, albedo * (0.85 * gradient)[:, None], WALL)


def _fabric(scene: Scene, hit: Hit) -> np.ndarray:
    return raycast.sample_texture(scene.looks.shirt_texture, hit.uv_mm,
                                  scene.looks.shirt_mm_per_texel)


def _skin(scene: Scene, hit: Hit) -> np.ndarray:
    lk = scene.looks
    mod = raycast.sample_texture(lk.skin_texture, hit.uv_mm, 1.5)
    return (lk.skin_bgr[None, :] * mod).astype(np.float32)


def _draw_head(scene: Scene, k: int, rays: CameraRays, frame: _Frame, camera: str,
               face_only: bool = False) -> None:
    b = scene.body
    R = scene.R_world_from_body
    centre = scene.to_world(k, b.head_centre)
    half = np.array([b.head_radii[0], b.head_height / 2, b.head_radii[1]])
    idx = _bbox_indices(rays, scene, camera, _box_corners(centre, half, R), 3)
    if idx.size == 0:
        return
    hit = raycast.hit_elliptic_cylinder(rays.origin, rays.dirs[idx], centre, b.head_radii,
                                        b.head_height, R)
    arc, y = hit.uv_mm[:, 0], hit.uv_mm[:, 1]
    r_mean = 0.5 * sum(b.head_radii)
    azimuth = arc / r_mean
    face = (hit.part == 0) & (np.abs(azimuth) < np.radians(68)) & (y > -b.head_height / 2 + 38)
    face |= hit.part == 2  # under the chin
    # Eyes and mouth: dark or red features that a skin threshold leaves out.
    eye_y = -b.head_height / 2 + 38 + 0.22 * b.head_height
    eyes = face & (np.abs(y - eye_y) < 7) & (np.abs(np.abs(arc) - 0.33 * r_mean) < 12)
    brows = face & (np.abs(y - eye_y + 16) < 3.5) & (np.abs(np.abs(arc) - 0.33 * r_mean) < 16)
    mouth = face & (np.abs(y - (eye_y + 0.42 * b.head_height * 0.9)) < 5) & (np.abs(arc) < 22)
    features = eyes | brows | mouth
    label = np.where(face & ~features, FACE, np.where(features, FEATURE, HAIR)).astype(np.uint8)
    if face_only:
        hit = Hit(np.where(label == FACE, hit.t, np.inf), hit.normal, hit.uv_mm, hit.part)
    albedo = np.where((label == FACE)[:, None], _skin(scene, hit),
                      np.broadcast_to(scene.looks.hair_bgr.astype(np.float32), (len(idx), 3)))
    albedo = np.where(eyes[:, None] | brows[:, None], np.float32(0.25) * scene.looks.hair_bgr,
                      albedo)
    albedo = np.where(mouth[:, None], (scene.looks.skin_bgr * [0.75, 0.7, 1.0]).astype(
        np.float32), albedo)
    frame.put(idx, hit, _shade(scene, hit, albedo.astype(np.float32)), label)


def _draw_torso(scene: Scene, k: int, rays: CameraRays, frame: _Frame, camera: str) -> None:
    b = scene.body
    R = scene.R_world_from_body
    centre = scene.to_world(k, b.torso_centre)
    half = np.array([b.torso_radii[0], b.torso_height / 2, b.torso_radii[1]])
    idx = _bbox_indices(rays, scene, camera, _box_corners(centre, half, R), 3)
    if idx.size:
        hit = raycast.hit_elliptic_cylinder(rays.origin, rays.dirs[idx], centre, b.torso_radii,
                                            b.torso_height, R)
        frame.put(idx, hit, _shade(scene, hit, _fabric(scene, hit)), TORSO)
    # Neck / collar between head and torso, in the shirt's colour (a high collar).
    top = scene.to_world(k, b.head_centre + [0, b.head_height / 2 - 10, 0])
    bottom = scene.to_world(k, b.torso_centre - [0, b.torso_height / 2 - 10, 0])
    _draw_capsule(scene, rays, frame, camera, top, bottom, b.neck_radius, NECK, fabric=True)


def _draw_capsule(scene: Scene, rays: CameraRays, frame: _Frame, camera: str, a: np.ndarray,
                  b: np.ndarray, radius: float, label: int, *, fabric: bool) -> None:
    idx = _bbox_indices(rays, scene, camera, _segment_box(a, b, radius), 3)
    if idx.size == 0:
        return
    hit = raycast.hit_capsule(rays.origin, rays.dirs[idx], a, b, radius)
    albedo = _fabric(scene, hit) if fabric else _skin(scene, hit)
    frame.put(idx, hit, _shade(scene, hit, albedo), label)


def _hand_frame(f: np.ndarray, roll_rad: float) -> np.ndarray:
    """Hand axes (3, 3), columns: length along the forearm `f`, width, thickness."""
    ref = np.array([0.0, 0.0, -1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    w = np.cross(f, ref)
    w /= np.linalg.norm(w)
    w = np.cos(roll_rad) * w + np.sin(roll_rad) * np.cross(f, w)
    return np.stack([f, w, np.cross(f, w)], axis=1)


def _draw_hand(scene: Scene, rays: CameraRays, frame: _Frame, camera: str, H: np.ndarray,
               R_hand: np.ndarray, label: int) -> None:
    radii = scene.body.hand_radii
    idx = _bbox_indices(rays, scene, camera, _box_corners(H, np.asarray(radii), R_hand), 3)
    if idx.size == 0:
        return
    hit = raycast.hit_ellipsoid(rays.origin, rays.dirs[idx], H, radii, R_hand)
    frame.put(idx, hit, _shade(scene, hit, _skin(scene, hit)), label)


def _draw_arms(scene: Scene, k: int, rays: CameraRays, frame: _Frame, camera: str) -> None:
    b = scene.body
    S, E, H = scene.arm_world(k)
    sag = np.array([0.0, b.sleeve_sag_mm, 0.0])
    f = (H - E) / np.linalg.norm(H - E)
    wrist = H - f * (b.hand_radii[0] * 0.85)
    sleeve_end = wrist - f * 25.0
    _draw_capsule(scene, rays, frame, camera, S + 0.3 * sag, E + sag, b.sleeve_upper_mm, UPPER,
                  fabric=True)
    _draw_capsule(scene, rays, frame, camera, E + sag, sleeve_end + 0.5 * sag, b.sleeve_fore_mm,
                  FORE, fabric=True)
    _draw_capsule(scene, rays, frame, camera, sleeve_end - f * 10, wrist, 27.0, WRIST,
                  fabric=False)
    _draw_hand(scene, rays, frame, camera, H, _hand_frame(f, scene.hand_roll_rad[k]), HAND)
    # The right arm rests by the side.
    Sr, Er, Hr = (scene.to_world(k, p) for p in (b.shoulder_right, b.right_elbow, b.right_hand))
    fr = (Hr - Er) / np.linalg.norm(Hr - Er)
    _draw_capsule(scene, rays, frame, camera, Sr, Er, b.sleeve_upper_mm, RIGHT_ARM, fabric=True)
    _draw_capsule(scene, rays, frame, camera, Er, Hr - fr * b.hand_radii[0] * 1.1,
                  b.sleeve_fore_mm, RIGHT_ARM, fabric=True)
    _draw_hand(scene, rays, frame, camera, Hr, _hand_frame(fr, 0.3), RIGHT_HAND)


def _draw_board(scene: Scene, view: int, rays: CameraRays, frame: _Frame, camera: str) -> None:
    R, centre = scene.board_poses[view]
    cols, rows = scene.board.inner_corners
    sq = scene.board.square_mm
    margin = 0.7 * sq
    half = np.array([(cols + 1) * sq / 2 + margin, (rows + 1) * sq / 2 + margin, 1.0])
    idx = _bbox_indices(rays, scene, camera, _box_corners(centre, half, R), 3)
    if idx.size == 0:
        return
    normal = R @ [0.0, 0.0, 1.0]
    hit = raycast.hit_plane(rays.origin, rays.dirs[idx], centre, -normal, R @ [1.0, 0.0, 0.0])
    # hit_plane's v axis is normal x u; with the normal flipped it points along -board y.
    a = hit.uv_mm[:, 0] / sq
    bcoord = -hit.uv_mm[:, 1] / sq
    on_plate = (np.abs(a) <= half[0] / sq) & (np.abs(bcoord) <= half[1] / sq)
    t = np.where(on_plate, hit.t, np.inf)
    # Pixel footprint in squares: ray spacing x depth / obliquity, per axis (approximate).
    d = rays.dirs[idx]
    cos_inc = np.abs(d @ normal) / np.linalg.norm(d, axis=1)
    spread = rays.footprint[idx] * hit.t * np.linalg.norm(d, axis=1) / sq
    wa = spread / np.maximum(cos_inc, 0.2)
    in_pattern = (np.abs(a) <= (cols + 1) / 2) & (np.abs(bcoord) <= (rows + 1) / 2)
    # Square edges fall on integer offsets from the pattern's corner.
    checker = raycast.filtered_checker(a + (cols + 1) / 2, bcoord + (rows + 1) / 2, wa, wa)
    value = np.where(in_pattern, checker, 1.0)
    grey = 35.0 + 190.0 * value
    light = 0.9 + 0.1 * np.clip(-(normal @ scene.looks.light_dir), 0, 1)
    colour = np.repeat((grey * light)[:, None], 3, axis=1).astype(np.float32)
    frame.put(idx, Hit(t, hit.normal, hit.uv_mm, hit.part), colour, BOARD)


def _finish(scene: Scene, frame: _Frame, rays: CameraRays, camera: str, gain: float,
            rng: np.random.Generator) -> np.ndarray:
    """Lens blur, vignetting, colour response, flicker, sensor noise -> uint8 BGR."""
    lk = scene.looks
    h, w = rays.shape
    cam = 0 if camera == "left" else 1
    img = frame.colour.reshape(h, w, 3)
    img = cv2.GaussianBlur(img, (0, 0), lk.blur_px)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    img = img * (1.0 - lk.vignetting[cam] * r2)[..., None]
    img = img * (lk.gains_bgr[cam] * gain).astype(np.float32)
    img = 255.0 * np.clip(img / 255.0, 0.0, 1.0) ** np.float32(lk.gamma[cam])
    sigma = np.sqrt(scene.variant.noise_sigma**2 + 0.02 * img)
    img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_frame(scene: Scene, k: int, camera: str, rays: CameraRays, noise_seed: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Frame k as the camera sees it: (H, W, 3) uint8 BGR image and (H, W) uint8 labels."""
    n = rays.dirs.shape[0]
    frame = _Frame(n)
    _draw_wall(scene, rays, frame, np.arange(n))
    _draw_torso(scene, k, rays, frame, camera)
    _draw_head(scene, k, rays, frame, camera)
    _draw_arms(scene, k, rays, frame, camera)
    image = _finish(scene, frame, rays, camera, float(scene.frame_gain[k, 0 if camera == "left"
                                                                        else 1]),
                    np.random.default_rng(noise_seed))
    return image, frame.label.reshape(rays.shape)


def render_background(scene: Scene, camera: str, rays: CameraRays, noise_seed: int
                      ) -> np.ndarray:
    """The empty room (taken at another moment: its own noise and a slightly different light)."""
    n = rays.dirs.shape[0]
    frame = _Frame(n)
    _draw_wall(scene, rays, frame, np.arange(n))
    rng = np.random.default_rng(noise_seed)
    return _finish(scene, frame, rays, camera, float(rng.uniform(0.96, 1.04)), rng)


def render_board_view(scene: Scene, view: int, camera: str, rays: CameraRays, noise_seed: int
                      ) -> np.ndarray:
    """Calibration view `view`: the board held in front of the room, as a grey image."""
    n = rays.dirs.shape[0]
    frame = _Frame(n)
    _draw_wall(scene, rays, frame, np.arange(n))
    _draw_board(scene, view, rays, frame, camera)
    bgr = _finish(scene, frame, rays, camera, 1.0, np.random.default_rng(noise_seed))
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def face_mask(scene: Scene, k: int, camera: str, rays: CameraRays) -> np.ndarray:
    """(H, W) bool: face skin of the head alone (no occluders, no noise), for the head point."""
    frame = _Frame(rays.dirs.shape[0])
    _draw_head(scene, k, rays, frame, camera, face_only=True)
    return (frame.label == FACE).reshape(rays.shape)


def unoccluded_hand_px(scene: Scene, k: int, camera: str, rays: CameraRays) -> int:
    """Pixels the left hand would cover in this camera with nothing in front of it and no image
    edge to cut it: a hand half out of the frame is half visible, not wholly."""
    cam = scene.rig.camera(camera)
    _, E, H = scene.arm_world(k)
    f = (H - E) / np.linalg.norm(H - E)
    R_hand = _hand_frame(f, scene.hand_roll_rad[k])
    radii = scene.body.hand_radii
    uv = cam.project(_box_corners(H, np.asarray(radii), R_hand))
    w, h = rays.image_size_px
    lo, hi = np.floor(uv.min(axis=0)) - 3, np.ceil(uv.max(axis=0)) + 3
    if not np.all(np.isfinite(uv)) or np.any(hi - lo > 4 * np.array([w, h])):
        # Behind the camera or wildly distorted: count what the image itself holds.
        frame = _Frame(rays.dirs.shape[0])
        _draw_hand(scene, rays, frame, camera, H, R_hand, HAND)
        return int(np.count_nonzero(frame.label == HAND))
    u, v = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    xy = geometry.undistort_pixels(np.stack([u, v], axis=-1).reshape(-1, 2), cam.K, cam.dist)
    dirs = np.column_stack([xy, np.ones(len(xy))]) @ cam.R_cam_from_world
    hit = raycast.hit_ellipsoid(cam.centre_world_mm, dirs, H, radii, R_hand)
    return int(np.count_nonzero(np.isfinite(hit.t)))
