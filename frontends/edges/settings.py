"""The improved edge solver's settings, shared by its start selection (``improved``) and its LM stages
(``fit``): the distance tensor, the robust loss, the iteration budget, the visibility refresh, the finish
and the covariance floors."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ImprovedSettings:
    n_bins: int = 6
    truncate_px: float = 15.0
    orientation_penalty_px: float = 4.0
    huber_px: float = 2.0
    inlier_px: float = 3.0
    max_iterations: int = 40
    initial_lambda: float = 1e-3      # LM damping at a start (relative to diag(H))
    refresh_every: int = 5            # iterations between visibility checks; refreshed only if the pose
    refresh_rad: float = 0.03         # moved by more than these since the last depth buffer
    refresh_m: float = 0.004
    screen_iterations: int = 4        # each start gets this many; only the best start goes on,
    close_ratio: float = 1.5          # with the runner-up when its cost is within this factor
    max_samples: int = 300            # per view, evenly thinned beyond this
    min_inlier_fraction: float = 0.5
    min_samples: int = 30
    step_tol_rad: float = 2e-5        # converged: a step below these, or a relative decrease < cost_tol
    step_tol_m: float = 2e-6
    cost_tol: float = 1e-3
    finish_iterations: int = 10
    crease_weight: float = 0.3        # creases may not show (lighting); the outline always does
    finish_huber_px: float = 1.0
    finish_gate_px: float = 3.0
    finish_prior_px: float = 2.0      # the same in the finish, whose residuals are smaller
    up_prior_px: float = 5.0          # a tilt of one up-prior sigma weighs like this residual (px)
    correlation_px: float = 5.0       # residual correlation length along an edge (bench-calibrated)
    floor_rot_rad: float = 2e-4       # covariance eigenvalue floors (std), applied in a unit-scaled space
    floor_trans_m: float = 5e-5
