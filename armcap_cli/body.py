"""The subject model: joint angles <-> joint positions in the contract's convention, collisions.

Angles follow `session_format.md`: the body frame is mirrored from the camera frame; the shoulder
angles are those of the upper arm in the body frame; the elbow angles are those of the forearm in
the elbow frame, R_s = Rz(phi_s) Ry(theta_s) Rz(-phi_s). All functions broadcast over leading
axes, so a whole grid of candidate poses is one call.
"""

from __future__ import annotations

import numpy as np

from armcap_cli import geometry
from armcap_cli.config import AngleLimits, Cylinder, Subject

ANGLE_NAMES = ("theta_s", "phi_s", "theta_e", "phi_e")


def shoulder_from_head(head_mm: np.ndarray, subject: Subject) -> np.ndarray:
    """Left shoulder centre (..., 3) from the head point, for a frontoparallel subject."""
    return np.asarray(head_mm, dtype=np.float64) + np.asarray(subject.shoulder_from_head_mm)


def hand_from_skin(shoulder_mm: np.ndarray, skin_mm: np.ndarray, subject: Subject
                   ) -> np.ndarray:
    """The hand centre from the centre of mass of the hand's visible skin.

    A sleeve hides the near end of the hand, so its skin's centre lies beyond the hand centre
    along the forearm, by the offset `subject.hand_skin_offset_mm`. Then the elbow is U from the
    shoulder and F + offset from the skin's centre, which gives the forearm's angle beta to the
    shoulder-skin line, the same for every elbow on the circle; the hand centre is offset x
    cos(beta) nearer the shoulder along that line. This is exact along the line, which sets the
    circle's radius; the part across it (offset x sin(beta), its direction depending on the
    elbow) is left out.

    Parameters
    ----------
    shoulder_mm, skin_mm : (3,) float64
        The shoulder centre and the skin's centre of mass (NaN where not found), mm.
    subject : Subject
        With a number for `hand_skin_offset_mm` (`auto` is resolved per session first:
        `clothes_fit`).

    Returns
    -------
    (3,) float64: the hand centre; the skin's centre itself without an offset, and where no
    elbow reaches both (too close to the shoulder for the arm).
    """
    offset = subject.hand_skin_offset_mm
    if isinstance(offset, str):
        raise ValueError(f"hand_skin_offset_mm {offset!r} must be resolved to a length first")
    S = np.asarray(shoulder_mm, dtype=np.float64)
    M = np.asarray(skin_mm, dtype=np.float64)
    sm_mm = float(np.linalg.norm(M - S))
    U, F = subject.upper_arm_mm, subject.forearm_mm + offset
    if offset <= 0 or not np.isfinite(sm_mm) or sm_mm <= abs(F - U):
        return M
    if sm_mm >= U + F:
        cos_beta = 1.0
    else:
        # (M - E) . n / F for an elbow E at U from S and F from M: the law of cosines at M.
        cos_beta = float(np.clip((sm_mm**2 + F * F - U * U) / (2.0 * sm_mm * F), -1.0, 1.0))
    return M + (S - M) * (offset * cos_beta / sm_mm)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _direction(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def shoulder_rotation(theta_s: np.ndarray, phi_s: np.ndarray) -> np.ndarray:
    """R_s = Rz(phi_s) Ry(theta_s) Rz(-phi_s) (..., 3, 3): the shortest turn of +Z onto the arm."""
    theta_s, phi_s = np.broadcast_arrays(np.asarray(theta_s, float), np.asarray(phi_s, float))
    ct, st = np.cos(theta_s), np.sin(theta_s)
    cp, sp = np.cos(phi_s), np.sin(phi_s)
    one_m = 1.0 - ct
    R = np.empty(theta_s.shape + (3, 3))
    # Closed form of the product: a rotation by theta_s about the axis (-sin phi, cos phi, 0).
    R[..., 0, 0] = ct + one_m * sp * sp
    R[..., 0, 1] = -one_m * sp * cp
    R[..., 0, 2] = st * cp
    R[..., 1, 0] = -one_m * sp * cp
    R[..., 1, 1] = ct + one_m * cp * cp
    R[..., 1, 2] = st * sp
    R[..., 2, 0] = -st * cp
    R[..., 2, 1] = -st * sp
    R[..., 2, 2] = ct
    return R


def joints_to_angles(shoulder_mm: np.ndarray, elbow_mm: np.ndarray, hand_mm: np.ndarray
                     ) -> np.ndarray:
    """Joint positions (..., 3), camera axes -> angles (..., 4) rad: theta_s, phi_s, theta_e, phi_e.

    phi values are wrapped to (-pi, pi]; where a phi is undefined (a pole) it is whatever atan2
    gives, as the contract writes it.
    """
    u = geometry.cam_to_body(_unit(np.asarray(elbow_mm, float) - np.asarray(shoulder_mm, float)))
    f = geometry.cam_to_body(_unit(np.asarray(hand_mm, float) - np.asarray(elbow_mm, float)))
    theta_s = np.arccos(np.clip(u[..., 2], -1.0, 1.0))
    phi_s = np.arctan2(u[..., 1], u[..., 0])
    R_s = shoulder_rotation(theta_s, phi_s)
    v = np.einsum("...ji,...j->...i", R_s, f)  # R_s^T f
    theta_e = np.arccos(np.clip(v[..., 2], -1.0, 1.0))
    phi_e = np.arctan2(v[..., 1], v[..., 0])
    return np.stack([theta_s, wrap_angle(phi_s), theta_e, wrap_angle(phi_e)], axis=-1)


def angles_to_joints(angles_rad: np.ndarray, shoulder_mm: np.ndarray, *, upper_arm_mm: float,
                     forearm_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: angles (..., 4) rad and shoulder (..., 3) -> (elbow, hand) (..., 3)."""
    a = np.asarray(angles_rad, dtype=np.float64)
    theta_s, phi_s, theta_e, phi_e = (a[..., i] for i in range(4))
    u = _direction(theta_s, phi_s)
    f = np.einsum("...ij,...j->...i", shoulder_rotation(theta_s, phi_s), _direction(theta_e, phi_e))
    elbow = np.asarray(shoulder_mm, float) + upper_arm_mm * geometry.body_to_cam(u)
    hand = elbow + forearm_mm * geometry.body_to_cam(f)
    return elbow, hand


def within_limits(angles_rad: np.ndarray, limits: AngleLimits) -> np.ndarray:
    """Which poses (...,) lie inside Table 1, not applying a phi limit where phi is undefined.

    phi_s is free where theta_s is within `undefined_within` of 0 or 180 deg; phi_e is free where
    theta_s is within it of 180 deg (the elbow frame turns over) or theta_e within it of 0.
    """
    a = np.asarray(angles_rad, dtype=np.float64)
    theta_s, phi_s, theta_e, phi_e = (a[..., i] for i in range(4))
    eps = 1e-9
    tol = limits.undefined_within_rad

    def inside(x: np.ndarray, lo_hi: tuple[float, float]) -> np.ndarray:
        return (x >= lo_hi[0] - eps) & (x <= lo_hi[1] + eps)

    phi_s_free = (theta_s < tol) | (theta_s > np.pi - tol)
    phi_e_free = (theta_s > np.pi - tol) | (theta_e < tol)
    return (inside(theta_s, limits.theta_s_rad) & inside(theta_e, limits.theta_e_rad)
            & (phi_s_free | inside(wrap_angle(phi_s), limits.phi_s_rad))
            & (phi_e_free | inside(wrap_angle(phi_e), limits.phi_e_rad)))


def segment_directions(shoulder_mm: np.ndarray, elbow_mm: np.ndarray, hand_mm: np.ndarray
                       ) -> np.ndarray:
    """Unit directions (..., 2, 3) of upper arm and forearm, for pole-free angular speeds."""
    return np.stack([_unit(np.asarray(elbow_mm, float) - shoulder_mm),
                     _unit(np.asarray(hand_mm, float) - elbow_mm)], axis=-2)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit vectors (..., 3), accurate for small and large angles."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.arctan2(cross, dot)


def arm_samples(shoulder_mm: np.ndarray, elbows_mm: np.ndarray, hand_mm: np.ndarray,
                n_per_segment: int) -> np.ndarray:
    """Points (A, 2n, 3) along S->E and E->H for each candidate elbow (equation 12)."""
    t = (np.arange(n_per_segment) + 0.5) / n_per_segment
    S = np.asarray(shoulder_mm, float)
    H = np.asarray(hand_mm, float)
    E = np.asarray(elbows_mm, float)[:, None, :]
    upper = S + t[None, :, None] * (E - S)
    fore = E + t[None, :, None] * (H - E)
    return np.concatenate([upper, fore], axis=1)


# A loose sleeve hangs from the shoulder seam, most at the elbow, and its cuff rests on the wrist:
# the fraction of the sag at the shoulder, the elbow and the hand, linear in between.
SAG_PROFILE = (0.3, 1.0, 0.5)
DOWN = np.array([0.0, 1.0, 0.0])   # camera +y: down for the frontoparallel subject


def sleeve_samples(shoulder_mm: np.ndarray, elbows_mm: np.ndarray, hand_mm: np.ndarray,
                   n_per_segment: int, sag_mm: float) -> np.ndarray:
    """`arm_samples` moved down (`DOWN`) by a sleeve that hangs `sag_mm` below the elbow
    (`SAG_PROFILE` along the arm): where the middle of the arm's silhouette is, (A, 2n, 3)."""
    if isinstance(sag_mm, str):
        raise ValueError(f"sleeve_sag_mm {sag_mm!r} must be resolved to a length first")
    pts = arm_samples(shoulder_mm, elbows_mm, hand_mm, n_per_segment)
    if sag_mm == 0:
        return pts
    t = (np.arange(n_per_segment) + 0.5) / n_per_segment
    s, e, h = SAG_PROFILE
    profile = np.concatenate([s + t * (e - s), e + t * (h - e)])
    return pts + sag_mm * profile[:, None] * DOWN


def inside_cylinder(points_mm: np.ndarray, centre_mm: np.ndarray, radii_mm: tuple[float, float],
                    height_mm: float) -> np.ndarray:
    """Which points (..., 3) lie inside an elliptic cylinder with a vertical (camera y) axis."""
    d = np.asarray(points_mm, float) - np.asarray(centre_mm, float)
    rx, rz = radii_mm
    return ((d[..., 0] / rx) ** 2 + (d[..., 2] / rz) ** 2 <= 1.0) & \
        (np.abs(d[..., 1]) <= height_mm / 2.0)


def body_cylinders(head_mm: np.ndarray, subject: Subject) -> list[tuple[np.ndarray, Cylinder]]:
    """Torso and head cylinders placed at a head point: [(centre (3,), cylinder), ...]."""
    head_mm = np.asarray(head_mm, dtype=np.float64)
    return [(head_mm + np.asarray(c.centre_from_head_mm), c) for c in (subject.torso, subject.head)]


def arm_collides(shoulder_mm: np.ndarray, elbow_mm: np.ndarray, hand_mm: np.ndarray,
                 head_mm: np.ndarray, subject: Subject, *, step_mm: float) -> np.ndarray:
    """Collision constraint: does any sampled point of either arm line lie in torso or head? (...,)

    The lines run S->E and E->H (the paper's equation 12). The shoulder sits at the torso's edge
    by construction, but measured lengths are approximate and a body that leans or turns moves
    its shoulder against an upright torso: a cylinder that holds the shoulder is shrunk to pass
    through it, so only a point deeper in than the shoulder collides, and not every pose at once.
    """
    S = np.asarray(shoulder_mm, float)
    E = np.asarray(elbow_mm, float)
    H = np.asarray(hand_mm, float)
    n_upper = max(2, int(np.ceil(subject.upper_arm_mm / step_mm)) + 1)
    n_fore = max(2, int(np.ceil(subject.forearm_mm / step_mm)) + 1)
    t_up = np.linspace(0.0, 1.0, n_upper)[1:]  # the shoulder itself is on the body
    t_fo = np.linspace(0.0, 1.0, n_fore)
    pts = np.concatenate([
        S[..., None, :] + t_up[:, None] * (E - S)[..., None, :],
        E[..., None, :] + t_fo[:, None] * (H - E)[..., None, :],
    ], axis=-2)
    hit = np.zeros(pts.shape[:-1], dtype=bool)
    for centre, cyl in body_cylinders(head_mm, subject):
        # Not in place: a batch of heads may broadcast against a single arm (or the reverse).
        depth = _cylinder_depth(pts, np.asarray(centre)[..., None, :], cyl)
        shoulder = _cylinder_depth(S, centre, cyl)
        hit = hit | (depth < np.minimum(shoulder, 1.0)[..., None])
    return hit.any(axis=-1)


def _cylinder_depth(points_mm: np.ndarray, centre_mm: np.ndarray, cyl: Cylinder) -> np.ndarray:
    """Where points (..., 3) sit in an upright elliptic cylinder: the elliptic radius, 0 on the
    axis and 1 on the wall, and infinite above or below it."""
    d = np.asarray(points_mm, float) - np.asarray(centre_mm, float)
    rx, rz = cyl.radii_mm
    r = np.hypot(d[..., 0] / rx, d[..., 2] / rz)
    return np.where(np.abs(d[..., 1]) <= cyl.height_mm / 2.0, r, np.inf)
