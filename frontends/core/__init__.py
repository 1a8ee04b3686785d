"""The foundation: errors, pose conventions, the record types every source produces, the measurement
types every frontend returns, the rig, strict YAML → dataclass loading, and headless pyrender.

Imports nothing else of vtloc.
"""
