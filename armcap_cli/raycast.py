"""Ray casting through analytic primitives, for `armcap synth`: pure numpy, vectorised over rays.

Rays share one origin (the camera centre) and have directions (N, 3) in world coordinates.
Each `hit_*` returns the ray parameter t (N,) (inf where missed), the unit surface normal (N, 3)
and two surface coordinates in mm for texturing (N, 2). t is comparable across primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INF = np.inf


@dataclass(frozen=True)
class Hit:
    t: np.ndarray        # (N,) ray parameter, inf where missed
    normal: np.ndarray   # (N, 3) unit normal in world axes
    uv_mm: np.ndarray    # (N, 2) surface coordinates in mm (for textures and regions)
    part: np.ndarray     # (N,) int8: which face of the primitive (0 side, 1 top cap, 2 bottom cap)


def _local(origin: np.ndarray, dirs: np.ndarray, centre: np.ndarray, R_world_from_local):
    o = (np.asarray(origin, float) - centre) @ R_world_from_local
    d = dirs @ R_world_from_local
    return o, d


def hit_plane(origin: np.ndarray, dirs: np.ndarray, point: np.ndarray, normal: np.ndarray,
              axis_u: np.ndarray) -> Hit:
    """A plane through `point` with unit `normal`; uv along `axis_u` and normal x axis_u."""
    n = np.asarray(normal, float)
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((np.asarray(point, float) - origin) @ n) / denom
    t = np.where((t > 1e-6) & np.isfinite(t), t, INF)
    p = origin + dirs * np.where(np.isfinite(t), t, 0.0)[:, None] - point
    axis_v = np.cross(n, axis_u)
    uv = np.stack([p @ axis_u, p @ axis_v], axis=-1)
    return Hit(t, np.tile(n, (len(t), 1)), uv, np.zeros(len(t), np.int8))


def hit_elliptic_cylinder(origin: np.ndarray, dirs: np.ndarray, centre: np.ndarray,
                          radii_mm: tuple[float, float], height_mm: float,
                          R_world_from_local: np.ndarray) -> Hit:
    """A capped elliptic cylinder, axis along local y, radii along local x and z.

    uv: (arc length around the axis from the local -z direction (the front), local y).
    """
    rx, rz = radii_mm
    o, d = _local(origin, dirs, np.asarray(centre, float), R_world_from_local)
    a = (d[:, 0] / rx) ** 2 + (d[:, 2] / rz) ** 2
    b = 2.0 * (o[0] * d[:, 0] / rx**2 + o[2] * d[:, 2] / rz**2)
    c = (o[0] / rx) ** 2 + (o[2] / rz) ** 2 - 1.0
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(disc)
        t_side = np.where(disc >= 0, (-b - sq) / (2.0 * a), INF)
        # The ray starts outside (cameras are), so the near root is the entry point.
    y_side = o[1] + t_side * d[:, 1]
    side_ok = (t_side > 1e-6) & (np.abs(y_side) <= height_mm / 2.0)
    t_side = np.where(side_ok, t_side, INF)
    t = t_side
    part = np.zeros(len(t), np.int8)
    for k, y_cap in ((1, -height_mm / 2.0), (2, height_mm / 2.0)):
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (y_cap - o[1]) / d[:, 1]
        px = o[0] + tc * d[:, 0]
        pz = o[2] + tc * d[:, 2]
        ok = (tc > 1e-6) & ((px / rx) ** 2 + (pz / rz) ** 2 <= 1.0) & (tc < t)
        t = np.where(ok, tc, t)
        part = np.where(ok, k, part).astype(np.int8)
    tt = np.where(np.isfinite(t), t, 0.0)
    p = o + tt[:, None] * d
    n_local = np.zeros_like(p)
    n_local[:, 0] = p[:, 0] / rx**2
    n_local[:, 2] = p[:, 2] / rz**2
    n_local[part == 1] = (0.0, -1.0, 0.0)
    n_local[part == 2] = (0.0, 1.0, 0.0)
    n_local /= np.maximum(np.linalg.norm(n_local, axis=1, keepdims=True), 1e-12)
    azimuth = np.arctan2(p[:, 0] / rx, -p[:, 2] / rz)
    uv = np.stack([azimuth * 0.5 * (rx + rz), p[:, 1]], axis=-1)
    return Hit(t, n_local @ np.asarray(R_world_from_local).T, uv, part)


def hit_capsule(origin: np.ndarray, dirs: np.ndarray, a: np.ndarray, b: np.ndarray,
                radius_mm: float) -> Hit:
    """A capsule (cylinder a->b with hemispherical ends) of one radius.

    uv: (arc length around the axis, distance along the axis from a, mm).
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ba = b - a
    length = float(np.linalg.norm(ba))
    axis = ba / max(length, 1e-9)
    oa = origin - a
    # Infinite cylinder about the axis first, then the two end spheres.
    d_par = dirs @ axis
    d_perp = dirs - d_par[:, None] * axis
    o_par = oa @ axis
    o_perp = oa - o_par * axis
    qa = np.sum(d_perp * d_perp, axis=1)
    qb = 2.0 * (d_perp @ o_perp)
    qc = o_perp @ o_perp - radius_mm**2
    disc = qb * qb - 4.0 * qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        t_cyl = np.where(disc >= 0, (-qb - np.sqrt(disc)) / (2.0 * qa), INF)
    s = o_par + t_cyl * d_par
    t = np.where((t_cyl > 1e-6) & (s >= 0) & (s <= length), t_cyl, INF)
    for centre in (a, b):
        oc = origin - centre
        sb = dirs @ oc
        sa = np.sum(dirs * dirs, axis=1)
        sc = oc @ oc - radius_mm**2
        sdisc = sb * sb - sa * sc
        with np.errstate(invalid="ignore"):
            ts = np.where(sdisc >= 0, (-sb - np.sqrt(sdisc)) / sa, INF)
        t = np.where((ts > 1e-6) & (ts < t), ts, t)
    tt = np.where(np.isfinite(t), t, 0.0)
    p = origin + tt[:, None] * dirs
    along = np.clip((p - a) @ axis, 0.0, length)
    closest = a + along[:, None] * axis
    n = p - closest
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    ref = np.array([0.0, 0.0, -1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = ref - (ref @ axis) * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    around = np.arctan2(n @ e2, n @ e1) * radius_mm
    return Hit(t, n, np.stack([around, along], axis=-1), np.zeros(len(t), np.int8))


def hit_ellipsoid(origin: np.ndarray, dirs: np.ndarray, centre: np.ndarray,
                  radii_mm: tuple[float, float, float], R_world_from_local: np.ndarray) -> Hit:
    """An ellipsoid with semi-axes `radii_mm` along the local axes. uv: local (x, y) in mm."""
    r = np.asarray(radii_mm, float)
    o, d = _local(origin, dirs, np.asarray(centre, float), R_world_from_local)
    o_s = o / r
    d_s = d / r
    qa = np.sum(d_s * d_s, axis=1)
    qb = 2.0 * (d_s @ o_s)
    qc = o_s @ o_s - 1.0
    disc = qb * qb - 4.0 * qa * qc
    with np.errstate(invalid="ignore"):
        t = np.where(disc >= 0, (-qb - np.sqrt(disc)) / (2.0 * qa), INF)
    t = np.where(t > 1e-6, t, INF)
    tt = np.where(np.isfinite(t), t, 0.0)
    p = o + tt[:, None] * d
    n_local = p / r**2
    n_local /= np.maximum(np.linalg.norm(n_local, axis=1, keepdims=True), 1e-12)
    return Hit(t, n_local @ np.asarray(R_world_from_local).T, p[:, :2],
               np.zeros(len(t), np.int8))


# ---------------------------------------------------------------------------- shading


def lambert(normal: np.ndarray, light_dir: np.ndarray, *, ambient: float, diffuse: float
            ) -> np.ndarray:
    """Shading factor (N,) for unit normals and a unit direction towards the light."""
    return ambient + diffuse * np.clip(normal @ light_dir, 0.0, None)


def sample_texture(texture: np.ndarray, uv_mm: np.ndarray, mm_per_texel: float) -> np.ndarray:
    """Bilinear, wrapping lookup of a (h, w, 3) float32 texture at surface coordinates (N, 2)."""
    h, w = texture.shape[:2]
    x = uv_mm[:, 0] / mm_per_texel
    y = uv_mm[:, 1] / mm_per_texel
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    x0 = x0.astype(np.int64) % w
    y0 = y0.astype(np.int64) % h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    top = texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx
    bottom = texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def smooth_noise(rng: np.random.Generator, size: int, scales_px: tuple[float, ...],
                 weights: tuple[float, ...]) -> np.ndarray:
    """Tileable multi-scale noise (size, size) float32, zero mean, unit-ish amplitude."""
    out = np.zeros((size, size), np.float32)
    freq = np.fft.fftfreq(size)
    f2 = freq[:, None] ** 2 + freq[None, :] ** 2
    for scale, weight in zip(scales_px, weights, strict=True):
        base = rng.standard_normal((size, size))
        if scale > 0:
            # Gaussian blur by FFT: periodic, so the texture tiles without seams.
            base = np.fft.ifft2(np.fft.fft2(base) * np.exp(-2 * np.pi**2 * scale**2 * f2)).real
        std = float(base.std()) or 1.0
        out += (weight * base / std).astype(np.float32)
    return out


def filtered_checker(a: np.ndarray, b: np.ndarray, wa: np.ndarray, wb: np.ndarray) -> np.ndarray:
    """Box-filtered checkerboard in [0, 1] (1 = white square) at coordinates in squares.

    `wa`, `wb` are the pixel footprint in squares; the square wave's integral is exact, so
    the rendered corners are anti-aliased without any shift.
    """
    def filtered_wave(x: np.ndarray, w: np.ndarray) -> np.ndarray:
        # Integral of the +-1 square wave of period 2 is a triangle wave.
        def tri(y: np.ndarray) -> np.ndarray:
            f = np.mod(y, 2.0)
            return np.where(f < 1.0, f, 2.0 - f)
        w = np.maximum(w, 1e-6)
        return (tri(x + w / 2) - tri(x - w / 2)) / w

    return 0.5 + 0.5 * filtered_wave(a, wa) * filtered_wave(b, wb)
