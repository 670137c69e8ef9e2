"""Simulated sessions for tests: small scenes of the Fig. 10 geometry written on the fly, and
the truth a simulated session carries, frame by frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import simulate
from stripescan.simulator.truth_files import read_true_stripes
from tests.conftest import SCENES


def short_scene(folder: Path, *, sweeps: int = 3, seed: int = 5, **overrides) -> Path:
    """The bundled Fig. 10 scene cut down to ``sweeps`` raster steps 40 mm apart (a file in
    ``folder``); ``overrides`` replace top-level keys of the scene."""
    scene = yaml.safe_load((SCENES / "fig10.yaml").read_text())
    scene["seed"] = seed
    start = 420.0
    scene["path"] = {
        "kind": "raster",
        "height_mm": 1000,
        "x_mm": [start, start + 40 * (sweeps - 1)],
        "step_mm": 40,
        "y_mm": [420],
    }
    scene.update(overrides)
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump(scene, sort_keys=False))
    return path


def floor_and(folder: Path, shape: dict, *, sweeps: int = 1) -> SessionReader:
    """Record the short scan of :func:`short_scene` over the floor and one other ``shape``
    (a scene-file mapping) into ``folder``/session."""
    scene = yaml.safe_load(short_scene(folder, sweeps=sweeps).read_text())
    scene["shapes"] = [s for s in scene["shapes"] if s["name"] == "floor"] + [shape]
    (folder / "scene.yaml").write_text(yaml.safe_dump(scene))
    simulate(load_scene(folder / "scene.yaml"), folder / "session")
    return SessionReader(folder / "session")


def read_truth(session: SessionReader) -> dict[int, dict[str, np.ndarray]]:
    """True stripe centres per frame seq: rows, cols and world points (mm)."""
    truth = read_true_stripes(session.truth_dir)
    return {
        int(seq): {
            "rows": truth.row[truth.seq == seq],
            "cols": truth.col[truth.seq == seq],
            "points": truth.points_mm[truth.seq == seq],
        }
        for seq in np.unique(truth.seq)
    }
