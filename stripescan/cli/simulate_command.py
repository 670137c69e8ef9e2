"""``stripescan simulate``: render a scene as the simulated rig records it."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from stripescan.drivers.image_storage import IMAGE_FORMATS


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "simulate",
        help="render a scene into a recorded session, with its truth",
        description="Render stripe and ambient images of SCENE.yaml as seen by the simulated "
        "rig along the scene's scan path, into a new session folder with the true "
        "stripe centres, 3D points and voxels in truth/.",
    )
    parser.add_argument("scene", type=Path, metavar="SCENE.yaml", help="the scene file")
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="SESSION",
        help="the session folder to create (must not exist or be empty)",
    )
    parser.add_argument("--seed", type=int, help="noise seed (default: the scene's seed)")
    parser.add_argument(
        "--lasers-together",
        action="store_true",
        help="sweep with every laser on at once (an ambient frame and one lit frame per camera "
        "and sweep) instead of one laser after another",
    )
    parser.add_argument(
        "--images",
        choices=IMAGE_FORMATS,
        default="png",
        help="how the images are stored: png (small) or netpbm (PGM/PPM: five times the disk, "
        "a twentieth of the time to read and decode; default: %(default)s)",
    )
    parser.add_argument("--force", action="store_true", help="replace SESSION if it exists")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.scene import load_scene
    from stripescan.simulator.record import simulate

    scene = load_scene(args.scene)
    if args.out.exists() and any(args.out.iterdir()):
        if not args.force:
            print(
                f"stripescan simulate: {args.out} exists and is not empty "
                "(give --force to replace it)",
                file=sys.stderr,
            )
            return 2
        shutil.rmtree(args.out)

    progress = ProgressBar("sweeps", quiet=args.quiet)
    summary = simulate(
        scene,
        args.out,
        seed=args.seed,
        progress=progress,
        together=args.lasers_together,
        images=args.images,
    )
    per_frame_ms = 1000 * summary.render_seconds / max(summary.frames, 1)
    print(
        f"{args.out}: {summary.sweeps} sweeps, {summary.frames} frames "
        f"({per_frame_ms:.1f} ms rendering per frame), {summary.stripe_points} true stripe "
        f"points in {summary.voxels} voxels, {summary.obstacle_voxels} of them on obstacles"
    )
    return 0
