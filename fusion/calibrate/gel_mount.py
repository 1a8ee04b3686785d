"""The GelSight mount ``hand_T_gel`` from touches of an object at a known pose.

The object's touched features must be spherical (a calibration ball, a block with domes): a sphere's
contact circle gives the sphere centre's place on the gel (x, y, by symmetry, whatever the tilt), and the
press depth of the sphere that touched first is found from the press itself: the sphere's section under its
visible rim, R − √(R² − r²), grows in proportion to the depth while the gel goes down and shrinks the same
way while it comes up, so the depth at the hold is where the line through both branches meets zero (the two
branches also fix the GelSight's latency, which would otherwise shift them apart). That gives per touch
the first sphere's centre in the gel frame (x, y, gel distance + R − depth) and the others' (x, y); the
spheres themselves come from the mesh, fitted to its vertices under each circle.

The hand's pose at each touch is measured, not assumed: with ``reference="vision"`` the cameras see the
calibration board while the gel presses (the object's pose is then given on the board), so neither the
wrist's play nor the arm's kinematic error enters, only the hand-eye calibration's (propagated into σ);
``reference="fk"`` takes forward kinematics and the object's world pose. ``hand_T_gel`` is the least-squares
fit of all touches; its σ combines the fit's (residual-scaled) covariance with the hand-eye σ.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from vtloc.factors.calibration import FkTrack
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import inverse, make_pose, rotvec_to_matrix
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.calibrate.board import BoardDetector, solve_view
from vtloc.fusion.calibrate.closed_form import mean_pose
from vtloc.fusion.calibrate.contacts import CONTACT_AREA_PX, ContactCircle, contact_area_px, find_contact_circles
from vtloc.fusion.calibrate.latency import _scan
from vtloc.fusion.calibrate.session import latency_window_ns, still_holds
from vtloc.fusion.log.reader import LogReader

log = logging.getLogger(__name__)

MATCH_PX = 10.0              # a circle within this of a hold circle is the same sphere
BORDER_PX = 6.0              # circles reaching this close to the image's edge are cut: not used
MAX_FIT_RMS_PX = 4.0
MIN_SPHERE_FIT = 1e-5        # m: the mesh under a circle must be a sphere to this RMS
AMBIGUOUS_RADIUS = 0.85      # a second circle this large (of the first's radius) leaves the first contact unclear


@dataclass(frozen=True)
class GelMountSettings:
    reference: str = "vision"            # "vision" (the board seen at each touch) or "fk"
    min_touches: int = 3


@dataclass
class TouchReport:
    index: int
    stamp_ns: int
    circles: int
    first_depth_mm: float | None = None
    cameras: int = 0                     # camera frames that measured the hand (vision)
    residual_mm: float | None = None     # RMS after the fit
    dropped: str | None = None


@dataclass
class GelMountResult:
    hand_T_gel: np.ndarray
    cov: np.ndarray                      # 6×6 [ω, v], gel frame (right perturbation)
    sigma_mm: np.ndarray                 # per axis of the hand frame
    sigma_deg: np.ndarray
    reference: str
    touches: list[TouchReport] = field(default_factory=list)
    gelsight_latency_ms: float | None = None   # what the presses' two branches say
    sigma_xy_mm: float = 0.0             # the fit's residual σ, in the gel plane and along its axis
    sigma_z_mm: float = 0.0


@dataclass
class _Touch:
    report: TouchReport
    hold: object                          # session.StillHold
    frames: list[tuple[int, list[ContactCircle]]]   # (stamp, circles) of the press's GelSight frames
    hold_circles: list[np.ndarray] = field(default_factory=list)   # (u, v, r) medians at the hold
    first: int = -1                       # hold_circles index of the sphere that touched first (-2: unclear)
    spheres: list = field(default_factory=list)   # the mesh's sphere under each held circle, or None
    hand: np.ndarray | None = None        # ref_T_hand: board (vision) or world (fk)
    depth_sigma_mm: float | None = None   # the first depth's σ, from the press's line fit


def _px_to_gel_mm(u: float, v: float, gel) -> tuple[float, float]:
    return (u - (gel.width - 1) / 2) * gel.pixmm, (v - (gel.height - 1) / 2) * gel.pixmm


def calibrate_gel_mount(log_path, mesh, object_pose: np.ndarray, rig: RigConfig, spec: BoardSpec | None = None,
                        settings: GelMountSettings = GelMountSettings()) -> GelMountResult:
    """``hand_T_gel`` from the touches in ``log_path`` of ``mesh`` (a trimesh in its own frame, metres) at
    ``object_pose``: ``board_T_obj`` with ``reference="vision"`` (``spec`` the board), else ``world_T_obj``."""
    if settings.reference not in ("vision", "fk"):
        raise InputError(f"gel mount: reference must be vision or fk, got {settings.reference!r}")
    if settings.reference == "vision" and spec is None:
        raise InputError("gel mount: the vision reference needs the board (--board)")
    gel = rig.gelsight
    stamps, poses, touches = _read_presses(log_path, gel)
    track = FkTrack(stamps, poses)
    holds = still_holds(stamps, poses)
    unc = rig.calibration_uncertainty.gelsight
    window = latency_window_ns(unc.latency_ms, unc.latency_sigma_ms)
    touches = [t for t in (_attach_hold(t, holds, window) for t in touches) if t is not None]
    if len(touches) < settings.min_touches:
        raise InputError(f"gel mount: {len(touches)} touches held still in the log (need {settings.min_touches}, "
                         "at different places and tilts): press, hold and lift each")
    if settings.reference == "vision":
        _vision_hands(log_path, touches, rig, spec)
    else:
        for t in touches:
            t.hand = t.hold.world_T_hand
    G0 = rig.hand_T_gel_matrix()
    _spheres(touches, mesh, object_pose, gel, G0)
    tau_ms = _first_depths(touches, track, gel)
    obs = _observations(touches, object_pose, gel)
    used = {k for k, *_ in obs}
    for t in touches:
        if t.report.index not in used and t.report.dropped is None:
            t.report.dropped = "no usable circle"
    if len(used) < settings.min_touches:
        raise InputError(f"gel mount: only {len(used)} touches gave usable contact circles (need "
                         f"{settings.min_touches}); the touched features must be spheres on the mesh")
    depth_sigmas = [t.depth_sigma_mm for t in touches if t.report.first_depth_mm is not None]
    G, cov, s_xy, s_z, residuals = _fit(obs, G0, 1e-3 * math.sqrt(np.mean(np.square(depth_sigmas))) if depth_sigmas
                                        else 0.0)
    if settings.reference == "vision":
        cov = cov + _hand_eye_cov(obs, G, rig, s_xy, s_z)
    for t in touches:
        if t.report.index in residuals:
            t.report.residual_mm = residuals[t.report.index]
    R = G[:3, :3]
    sigma_mm = 1e3 * np.sqrt(np.diag(R @ cov[3:, 3:] @ R.T))
    sigma_deg = np.degrees(np.sqrt(np.diag(R @ cov[:3, :3] @ R.T)))
    return GelMountResult(G, cov, sigma_mm, sigma_deg, settings.reference, [t.report for t in touches], tau_ms,
                          s_xy, s_z)


# ------------------------------------------------------------------------------------------- reading
def _read_presses(log_path, gel) -> tuple[np.ndarray, np.ndarray, list[_Touch]]:
    """Forward kinematics, and the GelSight frames of each press with their contact circles."""
    stamps, poses, frames = [], [], []
    background = None
    with LogReader(log_path) as reader:
        for record in reader.records():
            if isinstance(record, RobotState):
                if not stamps or record.stamp_ns > stamps[-1]:
                    stamps.append(record.stamp_ns)
                    poses.append(record.world_T_hand)
            elif isinstance(record, GelSightFrame):
                if background is None:
                    background = record.image
                    continue
                if record.image.shape[:2] != (gel.height, gel.width):
                    raise InputError(f"GelSight frames are {record.image.shape[1]}x{record.image.shape[0]}, the "
                                     f"rig says {gel.width}x{gel.height}")
                area = contact_area_px(record.image, background)
                circles = find_contact_circles(record.image, background) if area > CONTACT_AREA_PX else []
                frames.append((record.stamp_ns, area, circles))
    if not stamps:
        raise InputError(f"{log_path}: no robot states")
    if not frames:
        raise InputError(f"{log_path}: no GelSight frames")
    touches, run = [], []
    for stamp, area, circles in [*frames, (None, 0, [])]:
        if area > CONTACT_AREA_PX:
            run.append((stamp, circles))
        elif run:
            touches.append(_Touch(TouchReport(len(touches), run[len(run) // 2][0], 0), None, run))
            run = []
    return np.asarray(stamps, dtype=np.int64), np.asarray(poses), touches


def _attach_hold(t: _Touch, holds, window) -> _Touch | None:
    """The still stretch the press held in, and the circles of the frames exposed inside it."""
    lo, hi = window
    for h in holds:
        inside = [c for s, c in t.frames if h.start_ns <= s - hi and s - lo <= h.end_ns and c]
        if len(inside) >= 3:
            t.hold = h
            t.report.stamp_ns = h.start_ns
            t.hold_circles = _median_circles(inside)
            t.report.circles = len(t.hold_circles)
            return t if t.hold_circles else None
    return None


def _median_circles(frames: list[list[ContactCircle]]) -> list[np.ndarray]:
    """Circles seen in most of the hold's frames, each the median over them: (u, v, r) px."""
    tracks: list[list[ContactCircle]] = []
    for circles in frames:
        for c in circles:
            for tr in tracks:
                if np.linalg.norm(tr[0].center_px - c.center_px) < MATCH_PX:
                    tr.append(c)
                    break
            else:
                tracks.append([c])
    out = []
    for tr in tracks:
        if len(tr) < 0.5 * len(frames) or np.median([c.fit_rms_px for c in tr]) > MAX_FIT_RMS_PX:
            continue
        out.append(np.median([[*c.center_px, c.radius_px] for c in tr], axis=0))
    return out


