"""``stripescan model``: the obstacles in a voxel PLY file, modelled at several node counts."""

from __future__ import annotations

import argparse
from pathlib import Path

from stripescan.cli.modelling_options import add_modelling_arguments, replay_config, voxel_size_mm


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "model",
        help="model the obstacles in a voxel PLY file at several node counts",
        description="Take the voxels of VOXELS.ply (as triangulate writes it), subtract the "
        "CAD of SCENE.yaml, and model the obstacle voxels with GNG at each node count: writes "
        "model-N.ply, one mesh per obstacle, errors.md and report.yaml into DIR. GNG edges "
        "through the space the cameras saw empty are cut: that space is read from "
        "free-space.ply beside VOXELS.ply (triangulate and replay write it) or --free-space.",
    )
    parser.add_argument("voxels", type=Path, metavar="VOXELS.ply", help="the voxels")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--config", type=Path, metavar="CONFIG.yaml", help="stage parameters")
    parser.add_argument(
        "--free-space",
        type=Path,
        metavar="FREE.ply",
        help="the voxels camera rays crossed (default: free-space.ply beside VOXELS.ply, "
        "when there is one)",
    )
    parser.add_argument(
        "--voxel-mm", type=voxel_size_mm, default=10.0, help="voxel size, mm (default 10)"
    )
    add_modelling_arguments(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.report.replay_report import error_table
    from stripescan.workflows.obstacle_models import model_voxel_file

    modelling = model_voxel_file(
        args.voxels,
        args.out,
        replay_config(args),
        cad_scene=args.cad,
        voxel_mm=args.voxel_mm,
        free_space=args.free_space,
        progress=ProgressBar("models", quiet=args.quiet),
    )
    if not args.quiet:
        print(error_table(modelling), end="")
        print(f"wrote {args.out}")
    return 3 if modelling.problems else 0
