"""A calibration session in the synthetic world: a ChArUco board on the table, a calibration block on
it, and the hand's calibration motion.

A scenario with a ``calibration`` block (``configs/scenarios/handeye.yaml``) renders the board as a
printed sheet and records, instead of an approach, the calibration motion (``calibration_motion``): the
board views, then touches of the block's domes. The cell's errors are those of the scenario's ``cell``
block, so every calibration command can be scored against the truth.

The calibration block is a 30 mm square pillar with three 3 mm hemispherical domes on its top, standing
at the scenario's placement (on the board): a sphere's contact circle gives the sphere centre's place in
the gel and its press depth, whatever the tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from vtloc.frontends.core.calibration_poses import ViewPlan
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose

CALIBRATION_BLOCK = "calibration_block"
BLOCK_SIZE_M = (0.03, 0.03, 0.06)
DOME_RADIUS_M = 0.003
DOMES_XY_M = ((-0.0035, -0.00202), (0.0035, -0.00202), (0.0, 0.00404))   # a 7 mm triangle about the top's centre


@dataclass(frozen=True)
class BoardPlacement:
    """The board's centre on the table and its yaw about world z."""

    x_m: float = 0.5
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class ViewsConfig:
    """The board views: ``frontends.core.calibration_poses.ViewPlan`` plus how the hand moves and holds."""

    count: int = 20
    distance_m: tuple[float, float] = (0.26, 0.32)
    max_tilt_deg: float = 20.0
    min_tilt_deg: float = 6.0
    max_yaw_deg: float = 60.0
    pivot_m: float = 0.1
    min_visible: float = 0.6
    hold_s: float = 0.8
    speed_mps: float = 0.1
    turn_dps: float = 30.0

    def __post_init__(self):
        self.plan()   # checks the plan's fields
        if not 0 < self.hold_s <= 10 or not 0 < self.speed_mps <= 0.5 or not 0 < self.turn_dps <= 180:
            raise ConfigError("views: hold_s in (0, 10] s, speed_mps in (0, 0.5] m/s, turn_dps in (0, 180]")

    def plan(self) -> ViewPlan:
        return ViewPlan(self.count, self.distance_m, self.max_tilt_deg, self.min_tilt_deg, self.max_yaw_deg,
                        self.pivot_m, self.min_visible)


@dataclass(frozen=True)
class TouchesConfig:
    """Touches of the calibration block's domes: in each, one dome touches first (the hand tilted by up to
    ``max_tilt_deg`` away from the others), landing on a ring of radius ``spread_mm`` on the gel, at a new
    place each time."""

    count: int = 8
    max_tilt_deg: float = 6.0
    spread_mm: float = 4.5
    standoff_mm: float = 3.0
    press_mm: float = 1.0
    speed_mps: float = 0.005
    hold_s: float = 1.0

    def __post_init__(self):
        if not 0 <= self.count <= 50:
            raise ConfigError(f"touches.count: must be in [0, 50], got {self.count}")
        if not (0 <= self.max_tilt_deg <= 8 and 0 <= self.spread_mm <= 6 and 0.3 <= self.press_mm <= 1.5):
            raise ConfigError("touches: max_tilt_deg in [0, 8], spread_mm in [0, 6], press_mm in [0.3, 1.5]")
        if not (self.standoff_mm > 0 and self.speed_mps > 0 and self.hold_s > 0):
            raise ConfigError("touches: standoff_mm, speed_mps and hold_s must be positive")


@dataclass(frozen=True)
class CalibrationConfig:
    board: str = "charuco:9x7,30,22,DICT_4X4_50"
    board_placement: BoardPlacement = field(default_factory=BoardPlacement)
    board_thickness_mm: float = 3.0
    print_dn: tuple[float, float] = (25.0, 200.0)     # the print's black and white, as the cameras see them
    views: ViewsConfig = field(default_factory=ViewsConfig)
    touches: TouchesConfig = field(default_factory=TouchesConfig)

    def __post_init__(self):
        self.spec()
        if not 0 <= self.board_thickness_mm <= 20:
            raise ConfigError(f"board_thickness_mm: must be in [0, 20], got {self.board_thickness_mm}")
        if not 0 <= self.print_dn[0] < self.print_dn[1] <= 255:
            raise ConfigError(f"print_dn: need 0 <= black < white <= 255, got {list(self.print_dn)}")

    def spec(self) -> BoardSpec:
        return BoardSpec.parse(self.board)

    def world_T_board(self, table_z_m: float) -> np.ndarray:
        """The board frame (origin at its first corner, z into the table) for the configured placement."""
        p = self.board_placement
        c, s = math.cos(math.radians(p.yaw_deg)), math.sin(math.radians(p.yaw_deg))
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
        centre = np.array([p.x_m, p.y_m, table_z_m + 1e-3 * self.board_thickness_mm])
        return make_pose(R, centre - R @ self.spec().center_m)

    def texture(self) -> np.ndarray:
        """The printed board as an RGB texture."""
        black, white = self.print_dn
        gray = self.spec().image(160).astype(np.float32) / 255.0
        rgb = np.repeat((black + (white - black) * gray)[..., None], 3, axis=2)
        return np.ascontiguousarray(rgb.round().astype(np.uint8))


def calibration_block(fine: bool = True) -> trimesh.Trimesh:
    """The block (obj frame: z up from the table, the top's centre on the z axis): a pillar with three
    hemispherical domes on its top. The domes are separate closed shells sunk to their equator in the top."""
    sx, sy, sz = BLOCK_SIZE_M
    pillar = trimesh.creation.box((sx, sy, sz))
    pillar.apply_translation((0.0, 0.0, sz / 2))
    parts = [pillar]
    for x, y in DOMES_XY_M:
        dome = trimesh.creation.icosphere(subdivisions=5 if fine else 2, radius=DOME_RADIUS_M)
        dome.apply_translation((x, y, sz))
        parts.append(dome)
    return trimesh.util.concatenate(parts)


def dome_centers_obj() -> np.ndarray:
    """The domes' sphere centres in the obj frame (3×3, m)."""
    return np.array([[x, y, BLOCK_SIZE_M[2]] for x, y in DOMES_XY_M])


def calibration_block_model():
    """The block as an object model (config, touch mesh, visual mesh) for the world."""
    from vtloc.frontends.objects.library import ObjectModel
    from vtloc.frontends.objects.model import ObjectConfig

    top = (0.0, 0.0, BLOCK_SIZE_M[2] + DOME_RADIUS_M)
    config = ObjectConfig(name=CALIBRATION_BLOCK, source=f"sim:{CALIBRATION_BLOCK}",
                          bbox_m=(BLOCK_SIZE_M[0], BLOCK_SIZE_M[1], BLOCK_SIZE_M[2] + DOME_RADIUS_M),
                          contact_point_m=top, description="a 30 mm pillar with three 3 mm domes on its top")
    return ObjectModel(config, calibration_block(True), calibration_block(False))
