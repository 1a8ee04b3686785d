# The settings of `vtloc run`, recorded in the log so that `vtloc replay` reproduces the run. The
# estimator keeps its defaults (configs/estimator/default.yaml); the paper's tactile aligner (the
# sequential comparison) runs on its two coarsest levels, since the full pyramid takes minutes per touch.
pipeline:
  paper_levels: [3, 4]
  paper_iterations: 10
