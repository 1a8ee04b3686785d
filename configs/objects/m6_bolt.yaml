# Procedural m6 bolt (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: m6_bolt
source: procedural:m6_bolt
bbox_m: [0.022, 0.011547, 0.01]
contact_point_m: [0.002, 0.0, 0.00776]   # the thread
contact_normal: [0.0, 0.0, 1.0]
symmetry: none
description: >-
  An M6 x 18 hex bolt lying on a flat of its 10 mm head, axis along x: a right-hand thread of 1.00 mm pitch, 0.48 mm deep (repetitive along the axis). Its head flats are only 4 mm long, too small to be featureless for a GelSight, so the bolt has no flat contact. Nearly C6-symmetric about its axis; the head flat on the table fixes the roll.
contacts:
  - name: thread
    kind: repetitive
    point_m: [0.002, 0.0, 0.00776]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.48
    period_mm: 1.0
    period_dir: [1.0, 0.0, 0.0]
