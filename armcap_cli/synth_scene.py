"""The world of a synthetic session, drawn from a seed: rig, room, subject, clothes, light, motion.

Everything random is drawn here from one `np.random.Generator`, so a seed fixes the scene; the
renderer (`synth_render`) is deterministic given a `Scene` and per-image noise seeds.
Coordinates: world = left camera frame, mm. The subject is a rigid body placed by
`body_origin_mm[k]` and `R_world_from_body`; its parts are described in body-local coordinates
whose origin is the nominal head point and whose axes are the camera's when the body is upright.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armcap_cli import body, geometry, motion
from armcap_cli.config import AngleLimits, Checkerboard, Cylinder, Subject
from armcap_cli.rig import StereoRig


@dataclass(frozen=True)
class Variant:
    name: str
    sleeve_upper_mm: tuple[float, float]   # sleeve radius range, upper arm
    sleeve_fore_mm: tuple[float, float]    # sleeve radius range, forearm
    sleeve_sag: float                      # sleeve axis hangs this fraction of its radius low
    noise_sigma: float                     # read noise, grey levels
    flicker: float                         # per-frame brightness gain spread (fraction)
    tilt_max_deg: float                    # body lean / turn away from frontoparallel
    sway_mm: float                         # slow body sway amplitude
    hand_may_cover_face: bool              # occlusion: may the hand pass in front of the face?
    hand_may_hide: bool                    # occlusion: may the arm or body hide the hand?
    motion: motion.MotionStyle = field(compare=False)


VARIANTS = {
    "easy": Variant("easy", (40, 44), (34, 38), 0.0, 1.5, 0.01, 0.0, 0.0, False, False,
                    motion.MotionStyle(0.45, (2, 8), ("front", "raised"),
                                       ("free", "side", "raised"))),
    "standard": Variant("standard", (46, 54), (40, 46), 0.12, 2.5, 0.03, 1.5, 6.0, False, False,
                        motion.MotionStyle(0.65, (0, 6), ("front", "raised", "side"),
                                           ("free", "front", "raised", "side"))),
    "hard": Variant("hard", (56, 64), (50, 56), 0.25, 4.0, 0.05, 3.0, 12.0, True, True,
                    motion.MotionStyle(0.85, (0, 3), ("front", "raised", "face", "front"),
                                       ("free", "front", "raised", "face"))),
}

TABLE1 = AngleLimits(theta_s_rad=(0.0, np.pi), phi_s_rad=(np.radians(-45), np.radians(135)),
                     theta_e_rad=(0.0, np.radians(145)), phi_e_rad=(np.radians(-90),
                                                                   np.radians(45)),
                     undefined_within_rad=np.radians(10))
MAX_SPEED_RAD_S = np.radians(400.0)
MAX_ACCEL_RAD_S2 = np.radians(4000.0)


@dataclass(frozen=True)
class Decal:
    """A flat patch on the wall: a poster, a wooden panel, a skin-coloured distractor."""

    shape: str                 # "rect" or "disc"
    centre_mm: tuple[float, float]
    size_mm: tuple[float, float]
    colour_bgr: tuple[float, float, float]
    texture_amp: float
    is_skin_like: bool


@dataclass(frozen=True)
class BodyModel:
    """The subject in body-local coordinates (origin: nominal head point), mm."""

    head_centre: np.ndarray        # (3,)
    head_radii: tuple[float, float]
    head_height: float
    torso_centre: np.ndarray       # (3,)
    torso_radii: tuple[float, float]
    torso_height: float
    neck_radius: float
    shoulder_left: np.ndarray      # (3,)
    shoulder_right: np.ndarray     # (3,)
    upper_arm_mm: float
    forearm_mm: float
    sleeve_upper_mm: float
    sleeve_fore_mm: float
    sleeve_sag_mm: float
    hand_radii: tuple[float, float, float]   # half length, half width, half thickness
    right_elbow: np.ndarray        # (3,) resting right arm
    right_hand: np.ndarray         # (3,)


@dataclass(frozen=True)
class Looks:
    skin_bgr: np.ndarray           # (3,) float, 0..255 albedo
    hair_bgr: np.ndarray
    shirt_texture: np.ndarray      # (256, 256, 3) float32 albedo
    shirt_mm_per_texel: float
    wall_texture: np.ndarray       # (512, 512, 3) float32 albedo
    wall_mm_per_texel: float
    skin_texture: np.ndarray       # (128, 128, 1) float32 multiplicative, ~1
    decals: tuple[Decal, ...]
    light_dir: np.ndarray          # (3,) unit, towards the light
    ambient: float
    diffuse: float
    gains_bgr: np.ndarray          # (2, 3) per camera colour response
    gamma: np.ndarray              # (2,) per camera tone curve exponent
    vignetting: np.ndarray         # (2,) per camera radial falloff at the corner
    blur_px: float


@dataclass(frozen=True)
class Scene:
    seed: int
    variant: Variant
    fps: float
    rig: StereoRig
    wall_z_mm: float
    board: Checkerboard
    board_poses: tuple[tuple[np.ndarray, np.ndarray], ...]   # (R_world_from_board, centre_mm)
    out_of_frame_views: tuple[int, ...]
    body: BodyModel
    R_world_from_body: np.ndarray
    body_origin_mm: np.ndarray     # (F, 3)
    angles_rad: np.ndarray         # (F, 4) left arm, contract convention
    hand_roll_rad: np.ndarray      # (F,)
    frame_gain: np.ndarray         # (F, 2) flicker per frame and camera
    looks: Looks

    @property
    def n_frames(self) -> int:
        return len(self.angles_rad)

    def shoulder_world(self, k: int) -> np.ndarray:
        return self.body_origin_mm[k] + self.R_world_from_body @ self.body.shoulder_left

    def arm_world(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Left shoulder, elbow and hand centres (3,) in the world at frame k."""
        S = self.shoulder_world(k)
        E, H = body.angles_to_joints(self.angles_rad[k], S, upper_arm_mm=self.body.upper_arm_mm,
                                     forearm_mm=self.body.forearm_mm)
        return S, E, H

    def to_world(self, k: int, p_body: np.ndarray) -> np.ndarray:
        return self.body_origin_mm[k] + np.asarray(p_body) @ self.R_world_from_body.T


