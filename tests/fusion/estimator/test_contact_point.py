"""The predicted contact point: the gel axis cast onto the mesh (fusion.contact_point)."""

import numpy as np
import trimesh
from trimesh import intersections, triangles

from vtloc.fusion.estimator.contact_point import first_hit, predicted_contact_obj


def _brute_force(mesh, origin, direction):
    """Every triangle's plane met by the line, kept when the point is inside it and ahead (trimesh)."""
    tris, n = mesh.triangles, len(mesh.triangles)
    loc, valid = intersections.planes_lines(tris[:, 0], mesh.face_normals, np.repeat(origin[None], n, 0),
                                            np.repeat(direction[None], n, 0))
    bary = triangles.points_to_barycentric(tris[valid], loc)
    hits = loc[np.all((bary > -1e-9) & (bary < 1 + 1e-9), axis=1)]
    hits = hits[(hits - origin) @ direction > 0]
    return hits[np.argmin((hits - origin) @ direction)] if len(hits) else None


def test_first_hit_matches_trimesh_on_random_rays():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    mesh = trimesh.util.concatenate([mesh, trimesh.creation.box((0.1, 0.1, 0.01)).apply_translation((0, 0, -0.05))])
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(200):
        origin = rng.uniform(-0.08, 0.08, 3) + np.array([0.0, 0.0, 0.15])
        direction = np.array([*rng.uniform(-0.4, 0.4, 2), -1.0])
        direction /= np.linalg.norm(direction)
        ours = first_hit(mesh, origin, direction)
        ref = _brute_force(mesh, origin, direction)
        if ref is None:
            assert ours is None
            continue
        hits += 1
        np.testing.assert_allclose(ours, ref, atol=1e-9)
    assert hits > 40      # a fair share of the rays meet the sphere or the slab: the comparison is not vacuous


def test_ray_behind_or_beside_the_mesh_misses():
    mesh = trimesh.creation.box((0.02, 0.02, 0.02))
    assert first_hit(mesh, np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 1.0])) is None   # pointing away
    assert first_hit(mesh, np.array([0.05, 0.0, 0.1]), np.array([0.0, 0.0, -1.0])) is None  # beside it


def test_predicted_contact_is_where_the_gel_axis_meets_the_top():
    mesh = trimesh.creation.box((0.04, 0.04, 0.02))       # top face at z = 0.01
    world_T_obj = np.eye(4)
    world_T_obj[:3, 3] = [0.3, -0.1, 0.0]
    world_T_gel = np.diag([1.0, -1.0, -1.0, 1.0])          # looking straight down
    world_T_gel[:3, 3] = [0.305, -0.095, 0.2]
    np.testing.assert_allclose(predicted_contact_obj(mesh, world_T_obj, world_T_gel), [0.005, 0.005, 0.01],
                               atol=1e-12)
