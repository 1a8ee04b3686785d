"""The real-cell figures of ``vtloc bench accuracy``: how honest the covariance is, how often the touch is
taken, how well the estimator calibrated the rig against what the sim cell got wrong, and the ablation
of the cell's error sources one by one.

Per trial (``trial_cell_figures``): each mode's NEES; the fused touch's decision; and per source the
estimated calibration against the truth (each camera's latency in ms, its hand-eye in mm and degrees,
the gel mount). Over trials (``cell_summary``): ``nees_median`` per mode, ``touch_accept_rate`` (of the
trials whose touch the frontend measured), and the calibration errors' median and worst.
"""

from __future__ import annotations

import numpy as np

from vtloc.fusion.eval.metrics import pose_error_mm_deg


def calibration_errors(calibration: dict | None) -> dict:
    """The self-calibration against the sim cell's truth, by camera and for the gel mount."""
    if not calibration or not calibration.get("estimate") or not calibration.get("truth"):
        return {}
    est, truth = calibration["estimate"], calibration["truth"]
    out: dict = {"cameras": {}}
    for name, e in est.get("cameras", {}).items():
        t = truth["cameras"].get(name)
        if t is None:
            continue
        he = pose_error_mm_deg(np.asarray(e["matrix"]), np.asarray(t["hand_T_cam_true"]))
        nominal = pose_error_mm_deg(np.asarray(t["hand_T_cam_nominal"]), np.asarray(t["hand_T_cam_true"]))
        out["cameras"][name] = {
            "latency_error_ms": abs(e["latency_ms"] - t["latency_ms"]), "latency_ms": e["latency_ms"],
            "latency_true_ms": t["latency_ms"], "latency_sigma_ms": e["latency_sigma_ms"],
            "hand_eye_error_mm": he.trans_mm, "hand_eye_error_deg": he.rot_deg,
            "hand_eye_nominal_error_mm": nominal.trans_mm, "hand_eye_nominal_error_deg": nominal.rot_deg}
    gel = est.get("gelsight")
    if gel is not None:
        g = pose_error_mm_deg(np.asarray(gel["matrix"]), np.asarray(truth["gelsight"]["hand_T_gel_true"]))
        out["gelsight"] = {"mount_error_mm": g.trans_mm, "mount_error_deg": g.rot_deg}
    return out


def trial_cell_figures(scores: dict, diagnostics: dict, calibration: dict | None) -> dict:
    touches = [t for t in diagnostics.get("touches", []) if t.get("valid")]
    fused = [t["decisions"].get("fused", {}) for t in touches]
    probes = touches[-1].get("probes", {}) if touches else {}
    return {"nees": {m: s.get("nees") for m, s in scores.get("modes", {}).items()},
            "touch_measured": bool(fused), "touch_accepted": bool(fused) and bool(fused[-1].get("accepted")),
            "wrong_rejected": {name: not p.get("accepted") for name, p in probes.items()},
            "calibration_errors": calibration_errors(calibration)}


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"median": None, "worst": None}
    return {"median": float(np.median(v)), "worst": float(v.max())}


def cell_summary(trials: list[dict], modes) -> dict:
    cells = [t["cell"] for t in trials if t.get("cell")]
    out: dict = {"nees_median": {m: _stats(c["nees"].get(m) for c in cells)["median"] for m in modes},
                 "nees_worst": {m: _stats(c["nees"].get(m) for c in cells)["worst"] for m in modes}}
    measured = [c for c in cells if c["touch_measured"]]
    out["touch_accept_rate"] = (sum(c["touch_accepted"] for c in measured) / len(measured)) if measured else None
    out["touches_measured"] = len(measured)
    names = sorted({n for c in measured for n in c.get("wrong_rejected", {})})
    out["wrong_touch_reject_rate"] = {n: float(np.mean([c["wrong_rejected"][n] for c in measured
                                                         if n in c.get("wrong_rejected", {})])) for n in names}
    cams: dict = {}
    for c in cells:
        for name, e in c["calibration_errors"].get("cameras", {}).items():
            for key in ("latency_error_ms", "hand_eye_error_mm", "hand_eye_error_deg", "hand_eye_nominal_error_mm",
                        "hand_eye_nominal_error_deg"):
                cams.setdefault(name, {}).setdefault(key, []).append(e[key])
    out["calibration"] = {name: {k: _stats(v) for k, v in d.items()} for name, d in cams.items()}
    gel = [c["calibration_errors"]["gelsight"] for c in cells if "gelsight" in c["calibration_errors"]]
    if gel:
        out["calibration"]["gelsight"] = {k: _stats(g[k] for g in gel) for k in ("mount_error_mm", "mount_error_deg")}
    return out


def write_ablation_png(path, rows: list[tuple[str, float | None, float | None]], title: str) -> None:
    """Median world error of vision and fused against the cell's error sources, one by one and all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [r[0] for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(rows), 3.6))
    for k, (name, offset) in enumerate((("vision", -0.2), ("fused", 0.2))):
        vals = [np.nan if r[1 + k] is None else r[1 + k] for r in rows]
        ax.bar(x + offset, vals, width=0.4, label=name)
    ax.set_xticks(x, labels, rotation=30, ha="right")
    ax.set_ylabel("median world error (mm)")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