# ---------------------------------------------------------------------------- drawing


def _look_at(centre: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world -> R_cam_from_world
    return geometry.rot_z(roll) @ R


def _draw_rig(rng: np.random.Generator) -> StereoRig:
    w, h = 640, 480

    def intrinsics(f0: float) -> tuple[np.ndarray, np.ndarray]:
        fx = f0
        fy = f0 * (1.0 + rng.uniform(-0.004, 0.004))
        K = np.array([[fx, 0.0, w / 2 + rng.uniform(-14, 14)],
                      [0.0, fy, h / 2 + rng.uniform(-11, 11)], [0.0, 0.0, 1.0]])
        dist = np.array([rng.uniform(-0.26, -0.08), rng.uniform(0.0, 0.10),
                         rng.uniform(-0.0015, 0.0015), rng.uniform(-0.0015, 0.0015),
                         rng.uniform(-0.02, 0.02)])
        return K, dist

    f_left = rng.uniform(520, 640)
    K_l, d_l = intrinsics(f_left)
    K_r, d_r = intrinsics(f_left * rng.uniform(0.93, 1.07))
    baseline = rng.uniform(200, 400)
    toe_left = np.radians(rng.uniform(0.5, 2.0))
    centre_right = baseline * np.array([np.cos(toe_left), rng.uniform(-0.03, 0.03),
                                        -np.sin(toe_left)])
    target = np.array([baseline / 2 + rng.uniform(-60, 60), rng.uniform(-60, 60),
                       rng.uniform(1500, 2100)])
    R = _look_at(centre_right, target, np.radians(rng.uniform(-1.5, 1.5)))
    t = -R @ centre_right
    return StereoRig(K_l, d_l, K_r, d_r, R, t, (w, h))


def _draw_body(rng: np.random.Generator, variant: Variant) -> BodyModel:
    s = rng.normal(1.0, 0.04)
    head_radii = (rng.uniform(74, 84) * s, rng.uniform(88, 100) * s)
    head_height = rng.uniform(215, 240) * s
    torso_radii = (rng.uniform(155, 185) * s, rng.uniform(100, 120) * s)
    torso_height = rng.uniform(530, 590) * s
    head_centre = np.array([rng.uniform(-4, 4), rng.uniform(-6, 6), head_radii[1] - 5.0])
    torso_top = head_centre[1] + head_height / 2 + rng.uniform(55, 75) * s
    torso_centre = np.array([rng.uniform(-5, 5), torso_top + torso_height / 2,
                             head_centre[2] + rng.uniform(-5, 8)])
    shoulder_y = torso_top + rng.uniform(20, 40) * s
    # The shoulder centre sits at the torso's side, just outside it, so the collision test
    # does not start inside the torso.
    shoulder_z = torso_centre[2] - rng.uniform(10, 25)
    dz = (shoulder_z - torso_centre[2]) / torso_radii[1]
    shoulder_x = torso_centre[0] + torso_radii[0] * np.sqrt(max(1.0 - dz * dz, 0.0)) + 8.0
    shoulder_left = np.array([shoulder_x, shoulder_y, shoulder_z])
    shoulder_right = np.array([2 * torso_centre[0] - shoulder_x, shoulder_y, shoulder_z])
    upper = rng.uniform(270, 320) * s
    fore = rng.uniform(330, 380) * s
    # The resting right arm hangs a little outwards with the elbow slightly bent.
    out = np.radians(rng.uniform(6, 12))
    right_elbow = shoulder_right + upper * np.array([-np.sin(out), np.cos(out), 0.0])
    bend = np.radians(rng.uniform(10, 35))
    right_hand = right_elbow + fore * np.array([-np.sin(out) * np.cos(bend), np.cos(bend),
                                                -np.sin(bend)])
    return BodyModel(head_centre, head_radii, head_height, torso_centre, torso_radii,
                     torso_height, rng.uniform(48, 58) * s, shoulder_left, shoulder_right, upper,
                     fore, rng.uniform(*variant.sleeve_upper_mm),
                     rng.uniform(*variant.sleeve_fore_mm),
                     variant.sleeve_sag * rng.uniform(*variant.sleeve_upper_mm),
                     (rng.uniform(80, 92) * s, rng.uniform(40, 48) * s, rng.uniform(20, 26) * s),
                     right_elbow, right_hand)


def subject_model(b: BodyModel, head_point_body: np.ndarray) -> Subject:
    """The session.yaml subject for this body: offsets from the head point, frontoparallel."""
    def cyl(centre: np.ndarray, radii, height) -> Cylinder:
        return Cylinder(tuple(float(v) for v in centre - head_point_body),
                        (float(radii[0]), float(radii[1])), float(height))
    return Subject(float(b.upper_arm_mm), float(b.forearm_mm),
                   tuple(float(v) for v in b.shoulder_left - head_point_body),
                   cyl(b.torso_centre, b.torso_radii, b.torso_height),
                   cyl(b.head_centre, b.head_radii, b.head_height),
                   # Not body measurements but what the clothes do to the images: not
                   # written to session.yaml, the tracker's defaults stand.
                   hand_skin_offset_mm=0.0, sleeve_sag_mm=0.0)


_SHIRT_COLOURS = np.array([[90, 50, 30], [40, 80, 30], [110, 110, 110], [40, 40, 120],
                           [120, 100, 40], [60, 60, 60], [150, 130, 110], [30, 110, 130],
                           [140, 60, 90]], float)  # BGR, none of them skin-like
_SKIN_TONES = np.array([[140, 170, 220], [110, 140, 200], [90, 120, 180], [70, 95, 150],
                        [55, 75, 120], [150, 185, 230]], float)  # BGR


def _fabric(rng: np.random.Generator) -> np.ndarray:
    size = 256
    base = _SHIRT_COLOURS[rng.integers(len(_SHIRT_COLOURS))] * rng.uniform(0.85, 1.15)
    from armcap_cli.raycast import smooth_noise
    grain = smooth_noise(rng, size, (0.0, 1.5), (0.6, 0.4))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    weave = 0.5 * (np.sin(xx * np.pi / 1.0) * np.sin(yy * np.pi / 1.0))
    tex = base[None, None, :] * (1.0 + 0.05 * grain[..., None] + 0.04 * weave[..., None])
    pattern = rng.integers(3)
    if pattern >= 1:  # stripes (1) or checks (2), in a second colour
        other = _SHIRT_COLOURS[rng.integers(len(_SHIRT_COLOURS))]
        period = int(rng.choice([16, 32, 64]))
        width = period // int(rng.choice([2, 4]))
        mask = (xx % period) < width
        if pattern == 2:
            mask = mask ^ ((yy % period) < width)
        tex = np.where(mask[..., None], 0.55 * tex + 0.45 * other[None, None, :] *
                       (1.0 + 0.05 * grain[..., None]), tex)
    folds = smooth_noise(rng, size, (24.0,), (1.0,))
    return (tex * (1.0 + 0.10 * folds[..., None])).astype(np.float32)


def _wall(rng: np.random.Generator) -> np.ndarray:
    from armcap_cli.raycast import smooth_noise
    size = 512
    paint = np.array([rng.uniform(150, 215), rng.uniform(160, 215), rng.uniform(160, 220)])
    blotch = smooth_noise(rng, size, (1.0, 8.0, 40.0), (0.3, 0.4, 0.3))
    return (paint[None, None, :] * (1.0 + 0.06 * blotch[..., None])).astype(np.float32)


def _decals(rng: np.random.Generator, wall_z: float, rig: StereoRig) -> tuple[Decal, ...]:
    # Visible area of the wall, roughly, in wall coordinates (= world x, y at the wall).
    f = rig.K_left[0, 0]
    half_w = wall_z * 320 / f
    half_h = wall_z * 240 / f
    cx = rig.baseline_mm / 2
    decals = []
    for _ in range(int(rng.integers(2, 5))):  # posters
        colour = np.array([rng.uniform(30, 230), rng.uniform(30, 230), rng.uniform(30, 230)])
        if _chroma_skin_like(colour):
            colour = colour[::-1].copy()
        decals.append(Decal("rect", (cx + rng.uniform(-half_w, half_w),
                                     rng.uniform(-half_h, half_h * 0.3)),
                            (rng.uniform(300, 700), rng.uniform(300, 800)),
                            tuple(colour), rng.uniform(0.05, 0.3), False))
    side = rng.choice([-1.0, 1.0])
    # A wooden panel: skin-like chromaticity, far too large for a head or a hand.
    decals.append(Decal("rect", (cx + side * half_w * 0.95, rng.uniform(-half_h * 0.2,
                                                                       half_h * 0.4)),
                        (rng.uniform(700, 900), rng.uniform(1400, 2000)),
                        (70.0, 120.0, 175.0), 0.12, True))
    # A thin skin-coloured bar (wrong shape) and a small dot (wrong size).
    decals.append(Decal("rect", (cx - side * half_w * rng.uniform(0.45, 0.75),
                                 rng.uniform(-half_h * 0.8, -half_h * 0.4)),
                        (rng.uniform(350, 500), rng.uniform(28, 40)),
                        tuple(_SKIN_TONES[rng.integers(len(_SKIN_TONES))]), 0.03, True))
    decals.append(Decal("disc", (cx - side * half_w * rng.uniform(0.3, 0.8),
                                 rng.uniform(half_h * 0.2, half_h * 0.7)),
                        (rng.uniform(25, 40),) * 2,
                        tuple(_SKIN_TONES[rng.integers(len(_SKIN_TONES))]), 0.03, True))
    return tuple(decals)


def _chroma_skin_like(bgr: np.ndarray) -> bool:
    b, g, r = bgr
    s = b + g + r
    return 0.36 < r / s < 0.62 and 0.24 < g / s < 0.38


def _looks(rng: np.random.Generator, wall_z: float, rig: StereoRig, variant: Variant) -> Looks:
    from armcap_cli.raycast import smooth_noise
    skin = _SKIN_TONES[rng.integers(len(_SKIN_TONES))] * rng.uniform(0.92, 1.08)
    hair = np.array([rng.uniform(15, 40), rng.uniform(20, 45), rng.uniform(25, 70)])
    light = np.array([rng.uniform(-0.5, 0.1), rng.uniform(-0.8, -0.4), -1.0])
    skin_tex = 1.0 + 0.04 * smooth_noise(rng, 128, (1.0, 4.0), (0.5, 0.5))[..., None]
    gains = np.stack([np.ones(3), np.array([rng.uniform(0.93, 1.0), rng.uniform(0.97, 1.03),
                                            rng.uniform(1.0, 1.07)])])
    gains[0] *= np.array([rng.uniform(0.97, 1.03), 1.0, rng.uniform(0.97, 1.03)])
    return Looks(skin, hair, _fabric(rng), float(rng.uniform(1.5, 2.5)), _wall(rng), 8.0,
                 skin_tex.astype(np.float32), _decals(rng, wall_z, rig),
                 light / np.linalg.norm(light), float(rng.uniform(0.45, 0.55)),
                 float(rng.uniform(0.45, 0.6)), gains, rng.uniform(0.92, 1.08, 2),
                 rng.uniform(0.1, 0.25, 2), float(rng.uniform(0.55, 0.8)))


def _board_poses(rng: np.random.Generator, rig: StereoRig, board: Checkerboard, n_views: int,
                 n_out: int) -> tuple[tuple[tuple[np.ndarray, np.ndarray], ...], tuple[int, ...]]:
    cols, rows = board.inner_corners
    gx, gy = np.meshgrid((np.arange(cols) - (cols - 1) / 2) * board.square_mm,
                         (np.arange(rows) - (rows - 1) / 2) * board.square_mm)
    corners = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=-1)
    w, h = rig.image_size_px
    out_views = tuple(sorted(rng.choice(n_views, size=n_out, replace=False).tolist()))
    poses = []
    for view in range(n_views):
        want_out = view in out_views
        for _ in range(5000):
            R = geometry.rot_z(rng.uniform(-0.35, 0.35)) @ geometry.rot_y(
                rng.uniform(-0.6, 0.6)) @ geometry.rot_x(rng.uniform(-0.6, 0.6))
            z = rng.uniform(650, 1250)
            spread = 0.55 if not want_out else 0.95
            centre = np.array([rig.baseline_mm / 2 + rng.uniform(-spread, spread) * z * 0.45,
                               rng.uniform(-spread, spread) * z * 0.32, z])
            pts = centre + corners @ R.T
            # Board local +z points away from the cameras (the printed side faces them); no
            # view may be close to edge-on.
            if (R @ [0.0, 0.0, 1.0]) @ (centre / np.linalg.norm(centre)) < 0.6:
                continue
            uv = rig.project(pts)
            inside = (uv[..., 0] > 12) & (uv[..., 0] < w - 12) & (uv[..., 1] > 12) \
                & (uv[..., 1] < h - 12)
            if want_out:
                # Fully seen by one camera, and at least a tenth of the inner corners truly off
                # the other's image (not merely near its edge): no detector can use that pair.
                off = (uv[..., 0] < 0) | (uv[..., 0] >= w) | (uv[..., 1] < 0) | (uv[..., 1] >= h)
                ok = bool(inside.all(axis=1).any() and (off.mean(axis=1) >= 0.1).any()
                          and inside.mean(axis=1).min() > 0.4)
            else:
                ok = bool(inside.all())
            if ok:
                poses.append((R, centre))
                break
        else:  # pragma: no cover
            raise RuntimeError("could not place a calibration board")
    return tuple(poses), out_views


