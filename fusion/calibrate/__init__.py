"""Calibrating the rig from recorded sessions: each camera's hand-eye mount (``hand_eye``: ChArUco views,
PnP, OpenCV's closed forms, a joint refinement in GTSAM), each stream's latency against the robot states
(``latency``), and the GelSight mount from touches of a known object (``gel_mount``). ``session`` reads a
log into what they need, ``board`` detects the board, ``rig_out`` writes the calibrated rig and
``report`` the residuals.

May import ``frontends``, ``factors``, ``fusion.log``, ``fusion.estimator`` and ``fusion.eval``. Never
``sim``, ``fusion.session`` or above.
"""
