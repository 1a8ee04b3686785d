"""An object's symmetry group, its default contact patch and its edge mesh, from the mesh alone."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.objects.contact import check_workspace, choose_contact
from vtloc.frontends.objects.simplify import simplified_for_edges, surface_deviation_m
from vtloc.frontends.objects.symmetry import SymmetryGroup, axis_rotation, check_declared, detect, parse


def _on_table(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])
    return mesh


def _notched_box() -> trimesh.Trimesh:
    """A 60×40×30 mm box with a 15 mm block on one corner of its top: no turn or mirror maps it onto itself."""
    box = trimesh.creation.box(extents=[0.06, 0.04, 0.03])
    block = trimesh.creation.box(extents=[0.015, 0.015, 0.015])
    block.apply_translation([0.0225, 0.0125, 0.0225])
    return _on_table(trimesh.util.concatenate([box, block]))


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_detect_names_the_turns_and_mirrors_a_mesh_has():
    plain = detect(_on_table(trimesh.creation.box(extents=[0.06, 0.04, 0.03])))
    assert plain.name == "c2_x+c2_y+c2_z+mirror_yz+mirror_xz+mirror_xy"
    assert len(plain.rotations) == 4 and plain.continuous_axis is None
    cube = detect(_on_table(trimesh.creation.box(extents=[0.03, 0.03, 0.03])))
    assert cube.name.startswith("c4_x+c4_y+c4_z") and len(cube.rotations) == 24
    can = detect(_on_table(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=96)))
    assert can.continuous_axis == 2 and "cinf_z" in can.name and "c2_x" in can.name
    assert detect(_notched_box()).trivial


def test_scores_are_taken_to_the_nearest_equivalent_pose():
    box = SymmetryGroup.from_name("c2_x+c2_y+c2_z", centre_m=[0.0, 0.0, 0.015])
    truth = np.eye(4)
    truth[:3, 3] = [0.4, 0.1, 0.0]
    est = truth.copy()
    est[:3, :3] = axis_rotation(2, np.pi + np.radians(2.0))        # half a turn and 2° off
    est[:3, 3] += [0.001, 0.0, 0.0]
    eq = box.equivalent(truth, est)
    assert _angle_deg(eq[:3, :3].T @ est[:3, :3]) == pytest.approx(2.0, abs=1e-6)
    assert np.linalg.norm(eq[:3, 3] - est[:3, 3]) == pytest.approx(0.001, abs=1e-9)   # turned about the centre
    # a can's turn about its axis costs nothing, a tilt still does
    can = SymmetryGroup.from_name("cinf_z", centre_m=[0.0, 0.0, 0.05])
    est[:3, :3] = axis_rotation(2, 1.234) @ axis_rotation(0, np.radians(3.0))
    eq = can.equivalent(truth, est)
    assert _angle_deg(eq[:3, :3].T @ est[:3, :3]) == pytest.approx(3.0, abs=1e-6)
    # no symmetry: the truth itself
    assert np.array_equal(SymmetryGroup.from_name("none").equivalent(truth, est), truth)


def test_symmetry_names_are_checked():
    assert parse("cinf_z+c2_x+mirror_xy") == [("c", 0, 2), ("c", 2, 0), ("mirror", 0, 2)]
    for bad, part in (("c1_z", "order 1"), ("c4_w", "'c4_w'"), ("round", "'round'")):
        with pytest.raises(ValueError, match=part):
            parse(bad)
    with pytest.raises(ValueError, match="two axes"):
        SymmetryGroup.from_name("cinf_z+cinf_x")


def test_a_declared_symmetry_the_mesh_lacks_is_named():
    problems = check_declared("c4_z+c2_x", _notched_box(), "notched")
    assert len(problems) == 2
    assert all("'notched'" in p for p in problems)
    assert "c4_z" in problems[0] and "c2_x" in problems[1]
    assert check_declared("c2_z", _on_table(trimesh.creation.box(extents=[0.06, 0.04, 0.03])), "box") == []


def test_the_default_contact_is_a_patch_on_top_the_gel_can_reach():
    box = _on_table(trimesh.creation.box(extents=[0.06, 0.04, 0.03]))
    point, normal = choose_contact(box, "box")
    assert point[2] == pytest.approx(0.03, abs=1e-6)
    assert np.linalg.norm(point[:2]) < 2e-3 and normal == pytest.approx([0, 0, 1], abs=1e-6)


def test_a_mesh_with_nothing_facing_up_or_too_large_is_refused_naming_it():
    roof = trimesh.Trimesh([[0, 0, 0.01], [0.05, 0, 0.01], [0, 0.05, 0.01]], [[0, 2, 1]])   # faces down
    assert roof.face_normals[0][2] < 0
    with pytest.raises(MeshError, match=r"object 'roof': no face of its mesh can be reached from above"):
        choose_contact(roof, "roof")
    with pytest.raises(MeshError, match=r"object 'hall': its mesh is \[3\.0, 1\.0, 1\.0\] m.*along x"):
        check_workspace(trimesh.creation.box(extents=[3.0, 1.0, 1.0]), "hall")
    with pytest.raises(MeshError, match=r"object 'crate'.*workspace"):
        check_workspace(trimesh.creation.box(extents=[0.3, 0.2, 0.2]), "crate", workspace_m=[0.5, 0.5, 0.1])
    check_workspace(trimesh.creation.box(extents=[0.3, 0.2, 0.2]), "crate", workspace_m=[0.5, 0.5, 0.5])


def test_a_dense_noisy_scan_is_simplified_within_its_noise():
    pytest.importorskip("fast_simplification")
    rng = np.random.default_rng(0)
    scan = trimesh.creation.icosphere(subdivisions=5, radius=0.04)       # 20480 faces
    scan.vertices += rng.normal(0.0, 0.05e-3, scan.vertices.shape)
    simple = simplified_for_edges(scan)
    assert simple is not None and len(simple.faces) <= 8000
    assert surface_deviation_m(scan, simple) <= max(0.3e-3, 0.004 * 0.08)
    # a small mesh is left as it is
    assert simplified_for_edges(trimesh.creation.box(extents=[0.05, 0.04, 0.03])) is None
