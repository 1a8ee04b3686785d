"""``vtloc demo``: the main job on the embedded default (DESIGN §8.4, issue 6).

A simulated approach to the procedural box cutter (the ``paper`` scenario: goal off by up to 10 cm, wrist
play, sensor noise), with the fused servo (the goal from the fused object pose and the default contact
point, replanned at waypoints 40 and 80; the POE correction while vision is not yet trusted), the touch,
and the final estimates of ``vision``, ``sequential`` and ``fused`` scored against the truth in the
world and the contact frame. To fit in a few minutes on a small machine the hand moves at 0.25 m/s
(fewer frames to render) and the paper's tactile aligner runs on its two coarsest levels.

Writes, into ``--out-dir`` (default ``./vtloc_demo``):
- ``fused.mcap``: the inputs, the estimates after every update, the POE overlays and the mesh at the
  final estimate (open it in Foxglove);
- ``report.png``: error and 1σ along the approach per mode, and the final estimates seen from above;
- ``contact_sheet.png``: both cameras at a few heights along the path and the GelSight at the press.

It needs no downloads: the object is procedural and the GelSight calibration ships with ``taxim``. A bad
estimate is reported in the table (and an unconstrained one said to be so), never a crash.
"""

from __future__ import annotations

import argparse
from pathlib import Path

FRACTIONS = (0.0, 0.4, 0.7, 0.9)   # of the approach's height, where the sheet shows the cameras


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out-dir", type=Path, default=Path("vtloc_demo"), help="where to write (default: ./vtloc_demo)")
    parser.add_argument("--object", default="box_cutter", help="object name, ycb:<id>, object YAML or mesh file")
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML path (default: paper)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default: 0)")
    parser.add_argument("--open-loop", action="store_true",
                        help="keep the erroneous goal to the end (by default the fused servo corrects it)")
    parser.add_argument("--json", metavar="PATH", help="also write the run summary as JSON (- = stdout)")


class SheetCollector:
    """Keeps the few records the contact sheet shows, as they stream past (bounded memory)."""

    def __init__(self, start_height_m: float):
        self.start_height_m = start_height_m
        self.z0: float | None = None
        self.next_index = 0
        self.pending: set[str] = set()
        self.frames: dict[tuple[int, str], object] = {}   # (fraction index, camera) -> CameraFrame
        self.gel_background = None
        self.gel_pressed = None
        self.gel_truth = None

    def __call__(self, record) -> None:
        from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, RobotState

        if isinstance(record, RobotState):
            z = float(record.world_T_hand[2, 3])
            if self.z0 is None:
                self.z0 = z
            if self.next_index < len(FRACTIONS) and z <= self.z0 - FRACTIONS[self.next_index] * self.start_height_m:
                self.pending = {"*"}
                self.next_index += 1
        elif isinstance(record, CameraFrame) and self.pending:
            key = (self.next_index - 1, record.camera_id)
            if key not in self.frames:
                self.frames[key] = record
            else:
                self.pending = set()
        elif isinstance(record, GelSightFrame):
            if self.gel_background is None:
                self.gel_background = record
            self.gel_pressed = record
        elif isinstance(record, GelSightTruth):
            self.gel_truth = record


def write_contact_sheet(path: Path, sheet: SheetCollector, camera_names: list[str], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = len(camera_names) + 1
    cols = len(FRACTIONS)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
    for r, cam in enumerate(camera_names):
        for c, frac in enumerate(FRACTIONS):
            ax = axes[r][c]
            frame = sheet.frames.get((c, cam))
            if frame is not None:
                ax.imshow(frame.rgb)
            ax.set_title(f"{cam}, hand {(1 - frac) * sheet.start_height_m:.2f} m above the goal", fontsize=8)
    bottom = axes[rows - 1]
    depth_frame = next((f for (c, cam), f in sorted(sheet.frames.items(), key=lambda kv: kv[0])
                        if f.depth_mm is not None and c == 2), None)
    if depth_frame is not None:
        im = bottom[0].imshow(depth_frame.depth_m, cmap="viridis")
        fig.colorbar(im, ax=bottom[0], fraction=0.04, label="m")
        bottom[0].set_title(f"{depth_frame.camera_id} depth (invalid pixels blank)", fontsize=8)
    if sheet.gel_background is not None:
        bottom[1].imshow(sheet.gel_background.image)
        bottom[1].set_title("GelSight, before contact", fontsize=8)
    if sheet.gel_pressed is not None:
        bottom[2].imshow(sheet.gel_pressed.image)
        bottom[2].set_title("GelSight, full press", fontsize=8)
    if sheet.gel_truth is not None:
        im = bottom[3].imshow(sheet.gel_truth.depth_mm, cmap="magma")
        fig.colorbar(im, ax=bottom[3], fraction=0.04, label="mm")
        bottom[3].set_title("true gel indentation", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.fusion.session.fused import error_rows, run_demo
    from vtloc.sim.world.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    rig = load_rig()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    sheet_path = args.out_dir / "contact_sheet.png"
    sheet = SheetCollector(scenario.start_height_m)
    result, summary = run_demo(args.out_dir, args.object, args.scenario, args.seed, progress=args.json != "-",
                               servo=not args.open_loop, on_record=sheet)
    write_contact_sheet(sheet_path, sheet, [c.name for c in rig.cameras],
                        f"vtloc demo: {result.object}, scenario {result.scenario}, seed {result.seed}")
    summary["contact_sheet"] = str(sheet_path)
    if args.json != "-":
        headers, rows = error_rows(result)
        print(f"vtloc demo: {result.object}, scenario {result.scenario} (hand at 0.25 m/s), seed {result.seed}, "
              f"{'fused servo' if not args.open_loop else 'open loop'}; {result.wall_s:.0f} s")
        print(markdown_table(headers, rows))
        if "final_xy_error_mm" in result.servo:
            print(f"servo: final lateral contact error {result.servo['final_xy_error_mm']:.2f} mm")
        for t in result.diagnostics["touches"]:
            for mode, d in t["decisions"].items():
                print(f"touch, {mode}: {d.get('reason', '')}")
        if not result.final["fused"].constrained:
            print("the fused estimate is NOT constrained: nothing localized the object")
        print(f"wrote {summary['log']}, {summary['report_png']} and {sheet_path}")
    if args.json:
        write_json(args.json, summary)
    return 0
