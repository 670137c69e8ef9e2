"""The ``stripescan`` command: one subcommand per workflow, each a thin layer over the library."""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

from stripescan import __version__


def _simulate(args: argparse.Namespace) -> int:
    from stripescan.scene import load_scene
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

    def progress(done: int, total: int) -> None:
        if not args.quiet:
            print(f"\rsweep {done}/{total}", end="" if done < total else "\n", file=sys.stderr)

    summary = simulate(scene, args.out, seed=args.seed, progress=progress)
    per_frame_ms = 1000 * summary.render_seconds / max(summary.frames, 1)
    print(
        f"{args.out}: {summary.sweeps} sweeps, {summary.frames} frames "
        f"({per_frame_ms:.1f} ms rendering per frame), {summary.stripe_points} true stripe "
        f"points in {summary.voxels} voxels, {summary.obstacle_voxels} of them on obstacles"
    )
    return 0


def _info(args: argparse.Namespace) -> int:
    from drivers.session import SessionReader

    session = SessionReader(args.session)
    sweeps = session.sweeps()
    print(
        f"{session.path}: rig {session.rig_name!r}, status {session.status}, "
        f"{len(session)} frames in {len(sweeps)} sweeps"
    )
    for spec in session.cameras:
        count = sum(f.camera == spec.id for f in session.frames)
        print(
            f"  {spec.id}: {spec.width}x{spec.height} {spec.pixel_format}, "
            f"exposure {spec.exposure_us:g} us, {count} frames"
        )
    print(f"  lasers: {', '.join(str(k) for k in session.lasers)}")
    for warning in session.warnings:
        print(f"  warning: {warning}")
    return 0 if session.complete else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stripescan",
        description="Laser-stripe 3D sensing: capture, calibrate, triangulate into voxels, "
        "and model obstacles with a Growing Neural Gas.",
    )
    parser.add_argument("--version", action="version", version=f"stripescan {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = commands.add_parser(
        "simulate",
        help="render a scene into a recorded session, with its truth",
        description="Render stripe and ambient images of SCENE.yaml as seen by the simulated "
        "rig along the scene's scan path, into a new session folder with the true "
        "stripe centres, 3D points and voxels in truth/.",
    )
    sim.add_argument("scene", type=Path, metavar="SCENE.yaml", help="the scene file")
    sim.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="SESSION",
        help="the session folder to create (must not exist or be empty)",
    )
    sim.add_argument("--seed", type=int, help="noise seed (default: the scene's seed)")
    sim.add_argument("--force", action="store_true", help="replace SESSION if it exists")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")
    sim.set_defaults(run=_simulate)

    info = commands.add_parser(
        "info",
        help="summarise a recorded session",
        description="Print a recorded session's rig, cameras, lasers, frame counts and status; "
        "exit 1 if it was cut off before it completed.",
    )
    info.add_argument("session", type=Path, metavar="SESSION", help="the session folder")
    info.set_defaults(run=_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"stripescan {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
