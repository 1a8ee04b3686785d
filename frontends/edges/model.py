"""Precomputed 3-D model edge samples and their visibility for a view.

Three kinds of mesh edge can show up as an image edge:
- sharp edges, where the dihedral angle between the two faces exceeds about 30°;
- silhouette edges, smooth edges whose two faces face opposite ways for the current view;
- open boundaries (edges with one face).
Each is sampled at a fixed spacing once, with its direction and its faces' normals. For a view, a sample
is kept when its kind can be seen from there and a depth buffer rendered at the pose does not hide it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh

from vtloc.frontends.core.errors import MeshError

log = logging.getLogger(__name__)

SHARP = 0
SMOOTH = 1      # shows only as a silhouette
BOUNDARY = 2


@dataclass
class EdgeSamples:
    """Edge samples in the object frame (N each)."""

    points: np.ndarray        # N×3 m
    directions: np.ndarray    # N×3 unit edge directions
    normals_a: np.ndarray     # N×3 unit normal of one adjacent face
    normals_b: np.ndarray     # N×3 of the other (equal to normals_a on an open boundary)
    kinds: np.ndarray         # N int8: SHARP, SMOOTH or BOUNDARY

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, idx: np.ndarray) -> EdgeSamples:
        return EdgeSamples(self.points[idx], self.directions[idx], self.normals_a[idx],
                           self.normals_b[idx], self.kinds[idx])


class EdgeModel:
    """The edge samples of one mesh, plus a cached depth renderer for visibility tests."""

    def __init__(self, mesh: trimesh.Trimesh, sharp_angle_deg: float = 30.0, spacing_m: float = 0.001,
                 max_samples: int = 4000, surface_points: int = 20000):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise MeshError(f"edge model needs a non-empty trimesh.Trimesh, got {type(mesh).__name__}")
        self.mesh = mesh
        self.sharp_angle_deg = float(sharp_angle_deg)
        self.samples = _sample_edges(mesh, np.radians(sharp_angle_deg), spacing_m, max_samples)
        if len(self.samples) == 0:
            raise MeshError("mesh has no sharp, smooth or boundary edges to sample")
        self._scenes: dict[tuple[int, int], list] = {}
        # n·p per sample and face: a face faces the camera at cam_T_obj = (R, t) when
        # (R n)·(R p + t) = n·p + n·(Rᵀ t) < 0, which needs no per-sample rotation.
        s = self.samples
        self._np_a = np.einsum("ij,ij->i", s.normals_a, s.points)
        self._np_b = np.einsum("ij,ij->i", s.normals_b, s.points)
        # Surface points for the splatted depth buffer (seeded, so that visibility repeats).
        self.surface, faces = trimesh.sample.sample_surface(mesh, surface_points, seed=0)
        self.surface_normals = mesh.face_normals[faces]
        log.debug("edge model: %d samples (%d sharp, %d smooth, %d boundary)", len(self.samples),
                  *(int(np.sum(self.samples.kinds == k)) for k in (SHARP, SMOOTH, BOUNDARY)))

    # -- visibility ---------------------------------------------------------------------------------
    def splat_depth(self, cam_T_obj: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
        """A depth buffer (m, 0 where empty) from the nearest splatted surface point per pixel.

        Much cheaper than a GL render (no context round trip) and accurate enough for occlusion at a
        coarse resolution, where the surface points are denser than the pixels.
        """
        p = self.surface @ cam_T_obj[:3, :3].T + cam_T_obj[:3, 3]
        p = p[p[:, 2] > 1e-3]
        u = np.round(K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]).astype(np.int64)
        v = np.round(K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]).astype(np.int64)
        ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        buf = np.full(width * height, np.inf)
        np.minimum.at(buf, v[ok] * width + u[ok], p[ok, 2])
        buf[~np.isfinite(buf)] = 0.0
        return buf.reshape(height, width)

    def depth_buffer(self, cam_T_obj: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
        """Depth (m, 0 where empty) of the mesh at ``cam_T_obj``, with the pyrender scene kept between calls.

        One scene per image size: a pyrender mesh is bound to the GL context of the renderer that first
        drew it, and each size has its own renderer.
        """
        from vtloc.frontends.core import render

        pr = render.pyrender()
        key = (int(width), int(height))
        if key not in self._scenes:
            scene = pr.Scene(bg_color=[0, 0, 0, 0])
            node = scene.add(pr.Mesh.from_trimesh(self.mesh, smooth=False))
            self._scenes[key] = [scene, node, None]
        scene, node, cam_node = self._scenes[key]
        if cam_node is not None:
            scene.remove_node(cam_node)
        self._scenes[key][2] = scene.add(render.intrinsics_camera(K), pose=render.CV_T_GL)
        scene.set_pose(node, np.asarray(cam_T_obj, dtype=np.float64))
        return render.render_depth(scene, width, height)

    def silhouette(self, idx: np.ndarray, cam_T_obj: np.ndarray) -> np.ndarray:
        """Which of the samples ``idx`` lie on the outline at this pose (one face toward the camera and
        one away, or an open boundary), as opposed to a crease between two visible faces.

        On a white object against black, the outline always shows; a crease shows only where the
        lighting makes its two faces differ, so the solver can trust it less.
        """
        return self.silhouette_test(idx)(cam_T_obj)

    def silhouette_test(self, idx: np.ndarray):
        """``silhouette`` for a fixed set of samples, as a function of the pose (gathers once)."""
        s = self.samples
        na, nb, np_a, np_b = s.normals_a[idx], s.normals_b[idx], self._np_a[idx], self._np_b[idx]
        boundary = s.kinds[idx] == BOUNDARY

        def outline(cam_T_obj: np.ndarray) -> np.ndarray:
            c = cam_T_obj[:3, :3].T @ cam_T_obj[:3, 3]
            return ((na @ c + np_a < 0) ^ (nb @ c + np_b < 0)) | boundary

        return outline

    def visible(self, cam_T_obj: np.ndarray, K: np.ndarray, width: int, height: int,
                depth: np.ndarray | None = None, depth_scale: float = 0.25, tol_m: float = 0.003,
                occlusion: bool = True, renderer: str = "splat") -> np.ndarray:
        """Indices of the samples visible at ``cam_T_obj``.

        Facing: a sharp edge needs one front-facing face, a smooth edge a front and a back face (a
        silhouette), a boundary is always a candidate. Occlusion (unless ``occlusion`` is False): the sample
        must not lie behind the farthest surface in a 3×3 neighbourhood of a depth buffer at ``depth_scale``
        resolution, splatted from surface points (``renderer="splat"``) or rendered by pyrender
        (``"pyrender"``).
        """
        s = self.samples
        R, t = cam_T_obj[:3, :3], cam_T_obj[:3, 3]
        p_cam = s.points @ R.T + t
        c = R.T @ t
        fa = s.normals_a @ c + self._np_a < 0                             # face a front-facing
        fb = s.normals_b @ c + self._np_b < 0
        facing = np.where(s.kinds == SHARP, fa | fb, np.where(s.kinds == SMOOTH, fa ^ fb, True))
        z = p_cam[:, 2]
        u = K[0, 0] * p_cam[:, 0] / np.maximum(z, 1e-9) + K[0, 2]
        v = K[1, 1] * p_cam[:, 1] / np.maximum(z, 1e-9) + K[1, 2]
        inside = (z > 1e-3) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
        keep = facing & inside
        if not occlusion:
            return np.nonzero(keep)[0]
        if depth is None:
            Ks = K.copy()
            Ks[:2] *= depth_scale
            Ks[0, 2] = (K[0, 2] + 0.5) * depth_scale - 0.5   # keep pixel centres consistent
            Ks[1, 2] = (K[1, 2] + 0.5) * depth_scale - 0.5
            w_s, h_s = max(1, round(width * depth_scale)), max(1, round(height * depth_scale))
            buffer = self.splat_depth if renderer == "splat" else self.depth_buffer
            depth = buffer(cam_T_obj, Ks, w_s, h_s)
        scale_u = depth.shape[1] / width
        scale_v = depth.shape[0] / height
        # The farthest surface nearby, so that a crease or silhouette sample beside a steep face it
        # bounds is not hidden by that face; true occluders are centimetres nearer, not a pixel's slope.
        farthest = _max_3x3(depth)
        cu = np.clip(np.round((u + 0.5) * scale_u - 0.5).astype(int), 0, depth.shape[1] - 1)
        cv = np.clip(np.round((v + 0.5) * scale_v - 0.5).astype(int), 0, depth.shape[0] - 1)
        surface = farthest[cv, cu]
        unoccluded = (surface == 0) | (z <= surface + tol_m + 0.01 * z)
        return np.nonzero(keep & unoccluded)[0]


def _max_3x3(depth: np.ndarray) -> np.ndarray:
    padded = np.pad(depth, 1)
    h, w = depth.shape
    m = np.zeros((h, w), depth.dtype)
    for dv in range(3):
        for du in range(3):
            np.maximum(m, padded[dv:dv + h, du:du + w], out=m)
    return m


def _sample_edges(mesh: trimesh.Trimesh, sharp_rad: float, spacing_m: float, max_samples: int) -> EdgeSamples:
    normals = mesh.face_normals
    verts = mesh.vertices
    pieces = []   # (edge vertex pairs E×2, normals a E×3, normals b E×3, kind)
    adj_edges = mesh.face_adjacency_edges
    if len(adj_edges):
        angles = mesh.face_adjacency_angles
        na = normals[mesh.face_adjacency[:, 0]]
        nb = normals[mesh.face_adjacency[:, 1]]
        sharp = angles > sharp_rad
        # Nearly coplanar edges (triangulation diagonals) never show, not even as silhouettes.
        smooth = (~sharp) & (angles > np.radians(1.0))
        pieces.append((adj_edges[sharp], na[sharp], nb[sharp], SHARP))
        pieces.append((adj_edges[smooth], na[smooth], nb[smooth], SMOOTH))
    boundary_rows = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
    if len(boundary_rows):
        e = mesh.edges_sorted[boundary_rows]
        n = normals[mesh.edges_face[boundary_rows]]
        pieces.append((e, n, n, BOUNDARY))
    pts, dirs, nas, nbs, kinds = [], [], [], [], []
    for edges, na, nb, kind in pieces:
        if len(edges) == 0:
            continue
        a, b = verts[edges[:, 0]], verts[edges[:, 1]]
        length = np.linalg.norm(b - a, axis=1)
        count = np.maximum(1, np.round(length / spacing_m).astype(int))
        idx = np.repeat(np.arange(len(edges)), count)
        # Sample mid-segment positions (k + 0.5) / count so adjacent edges do not duplicate corners.
        frac = (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + 0.5) / count[idx]
        pts.append(a[idx] + frac[:, None] * (b - a)[idx])
        dirs.append(((b - a) / np.maximum(length, 1e-12)[:, None])[idx])
        nas.append(na[idx])
        nbs.append(nb[idx])
        kinds.append(np.full(len(idx), kind, np.int8))
    if not pts:
        return EdgeSamples(*(np.zeros((0, 3)) for _ in range(4)), np.zeros(0, np.int8))
    samples = EdgeSamples(np.concatenate(pts), np.concatenate(dirs), np.concatenate(nas),
                          np.concatenate(nbs), np.concatenate(kinds))
    if len(samples) > max_samples:
        # Even thinning keeps coverage of every edge; seeded so that runs repeat.
        keep = np.sort(np.random.default_rng(0).choice(len(samples), max_samples, replace=False))
        samples = samples.subset(keep)
    return samples
