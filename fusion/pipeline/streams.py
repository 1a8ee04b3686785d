"""Per-stream order and gap bookkeeping for any record source.

The estimator needs records in time order. A record older than the newest one of its stream is dropped
and counted; a gap longer than ``GAP_PERIODS`` nominal periods is counted as dropped frames; streams the
rig names but the source never sent (a log without GelSight) are listed as missing.
"""

from __future__ import annotations

from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState
from vtloc.frontends.core.rig import RigConfig

GAP_PERIODS = 2.5


class StreamCheck:
    def __init__(self, rig: RigConfig, robot_rate_hz: float = 125.0):
        self._period_ns = {f"camera/{c.name}": 1e9 / c.rate_hz for c in rig.cameras}
        self._period_ns["gelsight"] = 1e9 / rig.gelsight.rate_hz
        self._period_ns["robot"] = 1e9 / robot_rate_hz
        self._last: dict[str, int] = {}
        self.out_of_order: dict[str, int] = {}
        self.gaps: dict[str, dict] = {}

    @staticmethod
    def stream_of(record) -> str | None:
        if isinstance(record, RobotState):
            return "robot"
        if isinstance(record, CameraFrame):
            return f"camera/{record.camera_id}"
        if isinstance(record, GelSightFrame):
            return "gelsight"
        return None

    def accept(self, record) -> bool:
        """False for a record older than (or as old as) its stream's newest: drop it."""
        stream = self.stream_of(record)
        if stream is None:
            return True
        stamp = int(record.stamp_ns)
        last = self._last.get(stream)
        if last is not None and stamp <= last:
            self.out_of_order[stream] = self.out_of_order.get(stream, 0) + 1
            return False
        period = self._period_ns.get(stream)
        # GelSight frames come only while touching: its silences are no gaps
        if last is not None and period and stream != "gelsight" and stamp - last > GAP_PERIODS * period:
            g = self.gaps.setdefault(stream, {"count": 0, "missing_records": 0, "longest_s": 0.0})
            g["count"] += 1
            g["missing_records"] += round((stamp - last) / period) - 1
            g["longest_s"] = max(g["longest_s"], (stamp - last) / 1e9)
        self._last[stream] = stamp
        return True

    def report(self) -> dict:
        expected = list(self._period_ns)
        missing = [s for s in expected if s not in self._last]
        return {"seen": sorted(self._last), "missing": missing, "out_of_order_dropped": dict(self.out_of_order),
                "gaps": self.gaps}
