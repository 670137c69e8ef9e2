"""``stripescan calibrate``: the calibration routine on a recorded calibration session, or one
camera's intrinsics from a folder of board images, each figure beside its gate."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stripescan.calibration.camera_model import DISTORTION_MODELS
from stripescan.workflows.calibration_steps import STEP_NAMES


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "calibrate",
        help="calibrate the rig from a recorded calibration session",
        description="Run a calibration step (intrinsics, stereo, lasers, handeye) or all four "
        "in order on a recorded calibration session, starting from the rig in force, and print "
        "what it found and each quality figure with its gate. The rig is written to RIG_DIR "
        "(rig.yaml and one camera_info per camera) only when every gate passes (or with "
        "--accept), the files it replaces kept in RIG_DIR/history/<time>/; otherwise exit 1. "
        "Every run's report goes to RIG_DIR/reports/<time>/.",
    )
    parser.add_argument("step", nargs="?", choices=(*STEP_NAMES, "all"))
    parser.add_argument(
        "--print-gates", action="store_true", help="print every gate's default and why, and exit"
    )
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
    parser.add_argument("--board", type=Path, metavar="BOARD.yaml", help="target")
    parser.add_argument("--out", type=Path, metavar="RIG_DIR", help="rig folder")
    parser.add_argument(
        "--gates", type=Path, metavar="GATES.yaml", help="the gates' limits (default: built in)"
    )
    parser.add_argument(
        "--accept",
        action="store_true",
        help="write the calibration even when a gate fails (the report says so)",
    )
    parser.add_argument(
        "--rig",
        type=Path,
        metavar="RIG.yaml",
        help="the rig in force (default RIG_DIR/rig.yaml, else the session's calibration)",
    )
    parser.add_argument("--fix-aspect-ratio", action="store_true", help="intrinsics with fx = fy")
    parser.add_argument(
        "--distortion-model",
        choices=DISTORTION_MODELS,
        help="the intrinsics' lens model: plumb_bob, rational_polynomial or equidistant "
        "(fisheye) (default: the rig in force's; plumb_bob with --images)",
    )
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
    from stripescan.cli.capture_stops import report_stop, stop_signals
    from stripescan.cli.progress import ProgressBar
    from stripescan.drivers.session import SessionReader
    from stripescan.workflows.calibration_gates import GateLimits, gates_text, load_gate_limits
    from stripescan.workflows.calibration_output import file_run, rig_files, run_outcome
    from stripescan.workflows.calibration_routine import (
        CalibrationData,
        calibrate,
        capture_session,
        rig_in_force_path,
    )
    from stripescan.workflows.scanning import BoardShutdown, Terminated

    if args.print_gates:
        print(gates_text(), end="")
        return 0
    if args.step is None or args.board is None or args.out is None:
        print("stripescan calibrate: give STEP, --board and --out", file=sys.stderr)
        return 2
    board = load_board(args.board)
    limits = GateLimits() if args.gates is None else load_gate_limits(args.gates)
    if args.images is not None:
        return _calibrate_folder(args, board, limits)
    if args.capture is not None:
        shutdown = BoardShutdown()
        try:  # as in the scan command
            with stop_signals(Terminated):
                summary = capture_session(
                    args.capture,
                    args.out,
                    sweeps=args.sweeps,
                    board_port=args.laser_port,
                    progress=ProgressBar("capture", quiet=args.quiet),
                    shutdown=shutdown,
                )
        except KeyboardInterrupt:
            return report_stop("calibrate", "interrupted", args.out / "capture", 130, shutdown)
        except Terminated:
            return report_stop("calibrate", "terminated", args.out / "capture", 143, shutdown)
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
    steps = STEP_NAMES if args.step == "all" else (args.step,)

    def progress(step: str) -> None:
        if not args.quiet:
            print(f"calibrating: {step}", file=sys.stderr)

    data = CalibrationData.open(
        session,
        board,
        fix_aspect_ratio=args.fix_aspect_ratio,
        region_depth_factor=args.propose_regions,
        distortion_model=args.distortion_model,
    )
    run = calibrate(data, in_force, steps, limits, progress=progress)
    outcome = run_outcome(run, data, steps)

    def write(rig_dir: Path) -> list[Path]:
        from stripescan.calibration.rig_calibration import save_rig_calibration

        save_rig_calibration(run.rig, rig_dir / "rig.yaml")
        return [rig_dir / "rig.yaml", *(rig_dir / f"{c.name}.yaml" for c in run.rig.cameras)]

    replaces = rig_files(args.out, [camera.name for camera in run.rig.cameras])
    filed = file_run(
        args.out, outcome, write, replaces, in_force=str(in_force_path), accept=args.accept
    )
    return _report(outcome, filed, in_force_path)


def _report(outcome, filed, in_force: Path | str | None) -> int:
    """Print what a run found, its gates and where it went; the exit status (1: not written)."""
    for line in outcome.found:
        print(f"  {line}")
    for camera, names in outcome.not_found.items():
        if names:
            print(f"  {camera}: board not found in {', '.join(names)}")
    for note in outcome.notes:
        print(f"  {note}")
    print("\n".join(gate.row() for gate in outcome.gates))
    print(f"report: {filed.report}")
    if not filed.written:
        kept = f"{in_force} stays in force and " if in_force else ""
        print(f"stripescan calibrate: a gate failed; {kept}nothing was written", file=sys.stderr)
        return 1
    if not outcome.passed:
        print("stripescan calibrate: a gate failed; written anyway (--accept)", file=sys.stderr)
    kept = f"; the files replaced are in {filed.history}" if filed.history else ""
    print(f"wrote {', '.join(str(path) for path in filed.written)}{kept}")
    return 0


def _calibrate_folder(args: argparse.Namespace, board: object, limits) -> int:
    """``calibrate intrinsics --images DIR --camera NAME``: one camera_info file."""
    from stripescan.calibration.camera_info import write_camera_info
    from stripescan.workflows.calibration_output import file_run, folder_outcome
    from stripescan.workflows.calibration_routine import folder_intrinsics

    if args.step != "intrinsics" or not args.camera:
        print(
            "stripescan calibrate: --images takes the intrinsics step and --camera NAME",
            file=sys.stderr,
        )
        return 2
    result, gates, views = folder_intrinsics(
        args.images,
        board,
        args.camera,
        distortion_model=args.distortion_model or "plumb_bob",
        fix_aspect_ratio=args.fix_aspect_ratio,
        limits=limits,
    )
    name = f"{args.camera}.yaml"

    def write(rig_dir: Path) -> list[Path]:
        write_camera_info(result.camera, rig_dir / name)
        return [rig_dir / name]

    outcome = folder_outcome(result, gates, views)
    filed = file_run(args.out, outcome, write, [name], accept=args.accept)
    return _report(outcome, filed, None)
