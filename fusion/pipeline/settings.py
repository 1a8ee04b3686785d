"""The pipeline's settings: how often each frontend runs and on what, how edge solves are screened and
trusted, and how the sequential mode's paper aligner runs. Session profiles (``configs/session/``) set
them; a log records them so that a replay reproduces the run."""

from __future__ import annotations

from dataclasses import dataclass

from vtloc.frontends.core.typed_config import check_number, check_numbers


@dataclass(frozen=True)
class PipelineSettings:
    """How often the frontends run, and on what."""

    heading_every_m: float = 0.02       # a POE heading per camera between frames this far apart
    edge_every_m: float = 0.03          # an edge solve per camera after this much hand travel
    edge_max_range_m: float = 0.6       # farther, the object is too small for a useful edge fit
    edge_up_sigma_deg: float = 2.0      # soft prior that the object rests flat on the table
    depth_median_px: int = 5            # median filter against depth speckle before depth edges (0: off)
    edge_min_consistent: int = 2        # agreeing solves needed before vision is trusted
    edge_agree_m: float = 0.015         # two solves agree: object positions this close ...
    edge_agree_deg: float = 8.0         # ... and orientations this close
    edge_gate_m: float = 0.03           # once trusted, a solve this far from the estimate is dropped
    edge_gate_deg: float = 15.0
    # Successive edge solves of one static object share their errors (same outline, similar views), yet
    # enter the graph as independent, so together they claim several times too little covariance and a
    # correct touch would be gated out. Inflate each solve's covariance.
    edge_cov_inflation: float = 10.0
    flip_check_range_m: float = 0.35    # closer, every admitted solve is also tried turned by π (see below)
    flip_votes: int = 2                 # consecutive clearly better turned solves that re-seed the estimate
    update_every_keyframes: int = 3     # iSAM2 update cadence (sooner after a new camera pose or touch)
    poe: bool = True
    edges: bool = True
    touch: bool = True
    touch_departure_dn: float = 6.0     # GelSight contact: mean change of the most changed 5 % of pixels
    paper_levels: tuple[int, ...] = (0, 1, 2, 3, 4)   # the paper's aligner (sequential mode): pyramid ...
    paper_iterations: int = 40                        # ... and gradient steps (each 12 renders per level)
    # The sequential mode's touch aligns from the paper's last visual estimate ("paper": its edge method
    # on the last edge frames, as in the paper's pipeline) or from vtloc's vision estimate ("vision").
    sequential_prior: str = "paper"
    # Benchmarks only: before the fused estimator takes a touch, ask its gate about wrong copies of it (a
    # tooth off by one 1.5 mm period, and 3 mm / 8° off); the answers go into diagnostics()["touches"].
    probe_wrong_touches: bool = False

    def __post_init__(self):
        check_numbers(self, ("heading_every_m", "edge_every_m", "edge_max_range_m", "edge_agree_m", "edge_gate_m",
                             "flip_check_range_m"), 0, 10.0, lo_open=True)
        check_numbers(self, ("edge_up_sigma_deg", "edge_agree_deg", "edge_gate_deg"), 0, 180.0, lo_open=True)
        check_number(self, "edge_cov_inflation", 0, 1e6, lo_open=True)
        check_number(self, "touch_departure_dn", 0, 255.0, lo_open=True)
        check_numbers(self, ("depth_median_px", "paper_iterations"), 0, 10_000)
        check_numbers(self, ("edge_min_consistent", "flip_votes", "update_every_keyframes"), 1, 10_000)
        check_number(self, "paper_levels", 0, 16)
        if self.sequential_prior not in ("paper", "vision"):
            raise ValueError(f"sequential_prior must be 'paper' or 'vision', got {self.sequential_prior!r}")
