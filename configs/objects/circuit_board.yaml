# Procedural circuit board (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: circuit_board
source: procedural:circuit_board
bbox_m: [0.038, 0.038, 0.003]
contact_point_m: [-0.01, 0.0095, 0.0016]   # the pads
contact_normal: [0.0, 0.0, 1.0]
symmetry: none
description: >-
  A 38 mm square circuit board, 1.6 mm thick: a QFP and a small chip, a field of SMD pads (textured), a row of 1.27 mm pitch edge fingers (repetitive), one long trace (ridge) and a bare corner (flat).
contacts:
  - name: pads
    kind: textured
    point_m: [-0.01, 0.0095, 0.0016]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.07
  - name: edge_fingers
    kind: repetitive
    point_m: [0.0, -0.017, 0.0016]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.08
    period_mm: 1.27
    period_dir: [1.0, 0.0, 0.0]
  - name: trace
    kind: ridge
    point_m: [-0.0015, -0.007, 0.0016]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.08
  - name: bare_corner
    kind: flat
    point_m: [0.009, -0.008, 0.0016]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
