"""Progress: bars on a terminal only; reachability reports its pairs while it runs."""

from __future__ import annotations

import io

from pbd.progress import bar, interactive


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bars_draw_on_a_terminal_and_stay_quiet_in_a_pipe():
    pipe, tty = io.StringIO(), _Tty()
    assert not interactive(pipe) and interactive(tty)
    for stream in (pipe, tty):
        with bar(total=3, desc="work", unit="asset", stream=stream) as b:
            b.update(3)
    assert pipe.getvalue() == ""
    assert "work:" in tty.getvalue() and "/3" in tty.getvalue()  # drawn, then cleared when done
