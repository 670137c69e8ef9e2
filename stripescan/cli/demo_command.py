"""``stripescan demo``: replay the bundled Fig. 10 session."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import stripescan
from stripescan.cli.modelling_options import replay_one

# The bundled session sits beside the package in a source checkout (pip install -e .).
BUNDLED_SESSION = Path(stripescan.__file__).resolve().parents[1] / "fixtures/sessions/fig10"


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "demo",
        help="replay the bundled Fig. 10 session into ./demo-out and say where the report is",
        description="Replay the bundled Fig. 10 session (a cylinder and a cube among known "
        "plates, 23 sweeps) end to end at 50, 100, 150, 200 and 250 nodes into DIR.",
    )
    parser.add_argument("--out", type=Path, default=Path("demo-out"), metavar="DIR")
    parser.add_argument("--quiet", action="store_true", help="no progress or summary")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.config.replay_config import ModelSettings, ReplayConfig

    if not BUNDLED_SESSION.is_dir():
        print(
            f"stripescan demo: the bundled session is not at {BUNDLED_SESSION}; the demo runs "
            "from a source checkout (pip install -e .)",
            file=sys.stderr,
        )
        return 2
    config = ReplayConfig(model=ModelSettings(nodes=(50, 100, 150, 200, 250)))
    return replay_one(BUNDLED_SESSION, args.out, config, args)
