# Procedural folding knife (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: folding_knife
source: procedural:folding_knife
bbox_m: [0.11, 0.022, 0.012]
contact_point_m: [-0.019, 0.0, 0.012]   # the grip
contact_normal: [0.0, 0.0, 1.0]
# The relief-free visual mesh is symmetric under a half turn about z through the origin (its bounding-box
# centre): rendered Canny edges at yaw θ and θ + π are identical pixel for pixel, so no camera can tell the
# ends apart. The touch relief (grip texture, pivot screw, scored line) is not symmetric: only a touch can.
symmetry: c2_z
description: >-
  A closed folding knife, 110 x 22 x 12 mm: a textured grip scale (textured), a flush slotted pivot screw (textured), a scored line along the front scale (ridge) and a plain rear end (flat).
contacts:
  - name: grip
    kind: textured
    point_m: [-0.019, 0.0, 0.012]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.2
  - name: pivot
    kind: textured
    point_m: [0.043, 0.0, 0.012]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.25
  - name: scored_line
    kind: ridge
    point_m: [0.016, 0.0, 0.012]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.3
  - name: rear_end
    kind: flat
    point_m: [-0.042, 0.0, 0.012]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
