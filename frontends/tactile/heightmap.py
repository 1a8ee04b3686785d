"""Point-to-plane residuals of a touch against a rendered height map, with analytic Jacobians.

Rendering costs tens of ms on a CPU rasterizer, so each Gauss-Newton level renders the mesh once, at a
reference pose T0, into a height map (and normal map) a little larger than the contact. For a trial pose
T, each measured surface point p (gel frame) is carried to where it sits relative to the mesh at T0,
p' = T0 · T⁻¹ · p, and compared with the reference surface q at p'’s (x, y):

- depth, point-to-plane: r_d = n · (p' − q), with n the reference normal there (mm);
- normal: r_n = R R0ᵀ N0(p') − N_S, the model normal turned to T minus the measured one,
  so |r_n|² = 2(1 − ⟨N_R, N_S⟩), the paper's normal term. Its Jacobian is the turn with the object only:
  the slide of the normal field along the surface is left out on purpose, because on a faceted mesh its
  gradient is a train of spikes at facet edges that would claim information (e.g. along a ridge) that
  the geometry does not hold. Translation information comes from the depth term alone.

Jacobians are for GTSAM's right perturbation T·Exp(ξ), ξ = [ω (rad), v (m)]. With o = T⁻¹p (obj frame,
mm), dp' = −R0 (ω × o + 1000 v), so dr_d = −[(o × m)ᵀ, 1000 mᵀ] ξ with m = R0ᵀ n (exact at r_d = 0, the
point-to-plane approximation elsewhere); the normal's Jacobian is R(ω × m0), m0 = R0ᵀ N0(p').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtloc.frontends.gelsight.view import GelRenderer, GelView, downsample
from vtloc.frontends.tactile.inputs import TouchMaps


@dataclass
class Linearization:
    r_d: np.ndarray          # N depth residuals (mm)
    r_n: np.ndarray          # N×3 normal residuals
    J_d: np.ndarray | None   # N×6, mm per [rad, m]
    J_n: np.ndarray | None   # N×3×6
    n_mask: int              # contact pixels
    n_hit: int               # of those, how many the model covers
    used: np.ndarray | None = None   # bool per input point: which rows the residuals hold

    @property
    def hit_fraction(self) -> float:
        return self.n_hit / max(1, self.n_mask)


class HeightModel:
    """The mesh rendered once at ``T0`` over ``view``: height, normals and their in-plane gradients."""

    def __init__(self, T0: np.ndarray, view: GelView, z_mm: np.ndarray, normals: np.ndarray, hit: np.ndarray):
        self.T0 = np.asarray(T0, dtype=np.float64)
        self.view = view
        self.z = np.asarray(z_mm, dtype=np.float64)
        self.N = np.asarray(normals, dtype=np.float64)
        self.hit = np.asarray(hit, dtype=bool)
        # One stack of every channel that is interpolated: z and N.
        self._stack = np.nan_to_num(np.concatenate([self.z[..., None], self.N], axis=-1))

    @classmethod
    def render(cls, renderer: GelRenderer, T0: np.ndarray, view: GelView) -> HeightModel:
        geo = renderer.render(T0, view)
        return cls(T0, view, geo.z_mm, geo.normals, geo.hit)

    def coarser(self) -> HeightModel:
        """The next pyramid level by 2×2 block means (a block counts as hit only if all four pixels are).

        Block centres coincide with the coarser level's pixel centres, so this stands in for a render.
        """
        v = self.view
        h, w = v.height // 2, v.width // 2
        hit = self.hit[: 2 * h, : 2 * w].reshape(h, 2, w, 2).all(axis=(1, 3))
        z = downsample(np.where(self.hit, self.z, 0.0)[: 2 * h, : 2 * w], 1)
        N = downsample(np.nan_to_num(self.N)[: 2 * h, : 2 * w], 1)
        N /= np.maximum(np.linalg.norm(N, axis=-1, keepdims=True), 1e-12)
        cx = v.cx_mm + (2 * w - v.width) * v.pixmm / 2   # a dropped odd column/row shifts the centre
        cy = v.cy_mm + (2 * h - v.height) * v.pixmm / 2
        z[~hit] = np.nan
        N[~hit] = np.nan
        return HeightModel(self.T0, GelView(w, h, 2 * v.pixmm, cx, cy), z, N, hit)

    def sample(self, x: np.ndarray, y: np.ndarray):
        """Bilinear z and N at gel (x, y) mm, and where all four neighbours are on the mesh."""
        v = self.view
        fu = (x - v.cx_mm) / v.pixmm + (v.width - 1) / 2
        fv = (y - v.cy_mm) / v.pixmm + (v.height - 1) / 2
        u0 = np.floor(fu).astype(np.int64)
        v0 = np.floor(fv).astype(np.int64)
        inside = (u0 >= 0) & (v0 >= 0) & (u0 < v.width - 1) & (v0 < v.height - 1)
        u0, v0 = np.clip(u0, 0, v.width - 2), np.clip(v0, 0, v.height - 2)
        a, b = (fu - u0)[:, None], (fv - v0)[:, None]
        S, hit = self._stack, self.hit
        out = ((1 - a) * (1 - b)) * S[v0, u0] + (a * (1 - b)) * S[v0, u0 + 1] \
            + ((1 - a) * b) * S[v0 + 1, u0] + (a * b) * S[v0 + 1, u0 + 1]
        ok = inside & hit[v0, u0] & hit[v0, u0 + 1] & hit[v0 + 1, u0] & hit[v0 + 1, u0 + 1]
        N = out[:, 1:4]
        N /= np.maximum(np.linalg.norm(N, axis=-1, keepdims=True), 1e-12)
        return out[:, 0], N, ok


def measured_points(maps: TouchMaps, max_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Contact pixels as gel-frame surface points (N×3 mm) and their measured normals (N×3).

    With ``max_points``, an even stride through the contact keeps the solve's cost bounded.
    """
    x, y = maps.view.xy_mm()
    m = maps.mask
    pts, nrm = np.column_stack([x[m], y[m], maps.z_mm[m]]), maps.normals[m]
    if max_points is not None and len(pts) > max_points:
        keep = np.linspace(0, len(pts) - 1, max_points).round().astype(np.int64)
        pts, nrm = pts[keep], nrm[keep]
    return pts, nrm


