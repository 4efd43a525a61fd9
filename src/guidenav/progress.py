"""Progress bars that suit where the output goes.

In a terminal a bar redraws in place. Sent to a file or a pipe (``make demo > log``, a CI
job, a background evaluation), the same redraws pile up as carriage-return frames: a
91 kB log of bar frames for one demo. There each redraw is written as its own line instead,
at most every ``LOG_INTERVAL_S``, so a log says how far the work got and stays readable.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm import tqdm

LOG_INTERVAL_S = 10.0


class _LineWriter:
    """A bar's redraws as plain lines: carriage returns and empty redraws dropped."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        line = text.replace("\r", "").strip()
        if line:
            self.stream.write(line + "\n")

    def flush(self) -> None:
        self.stream.flush()


def _is_terminal(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def progress_bar(iterable: Any = None, **kwargs: Any) -> tqdm:
    """``tqdm(iterable, **kwargs)``, drawing lines every ``LOG_INTERVAL_S`` outside a terminal."""
    stream = kwargs.pop("file", None) or sys.stderr
    if not _is_terminal(stream):
        stream = _LineWriter(stream)
        kwargs["mininterval"] = max(float(kwargs.get("mininterval", 0.0)), LOG_INTERVAL_S)
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S * 3)
        kwargs.setdefault("ncols", 100)
    return tqdm(iterable, file=stream, **kwargs)
