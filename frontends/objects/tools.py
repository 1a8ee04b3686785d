"""Procedural hand tools shaped after the paper's objects: box cutter, folding knife, glue gun.

Every builder takes ``relief`` (add the sub-millimetre texture a GelSight resolves) and ``fine`` (sample
finely where the sensor touches; coarse for the camera's visual mesh) and returns a mesh in metres, in
the object frame: z up, z = 0 on the table, origin at the bounding box's xy centre. Dimensions are in mm.
Relief heights are peak-to-valley and stay within 0.05–0.5 mm; the contacts in ``configs/objects/``
point at the patches built below.
"""

from __future__ import annotations

import numpy as np
import trimesh

from vtloc.frontends.objects.relief import (
    MM,
    axis_samples,
    box_mask,
    combine,
    crowned,
    disc_mask,
    heightfield_solid,
    random_texture,
    revolved_solid,
    ridges,
    rounded_end_width,
    sawtooth_teeth,
    smoothstep,
)

FINE_STEP_MM = 0.12    # fine sampling on touchable patches: ≈4 GelSight pixels, below the gel's blur
COARSE_STEP_MM = 1.0

# ---------------------------------------------------------------------------------------------------
# Box cutter: 130 × 24 × 14.2 mm. A ridged slider (textured), a 38 mm rack of teeth with a 1.5 mm
# period (repetitive), a single rib on the blade holder (ridge), and a plain rear handle (flat).

CUTTER_SLIDER = (-25.0, -9.0, -4.5, 4.5)     # x0, x1, y0, y1 of the slider pad
CUTTER_SLIDER_RISE = 1.2                      # gross shape: stays in the visual mesh
CUTTER_SLIDER_RIDGES = (1.0, 0.3)             # period, depth
CUTTER_TEETH = (-2.0, 36.0, -2.5, 2.5)
CUTTER_TEETH_PERIOD, CUTTER_TEETH_DEPTH = 1.5, 0.4
CUTTER_RIB_X, CUTTER_RIB_HEIGHT = 46.0, 0.35


def _cutter_half_width(x):
    rear = rounded_end_width(x, -65.0, 1e9, 12.0, 6.0)            # rounded rear end
    nose = 12.0 - 7.0 * smoothstep(50.0, 65.0, x)                  # tapering blade holder
    return np.maximum(np.minimum(rear, nose), 1.0)


def _cutter_height(relief: bool):
    def height(X, Y):
        top = 13.0 - 6.0 * smoothstep(50.0, 65.0, X)
        z = crowned(Y, _cutter_half_width(X), top, 8.0 - 3.0 * smoothstep(50.0, 65.0, X), 6.0)
        x0, x1, y0, y1 = CUTTER_SLIDER
        z = z + CUTTER_SLIDER_RISE * box_mask(X, Y, x0, x1, y0, y1, ramp=0.6)
        if relief:
            period, depth = CUTTER_SLIDER_RIDGES
            # cut into the pad, so relief never changes the bounding box
            band = box_mask(X, Y, x0 + 1.0, x1 - 1.0, y0 + 0.5, y1 - 0.5, 0.3)
            z = z - (depth - ridges(X - x0, period, depth)) * band
            tx0, tx1, ty0, ty1 = CUTTER_TEETH
            teeth = sawtooth_teeth(X - tx0, CUTTER_TEETH_PERIOD, CUTTER_TEETH_DEPTH) - CUTTER_TEETH_DEPTH
            z = z + teeth * box_mask(X, Y, tx0, tx1, ty0, ty1, ramp=0.15)
            z = z + CUTTER_RIB_HEIGHT * box_mask(X, Y, CUTTER_RIB_X - 0.4, CUTTER_RIB_X + 0.4, -5.5, 5.5, 0.4)
        return z

    return height


