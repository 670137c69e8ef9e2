"""``stripescan info``: summarise a recorded session."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "info",
        help="summarise a recorded session",
        description="Print a recorded session's rig, cameras, lasers, frame counts, status and "
        "calibration; exit 1 if it was cut off before it completed or its calibration is "
        "missing or does not cover its cameras and lasers.",
    )
    parser.add_argument("session", type=Path, metavar="SESSION", help="the session folder")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.drivers.session import SessionReader
    from stripescan.utils.validation import FieldError
    from stripescan.workflows.session_triangulation import session_calibration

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
    if session.source is not None:
        lossy = ", lossy (JPEG) frames" if session.source["lossy"] else ""
        print(f"  imported by {session.source['importer']} from {session.source['from']}{lossy}")
    for warning in session.warnings:
        print(f"  warning: {warning}")
    try:
        rig = session_calibration(session)
    except (FieldError, OSError) as error:
        print(f"  calibration: unusable: {error}")
        return 1
    print(f"  calibration: rig {rig.name!r}, {len(rig.cameras)} cameras, {len(rig.lasers)} lasers")
    return 0 if session.complete else 1
