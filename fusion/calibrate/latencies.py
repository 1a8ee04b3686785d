"""``calibrate_latencies``: every stream's latency from one session.

The cameras need the board: the hand-eye calibration (on the frames held still, whatever the latency)
gives the mounts, the refined intrinsics, the board's pose and the per-frame noise, and each camera's
board views during the moves then give its latency (``latency.camera_latency``). The GelSight needs
presses: touches at a steady speed, each with a press and a lift (``latency.gelsight_latency``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.factors.calibration import FkTrack
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.calibrate.board import BoardDetector, solve_view
from vtloc.fusion.calibrate.hand_eye import HandEyeResult, HandEyeSettings, calibrate_from_session, check_cameras
from vtloc.fusion.calibrate.latency import LatencyEstimate, camera_latency, gelsight_latency, press_signals
from vtloc.fusion.calibrate.session import BoardSession, read_board_session

log = logging.getLogger(__name__)


@dataclass
class LatencyResult:
    estimates: dict[str, LatencyEstimate] = field(default_factory=dict)   # by camera name and "gelsight"
    skipped: dict[str, str] = field(default_factory=dict)                 # stream -> why not
    hand_eye: HandEyeResult | None = None


def calibrate_latencies(log_path, spec: BoardSpec, rig: RigConfig, cameras: list[str], gelsight: bool = True,
                        settings: HandEyeSettings | None = None,
                        progress: Callable[[int], None] | None = None) -> LatencyResult:
    """The latencies of ``cameras`` (and the GelSight's) in the session at ``log_path``."""
    check_cameras(rig, cameras)
    detector = BoardDetector(spec)
    session = read_board_session(log_path, detector, cameras, progress)
    return latencies_from_session(session, detector, rig, cameras, gelsight, settings)


def latencies_from_session(session: BoardSession, detector: BoardDetector, rig: RigConfig, cameras: list[str],
                           gelsight: bool = True, settings: HandEyeSettings | None = None) -> LatencyResult:
    settings = settings or HandEyeSettings()
    track = FkTrack(session.robot_stamps_ns, session.robot_poses)
    out = LatencyResult()
    if cameras:
        he = calibrate_from_session(session, detector, rig, cameras, settings)
        out.hand_eye = he
        for name in cameras:
            c = he.cameras[name]
            K = np.array([[c.K[0], 0.0, c.K[2]], [0.0, c.K[1], c.K[3]], [0.0, 0.0, 1.0]])
            dist = rig.camera(name).dist_coeffs
            views = [v for v in (solve_view(d, detector.corners_m, K, dist) for d in session.detections[name])
                     if v is not None]
            out.estimates[name] = camera_latency(name, views, track, c.hand_T_cam, he.world_T_board, he.sigma_frame,
                                                 exclude_ns=session.contact_stamps_ns)
    if gelsight:
        presses = press_signals(session.gel_stamps_ns, session.gel_areas_px, track)
        try:
            out.estimates["gelsight"] = gelsight_latency(presses, track)
        except InputError as exc:
            if not session.gel_stamps_ns.size:
                out.skipped["gelsight"] = "no GelSight frames in the log"
            else:
                out.skipped["gelsight"] = str(exc)
    return out
