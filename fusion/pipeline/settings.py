"""The pipeline's settings: which method runs each frontend (``frontends``), how often each runs and on
what, how edge solves are screened and trusted, and how the paper's tactile aligner runs. Session profiles
(``configs/session/``) set them; a log records them (the frontend choice too) so that a replay reproduces
the run."""

from __future__ import annotations

from dataclasses import dataclass, field

from vtloc.frontends.core.typed_config import check_number, check_numbers
from vtloc.fusion.pipeline.frontend_choice import FrontendChoice

SEQUENTIAL_PRIORS = ("auto", "paper", "vision")


@dataclass(frozen=True)
class PipelineSettings:
    """Which frontends run, how often, and on what."""

    frontends: FrontendChoice = field(default_factory=FrontendChoice)
    heading_every_m: float = 0.02       # a POE heading per camera between frames this far apart
    # The paper's POE does not remove the frames' rotation, which moves it by f·ω·Z/Δz: over 2 cm at 0.5 m a
    # 0.35° jitter is 90 px. Its own table was measured on 10 cm windows (about 20 px), so it runs on those.
    paper_heading_every_m: float = 0.10
    edge_every_m: float = 0.03          # an edge solve per camera after this much hand travel
    # The paper's edge pose costs about 2 s a solve (every probe of its gradient is a render): it runs
    # every this much travel, and on each camera's last frame before the touch.
    paper_edge_every_m: float = 0.10
    edge_max_range_m: float = 0.6       # farther, the object is too small for a useful edge fit
    edge_up_sigma_deg: float = 2.0      # soft prior that the object rests flat on the table
    depth_median_px: int = 5            # median filter against depth speckle before depth edges (0: off)
    edge_min_consistent: int = 2        # agreeing solves needed before vision is trusted
    edge_agree_m: float = 0.015         # two solves agree: object positions this close ...
    edge_agree_deg: float = 8.0         # ... and orientations this close
    edge_gate_m: float = 0.03           # once trusted, a solve this far from the estimate is dropped
    edge_gate_deg: float = 15.0
    # The object rests on the table (rig safety's table_z_m): an edge fit whose lowest point lies farther
    # from the table than this tolerance, plus this much per metre of range (a real cell's errors grow with
    # range), combined in quadrature with edge_table_sigmas of the fit's own σ of that gap (an edge fit's
    # range is its weakest direction: a small part's is centimetres at half a metre), is a look-alike.
    edge_rests_on_table: bool = True
    edge_table_tolerance_m: float = 0.01
    edge_table_tolerance_per_m: float = 0.04
    edge_table_sigmas: float = 3.0
    edge_reacquire_after: int = 3
    # With a depth image (rescaled to the table it sees; for a colour-only camera the latest depth frame),
    # an edge fit where the depth sees the object's camera-facing surface higher above the table than the
    # fit puts it, by more than this plus this fraction of the range, is a look-alike too, even one the
    # object lies flat over. After edge_reacquire_after such fits in a row from a trusted estimate, vision
    # starts over from the coarse step and that location is refuted.
    edge_depth_check: bool = True
    edge_depth_tolerance_m: float = 0.004
    edge_depth_tolerance_rel: float = 0.015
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
    # Where the outline cannot tell a quarter turn (a square board), the first touch is also aligned from the
    # estimate turned by each turn the outline cannot tell; the best turn, if its alignment cost is below this
    # fraction of the estimate's, re-seeds the estimate turned (0: off). Improved tactile frontend only.
    touch_turn_ratio: float = 0.5
    paper_levels: tuple[int, ...] = (0, 1, 2, 3, 4)   # the paper's tactile aligner: pyramid ...
    paper_iterations: int = 40                        # ... and gradient steps (each 12 renders per level)
    # The sequential mode's touch aligns from the paper's last visual estimate ("paper": its edge method
    # on the last edge frames, as in the paper's pipeline) or from vtloc's vision estimate ("vision");
    # "auto": the paper's with the paper's edge frontend, vision's with the improved one.
    sequential_prior: str = "auto"
    # Benchmarks only: before the fused estimator takes a touch, ask its gate about wrong copies of it (a
    # tooth off by one 1.5 mm period, and 3 mm / 8° off); the answers go into diagnostics()["touches"].
    probe_wrong_touches: bool = False

    def __post_init__(self):
        if not isinstance(self.frontends, FrontendChoice):
            raise ValueError(f"frontends: expected a FrontendChoice, got {type(self.frontends).__name__}")
        check_numbers(self, ("heading_every_m", "paper_heading_every_m", "edge_every_m", "paper_edge_every_m",
                             "edge_max_range_m", "edge_agree_m", "edge_gate_m", "flip_check_range_m",
                             "edge_table_tolerance_m", "edge_depth_tolerance_m"), 0, 10.0, lo_open=True)
        check_numbers(self, ("edge_table_tolerance_per_m", "edge_depth_tolerance_rel"), 0, 1.0)
        check_numbers(self, ("edge_up_sigma_deg", "edge_agree_deg", "edge_gate_deg"), 0, 180.0, lo_open=True)
        check_number(self, "edge_cov_inflation", 0, 1e6, lo_open=True)
        check_number(self, "edge_table_sigmas", 0, 100.0)
        check_number(self, "touch_departure_dn", 0, 255.0, lo_open=True)
        check_number(self, "touch_turn_ratio", 0, 1.0)
        check_numbers(self, ("depth_median_px", "paper_iterations"), 0, 10_000)
        check_numbers(self, ("edge_min_consistent", "flip_votes", "update_every_keyframes", "edge_reacquire_after"),
                      1, 10_000)
        check_number(self, "paper_levels", 0, 16)
        if self.sequential_prior not in SEQUENTIAL_PRIORS:
            raise ValueError(f"sequential_prior must be one of {', '.join(SEQUENTIAL_PRIORS)}, "
                             f"got {self.sequential_prior!r}")

    @property
    def heading_spacing_m(self) -> float:
        """The camera travel between the two frames of a heading, for the chosen POE frontend."""
        return self.paper_heading_every_m if self.frontends.poe == "paper" else self.heading_every_m

    @property
    def sequential_from_paper(self) -> bool:
        """Whether the sequential touch starts from the paper's own last edge pose."""
        if self.sequential_prior == "auto":
            return self.frontends.edges == "paper"
        return self.sequential_prior == "paper"
