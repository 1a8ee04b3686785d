"""The application: the estimator and the pipeline that feeds it, the sessions (sim, replay, robot,
demo) that return result objects, the MCAP logs, the robot and camera drivers, evaluation, the
benchmarks and the command line.

Layers, top to bottom (``lint-imports`` checks them): ``cli`` → ``bench`` → ``session`` →
``pipeline`` | ``robot`` | ``log`` → ``estimator`` | ``sweep`` → ``eval``; ``sweep`` runs many trials, in
this process or on Ray, for the benchmarks and the many-log replay. May import ``frontends`` and
``factors``; only the sessions that simulate, the benchmarks and the command line import ``sim``.
"""
