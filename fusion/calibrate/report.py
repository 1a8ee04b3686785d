"""What a calibration reports: the per-view residuals as a JSON-able summary and a PNG, and the
comparison of the closed-form methods.

``hand_eye_summary`` is the ``--json`` content of ``vtloc calibrate-hand-eye``; ``write_hand_eye_png`` draws,
per camera, each view's RMS reprojection error by PnP alone and after the joint refinement, with the
dropped views marked and the reason listed below.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vtloc.frontends.core.poses import inverse, matrix_to_rotvec


def _pose_delta(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(mm, deg) between two poses of the same frame."""
    E = inverse(a) @ b
    angle = float(np.degrees(np.linalg.norm(matrix_to_rotvec(E[:3, :3]))))
    return 1e3 * float(np.linalg.norm(a[:3, 3] - b[:3, 3])), angle


def hand_eye_summary(result, rig_before) -> dict:
    """Per camera: the mount and its σ, the change from the input rig, the intrinsics, the closed forms
    against the refined answer, and every view."""
    out = {"board": result.board, "holds_used": result.holds, "world_T_board": result.world_T_board,
           "frame_sigma": np.sqrt(np.diag(result.sigma_frame)), "hold_sigma": result.sigma_hold, "cameras": {}}
    for name, c in result.cameras.items():
        before = rig_before.hand_T_cam_matrix(name)
        moved_mm, moved_deg = _pose_delta(before, c.hand_T_cam)
        forms = []
        for f in c.closed_forms:
            entry = {"method": f.method, "board_scatter_mm": f.board_scatter_mm, "error": f.error}
            if f.hand_T_cam is not None:
                entry["from_refined_mm"], entry["from_refined_deg"] = _pose_delta(c.hand_T_cam, f.hand_T_cam)
            forms.append(entry)
        out["cameras"][name] = {
            "hand_T_cam": c.hand_T_cam, "cov": c.cov, "sigma_mm": c.sigma_mm, "sigma_deg": c.sigma_deg,
            "moved_from_rig_mm": moved_mm, "moved_from_rig_deg": moved_deg,
            "intrinsics": {"fx": c.K[0], "fy": c.K[1], "cx": c.K[2], "cy": c.K[3], "sigma": c.K_sigma,
                           "refined": c.intrinsics_refined},
            "pixel_sigma": c.sigma_px, "views_used": c.used_views, "views": c.views, "closed_forms": forms}
    return out


def write_hand_eye_png(path: str | Path, result) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result.cameras)
    fig, axes = plt.subplots(len(names), 1, figsize=(10, 3.2 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        c = result.cameras[name]
        views = sorted(c.views, key=lambda v: v.hold)
        x = np.arange(len(views))
        pnp = [v.rms_px if v.rms_px is not None else np.nan for v in views]
        ref = [v.refined_rms_px if v.refined_rms_px is not None else np.nan for v in views]
        ax.bar(x - 0.2, pnp, 0.4, color="0.7", label="PnP (per view)")
        ax.bar(x + 0.2, ref, 0.4, color="tab:blue", label="joint refinement")
        top = np.nanmax([*pnp, *ref, 0.1])
        for i, v in enumerate(views):
            if v.dropped:
                ax.text(i, 0.05 * top, "×", ha="center", color="tab:red", fontsize=12)
        ax.set_xticks(x, [str(v.hold) for v in views], fontsize=7)
        ax.set_xlabel("view (hold)")
        ax.set_ylabel("RMS reprojection (px)")
        mm, deg = c.sigma_mm, c.sigma_deg
        ax.set_title(f"{name}: {c.used_views} views, σ {np.max(mm):.3f} mm / {np.max(deg):.3f}° per axis, "
                     f"pixel σ {c.sigma_px:.3f} px  (× dropped)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
        dropped = [f"view {v.hold}: {v.dropped}" for v in views if v.dropped]
        if dropped:
            ax.text(0.0, -0.45, "\n".join(dropped[:6]), transform=ax.transAxes, fontsize=6, va="top")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
