"""The errors of a real cell, in the synthetic world.

The world renders from the truth but records what a real cell records: frames stamped on arrival (late,
with jitter), the nominal rig (hand-eye, intrinsics and gel mount off by a calibration's error), forward
kinematics with the arm's absolute error, stereo depth with its noise, bias and holes, images under
changing exposure with specular highlights and the hand's shadow, other objects beside the target, a
part that differs from its mesh, and a GelSight unit that differs from its calibration.

Each source is a block of the scenario's ``cell`` config, zero (off) by default, so that it can be
switched on alone (``vtloc bench accuracy --ablate``); ``configs/scenarios/cell.yaml`` turns them all on
at typical magnitudes and ``cell_hard.yaml`` at the upper end. ``draw_cell_errors`` realizes one seed's
errors: the magnitudes are exact, the directions and signs are seeded.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.calibration_uncertainty import (
    CalibrationUncertainty,
    CameraUncertainty,
    GelSightUncertainty,
)
from vtloc.frontends.core.poses import make_pose, rotvec_to_matrix
from vtloc.frontends.core.rig import CameraConfig, PoseConfig, RigConfig


def _check(obj, bounds: dict[str, tuple[float, float]]) -> None:
    """Every number finite and inside its (low, high) bounds, named by key."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        lo, hi = bounds.get(f.name, (0.0, math.inf))
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"{f.name}: must be a finite number in [{lo:g}, {hi:g}], got {value}")


@dataclass(frozen=True)
class LatencyConfig:
    """Frames are stamped on arrival: colour ``camera_ms`` late (``per_camera_ms`` by camera name), with
    Gaussian jitter; the GelSight ``gelsight_ms`` late."""

    camera_ms: float = 0.0
    per_camera_ms: dict[str, float] = field(default_factory=dict)
    jitter_ms: float = 0.0
    gelsight_ms: float = 0.0

    def __post_init__(self):
        _check(self, {"camera_ms": (0.0, 500.0), "jitter_ms": (0.0, 15.0), "gelsight_ms": (0.0, 500.0)})
        for name, ms in self.per_camera_ms.items():
            if not (math.isfinite(ms) and 0.0 <= ms <= 500.0):
                raise ValueError(f"per_camera_ms.{name}: must be a finite number in [0, 500], got {ms}")


@dataclass(frozen=True)
class MountErrorConfig:
    """A sensor's true mount differs from the rig's by exactly this much, in a seeded direction."""

    translation_mm: float = 0.0
    rotation_deg: float = 0.0

    def __post_init__(self):
        _check(self, {"translation_mm": (0.0, 20.0), "rotation_deg": (0.0, 5.0)})


@dataclass(frozen=True)
class IntrinsicsErrorConfig:
    """Each camera's true focal lengths are the rig's × (1 ± ``focal_rel``); its principal point is off
    by ``principal_point_px`` in a seeded direction."""

    focal_rel: float = 0.0
    principal_point_px: float = 0.0

    def __post_init__(self):
        _check(self, {"focal_rel": (0.0, 0.05), "principal_point_px": (0.0, 20.0)})


@dataclass(frozen=True)
class DepthErrorConfig:
    """Stereo depth: noise σ_z = z²·s/(f·B) (instead of the rig's constant), a scale bias of
    ``scale_bias_rel`` (seeded sign), and no depth on ``object_holes`` of the object's pixels (shiny metal)."""

    stereo: bool = False
    disparity_noise_px: float = 0.08
    baseline_m: float = 0.05
    scale_bias_rel: float = 0.0
    object_holes: float = 0.0

    def __post_init__(self):
        _check(self, {"disparity_noise_px": (0.0, 2.0), "baseline_m": (0.005, 0.5), "scale_bias_rel": (0.0, 0.1),
                      "object_holes": (0.0, 0.9)})


@dataclass(frozen=True)
class KinematicsErrorConfig:
    """The arm's absolute error: the true TCP is off forward kinematics by a smooth field over the
    workspace, of amplitude ``error_mm`` and spatial period ``wavelength_m``."""

    error_mm: float = 0.0
    wavelength_m: float = 0.6

    def __post_init__(self):
        _check(self, {"error_mm": (0.0, 10.0), "wavelength_m": (0.05, 10.0)})