def _tilt(rng: np.random.Generator, variant: Variant) -> np.ndarray:
    if variant.tilt_max_deg <= 0:
        return np.eye(3)
    m = np.radians(variant.tilt_max_deg)
    return geometry.rot_y(rng.uniform(-m, m)) @ geometry.rot_z(rng.uniform(-m, m)) @ \
        geometry.rot_x(rng.uniform(-m / 2, m / 2))


def _sway(rng: np.random.Generator, n: int, fps: float, amp: float) -> np.ndarray:
    t = np.arange(n) / fps
    out = np.zeros((n, 3))
    for axis in range(3):
        for _ in range(2):
            f = rng.uniform(0.1, 0.5)
            out[:, axis] += amp / 2 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return out - out[0]


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-9),
                0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _hand_hidden(cams: np.ndarray, S: np.ndarray, E: np.ndarray, H: np.ndarray, b: BodyModel,
                 model: Subject) -> np.ndarray:
    """(...,) True where the line of sight from either camera to the hand centre passes through
    the sleeves, the torso or the head before it reaches the hand (body coordinates)."""
    f = (H - E) / np.linalg.norm(H - E, axis=-1, keepdims=True)
    wrist = H - f * b.hand_radii[0]
    hidden = np.zeros(H.shape[:-1], bool)
    t = np.linspace(0.55, 1.0, 40)
    for cam in cams:
        dist = np.linalg.norm(H - cam, axis=-1, keepdims=True)
        stop = 1.0 - (b.hand_radii[0] * 0.8) / dist       # (..., 1): just short of the hand
        ts = t * stop                                        # (..., 40)
        pts = cam + ts[..., None] * (H - cam)[..., None, :]  # (..., 40, 3)
        hit = _point_segment_distance(pts, E[..., None, :], wrist[..., None, :]) < \
            b.sleeve_fore_mm
        hit |= _point_segment_distance(pts, S[..., None, :], E[..., None, :]) < b.sleeve_upper_mm
        for centre, cyl in body.body_cylinders(np.zeros(3), model):
            hit |= body.inside_cylinder(pts, centre, cyl.radii_mm, cyl.height_mm)
        hidden |= hit.any(axis=-1)
    return hidden


