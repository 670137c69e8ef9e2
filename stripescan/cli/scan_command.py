"""``stripescan scan``: record sweeps from the rig's cameras and laser board (the on-robot
session), with the lasers off on every way out."""

from __future__ import annotations

import argparse
from pathlib import Path

from stripescan.cli.modelling_options import (
    add_modelling_arguments,
    add_rerun_arguments,
    replay_config,
    rerun_target,
)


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
    parser.add_argument(
        "--model",
        action="store_true",
        help="grow the obstacle model after every sweep, into SESSION/model/",
    )
    parser.add_argument(
        "--config", type=Path, metavar="CONFIG.yaml", help="stage parameters of the model"
    )
    add_modelling_arguments(parser, quiet=False)
    add_rerun_arguments(parser, "SESSION/scan.rrd")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli import STORAGE_FAULTS
    from stripescan.cli.capture_stops import report_stop, stop_signals
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.rig_config import load_rig_config
    from stripescan.drivers.boards.laser_board import BoardError
    from stripescan.drivers.cameras.camera import CameraError
    from stripescan.drivers.robots.robot_lines import RobotError
    from stripescan.workflows.scanning import BoardShutdown, Terminated, scan

    config = load_rig_config(args.rig)
    model = None
    if args.model:
        from stripescan.workflows.obstacle_models import load_cad
        from stripescan.workflows.scanning import ModelSettings

        model = ModelSettings(replay_config(args), None if args.cad is None else load_cad(args.cad))
    elif args.config is not None or args.cad is not None or args.nodes is not None:
        raise ValueError("--config, --cad and --nodes set up the model: give --model too")
    # A closed terminal (SIGHUP) switches the lasers off as SIGTERM does, not kill outright.
    # The try holds the handlers' whole block, so a stop the moment they are set is caught;
    # after a stop every stop signal is ignored, so a second cannot break off the report.
    shutdown = BoardShutdown()
    try:
        with stop_signals(Terminated):
            summary = scan(
                config,
                args.out,
                sweeps=args.sweeps,
                resume=args.resume,
                board_port=args.board,
                progress=ProgressBar("sweeps", quiet=args.quiet),
                shutdown=shutdown,
                model=model,
                rerun=rerun_target(args),
            )
    except KeyboardInterrupt:
        return report_stop("scan", "interrupted", args.out, 130, shutdown)
    except Terminated:
        return report_stop("scan", "terminated", args.out, 143, shutdown)
    except (BoardError, CameraError, RobotError) as exc:
        return report_stop("scan", str(exc), args.out, 1, shutdown)
    except OSError as exc:
        if exc.errno not in STORAGE_FAULTS:
            raise
        return report_stop("scan", f"the session cannot be written: {exc}", args.out, 1, shutdown)
    verb = "resumed" if summary.resumed else "recorded"
    print(
        f"{summary.path}: {verb} {summary.frames_written} frames in {summary.seconds:.1f} s; "
        f"{summary.frames_total} frames in {summary.sweeps} sweeps"
    )
    if summary.model is not None:
        latest = summary.model
        objects = ", ".join(f"{n} nodes: {k}" for n, k in latest.objects().items())
        print(
            f"{summary.path / 'model'}: after sweep {latest.sweep}, {latest.voxels} voxels, "
            f"{int(latest.modelling.obstacle.sum())} obstacle voxels; objects {objects}"
        )
    return 0
