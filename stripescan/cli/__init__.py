"""The ``stripescan`` command: one subcommand per module of this package, each its parser beside
its handler, a thin layer over the workflows.

A command module imports at its top only what its parser needs; its handler imports the
workflow it runs when it runs, so that each command loads only what it uses (Open3D, which the
modelling commands need, alone takes a second to import).
"""

from __future__ import annotations

import argparse
import errno
import gc
import sys
from collections.abc import Sequence

from stripescan import __version__
from stripescan.cli import (
    calibrate_command,
    demo_command,
    devices_command,
    emulate_board_command,
    emulate_robot_command,
    export_command,
    import_command,
    info_command,
    model_command,
    replay_command,
    scan_command,
    simulate_command,
    triangulate_command,
)

COMMANDS = (
    simulate_command,
    info_command,
    scan_command,
    triangulate_command,
    replay_command,
    import_command,
    export_command,
    demo_command,
    model_command,
    calibrate_command,
    devices_command,
    emulate_board_command,
    emulate_robot_command,
)
"""The subcommands, in the order ``--help`` lists them."""

#: The errors of a disk that cannot take what a command writes (full, over quota, a file too
#: large, read-only, failing): a fault like a device's (exit 1), not bad input (exit 2).
STORAGE_FAULTS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stripescan",
        description="Laser-stripe 3D sensing: capture, calibrate, triangulate into voxels, "
        "and model obstacles with a Growing Neural Gas.",
    )
    parser.add_argument("--version", action="version", version=f"stripescan {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for bad input, such as a file that is
    a folder or a folder that is a file; 1 for a disk that cannot take the output)."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, OSError) as exc:
        print(f"stripescan {args.command}: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, OSError) and exc.errno in STORAGE_FAULTS else 2


def run_command() -> None:
    """The ``stripescan`` program: :func:`main`, then exit with its status. What a command
    leaves behind is frozen out of the interpreter's last garbage collection, which would walk
    every object a replay made (0.4 s of the bundled session's replay) only to free memory the
    operating system takes back as the process ends."""
    status = main()
    gc.freeze()
    sys.exit(status)