def draw_scene(seed: int, n_frames: int, variant_name: str, *, fps: float = 30.0,
               n_views: int = 16, n_out_of_frame: int = 2) -> Scene:
    """Draw every random choice of a synthetic session from `seed`."""
    variant = VARIANTS[variant_name]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
    rig = _draw_rig(rng)
    board = Checkerboard((9, 6), float(rng.choice([25.0, 30.0, 35.0])))
    poses, out_views = _board_poses(rng, rig, board, n_views, n_out_of_frame)
    b = _draw_body(rng, variant)
    R_tilt = _tilt(rng, variant)
    # A desk-side distance: the subject fills the frame as in the paper's figures, with room
    # for the arm raised above the head and stretched out to the side.
    head0 = np.array([rig.baseline_mm / 2 - 150 + rng.uniform(-40, 40), rng.uniform(-200, -130),
                      rng.uniform(1500, 1800)])
    wall_z = head0[2] + rng.uniform(900, 1500)
    origins = head0 + _sway(rng, n_frames, fps, variant.sway_mm)

    def joints_local(angles: np.ndarray):
        S_w = R_tilt @ b.shoulder_left
        E_w, H_w = body.angles_to_joints(angles, S_w, upper_arm_mm=b.upper_arm_mm,
                                         forearm_mm=b.forearm_mm)
        return (np.broadcast_to(b.shoulder_left, np.shape(E_w)), E_w @ R_tilt, H_w @ R_tilt)

    model = subject_model(b, np.zeros(3))

    cams_body = np.stack([R_tilt.T @ (rig.camera(c).centre_world_mm - head0)
                          for c in ("left", "right")])

    def collides(angles: np.ndarray) -> np.ndarray:
        """Poses the motion must avoid: the arm inside torso or head, and (unless the variant
        allows that occlusion) the hand in front of the face or hidden from a camera."""
        S, E, H = joints_local(angles)
        bad = body.arm_collides(S, E, H, np.zeros(3), model, step_mm=10.0)
        if not variant.hand_may_cover_face:
            c = b.head_centre
            bad = bad | ((np.abs(H[..., 0] - c[0]) < b.head_radii[0] + 70)
                         & (np.abs(H[..., 1] - c[1]) < b.head_height / 2 + 70)
                         & (H[..., 2] < c[2]))
        if not variant.hand_may_hide:
            bad = bad | _hand_hidden(cams_body, S, E, H, b, model)
        return bad

    layout = motion.BodyLayout(b.torso_centre, b.torso_radii, b.torso_height)
    angles = motion.plan_motion(rng, n_frames, fps, limits=TABLE1,
                                max_speed_rad_s=MAX_SPEED_RAD_S,
                                max_accel_rad_s2=MAX_ACCEL_RAD_S2, joints=joints_local,
                                collides=collides, layout=layout, style=variant.motion)
    roll = np.radians(30) + np.radians(35) * np.sin(
        2 * np.pi * rng.uniform(0.15, 0.4) * np.arange(n_frames) / fps + rng.uniform(0, 6.3))
    gain = 1.0 + variant.flicker * rng.standard_normal((n_frames, 1)) + \
        0.3 * variant.flicker * rng.standard_normal((n_frames, 2))
    looks = _looks(rng, wall_z, rig, variant)
    return Scene(seed, variant, fps, rig, wall_z, board, poses, out_views, b, R_tilt, origins,
                 angles, roll, gain, looks)