@dataclass(frozen=True)
class LightingConfig:
    """Exposure and gain that vary by ± ``gain_variation`` over the approach, specular highlights on the
    object (peak strength 0..1) and the hand's shadow near the table (darkening 0..1)."""

    gain_variation: float = 0.0
    specular: float = 0.0
    shadow: float = 0.0

    def __post_init__(self):
        _check(self, {"gain_variation": (0.0, 0.5), "specular": (0.0, 1.0), "shadow": (0.0, 0.9)})


@dataclass(frozen=True)
class ClutterConfig:
    """``objects`` other objects on the table, ``min_distance_m``..``max_distance_m`` from the target."""

    objects: int = 0
    min_distance_m: float = 0.08
    max_distance_m: float = 0.2

    def __post_init__(self):
        _check(self, {"objects": (0, 8), "min_distance_m": (0.02, 1.0), "max_distance_m": (0.02, 1.0)})
        if self.max_distance_m < self.min_distance_m:
            raise ValueError("max_distance_m: must not be below min_distance_m")


@dataclass(frozen=True)
class PartErrorConfig:
    """The part differs from its mesh: scaled by 1 ± ``scale_rel`` and its surface displaced by a smooth
    field of amplitude ``surface_mm``."""

    scale_rel: float = 0.0
    surface_mm: float = 0.0

    def __post_init__(self):
        _check(self, {"scale_rel": (0.0, 0.05), "surface_mm": (0.0, 2.0)})


@dataclass(frozen=True)
class GelUnitErrorConfig:
    """The GelSight unit differs from its calibration: LED brightness off by ``brightness_rel`` (seeded
    sign) and the gel surface ``gel_distance_mm`` farther than the rig says."""

    brightness_rel: float = 0.0
    gel_distance_mm: float = 0.0

    def __post_init__(self):
        _check(self, {"brightness_rel": (0.0, 0.3), "gel_distance_mm": (-2.0, 2.0)})


@dataclass(frozen=True)
class CellConfig:
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    hand_eye: MountErrorConfig = field(default_factory=MountErrorConfig)
    gel_mount: MountErrorConfig = field(default_factory=MountErrorConfig)
    intrinsics: IntrinsicsErrorConfig = field(default_factory=IntrinsicsErrorConfig)
    depth: DepthErrorConfig = field(default_factory=DepthErrorConfig)
    kinematics: KinematicsErrorConfig = field(default_factory=KinematicsErrorConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    part: PartErrorConfig = field(default_factory=PartErrorConfig)
    gel_unit: GelUnitErrorConfig = field(default_factory=GelUnitErrorConfig)

    @staticmethod
    def sources() -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(CellConfig))

    def active(self) -> tuple[str, ...]:
        """The sources switched on (differing from the perfect lab)."""
        lab = CellConfig()
        return tuple(s for s in self.sources() if getattr(self, s) != getattr(lab, s))

    def only(self, source: str) -> CellConfig:
        """This config with every other source off (an ablation)."""
        if source not in self.sources():
            raise ValueError(f"unknown cell error source {source!r} (known: {', '.join(self.sources())})")
        return dataclasses.replace(CellConfig(), **{source: getattr(self, source)})


def lab_uncertainty(rig: RigConfig) -> CalibrationUncertainty:
    """What the perfect lab's rig claims about itself: calibrated to a hair (its numbers are the truth)."""
    cam = CameraUncertainty(latency_ms=0.0, latency_sigma_ms=0.5, hand_T_cam_sigma_mm=0.05, hand_T_cam_sigma_deg=0.01,
                            focal_sigma_rel=1e-4, principal_point_sigma_px=0.1, depth_scale_sigma_rel=1e-4)
    return CalibrationUncertainty(cameras={c.name: cam for c in rig.cameras},
                                  gelsight=GelSightUncertainty(0.0, 0.5, 0.05, 0.01), kinematics_sigma_mm=0.05)


