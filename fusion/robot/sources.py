"""The live sources of an online session, from the ``--cameras`` spec and the rig.

``usb`` and ``realsense`` read the rig's cameras live: each rig camera (and the GelSight) names its
source in its ``device`` field (an OpenCV index, a device path, a video file, or ``realsense``), and
``usb:NAME=DEVICE,...`` overrides or adds sources by rig camera name (``gelsight`` for the GelSight).
With ``realsense``, a rig camera with depth and no device is the RealSense. The spec is checked against
the rig before anything is opened.
"""

from __future__ import annotations

import logging

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.robot.cameras import FrameReader, GelSightMini, RealSenseSource, UsbCamera, UvcSource

log = logging.getLogger(__name__)


def _device(text: str) -> int | str:
    return int(text) if text.isdigit() else text


def camera_devices(spec: str, rig: RigConfig) -> list[tuple[str, str, str]]:
    """(name, kind, device) of each live source of ``--cameras usb[:NAME=DEV,...]`` or ``realsense[:...]``
    (see the module doc), checked against the rig before anything is opened."""
    kind, _, rest = spec.partition(":")
    if kind not in ("usb", "realsense"):
        raise ConfigError(f"--cameras {spec!r}: expected sim, usb[:NAME=DEVICE,...] or realsense[:NAME=DEVICE,...]")
    overrides = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        name, eq, dev = item.partition("=")
        if not eq or not dev:
            raise ConfigError(f"--cameras {spec!r}: {item!r} is not NAME=DEVICE")
        overrides[name.strip()] = dev.strip()
    names = [c.name for c in rig.cameras] + ["gelsight"]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ConfigError(f"--cameras {spec!r}: no {unknown} in rig {rig.name!r} (it has {names})")
    out = []
    for cam in rig.cameras:
        dev = overrides.get(cam.name) or cam.device or ("realsense" if kind == "realsense" and cam.has_depth else None)
        if dev is None:
            log.warning("camera %s has no device (rig field device or --cameras %s:%s=...): not read",
                        cam.name, kind, cam.name)
        else:
            out.append((cam.name, "camera", dev))
    if not out:
        raise ConfigError(f"--cameras {spec!r}: no camera of rig {rig.name!r} has a device")
    gel = overrides.get("gelsight") or rig.gelsight.device
    if gel:
        out.append(("gelsight", "gelsight", gel))
    else:
        log.warning("no GelSight device (rig gelsight.device or --cameras %s:gelsight=...): no touch", kind)
    return out


def open_cameras(spec: str, rig: RigConfig) -> list:
    """A started ``FrameReader`` per live source of ``spec``; each file is read at its own frame rate."""
    readers = []
    try:
        for name, kind, dev in camera_devices(spec, rig):
            if kind == "gelsight":
                g = rig.gelsight
                source = GelSightMini(UvcSource(_device(dev), width=g.width, height=g.height, realtime=True))
            elif dev == "realsense":
                cam = rig.camera(name)
                source = RealSenseSource(name, cam.width, cam.height, round(cam.rate_hz))
            else:
                cam = rig.camera(name)
                source = UsbCamera(name, UvcSource(_device(dev), width=cam.width, height=cam.height, realtime=True))
            readers.append(FrameReader(name, source, kind=kind))
    except BaseException:
        for r in readers:
            r.close()
        raise
    return readers
