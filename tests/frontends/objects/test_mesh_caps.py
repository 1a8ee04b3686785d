"""Mesh input checks: non-finite vertices are refused (not silently dropped with their faces), and a mesh
over the face cap is decimated with a warning, keeping its shape."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.objects.mesh_io import load_mesh

pytestmark = pytest.mark.reliability


def test_a_nan_vertex_is_refused_naming_the_file(tmp_path):
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    vertices = box.vertices.copy()
    vertices[3] = np.nan
    path = tmp_path / "nan.ply"
    trimesh.Trimesh(vertices, box.faces, process=False).export(path)
    with pytest.raises(MeshError, match=r"nan\.ply: 1 of 8 vertices have non-finite coordinates"):
        load_mesh(path)


def test_a_mesh_over_the_face_cap_is_decimated_with_a_warning(tmp_path, caplog, monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.03)          # 20,480 faces
    path = tmp_path / "dense.stl"
    sphere.export(path)
    with caplog.at_level(logging.WARNING, logger="vtloc.frontends.objects.mesh_io"):
        mesh = load_mesh(path, max_faces=2000)
    assert 500 < len(mesh.faces) <= 2000 and "decimated" in caplog.text and "dense.stl" in caplog.text
    assert np.allclose(mesh.extents, sphere.extents, rtol=0.02)              # the shape is kept
    monkeypatch.setenv("VTLOC_MAX_MESH_FACES", "1000")                       # the cap is configurable
    assert len(load_mesh(path).faces) <= 1000
    monkeypatch.setenv("VTLOC_MAX_MESH_FACES", "lots")
    with pytest.raises(MeshError, match="VTLOC_MAX_MESH_FACES"):
        load_mesh(path)


def test_decimation_keeps_the_surface_closed_enough_to_render():
    from vtloc.frontends.objects.mesh_io import decimate

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    small = decimate(sphere, 800)
    assert len(small.faces) <= 800
    radii = np.linalg.norm(small.vertices, axis=1)
    assert np.all(np.abs(radii - 0.05) < 0.005)                               # vertices stay on the sphere
