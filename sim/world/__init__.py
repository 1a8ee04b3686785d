"""The record-producing synthetic world: an object on a table, a hand that approaches it with wrist play,
two hand cameras and a GelSight, rendered from the truth (``world.SimWorld``).
"""
