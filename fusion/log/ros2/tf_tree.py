"""A transform tree from /tf and /tf_static, enough to read a bag: the latest transform per frame.

Each child frame has one parent and the latest transform to it (``parent_T_child``), static or stamped.
``lookup(a, b)`` composes ``a_T_b`` through their common ancestor and says the newest and oldest stamps of
the dynamic links it used, so that a chain whose links were published at different times can be
refused (robot_state_publisher publishes all joints of one arm state in one message).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.poses import inverse


@dataclass
class Link:
    parent: str
    parent_T_child: np.ndarray
    stamp_ns: int
    static: bool


@dataclass
class Lookup:
    a_T_b: np.ndarray
    newest_ns: int | None               # of the dynamic links used; None: all static
    oldest_ns: int | None
    dynamic_frames: frozenset[str]      # child frames of the dynamic links used


class TfTree:
    def __init__(self):
        self.links: dict[str, Link] = {}

    def set(self, parent: str, child: str, parent_T_child: np.ndarray, stamp_ns: int, static: bool) -> None:
        if parent and child and parent != child:
            self.links[child] = Link(parent, parent_T_child, int(stamp_ns), static)

    def frames(self) -> list[str]:
        return sorted(set(self.links) | {link.parent for link in self.links.values()})

    def edges(self) -> list[str]:
        return sorted(f"{link.parent}->{child}" for child, link in self.links.items())

    def _up(self, frame: str) -> list[str]:
        """The frame and its ancestors up to the root."""
        path, seen = [frame], {frame}
        while path[-1] in self.links:
            parent = self.links[path[-1]].parent
            if parent in seen:          # a cycle: stop rather than loop
                break
            path.append(parent)
            seen.add(parent)
        return path

    def _to_ancestor(self, path: list[str], stamps: list[int], dynamic: set[str]) -> np.ndarray:
        """``ancestor_T_path[0]``, where the ancestor is the last entry of ``path``."""
        T = np.eye(4)
        for child in reversed(path[:-1]):
            link = self.links[child]
            T = T @ link.parent_T_child
            if not link.static:
                stamps.append(link.stamp_ns)
                dynamic.add(child)
        return T

    def lookup(self, a: str, b: str) -> Lookup | None:
        """``a_T_b`` (the pose of frame b in frame a), or None when the two frames are not connected."""
        up_a, up_b = self._up(a), self._up(b)
        common = next((f for f in up_a if f in set(up_b)), None)
        if common is None:
            return None
        stamps: list[int] = []
        dynamic: set[str] = set()
        c_T_a = self._to_ancestor(up_a[:up_a.index(common) + 1], stamps, dynamic)
        c_T_b = self._to_ancestor(up_b[:up_b.index(common) + 1], stamps, dynamic)
        return Lookup(inverse(c_T_a) @ c_T_b, max(stamps) if stamps else None, min(stamps) if stamps else None,
                      frozenset(dynamic))