def build_box_cutter(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    step = FINE_STEP_MM if fine else 0.5
    x0, x1, _, _ = CUTTER_SLIDER
    bands = ((x0 - 1, x1 + 1, step),)
    if fine:
        bands += ((CUTTER_TEETH[0] - 0.5, CUTTER_TEETH[1] + 0.5, step),
                  (CUTTER_RIB_X - 1.0, CUTTER_RIB_X + 1.0, step))
    xs = axis_samples(-65.0, 65.0, COARSE_STEP_MM, bands)
    ys = axis_samples(-12.0, 12.0, 0.5, ((-5.0, 5.0, step),))
    hw = _cutter_half_width(xs)
    return heightfield_solid(xs, ys, _cutter_height(relief), t_lo=-hw, t_hi=hw)


# ---------------------------------------------------------------------------------------------------
# Folding knife (closed): 110 × 22 × 12 mm. A textured grip scale (textured), a flush slotted pivot
# screw (textured), a scored line along the front scale (ridge), and a plain rear end (flat). Relief is
# cut into the top, so it never changes the bounding box.

KNIFE_GRIP = (-30.0, -8.0, -6.0, 6.0)
KNIFE_GRIP_DEPTH = 0.2
KNIFE_LINE = (2.0, 30.0, 0.0)                 # x0, x1, y of the scored line
KNIFE_LINE_DEPTH = 0.3
KNIFE_PIVOT = (43.0, 0.0, 3.5)                # centre x, y and radius of the screw head
KNIFE_RING_DEPTH, KNIFE_SLOT_DEPTH = 0.2, 0.25


def _knife_height(relief: bool):
    def height(X, Y):
        z = crowned(Y, rounded_end_width(X, -55.0, 55.0, 11.0, 6.0), 12.0, 8.0, 7.0)
        if relief:
            gx0, gx1, gy0, gy1 = KNIFE_GRIP
            z = z - random_texture(X, Y, KNIFE_GRIP_DEPTH, seed=7) * box_mask(X, Y, gx0, gx1, gy0, gy1, 1.0)
            lx0, lx1, ly = KNIFE_LINE
            z = z - KNIFE_LINE_DEPTH * box_mask(X, Y, lx0, lx1, ly - 0.4, ly + 0.4, 0.4)
            cx, cy, r = KNIFE_PIVOT
            u, v = X - cx, Y - cy
            slot = np.maximum(box_mask(u, v, -2.3, 2.3, -0.3, 0.3, 0.15), box_mask(u, v, -0.3, 0.3, -2.3, 2.3, 0.15))
            ring = disc_mask(X, Y, cx, cy, r + 0.2, 0.15) - disc_mask(X, Y, cx, cy, r - 0.2, 0.15)
            z = z - KNIFE_SLOT_DEPTH * slot * disc_mask(X, Y, cx, cy, r, 0.2) - KNIFE_RING_DEPTH * ring
        return z

    return height


def build_folding_knife(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    bands = ()
    if fine:
        bands = ((KNIFE_GRIP[0] - 1, KNIFE_GRIP[1] + 1, FINE_STEP_MM),
                 (KNIFE_LINE[0] - 0.5, KNIFE_LINE[1] + 0.5, 0.3),   # the line runs along x: coarse along it
                 (KNIFE_PIVOT[0] - 4, KNIFE_PIVOT[0] + 4, FINE_STEP_MM))
    xs = axis_samples(-55.0, 55.0, COARSE_STEP_MM, bands)
    ys = axis_samples(-11.0, 11.0, 0.5, ((-6.5, 6.5, FINE_STEP_MM),) if fine else ())
    hw = np.maximum(rounded_end_width(xs, -55.0, 55.0, 11.0, 6.0), 1.0)
    return heightfield_solid(xs, ys, _knife_height(relief), t_lo=-hw, t_hi=hw)


# ---------------------------------------------------------------------------------------------------
# Glue gun, lying on its side: 152 × 106 × 34 mm. Barrel along x, handle toward -y, a trigger and a
# nozzle; built around the barrel, then shifted by GUN_CENTRE_SHIFT_MM. Its flat flanks are featureless
# on purpose (flat contacts); a ridged rocker switch on the handle is the one textured patch.

GUN_SWITCH = (-51.0, -43.0, -17.0, -7.0)      # x0, x1, y0, y1 on the handle's flat flank
GUN_SWITCH_RISE, GUN_SWITCH_RIDGES = 0.35, (0.8, 0.12)
GUN_HANDLE_X, GUN_HANDLE_HALF = -47.0, 15.0
GUN_CENTRE_SHIFT_MM = (4.0, 17.0)   # moves the bounding box's xy centre to the origin (obj frame)


def _gun_handle_height(relief: bool):
    def height(X, Y):
        z = crowned(X - GUN_HANDLE_X, GUN_HANDLE_HALF, 30.0, 18.0, 9.0)
        if relief:
            x0, x1, y0, y1 = GUN_SWITCH
            bump = GUN_SWITCH_RISE + ridges(Y - y0, *GUN_SWITCH_RIDGES) * box_mask(X, Y, x0 + 0.8, x1 - 0.8,
                                                                                     y0 + 0.8, y1 - 0.8, 0.3)
            z = z + bump * box_mask(X, Y, x0, x1, y0, y1, 0.3)
        return z

    return height


def build_glue_gun(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    step = FINE_STEP_MM if fine else 1.0
    # barrel: x ∈ [-80, 50], y ∈ [0, 36]
    bx = axis_samples(-80.0, 50.0, 2.0 if fine else 4.0)
    by = axis_samples(0.0, 36.0, 1.0 if fine else 3.0)
    bhw = np.maximum(rounded_end_width(bx, -80.0, 50.0, 18.0, 8.0), 1.0)
    barrel = heightfield_solid(bx, by, lambda X, Y: crowned(Y - 18.0, 18.0, 34.0, 20.0, 12.0),
                               t_lo=18.0 - bhw, t_hi=18.0 + bhw)
    # handle: s runs along y from its rounded foot into the barrel
    x0, x1, y0, y1 = GUN_SWITCH
    hy = axis_samples(-70.0, 6.0, 1.0 if fine else 3.0, ((y0 - 1, y1 + 1, step),) if relief else ())
    hx = axis_samples(GUN_HANDLE_X - GUN_HANDLE_HALF, GUN_HANDLE_X + GUN_HANDLE_HALF, 1.0 if fine else 3.0,
                      ((x0 - 1, x1 + 1, step),) if relief else ())
    hhw = np.maximum(rounded_end_width(hy, -70.0, 1e9, GUN_HANDLE_HALF, 8.0), 1.0)
    handle = heightfield_solid(hy, hx, _gun_handle_height(relief), t_lo=GUN_HANDLE_X - hhw,
                               t_hi=GUN_HANDLE_X + hhw, transpose=True)
    # trigger: a lower, plain lever in front of the handle
    ty = axis_samples(-30.0, 2.0, 1.0 if fine else 4.0)
    thw = np.maximum(rounded_end_width(ty, -30.0, 1e9, 5.0, 4.0), 0.5)
    trigger = heightfield_solid(ty, np.linspace(-5.0, 5.0, 6), lambda X, Y: np.full_like(X, 14.0),
                                t_lo=-23.0 - thw, t_hi=-23.0 + thw, transpose=True)
    # nozzle: a cone on the barrel axis
    nx = np.linspace(48.0, 72.0, 13)
    nozzle = revolved_solid(nx, 32 if fine else 16, lambda X, T: 7.0 - 5.0 * (X - 48.0) / 24.0, axis_z=17.0)
    nozzle.apply_translation([0.0, 18.0 * MM, 0.0])
    gun = combine(barrel, handle, trigger, nozzle)
    gun.apply_translation(np.array([*GUN_CENTRE_SHIFT_MM, 0.0]) * MM)
    return gun
