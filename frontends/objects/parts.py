"""Procedural small parts shaped after the paper's objects: circuit board, metal pin, M6×18 bolt.

Same contract as ``tools``: ``relief`` adds the texture a GelSight resolves, ``fine`` samples
finely where it touches; meshes are in metres, z up, z = 0 on the table, origin at the bounding box's
xy centre. Dimensions here are in mm.
The pin and the bolt lie on the table with their axis along x: the pin on its head, the bolt on a
flat of its hex head, so the threaded shank is seen side-on from above.
"""

from __future__ import annotations

import numpy as np
import trimesh

from vtloc.frontends.objects.relief import (
    MM,
    axis_samples,
    box_mask,
    disc_mask,
    heightfield_solid,
    revolved_solid,
    smoothstep,
    trapezoid_wave,
)

# ---------------------------------------------------------------------------------------------------
# Circuit board: 38 × 38 mm, 1.6 mm thick. A QFP chip and a small chip (gross shape), a field of SMD
# pads and traces (textured), a row of 1.27 mm edge fingers (repetitive), one long trace (ridge) and a
# bare corner (flat).

BOARD_HALF, BOARD_THICKNESS = 19.0, 1.6
BOARD_STEP_MM = 0.15
QFP_BODY = (0.5, 9.5, 0.5, 9.5)             # x0, x1, y0, y1
QFP_HEIGHT = 1.4
QFP_PINS, QFP_PITCH, QFP_PIN_W, QFP_PIN_L, QFP_PIN_H = 12, 0.65, 0.3, 1.0, 0.25
SMALL_CHIP = (12.5, 16.0, 4.0, 7.5)
SMALL_CHIP_HEIGHT = 1.0
PAD_FIELD = (-17.0, -3.0, 2.0, 17.0)
PAD_HEIGHT = 0.07
TRACE_X, TRACE_Y, TRACE_W, TRACE_H = -1.5, (-14.0, 17.0), 0.5, 0.08
FINGERS_Y, FINGERS_PITCH, FINGERS_W, FINGERS_H = (-18.5, -15.5), 1.27, 0.7, 0.08


