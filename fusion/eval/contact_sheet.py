"""The demo's contact sheet: both cameras at a few heights along the approach, and the GelSight at the
press beside the true indentation.

``SheetCollector`` watches a session's records as they stream past and keeps only the few frames the
sheet shows (bounded memory); ``write_contact_sheet`` draws them.
"""

from __future__ import annotations

from pathlib import Path

from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, RobotState

FRACTIONS = (0.0, 0.4, 0.7, 0.9)   # of the approach's height, where the sheet shows the cameras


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
