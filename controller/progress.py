"""Progress of a long command, said the way the output is read.

On a terminal one status line is redrawn in place (at most 10 times a second); piped into a log or
under journald (``JOURNAL_STREAM`` set) a plain line is written every ``every_s`` (5 s) and at the
end, never a carriage return. ``NO_COLOR``-style niceties are not needed: nothing is coloured.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO


def interactive(stream: TextIO) -> bool:
    """A terminal a person watches (not a pipe, a file or the journal)."""
    if os.environ.get("JOURNAL_STREAM"):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class Progress:
    """``update(text)`` as often as you like; ``done(text)`` once at the end.

    Args:
        stream: where to write (default stderr: stdout stays for results).
        every_s: the period of the plain lines when not on a terminal [s].
        tty: force the terminal (True) or the plain (False) form; None: detect.
    """

    def __init__(self, stream: TextIO | None = None, every_s: float = 5.0, tty: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = interactive(self.stream) if tty is None else tty
        self.every_s = every_s
        self._last = -float("inf")
        self._width = 0
        self.lines = 0  #: plain lines written (not counting the terminal's redraws)

    def update(self, text: str) -> None:
        now = time.monotonic()
        if self.tty:
            if now - self._last < 0.1:
                return
            self._last = now
            pad = max(0, self._width - len(text))
            self.stream.write("\r" + text + " " * pad)
            self._width = len(text)
        else:
            if now - self._last < self.every_s:
                return
            self._last = now
            self.stream.write(text + "\n")
            self.lines += 1
        self.stream.flush()

    def done(self, text: str = "") -> None:
        if self.tty:
            pad = max(0, self._width - len(text))
            self.stream.write("\r" + text + " " * pad + "\n" if text or self._width else "")
        elif text:
            self.stream.write(text + "\n")
            self.lines += 1
        self._width = 0
        self.stream.flush()


def bar(fraction: float, width: int = 30) -> str:
    """``[#########.....]`` for a fraction in [0, 1]."""
    k = int(max(0.0, min(1.0, fraction)) * width)
    return f"[{'#' * k}{'.' * (width - k)}]"
