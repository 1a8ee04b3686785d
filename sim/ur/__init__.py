"""A UR e-Series controller simulator on loopback: RTDE, the dashboard and the script port, so the real
``ur-rtde`` client drives it in tests and in ``vtloc run --robot 127.0.0.x``.
"""
