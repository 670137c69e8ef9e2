"""A one-line progress bar on stderr for the long stages of the commands."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Call with (done, total) to redraw ``label [#####.....] done/total  elapsed, eta``.

    Redraws at most every ``min_interval_s`` (s) except for the last step, which ends the line.
    Silent when ``quiet``.
    """

    def __init__(
        self,
        label: str,
        *,
        quiet: bool = False,
        stream: TextIO | None = None,
        width: int = 30,
        min_interval_s: float = 0.1,
    ) -> None:
        self.label = label
        self.quiet = quiet
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.min_interval_s = min_interval_s
        self._start = time.monotonic()
        self._drawn = float("-inf")

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        finished = done >= total
        if not finished and now - self._drawn < self.min_interval_s:
            return
        self._drawn = now
        fraction = done / total if total else 1.0
        filled = round(self.width * fraction)
        elapsed = now - self._start
        eta = f", {elapsed / fraction - elapsed:.0f} s left" if 0 < fraction < 1 else ""
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total}  {elapsed:.1f} s{eta}")
        self.stream.write("\n" if finished else "")
        self.stream.flush()
