"""Evaluation and reports: errors against the truth (``metrics``), the PNG report (``plots``), the
demo's contact sheet, and markdown tables and JSON output (``report``).

May import ``frontends``. The lowest room of ``fusion``.
"""
