"""Levenberg-Marquardt fits of model edge samples to an observed edge image.

``EdgeFit`` holds one model, one distance tensor and the camera, and runs the improved solver's two
stages from a start pose (``vtloc.frontends.edges.improved.solve`` chooses the starts and turns the result
into a measurement):
1. ``run``, the basin stage: the distance-tensor residual of each visible sample under a Huber loss, with
   the analytic Jacobian ∇D · ∂u/∂ξ (``projection``), the samples' image orientations held fixed
   within a step, and visibility refreshed every few iterations when the pose has moved.
2. ``finish``: a signed point-to-line residual against the nearest same-orientation sub-pixel edge point,
   re-associated every iteration, which removes the tensor's half-pixel grid bias.
Both accept a step only if it lowers the robust cost, and stop when a step, the achieved decrease, or the
decrease the Gauss-Newton model promises falls below the tolerances. An optional soft prior ties the
object's z axis to the table normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtloc.frontends.edges.projection import linearize, project, projected_line_angle, se3_exp
from vtloc.frontends.edges.settings import ImprovedSettings


@dataclass
class FitRun:
    """One LM run: the pose reached, the model samples visible there (points and edge directions in the
    obj frame), whether it converged, the iterations it took, and why it stopped if it did not."""

    cam_T_obj: np.ndarray
    points: np.ndarray
    directions: np.ndarray
    converged: bool
    iterations: int
    reason: str


@dataclass
class FitFinish:
    """The finishing stage: the refined pose, its residuals and Jacobian per sample, which samples found a
    matching edge, and the iterations it took."""

    cam_T_obj: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    found: np.ndarray
    iterations: int


def huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def huber_cost(r: np.ndarray, k: float, weights: np.ndarray | None = None) -> float:
    a = np.abs(r)
    rho = np.where(a <= k, 0.5 * a**2, k * (a - 0.5 * k))
    return float(np.sum(rho if weights is None else rho * weights))


class EdgeFit:
    """LM runs of one model against one distance tensor; holds the visible set and diagnostics."""

    def __init__(self, tensor, model, K, width, height, settings, up_prior=None):
        self.tensor, self.model, self.K, self.w, self.h, self.s = tensor, model, K, width, height, settings
        self.renders = 0
        self.up_prior = up_prior   # None or (up_cam unit 3-vector, sigma rad)
        self._up_basis = None

    def prior_terms(self, T: np.ndarray, scale: float | None = None):
        """The table-normal prior as a 2-D residual and its 2×6 Jacobian, in units of ``scale``/σ.

        The residual is the object's z axis in the camera frame minus the known table normal, on the
        plane perpendicular to that normal; ∂(R Exp(ω) e_z)/∂ω = −R [e_z]×.
        """
        if self.up_prior is None:
            return np.zeros(0), np.zeros((0, 6))
        up, sigma = self.up_prior
        k = (self.s.up_prior_px if scale is None else scale) / sigma
        if self._up_basis is None:
            self._up_basis = _perpendicular_basis(up)
        B = self._up_basis
        R = T[:3, :3]
        r = B @ (R[:, 2] - up) * k
        J = np.zeros((2, 6))
        J[:, :3] = B @ (R @ _MINUS_SKEW_EZ) * k
        return r, J

    def _visible(self, T, occlusion: bool = True):
        if occlusion:
            self.renders += 1
        idx = self.model.visible(T, self.K, self.w, self.h, occlusion=occlusion)
        if len(idx) > self.s.max_samples:
            idx = idx[np.linspace(0, len(idx) - 1, self.s.max_samples).round().astype(int)]
        self.idx = idx
        return self.model.samples.points[idx], self.model.samples.directions[idx]

    @property
    def idx(self) -> np.ndarray:
        """Indices of the model samples in use (the current visible set)."""
        return self._idx

    @idx.setter
    def idx(self, idx: np.ndarray) -> None:
        self._idx = idx
        self._outline = self.model.silhouette_test(idx)    # gathered once per visible set

    def sample_weights(self, T) -> np.ndarray:
        """Per-sample weights: 1 on the outline, ``crease_weight`` on creases (they may not show)."""
        return np.where(self._outline(T), 1.0, self.s.crease_weight)

    def run(self, T0: np.ndarray, max_iterations: int, occlusion: bool = True, lam: float = 1e-3):
        """LM on the distance tensor from T0 (a ``FitRun``: the pose, its visible samples, convergence).

        Without ``occlusion`` visibility is by facing only (no depth buffer): cheap enough to screen starts.
        ``lam`` is the starting damping; the last one is left in ``self.lam``, so that a run continued
        from a screened start picks up where it stopped instead of rediscovering the damping.
        """
        s = self.s
        T = T0.copy()
        self.lam = lam
        converged = False
        it = 0
        P, D = self._visible(T, occlusion)
        T_seen = T
        if len(P) < s.min_samples:
            return FitRun(T, P, D, False, it, f"only {len(P)} model edge samples visible at the start pose")
        for it in range(1, max_iterations + 1):
            if it > 1 and (it - 1) % s.refresh_every == 0 and _moved(T_seen, T, s.refresh_rad, s.refresh_m):
                P, D = self._visible(T, occlusion)
                T_seen = T
                if len(P) < s.min_samples:
                    return FitRun(T, P, D, False, it, f"only {len(P)} model edge samples visible")
            # The samples' image orientations are held fixed within a step.
            uv, J_uv, angles = linearize(P, D, T, self.K)
            r, grad = self.tensor.lookup(uv, angles)
            J = np.matmul(grad[:, None, :], J_uv)[:, 0]      # ∇D · ∂u/∂ξ
            rp, Jp = self.prior_terms(T)
            sw = self.sample_weights(T)
            cost = huber_cost(r, s.huber_px, sw) + 0.5 * float(rp @ rp)
            w = huber_weights(r, s.huber_px) * sw
            H = J.T @ (w[:, None] * J) + Jp.T @ Jp
            g = J.T @ (w * r) + Jp.T @ rp
            accepted = False
            while lam < 1e8:
                A = H + lam * np.diag(np.diag(H) + 1e-9)
                try:
                    delta = -np.linalg.solve(A, g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                # Converged when even the quadratic model promises less than the tolerance: raising
                # λ only shrinks the step further, and each try costs a lookup, for a gain that the
                # accepted-step test below would call converged anyway.
                if _small_step(delta, s) or _predicted_decrease(H, g, delta) < s.cost_tol * cost:
                    break
                T_new = T @ se3_exp(delta)
                r_new = self.tensor.lookup_distance(project(P, T_new, self.K), angles)
                rp_new, _ = self.prior_terms(T_new)
                cost_new = huber_cost(r_new, s.huber_px, sw) + 0.5 * float(rp_new @ rp_new)
                if cost_new < cost:
                    T, lam, accepted = T_new, max(lam / 10, 1e-7), True
                    break
                lam *= 10
            if not accepted:
                converged = True      # no step lowers the cost: a minimum, at this tolerance
                break
            if _small_step(delta, s) or cost - cost_new < s.cost_tol * cost:
                converged = True
                break
        self.lam = lam
        if not converged:
            return FitRun(T, P, D, False, it, f"no convergence within {max_iterations} iterations")
        return FitRun(T, P, D, True, it, "")

    def finish(self, T: np.ndarray, P: np.ndarray, D: np.ndarray):
        """Signed point-to-line refinement against the nearest same-orientation sub-pixel edge point.

        The distance tensor sits on the pixel grid, so its minimum is off by up to half a pixel where
        Canny marked one side of a step; this finish removes that bias. Associations are redone every
        iteration (ICP-style) and a step is kept only if it lowers the robust cost.
        Returns (pose, signed residuals, Jacobian, inlier mask over the samples, iterations).
        """
        s = self.s
        lam = 1e-4
        it = 0
        r, J, found = self._point_to_line(T, P, D)
        for _ in range(s.finish_iterations):
            it += 1
            if found.sum() < s.min_samples:
                break
            sw = self.sample_weights(T) * found
            w = huber_weights(r, s.finish_huber_px) * sw
            rp, Jp = self.prior_terms(T, s.finish_prior_px)
            H = J.T @ (w[:, None] * J) + Jp.T @ Jp
            g = J.T @ (w * r) + Jp.T @ rp
            delta = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            # Settled (the same rules as the basin stage): a negligible step or promised gain.
            cost = huber_cost(r, s.finish_huber_px, sw) + 0.5 * float(rp @ rp)
            if _small_step(delta, s) or _predicted_decrease(H, g, delta) < s.cost_tol * cost:
                break
            T_new = T @ se3_exp(delta)
            r_new, _, found_new = self._point_to_line(T_new, P, D, jacobian=False)
            rp_new, _ = self.prior_terms(T_new, s.finish_prior_px)
            # Compare on the samples matched both times, so a changed association cannot fake a gain.
            both = found & found_new
            cost_new = huber_cost(r_new[both], s.finish_huber_px, sw[both]) + 0.5 * float(rp_new @ rp_new)
            cost = huber_cost(r[both], s.finish_huber_px, sw[both]) + 0.5 * float(rp @ rp)
            if cost_new >= cost:
                lam *= 10
                if lam > 1e4:
                    break
                continue          # same pose: its residuals and Jacobian stand
            T, lam = T_new, max(lam / 10, 1e-8)
            r, J, found = self._point_to_line(T, P, D)
            if cost - cost_new < s.cost_tol * cost:
                break
        return FitFinish(T, r, J, found, it)

    def _point_to_line(self, T, P, D, jacobian: bool = True):
        if jacobian:
            uv, J_uv, angles = linearize(P, D, T, self.K)
        else:
            uv, J_uv, angles = project(P, T, self.K), None, projected_line_angle(P, D, T, self.K)
        q, n, found = self.tensor.nearest_edges(uv, angles, self.s.finish_gate_px)
        r = np.einsum("nk,nk->n", n, uv - q)
        r[~found] = 0.0
        if J_uv is None:
            return r, None, found
        J = np.matmul(n[:, None, :], J_uv)[:, 0]
        J[~found] = 0.0
        return r, J, found


def _small_step(delta: np.ndarray, s: ImprovedSettings) -> bool:
    return bool(np.linalg.norm(delta[:3]) < s.step_tol_rad and np.linalg.norm(delta[3:]) < s.step_tol_m)


def _predicted_decrease(H: np.ndarray, g: np.ndarray, delta: np.ndarray) -> float:
    """Cost decrease the Gauss-Newton model predicts for a step (positive for a damped LM step)."""
    return float(-(g @ delta) - 0.5 * delta @ H @ delta)


_MINUS_SKEW_EZ = -np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])   # −[e_z]×


def _perpendicular_basis(n: np.ndarray) -> np.ndarray:
    """2×3 orthonormal rows spanning the plane perpendicular to unit vector n."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.vstack([b1, np.cross(n, b1)])


def _moved(A: np.ndarray, B: np.ndarray, rad: float, m: float) -> bool:
    dR = A[:3, :3].T @ B[:3, :3]
    angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
    return bool(angle > rad or np.linalg.norm(A[:3, 3] - B[:3, 3]) > m)
