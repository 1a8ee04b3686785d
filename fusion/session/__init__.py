"""Sessions: library functions that run a whole job and return a result object. ``fused`` is one
simulated closed-loop approach and touch; ``demo`` runs it on the embedded default with its report;
``replay`` re-runs the pipeline on a log, ``batch`` on many logs (a sweep); ``robot`` and ``online``
drive a UR arm through the driver; ``sim`` records an open-loop sim log; ``servo`` is the trajectory
planner; ``recording`` routes records and estimates to the log; ``profile`` loads the settings a kind of
session runs with.

May import everything below it in ``fusion``. Only ``fused``, ``demo`` and ``sim`` import ``sim``.
"""
