"""The pipeline: records in time order, measurements out, estimators updated. ``pipeline.Pipeline``
schedules the POE headings (``headings``), the edge solves (screened by ``screen``, half-turns checked
by ``turns``) and the touch (``touch.TouchFrontend``), and feeds one estimator per mode. ``paper_vision``
is the paper's last visual estimate for the sequential mode; ``streams`` checks order and gaps;
``worker`` runs the pipeline on its own thread for the online session.

May import ``frontends``, ``factors``, ``fusion.estimator`` and ``fusion.eval``. Never ``sim``.
"""
