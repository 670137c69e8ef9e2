"""``stripescan scan``: record sweeps from the rig's cameras and laser board (the on-robot
session), with the lasers off on every way out."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "scan",
        help="record sweeps from the rig's cameras and laser board into a session",
        description="Open the cameras and laser board that RIG.yaml names, then record sweeps "
        "(the ambient frame, then each laser in turn, every camera) into a new session folder, "
        "with each frame's robot pose. Ctrl-C or SIGTERM stops cleanly: lasers off, the "
        "session kept as 'aborted', to be completed with --resume.",
    )
    parser.add_argument("--rig", type=Path, required=True, metavar="RIG.yaml", help="the rig file")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="SESSION", help="the session folder"
    )
    parser.add_argument("--sweeps", type=int, help="sweeps to record (default: the rig file's)")
    parser.add_argument(
        "--board", metavar="PORT", help="the laser board's port, instead of the rig file's"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="complete a session that was cut off, from its first missing frame",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.rig_config import load_rig_config
    from stripescan.drivers.boards.laser_board import BoardError
    from stripescan.drivers.cameras.camera import CameraError
    from stripescan.workflows.scanning import Terminated, scan

    config = load_rig_config(args.rig)

    def terminate(signum: int, frame: object) -> None:
        raise Terminated

    # A closed terminal (SIGHUP) must switch the lasers off as SIGTERM does, not kill outright.
    stops = [s for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
    previous = {s: signal.signal(s, terminate) for s in stops}
    try:
        summary = scan(
            config,
            args.out,
            sweeps=args.sweeps,
            resume=args.resume,
            board_port=args.board,
            progress=ProgressBar("sweeps", quiet=args.quiet),
        )
    except KeyboardInterrupt:
        return _stopped("interrupted", args.out, 130)
    except Terminated:
        return _stopped("terminated", args.out, 143)
    except (BoardError, CameraError) as exc:
        return _stopped(str(exc), args.out, 1)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    verb = "resumed" if summary.resumed else "recorded"
    print(
        f"{summary.path}: {verb} {summary.frames_written} frames in {summary.seconds:.1f} s; "
        f"{summary.frames_total} frames in {summary.sweeps} sweeps"
    )
    return 0


def _stopped(reason: str, out: Path, status: int) -> int:
    """Say why a scan stopped and what of the session is kept; return the exit status."""
    from stripescan.drivers.session import SessionFormatError, SessionReader

    try:
        kept = f"{out} keeps {len(SessionReader(out))} frames (complete it with --resume)"
    except (SessionFormatError, OSError):
        kept = "no session was recorded"
    print(f"stripescan scan: {reason}; the lasers are off; {kept}", file=sys.stderr)
    return status
