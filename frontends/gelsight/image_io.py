"""Reading a GelSight image from a file, checked before it is decoded.

A GelSight frame is a 3-channel 8-bit colour image: the reconstruction reads the gel's shading from the
three colour channels, so a grayscale (or 16-bit) file would give a plausible-looking but bogus contact,
and is refused. The size is read from the file's header (PNG, JPEG) or the ``.npy`` header first, so an
image over the pixel cap, or of another size than the caller expects, is refused before any pixel is
decoded: a 441 KB PNG can claim 12,000² pixels.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.rig import MAX_IMAGE_PIXELS

_PNG = b"\x89PNG\r\n\x1a\n"
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def header_size(path: str | Path) -> tuple[int, int] | None:
    """(height, width) from a PNG's IHDR, a JPEG's SOF or an ``.npy`` header, or None when it cannot tell."""
    p = Path(path)
    if p.suffix.lower() == ".npy":
        try:
            arr = np.load(p, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError):
            return None
        return (int(arr.shape[0]), int(arr.shape[1])) if arr.ndim >= 2 else None
    with open(p, "rb") as f:
        head = f.read(1 << 16)
    if head[:8] == _PNG and len(head) >= 24:
        w, h = struct.unpack(">II", head[16:24])
        return h, w
    if head[:2] != b"\xff\xd8":
        return None
    pos = 2
    while pos + 4 <= len(head):
        if head[pos] != 0xFF:
            return None
        marker = head[pos + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack(">H", head[pos + 2:pos + 4])
        if marker in _SOF:
            if pos + 9 > len(head):
                return None
            h, w = struct.unpack(">HH", head[pos + 5:pos + 9])
            return h, w
        pos += 2 + length
    return None


def read_tactile_image(path: str | Path, what: str = "GelSight image", *,
                       expect_hw: tuple[int, int] | None = None, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """An HxWx3 uint8 RGB image from PNG/JPEG (OpenCV reads BGR) or ``.npy`` (taken as RGB).

    ``InputError`` naming the file for a missing or undecodable file, more than ``max_pixels`` pixels, a
    size other than ``expect_hw`` (height, width), or anything but 3 channels of 8 bits.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise InputError(f"cannot read {what} {p}: no such file")
    size = header_size(p)
    if size is not None:
        _check_size(p, what, size, expect_hw, max_pixels)
    if p.suffix.lower() == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read {what} {p}: {exc}") from exc
    else:
        if size is None and p.stat().st_size > 4 * max_pixels:
            raise InputError(f"{what} {p}: {p.stat().st_size:,} bytes in a format whose size cannot be read first")
        arr = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if arr is None:
            raise InputError(f"cannot read {what} {p}: not a PNG or JPEG that OpenCV decodes")
        if arr.ndim == 3 and arr.shape[2] == 3:
            arr = np.ascontiguousarray(arr[..., ::-1])
    if arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 1):
        raise InputError(f"{what} {p}: grayscale; a GelSight image must be 3-channel colour (RGB)")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(f"{what} {p}: {arr.shape[2] if arr.ndim == 3 else arr.ndim}-channel image; a GelSight "
                         f"image must be 3-channel colour (RGB, no alpha)")
    if arr.dtype != np.uint8:
        raise InputError(f"{what} {p}: {arr.dtype} pixels; a GelSight image must be 8-bit (uint8)")
    _check_size(p, what, arr.shape[:2], expect_hw, max_pixels)
    return arr


def _check_size(p: Path, what: str, size, expect_hw, max_pixels: int) -> None:
    h, w = size
    if h * w > max_pixels:
        raise InputError(f"{what} {p}: {w}x{h} pixels, over the cap of {max_pixels:,}")
    if expect_hw is not None and (h, w) != tuple(expect_hw):
        raise InputError(f"{what} {p} is {w}x{h}, but {expect_hw[1]}x{expect_hw[0]} is expected")
