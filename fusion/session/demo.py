"""The demo: the main job on the embedded default, scored against the truth, with its report.

``run_demo(out_dir)`` runs one fused sim session (``session.fused``) with the ``demo`` session profile
(``configs/session/demo.yaml``: the hand at 0.25 m/s, keyframes every 1 cm, the paper's tactile aligner on
its two coarsest levels, to fit in about a minute on a small machine), and writes into ``out_dir``:
``fused.mcap`` (inputs and estimates, for Foxglove), ``report.png`` (error and 1σ along the approach, the
final estimates seen from above) and ``contact_sheet.png`` (the cameras along the path, the GelSight at the
press). ``error_rows`` is its table: per frontend choice and mode, world and contact-frame errors. The first
frontend choice drives the servo and is the one logged and plotted; the others watch the same records
(``session.fused``), so the table compares the frontends and the modes on one approach and one touch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.objects.library import contact_point
from vtloc.fusion.eval.contact_sheet import SheetCollector, write_contact_sheet
from vtloc.fusion.eval.plots import write_report_png
from vtloc.fusion.pipeline.frontend_choice import FrontendChoice, parse_frontend_sets
from vtloc.fusion.session.fused import FusedOptions, FusedSessionResult, SimTrial, run_fused_session
from vtloc.fusion.session.profile import load_session_profile
from vtloc.fusion.session.recording import estimate_json
from vtloc.sim.world.scenario import load_scenario


@dataclass
class DemoResult:
    """The demo's session result and the files it wrote."""

    session: FusedSessionResult
    log_path: Path
    report_png: Path
    contact_sheet: Path
    servo: bool
    hand_speed_mps: float

    def summary(self) -> dict:
        """The ``--json`` content."""
        r = self.session
        return {"object": r.object, "scenario": r.scenario, "seed": r.seed, "log": str(self.log_path),
                "report_png": str(self.report_png), "wall_s": r.wall_s, "scores": r.scores,
                "servo": r.servo, "diagnostics": r.diagnostics,
                "final": {m: estimate_json(e) for m, e in r.final.items()},
                "frontends": {name: {"scores": f["scores"],
                                     "final": {m: estimate_json(e) for m, e in f["final"].items()}}
                              for name, f in r.by_frontends.items()},
                "contact_sheet": str(self.contact_sheet)}


def error_rows(result: FusedSessionResult) -> tuple[list[str], list[list[str]]]:
    """The demo's table: per frontend choice and mode, world and contact-frame errors (or why there is none);
    rotations modulo the object's symmetry, the raw one beside."""
    headers = ["frontends", "mode", "constrained", "world trans mm", "world rot deg", "world rot deg raw",
               "contact trans mm", "contact rot deg", "touch point mm"]
    rows = []
    by_frontends = result.by_frontends or {"improved": {"scores": result.scores, "final": result.final}}
    for name, entry in by_frontends.items():
        scores = entry["scores"]
        modes = scores.get("modes", {})
        for mode, est in entry["final"].items():
            s = modes.get(mode)
            if s is None:
                rows.append([name, mode, str(est.constrained), "n/a", "n/a", "n/a", "n/a", "n/a", "n/a"])
                continue
            c = s.get("contact") or {}
            rows.append([name, mode, str(est.constrained), f"{s['world']['trans_mm']:.2f}",
                         f"{s['world']['rot_deg']:.2f}", f"{s['world'].get('rot_deg_raw', float('nan')):.2f}",
                         f"{c.get('trans_mm', float('nan')):.2f}", f"{c.get('rot_deg', float('nan')):.2f}",
                         f"{s.get('touch_point_mm', float('nan')):.2f}"])
        paper = scores.get("paper_vision")
        if paper:   # not a mode: the paper's edge pose alone, where the sequential touch starts from
            rows.append([name, "paper vision (sequential's prior)", "-", f"{paper['trans_mm']:.2f}",
                         f"{paper['rot_deg']:.2f}", f"{paper.get('rot_deg_raw', float('nan')):.2f}", "-", "-", "-"])
    floor = result.scores.get("play_floor")
    if floor:
        rows.append(["-", "play floor", "-", f"{floor['trans_mm']:.2f}", f"{floor['rot_deg']:.2f}", "-", "-", "-",
                     "-"])
    return headers, rows


def run_demo(out_dir: str | Path, object_name: str = "box_cutter", scenario: str = "paper", seed: int = 0,
             progress: bool = True, servo: bool = True,
             frontends: tuple[FrontendChoice, ...] = parse_frontend_sets("both"),
             contact: str | None = None) -> DemoResult:
    """The main job on the embedded default: fused servo, touch, scores; writes an MCAP and two PNGs.
    ``frontends``: the frontend choices compared, the first driving the servo (default: improved, paper);
    ``contact``: a named contact or x,y mm (default: the object's own)."""
    if not frontends:
        raise ValueError("frontends: at least one frontend choice is needed")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path, png_path, sheet_path = out_dir / "fused.mcap", out_dir / "report.png", out_dir / "contact_sheet.png"
    profile = load_session_profile("demo")
    scen = load_scenario(scenario).with_overrides(**profile.scenario_overrides)
    speed = scen.hand_speed_mps
    sheet = SheetCollector(scen.start_height_m)
    trial = SimTrial(object_name, scenario, seed, scenario_overrides=dict(profile.scenario_overrides),
                     contact_name=contact)
    settings = dataclasses.replace(profile.pipeline, frontends=frontends[0])
    result = run_fused_session(trial, FusedOptions.from_profile(profile, servo=servo, settings=settings,
                                                                compare=tuple(frontends[1:])),
                               out=log_path, progress=progress, on_record=sheet)
    headers, rows = error_rows(result)
    model = result.pipeline.obj
    write_report_png(png_path, result.track, result.final, model.visual_mesh, result.truth_world_T_obj,
                     contact_point(model, contact)[0],
                     f"vtloc demo: {result.object}, scenario {result.scenario} (hand {speed:g} m/s), seed {seed}",
                     [headers, *rows])
    write_contact_sheet(sheet_path, sheet, [c.name for c in load_rig().cameras],
                        f"vtloc demo: {result.object}, scenario {result.scenario}, seed {result.seed}")
    return DemoResult(result, log_path, png_path, sheet_path, servo, speed)
