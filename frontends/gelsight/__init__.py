"""The GelSight sensor: the object's height field seen through the gel (``view``), the colour → slope
calibration from ball presses (``calibration``, ``mlp``, ``presses``), and reconstruction of depth,
normals and the contact mask from a raw image (``reconstruct``, ``poisson``).

May import ``frontends.core``.
"""
