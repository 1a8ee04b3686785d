# Procedural box cutter (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: box_cutter
source: procedural:box_cutter
bbox_m: [0.13, 0.024, 0.0142]
contact_point_m: [-0.017, 0.0, 0.0142]   # the slider
contact_normal: [0.0, 0.0, 1.0]
symmetry: none
description: >-
  A utility knife, 130 x 24 x 14 mm: a ridged slider (textured), a 38 mm rack of teeth with a 1.5 mm period (repetitive: candidates repeat by the period), a rib on the blade holder (ridge) and a plain rear handle (flat).
contacts:
  - name: slider
    kind: textured
    point_m: [-0.017, 0.0, 0.0142]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.3
  - name: teeth
    kind: repetitive
    point_m: [0.02, 0.0, 0.013]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.4
    period_mm: 1.5
    period_dir: [1.0, 0.0, 0.0]
  - name: rib
    kind: ridge
    point_m: [0.046, 0.0, 0.013]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.35
  - name: rear_handle
    kind: flat
    point_m: [-0.05, 0.0, 0.013]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
