"""Named points at which the fault tests kill the process, to prove that a kill there loses
nothing: with ``STRIPESCAN_KILL_AT`` set to a point's name in the environment, the process
sends itself SIGKILL on reaching it. Unset (always, outside those tests), a point costs one
dictionary lookup.
"""

from __future__ import annotations

import os
import signal

KILL_AT = "STRIPESCAN_KILL_AT"


def reached(point: str) -> None:
    """The process is at ``point``: die here if the fault test asks for it."""
    if os.environ.get(KILL_AT) == point:
        os.kill(os.getpid(), signal.SIGKILL)
