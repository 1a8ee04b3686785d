"""The synthetic world: objects, scene, motion with wrist play, camera and GelSight synthesis."""
