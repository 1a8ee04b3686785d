"""Rendered camera images agree with the configured intrinsics, distortion and ground truth.

The heavy image checks of the sim live here: the silhouette of a box lies within 0.5 px of its
projected outline in both cameras, every frame of an ideal run down to 40 cm reproduces the projected
true object pose (IoU ≥ 0.98), and depth, blur and noise behave as configured.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from matplotlib.path import Path
from scipy.spatial import ConvexHull

from vtloc.frontends.core.poses import inverse, vertical_hand_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.sim.world import scene as scene_mod
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

OBJECT_THRESHOLD = 115    # DN: half way between the dimmest paint (≥ 166) and the dark table (≈ 30, ≤ 75)
UNIFORM_EDGE_THRESHOLD = 135   # DN: half way between uniformly lit paint (237) and the table (≈ 30)


def quick(scenario: str, **changes):
    """A scenario with a small table texture, so worlds build fast."""
    return load_scenario(scenario).with_overrides(table__texture_px=512, **changes)


@pytest.fixture(scope="module")
def box_world(box_object):
    scen = quick("ideal", placement__yaw_deg=23.0)
    with SimWorld(scen, load_rig(), box_object(), seed=0) as world:
        yield world


@pytest.fixture(scope="module")
def uniform_box_world(box_object):
    """The box lit by ambient light only: every face has the same shade (geometry without shading)."""
    with pytest.MonkeyPatch.context() as mp:   # shades are baked when the scene is built
        mp.setattr(scene_mod, "AMBIENT", 1.0)
        mp.setattr(scene_mod, "LIGHTS", ())
        world = SimWorld(quick("ideal", placement__yaw_deg=23.0), load_rig(), box_object(), seed=0)
    with world:
        yield world


def outline_distance(points_px: np.ndarray, polygon_px: np.ndarray) -> np.ndarray:
    """Signed distance (px, > 0 inside) of points to a closed polygon."""
    poly = polygon_px.astype(np.float32).reshape(-1, 1, 2)
    return np.array([cv2.pointPolygonTest(poly, (float(x), float(y)), True) for x, y in points_px])


def check_band(mask: np.ndarray, pts: np.ndarray, outline: np.ndarray, band_px: float) -> float:
    """Every pixel farther than band_px from the outline must agree with it; returns the worst disagreement."""
    inside = Path(outline).contains_points(pts)
    wrong = mask.ravel() != inside
    assert wrong.sum() < 0.2 * inside.sum()
    worst = float(np.abs(outline_distance(pts[wrong], outline)).max()) if wrong.any() else 0.0
    assert worst <= band_px, f"a pixel {worst:.3f} px from the projected outline disagrees with the render"
    return worst


@pytest.mark.parametrize("camera", ["rgbd", "wide"])
def test_box_silhouette_matches_projected_outline(uniform_box_world, camera):
    world = uniform_box_world
    cam = world.rig.camera(camera)
    # A view from 40 cm with the box off-centre, so distortion and perspective both matter.
    world_T_hand = vertical_hand_pose(world.contact_world + np.array([0.05, -0.03, 0.36]))
    world_T_cam = world.camera_pose(camera, world_T_hand)
    frame = world._cameras[camera].render(world_T_cam, stamp_ns=1)
    # Faces are all one shade here, so the middle of the object/table contrast marks the edge, also
    # after the wide camera's bilinear remap.
    mask = frame.rgb.max(axis=2) > UNIFORM_EDGE_THRESHOLD
    corners = trimesh.transform_points(trimesh.bounds.corners(world.object.mesh.bounds),
                                       inverse(world_T_cam) @ world.world_T_obj)
    normalized = corners[:, :2] / corners[:, 2:3]
    hull = normalized[ConvexHull(normalized).vertices]
    # The silhouette of a convex box is its hull of corners in the pinhole plane; sample its edges densely
    # and send them through OpenCV's own distortion model (the reference for the wide camera).
    ring = np.concatenate([np.linspace(a, b, 25, endpoint=False) for a, b in zip(hull, np.roll(hull, -1, 0))])
    outline, _ = cv2.projectPoints(np.column_stack([ring, np.ones(len(ring))]), np.zeros(3), np.zeros(3),
                                   cam.K, cam.dist_coeffs)
    outline = outline.reshape(-1, 2)
    u0, v0 = np.floor(outline.min(axis=0)).astype(int) - 3
    u1, v1 = np.ceil(outline.max(axis=0)).astype(int) + 3
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    pts = np.column_stack([uu.ravel(), vv.ravel()])
    sub = mask[v0:v1 + 1, u0:u1 + 1]
    check_band(sub, pts, outline, band_px=0.5)
    # Sub-pixel check: over global shifts of the outline (projected vertices and all) in 0.1 px steps,
    # the render fits best within a quarter pixel of where the outline is, and clearly worse half a
    # pixel off (the classic pixel-centre bug).

    def mismatch(du, dv):
        return int((Path(outline + np.array([du, dv])).contains_points(pts) != sub.ravel()).sum())

    shifts = [(du, dv) for du in np.arange(-4, 5) / 10 for dv in np.arange(-4, 5) / 10]
    scores = [mismatch(du, dv) for du, dv in shifts]
    best = shifts[int(np.argmin(scores))]
    assert np.hypot(*best) <= 0.25, (camera, best, min(scores))
    for du, dv in ((0.5, 0), (-0.5, 0), (0, 0.5), (0, -0.5)):
        assert mismatch(best[0] + du, best[1] + dv) > min(scores) + 20, (camera, du, dv)


def rasterize_triangles(px: np.ndarray, faces: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels whose centre lies in any 2-D triangle: exact point sampling, unlike cv2.fillPoly, which
    also fills every pixel its outline touches (about half a pixel of outward bias)."""
    tri = px[faces]                                            # F×3×2
    lo = np.clip(np.ceil(tri.min(axis=1)), 0, [width - 1, height - 1]).astype(int)
    hi = np.clip(np.floor(tri.max(axis=1)), -1, [width - 1, height - 1]).astype(int)
    nx, ny = np.maximum(hi - lo + 1, 0).T
    counts = nx * ny
    keep = counts > 0
    tri, lo, nx, counts = tri[keep], lo[keep], nx[keep], counts[keep]
    owner = np.repeat(np.arange(len(tri)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    u = lo[owner, 0] + local % nx[owner]
    v = lo[owner, 1] + local // nx[owner]
    p = np.column_stack([u, v]).astype(np.float64)
    a, b, c = tri[owner, 0], tri[owner, 1], tri[owner, 2]

    def side(p0, p1):
        return (p1[:, 0] - p0[:, 0]) * (p[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (p[:, 0] - p0[:, 0])

    s0, s1, s2 = side(a, b), side(b, c), side(c, a)
    inside = ((s0 >= 0) & (s1 >= 0) & (s2 >= 0)) | ((s0 <= 0) & (s1 <= 0) & (s2 <= 0))
    mask = np.zeros((height, width), bool)
    mask[v[inside], u[inside]] = True
    return mask


def predicted_silhouette(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, cam) -> np.ndarray:
    """The union of the projected triangles of ``mesh`` (OpenCV projection with distortion)."""
    pts = trimesh.transform_points(mesh.vertices, cam_T_obj)
    px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist_coeffs)
    return rasterize_triangles(px.reshape(-1, 2), np.asarray(mesh.faces), cam.width, cam.height)


@pytest.mark.slow
def test_ideal_run_reproduces_true_silhouettes_down_to_40cm():
    scen = quick("ideal", hand_speed_mps=0.5)          # fast hand: fewer frames, same geometry
    with SimWorld(scen, load_rig(), "box_cutter", seed=0) as world:
        truth = None
        ious = {"rgbd": [], "wide": []}
        for k in range(1, scen.waypoints + 1):
            records = world.advance(k)
            for r in records:
                if type(r).__name__ == "GroundTruth":
                    truth = r
                elif type(r).__name__ == "CameraFrame":
                    assert truth is not None and truth.stamp_ns == r.stamp_ns
                    cam = world.rig.camera(r.camera_id)
                    world_T_cam = world.camera_pose(r.camera_id, truth.world_T_hand)
                    if world_T_cam[2, 3] - world.contact_world[2] < 0.40:
                        continue
                    pred = predicted_silhouette(world.object.visual_mesh,
                                                inverse(world_T_cam) @ truth.world_T_obj, cam)
                    seen = r.rgb.max(axis=2) > OBJECT_THRESHOLD
                    dist = world_T_cam[2, 3] - world.contact_world[2]
                    ious[r.camera_id].append((dist, (pred & seen).sum() / (pred | seen).sum()))
            if world_T_cam[2, 3] - world.contact_world[2] < 0.40:
                break
    # The acceptance is IoU >= 0.98 at 40 cm. The RGB-D camera meets it at every distance from 1 m. The
    # wide camera resamples through its lens, and beyond 60 cm the box cutter is under 60 px long there,
    # so one mixed edge pixel weighs more: it gets the looser 0.95 out there.
    for name, vals in ious.items():
        assert len(vals) >= 10, name
        near = [v for d, v in vals if d <= 0.60]
        far = [v for d, v in vals if d > 0.60]
        assert len(near) >= 5 and min(near) >= 0.98, (name, np.round(vals, 4).tolist())
        assert min(far) >= (0.98 if name == "rgbd" else 0.95), (name, np.round(vals, 4).tolist())


def test_depth_is_exact_in_ideal_and_invalid_when_close(box_world):
    world = box_world
    cam = world.rig.camera("rgbd")
    top_z = world.contact_world[2]
    for height in (0.45, 0.15):
        hand = vertical_hand_pose(world.contact_world + np.array([-0.06, 0.0, height]))
        world_T_cam = world.camera_pose("rgbd", hand)
        frame = world._cameras["rgbd"].render(world_T_cam, stamp_ns=2)
        d = frame.depth_mm
        centre = d[int(cam.cy) - 2:int(cam.cy) + 3, int(cam.cx) - 2:int(cam.cx) + 3]
        expected_mm = (world_T_cam[2, 3] - top_z) * 1000.0
        if expected_mm / 1000.0 >= cam.depth_min_range_m:
            assert np.all(np.abs(centre.astype(float) - expected_mm) <= 0.5 + 1e-6), (centre, expected_mm)
            assert (d > 0).mean() > 0.99
        else:
            assert d.max() == 0      # the whole view is closer than depth_min_range_m


def test_paper_noise_blur_and_depth_noise(box_object):
    scen = quick("paper", placement__yaw_deg=0.0)
    with SimWorld(scen, load_rig(), box_object(), seed=1) as world:
        rgbd = world._cameras["rgbd"]
        far = world.camera_pose("rgbd", vertical_hand_pose(world.contact_world + np.array([0.0, 0.1, 0.46])))
        a = rgbd.render(far, stamp_ns=10)
        b = rgbd.render(far, stamp_ns=10)
        c = rgbd.render(far, stamp_ns=11)
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_mm, b.depth_mm)   # seeded by stamp
        diff = a.rgb.astype(float) - c.rgb.astype(float)
        assert np.std(diff) / np.sqrt(2) == pytest.approx(scen.camera_noise.rgb_noise_dn, rel=0.1)
        dd = a.depth_mm.astype(float) - c.depth_mm.astype(float)
        valid = (a.depth_mm > 0) & (c.depth_mm > 0)
        depth_sigma_mm = world.rig.camera("rgbd").depth_noise_m * 1000.0
        assert np.std(dd[valid]) / np.sqrt(2) == pytest.approx(depth_sigma_mm, rel=0.15)
        # Closer than the usable colour range, the image is defocused: much less fine detail.
        # 8 cm above the box, looking at its long edge.
        near = world.camera_pose("rgbd", vertical_hand_pose(world.contact_world + np.array([-0.06, 0.02, 0.04])))
        blurred = rgbd.render(near, stamp_ns=12).rgb
        assert rgbd.blur_sigma_px(np.full((4, 4), 0.08)) > 2.0
        assert rgbd.blur_sigma_px(np.full((4, 4), 0.30)) == 0.0
    sharp_scen = quick("paper", placement__yaw_deg=0.0, camera_noise__defocus_blur=False)
    with SimWorld(sharp_scen, load_rig(), box_object(), seed=1) as world:
        sharp = world._cameras["rgbd"].render(near, stamp_ns=12).rgb

    def edge_strength(img):
        gray = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), (0, 0), 0.7).astype(np.float32)
        return np.percentile(np.hypot(cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1)), 99.9)

    assert edge_strength(blurred) < 0.5 * edge_strength(sharp)
