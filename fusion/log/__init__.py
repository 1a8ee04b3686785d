"""MCAP logs with the Foxglove schemas: ``writer`` and ``reader`` (streaming, recovery of truncated
logs, foreign recorders), ``codec``/``decode`` (records ↔ messages), ``estimates`` (logged estimates),
``stream``/``summary`` (low-level MCAP walking), ``topics``, ``inputs`` (which topic feeds which input),
``prefetch`` (read-ahead on a thread), ``example`` (a small log with every record type), ``ros2/`` (ROS 2
bags in, estimates out as a bag) and ``source`` (``open_log``: a vtloc log or a ROS 2 bag, by its kind).

May import ``frontends`` and ``fusion.eval``. Never ``sim``.
"""
