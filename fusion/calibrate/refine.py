"""The joint hand-eye refinement in GTSAM: every camera's mount and intrinsics, the board's pose in the
world, over every corner of every frame held still.

The hand is not quite where forward kinematics says: the arm's absolute error is the same for all frames
of one hold (it follows the position), and the wrist's play differs from frame to frame. So the graph has
a true hand per hold (W_h, a prior at its FK pose with covariance Σ_hold) and per frame (H_f, a between
factor to its hold's W_h with covariance Σ_frame); each frame's corners are a board-view factor on
(B, H_f, X_c, K_c). The noise levels (pixel σ per camera, Σ_frame, Σ_hold) are not known beforehand:
they are estimated from the solution and the graph is solved again (three rounds; an EM iteration),
so that the marginal covariances of X_c and K_c, which the calibration reports as its σ, are honest.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np

from vtloc.factors.board import board_view_error, board_view_factor
from vtloc.factors.noise import diagonal_sigmas, gaussian_from_covariance
from vtloc.factors.pose3 import from_pose3, to_pose3
from vtloc.fusion.calibrate.board import BoardView

log = logging.getLogger(__name__)

ROUNDS = 3
FIXED_INTRINSICS_SIGMA = 1e-6          # px: "fixed" intrinsics are a prior this tight
FLOOR_RAD, FLOOR_M, FLOOR_PX = 1e-5, 1e-6, 0.02   # noise estimates never go below these
OFF_SIGMAS = 5.5                       # a hold this far off its kinematics (robust σ of the norm) is dropped
HUBER_K = 1.5


def B_(i=0):
    return gtsam.symbol("b", i)


def X_(c):
    return gtsam.symbol("x", c)


def K_(c):
    return gtsam.symbol("k", c)


def W_(h):
    return gtsam.symbol("w", h)


def H_(f):
    return gtsam.symbol("h", f)


@dataclass
class CameraInput:
    name: str
    K: np.ndarray                        # [fx, fy, cx, cy] of the rig
    dist: np.ndarray
    K_sigma: np.ndarray | None           # the prior's σ on K; None: fixed
    hand_T_cam: np.ndarray               # the start (closed form)
    frames: list[tuple[int, BoardView]]  # (hold index, view)
    closed_forms: list = field(default_factory=list)   # closed_form.ClosedForm, best first


@dataclass
class CameraRefined:
    name: str
    hand_T_cam: np.ndarray
    cov: np.ndarray                      # 6×6, X's tangent [ω, v] (camera frame, right perturbation)
    K: np.ndarray
    K_cov: np.ndarray
    sigma_px: float
    hold_rms_px: dict[int, float] = field(default_factory=dict)   # mean frame RMS after the solve, per hold


@dataclass
class Refined:
    cameras: dict[str, CameraRefined]
    world_T_board: np.ndarray
    world_T_hand_holds: dict[int, np.ndarray]
    sigma_frame: np.ndarray              # 6×6
    sigma_hold: np.ndarray               # 6 (diagonal σ)
    iterations: int
    dropped: dict[int, str] = field(default_factory=dict)   # hold -> why


def _frame_noise(n: int, sigma_px: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Isotropic.Sigma(2 * n, sigma_px)


def refine(cameras: list[CameraInput], holds: dict[int, np.ndarray], world_T_board: np.ndarray,
           corners_m: np.ndarray) -> Refined:
    """Solve the joint problem; ``holds`` maps hold index to its FK pose."""
    sigma_px = {c.name: 0.3 for c in cameras}
    sigma_frame, sigma_hold = _first_guess(cameras, holds, world_T_board)
    values = _initial(cameras, holds, world_T_board)
    # a robust first solve (Huber on the holds' priors), to find the holds far off their kinematics
    graph = _graph(cameras, holds, corners_m, sigma_px, sigma_frame, sigma_hold, robust=True)
    values, iterations = _solve(graph, values)
    dropped = _off_kinematics(holds, values)
    if dropped:
        holds = {h: T for h, T in holds.items() if h not in dropped}
        cameras = [dataclasses.replace(c, frames=[(h, v) for h, v in c.frames if h not in dropped]) for c in cameras]
        values = _initial(cameras, holds, from_pose3(values.atPose3(B_())),
                          [from_pose3(values.atPose3(X_(ci))) for ci in range(len(cameras))])
    for _ in range(ROUNDS):
        graph = _graph(cameras, holds, corners_m, sigma_px, sigma_frame, sigma_hold)
        values, n = _solve(graph, values)
        iterations += n
        sigma_px, sigma_frame, sigma_hold = _noise_update(cameras, holds, corners_m, values, graph)
    result = values
    graph = _graph(cameras, holds, corners_m, sigma_px, sigma_frame, sigma_hold)
    marginals = gtsam.Marginals(graph, result)
    out = {}
    B = result.atPose3(B_())
    for ci, c in enumerate(cameras):
        X, K = result.atPose3(X_(ci)), result.atVector(K_(ci))
        rms = {}
        for f, (h, v) in _frames(cameras, ci):
            err, _ = board_view_error(B, result.atPose3(H_(f)), X, K, corners_m[v.ids], v.pixels, c.dist, False)
            rms.setdefault(h, []).append(float(np.sqrt(np.mean(np.sum(err.reshape(-1, 2) ** 2, axis=1)))))
        out[c.name] = CameraRefined(c.name, from_pose3(X), np.asarray(marginals.marginalCovariance(X_(ci))),
                                    np.asarray(K, dtype=np.float64), np.asarray(marginals.marginalCovariance(K_(ci))),
                                    sigma_px[c.name], {h: float(np.mean(r)) for h, r in rms.items()})
    return Refined(out, from_pose3(B), {h: from_pose3(result.atPose3(W_(h))) for h in holds},
                   sigma_frame, sigma_hold, iterations, dropped)


def _solve(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[gtsam.Values, int]:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(60)
    params.setRelativeErrorTol(1e-7)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    return optimizer.optimize(), optimizer.iterations()


def _off_kinematics(holds: dict[int, np.ndarray], values: gtsam.Values) -> dict[int, str]:
    """Holds whose solved true hand is off FK by more than OFF_SIGMAS robust σ of all holds' offsets (a
    wrist loaded by a touch, a bump): the robust solve has not let them pull the others along."""
    dev = {h: gtsam.Pose3.Logmap(to_pose3(T).between(values.atPose3(W_(h)))) for h, T in holds.items()}
    rot = {h: float(np.linalg.norm(d[:3])) for h, d in dev.items()}
    trans = {h: float(np.linalg.norm(d[3:])) for h, d in dev.items()}
    # the norm of a 3-D Gaussian offset has median 1.54 σ
    s_rot = max(float(np.median(list(rot.values()))) / 1.54, FLOOR_RAD)
    s_trans = max(float(np.median(list(trans.values()))) / 1.54, FLOOR_M)
    log.debug("hold offsets after the robust solve: %s", {h: (round(float(np.degrees(rot[h])), 3),
                                                              round(1e3 * trans[h], 3)) for h in holds})
    out = {}
    for h in holds:
        if rot[h] > OFF_SIGMAS * s_rot or trans[h] > OFF_SIGMAS * s_trans:
            out[h] = (f"the hand was off its kinematics by {np.degrees(rot[h]):.2f}° and {1e3 * trans[h]:.2f} mm "
                      f"(the views' σ {np.degrees(s_rot):.3f}°, {1e3 * s_trans:.3f} mm): a loaded or bumped wrist")
    if len(out) > len(holds) // 3:   # not outliers any more: that is the noise
        return {}
    return out


def _first_guess(cameras, holds, world_T_board):
    """The noise from each frame's implied true hand against FK: within holds, and between them."""
    implied: dict[int, list[np.ndarray]] = {}
    for c in cameras:
        for h, v in c.frames:
            H = world_T_board @ np.linalg.inv(v.cam_T_board) @ np.linalg.inv(c.hand_T_cam)
            implied.setdefault(h, []).append(gtsam.Pose3.Logmap(to_pose3(holds[h]).between(to_pose3(H))))
    per_hold = [np.array(v) for v in implied.values()]
    within = np.concatenate([v - v.mean(axis=0) for v in per_hold])
    sigma_frame = np.cov(within.T) + np.diag([FLOOR_RAD**2] * 3 + [FLOOR_M**2] * 3)
    means = np.array([v.mean(axis=0) for v in per_hold])
    # robust: the median offset norm (1.54 σ for a 3-D Gaussian), so that an off hold does not set the scale
    rot = max(float(np.median(np.linalg.norm(means[:, :3], axis=1))) / 1.54, FLOOR_RAD)
    trans = max(float(np.median(np.linalg.norm(means[:, 3:], axis=1))) / 1.54, FLOOR_M)
    return sigma_frame, np.array([rot] * 3 + [trans] * 3)


