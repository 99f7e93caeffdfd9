"""Export stage: a tracked trajectory as BVH (animation tools), TRC (markers) or a joint-angle CSV.

Takes a `Trajectory` and returns file text; the pipeline writes it. Also a small BVH reader with
forward kinematics, so that a test can check the file against the trajectory it came from.

Export axes (BVH and TRC): a right-handed, Y-up frame made from the camera axes,
X = camera +x (the subject's left), Y = camera -y (up), Z = camera -z (towards the cameras, the
subject's front); origin the left camera, millimetres. It is the world frame turned half a turn
about camera x (det +1), unlike the contract's mirrored body frame (det -1).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from armcap_cli import body, geometry
from armcap_cli.errors import StageError
from armcap_cli.tracking import POSE_STATUSES
from armcap_cli.trajectory import ANGLES, Trajectory

R_EXPORT_FROM_CAM = np.diag([1.0, -1.0, -1.0])
R_EXPORT_FROM_CAM.setflags(write=False)
# Body frame (X left, Y towards the camera, Z up) -> export frame (X left, Y up, Z towards the
# camera): a swap of Y and Z, so a body-frame rotation R reads M R M^T in export axes.
_M_EXPORT_FROM_BODY = R_EXPORT_FROM_CAM @ geometry.R_CAM_FROM_BODY
BVH_ROTATION_ORDER = "ZYX"  # channels Zrotation Yrotation Xrotation: R = Rz Ry Rx
MARKERS = ("head", "shoulder", "elbow", "hand")


def cam_to_export(p_cam_mm: np.ndarray) -> np.ndarray:
    """Points (..., 3) from world (left camera) axes to export axes."""
    return np.asarray(p_cam_mm, float) @ R_EXPORT_FROM_CAM.T


def export_to_cam(p_export_mm: np.ndarray) -> np.ndarray:
    """Points (..., 3) from export axes back to world (left camera) axes."""
    return np.asarray(p_export_mm, float) @ R_EXPORT_FROM_CAM  # its own inverse


# ---------------------------------------------------------------------------- held frames


@dataclass(frozen=True)
class Filled:
    """Joint positions for every frame, frames without an arm pose holding a neighbour's."""

    joints_mm: np.ndarray      # (F, 4, 3) head, shoulder, elbow, hand, world frame
    held_from: np.ndarray      # (F,) int: the row whose pose a frame shows (itself if estimated)

    @property
    def held(self) -> np.ndarray:
        return self.held_from != np.arange(len(self.held_from))


def has_pose(trajectory: Trajectory) -> np.ndarray:
    """(F,) bool: rows with a complete arm estimate (status ok or reacquired)."""
    joints = np.stack([trajectory.joint(m) for m in MARKERS], axis=1)
    finite = np.isfinite(joints).all(axis=(1, 2))
    return np.array([s in POSE_STATUSES for s in trajectory.status]) & finite


def hold_last_pose(trajectory: Trajectory) -> Filled:
    """Fill each row without a pose with the last pose before it (the first, before any).

    Raises StageError when no row has a pose: there is nothing to hold.
    """
    ok = has_pose(trajectory)
    if not ok.any():
        raise StageError("the trajectory has no frame with an arm pose; nothing to export "
                         "(see the status column of trajectory.csv)")
    idx = np.where(ok, np.arange(len(ok)), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.flatnonzero(ok)[0])
    joints = np.stack([trajectory.joint(m) for m in MARKERS], axis=1)[idx]
    return Filled(joints, idx)


