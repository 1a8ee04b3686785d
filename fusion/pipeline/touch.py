"""The pipeline's touch frontend: GelSight contact detection, reconstruction and the alignments.

The first GelSight frame is the gel's background; a touch is a run of frames whose departure from it
exceeds ``touch_departure_dn``, and its deepest frame is measured when the touch ends (or at the
pipeline's ``finish``). ``measure`` reconstructs it and aligns it with the chosen tactile frontend
(``settings.frontends.tactile``), up to twice:

- for the fused and vision modes, from the fused estimate: vtloc's rank-aware alignment, or the paper's
  pyramid gradient descent with honest, rank-aware information (``tactile.paper_information``), so that
  it can be a factor like the improved one (or no measurement, with the reason);
- when the sequential mode runs, from the prior the pipeline gives it (the paper's own last visual
  estimate, or vision's): the paper's alignment as published (its fixed, full-rank information: the
  sequence replaces the pose by the touch), or the improved one. When that prior is the fused one, the
  fused alignment is reused.

``turn_costs`` aligns a touch from the estimate and from each of the turns its outline cannot tell
(``turns.outline_turns``): the pipeline re-seeds the estimate on a turn that fits clearly better.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.measurements import Tactile
from vtloc.frontends.core.poses import inverse, make_pose, rotvec_to_matrix
from vtloc.frontends.core.records import GelSightFrame
from vtloc.frontends.core.rig import RigConfig
from vtloc.frontends.gelsight.reconstruct import departure_dn

log = logging.getLogger(__name__)


@dataclass
class TouchResult:
    stamp_ns: int
    fused: Tactile | None                  # what the fused (and vision) estimators take
    sequential: Tactile | None             # what the sequential one takes (None: the same as ``fused``)
    decisions: dict[str, object] = field(default_factory=dict)
    probes: dict[str, object] = field(default_factory=dict)     # the gate on wrong copies (benchmarks)


def wrong_touches(meas: Tactile) -> dict[str, Tactile]:
    """Wrong copies of a touch, as a repetitive texture or a bad alignment would give: the object shifted
    in the gel frame by one 1.5 mm tooth along x, and by 3 mm along x turned 8° about the gel axis."""
    out = {}
    for name, R, t in (("tooth_1.5mm", np.eye(3), (0.0015, 0.0, 0.0)),
                       ("off_3mm_8deg", rotvec_to_matrix([0.0, 0.0, np.radians(8.0)]), (0.003, 0.0, 0.0))):
        out[name] = dataclasses.replace(meas, gel_T_obj=make_pose(R, t) @ meas.gel_T_obj, candidates=[])
    return out


class TouchFrontend:
    """Contact detection on the GelSight stream, and the measurement of each touch."""

    def __init__(self, rig: RigConfig, mesh, settings, calibration=None):
        self.gel = rig.gelsight
        self.hand_T_gel = rig.hand_T_gel_matrix()
        self.mesh = mesh
        self.settings = settings                       # the pipeline's (departure threshold, paper levels)
        self._calibration = calibration
        self.background: GelSightFrame | None = None   # the first frame, before any contact
        self.pressed: GelSightFrame | None = None      # the deepest frame of the touch in progress
        self._departure = 0.0
        self._reconstructed: tuple[int, object] | None = None   # (stamp_ns, reconstruction) of the last touch
        self._aligned: list[tuple[int, np.ndarray, Tactile]] = []   # (stamp_ns, prior, improved alignment), this touch

    def prepare(self) -> None:
        """Import the touch's modules and load the GelSight calibration now, and start computing its
        per-pixel background term on a thread: at the first contact they cost about 0.9 s here
        (scipy.signal's import alone 0.7 s), which an online session would otherwise spend at the moment
        it touches. A calibration that does not fit the rig fails here, before the arm moves."""
        from vtloc.frontends.tactile import align, paper  # noqa: F401

        self.calibration().warm(in_background=True)   # overlaps the approach; the first touch waits for it

    def calibration(self):
        if self._calibration is None:
            from vtloc.frontends.gelsight.calibration import calibration_for

            self._calibration = calibration_for(self.gel)
        return self._calibration

    def offer(self, frame: GelSightFrame) -> GelSightFrame | None:
        """Take a GelSight frame; returns the touch's deepest frame when this frame ends a touch."""
        if self.background is None:
            self.background = frame  # the first frame, before any contact, is the gel's background
            return None
        if frame.image.shape != self.background.image.shape:
            log.warning("GelSight frame %s differs from the background %s; skipped", frame.image.shape,
                        self.background.image.shape)
            return None
        departure = departure_dn(frame.image, self.background.image)
        if departure > self.settings.touch_departure_dn:
            # keep the deepest press of this touch (the largest departure), not a frame of the lift-off;
            # on ties the later, settled frame wins
            if self.pressed is None or departure >= self._departure:
                self.pressed, self._departure = frame, departure
            return None
        pressed, self.pressed = self.pressed, None
        return pressed

    def take_pending(self) -> GelSightFrame | None:
        """The deepest frame of a touch still in progress (at the end of a run), once."""
        pressed, self.pressed = self.pressed, None
        return pressed

    def measure(self, frame: GelSightFrame, world_T_hand: np.ndarray | None, prior_world_T_obj: np.ndarray | None,
                sequential_prior: Callable[[], tuple[np.ndarray, np.ndarray | None]] | None,
                timings_ms: dict[str, list[float]]) -> tuple[TouchResult, np.ndarray | None]:
        """Reconstruct and align a touch at FK ``world_T_hand`` from ``prior_world_T_obj`` (None: no trusted
        visual prior). With ``sequential_prior`` (the sequential mode runs) the touch is aligned for it too,
        from the (``world_T_obj``, covariance or None) it gives. Returns the result and that covariance."""
        from vtloc.frontends.tactile.align import no_contact

        t0 = time.perf_counter()
        rec = self._reconstruct(frame)
        result = TouchResult(frame.stamp_ns, None, None)
        seq_prior_cov = None
        if not rec.in_contact:
            result.fused = no_contact(frame.stamp_ns, rec.reason or "no contact in the reconstruction")
        elif world_T_hand is None or prior_world_T_obj is None:
            result.fused = no_contact(frame.stamp_ns, "no trusted visual prior to align the touch from")
        else:
            gel_T_world = inverse(world_T_hand @ self.hand_T_gel)
            maps = (rec.depth_mm, rec.normals, rec.mask)
            prior = gel_T_world @ prior_world_T_obj
            result.fused = self._align(maps, prior, frame.stamp_ns, timings_ms, as_factor=True)
            if sequential_prior is not None:
                world_T_obj_prior, seq_prior_cov = sequential_prior()
                seq_prior = gel_T_world @ world_T_obj_prior
                if self.settings.frontends.tactile == "paper" or not np.allclose(seq_prior, prior, atol=1e-9):
                    result.sequential = self._align(maps, seq_prior, frame.stamp_ns, timings_ms, as_factor=False)
        timings_ms["tactile"].append(1e3 * (time.perf_counter() - t0))
        return result, seq_prior_cov

    def turn_costs(self, frame: GelSightFrame, world_T_hand: np.ndarray, prior_world_T_obj: np.ndarray,
                   turns: list[np.ndarray], timings_ms: dict[str, list[float]]) -> list[float]:
        """The improved alignment's cost of the touch (its best candidate's, inf where it finds none) from
        the prior and from the prior turned by each of ``turns`` (``obj_T_obj'``), in that order."""
        rec = self._reconstruct(frame)
        if not rec.in_contact:
            return [float("inf")] * (1 + len(turns))
        gel_T_world = inverse(world_T_hand @ self.hand_T_gel)
        maps = (rec.depth_mm, rec.normals, rec.mask)
        costs = []
        for turn in [np.eye(4), *turns]:
            meas = self._align_improved(maps, gel_T_world @ prior_world_T_obj @ turn, frame.stamp_ns, timings_ms)
            costs.append(float(meas.candidates[0].cost) if meas.valid and meas.candidates else float("inf"))
        return costs

    def _reconstruct(self, frame: GelSightFrame):
        """The touch's reconstruction, once per frame (the turn check and the measurement share it)."""
        from vtloc.frontends.gelsight.reconstruct import reconstruct

        if self._reconstructed is None or self._reconstructed[0] != int(frame.stamp_ns):
            rec = reconstruct(frame.image, self.background.image, self.calibration(), self.gel.pixmm)
            self._reconstructed = (int(frame.stamp_ns), rec)
        return self._reconstructed[1]

    def _align_improved(self, maps, prior_gel_T_obj: np.ndarray, stamp_ns: int,
                        timings_ms: dict[str, list[float]]) -> Tactile:
        """The improved alignment, once per touch and prior: the turn check's alignment from the estimate
        is the measurement's when the estimate is kept."""
        from vtloc.frontends.tactile.align import align

        if self._aligned and self._aligned[0][0] != int(stamp_ns):
            self._aligned = []                     # another touch
        for _, prior, meas in self._aligned:
            if np.array_equal(prior, prior_gel_T_obj):
                return meas
        t1 = time.perf_counter()
        meas = align(*maps, self.mesh, prior_gel_T_obj, self.gel, stamp_ns=stamp_ns)
        timings_ms["align"].append(1e3 * (time.perf_counter() - t1))
        self._aligned.append((int(stamp_ns), prior_gel_T_obj, meas))
        return meas

    def _align(self, maps, prior_gel_T_obj: np.ndarray, stamp_ns: int, timings_ms: dict[str, list[float]], *,
               as_factor: bool) -> Tactile:
        """One alignment with the chosen tactile frontend. The paper's carries its published, fixed
        information in the sequence (``as_factor=False``) and honest information as a factor."""
        from vtloc.frontends.tactile.paper import PaperSettings, align_paper
        from vtloc.frontends.tactile.paper_information import honest_paper

        if self.settings.frontends.tactile != "paper":
            return self._align_improved(maps, prior_gel_T_obj, stamp_ns, timings_ms)
        t1 = time.perf_counter()
        meas = align_paper(*maps, self.mesh, prior_gel_T_obj, self.gel, stamp_ns=stamp_ns,
                           settings=PaperSettings(levels=self.settings.paper_levels,
                                                  max_iterations=self.settings.paper_iterations))
        timings_ms["align_paper"].append(1e3 * (time.perf_counter() - t1))
        if as_factor:
            t2 = time.perf_counter()
            meas = honest_paper(meas, *maps, self.mesh, prior_gel_T_obj, self.gel)
            timings_ms["paper_information"].append(1e3 * (time.perf_counter() - t2))
        return meas


def decision_dict(decision) -> dict:
    return {k: v for k, v in vars(decision).items() if isinstance(v, (bool, int, float, str))} \
        if hasattr(decision, "__dict__") else {"decision": str(decision)}
