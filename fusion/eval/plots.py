"""The PNG report of a fused run: error and covariance along the approach, final overlay.

Left: per mode, the world-frame translation error against truth (solid) and the estimate's 1σ position
uncertainty (dashed) against the hand's height. Right: the object outline seen from above at the true
pose and at each mode's final estimate, with the contact point, so a flipped or offset estimate shows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {"vision": "tab:blue", "sequential": "tab:orange", "fused": "tab:green"}


def _outline_xy(mesh, world_T_obj: np.ndarray) -> np.ndarray:
    """The convex hull of the mesh's footprint in world xy (closed polygon, mm)."""
    from scipy.spatial import ConvexHull

    pts = (world_T_obj[:3, :3] @ np.asarray(mesh.vertices).T).T[:, :2] + world_T_obj[:2, 3]
    hull = ConvexHull(pts)
    ring = pts[np.r_[hull.vertices, hull.vertices[0]]]
    return 1e3 * ring


def write_report_png(path: str | Path, track, final: dict, mesh, truth_world_T_obj: np.ndarray | None,
                     contact_obj, title: str, rows: list[list[str]] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_err, ax_top) = plt.subplots(1, 2, figsize=(12, 5))
    height_mm = 1e3 * np.asarray(track.height_m)
    for mode in final:
        err = np.asarray(track.err_mm.get(mode, []), dtype=float)
        sig = np.asarray(track.sigma_mm.get(mode, []), dtype=float)
        if err.size == 0:
            continue
        c = COLORS.get(mode, None)
        ax_err.plot(height_mm[: err.size], err, "-", color=c, label=f"{mode} error")
        ax_err.plot(height_mm[: sig.size], sig, "--", color=c, alpha=0.7, label=f"{mode} 1σ")
    ax_err.set_yscale("log")
    ax_err.invert_xaxis()
    ax_err.set_xlabel("hand height above the table (mm)")
    ax_err.set_ylabel("world-frame position error / 1σ (mm)")
    ax_err.grid(True, which="both", alpha=0.3)
    ax_err.legend(fontsize=7)
    ax_err.set_title("along the approach", fontsize=9)

    contact = np.r_[np.asarray(contact_obj, dtype=float), 1.0]
    if truth_world_T_obj is not None:
        ring = _outline_xy(mesh, truth_world_T_obj)
        ax_top.fill(ring[:, 0], ring[:, 1], color="0.85", label="truth")
        p = 1e3 * (truth_world_T_obj @ contact)[:2]
        ax_top.plot(*p, "k+", ms=12)
    for mode, est in final.items():
        if not est.constrained:
            continue
        ring = _outline_xy(mesh, est.world_T_obj)
        c = COLORS.get(mode, None)
        ax_top.plot(ring[:, 0], ring[:, 1], "-", color=c, lw=1.2, label=mode)
        p = 1e3 * (est.world_T_obj @ contact)[:2]
        ax_top.plot(*p, "x", color=c, ms=8)
    ax_top.set_aspect("equal")
    ax_top.set_xlabel("world x (mm)")
    ax_top.set_ylabel("world y (mm)")
    ax_top.legend(fontsize=7)
    ax_top.set_title("final estimates from above (+ / x: default contact point)", fontsize=9)
    if rows:
        ax_top.text(0.0, -0.2, "\n".join("  ".join(r) for r in rows), transform=ax_top.transAxes, fontsize=7,
                    family="monospace", va="top")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
