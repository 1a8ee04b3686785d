# The settings of `vtloc demo` and `vtloc bench accuracy`: a whole approach in about a minute on a small
# machine. The hand moves at 0.25 m/s (fewer frames to render), keyframes come every 1 cm, and the paper's
# tactile aligner (the sequential comparison) runs on its two coarsest pyramid levels.
scenario_overrides:
  hand_speed_mps: 0.25
estimator:
  keyframe_travel_m: 0.01
pipeline:
  paper_levels: [3, 4]
  paper_iterations: 10
