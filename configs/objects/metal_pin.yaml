# Procedural metal pin (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: metal_pin
source: procedural:metal_pin
bbox_m: [0.1, 0.0085, 0.0085]
contact_point_m: [-0.032, 0.0, 0.00675]   # the knurl
contact_normal: [0.0, 0.0, 1.0]
symmetry: cinf_x
description: >-
  A slender metal pin, 100 mm long, lying on its 8.5 mm head with its axis along x: a diamond-knurled grip band (repetitive), a retaining groove near the tip (ridge) and a plain 5 mm shank (featureless). Symmetric about its axis.
contacts:
  - name: knurl
    kind: repetitive
    point_m: [-0.032, 0.0, 0.00675]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.15
    period_mm: 1.0
    period_dir: [1.0, 0.0, 0.0]
  - name: groove
    kind: ridge
    point_m: [0.0386, 0.0, 0.00675]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.4
  - name: shank
    kind: flat
    point_m: [0.01, 0.0, 0.00675]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
