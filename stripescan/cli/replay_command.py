"""``stripescan replay``: recorded sessions end to end, one here or many on Dask distributed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stripescan.cli.modelling_options import (
    add_modelling_arguments,
    add_rerun_arguments,
    replay_config,
    replay_one,
    rerun_target,
)


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "replay",
        help="replay a recorded session end to end: points, voxels, obstacles, models, report",
        description="Run the whole chain on recorded sessions: stripe extraction, "
        "triangulation, voxels, CAD subtraction, density, GNG at each node count, clusters, "
        "patches and modelling errors; write the PLY files, pictures, report.yaml and "
        "report.md into DIR (DIR/<name> of each session, with several). Exit 3 when the "
        "replay finished with problems (listed).",
    )
    parser.add_argument(
        "sessions", type=Path, nargs="*", metavar="SESSION", help="the session, or several"
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="the output folder; with several sessions, each one's results go to "
        "DIR/<the session folder's name>",
    )
    parser.add_argument("--config", type=Path, metavar="CONFIG.yaml", help="stage parameters")
    parser.add_argument(
        "--print-config", action="store_true", help="print every parameter's default and exit"
    )
    parser.add_argument(
        "--no-pictures",
        action="store_true",
        help="draw no pictures and no report.html (the configuration's pictures.renderer: none)",
    )
    add_modelling_arguments(parser)
    add_rerun_arguments(parser, "DIR/replay.rrd (one session)")
    parser.add_argument(
        "--verbose", action="store_true", help="also print rejections and notes (one session)"
    )
    cluster = parser.add_argument_group(
        "batch replay on Dask distributed (several sessions, or --scheduler)",
        "Each session is a task; when there are fewer sessions than worker threads, a session "
        "of more sweeps than --chunk-sweeps is triangulated in chunks on several workers "
        "first; a table of the sessions is printed and the exit "
        "status is 1 when any failed, 3 when any finished with problems. Needs Dask (pip "
        "install 'stripescan[cluster]'); without it several sessions are replayed one after "
        "another.",
    )
    cluster.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:8786); default a local cluster",
    )
    cluster.add_argument(
        "--workers",
        type=_count,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    cluster.add_argument(
        "--retries",
        type=_count,
        default=0,
        metavar="N",
        help="times Dask runs a task again that raised (default 0)",
    )
    cluster.add_argument(
        "--chunk-sweeps",
        type=_count,
        metavar="N",
        help="sweeps per triangulation task of a large session, 0 for none (default 16)",
    )
    parser.set_defaults(run=run)


def _count(text: str) -> int:
    """A whole number, 0 or more."""
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"expected a whole number, 0 or more, got {text!r}")
    return int(text)


def run(args: argparse.Namespace) -> int:
    from stripescan.config.replay_config import default_config_text

    if args.print_config:
        sys.stdout.write(default_config_text())
        return 0
    if not args.sessions or args.out is None:
        print("stripescan replay: give SESSION... and --out DIR", file=sys.stderr)
        return 2
    if len(args.sessions) > 1 or args.scheduler is not None:
        if rerun_target(args) is not None:
            raise ValueError("--rerun and --rerun-connect log one session's replay, not a batch")
        return _replay_batch(args, replay_config(args))
    from stripescan.report.renderers import one_worker

    # One session and no scheduler: nothing of Dask is imported, let alone started. The
    # pictures' worker starts before the replay's modules load, and loads Open3D beside them.
    with one_worker(None if args.no_pictures else "auto"):
        return replay_one(
            args.sessions[0],
            args.out,
            replay_config(args),
            args,
            cad_scene=args.cad,
            rerun=rerun_target(args),
        )


def _replay_batch(args: argparse.Namespace, config: object) -> int:
    """The sessions as a batch: a line per problem or failure, the table, the exit status (1
    when any failed, 3 when any finished with problems)."""
    from stripescan.cli.progress import ProgressBar
    from stripescan.workflows import batch_replay

    outcomes = batch_replay.replay_sessions(
        args.sessions,
        args.out,
        config,
        scheduler=args.scheduler,
        workers=args.workers,
        cad_scene=args.cad,
        chunk_sweeps=(
            batch_replay.CHUNK_SWEEPS if args.chunk_sweeps is None else args.chunk_sweeps
        ),
        retries=args.retries,
        progress=ProgressBar("sessions", quiet=args.quiet),
        warn=lambda message: print(f"stripescan replay: {message}", file=sys.stderr),
    )
    for outcome in outcomes:
        for problem in outcome.problems:
            print(f"stripescan replay: {outcome.session}: problem: {problem}", file=sys.stderr)
        if outcome.error is not None:
            print(f"stripescan replay: {outcome.session} failed: {outcome.error}", file=sys.stderr)
    if not args.quiet:
        print(batch_replay.outcome_table(outcomes))
    if any(outcome.error is not None for outcome in outcomes):
        return 1
    return 3 if any(outcome.problems for outcome in outcomes) else 0
