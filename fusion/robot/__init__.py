"""The robot cell: ``driver`` (ur-rtde: the only module that imports ``rtde_*``), ``cameras`` (USB,
GelSight Mini and RealSense sources on reader threads), ``sources`` (the ``--cameras`` spec) and
``safety`` (workspace, speed caps, contact, the stop guard).

May import ``frontends``, ``fusion.estimator`` and ``fusion.eval``. Never ``sim``.
"""
