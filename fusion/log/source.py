"""One door to every recorded input: ``open_log(path)`` gives a ``LogReader`` for a vtloc MCAP log and a
``Ros2Bag`` for a ROS 2 bag (a rosbag2 directory, or a bare ``.mcap`` or ``.db3`` file recorded by ROS 2),
both with the interface a replay and ``vtloc inspect`` use.

A bare ``.mcap`` file is a ROS 2 bag when its header names the ``ros2`` profile (as rosbag2 and other
ROS 2 recorders write it); vtloc logs name none.
"""

from __future__ import annotations

import struct
from pathlib import Path

from vtloc.frontends.core.errors import ConfigError, LogError
from vtloc.fusion.log.stream import MAGIC


def mcap_profile(path: Path) -> str | None:
    """The profile in an MCAP file's header record, or None when it cannot be read."""
    try:
        with open(path, "rb") as f:
            head = f.read(8 + 9 + 4 + 256)
    except OSError:
        return None
    if head[:8] != MAGIC or len(head) < 21 or head[8] != 0x01:
        return None
    (length,) = struct.unpack_from("<I", head, 17)
    return head[21:21 + length].decode("utf-8", "replace") if 21 + length <= len(head) else None


def is_bag_folder(path: str | Path) -> bool:
    """A rosbag2 folder: one log, though it is a folder (its ``metadata.yaml`` or a ``.db3`` says so)."""
    p = Path(path)
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.db3")))


def is_ros2_bag(path: str | Path) -> bool:
    """A rosbag2 directory, a ``.db3`` file, or an ``.mcap`` file with the ``ros2`` profile."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").exists() or any(p.glob("*.mcap")) or any(p.glob("*.db3"))
    if p.suffix == ".db3":
        return True
    return p.suffix == ".mcap" and mcap_profile(p) == "ros2"


def open_log(path: str | Path, topic_map=None, warn: bool = True):
    """A reader for ``path``: a ``Ros2Bag`` (read through ``topic_map``, default ``configs/ros2/default``)
    or a ``LogReader``. A topic map given for a vtloc log is refused: its topics are vtloc's own.
    ``warn=False``: a vtloc log's problems are not logged as warnings (``inspect`` lists them)."""
    p = Path(path)
    if not p.exists():
        try:
            p.stat()
        except OSError as exc:     # the cause, kept for -v
            raise LogError(f"{p}: no such log or bag") from exc
    if is_ros2_bag(p):
        from vtloc.fusion.log.ros2.bag import Ros2Bag

        return Ros2Bag(p, topic_map)
    if p.is_dir():
        raise LogError(f"{p}: a folder that is not a ROS 2 bag (no metadata.yaml, .mcap or .db3 in it)")
    if topic_map is not None:
        raise ConfigError(f"{p}: a topic map applies to ROS 2 bags; this is a vtloc log")
    from vtloc.fusion.log.reader import LogReader

    return LogReader(p, warn=warn)