def _vision_hands(log_path, touches: list[_Touch], rig: RigConfig, spec: BoardSpec) -> None:
    """``board_T_hand`` at each touch from the frames the cameras took while the hand held."""
    detector = BoardDetector(spec)
    windows = {}
    for cam in rig.cameras:
        unc = rig.calibration_uncertainty.camera(cam.name)
        windows[cam.name] = latency_window_ns(unc.latency_ms, unc.latency_sigma_ms)
    per: dict[int, dict[str, list[np.ndarray]]] = {}
    with LogReader(log_path) as reader:
        for record in reader.records():
            if not isinstance(record, CameraFrame) or record.camera_id not in windows:
                continue
            lo, hi = windows[record.camera_id]
            for t in touches:
                if t.hold.start_ns <= record.stamp_ns - hi and record.stamp_ns - lo <= t.hold.end_ns:
                    break
            else:
                continue
            det = detector.detect(record.rgb, record.stamp_ns, record.camera_id)
            cam = rig.camera(record.camera_id)
            view = None if det is None else solve_view(det, detector.corners_m, cam.K, cam.dist_coeffs)
            if view is not None and view.rms_px < 1.0:
                hand = inverse(view.cam_T_board) @ inverse(cam.hand_T_cam.matrix())
                per.setdefault(t.report.index, {}).setdefault(cam.name, []).append(hand)
    for t in touches:
        cams = per.get(t.report.index, {})
        t.report.cameras = sum(len(v) for v in cams.values())
        if not cams:
            t.report.dropped = "no camera saw the board while the gel pressed"
            continue
        t.hand = mean_pose([mean_pose(v) for v in cams.values()])   # every camera counts once


