"""``vtloc demo`` (first version): simulate the default approach and show it (DESIGN §8.4).

Writes, into ``--out-dir`` (default ``./vtloc_demo``):
- ``approach.mcap``: the whole log, as ``vtloc sim`` writes it;
- ``contact_sheet.png``: both cameras at a few heights along the path, the RGB-D depth, and the GelSight
  before and at full press with its true indentation.

It needs no downloads: the object is procedural and the GelSight calibration ships with ``taxim``. A later
issue extends the demo to estimation against the ground truth.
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
                        help="keep the erroneous goal to the end (by default the goal is corrected from ground "
                             "truth at waypoint 80, standing in for the servo, so the touch lands on the object)")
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
        from vtloc.frontends.records import CameraFrame, GelSightFrame, GelSightTruth, RobotState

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
    from dataclasses import asdict

    from vtloc.frontends.rig import load_rig
    from vtloc.sim.scenario import load_scenario

    from .report_io import write_json
    from .session_sim import record_sim_run

    scenario = load_scenario(args.scenario)
    rig = load_rig()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    log_path = args.out_dir / "approach.mcap"
    sheet_path = args.out_dir / "contact_sheet.png"
    sheet = SheetCollector(scenario.start_height_m)
    replan_at = None if args.open_loop else round(0.8 * scenario.waypoints)
    summary = record_sim_run(log_path, object_name=args.object, scenario=args.scenario, seed=args.seed,
                             progress=True, on_record=sheet, oracle_replan_at=replan_at)
    ex, ey = summary.goal_error_xy_m
    how = "open loop" if replan_at is None else f"goal corrected from ground truth at waypoint {replan_at}"
    write_contact_sheet(sheet_path, sheet, [c.name for c in rig.cameras],
                        f"vtloc demo: {summary.object}, scenario {summary.scenario}, seed {summary.seed}; "
                        f"goal off by ({ex * 1000:+.0f}, {ey * 1000:+.0f}) mm; {how}")
    if args.json != "-":
        print(f"wrote the log to {log_path} ({summary.duration_s:.1f} s of sim time, {summary.wall_s:.1f} s wall)")
        print(f"wrote the contact sheet to {sheet_path}")
    if args.json:
        write_json(args.json, {**asdict(summary), "contact_sheet": str(sheet_path)})
    return 0
