"""``vtloc bench tactile-real``: GelSight reconstruction on the 48 real ball presses, cross-validated by image.

Each fold fits a calibration on the other presses' images only and reconstructs its own, so no pixel of
a test image reaches its calibration. Per press, inside the contact circle shrunk by 4 px (the
annotations are good to about ±2–4 px):
- the angle between reconstructed and true sphere normals (the pooled median over all test pixels);
- the depth-shape error: mean |depth − truth| after removing the mean offset (the gel bulges outside
  the contact, so absolute depth is meaningless);
- centre minus rim: the reconstructed depth at the centre minus its mean on the contact circle, beside
  the truth R − √(R² − r²) for that press (1.196 mm at the mean contact radius).
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

log = logging.getLogger(__name__)

SHRINK_PX = 4.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--presses", default=None,
                        help="dataPack-style npz (default: the real presses shipped in taxim)")
    parser.add_argument("--ball-radius-mm", type=float, default=2.0)
    parser.add_argument("--pixmm", type=float, default=0.0295)
    parser.add_argument("--folds", type=int, default=4)
    parser.add_argument("--method", choices=("both", "mlp", "lut"), default="both")
    parser.add_argument("--max-iter", type=int, default=300, help="L-BFGS iterations of each MLP fit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=None, help="use only the first N presses (quick runs)")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON ('-' = stdout)")


def press_errors(rec, presses, i: int, shrink_px: float = SHRINK_PX) -> dict:
    """Normal angles (deg, all pixels), depth-shape MAE and centre-minus-rim of one reconstruction."""
    from vtloc.frontends.gelsight.presses import sphere_cap
    from vtloc.frontends.gelsight.reconstruct import normals_from_slopes

    c, r = presses.centers_px[i], presses.radii_px[i]
    gx, gy, inside, height = sphere_cap(presses.shape, c, r - shrink_px, presses.ball_radius_mm, presses.pixmm)
    n_true = normals_from_slopes(gx, gy)
    cos = np.clip(np.sum(rec.normals * n_true, axis=-1), -1.0, 1.0)
    angles = np.degrees(np.arccos(cos[inside]))
    err = (rec.depth_mm - height)[inside]
    err = err - err.mean()
    v, u = np.mgrid[0:presses.shape[0], 0:presses.shape[1]]
    rho = np.hypot(u - c[0], v - c[1])
    cmr = float(rec.depth_mm[rho < 2.0].mean() - rec.depth_mm[np.abs(rho - r) < 1.0].mean())
    rc_mm = r * presses.pixmm
    truth = presses.ball_radius_mm - float(np.sqrt(presses.ball_radius_mm**2 - rc_mm**2))
    return {"angles_deg": angles, "median_normal_deg": float(np.median(angles)),
            "depth_shape_mae_mm": float(np.abs(err).mean()), "center_minus_rim_mm": cmr,
            "center_minus_rim_truth_mm": truth, "valid": bool(rec.valid)}


def cross_validate(presses, method: str = "mlp", folds: int = 4, seed: int = 0, max_iter: int = 300,
                   progress=None) -> dict:
    """k-fold cross-validation by image: fold k tests presses k, k+folds, k+2·folds, ..."""
    from vtloc.frontends.gelsight.calibration import fit_calibration
    from vtloc.frontends.gelsight.reconstruct import reconstruct

    n = len(presses)
    per_press: list[dict] = [{} for _ in range(n)]
    fit_s = []
    for k in range(folds):
        test = np.arange(k, n, folds)
        train = np.setdiff1d(np.arange(n), test)
        t0 = time.perf_counter()
        calib = fit_calibration(presses.subset(train), method=method, seed=seed + k, max_iter=max_iter)
        fit_s.append(time.perf_counter() - t0)
        for i in test:
            rec = reconstruct(presses.images[i], presses.background, calib, presses.pixmm)
            per_press[i] = press_errors(rec, presses, int(i))
        if progress is not None:
            progress.update(1)
    return summarize(per_press, presses, method, folds, fit_s)


def summarize(per_press: list[dict], presses, method: str, folds: int, fit_s: list[float]) -> dict:
    angles = np.concatenate([p["angles_deg"] for p in per_press])
    cmr = np.array([p["center_minus_rim_mm"] for p in per_press])
    cmr_truth = np.array([p["center_minus_rim_truth_mm"] for p in per_press])
    mean_r_mm = float(np.mean(presses.radii_px)) * presses.pixmm
    R = presses.ball_radius_mm
    return {
        "method": method,
        "folds": folds,
        "n_presses": len(per_press),
        "median_normal_deg": float(np.median(angles)),
        "p90_normal_deg": float(np.percentile(angles, 90)),
        "depth_shape_mae_mm": float(np.mean([p["depth_shape_mae_mm"] for p in per_press])),
        "center_minus_rim_mm": float(cmr.mean()),
        "center_minus_rim_truth_mm": float(cmr_truth.mean()),
        "center_minus_rim_truth_at_mean_radius_mm": R - float(np.sqrt(R * R - mean_r_mm**2)),
        "center_minus_rim_ratio": float(cmr.mean() / cmr_truth.mean()),
        "center_minus_rim_worst_rel_error": float(np.max(np.abs(cmr / cmr_truth - 1.0))),
        "valid_share": float(np.mean([p["valid"] for p in per_press])),
        "mean_fit_s": float(np.mean(fit_s)) if fit_s else None,
        "per_press": [{k: v for k, v in p.items() if k != "angles_deg"} for p in per_press],
    }


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vtloc.frontends.gelsight.presses import load_presses
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.sim.world.gelsight import taxim_calib_dir

    path = args.presses or taxim_calib_dir() / "dataPack.npz"
    presses = load_presses(path, args.ball_radius_mm, args.pixmm)
    if args.limit:
        presses = presses.subset(np.arange(min(args.limit, len(presses))))
    methods = ("mlp", "lut") if args.method == "both" else (args.method,)
    results = {}
    with tqdm(total=args.folds * len(methods), desc="tactile-real folds", disable=None) as bar:
        for m in methods:
            results[m] = cross_validate(presses, m, args.folds, args.seed, args.max_iter, progress=bar)
    rows = [[m, r["median_normal_deg"], r["depth_shape_mae_mm"], r["center_minus_rim_mm"],
             r["center_minus_rim_truth_mm"], r["center_minus_rim_ratio"], r["mean_fit_s"]]
            for m, r in results.items()]
    print(f"GelSight reconstruction, {args.folds}-fold CV by image on {len(presses)} presses ({path})")
    print(markdown_table(["method", "median normal (deg)", "depth-shape MAE (mm)", "centre-rim (mm)",
                          "centre-rim truth (mm)", "ratio", "fit (s)"], rows))
    print("acceptance: median normal <= 5 deg, depth-shape MAE <= 0.08 mm, centre-rim within 10 % "
          "(a study reached 4.0 deg and 0.049 mm with the MLP)")
    if args.json:
        main = results.get("mlp", next(iter(results.values())))
        out = {k: main[k] for k in ("median_normal_deg", "depth_shape_mae_mm", "center_minus_rim_mm",
                                    "center_minus_rim_truth_mm", "center_minus_rim_truth_at_mean_radius_mm",
                                    "center_minus_rim_ratio")}
        out.update({"primary_method": main["method"], "methods": results, "presses": str(path)})
        write_json(args.json, out)
    return 0
