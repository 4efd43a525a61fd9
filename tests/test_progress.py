"""Progress bars in a log file are lines, not carriage-return frames."""

from __future__ import annotations

import io

from guidenav.progress import progress_bar


def test_outside_a_terminal_a_bar_writes_a_few_plain_lines():
    log = io.StringIO()  # not a terminal
    for _ in progress_bar(range(10_000), desc="work", file=log):
        pass
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 1 <= len(lines) <= 3 and "10000/10000" in lines[-1]  # the first draw and the final state


def test_a_disabled_bar_writes_nothing():
    log = io.StringIO()
    for _ in progress_bar(range(100), file=log, disable=True):
        pass
    assert log.getvalue() == ""
