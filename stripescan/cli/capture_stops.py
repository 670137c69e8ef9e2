"""How a capture (``scan``, ``calibrate --capture``) or the board emulator stops, and what a
capture says then.

The signals that stop it are turned into exceptions that unwind through every cleanup:
Ctrl-C (SIGINT) into KeyboardInterrupt, SIGTERM and SIGHUP (a closed terminal) into the
exception the command gives (:class:`~stripescan.workflows.scanning.Terminated` for a
capture). The module imports no workflow, so that the emulator stays light.

Only the first stop raises. A second one arriving while the first unwinds (two Ctrl-Cs in a
row, a service manager's repeated SIGTERM) would otherwise break off the cleanup itself — the
lasers-off command or the session's closing write — so it is ignored; the cleanup is bounded by
the board's own timeouts. :func:`report_stop` says why the capture stopped, what the board
acknowledged of the lasers and what of the session is kept.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stripescan.workflows.scanning import BoardShutdown

_STOPS = tuple(
    s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None
)


@contextmanager
def stop_signals(terminated: type[BaseException]) -> Iterator[None]:
    """Within the block, the first stop signal raises (KeyboardInterrupt for SIGINT,
    ``terminated`` otherwise) and sets every stop signal to be ignored; without a stop the previous
    handlers come back after. After one the command is on its way out, and a late second
    signal must not kill it before it has said what it kept and exited with the stop's status
    (nor during the interpreter's shutdown, which resets Python handlers but not SIG_IGN)."""
    stopped = False

    def stop(signum: int, frame: object) -> None:
        nonlocal stopped
        stopped = True
        for number in _STOPS:
            signal.signal(number, signal.SIG_IGN)
        raise KeyboardInterrupt if signum == signal.SIGINT else terminated

    previous = {number: signal.signal(number, stop) for number in _STOPS}
    try:
        yield
    finally:
        if not stopped:
            for number, handler in previous.items():
                signal.signal(number, handler)


def report_stop(command: str, reason: str, out: Path, status: int, shutdown: BoardShutdown) -> int:
    """Say why ``command``'s capture stopped, what is known of the lasers (``shutdown``) and
    what of the session is kept; return the exit status."""
    from stripescan.drivers.session import SessionFormatError, SessionReader

    try:
        kept = f"{out} keeps {len(SessionReader(out))} frames (complete it with --resume)"
    except (SessionFormatError, OSError):
        kept = "no session was recorded"
    lasers = {
        True: "the board acknowledged the lasers off",
        False: "the board did not acknowledge the lasers off: its watchdog switches them "
        "off, but check them (a stock Horus board has none)",
        None: "no laser was switched on",
    }[shutdown.off_acknowledged]
    print(f"stripescan {command}: {reason}; {lasers}; {kept}", file=sys.stderr)
    return status
