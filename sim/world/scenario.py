"""Scenario configs for the synthetic world: where the object lies, how the hand
approaches it, how much the wrist plays, and how noisy the sensors are.

Loaded strictly from ``configs/scenarios/<name>.yaml``. Everything that can be checked without a mesh is
checked here, at load, so a bad scenario fails before anything is rendered: a placement off the table, a
goal that would land off the table, out-of-range press depths or noise levels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.calibration_uncertainty import CalibrationUncertainty
from vtloc.frontends.core.errors import ConfigError
from vtloc.sim.world.calibration import CalibrationConfig
from vtloc.sim.world.cell import CellConfig

MAX_GOAL_ERROR_M = 0.10  # the paper's setting: the initial goal estimate is off by up to ±10 cm in x and y


@dataclass(frozen=True)
class Placement:
    """The object's pose on the table: position of the mesh origin in world x, y and yaw about world z."""

    x_m: float = 0.5
    y_m: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self):
        typed_config.check_numbers(self, ("x_m", "y_m"), -10.0, 10.0)
        typed_config.check_number(self, "yaw_deg", -360.0, 360.0)


@dataclass(frozen=True)
class TableConfig:
    """A flat, dark, textured table top (the paper's black background, with texture for optical flow)."""

    center_m: tuple[float, float] = (0.5, 0.0)
    size_m: tuple[float, float] = (4.0, 4.0)   # large enough to fill the wide camera's view from 1 m
    z_m: float = 0.0
    texture_seed: int = 7
    texture_px: int = 1024          # texels along each side of one texture tile
    texture_tile_m: float = 0.5     # the texture repeats every this many metres (0.5 mm texels by default)

    def __post_init__(self):
        typed_config.check_number(self, "center_m", -10.0, 10.0, label="table.center_m")
        typed_config.check_number(self, "z_m", -2.0, 2.0, label="table.z_m")
        if any(not s > 0 for s in self.size_m):
            raise ValueError(f"table.size_m: sizes must be positive, got {typed_config.fmt(self.size_m)}")
        if not self.texture_tile_m > 0:
            raise ValueError(f"table.texture_tile_m: must be positive, got {self.texture_tile_m}")
        if not 64 <= self.texture_px <= 8192:
            raise ValueError(f"table.texture_px: must be in [64, 8192], got {self.texture_px}")

    def contains(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        hx, hy = self.size_m[0] / 2 - margin_m, self.size_m[1] / 2 - margin_m
        return abs(x - self.center_m[0]) <= hx and abs(y - self.center_m[1]) <= hy


@dataclass(frozen=True)
class GoalErrorConfig:
    """The planned goal's error in world x, y: a fixed offset plus, optionally, a seeded uniform draw."""

    fixed_m: tuple[float, float] = (0.0, 0.0)
    random_max_m: float = 0.0       # > 0: add a uniform draw in ±random_max_m per axis, from the run seed

    def __post_init__(self):
        if self.random_max_m < 0:
            raise ValueError(f"goal_error.random_max_m: must be >= 0, got {self.random_max_m}")
        for axis, e in zip("xy", self.fixed_m):
            if abs(e) + self.random_max_m > MAX_GOAL_ERROR_M + 1e-12:
                raise ValueError(
                    f"goal_error: |fixed_m {axis}| + random_max_m = {abs(e) + self.random_max_m:.3f} m "
                    f"exceeds the ±{MAX_GOAL_ERROR_M} m the approach is designed for"
                )

    @property
    def max_abs_m(self) -> tuple[float, float]:
        return abs(self.fixed_m[0]) + self.random_max_m, abs(self.fixed_m[1]) + self.random_max_m


@dataclass(frozen=True)
class PlayConfig:
    """Unmeasured wrist play: a rotation about the wrist centre that kinematics does not see.

    Each camera frame draws a fresh rotation vector with ``play_deg`` std per axis (hand frame), about a
    centre ``lever_m`` behind the TCP along the hand's z axis. An optional slow drift adds an
    Ornstein-Uhlenbeck rotation with stationary std ``drift_deg`` per axis and correlation length
    ``drift_length_m`` of hand travel.
    """

    play_deg: float = 0.0
    lever_m: float = 0.17
    drift_deg: float = 0.0
    drift_length_m: float = 0.2

    def __post_init__(self):
        if not 0 <= self.play_deg <= 5.0:
            raise ValueError(f"play.play_deg: must be in [0, 5] degrees, got {self.play_deg}")
        if not 0 <= self.drift_deg <= 5.0:
            raise ValueError(f"play.drift_deg: must be in [0, 5] degrees, got {self.drift_deg}")
        if not 0 <= self.lever_m <= 0.5:
            raise ValueError(f"play.lever_m: must be in [0, 0.5] m, got {self.lever_m}")
        if not self.drift_length_m > 0:
            raise ValueError(f"play.drift_length_m: must be positive, got {self.drift_length_m}")


@dataclass(frozen=True)
class CameraNoiseConfig:
    """Image synthesis effects applied to every rendered camera frame."""

    rgb_noise_dn: float = 2.0            # Gaussian sensor noise std, in 8-bit digital numbers
    depth_noise_scale: float = 1.0       # multiplies each camera's depth_noise_m from the rig
    depth_quantization_mm: int = 1       # depth is rounded to this step before it is stored
    defocus_blur: bool = True            # blur closer than the camera's color_min_range_m
    max_blur_sigma_px: float = 6.0

    def __post_init__(self):
        if not 0 <= self.rgb_noise_dn <= 50:
            raise ValueError(f"camera_noise.rgb_noise_dn: must be in [0, 50], got {self.rgb_noise_dn}")
        if self.depth_noise_scale < 0:
            raise ValueError(f"camera_noise.depth_noise_scale: must be >= 0, got {self.depth_noise_scale}")
        if self.depth_quantization_mm < 1:
            raise ValueError(f"camera_noise.depth_quantization_mm: must be >= 1, got {self.depth_quantization_mm}")
        if self.max_blur_sigma_px < 0:
            raise ValueError(f"camera_noise.max_blur_sigma_px: must be >= 0, got {self.max_blur_sigma_px}")


@dataclass(frozen=True)
class TouchConfig:
    """The final descent and press."""

    standoff_mm: float = 2.0             # the approach stops this far above the planned goal
    press_depth_mm: float = 1.0          # indentation after first contact
    speed_mps: float = 0.005             # descent and press speed
    hold_s: float = 0.1                  # time held at full press
    gelsight_noise_dn: float = 7.0       # TACTO's sigma = 7/255
    max_travel_m: float = 0.15           # give up if nothing is touched within this much descent

    def __post_init__(self):
        if not 0.5 <= self.press_depth_mm <= 1.5:
            raise ValueError(f"touch.press_depth_mm: must be in [0.5, 1.5] mm, got {self.press_depth_mm}")
        if self.standoff_mm < 0:
            raise ValueError(f"touch.standoff_mm: must be >= 0, got {self.standoff_mm}")
        if not self.speed_mps > 0:
            raise ValueError(f"touch.speed_mps: must be positive, got {self.speed_mps}")
        if self.hold_s < 0:
            raise ValueError(f"touch.hold_s: must be >= 0, got {self.hold_s}")
        if not 0 <= self.gelsight_noise_dn <= 50:
            raise ValueError(f"touch.gelsight_noise_dn: must be in [0, 50], got {self.gelsight_noise_dn}")
        if not self.max_travel_m > 0:
            raise ValueError(f"touch.max_travel_m: must be positive, got {self.max_travel_m}")


@dataclass(frozen=True)
class ScenarioConfig:
    name: str
    object: str = "box_cutter"
    placement: Placement = field(default_factory=Placement)
    placements: list[Placement] = field(default_factory=list)   # extra placements for benches
    table: TableConfig = field(default_factory=TableConfig)
    start_height_m: float = 1.0          # hand start height above the planned contact
    waypoints: int = 100
    hand_speed_mps: float = 0.1
    robot_rate_hz: float = 125.0
    goal_error: GoalErrorConfig = field(default_factory=GoalErrorConfig)
    play: PlayConfig = field(default_factory=PlayConfig)
    camera_noise: CameraNoiseConfig = field(default_factory=CameraNoiseConfig)
    touch: TouchConfig = field(default_factory=TouchConfig)
    # The hand's speed varies by ± this fraction along the approach (period ``speed_modulation_period_m``
    # of travel), as a real arm's waypoint moves do; the varying speed is what makes a camera's stream
    # latency observable against its hand-eye offset.
    speed_modulation: float = 0.0
    speed_modulation_period_m: float = 0.1
    cell: CellConfig = field(default_factory=CellConfig)   # the errors of a real cell (all off: the lab)
    # What the recorded rig claims about its own calibration (its calibration_uncertainty block): what the
    # user of such a cell would write; none: the perfect lab's, calibrated to a hair.
    rig_uncertainty: CalibrationUncertainty | None = None
    # A calibration session instead of an approach: a ChArUco board on the table, the board views and
    # touches of a calibration block (``calibration.py``); none: the approach
    calibration: CalibrationConfig | None = None
    description: str = ""

    def __post_init__(self):
        if not 0.05 <= self.start_height_m <= 1.3:
            raise ValueError(f"start_height_m: must be in [0.05, 1.3] m, got {self.start_height_m}")
        if self.waypoints < 2:
            raise ValueError(f"waypoints: need at least 2, got {self.waypoints}")
        if not 0 < self.hand_speed_mps <= 0.5:
            raise ValueError(f"hand_speed_mps: must be in (0, 0.5] m/s, got {self.hand_speed_mps}")
        if not 10 <= self.robot_rate_hz <= 1000:
            raise ValueError(f"robot_rate_hz: must be in [10, 1000] Hz, got {self.robot_rate_hz}")
        if not 0 <= self.speed_modulation < 0.9:
            raise ValueError(f"speed_modulation: must be in [0, 0.9), got {self.speed_modulation}")
        if not self.speed_modulation_period_m > 0:
            raise ValueError(f"speed_modulation_period_m: must be positive, got {self.speed_modulation_period_m}")
        for i, p in enumerate(self.all_placements):
            where = "placement" if i == 0 else f"placements[{i - 1}]"
            if not self.table.contains(p.x_m, p.y_m):
                raise ValueError(
                    f"{where}: object at ({p.x_m}, {p.y_m}) m lies off the table "
                    f"(centre {list(self.table.center_m)}, size {list(self.table.size_m)})"
                )
            ex, ey = self.goal_error.max_abs_m
            for sx in (-1, 1):
                for sy in (-1, 1):
                    gx, gy = p.x_m + sx * ex, p.y_m + sy * ey
                    if not self.table.contains(gx, gy):
                        raise ValueError(
                            f"goal_error: with {where} the planned goal can reach ({gx:.3f}, {gy:.3f}) m, "
                            f"off the table (centre {list(self.table.center_m)}, size {list(self.table.size_m)})"
                        )

    @property
    def all_placements(self) -> list[Placement]:
        return [self.placement, *self.placements]

    def with_overrides(self, **changes) -> ScenarioConfig:
        """A re-validated copy with fields replaced; ``play__play_deg=0.5`` reaches into a nested config,
        ``cell__latency__camera_ms=40`` two levels deep."""
        try:
            return _replace_nested(self, changes)
        except (TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"scenario {self.name}: {exc}") from exc


def _replace_nested(obj, changes: dict):
    top: dict = {}
    nested: dict[str, dict] = {}
    for key, value in changes.items():
        head, _, rest = key.partition("__")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    for head, fields in nested.items():
        top[head] = _replace_nested(top.get(head, getattr(obj, head)), fields)
    return dataclasses.replace(obj, **top)


def load_scenario(name_or_path: str | Path) -> ScenarioConfig:
    """Load ``configs/scenarios/<name>.yaml`` or a YAML path; fails with ``ConfigError`` naming the key."""
    return typed_config.load_yaml(ScenarioConfig, typed_config.resolve_config("scenarios", name_or_path))


def draw_goal_error(cfg: GoalErrorConfig, rng: np.random.Generator) -> np.ndarray:
    """The goal error (x, y) in m for one run: the fixed offset plus the seeded uniform draw."""
    err = np.asarray(cfg.fixed_m, dtype=np.float64)
    if cfg.random_max_m > 0:
        err = err + rng.uniform(-cfg.random_max_m, cfg.random_max_m, size=2)
    return err