def held_frames_csv(trajectory: Trajectory, filled: Filled) -> str:
    """The side file: one row per frame shown with another frame's pose."""
    lines = ["frame,status,held_pose_of_frame"]
    for k in np.flatnonzero(filled.held):
        lines.append(f"{trajectory.frame[k]},{trajectory.status[k]},"
                     f"{trajectory.frame[filled.held_from[k]]}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- BVH


def _euler_from_matrix(R: np.ndarray) -> np.ndarray:
    """Angles (..., 3) rad (z, y, x) with R = Rz(z) Ry(y) Rx(x), for (..., 3, 3) rotations."""
    sy = np.clip(-R[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    cy = np.cos(y)
    regular = cy > 1e-9
    z = np.where(regular, np.arctan2(R[..., 1, 0], R[..., 0, 0]),
                 np.arctan2(-R[..., 0, 1], R[..., 1, 1]))
    x = np.where(regular, np.arctan2(R[..., 2, 1], R[..., 2, 2]), 0.0)
    return np.stack([z, y, x], axis=-1)


def _axis_rotation(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(np.shape(angle_rad) + (3, 3))
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    k = "XYZ".index(axis)
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def bvh_rotations(joints_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The contract's rotations in export axes: (R_shoulder, R_elbow_local) each (F, 3, 3).

    R_s = Rz(phi_s) Ry(theta_s) Rz(-phi_s) turns the rest pose (arm straight up, +Z body = +Y
    export) onto the upper arm; the elbow's local rotation R_e = Rz(phi_e) Ry(theta_e) Rz(-phi_e)
    turns it on to the forearm (session_format.md). The angles are recomputed from the positions
    so no rounding of the CSV's angle columns enters.
    """
    S, E, H = joints_mm[:, 1], joints_mm[:, 2], joints_mm[:, 3]
    a = body.joints_to_angles(S, E, H)
    R_s = body.shoulder_rotation(a[:, 0], a[:, 1])
    R_e = body.shoulder_rotation(a[:, 2], a[:, 3])
    M = _M_EXPORT_FROM_BODY
    return M @ R_s @ M.T, M @ R_e @ M.T


def segment_lengths(trajectory: Trajectory) -> tuple[float, float]:
    """Median |SE| and |EH| (mm) over rows with a pose: the BVH's fixed bone lengths."""
    ok = has_pose(trajectory)
    upper = np.linalg.norm(trajectory.elbow_mm[ok] - trajectory.shoulder_mm[ok], axis=1)
    fore = np.linalg.norm(trajectory.hand_mm[ok] - trajectory.elbow_mm[ok], axis=1)
    return float(np.median(upper)), float(np.median(fore))


def bvh_text(trajectory: Trajectory, filled: Filled, *, fps: float) -> str:
    """A BVH file: ROOT shoulder (6 channels) -> JOINT elbow (3) -> End Site hand.

    Rest pose: the arm straight up (export +Y), which is the contract's zero pose, so the
    channels are exactly the shoulder rotation R_s and the elbow's R_e (in export axes).
    Rotation channels are Zrotation Yrotation Xrotation (R = Rz Ry Rx, degrees): the Euler
    singularity (Y = +-90) is then only reached with the upper arm straight down, where the
    contract's phi_s is undefined anyway. Offsets and positions are mm.
    """
    upper_mm, fore_mm = segment_lengths(trajectory)
    R_s, R_e = bvh_rotations(filled.joints_mm)
    shoulder = cam_to_export(filled.joints_mm[:, 1])
    eul_s = np.degrees(_euler_from_matrix(R_s))
    eul_e = np.degrees(_euler_from_matrix(R_e))
    rot = " ".join(f"{a}rotation" for a in BVH_ROTATION_ORDER)
    lines = [
        "HIERARCHY",
        "ROOT shoulder",
        "{",
        "\tOFFSET 0.000000 0.000000 0.000000",
        f"\tCHANNELS 6 Xposition Yposition Zposition {rot}",
        "\tJOINT elbow",
        "\t{",
        f"\t\tOFFSET 0.000000 {upper_mm:.6f} 0.000000",
        f"\t\tCHANNELS 3 {rot}",
        "\t\tEnd Site",
        "\t\t{",
        f"\t\t\tOFFSET 0.000000 {fore_mm:.6f} 0.000000",
        "\t\t}",
        "\t}",
        "}",
        "MOTION",
        f"Frames: {len(shoulder)}",
        f"Frame Time: {1.0 / fps:.8f}",
    ]
    for p, es, ee in zip(shoulder, eul_s, eul_e, strict=True):
        lines.append(" ".join(f"{v:.6f}" for v in (*p, *es, *ee)))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class BvhJoint:
    name: str
    parent: int                 # index into the joint list, -1 for the root
    offset: np.ndarray          # (3,)
    channels: tuple[str, ...]   # e.g. ("Xposition", ..., "Zrotation", ...); () for an end site


@dataclass(frozen=True)
class Bvh:
    joints: tuple[BvhJoint, ...]
    frame_time_s: float
    motion: np.ndarray          # (F, total channels) as written (degrees, file units)


def read_bvh(text: str) -> Bvh:
    """Parse a BVH file's HIERARCHY and MOTION (end sites become channel-less joints)."""
    tokens = iter(re.split(r"\s+", text.strip()))
    joints: list[BvhJoint] = []
    stack: list[int] = []
    pending: dict = {}

    def nxt() -> str:
        try:
            return next(tokens)
        except StopIteration:
            raise StageError("BVH: the file ends inside HIERARCHY") from None

    if nxt() != "HIERARCHY":
        raise StageError("BVH: the file does not start with HIERARCHY")
    while True:
        tok = nxt()
        if tok in ("ROOT", "JOINT"):
            pending = {"name": nxt()}
        elif tok == "End":
            nxt()  # "Site"
            pending = {"name": f"{joints[stack[-1]].name}_end"}
        elif tok == "{":
            pending["parent"] = stack[-1] if stack else -1
            joints.append(BvhJoint(pending["name"], pending["parent"], np.zeros(3), ()))
            stack.append(len(joints) - 1)
        elif tok == "OFFSET":
            j = joints[stack[-1]]
            joints[stack[-1]] = BvhJoint(j.name, j.parent,
                                         np.array([float(nxt()) for _ in range(3)]), j.channels)
        elif tok == "CHANNELS":
            j = joints[stack[-1]]
            joints[stack[-1]] = BvhJoint(j.name, j.parent, j.offset,
                                         tuple(nxt() for _ in range(int(nxt()))))
        elif tok == "}":
            stack.pop()
        elif tok == "MOTION":
            break
        else:
            raise StageError(f"BVH: unexpected {tok!r} in HIERARCHY")
    if nxt() != "Frames:":
        raise StageError("BVH: MOTION must start with 'Frames:'")
    n = int(nxt())
    if (nxt(), nxt()) != ("Frame", "Time:"):
        raise StageError("BVH: 'Frame Time:' missing")
    frame_time = float(nxt())
    values = np.array([float(t) for t in tokens])
    width = sum(len(j.channels) for j in joints)
    if values.size != n * width:
        raise StageError(f"BVH: {values.size} motion values, expected {n} frames x {width}")
    return Bvh(tuple(joints), frame_time, values.reshape(n, width))


def bvh_positions(bvh: Bvh) -> dict[str, np.ndarray]:
    """Forward kinematics from the file's own channels: {joint name: (F, 3)} in file axes.

    Each joint's channels apply in the order listed: position, then R = R_1 R_2 R_3 of the
    rotation channels (the BVH convention Blender's importer follows).
    """
    n = len(bvh.motion)
    col = 0
    world_R: list[np.ndarray] = []
    world_p: list[np.ndarray] = []
    out = {}
    for j in bvh.joints:
        local_p = np.broadcast_to(j.offset, (n, 3)).copy()
        local_R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for ch in j.channels:
            v = bvh.motion[:, col]
            col += 1
            if ch.endswith("position"):
                local_p[:, "XYZ".index(ch[0])] += v
            else:
                local_R = local_R @ _axis_rotation(ch[0], np.radians(v))
        if j.parent < 0:
            p, R = local_p, local_R
        else:
            pR, pp = world_R[j.parent], world_p[j.parent]
            p = pp + np.einsum("fij,fj->fi", pR, local_p)
            R = pR @ local_R
        world_R.append(R)
        world_p.append(p)
        out[j.name] = p
    return out


# ---------------------------------------------------------------------------- TRC, angle CSV


def trc_text(trajectory: Trajectory, filled: Filled, *, fps: float, file_name: str) -> str:
    """An OpenSim-style TRC: head, shoulder, elbow, hand markers in export axes, units mm."""
    n = len(filled.joints_mm)
    rate = f"{fps:.6g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"{rate}\t{rate}\t{n}\t{len(MARKERS)}\tmm\t{rate}\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{m}\t\t" for m in MARKERS).rstrip("\t"),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, len(MARKERS) + 1)),
        "",
    ]
    pts = cam_to_export(filled.joints_mm)
    for k in range(n):
        t = trajectory.time_s[k]
        t = float(trajectory.frame[k]) / fps if not math.isfinite(t) else float(t)
        lines.append(f"{k + 1}\t{t:.6f}\t" + "\t".join(f"{v:.3f}" for v in pts[k].ravel()))
    return "\n".join(lines) + "\n"


def angles_csv_text(trajectory: Trajectory) -> str:
    """frame, time_s, status, the four joint angles in degrees, alpha_deg, similarity.

    One row per frame, nothing filled in: empty fields where there is no estimate.
    """
    def num(v: float, fmt: str) -> str:
        return "" if not math.isfinite(v) else format(v, fmt)

    lines = ["frame,time_s,status," + ",".join(f"{a}_deg" for a in ANGLES) +
             ",alpha_deg,similarity"]
    for k in range(len(trajectory.frame)):
        angles = [num(math.degrees(v), ".4f") for v in trajectory.angles_rad[k]]
        lines.append(",".join([str(trajectory.frame[k]), num(trajectory.time_s[k], ".6f"),
                               trajectory.status[k], *angles,
                               num(math.degrees(trajectory.alpha_rad[k]), ".4f"),
                               num(trajectory.similarity[k], ".5f")]))
    return "\n".join(lines) + "\n"
