"""``stripescan triangulate``: a session's stripe images to world points and voxels."""

from __future__ import annotations

import argparse
from pathlib import Path

from stripescan.cli.modelling_options import voxel_size_mm
from stripescan.triangulation.stripe_settings import METHODS, StripeSettings


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "triangulate",
        help="turn a session's stripe images into world points and voxels",
        description="Extract the stripe of every laser frame against its sweep's ambient "
        "frame, triangulate it on the calibrated laser plane, cross-check the two cameras, "
        "carry the points into the world frame and voxelise them; write points.ply (with "
        "camera, laser and sweep per point) and voxels.ply (hits per voxel) into DIR. Exits 3 "
        "when no point was found, or none lies inside the configured voxel bounds.",
    )
    parser.add_argument("session", type=Path, metavar="SESSION", help="the session folder")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--config",
        type=Path,
        metavar="CONFIG.yaml",
        help="a replay configuration: its triangulation and voxels sections (the options "
        "below override it)",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        help=f"stripe centre method (default {StripeSettings.method})",
    )
    parser.add_argument("--voxel-mm", type=voxel_size_mm, help="voxel size, mm (default 10)")
    parser.add_argument("--min-hits", type=int, help="points a voxel needs to count (default 1)")
    parser.add_argument(
        "--no-cross-check", action="store_true", help="keep points the cameras disagree on"
    )
    parser.add_argument("--force", action="store_true", help="replace existing PLY files")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from stripescan.cli.progress import ProgressBar
    from stripescan.config.replay_config import ReplayConfig, load_replay_config
    from stripescan.workflows.session_triangulation import (
        triangulate_into,
        triangulation_problems,
    )

    config = ReplayConfig() if args.config is None else load_replay_config(args.config)
    settings = config.triangulation
    if args.method is not None:
        settings = replace(settings, stripes=replace(settings.stripes, method=args.method))
    if args.voxel_mm is not None:
        settings = replace(settings, lattice=replace(settings.lattice, voxel_mm=args.voxel_mm))
    if args.no_cross_check:
        settings = replace(settings, cross_check=False)
    min_hits = config.voxels.min_hits if args.min_hits is None else args.min_hits
    result, voxels, files = triangulate_into(
        args.session,
        args.out,
        settings,
        min_hits=min_hits,
        force=args.force,
        progress=ProgressBar("sweeps", quiet=args.quiet),
    )
    print(
        f"{args.session}: {result.frames} frames -> {len(result.points)} points, "
        f"{len(voxels)} voxels of {settings.lattice.voxel_mm:g} mm with >= {min_hits} "
        f"hits, in {result.seconds:.1f} s"
    )
    print(f"  measured from a clipped core: {result.clipped} lines")
    for cause, count in sorted(result.rejected.items()):
        print(f"  rejected, {cause}: {count}")
    for gap in result.gaps:
        print(f"  skipped frame {gap.seq} ({gap.file}): {gap.reason}")
    written = " and ".join(str(args.out / name) for name in files.values()) or "nothing: no points"
    print(f"  wrote {written}")
    problems = triangulation_problems(result, settings)
    for problem in problems:
        print(f"  problem: {problem}")
    return 3 if problems else 0
