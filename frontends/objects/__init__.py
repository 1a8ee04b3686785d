"""The known objects: object configs (``configs/objects/``), mesh files checked for units, YCB scans,
and the procedural library generated in code (box cutter, folding knife, glue gun, circuit board,
metal pin, M6 bolt), behind ``library.load_object``.

May import ``frontends.core``.
"""
