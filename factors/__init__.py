"""GTSAM factors built from the frontends' measurements."""
