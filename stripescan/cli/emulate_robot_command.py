"""``stripescan emulate-robot``: the simulated robot controller on a TCP port."""

from __future__ import annotations

import argparse
import time


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "emulate-robot",
        help="run the simulated robot controller (JSON lines over TCP)",
        description="Start the robot emulator on HOST:PORT and print its address (a rig "
        "file's robot.address, or a camera's robot option for simulated cameras); it streams "
        "the flange pose, stamped on its own clock, and moves where it is told, until Ctrl-C, "
        "SIGTERM or SIGHUP. Each accepted move is printed.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=30010, help="TCP port (0: any free one)")
    parser.add_argument(
        "--pose",
        type=float,
        nargs=7,
        default=(500.0, 500.0, 1100.0, 1.0, 0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
        help="the flange's pose at start, mm and a unit quaternion (default: 1.1 m above "
        "(500, 500), looking down)",
    )
    parser.add_argument("--rate-hz", type=float, default=125.0, help="pose stream rate, Hz")
    parser.add_argument("--speed-mm-s", type=float, default=250.0, help="linear speed, mm/s")
    parser.add_argument("--speed-deg-s", type=float, default=60.0, help="angular speed, deg/s")
    parser.add_argument("--quiet", action="store_true", help="print only the address")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli.capture_stops import stop_signals
    from stripescan.drivers.emulator.robot_emulator import RobotEmulator

    emulator = RobotEmulator(
        args.pose,
        host=args.host,
        port=args.port,
        rate_hz=args.rate_hz,
        speed_mm_s=args.speed_mm_s,
        speed_deg_s=args.speed_deg_s,
    )
    try:
        with stop_signals(KeyboardInterrupt), emulator:
            # The first line is the address for a rig file; scripts read it.
            print(emulator.address, flush=True)
            shown = 0
            while True:
                moves = emulator.moves()
                for move in moves[shown:]:
                    if not args.quiet:
                        print("move to " + " ".join(f"{v:.6g}" for v in move), flush=True)
                shown = len(moves)
                time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    return 0
