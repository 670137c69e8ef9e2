"""``stripescan devices``: the cameras and serial ports of this machine, with stable names."""

from __future__ import annotations

import argparse


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "devices",
        help="list cameras and serial ports",
        description="List the V4L2 capture devices with their stable names "
        "(/dev/v4l/by-id, by-path) and the serial ports, for a rig file.",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.drivers.devices import describe_devices

    print(describe_devices())
    return 0
