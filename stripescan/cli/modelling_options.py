"""The options the commands that model share (replay, model, demo, triangulate, scan): the CAD, the
node counts, the voxel size, the replay configuration, and replaying one session in this
process."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stripescan.config.replay_config import ReplayConfig
    from stripescan.report.rerun_log import RerunTarget


def add_modelling_arguments(parser: argparse.ArgumentParser, *, quiet: bool = True) -> None:
    """``--cad`` and ``--nodes``, and ``--quiet`` unless the command has its own."""
    parser.add_argument(
        "--cad", type=Path, metavar="SCENE.yaml", help="the known structure (role: cad shapes)"
    )
    parser.add_argument(
        "--nodes",
        type=node_counts,
        metavar="N,N,...",
        help="GNG node counts (default: the configuration's, 250)",
    )
    if quiet:
        parser.add_argument("--quiet", action="store_true", help="no progress or summary")


def add_rerun_arguments(parser: argparse.ArgumentParser, where: str) -> None:
    """``--rerun`` (a recording into ``where``) and ``--rerun-connect`` (to a viewer)."""
    parser.add_argument(
        "--rerun",
        action="store_true",
        help=f"log each sweep and the model to a Rerun recording, {where}",
    )
    parser.add_argument(
        "--rerun-connect",
        metavar="URL",
        help="also stream the recording to a Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy)",
    )


def rerun_target(args: argparse.Namespace) -> RerunTarget | None:
    """Where ``--rerun`` and ``--rerun-connect`` send the recording, None for nowhere."""
    from stripescan.report.rerun_log import RerunTarget

    if not args.rerun and args.rerun_connect is None:
        return None
    return RerunTarget(file=args.rerun, connect=args.rerun_connect)


def voxel_size_mm(text: str) -> float:
    """``--voxel-mm``: a voxel's side, a positive finite number of mm."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive voxel size in mm, got {text!r}")
    return value


def node_counts(text: str) -> tuple[int, ...]:
    """``--nodes``: comma-separated node counts of at least 2."""
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected node counts like 50,100,250, got {text!r}"
        ) from None
    if min(counts) < 2:
        raise argparse.ArgumentTypeError(f"node counts must be at least 2, got {text!r}")
    return counts


def replay_config(args: argparse.Namespace) -> ReplayConfig:
    """The replay configuration of ``--config``, with ``--nodes`` over its node counts and
    ``--no-pictures`` over its renderer."""
    from stripescan.config.replay_config import ReplayConfig, load_replay_config

    config = ReplayConfig() if args.config is None else load_replay_config(args.config)
    if args.nodes is not None:
        config = replace(config, model=replace(config.model, nodes=args.nodes))
    if getattr(args, "no_pictures", False):
        config = replace(config, pictures=replace(config.pictures, renderer="none"))
    return config


def replay_one(
    session: Path,
    out: Path,
    config: ReplayConfig,
    args: argparse.Namespace,
    *,
    cad_scene: Path | None = None,
    rerun: RerunTarget | None = None,
) -> int:
    """Replay one session in this process with progress bars and a summary, logging it to
    ``rerun`` when given; the exit status (3 when the replay finished with problems)."""
    from stripescan.cli.progress import ProgressBar
    from stripescan.workflows.replay import replay

    result = replay(
        session,
        out,
        config,
        cad_scene=cad_scene,
        rerun=rerun,
        progress=lambda label: ProgressBar(label, quiet=args.quiet),
        log=(lambda line: None) if args.quiet else print,
    )
    if getattr(args, "verbose", False):
        for cause, count in result.report["stages"]["triangulation"]["rejected"].items():
            print(f"  rejected, {cause}: {count}")
        for note in result.report["notes"]:
            print(f"  note: {note}")
    for problem in result.problems:
        print(f"stripescan {args.command}: problem: {problem}", file=sys.stderr)
    if not args.quiet:
        print(f"report: {result.out / 'report.md'} (and report.yaml)")
    if result.report["pictures"] and not args.quiet:
        print(f"pictures: {', '.join(str(result.out / n) for n in result.report['pictures'])}")
    return 3 if result.problems else 0
