"""``stripescan emulate-board``: the laser board's firmware emulator on a pseudo-terminal."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stripescan.drivers.emulator.board_emulator import FIRMWARES, BoardEmulator


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "emulate-board",
        help="run the laser board's firmware emulator on a pseudo-terminal",
        description="Start the laser board emulator on a new pseudo-terminal and print its "
        "device path (point a rig file's board.port or `scan --board` at it); then print "
        "every laser change until Ctrl-C, SIGTERM or SIGHUP.",
    )
    parser.add_argument("--dialect", choices=tuple(FIRMWARES), default="stripescan")
    parser.add_argument("--lasers", type=int, default=3, help="laser outputs (default 3)")
    parser.add_argument("--watchdog-ms", type=int, default=500, help="watchdog period, ms")
    parser.add_argument("--max-on-ms", type=int, default=2000, help="maximum on-time, ms")
    parser.add_argument("--log", type=Path, help="also append laser changes to this CSV file")
    parser.add_argument("--quiet", action="store_true", help="print only the device path")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli.capture_stops import stop_signals

    emulator = BoardEmulator(
        dialect=args.dialect,
        lasers=args.lasers,
        watchdog_ms=args.watchdog_ms,
        max_on_ms=args.max_on_ms,
        log_path=args.log,
    )
    # The try holds the handlers from the moment they are set: a stop at any instant, even
    # before the device is printed, ends the emulator cleanly with status 0, and a second one
    # cannot break off its shutdown.
    try:
        with stop_signals(KeyboardInterrupt), emulator:
            # The first line is the device for a rig file or --board; scripts read it.
            print(emulator.device, flush=True)
            shown = 0
            while True:
                events = emulator.events()
                for event in events[shown:]:
                    if not args.quiet:
                        print(f"{event.t_s:.3f} s: mask {event.mask:#05b} ({event.reason})")
                shown = len(events)
                sys.stdout.flush()
                time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    return 0