def _frames(cameras: list[CameraInput], ci: int):
    """(global frame index, (hold, view)) of camera ci's frames."""
    start = sum(len(c.frames) for c in cameras[:ci])
    return [(start + i, fv) for i, fv in enumerate(cameras[ci].frames)]


def _initial(cameras, holds, world_T_board, mounts=None) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(B_(), to_pose3(world_T_board))
    for h, T in holds.items():
        v.insert(W_(h), to_pose3(T))
    for ci, c in enumerate(cameras):
        v.insert(X_(ci), to_pose3(c.hand_T_cam if mounts is None else mounts[ci]))
        v.insert(K_(ci), np.asarray(c.K, dtype=np.float64))
        for f, (h, _view) in _frames(cameras, ci):
            v.insert(H_(f), to_pose3(holds[h]))
    return v


def _graph(cameras, holds, corners_m, sigma_px, sigma_frame, sigma_hold,
           robust: bool = False) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    hold_noise = diagonal_sigmas(sigma_hold, "hold sigma")
    if robust:
        hold_noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(HUBER_K), hold_noise)
    frame_noise = gaussian_from_covariance(sigma_frame, "frame covariance")
    for h, T in holds.items():
        g.add(gtsam.PriorFactorPose3(W_(h), to_pose3(T), hold_noise))
    for ci, c in enumerate(cameras):
        K_sigma = np.full(4, FIXED_INTRINSICS_SIGMA) if c.K_sigma is None else np.asarray(c.K_sigma)
        g.add(gtsam.PriorFactorVector(K_(ci), np.asarray(c.K, dtype=np.float64), diagonal_sigmas(K_sigma, "K sigma")))
        for f, (h, view) in _frames(cameras, ci):
            g.add(gtsam.BetweenFactorPose3(W_(h), H_(f), gtsam.Pose3(), frame_noise))
            g.add(board_view_factor(B_(), H_(f), X_(ci), K_(ci), corners_m[view.ids], view.pixels, c.dist,
                                    _frame_noise(len(view.ids), sigma_px[c.name])))
    return g


