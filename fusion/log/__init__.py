"""MCAP logs with the Foxglove schemas: ``writer`` and ``reader`` (streaming, recovery of truncated
logs, foreign recorders), ``codec``/``decode`` (records ↔ messages), ``estimates`` (logged estimates),
``stream``/``summary`` (low-level MCAP walking), ``topics``, ``prefetch`` (read-ahead on a thread) and
``example`` (a small log with every record type).

May import ``frontends`` and ``fusion.eval``. Never ``sim``.
"""