def linearize(model: HeightModel, T: np.ndarray, points: np.ndarray, normals_meas: np.ndarray,
              jacobians: bool = True) -> Linearization:
    """Residuals (and Jacobians) of the measured points against the model, the mesh at pose ``T``."""
    T = np.asarray(T, dtype=np.float64)
    R, t_mm = T[:3, :3], T[:3, 3] * 1000.0
    R0, t0_mm = model.T0[:3, :3], model.T0[:3, 3] * 1000.0
    o = (points - t_mm) @ R                      # Tᵀ p: the points in the obj frame (mm)
    p_ref = o @ R0.T + t0_mm                     # T0 · o
    z, n, ok = model.sample(p_ref[:, 0], p_ref[:, 1])
    o, p_ref, z, n = o[ok], p_ref[ok], z[ok], n[ok]
    r_d = n[:, 2] * (p_ref[:, 2] - z)            # n · (p' − q); q shares p'’s x, y
    B = R @ R0.T
    N_model = n @ B.T
    r_n = N_model - normals_meas[ok]
    if not jacobians:
        return Linearization(r_d, r_n, None, None, len(points), int(ok.sum()), ok)
    m = n @ R0                                   # R0ᵀ n
    J_d = -np.column_stack([_cross(o, m), 1000.0 * m])
    # The normal in T's gel frame is R·m0 with m0 = R0ᵀ N0(p'); turning: R(ω × m0) = −R [m0]× ω.
    m0 = n @ R0
    J_n = np.zeros((len(r_d), 3, 6))
    for k in range(3):
        J_n[:, :, k] = _cross(np.broadcast_to(R[:, k], m0.shape), m0 @ R.T)   # R(e_k × m0) = (R e_k) × (R m0)
    return Linearization(r_d, r_n, J_d, J_n, len(points), int(ok.sum()), ok)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b for N×3 arrays (np.cross's axis handling costs more than the arithmetic here)."""
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])
