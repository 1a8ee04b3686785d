"""The synthetic world, beside ``fusion``: ``world`` (scene, cameras, GelSight image synthesis, hand
motion with wrist play, scenarios, sensors for the online path), ``ur`` (a UR controller simulator that
speaks the real protocols on loopback) and ``standins`` (exact synthetic frames, measurements, worlds
and touch patches for tests and benchmarks).

May import ``frontends`` and ``factors``; never ``fusion``.
"""
