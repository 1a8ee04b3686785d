"""GTSAM factors built from the frontends' measurements: the kinematics prior and odometry, the camera
pose, the heading (a custom factor), the tactile factor (whitened on its observed directions), the noise-model
helpers, the guarded ``CustomFactor`` wrapper, the Jacobian check, and the 4×4 ↔ ``gtsam.Pose3``
conversions.

May import ``frontends`` and ``gtsam``; never ``fusion`` or ``sim``.
"""
