"""The pipeline: records in time order, measurements out, estimators updated. ``pipeline.Pipeline``
schedules the POE headings (``headings``), the edge solves (screened by ``screen``, told from look-alikes
by ``look_alikes``, half turns checked by ``turns``) and the touch (``touch.TouchFrontend``; the first one
also settles the quarter turns a square outline cannot tell, ``turns.TouchTurn``), and feeds one
estimator per mode. ``paper_vision``
is the paper's last visual estimate for the sequential mode; ``streams`` checks order and gaps;
``worker`` runs the pipeline on its own thread for the online session.

May import ``frontends``, ``factors``, ``fusion.estimator`` and ``fusion.eval``. Never ``sim``.
"""
