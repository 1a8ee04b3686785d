"""What tells the object from a look-alike beside it, for the pipeline's edge solves.

A cell's table holds more than the object: a box whose outline matches a circuit board's fits the board's
edges as well as the board does, and once two such fits agree, vision is trusted there and the servo
heads for the box. Two facts separate them (``frontends.edges.table`` and ``depth_check``):
- with depth (the frame's own, or the latest depth frame when the camera has none), the depth must not see
  the fitted object's surface higher above the table than the fit puts it: a fit to a look-alike's top,
  or one laid flat over a look-alike's footprint, fails;
- the object must rest on the table: a fit to a look-alike's top floats above it. The tolerance includes
  the fit's own σ of that gap, so a small part's right fit whose range (its weakest direction) is off by
  centimetres at a distance is not taken for a look-alike.

``LookAlikes`` builds a frame's check, and counts the fits from a trusted estimate that fail the
depth check: after ``edge_reacquire_after`` in a row, vision was trusted on a look-alike, and the pipeline
starts vision over (refuting that location in the screen).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.edges.depth_check import DepthCheck, table_depth_scale
from vtloc.frontends.edges.improved import DEPTH_DISAGREES
from vtloc.frontends.edges.table import TablePlane
from vtloc.fusion.pipeline.settings import PipelineSettings

# a colour-only camera's fits are checked against another camera's depth frame at most this much older
# or newer (the hand moves a few millimetres in that time, well inside the depth check's tolerance)
DEPTH_BORROW_NS = 200_000_000
SCALE_RANGE = (0.8, 1.25)    # a table depth scale outside this is not a camera's scale error: ignored


class LookAlikes:
    """The table and depth checks of each frame's edge fits, and the count of fits that failed them."""

    def __init__(self, settings: PipelineSettings, table_z_m: float):
        self.settings = settings
        self.table_z_m = float(table_z_m)
        # (stamp_ns, world_T_cam, its DepthCheck) of the latest depth frame: its table and scale are found once,
        # for its own fits and for the colour-only cameras' that borrow it
        self._last_depth: tuple[int, np.ndarray, DepthCheck] | None = None
        self._failed_in_row = 0

    def remember_depth(self, stamp_ns: int, world_T_cam: np.ndarray, K: np.ndarray, depth_m) -> None:
        if depth_m is not None and self.settings.edge_depth_check:
            self._last_depth = (int(stamp_ns), world_T_cam, self._own_check(K, depth_m, world_T_cam))

    def checks(self, K: np.ndarray, depth_m, stamp_ns: int, world_T_cam: np.ndarray, range_m: float):
        """(table, depth check) for a frame's edge fits; the depth check is None without depth."""
        return self.table(world_T_cam, range_m), self.depth_check(K, depth_m, stamp_ns, world_T_cam)

    def table(self, world_T_cam: np.ndarray, range_m: float) -> TablePlane | None:
        """The table as seen from ``world_T_cam``, its tolerance grown with range and by the fit's own σ
        (``edge_rests_on_table``, ``edge_table_sigmas``)."""
        st = self.settings
        if not st.edge_rests_on_table:
            return None
        return TablePlane.from_world(world_T_cam, self.table_z_m,
                                     st.edge_table_tolerance_m + st.edge_table_tolerance_per_m * range_m,
                                     st.edge_table_sigmas)

    def depth_check(self, K: np.ndarray, depth_m, stamp_ns: int, world_T_cam: np.ndarray) -> DepthCheck | None:
        """The frame's own depth, else the latest depth frame if it is recent enough; rescaled to the table
        it sees (``table_depth_scale``). None without depth or with ``edge_depth_check`` off."""
        if not self.settings.edge_depth_check:
            return None
        last = self._last_depth
        if depth_m is not None:
            if last is not None and last[0] == int(stamp_ns) and last[2].depth_m is depth_m:
                return last[2]                     # remembered just before: table and scale found already
            return self._own_check(K, depth_m, world_T_cam)
        if last is None or abs(int(stamp_ns) - last[0]) > DEPTH_BORROW_NS:
            return None
        _, world_T_depth, check = last
        return dataclasses.replace(check, depth_cam_T_cam=inverse(world_T_depth) @ world_T_cam)

    def _own_check(self, K: np.ndarray, depth_m, world_T_cam: np.ndarray) -> DepthCheck:
        st = self.settings
        table = TablePlane.from_world(world_T_cam, self.table_z_m, st.edge_table_tolerance_m)
        scale = table_depth_scale(K, depth_m, table)
        usable = scale is not None and SCALE_RANGE[0] < scale < SCALE_RANGE[1]
        return DepthCheck(K, depth_m, table, st.edge_depth_tolerance_m, st.edge_depth_tolerance_rel,
                          scale=scale if usable else 1.0)

    def failed_again(self, pose: CamPose, prior: np.ndarray | None) -> bool:
        """Whether fits from the trusted estimate (``prior``) failed the depth check once too often in a row.

        Only the depth counts: a fit off the table may be the object's own range error at a distance (its
        weakest direction), while a surface where the depth sees none is not."""
        if prior is None or pose.converged:
            self._failed_in_row = 0
            return False
        if DEPTH_DISAGREES not in pose.reason:
            return False
        self._failed_in_row += 1
        if self._failed_in_row < self.settings.edge_reacquire_after:
            return False
        self._failed_in_row = 0
        return True
