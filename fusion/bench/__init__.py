"""The benchmarks (``vtloc bench NAME``): each a command module with ``add_arguments`` and ``run`` that
prints a markdown table and writes ``--json``. Speed is measured here, never in the tests.

May import the sessions and everything below them, and ``sim``; never ``fusion.cli``.
"""
