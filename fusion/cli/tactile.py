"""``vtloc tactile IMAGE [--background BG] --calib CALIB --out DIR``: reconstruct one GelSight image.

Writes ``depth_mm.npy`` (H×W, indentation toward the camera), ``normals.npy`` (H×W×3, gel frame, facing
the sensor), ``mask.npy`` (contact) and ``shaded.png`` (the height lit from the upper left, contact
outlined). IMAGE and BG are PNG/JPEG (read with OpenCV, BGR → RGB) or ``.npy`` RGB uint8 arrays. Without
``--background`` the real no-contact frame shipped with taxim is used, which suits only that sensor.
Exit code 0 even for no contact (the reason is printed and in the JSON); 1 for unreadable input, an image
that is not 3-channel colour, over the pixel cap, or of another size than the calibration (the
background too). The outputs never replace an input, appear only complete, and replace existing files only
with ``--force``.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from vtloc.fusion.cli.options import add_force, positive_float

OUTPUT_FILES = ("depth_mm.npy", "normals.npy", "mask.npy", "shaded.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="tactile image: PNG/JPEG or .npy (RGB uint8)")
    parser.add_argument("--background", type=Path, default=None, help="no-contact frame, same formats")
    parser.add_argument("--calib", default="default", help="calibration npz, or 'default' (the shipped one)")
    parser.add_argument("--method", choices=("mlp", "lut"), default=None, help="model to use from the file")
    parser.add_argument("--pixmm", type=positive_float, default=None,
                        help="mm per pixel (default: the calibration's, else the rig default 0.0295)")
    parser.add_argument("--markers", action="store_true", help="mask and fill gel markers")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--json", default=None, metavar="PATH", help="write a summary as JSON ('-' = stdout)")
    add_force(parser)


def read_rgb(path: Path, what: str = "GelSight image", expect_hw: tuple[int, int] | None = None) -> np.ndarray:
    """An RGB uint8 image from PNG/JPEG (OpenCV reads BGR) or from a .npy array (taken as RGB), checked:
    3 channels of 8 bits, under the pixel cap, and ``expect_hw`` (height, width) when given."""
    from vtloc.frontends.gelsight.image_io import read_tactile_image

    return read_tactile_image(path, what, expect_hw=expect_hw)


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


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

    from vtloc.frontends.core.errors import InputError, OutputError
    from vtloc.frontends.core.outputs import check_outputs, write_bytes
    from vtloc.frontends.gelsight.calibration import load_calibration
    from vtloc.frontends.gelsight.reconstruct import reconstruct
    from vtloc.fusion.eval.report import write_json

    inputs = (args.image, args.background, None if args.calib == "default" else args.calib)
    if args.out.exists() and not args.out.is_dir():
        raise OutputError(f"{args.out}: exists and is not a folder")
    outputs = [args.out / name for name in OUTPUT_FILES]
    check_outputs([*outputs, args.json], inputs, force=args.force)
    calib = load_calibration(args.calib, method=args.method)
    image = read_rgb(args.image, expect_hw=calib.shape)
    if args.background is not None:
        background = read_rgb(args.background, "GelSight background", expect_hw=calib.shape)
    else:
        from vtloc.sim.world.gelsight import load_optical_model

        background = load_optical_model().raw_background
        if background.shape[:2] != calib.shape:
            raise InputError(f"the shipped background is {background.shape[1]}x{background.shape[0]}, but the "
                             f"calibration is for {calib.width}x{calib.height}: give --background")
    pixmm = args.pixmm or float(calib.meta.get("pixmm", 0.0295))
    rec = reconstruct(image, background, calib, pixmm, markers=args.markers)
    ok, png = cv2.imencode(".png", shaded(rec.depth_mm, rec.mask, pixmm)[..., ::-1])
    if not ok:
        raise OutputError(f"{args.out / 'shaded.png'}: could not encode the image")
    for name, data in zip(OUTPUT_FILES, (_npy(rec.depth_mm), _npy(rec.normals), _npy(rec.mask), png.tobytes())):
        write_bytes(args.out / name, data, inputs=inputs, overwrite=args.force)
    summary = {"valid": rec.valid, "reason": rec.reason, "in_contact": rec.in_contact,
               "contact_area_mm2": rec.contact_area_mm2, "max_depth_mm": float(rec.depth_mm.max()),
               "width": int(image.shape[1]), "height": int(image.shape[0]), "pixmm": pixmm, "out": str(args.out)}
    status = "contact" if rec.in_contact else f"no result ({rec.reason})"
    print(f"{args.image}: {status}; area {rec.contact_area_mm2:.2f} mm^2, deepest {summary['max_depth_mm']:.3f} mm "
          f"-> {args.out}")
    if args.json:
        write_json(args.json, summary, inputs=inputs, overwrite=args.force)
    return 0
