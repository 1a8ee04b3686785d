"""Geometry of the procedural object library: sizes, closedness, contacts, and the bolt's thread pitch."""

from __future__ import annotations

import numpy as np
import pytest

from vtloc.frontends.core.poses import inverse, look_at
from vtloc.frontends.objects.library import BUILDERS, list_objects, load_object, surface_hit

PROCEDURAL = sorted(BUILDERS)


def test_every_procedural_object_is_configured():
    assert set(PROCEDURAL) <= set(list_objects())
    for name in PROCEDURAL:
        cfg = load_object(name).config
        assert cfg.source == f"procedural:{name}"
        assert cfg.description
        assert len(cfg.contacts) >= 1
        assert cfg.contacts[0].point_m == cfg.contact_point_m   # the default contact is the first


@pytest.mark.parametrize("name", PROCEDURAL)
def test_bbox_matches_config_and_meshes_are_closed(name):
    model = load_object(name)
    expected = np.asarray(model.config.bbox_m)
    for mesh in (model.mesh, model.visual_mesh):
        np.testing.assert_allclose(mesh.extents, expected, rtol=0.01)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0
    lo, hi = model.mesh.bounds
    assert abs(lo[2]) < 1e-6, "the object rests on the table at z = 0"
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=0.02 * np.max(expected))
    assert len(model.mesh.faces) <= 150_000
    assert len(model.visual_mesh.faces) < len(model.mesh.faces) / 2


@pytest.mark.parametrize("name", PROCEDURAL)
def test_contacts_lie_on_the_surface(name):
    """Each contact is on the relief-free surface with its outward normal, and reachable from outside."""
    cfg = load_object(name).config
    plain = load_object(name, relief=False).mesh
    contacts = [(cfg.contact_point_m, cfg.contact_normal)] + [(c.point_m, c.normal) for c in cfg.contacts]
    for point, normal in contacts:
        p, n = np.asarray(point), np.asarray(normal)
        hit = surface_hit(plain, p + 0.02 * n, -n)   # a ray from 2 cm outside along the normal
        assert hit is not None
        hit_point, face_normal = hit
        assert np.linalg.norm(hit_point - p) < 1e-5      # 10 µm: first hit, so nothing covers it
        assert np.dot(face_normal, n) > np.cos(np.radians(5.0))


def _periodogram_peak(x_mm: np.ndarray, profile: np.ndarray, periods: np.ndarray) -> float:
    """The period with the most power in a finely scanned DFT (resolves far below the 1/length bin)."""
    p = profile - profile.mean()
    power = [abs(np.sum(p * np.exp(-2j * np.pi * x_mm / T))) for T in periods]
    return float(periods[int(np.argmax(power))])


def _top_height_field(mesh, x_lo_mm: float, x_hi_mm: float, pixmm: float = 0.02, rows: int = 9):
    """Height (mm) of the mesh top over x (columns) and y (rows, centred on y = 0, row index growing
    toward -y), rendered orthographically from above."""
    from vtloc.frontends.core.render import orthographic_depth

    cx = (x_lo_mm + x_hi_mm) / 2 * 1e-3
    width = round((x_hi_mm - x_lo_mm) / pixmm)
    world_T_cam = look_at([cx, 0.0, 0.05], [cx, 0.0, 0.0], up=(0.0, 1.0, 0.0))  # image u along +x, v along -y
    depth = orthographic_depth(mesh, inverse(world_T_cam), width, rows, pixmm)
    x_mm = cx * 1e3 + (np.arange(width) - (width - 1) / 2) * pixmm
    return x_mm, (0.05 - depth.astype(np.float64)) * 1e3


def _side_on_profile(mesh, x_lo_mm: float, x_hi_mm: float, pixmm: float = 0.02):
    """Height of the mesh top along the x axis at y = 0."""
    x_mm, height = _top_height_field(mesh, x_lo_mm, x_hi_mm, pixmm)
    return x_mm, height[height.shape[0] // 2]


def test_bolt_thread_pitch_from_rendered_height_field():
    """The M6 bolt's thread pitch (the paper's Fig. 2) measured from a side-on height field is 1.00 ± 0.02 mm."""
    bolt = load_object("m6_bolt")
    x_mm, height_mm = _side_on_profile(bolt.mesh, -5.5, 9.5)   # clear of the head and the tip chamfer
    assert height_mm.min() > 7.3 and height_mm.max() < 8.05      # between the root and the crest
    assert np.ptp(height_mm) > 0.4                               # the thread is really there
    pitch = _periodogram_peak(x_mm, height_mm, np.arange(0.80, 1.25, 0.001))
    assert abs(pitch - 1.00) <= 0.02, pitch

    # crests found independently: their mean spacing agrees
    crest = height_mm > height_mm.max() - 0.05
    starts = np.flatnonzero(crest[1:] & ~crest[:-1]) + 1
    ends = np.flatnonzero(~crest[1:] & crest[:-1])
    ends = ends[ends > starts[0]]
    centres = np.array([(x_mm[s] + x_mm[e]) / 2 for s, e in zip(starts, ends)])
    spacing = np.polyfit(np.arange(len(centres)), centres, 1)[0]
    assert len(centres) >= 13 and abs(spacing - 1.00) <= 0.02, spacing

    # the relief-free bolt has no period there: the measurement can fail
    plain = load_object("m6_bolt", relief=False)
    _, flat_mm = _side_on_profile(plain.mesh, -5.5, 9.5)
    assert np.ptp(flat_mm) < 0.02


def test_bolt_thread_is_right_handed():
    """Seen from above with the axis along +x, a right-hand thread's crests lean: at y > 0 they sit at
    smaller x. At y = ±1 mm on a 3 mm crest radius the shift is 2·asin(1/3)/2π · pitch ≈ 0.108 mm."""
    x_mm, height = _top_height_field(load_object("m6_bolt").mesh, -5.5, 9.5, rows=101)
    at_plus_y, at_minus_y = height[0], height[100]      # rows grow toward -y
    phase = [np.angle(np.sum((row - row.mean()) * np.exp(-2j * np.pi * x_mm))) for row in (at_plus_y, at_minus_y)]
    # a profile cos(2π(x - x0)) has DFT phase -2π·x0 at 1 cycle/mm
    shift_mm = -np.angle(np.exp(1j * (phase[0] - phase[1]))) / (2 * np.pi)   # crest x at +1 mm minus at -1 mm
    assert shift_mm == pytest.approx(-2 * np.arcsin(1 / 3) / (2 * np.pi), abs=0.03)


def test_box_cutter_teeth_period():
    """The repetitive patch's period is what its contact config states (the tactile candidates rely on it)."""
    model = load_object("box_cutter")
    teeth = model.config.contact("teeth")
    x_mm, height_mm = _side_on_profile(model.mesh, 2.0, 38.0, pixmm=0.03)
    period = _periodogram_peak(x_mm, height_mm, np.arange(1.0, 2.0, 0.002))
    assert abs(period - teeth.period_mm) <= 0.02
