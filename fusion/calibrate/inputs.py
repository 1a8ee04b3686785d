"""What every calibration command needs first: the rig (given, or the one the log records) and the
cameras asked for, checked before the log is read for long."""

from __future__ import annotations

from pathlib import Path

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.fusion.calibrate.hand_eye import check_cameras
from vtloc.fusion.log.reader import LogReader


def resolve_rig(log_path: str | Path, rig: str | Path | None) -> RigConfig:
    """``rig`` (a name or YAML path), else the rig the log records; a ConfigError when there is neither."""
    if rig is not None:
        return load_rig(rig)
    with LogReader(log_path) as reader:
        recorded = reader.rig
    if recorded is None:
        raise ConfigError(f"{log_path}: the log records no rig (a log from another recorder); give --rig RIG.yaml "
                          "with the cameras' intrinsics")
    return recorded


def resolve_cameras(rig: RigConfig, spec: str) -> list[str]:
    """``all`` or a comma list of the rig's camera names; a ConfigError names an unknown one."""
    names = [c.name for c in rig.cameras]
    if spec == "all":
        return names
    wanted = [s.strip() for s in spec.split(",") if s.strip()]
    check_cameras(rig, wanted)
    if not wanted:
        raise ConfigError("--camera: name a camera of the rig, or all")
    return wanted
