"""An object's symmetries: the turns (and mirrors) that leave its mesh the same.

A symmetric object has several poses that look alike to the cameras: a box turned by half a turn about
its up axis, a can turned by any angle. The estimator cannot tell them apart from edges (only a touch on
an asymmetric patch can), so scoring a turned but otherwise correct estimate as a 90° or 180° error
says nothing about the estimator. Scores are therefore taken to the nearest equivalent pose, with the
raw error kept beside them.

Names, joined by ``+``: ``none``; ``c<n>_<axis>`` (turns of 360°/n about the obj axis through the
bounding box's centre); ``cinf_<axis>`` (any turn about it); ``mirror_<plane>`` (a reflection in the
plane ``xy``, ``yz`` or ``xz`` through the centre). Mirrors are named but make no pose ambiguous: a rigid
motion cannot reflect. The rotations, closed under composition, are the ambiguity group.

``detect`` tests these candidates on surface samples of the mesh: a candidate holds when 90 % of the
transformed samples lie within a tolerance of the surface (scan noise and tiny features such as a die's
pips stay under it) and no more than 2 % lie far off it (beyond five tolerances: a handle, a notch or a
block on one corner, too small a share of the surface to move the 90th percentile, is a feature that
tells the turns apart, and a score taken modulo a symmetry the object lacks would hide real errors).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

import numpy as np
import trimesh

log = logging.getLogger(__name__)

AXES = "xyz"
PLANES = {"yz": 0, "xz": 1, "xy": 2}      # plane → the axis it is normal to
ORDERS = (8, 6, 4, 3, 2)                   # discrete orders tried, highest first
_PART = re.compile(r"^(?:c(?P<n>\d+|inf)_(?P<axis>[xyz])|mirror_(?P<plane>xy|yz|xz))$")
MAX_GROUP = 96                             # closure cap (no real object's group is larger)
FAR_TOLERANCES = 5.0                       # a transformed sample this many tolerances off the surface ...
MAX_FAR_SHARE = 0.02                       # ... is far; more than this share of them far breaks a symmetry


def axis_rotation(axis: int, angle: float) -> np.ndarray:
    """The 3×3 rotation by ``angle`` (rad) about obj axis ``axis`` (0, 1, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def parse(name: str) -> list[tuple[str, int, int]]:
    """``name`` as (kind, order, axis) parts: kind "c" (order ≥ 2, or 0 for a continuous axis) or
    "mirror" (axis: the plane's normal). Raises ValueError naming the bad part."""
    if not isinstance(name, str):
        raise ValueError(f"symmetry must be a string, got {name!r}")
    if name == "none":
        return []
    parts = []
    for part in name.split("+"):
        m = _PART.match(part.strip())
        if m is None:
            raise ValueError(f"symmetry {name!r}: {part!r} is not c<n>_<x|y|z> (n >= 2), cinf_<x|y|z> or "
                             f"mirror_<xy|yz|xz>")
        if m["plane"]:
            parts.append(("mirror", 0, PLANES[m["plane"]]))
            continue
        order = 0 if m["n"] == "inf" else int(m["n"])
        if order == 1 or (order > 0 and not 2 <= order <= 360):
            raise ValueError(f"symmetry {name!r}: order {m['n']} in {part!r} must be 2 to 360 or inf")
        parts.append(("c", order, AXES.index(m["axis"])))
    return parts


@dataclass(frozen=True, eq=False)
class SymmetryGroup:
    """The rotations (about ``centre_m``, obj frame) that leave the object the same, by name."""

    name: str
    centre_m: np.ndarray                      # a point on every axis: the bounding box's centre
    rotations: tuple[np.ndarray, ...]         # the discrete group, identity first (3×3 each)
    continuous_axis: int | None = None        # the axis of a cinf part, if any

    @classmethod
    def from_name(cls, name: str, centre_m=(0.0, 0.0, 0.0)) -> SymmetryGroup:
        parts = parse(name)
        continuous = [axis for kind, order, axis in parts if kind == "c" and order == 0]
        if len(set(continuous)) > 1:
            raise ValueError(f"symmetry {name!r}: continuous about two axes (a sphere) is not supported")
        generators = [axis_rotation(axis, 2 * np.pi / order) for kind, order, axis in parts
                      if kind == "c" and order > 0]
        if continuous:   # the continuous axis's flips (a c2 about a perpendicular axis) stay discrete
            generators = [g for g in generators if not np.allclose(g[:, continuous[0]], np.eye(3)[continuous[0]])]
        return cls(name, np.asarray(centre_m, dtype=np.float64), _closure(generators),
                   continuous[0] if continuous else None)

    @property
    def trivial(self) -> bool:
        return len(self.rotations) == 1 and self.continuous_axis is None

    def transform(self, R: np.ndarray) -> np.ndarray:
        """The obj→obj 4×4 that turns by ``R`` about the centre."""
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.centre_m - R @ self.centre_m
        return T

    def nearest(self, R_true: np.ndarray, R_est: np.ndarray) -> np.ndarray:
        """The group element S (4×4 about the centre) bringing ``R_true·S`` closest to ``R_est``."""
        R_true, R_est = np.asarray(R_true, float), np.asarray(R_est, float)
        best, best_angle = np.eye(3), np.inf
        for G in self.rotations:
            S = G
            if self.continuous_axis is not None:   # then the best turn about the axis
                a = self.continuous_axis
                i, j = [k for k in range(3) if k != a]
                D = (R_true @ G).T @ R_est
                S = G @ axis_rotation(a, float(np.arctan2(D[j, i] - D[i, j], D[i, i] + D[j, j])))
            angle = _angle(S.T @ R_true.T @ R_est)
            if angle < best_angle - 1e-12:
                best, best_angle = S, angle
        return self.transform(best)

    def equivalent(self, world_T_obj_true: np.ndarray, world_T_obj_est: np.ndarray) -> np.ndarray:
        """The truth's equivalent pose nearest the estimate (the truth itself without symmetry)."""
        T = np.asarray(world_T_obj_true, dtype=np.float64)
        if self.trivial:
            return T.copy()
        return T @ self.nearest(T[:3, :3], np.asarray(world_T_obj_est, float)[:3, :3])


def _angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def _closure(generators: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    group = [np.eye(3)]
    frontier = list(generators)
    while frontier and len(group) < MAX_GROUP:
        g = frontier.pop()
        if any(np.allclose(g, h, atol=1e-9) for h in group):
            continue
        group.append(g)
        frontier += [g @ h for h in group] + [h @ g for h in group]
    return tuple(group)


def no_symmetry() -> SymmetryGroup:
    return SymmetryGroup.from_name("none")


# ---------------------------------------------------------------------------------------------------
# Detection


def tolerance_m(mesh: trimesh.Trimesh) -> float:
    """How far a symmetric copy may lie from the surface: scan noise (0.4 mm) or 1.5 % of the object's
    size, whichever is larger."""
    return max(0.4e-3, 0.015 * float(np.max(mesh.extents)))


class _Tester:
    """Mismatch of a transformed mesh against itself: the distances of transformed surface samples to a
    dense sampling of the surface (along the nearest sample's normal, so that the sampling's own spacing
    does not count)."""

    def __init__(self, mesh: trimesh.Trimesh, centre: np.ndarray, n: int = 3000):
        from scipy.spatial import cKDTree

        self.centre = centre
        self.points, _faces = trimesh.sample.sample_surface(mesh, n, seed=1)
        dense, dense_faces = trimesh.sample.sample_surface(mesh, 8 * n, seed=2)
        self.dense, self.dense_normals = dense, mesh.face_normals[dense_faces]
        self.tree = cKDTree(dense)
        self.spacing = float(np.sqrt(mesh.area / (8 * n)))

    def distances(self, M: np.ndarray) -> np.ndarray:
        """Per sample, the distance of its transformed copy to the surface."""
        p = (self.points - self.centre) @ M.T + self.centre
        d, j = self.tree.query(p)
        along = np.abs(np.einsum("ij,ij->i", p - self.dense[j], self.dense_normals[j]))
        return np.where(d < 2 * self.spacing, along, d)

    def holds(self, M: np.ndarray, tol: float) -> tuple[bool, float, float]:
        """(whether ``M`` maps the mesh onto itself within ``tol``, the 90th percentile distance, the share
        of samples far off: see the module doc)."""
        dist = self.distances(M)
        p90, far = float(np.percentile(dist, 90)), float(np.mean(dist > FAR_TOLERANCES * tol))
        return p90 <= tol and far <= MAX_FAR_SHARE, p90, far


def detect(mesh: trimesh.Trimesh, tol_m: float | None = None) -> SymmetryGroup:
    """The symmetries of ``mesh`` about its bounding box's centre (see the module doc)."""
    centre = mesh.bounds.mean(axis=0)
    tol = tolerance_m(mesh) if tol_m is None else float(tol_m)
    test = _Tester(mesh, centre)
    parts = []
    for axis in range(3):
        # a continuous axis: several unrelated turns all hold
        if all(test.holds(axis_rotation(axis, a), tol)[0] for a in (0.37, 1.1, 2.3)):
            parts.append(f"cinf_{AXES[axis]}")
            continue
        for order in ORDERS:
            if test.holds(axis_rotation(axis, 2 * np.pi / order), tol)[0]:
                parts.append(f"c{order}_{AXES[axis]}")
                break
    for plane, axis in PLANES.items():
        M = np.eye(3)
        M[axis, axis] = -1.0
        if test.holds(M, tol)[0]:
            parts.append(f"mirror_{plane}")
    name = "+".join(parts) or "none"
    log.debug("symmetry detected: %s (tolerance %.2f mm)", name, 1e3 * tol)
    return SymmetryGroup.from_name(name, centre)


def check_declared(name: str, mesh: trimesh.Trimesh, object_name: str) -> list[str]:
    """The parts of a declared symmetry the mesh does not have (empty when all hold), each a sentence
    naming the object, the part and the mismatch."""
    centre = mesh.bounds.mean(axis=0)
    tol = tolerance_m(mesh)
    test = _Tester(mesh, centre)
    problems = []
    for kind, order, axis in parse(name):
        if kind == "mirror":
            M = np.eye(3)
            M[axis, axis] = -1.0
            label = f"mirror_{next(p for p, a in PLANES.items() if a == axis)}"
            checks = [test.holds(M, tol)]
        else:
            angles = (0.37, 1.1, 2.3) if order == 0 else (2 * np.pi / order,)
            label = f"c{'inf' if order == 0 else order}_{AXES[axis]}"
            checks = [test.holds(axis_rotation(axis, a), tol) for a in angles]
        if not all(ok for ok, _, _ in checks):
            p90, far = max(c[1] for c in checks), max(c[2] for c in checks)
            problems.append(f"object {object_name!r}: declared symmetry {label} does not hold for its mesh "
                            f"(90 % of a turned copy lies within {1e3 * p90:.2f} mm of the surface, "
                            f"{100 * far:.0f} % of it over {FAR_TOLERANCES * 1e3 * tol:.1f} mm off; "
                            f"tolerance {1e3 * tol:.2f} mm)")
    return problems
