"""The coarse initial pose from an edge image (the paper's initial guess).

The paper's guess is ω = [x, y, z, 0, 0, θ]: the object lies on the table, seen from above, turned by θ
about its up axis. θ aligns the principal axis of the model's edges with that of the observed edge pixels;
θ + π is equally likely, so both are returned. z is the mean aligned depth where the RGB-D camera has one,
otherwise a configured default, or (vtloc's default) the range at which the model's extent matches the
edges' extent. x and y back-project the edge centroid at that depth.

``up_cam`` generalizes "seen from above": it is the table normal (the object's z axis) in the camera frame,
known from kinematics; the default (0, 0, -1) is a camera looking straight down.

Other objects on the table pull the centroid and the principal axis of all edge pixels between them, so
the edges are first grouped into blobs (``edge_clusters``): when one blob holds nearly all of them, it is
the object; otherwise each of the few blobs whose size best matches the object's at the expected range
gives its own guesses, and the solver keeps whichever fits best.
"""

from __future__ import annotations

import weakref

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.edges.images import EdgeImage
from vtloc.frontends.edges.model import EdgeModel


def principal_axis(points_2d: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(centroid, axis angle in rad, spread ratio λ1/λ2) of 2-D points by PCA."""
    c = points_2d.mean(axis=0)
    cov = np.cov((points_2d - c).T)
    evals, evecs = np.linalg.eigh(cov)
    axis = evecs[:, 1]
    return c, float(np.arctan2(axis[1], axis[0])), float(evals[1] / max(evals[0], 1e-12))


def _base_rotation(up_cam: np.ndarray) -> np.ndarray:
    """A rotation whose z column is ``up_cam`` and whose x column is as close to the camera x as possible."""
    z = np.asarray(up_cam, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]])


CLUSTER_GAP_PX = 12        # edge pixels this close belong to one blob
ONE_OBJECT_SHARE = 0.9     # a blob with this share of the edge pixels is the object
MAX_CLUSTERS = 5           # blobs tried when the edges split among several objects (a cell's clutter)
MIN_CLUSTER_PX = 30


def edge_clusters(uv: np.ndarray, shape: tuple[int, int], expected_spread_px: float | None = None) -> list[np.ndarray]:
    """Index sets of the edge pixels ``uv`` that may be the object: all of them when one blob holds nearly
    all, else the few blobs whose spread best matches ``expected_spread_px`` (largest first without it)."""
    u, v = uv[:, 0].astype(int), uv[:, 1].astype(int)
    mask = np.zeros(shape, np.uint8)
    mask[v, u] = 255
    k = 2 * CLUSTER_GAP_PX + 1
    _, labels = cv2.connectedComponents(cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))))
    lab = labels[v, u]
    counts = np.bincount(lab)
    if counts.max() >= ONE_OBJECT_SHARE * len(uv):
        return [np.arange(len(uv))]
    blobs = [np.flatnonzero(lab == i) for i in np.argsort(-counts) if counts[i] >= MIN_CLUSTER_PX]
    if expected_spread_px is not None and expected_spread_px > 0:
        def mismatch(idx):
            spread = np.sqrt(max(np.linalg.eigvalsh(np.cov(uv[idx].T))[1], 1e-12))
            return abs(np.log(spread / expected_spread_px))
        blobs.sort(key=mismatch)
    return blobs[:MAX_CLUSTERS] or [np.arange(len(uv))]


def coarse_poses(edges: EdgeImage, K: np.ndarray, model: EdgeModel, depth_m: np.ndarray | None = None,
                 default_depth_m: float | None = None, up_cam=(0.0, 0.0, -1.0),
                 n_yaw: int = 2) -> list[np.ndarray]:
    """Candidate ``cam_T_obj`` poses: θ, θ + π (and further turns of 2π/n_yaw when ``n_yaw`` > 2), for
    each blob of edges that may be the object (``edge_clusters``)."""
    if not edges.valid:
        raise InputError(f"coarse pose: edge image is invalid ({edges.reason})")
    uv_all, _ = edges.points()
    _, _, spread_model, _ = _model_shape(model)
    f = 0.5 * (K[0, 0] + K[1, 1])
    expected = f * spread_model / default_depth_m if default_depth_m else None
    poses = []
    for idx in edge_clusters(uv_all, edges.shape, expected):
        poses += _blob_poses(uv_all[idx], edges, K, model, depth_m, default_depth_m, up_cam, n_yaw)
    return poses


def _blob_poses(uv: np.ndarray, edges: EdgeImage, K: np.ndarray, model: EdgeModel, depth_m, default_depth_m,
                up_cam, n_yaw: int) -> list[np.ndarray]:
    c_img, phi_img, _ = principal_axis(uv)
    c_model, axis_model, spread_model, top_z = _model_shape(model)
    spread_img = np.sqrt(np.linalg.eigvalsh(np.cov(uv.T))[1])
    f = 0.5 * (K[0, 0] + K[1, 1])

    z = _aligned_depth(uv, edges.shape, depth_m)
    anchor = c_model                     # the model point placed at depth z on the centroid's ray
    if z is None:
        z = default_depth_m if default_depth_m is not None else f * spread_model / max(spread_img, 1e-6)
    else:
        # Measured depth sees the upward-facing surface, not the edge centroid: anchor at its height.
        if top_z is not None:
            anchor = np.array([c_model[0], c_model[1], top_z])
    if not (np.isfinite(z) and z > 0):
        raise InputError(f"coarse pose: depth estimate {z!r} is not positive")
    ray = np.linalg.solve(K, np.array([c_img[0], c_img[1], 1.0]))
    target = ray / ray[2] * z
    R_base = _base_rotation(np.asarray(up_cam, dtype=np.float64))

    def model_axis_angle(theta: float) -> float:
        R = R_base @ Rotation.from_rotvec([0.0, 0.0, theta]).as_matrix()
        t = target - R @ anchor
        a = _project(K, R @ c_model + t)
        b = _project(K, R @ (c_model + 0.01 * axis_model) + t)
        return float(np.arctan2(b[1] - a[1], b[0] - a[0]))

    # Turning about up rotates the image axis by ±θ, the sign set by which way up faces the camera.
    handed = np.sign(_wrap(model_axis_angle(0.1) - model_axis_angle(0.0))) or 1.0
    poses = []
    for k in range(max(2, n_yaw)):
        goal = phi_img + 2 * np.pi * k / max(2, n_yaw)
        theta = 0.0
        for _ in range(3):  # perspective makes the map slightly nonlinear; 2–3 passes converge
            theta = _wrap(theta + handed * _wrap(goal - model_axis_angle(theta)))
        R = R_base @ Rotation.from_rotvec([0.0, 0.0, theta]).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = target - R @ anchor
        poses.append(T)
    return poses


_shapes: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _model_shape(model: EdgeModel):
    """(edge-sample centroid, principal axis in the obj xy plane, its spread in m, median height of the
    upward-facing surface or None), computed once per model: each solve needs them."""
    hit = _shapes.get(model)
    if hit is None:
        pts = model.samples.points
        _, alpha, _ = principal_axis(pts[:, :2])
        spread = float(np.sqrt(np.linalg.eigvalsh(np.cov(pts[:, :2].T))[1]))
        top = model.surface_normals[:, 2] > 0.5
        top_z = float(np.median(model.surface[top, 2])) if top.any() else None
        hit = (pts.mean(axis=0), np.array([np.cos(alpha), np.sin(alpha), 0.0]), spread, top_z)
        _shapes[model] = hit
    return hit


def _wrap(a: float) -> float:
    return float(np.mod(a + np.pi, 2 * np.pi) - np.pi)


def _aligned_depth(uv: np.ndarray, shape: tuple[int, int], depth_m: np.ndarray | None) -> float | None:
    """Median valid depth inside the bounding box of the edge pixels ``uv`` (None without usable depth)."""
    if depth_m is None:
        return None
    d = np.asarray(depth_m, dtype=np.float64)
    if d.shape != tuple(shape):
        return None
    u, v = uv[:, 0].astype(int), uv[:, 1].astype(int)
    box = d[v.min():v.max() + 1, u.min():u.max() + 1]
    good = box[np.isfinite(box) & (box > 0)]
    if good.size < 20:
        return None
    return float(np.median(good))
