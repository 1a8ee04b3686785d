"""The pipeline's touch: GelSight contact detection, reconstruction and both alignments (DESIGN §5.4, §6.3).

``TouchFrontend`` is a part of ``Pipeline`` (which inherits it) kept in its own module. The first GelSight
frame is the gel's background; a touch is a run of frames whose departure from it exceeds
``touch_departure_dn``, and its deepest frame is reconstructed and aligned when the touch ends (or at
``finish``). The fused and vision modes get vtloc's alignment from the fused estimate; the sequential
mode the paper's, from the paper's own last visual estimate (``paper_vision``), as in the paper's pipeline.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from vtloc.frontends.core.measurements import Tactile
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.core.records import GelSightFrame
from vtloc.frontends.gelsight.reconstruct import departure_dn

log = logging.getLogger(__name__)


@dataclass
class TouchResult:
    stamp_ns: int
    improved: Tactile | None
    paper: Tactile | None
    decisions: dict[str, object] = field(default_factory=dict)


class TouchFrontend:
    """Touch handling for ``Pipeline``; not used on its own."""

    def _gelsight_frame(self, frame: GelSightFrame) -> None:
        if not self.settings.touch:
            return
        if self._gel_background is None:
            self._gel_background = frame  # the first frame, before any contact, is the gel's background
            return
        if frame.image.shape != self._gel_background.image.shape:
            log.warning("GelSight frame %s differs from the background %s; skipped", frame.image.shape,
                        self._gel_background.image.shape)
            return
        departure = departure_dn(frame.image, self._gel_background.image)
        if departure > self.settings.touch_departure_dn:
            # keep the deepest press of this touch (the largest departure), not a frame of the lift-off;
            # on ties the later, settled frame wins
            if self._touch_frame is None or departure >= self._touch_departure:
                self._touch_frame, self._touch_departure = frame, departure
        elif self._touch_frame is not None:
            self._process_touch(self._touch_frame)
            self._touch_frame = None

    def prepare_touch(self) -> None:
        """Import the touch's modules and load the GelSight calibration now, and start computing its
        per-pixel background term on a thread: at the first contact they cost about 0.9 s here
        (scipy.signal's import alone 0.7 s), which an online session would otherwise spend at the moment
        it touches. A calibration that does not fit the rig fails here, before the arm moves."""
        from vtloc.frontends.tactile import align as tactile_align  # noqa: F401

        self._calib().warm(in_background=True)   # overlaps the approach; the first touch waits for it

    def _calib(self):
        if self._calibration is None:
            from vtloc.frontends.gelsight.calibration import calibration_for

            self._calibration = calibration_for(self.rig.gelsight)
        return self._calibration

    def _process_touch(self, frame: GelSightFrame) -> None:
        from vtloc.frontends.gelsight.reconstruct import reconstruct
        from vtloc.frontends.tactile.align import align, no_contact
        from vtloc.frontends.tactile.paper import align_paper

        if self.steps:
            self.update(self.steps[-1].stamp_ns)   # the touch aligns from the freshest visual estimate
        gel = self.rig.gelsight
        t0 = time.perf_counter()
        rec = reconstruct(frame.image, self._gel_background.image, self._calib(), gel.pixmm)
        result = TouchResult(frame.stamp_ns, None, None)
        if not rec.in_contact:
            result.improved = no_contact(frame.stamp_ns, rec.reason or "no contact in the reconstruction")
        elif self._fk is None or self.object_estimate() is None:
            result.improved = no_contact(frame.stamp_ns, "no trusted visual prior to align the touch from")
        else:
            seq_prior_cov = None
            world_T_gel = self._fk @ gel.hand_T_gel.matrix()
            prior = inverse(world_T_gel) @ self.object_estimate("fused")
            args = (rec.depth_mm, rec.normals, rec.mask, self.obj.mesh)
            t1 = time.perf_counter()
            result.improved = align(*args, prior, gel, stamp_ns=frame.stamp_ns)
            self.timings_ms["align"].append(1e3 * (time.perf_counter() - t1))
            if "sequential" in self.estimators:
                from vtloc.frontends.tactile.paper import PaperSettings

                world_T_obj_prior, seq_prior_cov = self._sequential_prior()
                paper_prior = inverse(world_T_gel) @ world_T_obj_prior
                t1 = time.perf_counter()
                result.paper = align_paper(*args, paper_prior, gel, stamp_ns=frame.stamp_ns,
                                           settings=PaperSettings(levels=self.settings.paper_levels,
                                                                  max_iterations=self.settings.paper_iterations))
                self.timings_ms["align_paper"].append(1e3 * (time.perf_counter() - t1))
        self.timings_ms["tactile"].append(1e3 * (time.perf_counter() - t0))
        for mode, est in self.estimators.items():
            if mode == "sequential" and result.paper is not None:
                result.decisions[mode] = est.add_tactile(result.paper, prior_cov=seq_prior_cov)
            else:
                result.decisions[mode] = est.add_tactile(result.improved)
        self.touches.append(result)
        self._dirty = True

    def _sequential_prior(self):
        """(``world_T_obj``, its covariance or None) the paper's aligner starts from: the paper's own last
        visual estimate (``paper_vision``), or vtloc's vision estimate (covariance None: the sequential
        estimator's own) when so configured or when the paper's edge pose failed (logged, and in
        ``diagnostics()["paper_vision"]``)."""
        if self.paper_vision is not None:
            t0 = time.perf_counter()
            paper = self.paper_vision.estimate()
            self.timings_ms["paper_vision"].append(1e3 * (time.perf_counter() - t0))
            if paper.world_T_obj is not None:
                return paper.world_T_obj, paper.cov
            log.warning("sequential: the paper's edge pose failed (%s); its touch aligns from vtloc's vision",
                        paper.reason)
        return (self.object_estimate("vision") if "vision" in self.estimators else self.object_estimate()), None


def decision_dict(decision) -> dict:
    return {k: v for k, v in vars(decision).items() if isinstance(v, (bool, int, float, str))} \
        if hasattr(decision, "__dict__") else {"decision": str(decision)}
