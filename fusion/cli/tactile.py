"""``vtloc tactile IMAGE [--background BG] --calib CALIB --out DIR``: reconstruct one GelSight image.

Writes ``depth_mm.npy`` (H×W, indentation toward the camera), ``normals.npy`` (H×W×3, gel frame, facing
the sensor), ``mask.npy`` (contact) and ``shaded.png`` (the height lit from the upper left, contact
outlined). IMAGE and BG are PNG/JPEG (read with OpenCV, BGR → RGB) or ``.npy`` RGB uint8 arrays. Without
``--background`` the real no-contact frame shipped with taxim is used, which suits only that sensor.
Exit code 0 even for no contact (the reason is printed and in the JSON); 1 for unreadable input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="tactile image: PNG/JPEG or .npy (RGB uint8)")
    parser.add_argument("--background", type=Path, default=None, help="no-contact frame, same formats")
    parser.add_argument("--calib", default="default", help="calibration npz, or 'default' (the shipped one)")
    parser.add_argument("--method", choices=("mlp", "lut"), default=None, help="model to use from the file")
    parser.add_argument("--pixmm", type=float, default=None,
                        help="mm per pixel (default: the calibration's, else the rig default 0.0295)")
    parser.add_argument("--markers", action="store_true", help="mask and fill gel markers")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--json", default=None, metavar="PATH", help="write a summary as JSON ('-' = stdout)")


def read_rgb(path: Path) -> np.ndarray:
    """An RGB uint8 image from PNG/JPEG (OpenCV reads BGR) or from a .npy array (taken as RGB)."""
    import cv2

    from vtloc.frontends.core.errors import InputError

    if not path.is_file():
        raise InputError(f"cannot read {path}: no such file")
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read {path}: {exc}") from exc
        if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
            raise InputError(f"{path}: expected an HxWx3 uint8 RGB array, got {arr.dtype} {arr.shape}")
        return arr
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"cannot read image {path}")
    return np.ascontiguousarray(img[..., ::-1])


def shaded(depth_mm: np.ndarray, mask: np.ndarray, pixmm: float) -> np.ndarray:
    """A grey Lambertian rendering of the height (light from the upper left), contact outlined in red (RGB)."""
    import cv2

    gy, gx = np.gradient(depth_mm.astype(np.float64), pixmm)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    light = np.array([-1.0, -1.0, 1.5]) / np.linalg.norm([-1.0, -1.0, 1.5])
    grey = np.clip(n @ light, 0.0, 1.0)
    rgb = np.repeat((grey * 255).astype(np.uint8)[..., None], 3, axis=-1)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(rgb, contours, -1, (255, 0, 0), 1)
    return rgb


def run(args: argparse.Namespace) -> int:
    import cv2

    from vtloc.frontends.gelsight.calibration import load_calibration
    from vtloc.frontends.gelsight.reconstruct import reconstruct
    from vtloc.fusion.eval.report import write_json

    image = read_rgb(args.image)
    calib = load_calibration(args.calib, method=args.method)
    if args.background is not None:
        background = read_rgb(args.background)
    else:
        from vtloc.sim.world.gelsight import load_optical_model

        background = load_optical_model().raw_background
    pixmm = args.pixmm or float(calib.meta.get("pixmm", 0.0295))
    rec = reconstruct(image, background, calib, pixmm, markers=args.markers)
    args.out.mkdir(parents=True, exist_ok=True)
    np.save(args.out / "depth_mm.npy", rec.depth_mm)
    np.save(args.out / "normals.npy", rec.normals)
    np.save(args.out / "mask.npy", rec.mask)
    cv2.imwrite(str(args.out / "shaded.png"), shaded(rec.depth_mm, rec.mask, pixmm)[..., ::-1])
    summary = {"valid": rec.valid, "reason": rec.reason, "in_contact": rec.in_contact,
               "contact_area_mm2": rec.contact_area_mm2, "max_depth_mm": float(rec.depth_mm.max()),
               "width": int(image.shape[1]), "height": int(image.shape[0]), "pixmm": pixmm, "out": str(args.out)}
    status = "contact" if rec.in_contact else f"no result ({rec.reason})"
    print(f"{args.image}: {status}; area {rec.contact_area_mm2:.2f} mm^2, deepest {summary['max_depth_mm']:.3f} mm "
          f"-> {args.out}")
    if args.json:
        write_json(args.json, summary)
    return 0
