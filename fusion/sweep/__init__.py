"""Sweeps: many independent trials (a benchmark's seeded trials, a directory of logs) run one after
another or as Ray tasks (``engine``), their outcomes streamed to a JSON document as they finish so
that an interrupted sweep keeps them and a resumed one skips them (``document``), and the command-line
options every sweeping command shares (``options``).

A trial is a module-level function of plain arguments; the engine never looks inside it. May import
``frontends.core`` and ``fusion.eval``; never the sessions, the benchmarks or ``sim``.
"""
