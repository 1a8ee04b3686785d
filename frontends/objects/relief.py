"""Boolean-free solid builders and relief patterns shared by the procedural objects.

trimesh's booleans need a backend that is not installed, so every procedural object is built from two
watertight primitives generated here:
- a height-field slab: a top surface z = h(x, y) over a footprint, vertical walls and a flat bottom
  at z = 0 (the table);
- a solid of revolution about the x axis with a radius r(x, θ), which carries helical threads and knurls.
Builders work in millimetres (the scale relief is designed at) and return meshes in metres.
Sample grids are non-uniform: fine only where a GelSight will touch, so meshes stay small.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

MM = 1e-3  # metres per millimetre

HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------------------------------
# Sampling


def axis_samples(lo: float, hi: float, coarse: float, fine: tuple = (), breaks: tuple = ()) -> np.ndarray:
    """Sorted samples on [lo, hi]: spacing ``coarse``, ``step`` inside each ``(a, b, step)`` band of
    ``fine``, plus the exact ``breaks`` (feature edges), with near-duplicates merged."""
    coarse_pts = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / coarse)) + 1))
    keep = np.ones(coarse_pts.shape, dtype=bool)
    pieces, min_step = [], coarse
    for a, b, step in fine:
        a, b = max(a, lo), min(b, hi)
        if b <= a:
            continue
        keep &= (coarse_pts < a) | (coarse_pts > b)  # the band's own samples replace coarse ones
        pieces.append(np.linspace(a, b, max(2, int(np.ceil((b - a) / step)) + 1)))
        min_step = min(min_step, step)
    pts = np.concatenate([coarse_pts[keep], [lo, hi], *pieces, np.clip(np.asarray(breaks, float), lo, hi)])
    pts = np.unique(pts)
    merged = [pts[0]]
    for p in pts[1:]:
        if p - merged[-1] > 0.2 * min_step:
            merged.append(p)
    merged[-1] = hi
    return np.asarray(merged)


def _quads(a, b, c, d) -> np.ndarray:
    """Two triangles per quad a-b-c-d (counter-clockwise seen from outside)."""
    a, b, c, d = (np.asarray(i).ravel() for i in (a, b, c, d))
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _finish(vertices_mm: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices_mm * MM, faces, process=False)
    if mesh.volume < 0:  # built with inward winding: flip it all at once
        mesh.invert()
    return mesh


# ----------------------------------------------------------------------------------------------------
# Primitives


def heightfield_solid(s: np.ndarray, t: np.ndarray, height: HeightFn, t_lo=None, t_hi=None,
                      transpose: bool = False) -> trimesh.Trimesh:
    """A watertight slab whose top is ``z = height(x, y)`` (mm, > 0) and whose bottom is z = 0.

    The footprint is s ∈ [s0, s_end] and, per s sample, the t samples stretched onto [t_lo, t_hi]
    (arrays over s; default: t's own range). ``transpose`` builds with s along y instead of x.
    """
    s, t = np.asarray(s, float), np.asarray(t, float)
    ns, nt = len(s), len(t)
    if ns < 3 or nt < 2:
        raise ValueError("heightfield_solid needs at least 3 x 2 samples")
    t_lo = np.full(ns, t[0]) if t_lo is None else np.asarray(t_lo, float)
    t_hi = np.full(ns, t[-1]) if t_hi is None else np.asarray(t_hi, float)
    unit = (t - t[0]) / (t[-1] - t[0])
    S = np.repeat(s[:, None], nt, 1)
    T = t_lo[:, None] + unit[None, :] * (t_hi - t_lo)[:, None]
    X, Y = (T, S) if transpose else (S, T)
    Z = np.asarray(height(X, Y), float)
    if np.any(Z <= 0):
        raise ValueError("heightfield_solid: heights must be positive")

    top = np.arange(ns * nt).reshape(ns, nt)
    n_top = ns * nt
    # bottom vertices: both long edges, then the two end edges' interior samples
    lo_b = n_top + np.arange(ns)
    hi_b = n_top + ns + np.arange(ns)
    start_b = np.concatenate([[lo_b[0]], n_top + 2 * ns + np.arange(nt - 2), [hi_b[0]]])
    end_b = np.concatenate([[lo_b[-1]], n_top + 2 * ns + (nt - 2) + np.arange(nt - 2), [hi_b[-1]]])
    bottom_xy = np.concatenate([
        np.stack([S[:, 0], T[:, 0]], 1), np.stack([S[:, -1], T[:, -1]], 1),
        np.stack([S[0, 1:-1], T[0, 1:-1]], 1), np.stack([S[-1, 1:-1], T[-1, 1:-1]], 1),
    ])
    if transpose:
        bottom_xy = bottom_xy[:, ::-1]
    vertices = np.concatenate([
        np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1),
        np.column_stack([bottom_xy, np.zeros(len(bottom_xy))]),
    ])

    faces = [
        _quads(top[:-1, :-1], top[1:, :-1], top[1:, 1:], top[:-1, 1:]),             # top, +z
        _quads(top[:-1, 0], lo_b[:-1], lo_b[1:], top[1:, 0]),                        # lo wall
        _quads(top[1:, -1], hi_b[1:], hi_b[:-1], top[:-1, -1]),                      # hi wall
        _quads(top[0, 1:], start_b[1:], start_b[:-1], top[0, :-1]),                  # start wall
        _quads(top[-1, :-1], end_b[:-1], end_b[1:], top[-1, 1:]),                    # end wall
    ]
    # bottom, -z: quads between interior columns, fans onto the subdivided end edges
    i = np.arange(1, ns - 2)
    faces.append(_quads(lo_b[i], hi_b[i], hi_b[i + 1], lo_b[i + 1]))
    j = np.arange(nt - 1)
    faces.append(np.stack([start_b[j], start_b[j + 1], np.full(nt - 1, lo_b[1])], 1))
    faces.append(np.array([[lo_b[1], hi_b[0], hi_b[1]]]))
    faces.append(np.stack([np.full(nt - 1, lo_b[-2]), end_b[j + 1], end_b[j]], 1))
    faces.append(np.array([[lo_b[-2], hi_b[-2], hi_b[-1]]]))
    faces = np.concatenate(faces)
    if transpose:  # swapping x and y mirrors the solid: restore outward winding
        faces = faces[:, ::-1]
    return _finish(vertices, faces)


def revolved_solid(x: np.ndarray, n_theta: int, radius: Callable[[np.ndarray, np.ndarray], np.ndarray],
                   axis_z: float) -> trimesh.Trimesh:
    """A watertight solid around the line (y=0, z=axis_z) along x, with radius ``radius(X, Θ)`` (mm).

    Θ = 0 points up (+z) and grows toward +y, so the top of the solid is the Θ = 0 seam-free row.
    """
    x = np.asarray(x, float)
    theta = np.arange(n_theta) * (2 * np.pi / n_theta)
    X, TH = np.meshgrid(x, theta, indexing="ij")
    R = np.asarray(radius(X, TH), float)
    if np.any(R <= 0):
        raise ValueError("revolved_solid: radii must be positive")
    ring = np.stack([X, R * np.sin(TH), axis_z + R * np.cos(TH)], -1).reshape(-1, 3)
    nx = len(x)
    idx = np.arange(nx * n_theta).reshape(nx, n_theta)
    nxt = np.roll(idx, -1, axis=1)
    c0, c1 = nx * n_theta, nx * n_theta + 1
    vertices = np.concatenate([ring, [[x[0], 0.0, axis_z], [x[-1], 0.0, axis_z]]])
    faces = np.concatenate([
        _quads(idx[:-1], idx[1:], nxt[1:], nxt[:-1]),
        np.stack([np.full(n_theta, c0), idx[0], nxt[0]], 1),
        np.stack([np.full(n_theta, c1), nxt[-1], idx[-1]], 1),
    ])
    return _finish(vertices, faces)


def combine(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    """Concatenate watertight parts that may overlap (no booleans available): each part stays closed."""
    return trimesh.util.concatenate(list(meshes))


# ----------------------------------------------------------------------------------------------------
# Shape functions (all in mm)


def smoothstep(e0: float, e1: float, x):
    """0 below e0, 1 above e1, C¹ in between (e1 < e0 gives the falling step)."""
    u = np.clip((np.asarray(x, float) - e0) / (e1 - e0), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def box_mask(X, Y, x0, x1, y0, y1, ramp: float = 0.1):
    """≈1 inside the rectangle, 0 outside, with edges ramped over ``ramp`` mm (centred on the edge)."""
    h = ramp / 2
    return (smoothstep(x0 - h, x0 + h, X) * smoothstep(x1 + h, x1 - h, X)
            * smoothstep(y0 - h, y0 + h, Y) * smoothstep(y1 + h, y1 - h, Y))


def disc_mask(X, Y, cx, cy, r, ramp: float = 0.1):
    rho = np.hypot(X - cx, Y - cy)
    return smoothstep(r + ramp / 2, r - ramp / 2, rho)


def rounded_end_width(s, s0, s1, half_width, end_radius):
    """Half-width along s of a stadium-like footprint whose ends are rounded with ``end_radius``."""
    s = np.asarray(s, float)
    d = np.minimum(s - s0, s1 - s)  # distance to the nearer end
    inside = np.clip(end_radius - d, 0.0, None)
    return (half_width - end_radius) + np.sqrt(np.clip(end_radius**2 - inside**2, 0.0, None))


def crowned(Y, half_width, top, side, flat_half):
    """A cross-section: flat top for |y| < flat_half, rounded down to ``side`` height at |y| = half_width."""
    half_width = np.asarray(half_width, float)
    flat_half = np.minimum(flat_half, 0.5 * half_width)  # narrowing ends stay rounded
    u = np.clip((np.abs(Y) - flat_half) / np.maximum(half_width - flat_half, 1e-9), 0.0, 1.0)
    return side + (top - side) * np.sqrt(1.0 - u**2)


def ridges(u, period: float, depth: float):
    """Rounded parallel ridges across u: 0 at the valleys, ``depth`` at the crests."""
    return depth * 0.5 * (1.0 - np.cos(2 * np.pi * np.asarray(u, float) / period))


def sawtooth_teeth(u, period: float, depth: float, rise: float = 0.7):
    """Asymmetric teeth (a rack): height rises over ``rise`` of the period and falls over the rest."""
    phase = np.mod(np.asarray(u, float) / period, 1.0)
    up = phase / rise
    down = (1.0 - phase) / (1.0 - rise)
    return depth * np.where(phase < rise, up, down)


def trapezoid_wave(phase, crest: float, root: float):
    """A periodic 0..1 profile over phase ∈ [0, 1): flat ``crest`` at 1, flat ``root`` at 0, straight flanks.

    Used for the ISO thread: its flanks are straight and its crest and root truncated.
    """
    p = np.mod(phase, 1.0)
    flank = (1.0 - crest - root) / 2.0
    rise = np.clip((p - root / 2) / flank, 0.0, 1.0)
    fall = np.clip((1.0 - root / 2 - p) / flank, 0.0, 1.0)
    return np.minimum(rise, fall)


def random_texture(X, Y, depth: float, seed: int, wavelength=(0.8, 2.0), n_waves: int = 24):
    """Band-limited pseudo-random bumps spanning [0, depth]: a patch with no translational symmetry."""
    rng = np.random.default_rng(seed)
    lam = rng.uniform(*wavelength, n_waves)
    ang = rng.uniform(0, np.pi, n_waves)
    ph = rng.uniform(0, 2 * np.pi, n_waves)
    acc = np.zeros(np.shape(X))
    for k in range(n_waves):
        acc += np.cos(2 * np.pi / lam[k] * (np.cos(ang[k]) * X + np.sin(ang[k]) * Y) + ph[k])
    # normalize by the theoretical bound, so the range is fixed without looking at the samples
    return depth * 0.5 * (1.0 + np.clip(acc / (3.0 * np.sqrt(n_waves / 2)), -1.0, 1.0))  # ±3σ
