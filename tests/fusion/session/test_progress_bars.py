"""Progress bars are drawn on an interactive stderr only: never into pipes, files or CI logs."""

from __future__ import annotations

import io

from vtloc.fusion.session import fused, sim


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_session_bars_are_off_when_stderr_is_not_a_terminal(monkeypatch):
    monkeypatch.setattr("sys.stderr", io.StringIO())
    for bar in (sim._progress(5, "sim", True), fused._progress(True, 5)):
        assert bar.disable, bar
        bar.close()


def test_session_bars_are_on_for_a_terminal_unless_turned_off(monkeypatch):
    monkeypatch.setattr("sys.stderr", _Terminal())
    for enabled, off in ((True, False), (False, True)):
        for bar in (sim._progress(5, "sim", enabled), fused._progress(enabled, 5)):
            assert bar.disable is off, (enabled, bar.disable)
            bar.close()
