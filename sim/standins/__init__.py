"""Stand-ins for tests and benchmarks: exact planar POE frames (``poe_flow``), synthetic measurements
for the estimator (``measurements``), a planar servo world (``planar_world``) and contact patches for
the tactile frontends (``tactile_patches``).
"""
