"""Where a session's records and estimates go: the log, the truth tracker and the error track.

``RecordingSink`` takes every record of a session (sim, replay or robot) in time order: it writes it to
the log (when there is one), keeps the ground truth for scoring, feeds the pipeline, and writes back the
POE overlays and the estimates after each update. ``Track`` is the error and 1σ per update that the
report plots.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.records import RobotState
from vtloc.fusion.eval.metrics import TruthTracker


@dataclass
class Track:
    """Per update: the stamp, the hand height, and per mode the world error (when truth) and 1σ."""

    stamp_ns: list[int] = field(default_factory=list)
    height_m: list[float] = field(default_factory=list)
    err_mm: dict[str, list[float]] = field(default_factory=dict)
    sigma_mm: dict[str, list[float]] = field(default_factory=dict)


class RecordingSink:
    """Every record goes to the log, the truth tracker and the pipeline; estimates go back to the log."""

    def __init__(self, pipeline, writer=None, truth: TruthTracker | None = None, track: Track | None = None,
                 on_record=None):
        self.pipeline, self.writer, self.on_record = pipeline, writer, on_record
        self.truth = truth or TruthTracker()
        self.track = track or Track()
        self._headings_written = 0
        self._fk = None

    def __call__(self, record) -> None:
        if self.writer is not None:
            self.writer.write(record)
        self.truth(record)
        if self.on_record is not None:
            self.on_record(record)
        if isinstance(record, RobotState):
            self._fk = record.world_T_hand
        step = self.pipeline.consume(record)
        if self.writer is not None:
            for h in self.pipeline.headings[self._headings_written:]:
                if h.valid:
                    self.writer.write_poe(h.stamp1_ns, h.camera_id, h.poe_px)
            self._headings_written = len(self.pipeline.headings)
        if step is not None:
            self.on_step(step)

    def on_step(self, step) -> None:
        fused = step.estimates.get("fused") or next(iter(step.estimates.values()))
        if self.writer is not None and fused.constrained:
            self.writer.write_estimate(step.stamp_ns, fused.world_T_obj, fused.cov,
                                       {"mode": fused.mode, "solver": fused.solver, "constrained": True})
        t = self.track
        t.stamp_ns.append(int(step.stamp_ns))
        t.height_m.append(float(self._fk[2, 3]) if self._fk is not None else float("nan"))
        gt, _ = self.truth.at(step.stamp_ns)
        for mode, est in step.estimates.items():
            ok = est.constrained
            err = 1e3 * float(np.linalg.norm(est.world_T_obj[:3, 3] - gt.world_T_obj[:3, 3])) if (ok and gt) else np.nan
            sig = 1e3 * float(np.sqrt(np.trace(est.cov[3:, 3:]))) if ok else np.nan
            t.err_mm.setdefault(mode, []).append(err)
            t.sigma_mm.setdefault(mode, []).append(sig)


def estimate_json(est) -> dict:
    """An estimate as JSON: pose, covariance, predicted contact point, whether it is constrained."""
    contact = est.predicted_contact_obj
    return {"world_T_obj": np.asarray(est.world_T_obj).tolist(), "cov": np.asarray(est.cov).tolist(),
            "constrained": bool(est.constrained), "solver": est.solver,
            "predicted_contact_obj": None if contact is None else np.asarray(contact).tolist()}
