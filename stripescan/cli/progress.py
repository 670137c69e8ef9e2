"""Progress of the long stages of the commands on stderr, through tqdm.

On a terminal it is tqdm's bar, redrawn in place. Anywhere else (a log file, a pipe, CI) a
redrawn line would leave a run of carriage returns, so the same text, tqdm's own, is written
as plain lines: one every ``line_interval_s`` seconds, and one at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm


class ProgressBar:
    """Call with (done, total) to show ``label`` at ``done`` of ``total``; silent when
    ``quiet``. ``stream`` defaults to stderr; whether it is a terminal picks the form."""

    def __init__(
        self,
        label: str,
        *,
        quiet: bool = False,
        stream: TextIO | None = None,
        line_interval_s: float = 5.0,
    ) -> None:
        self.label = label
        self.quiet = quiet
        self.stream = sys.stderr if stream is None else stream
        self.line_interval_s = line_interval_s
        self.terminal = _is_terminal(self.stream)
        self._bar: tqdm | None = None
        self._start = time.monotonic()
        self._written = float("-inf")

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        if self.terminal:
            self._draw(done, total)
            return
        now = time.monotonic()
        if done < total and now - self._written < self.line_interval_s:
            return
        self._written = now
        line = tqdm.format_meter(done, total, now - self._start, prefix=self.label, ncols=0)
        self.stream.write(line + "\n")
        self.stream.flush()

    def _draw(self, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = tqdm(total=total, desc=self.label, file=self.stream, leave=True)
        self._bar.total = total
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()
            self._bar = None


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or closed
        return False
