"""The estimator: hand keyframes and the static object pose in one factor graph, solved by iSAM2 online
and by batch Levenberg-Marquardt offline. ``estimator.Estimator`` owns its ``solver.Solver`` (factors
and iSAM2), its ``touch.TouchGate`` (χ² gating of touches) and ``touch.SequentialTouch`` (the paper's
sequence); ``keyframes`` places measurements on keyframes from the buffered robot states
(``state_buffer``); ``fixed_lag`` keeps the graph bounded.

May import ``frontends``, ``factors`` and ``fusion.eval``. Never ``sim``.
"""
