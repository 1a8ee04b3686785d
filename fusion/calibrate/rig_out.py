"""The calibrated rig: the input rig with the calibrations' numbers and their σ written in, as YAML that
loads back strictly (``frontends.core.rig.load_rig``).

``with_hand_eye`` sets each calibrated camera's ``hand_T_cam`` (and its intrinsics, when they were
refined) and its ``calibration_uncertainty`` entry; ``with_latencies`` the streams' ``latency_ms`` and
σ; ``with_gel_mount`` ``hand_T_gel`` and its σ. The rig's per-axis σ is the largest of the three axes'.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.calibration_uncertainty import CalibrationUncertainty, CameraUncertainty
from vtloc.frontends.core.rig import PoseConfig, RigConfig
from vtloc.frontends.core.typed_config import to_dict


def pose_config(T: np.ndarray) -> PoseConfig:
    """A 4×4 pose as the rig's ``{translation_m, rpy_deg}`` (extrinsic x-y-z)."""
    rpy = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_euler("xyz", degrees=True)
    return PoseConfig(tuple(float(v) for v in np.asarray(T)[:3, 3]), tuple(float(v) for v in rpy))


def _camera_unc(unc: CalibrationUncertainty, name: str) -> CameraUncertainty:
    return unc.cameras.get(name) or CameraUncertainty()


def _with_camera_unc(rig: RigConfig, name: str, **changes) -> RigConfig:
    unc = rig.calibration_uncertainty
    cams = dict(unc.cameras)
    cams[name] = dataclasses.replace(_camera_unc(unc, name), **changes)
    return dataclasses.replace(rig, calibration_uncertainty=dataclasses.replace(unc, cameras=cams))


def with_hand_eye(rig: RigConfig, result) -> RigConfig:
    """The rig with each calibrated camera's mount (and refined intrinsics) and their σ."""
    cameras = list(rig.cameras)
    for i, cam in enumerate(cameras):
        c = result.cameras.get(cam.name)
        if c is None:
            continue
        changes = {"hand_T_cam": pose_config(c.hand_T_cam)}
        if c.intrinsics_refined:
            fx, fy, cx, cy = (float(v) for v in c.K)
            changes.update(fx=fx, fy=fy, cx=cx, cy=cy)
        cameras[i] = dataclasses.replace(cam, **changes)
    out = dataclasses.replace(rig, cameras=cameras)
    for name, c in result.cameras.items():
        unc = {"hand_T_cam_sigma_mm": float(np.max(c.sigma_mm)), "hand_T_cam_sigma_deg": float(np.max(c.sigma_deg))}
        if c.intrinsics_refined:
            unc["focal_sigma_rel"] = float(max(c.K_sigma[0] / c.K[0], c.K_sigma[1] / c.K[1]))
            unc["principal_point_sigma_px"] = float(max(c.K_sigma[2], c.K_sigma[3]))
        out = _with_camera_unc(out, name, **unc)
    return out


def with_latencies(rig: RigConfig, estimates) -> RigConfig:
    """The rig with the streams' latencies (``LatencyEstimate`` by stream: camera names, ``gelsight``)."""
    out = rig
    for name, est in estimates.items():
        if name == "gelsight":
            unc = out.calibration_uncertainty
            gel = dataclasses.replace(unc.gelsight, latency_ms=float(est.latency_ms),
                                      latency_sigma_ms=float(est.sigma_ms))
            out = dataclasses.replace(out, calibration_uncertainty=dataclasses.replace(unc, gelsight=gel))
        else:
            out = _with_camera_unc(out, name, latency_ms=float(est.latency_ms), latency_sigma_ms=float(est.sigma_ms))
    return out


def with_gel_mount(rig: RigConfig, result) -> RigConfig:
    """The rig with ``hand_T_gel`` and its σ."""
    gel = dataclasses.replace(rig.gelsight, hand_T_gel=pose_config(result.hand_T_gel))
    unc = rig.calibration_uncertainty
    gel_unc = dataclasses.replace(unc.gelsight, hand_T_gel_sigma_mm=float(np.max(result.sigma_mm)),
                                  hand_T_gel_sigma_deg=float(np.max(result.sigma_deg)))
    return dataclasses.replace(rig, gelsight=gel, calibration_uncertainty=dataclasses.replace(unc, gelsight=gel_unc))


def write_rig(rig: RigConfig, path: str | Path, header: str = "") -> Path:
    """Write the rig as YAML (replacing ``path`` only once the whole file is written)."""
    path = Path(path)
    text = yaml.safe_dump(to_dict(rig), sort_keys=False, default_flow_style=None, width=110)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
