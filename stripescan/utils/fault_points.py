"""Named points at which the fault tests stop the process, to prove that a stop there loses
nothing: with ``STRIPESCAN_KILL_AT`` set to a point's name in the environment, the process
sends itself SIGKILL on reaching it; set to ``NAME:SIGNAL`` (``row-appended:SIGINT``), that
signal instead. Unset (always, outside those tests), a point costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal

KILL_AT = "STRIPESCAN_KILL_AT"


def reached(point: str) -> None:
    """The process is at ``point``: signal itself here if the fault test asks for it."""
    wanted = os.environ.get(KILL_AT)
    if wanted is None:
        return
    name, _, signal_name = wanted.partition(":")
    if name == point:
        os.kill(os.getpid(), signal.Signals[signal_name or "SIGKILL"])