def _iso(deviations: np.ndarray) -> np.ndarray:
    """Diagonal σ (6) with one value for the rotation axes and one for the translation axes."""
    d = np.atleast_2d(deviations)
    rot = np.sqrt(np.mean(d[:, :3] ** 2)) if len(d) else FLOOR_RAD
    trans = np.sqrt(np.mean(d[:, 3:] ** 2)) if len(d) else FLOOR_M
    return np.array([max(rot, FLOOR_RAD)] * 3 + [max(trans, FLOOR_M)] * 3)


def _noise_update(cameras, holds, corners_m, result: gtsam.Values, graph):
    """Pixel σ per camera, the per-frame covariance and the per-hold σ, from the solution (an EM step:
    the hold deviations count their own posterior variance, which is not small next to their spread)."""
    B = result.atPose3(B_())
    sigma_px = {}
    deltas = []
    for ci, c in enumerate(cameras):
        X, K = result.atPose3(X_(ci)), result.atVector(K_(ci))
        sq, n_res, n_frames = 0.0, 0, 0
        for f, (h, v) in _frames(cameras, ci):
            H = result.atPose3(H_(f))
            err, _ = board_view_error(B, H, X, K, corners_m[v.ids], v.pixels, c.dist, False)
            sq += float(err @ err)
            n_res += err.size
            n_frames += 1
            deltas.append(gtsam.Pose3.Logmap(result.atPose3(W_(h)).between(H)))
        # each frame's own pose takes 6 of its residuals
        sigma_px[c.name] = max(float(np.sqrt(sq / max(n_res - 6 * n_frames, 1))), FLOOR_PX)
    deltas = np.array(deltas)
    sigma_frame = (deltas.T @ deltas) / max(len(deltas) - 1, 1) + np.diag([FLOOR_RAD**2] * 3 + [FLOOR_M**2] * 3)
    marginals = gtsam.Marginals(graph, result)
    dev, var = [], np.zeros(6)
    for h, T in holds.items():
        dev.append(gtsam.Pose3.Logmap(to_pose3(T).between(result.atPose3(W_(h)))))
        var += np.diag(marginals.marginalCovariance(W_(h)))
    var /= max(len(holds), 1)
    dev = np.array(dev)
    rot = np.sqrt(np.mean(dev[:, :3] ** 2) + var[:3].mean())
    trans = np.sqrt(np.mean(dev[:, 3:] ** 2) + var[3:].mean())
    sigma_hold = np.array([max(rot, FLOOR_RAD)] * 3 + [max(trans, FLOOR_M)] * 3)
    log.debug("noise: px %s, frame σ %s, hold σ %s", sigma_px, np.sqrt(np.diag(sigma_frame)), sigma_hold)
    return sigma_px, sigma_frame, sigma_hold