# ------------------------------------------------------------------------------------------ geometry
def _first_depths(touches: list[_Touch], track: FkTrack, gel) -> float | None:
    """Each touch's first sphere and its press depth at the hold (mm). The visible rim is the sphere's
    section at some depth h = R − √(R² − r²), which grows in proportion to the press depth (a level set of
    the gel's deformation); so h against the travel along the tool axis, on the way down and up, is one
    line per touch through h = 0 at first contact, with one slope for all touches, at the GelSight latency
    that makes both branches agree."""
    series = []
    for t in touches:
        if t.hand is None:
            continue
        first_stamp = min((s for s, c in t.frames if c), default=None)
        early = next(c for s, c in t.frames if s == first_stamp)
        big = max(early, key=lambda c: c.radius_px)
        d = [np.linalg.norm(h[:2] - big.center_px) for h in t.hold_circles]
        if not d or min(d) > 3 * MATCH_PX:
            # the first sphere's circle did not hold (cut by the image's edge, or a poor fit): its depth is
            # unknown, but the held circles still place their spheres in the gel plane
            log.info("gel mount: touch %d: the first contact is not among the held circles; its depth is not used",
                     t.report.index)
            t.first = -2
            continue
        t.first = int(np.argmin(d))
        if t.spheres[t.first] is None:
            t.first = -2              # no sphere of the mesh under it (or cut by the border): the others count
            continue
        centre = t.hold_circles[t.first][:2]
        if any(i != t.first and h[2] > AMBIGUOUS_RADIUS * t.hold_circles[t.first][2]
               for i, h in enumerate(t.hold_circles)):
            t.first = -2              # two spheres pressed about as deep: which touched first is unclear
            continue
        R = 1e3 * t.spheres[t.first][1]
        pts = [(s, min(c, key=lambda c: np.linalg.norm(c.center_px - centre)).radius_px) for s, c in t.frames
               if c and min(np.linalg.norm(x.center_px - centre) for x in c) < MATCH_PX]
        if len(pts) < 4:
            t.report.dropped = "too few frames of the press"
            t.first = -1
            continue
        stamps = np.array([p[0] for p in pts], dtype=np.float64)
        r = np.minimum(np.array([p[1] for p in pts]) * gel.pixmm, 0.999 * R)
        section = R - np.sqrt(R * R - r * r)
        series.append((t, stamps, section, t.hold.world_T_hand[:3, 3], t.hold.world_T_hand[:3, 2]))
    if not series:
        return None

    def solve(tau_ms: float, want: bool = False):
        rows, rhs, cols = [], [], len(series) + 1
        for k, (_t, stamps, section, p_hold, axis) in enumerate(series):
            travel = np.array([1e3 * float((p_hold - track.at(s - 1e6 * tau_ms)[0][:3, 3]) @ axis) for s in stamps])
            A = np.zeros((len(stamps), cols))
            A[:, k] = 1.0           # slope × depth at the hold
            A[:, -1] = -travel      # the slope
            rows.append(A)
            rhs.append(section)
        A, b = np.vstack(rows), np.concatenate(rhs)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        if not want:
            return float(np.sum((A @ x - b) ** 2))
        dof = max(len(b) - cols, 1)
        return x, float(np.sum((A @ x - b) ** 2)) / dof * np.linalg.pinv(A.T @ A)

    tau = _scan(solve, 0.0, 300.0, 4.0)
    x, cov = solve(tau, want=True)
    slope = x[-1]
    if not slope > 0:
        raise InputError("gel mount: the presses' contact does not grow with the depth; touch spheres, at a "
                         "steady speed")
    for k, (t, *_rest) in enumerate(series):
        t.report.first_depth_mm = float(x[k] / slope)
        grad = np.zeros(len(x))           # depth = x_k / slope, to first order
        grad[k], grad[-1] = 1.0 / slope, -x[k] / slope**2
        t.depth_sigma_mm = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    return tau


