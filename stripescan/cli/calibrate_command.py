"""``stripescan calibrate``: the calibration routine on a recorded calibration session, or one
camera's intrinsics from a folder of board images, each figure beside its gate."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stripescan.workflows.calibration_routine import STEPS


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "calibrate",
        help="calibrate the rig from a recorded calibration session",
        description="Run a calibration step (intrinsics, stereo, lasers, handeye) or all four "
        "in order on a recorded calibration session, starting from the rig in force, and print "
        "each quality figure with its gate. The rig is written to RIG_DIR (rig.yaml and one "
        "camera_info per camera) only when every gate passes; otherwise exit 1.",
    )
    parser.add_argument("step", choices=(*STEPS, "all"))
    parser.add_argument("--session", type=Path, help="the calibration session")
    parser.add_argument("--images", type=Path, metavar="DIR", help="intrinsics from a folder")
    parser.add_argument("--camera", help="the camera's name, with --images")
    parser.add_argument(
        "--capture",
        type=Path,
        metavar="RIG.yaml",
        help="first record a calibration session through this rig's devices (RIG_DIR/capture)",
    )
    parser.add_argument("--sweeps", type=int, help="with --capture: board poses to record")
    parser.add_argument("--laser-port", metavar="PORT", help="with --capture: the board's port")
    parser.add_argument("--board", type=Path, required=True, metavar="BOARD.yaml", help="target")
    parser.add_argument("--out", type=Path, required=True, metavar="RIG_DIR", help="rig folder")
    parser.add_argument(
        "--rig",
        type=Path,
        metavar="RIG.yaml",
        help="the rig in force (default RIG_DIR/rig.yaml, else the session's calibration)",
    )
    parser.add_argument("--fix-aspect-ratio", action="store_true", help="intrinsics with fx = fy")
    parser.add_argument(
        "--propose-regions",
        type=float,
        metavar="FACTOR",
        help="lasers step: give each laser an image region per camera, where it can be seen "
        "from FACTOR times nearer to FACTOR times farther than its stripe was on the board "
        "(e.g. 1.5; default: keep the rig in force's regions)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.calibration.rig_calibration import load_rig_calibration
    from stripescan.calibration.targets import load_board
    from stripescan.cli.progress import ProgressBar
    from stripescan.drivers.session import SessionReader
    from stripescan.workflows.calibration_routine import (
        CalibrationData,
        calibrate,
        capture_session,
        rig_in_force_path,
        write_rig,
    )

    board = load_board(args.board)
    if args.images is not None:
        return _calibrate_folder(args, board)
    if args.capture is not None:
        summary = capture_session(
            args.capture,
            args.out,
            sweeps=args.sweeps,
            board_port=args.laser_port,
            progress=ProgressBar("capture", quiet=args.quiet),
        )
        print(
            f"captured {summary.frames_written} frames in {summary.sweeps} sweeps into "
            f"{summary.path}"
        )
        args.session = summary.path
    if args.session is None:
        print(
            "stripescan calibrate: give --session, --capture RIG.yaml, or --images for intrinsics",
            file=sys.stderr,
        )
        return 2
    session = SessionReader(args.session)
    in_force_path = rig_in_force_path(args.out, session, args.rig)
    in_force = load_rig_calibration(in_force_path)
    steps = tuple(STEPS) if args.step == "all" else (args.step,)

    def progress(step: str) -> None:
        if not args.quiet:
            print(f"calibrating: {step}", file=sys.stderr)

    data = CalibrationData.open(
        session,
        board,
        fix_aspect_ratio=args.fix_aspect_ratio,
        region_depth_factor=args.propose_regions,
    )
    run = calibrate(data, in_force, steps, progress=progress)
    for camera, names in run.not_found.items():
        if names:
            print(f"  {camera}: board not found in {', '.join(names)}")
    for note in run.notes:
        print(f"  {note}")
    print(run.table())
    if not run.passed:
        print(
            f"stripescan calibrate: a gate failed; {in_force_path} stays in force "
            f"and nothing was written to {args.out}",
            file=sys.stderr,
        )
        return 1
    print(f"wrote {write_rig(run, args.out)} (steps: {', '.join(steps)}; from {in_force_path})")
    return 0


def _calibrate_folder(args: argparse.Namespace, board: object) -> int:
    """``calibrate intrinsics --images DIR --camera NAME``: one camera_info file."""
    from stripescan.calibration.camera_info import write_camera_info
    from stripescan.workflows.calibration_routine import folder_intrinsics

    if args.step != "intrinsics" or not args.camera:
        print(
            "stripescan calibrate: --images takes the intrinsics step and --camera NAME",
            file=sys.stderr,
        )
        return 2
    result, gates = folder_intrinsics(
        args.images, board, args.camera, fix_aspect_ratio=args.fix_aspect_ratio
    )
    if result.not_found:
        print(f"  board not found in {', '.join(result.not_found)}")
    if result.dropped:
        print(f"  outlier views dropped: {', '.join(result.dropped)}")
    print("\n".join(gate.row() for gate in gates))
    if not all(gate.passed for gate in gates):
        print(
            f"stripescan calibrate: a gate failed; nothing written to {args.out}", file=sys.stderr
        )
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    write_camera_info(result.camera, args.out / f"{args.camera}.yaml")
    print(f"wrote {args.out / f'{args.camera}.yaml'}")
    return 0