def recorded_rig(rig: RigConfig, claimed: CalibrationUncertainty | None) -> RigConfig:
    """The rig a sim run records: the nominal numbers, with the uncertainty the scenario says its user
    claims (``claimed``), or the perfect lab's."""
    unc = claimed if claimed is not None else lab_uncertainty(rig)
    return dataclasses.replace(rig, calibration_uncertainty=unc)


# ----------------------------------------------------------------------------------------- realization
def _unit(rng: np.random.Generator, n: int = 3) -> np.ndarray:
    v = rng.standard_normal(n)
    return v / np.linalg.norm(v)


def perturb_pose(T: np.ndarray, translation_mm: float, rotation_deg: float, rng: np.random.Generator) -> np.ndarray:
    """``T`` moved by exactly ``translation_mm`` and turned by exactly ``rotation_deg``, in seeded directions
    (the turn about the sensor's own origin: ``T · [R | t]``)."""
    dR = rotvec_to_matrix(math.radians(rotation_deg) * _unit(rng))
    dt = 1e-3 * translation_mm * _unit(rng)
    return np.asarray(T, dtype=np.float64) @ make_pose(dR, dt)


def pose_config(T: np.ndarray) -> PoseConfig:
    from scipy.spatial.transform import Rotation

    return PoseConfig(tuple(float(v) for v in T[:3, 3]),
                      tuple(float(v) for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)))


@dataclass(frozen=True)
class KinematicField:
    """A smooth translation error over the workspace: three plane waves with seeded directions and phases."""

    amplitude_m: np.ndarray      # 3×3: row i is the error direction × amplitude of wave i
    wavevectors: np.ndarray      # 3×3 (rad/m)
    phases: np.ndarray           # 3

    def error_m(self, position) -> np.ndarray:
        p = np.asarray(position, dtype=np.float64)
        return (np.sin(self.wavevectors @ p + self.phases)) @ self.amplitude_m


@dataclass
class CellErrors:
    """One seed's realized errors and the truth a bench scores the self-calibration against."""

    config: CellConfig
    true_rig: RigConfig
    latency_ns: dict[str, int]            # by camera name, and "gelsight"
    jitter_ns: float
    depth_scale: float                     # true depth × this is what the camera reports
    kinematics: KinematicField | None
    gain_phase: float
    brightness: float                      # the GelSight image's gain
    rng_seed: int

    def true_hand(self, world_T_hand: np.ndarray) -> np.ndarray:
        """The true TCP for a forward-kinematics-true pose: the arm's absolute error added."""
        if self.kinematics is None:
            return world_T_hand
        out = np.array(world_T_hand, dtype=np.float64, copy=True)
        out[:3, 3] += self.kinematics.error_m(out[:3, 3])
        return out

    def stamp_ns(self, stream: str, exposure_ns: int, rng: np.random.Generator) -> int:
        """The arrival stamp a real host gives a frame exposed at ``exposure_ns``."""
        jitter = self.jitter_ns * rng.standard_normal() if self.jitter_ns > 0 and stream != "gelsight" else 0.0
        return int(exposure_ns + self.latency_ns.get(stream, 0) + round(jitter))

    def truth(self, nominal: RigConfig) -> dict:
        """What was wrong, for scoring: per camera latency and the hand-eye and intrinsics errors."""
        out: dict = {"sources": list(self.config.active()), "cameras": {}}
        for cam, true_cam in zip(nominal.cameras, self.true_rig.cameras):
            out["cameras"][cam.name] = {
                "latency_ms": self.latency_ns.get(cam.name, 0) / 1e6,
                "hand_T_cam_true": true_cam.hand_T_cam.matrix().tolist(),
                "hand_T_cam_nominal": cam.hand_T_cam.matrix().tolist(),
                "fx_true": true_cam.fx, "fy_true": true_cam.fy, "cx_true": true_cam.cx, "cy_true": true_cam.cy}
        out["gelsight"] = {"latency_ms": self.latency_ns.get("gelsight", 0) / 1e6,
                           "hand_T_gel_true": self.true_rig.hand_T_gel_matrix().tolist(),
                           "hand_T_gel_nominal": nominal.hand_T_gel_matrix().tolist(),
                           "gel_distance_mm_true": self.true_rig.gelsight.gel_distance_mm}
        out["depth_scale"] = self.depth_scale
        return out


