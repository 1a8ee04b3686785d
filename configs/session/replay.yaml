# The settings `vtloc replay` uses for a log that records none (one that `vtloc sim` or another recorder
# wrote). A log of a sim scenario also lends its wrist play to the estimator.
estimator:
  keyframe_travel_m: 0.01
pipeline:
  paper_levels: [3, 4]
  paper_iterations: 10