def _pad_rectangles(seed: int = 3):
    """A fixed, irregular set of SMD pads (0402 to SOIC sizes) inside the pad field."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = PAD_FIELD
    pads = []
    while len(pads) < 40:
        w, h = rng.choice([0.5, 0.8, 1.2, 1.6]), rng.choice([0.5, 0.6, 0.9, 1.5])
        if rng.random() < 0.5:
            w, h = h, w
        cx, cy = rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1)
        box = (cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2)
        if all(box[1] + 0.3 < p[0] or p[1] + 0.3 < box[0] or box[3] + 0.3 < p[2] or p[3] + 0.3 < box[2]
               for p in pads):
            pads.append(box)
    return pads


def _board_height(relief: bool):
    pads = _pad_rectangles()

    def height(X, Y):
        z = np.full(X.shape, BOARD_THICKNESS)
        # chips: gross geometry, kept in the visual mesh
        z = z + QFP_HEIGHT * box_mask(X, Y, *QFP_BODY, ramp=0.3)
        z = z + SMALL_CHIP_HEIGHT * box_mask(X, Y, *SMALL_CHIP, ramp=0.3)
        if not relief:
            return z
        extra = np.zeros(X.shape)
        bx0, bx1, by0, by1 = QFP_BODY
        centres = (bx0 + bx1) / 2 + QFP_PITCH * (np.arange(QFP_PINS) - (QFP_PINS - 1) / 2)
        for c in centres:  # gull-wing pins on all four sides
            hw = QFP_PIN_W / 2
            for box in ((c - hw, c + hw, by1, by1 + QFP_PIN_L), (c - hw, c + hw, by0 - QFP_PIN_L, by0),
                        (bx1, bx1 + QFP_PIN_L, c - hw, c + hw), (bx0 - QFP_PIN_L, bx0, c - hw, c + hw)):
                extra = np.maximum(extra, QFP_PIN_H * box_mask(X, Y, *box, ramp=0.15))
        for box in pads:
            extra = np.maximum(extra, PAD_HEIGHT * box_mask(X, Y, *box, ramp=0.15))
        extra = np.maximum(extra, TRACE_H * box_mask(X, Y, TRACE_X - TRACE_W / 2, TRACE_X + TRACE_W / 2,
                                                     *TRACE_Y, ramp=0.15))
        fy0, fy1 = FINGERS_Y
        for c in np.arange(-17.0, 17.01, FINGERS_PITCH):
            extra = np.maximum(extra, FINGERS_H * box_mask(X, Y, c - FINGERS_W / 2, c + FINGERS_W / 2,
                                                           fy0, fy1, ramp=0.15))
        # a pin-1 dimple on the QFP top
        return z + extra - 0.1 * disc_mask(X, Y, bx0 + 1.0, by1 - 1.0, 0.5, 0.15)

    return height


def build_circuit_board(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    step = BOARD_STEP_MM if fine else 0.5
    s = axis_samples(-BOARD_HALF, BOARD_HALF, step)
    return heightfield_solid(s, s, _board_height(relief))


# ---------------------------------------------------------------------------------------------------
# Metal pin: 100 mm long, a 8.5 mm head (its thickest part), a 5 mm shank with a 20 mm diamond-knurled
# grip band (repetitive), a retaining groove (ridge), plain shank elsewhere (featureless) and a chamfered tip.

PIN_X = (-50.0, 50.0)
PIN_HEAD_R, PIN_HEAD_LEN = 4.25, 3.5
PIN_SHANK_R = 2.5
PIN_KNURL = (-42.0, -22.0)
PIN_KNURL_DEPTH, PIN_KNURL_COUNT, PIN_KNURL_PITCH = 0.15, 16, 1.0
PIN_GROOVE = (38.0, 39.2)
PIN_GROOVE_DEPTH = 0.4


def _tri(u):
    """A 0..1 triangle wave of period 1."""
    return 1.0 - 2.0 * np.abs(np.mod(u, 1.0) - 0.5)


def _pin_radius(relief: bool):
    x0, x1 = PIN_X
    head_end = x0 + PIN_HEAD_LEN

    def radius(X, TH):
        chamfer = 0.6
        head = np.minimum(PIN_HEAD_R - chamfer + np.minimum(X - x0, head_end - X), PIN_HEAD_R)
        r = np.where(X <= head_end, np.maximum(head, PIN_SHANK_R), PIN_SHANK_R)
        r = np.minimum(r, 1.6 + (x1 - X))                          # chamfered tip
        if relief:
            k0, k1 = PIN_KNURL
            turns = PIN_KNURL_COUNT * TH / (2 * np.pi)
            knurl = np.minimum(_tri(turns + X / PIN_KNURL_PITCH), _tri(turns - X / PIN_KNURL_PITCH))
            band = smoothstep(k0, k0 + 0.3, X) * smoothstep(k1, k1 - 0.3, X)
            r = r - PIN_KNURL_DEPTH * (1.0 - knurl) * band
            g0, g1 = PIN_GROOVE
            r = r - PIN_GROOVE_DEPTH * smoothstep(g0 - 0.1, g0 + 0.1, X) * smoothstep(g1 + 0.1, g1 - 0.1, X)
        return r

    return radius


def build_metal_pin(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    x0, x1 = PIN_X
    head_end = x0 + PIN_HEAD_LEN
    breaks = (x0 + 0.6, head_end - 0.6, head_end, head_end + 1e-3, x1 - 0.9)
    bands = ((PIN_KNURL[0] - 0.5, PIN_KNURL[1] + 0.5, 0.1), (PIN_GROOVE[0] - 0.5, PIN_GROOVE[1] + 0.5, 0.05))
    xs = axis_samples(x0, x1, 0.5 if fine else 2.0, bands if (fine and relief) else (), breaks)
    return revolved_solid(xs, 160 if fine else 32, _pin_radius(relief), axis_z=PIN_HEAD_R)


# ---------------------------------------------------------------------------------------------------
# M6×18 bolt: a 10 mm across-flats hex head, 4 mm tall, and an 18 mm shank with a right-hand ISO-style
# thread of 1.00 mm pitch (straight 60° flanks, truncated crest and root, 0.48 mm deep: repetitive).

BOLT_AF, BOLT_HEAD_LEN = 10.0, 4.0
BOLT_LENGTH, BOLT_MAJOR_R = 18.0, 3.0
BOLT_PITCH, BOLT_THREAD_DEPTH = 1.0, 0.48
BOLT_CENTRE_SHIFT_MM = -(BOLT_LENGTH - BOLT_HEAD_LEN) / 2   # built from the head's underside; centred after


def _hex_radius(TH, apothem):
    """Radius of a hexagon with flats centred at Θ = 0, 60°, ... (so one flat lies on the table)."""
    rel = np.mod(TH + np.pi / 6, np.pi / 3) - np.pi / 6
    return apothem / np.cos(rel)


def _bolt_radius(relief: bool):
    def radius(X, TH):
        if relief:
            # Θ turns about -x (from +z toward +y), so + Θ makes the helix right-handed about +x
            phase = X / BOLT_PITCH + TH / (2 * np.pi)
            thread = BOLT_MAJOR_R - BOLT_THREAD_DEPTH * (1.0 - trapezoid_wave(phase, crest=0.125, root=0.25))
        else:
            thread = np.full(X.shape, BOLT_MAJOR_R - BOLT_THREAD_DEPTH / 2)
        thread = np.minimum(thread, BOLT_MAJOR_R - BOLT_THREAD_DEPTH - 0.1 + (BOLT_LENGTH - X))  # tip chamfer
        return np.where(X < 0.0, _hex_radius(TH, BOLT_AF / 2), thread)

    return radius


def build_m6_bolt(relief: bool = True, fine: bool = True) -> trimesh.Trimesh:
    breaks = (-BOLT_HEAD_LEN, -1e-3, 0.0)
    step = 0.04 if (fine and relief) else 0.5
    xs = axis_samples(-BOLT_HEAD_LEN, BOLT_LENGTH, 1.0, ((0.0, BOLT_LENGTH, step),), breaks)
    # the hex corners sit at 30° + k·60°: the Θ grid must contain them
    bolt = revolved_solid(xs, 120 if fine else 36, _bolt_radius(relief), axis_z=BOLT_AF / 2)
    bolt.apply_translation([BOLT_CENTRE_SHIFT_MM * MM, 0.0, 0.0])
    return bolt
