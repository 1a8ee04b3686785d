"""Measurement producers: camera and rig models, meshes, POE, edge pose and GelSight (no GTSAM here)."""