def _true_camera(cam: CameraConfig, cfg: CellConfig, rng: np.random.Generator) -> CameraConfig:
    # every draw is made whichever sources are on, so a source's error is the same alone and with the rest
    T = perturb_pose(cam.hand_T_cam.matrix(), cfg.hand_eye.translation_mm, cfg.hand_eye.rotation_deg, rng)
    s = 1.0 + cfg.intrinsics.focal_rel * (1.0 if rng.random() < 0.5 else -1.0)
    dc = cfg.intrinsics.principal_point_px * _unit(rng, 2)
    if cfg.hand_eye != MountErrorConfig():
        cam = dataclasses.replace(cam, hand_T_cam=pose_config(T))
    if cfg.intrinsics != IntrinsicsErrorConfig():
        cam = dataclasses.replace(cam, fx=cam.fx * s, fy=cam.fy * s, cx=cam.cx + float(dc[0]), cy=cam.cy + float(dc[1]))
    return cam


def draw_cell_errors(cfg: CellConfig, rig: RigConfig, seed: int) -> CellErrors:
    """The errors of one seeded run. Independent of every other random stream of the world."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCE11]))
    cameras = [_true_camera(c, cfg, rng) for c in rig.cameras]
    gel = rig.gelsight
    T_gel = perturb_pose(gel.hand_T_gel.matrix(), cfg.gel_mount.translation_mm, cfg.gel_mount.rotation_deg, rng)
    true_gel = gel
    if cfg.gel_mount != MountErrorConfig():
        true_gel = dataclasses.replace(true_gel, hand_T_gel=pose_config(T_gel))
    if cfg.gel_unit.gel_distance_mm != 0:
        true_gel = dataclasses.replace(true_gel, gel_distance_mm=gel.gel_distance_mm + cfg.gel_unit.gel_distance_mm)
    true_rig = dataclasses.replace(rig, cameras=cameras, gelsight=true_gel)
    lat = cfg.latency
    latency_ns = {c.name: round(1e6 * lat.per_camera_ms.get(c.name, lat.camera_ms)) for c in rig.cameras}
    latency_ns["gelsight"] = round(1e6 * lat.gelsight_ms)
    depth_scale = 1.0 + cfg.depth.scale_bias_rel * (1.0 if rng.random() < 0.5 else -1.0)
    kin = None
    if cfg.kinematics.error_mm > 0:
        k = 2 * math.pi / cfg.kinematics.wavelength_m
        dirs = np.array([_unit(rng) for _ in range(3)])
        amps = np.array([_unit(rng) for _ in range(3)]) * (1e-3 * cfg.kinematics.error_mm / math.sqrt(3))
        kin = KinematicField(amps, k * dirs, rng.uniform(0, 2 * math.pi, 3))
    brightness = 1.0 + cfg.gel_unit.brightness_rel * (1.0 if rng.random() < 0.5 else -1.0)
    return CellErrors(cfg, true_rig, latency_ns, 1e6 * lat.jitter_ms, depth_scale, kin,
                      float(rng.uniform(0, 2 * math.pi)), brightness, int(rng.integers(2**31)))


def displaced_part(mesh, cfg: PartErrorConfig, seed: int):
    """The true part of a mesh: scaled about the obj origin and displaced along its vertex normals by a
    smooth field. The same draw for the visual and the touch mesh of one object."""
    import trimesh

    if cfg.scale_rel == 0 and cfg.surface_mm == 0:
        return mesh
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A27]))
    s = 1.0 + cfg.scale_rel * (1.0 if rng.random() < 0.5 else -1.0)
    v = np.asarray(mesh.vertices, dtype=np.float64) * s
    if cfg.surface_mm > 0:
        waves = [(2 * math.pi / 0.02 * _unit(rng), rng.uniform(0, 2 * math.pi)) for _ in range(3)]
        field_m = sum(np.sin(v @ k + phase) for k, phase in waves) / math.sqrt(3) * (1e-3 * cfg.surface_mm)
        v = v + np.asarray(mesh.vertex_normals) * field_m[:, None]
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