def sphere_under(vertices: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The sphere (centre, radius; m) of the mesh surface a ray meets first, fitted to the vertices of its
    cap; None when the surface there is not a sphere."""
    d = direction / np.linalg.norm(direction)
    rel = vertices - origin
    along = rel @ d
    lateral = np.linalg.norm(rel - np.outer(along, d), axis=1)
    near = np.flatnonzero((lateral < 3e-4) & (along > 0))
    if near.size == 0:
        return None
    apex = vertices[near[np.argmin(along[near])]]
    fit = None
    reach = 1.5e-3
    for _ in range(2):
        cap = vertices[np.linalg.norm(vertices - apex, axis=1) < reach]
        if len(cap) < 10:
            return None
        A = np.c_[2 * cap, np.ones(len(cap))]
        sol = np.linalg.lstsq(A, np.sum(cap**2, axis=1), rcond=None)[0]
        centre, radius = sol[:3], float(np.sqrt(sol[3] + sol[:3] @ sol[:3]))
        rms = float(np.sqrt(np.mean((np.linalg.norm(cap - centre, axis=1) - radius) ** 2)))
        fit = (centre, radius, rms)
        reach = min(0.7 * radius, 4e-3)
    centre, radius, rms = fit
    return (centre, radius) if rms < MIN_SPHERE_FIT else None


def _spheres(touches, mesh, object_pose, gel, G0) -> None:
    """The mesh's sphere (centre in the obj frame, radius; m) under each held circle, or None (no sphere
    there, or the circle cut by the image's border)."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    for t in touches:
        t.spheres = [None] * len(t.hold_circles)
        if t.hand is None:
            continue
        obj_T_gel = inverse(object_pose) @ t.hand @ G0
        for i, (u, v, r) in enumerate(t.hold_circles):
            if min(u - r, v - r, gel.width - 1 - u - r, gel.height - 1 - v - r) < BORDER_PX:
                continue
            x, y = _px_to_gel_mm(u, v, gel)
            origin = (obj_T_gel @ np.array([1e-3 * x, 1e-3 * y, 0.0, 1.0]))[:3]
            t.spheres[i] = sphere_under(vertices, origin, obj_T_gel[:3, 2])


def _observations(touches, object_pose, gel):
    """Per touch and circle: (touch, sphere centre in the hand frame, measured gel-frame centre, whether its
    depth counts: the first sphere's)."""
    obs = []
    for t in touches:
        if t.hand is None or t.first == -1:
            continue
        hand_T_obj = inverse(t.hand) @ object_pose
        for i, (u, v, _r) in enumerate(t.hold_circles):
            if t.spheres[i] is None:
                continue
            centre, radius = t.spheres[i]
            x, y = _px_to_gel_mm(u, v, gel)
            q = (hand_T_obj @ np.r_[centre, 1.0])[:3]
            if i == t.first and t.report.first_depth_mm is not None:
                z = gel.gel_distance_mm + 1e3 * radius - t.report.first_depth_mm
                obs.append((t.report.index, q, np.array([x, y, z]) * 1e-3, True))
            else:
                obs.append((t.report.index, q, np.array([x, y, 0.0]) * 1e-3, False))
    return obs


def _residuals(params: np.ndarray, obs, G0: np.ndarray, s_xy: float, s_z: float) -> np.ndarray:
    G = G0 @ make_pose(rotvec_to_matrix(params[:3]), params[3:])
    Gi = inverse(G)
    out = []
    for _k, q, c, full in obs:
        p = Gi[:3, :3] @ q + Gi[:3, 3]
        out += [(p[0] - c[0]) / s_xy, (p[1] - c[1]) / s_xy]
        if full:
            out.append((p[2] - c[2]) / s_z)
    return np.asarray(out)


def _fit(obs, G0: np.ndarray, depth_sigma_m: float = 0.0):
    """The mount, its covariance (gel-frame tangent, residual-scaled) and the residual σ (in-plane, axial).
    The axial σ is at least the depths' own (``depth_sigma_m``, from the presses' line fits): with few touches
    the fit can meet every depth almost exactly, and its residuals alone would make it overconfident."""
    s_xy, s_z = 2e-5, 5e-5
    x = np.zeros(6)
    for _ in range(3):
        res = least_squares(_residuals, x, args=(obs, G0, s_xy, s_z), method="lm", x_scale=[1e-3] * 3 + [1e-4] * 3)
        x = res.x
        r = _residuals(x, obs, G0, 1.0, 1.0)
        axial = np.concatenate([[False, False, True] if full else [False, False] for *_a, full in obs])
        shrink = max(len(r) - 6, 1) / len(r)     # the fit's six parameters take their share of each group
        s_xy = max(float(np.sqrt(np.mean(r[~axial] ** 2) / shrink)), 1e-6)
        if axial.any():
            s_z = max(float(np.sqrt(np.mean(r[axial] ** 2) / shrink)), depth_sigma_m, 1e-6)
    J = least_squares(_residuals, x, args=(obs, G0, s_xy, s_z), method="lm").jac
    cov = np.linalg.inv(J.T @ J)
    G = G0 @ make_pose(rotvec_to_matrix(x[:3]), x[3:])
    r = _residuals(x, obs, G0, 1.0, 1.0)
    per: dict[int, list[float]] = {}
    i = 0
    for k, _q, _c, full in obs:
        n = 3 if full else 2
        per.setdefault(k, []).extend(r[i:i + n])
        i += n
    return G, cov, s_xy, s_z, {k: 1e3 * float(np.sqrt(np.mean(np.square(v)))) for k, v in per.items()}


def _hand_eye_cov(obs, G: np.ndarray, rig: RigConfig, s_xy: float, s_z: float) -> np.ndarray:
    """The mount's covariance from the hand-eye calibration's σ: every touch's hand moves together when a
    camera's mount is off, so it does not average out. Propagated by re-fitting with each camera's mount
    moved by its σ along each axis (both cameras averaged, each moves the hands by half)."""
    n_cams = len(rig.cameras)
    cov = np.zeros((6, 6))
    base = least_squares(_residuals, np.zeros(6), args=(obs, G, s_xy, s_z), method="lm").x
    for cam in rig.cameras:
        unc = rig.calibration_uncertainty.camera(cam.name)
        X = cam.hand_T_cam.matrix()
        steps = [math.radians(unc.hand_T_cam_sigma_deg)] * 3 + [1e-3 * unc.hand_T_cam_sigma_mm] * 3
        for axis, step in enumerate(steps):
            xi = np.zeros(6)
            xi[axis] = step / n_cams
            dX = make_pose(rotvec_to_matrix(xi[:3]), xi[3:])
            # hand = board_T_cam · X⁻¹: a mount X·dX moves every measured hand by X·dX⁻¹·X⁻¹ on the right
            Mi = inverse(X @ inverse(dX) @ inverse(X))
            moved = [(k, Mi[:3, :3] @ q + Mi[:3, 3], c, f) for k, q, c, f in obs]
            dG = least_squares(_residuals, base, args=(moved, G, s_xy, s_z), method="lm").x - base
            cov += np.outer(dG, dG)
    return cov
