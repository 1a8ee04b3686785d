# Procedural glue gun (sim/object_library.py). Units: metres, obj frame z up, z = 0 on the table.
# Contact points lie on the relief-free surface; relief_mm is the patch's peak-to-valley relief.
name: glue_gun
source: procedural:glue_gun
bbox_m: [0.152, 0.106, 0.034]
contact_point_m: [-0.043, 0.005, 0.03]   # the switch
contact_normal: [0.0, 0.0, 1.0]
symmetry: none
description: >-
  A glue gun lying on its side, 152 x 106 x 34 mm: flat featureless flanks on the barrel and handle (flat: touch cannot help there) and a ridged rocker switch on the handle (textured).
contacts:
  - name: switch
    kind: textured
    point_m: [-0.043, 0.005, 0.03]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.47
  - name: barrel_flank
    kind: flat
    point_m: [0.014, 0.035, 0.034]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
  - name: handle_flank
    kind: flat
    point_m: [-0.043, -0.028, 0.03]
    normal: [0.0, 0.0, 1.0]
    relief_mm: 0.0
