"""The bundled fixtures: small enough to commit, complete, as described, and up to date with
the simulator that recorded them."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
import yaml

from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import VOXELS_FILE, simulate
from tests.conftest import ROOT, SCENES, SESSIONS


def test_fixtures_fit_in_20_mb():
    size = sum(p.stat().st_size for p in (ROOT / "fixtures").rglob("*") if p.is_file())
    assert size < 20e6


@pytest.mark.parametrize("name", ["fig10", "calibration"])
def test_fixture_sessions_are_complete(name):
    session = SessionReader(SESSIONS / name)
    assert session.complete and session.warnings == ()
    assert session.info["metadata"]["scene"] == name
    assert len(session) == 8 * len(session.sweeps())


def test_fig10_obstacle_voxels_seen_are_near_the_papers_count():
    """The paper's Fig. 12 models about 3200 obstacle voxels; one pass over our Fig. 10 sees
    about 2600 (the sides facing away from the path stay unseen)."""
    with open(SESSIONS / "fig10" / "truth" / VOXELS_FILE, newline="") as f:
        roles = [row["role"] for row in csv.DictReader(f)]
    obstacle = roles.count("obstacle")
    assert 2500 <= obstacle <= 3500
    assert roles.count("cad") > obstacle  # the plates and floor are seen too


def test_calibration_target_is_found_in_every_ambient_frame():
    session = SessionReader(SESSIONS / "calibration")
    scene = load_scene(SCENES / "calibration.yaml")
    found = [
        cv2.findChessboardCornersSB(session.read_image(f), scene.target.inner_corners)[0]
        for f in session.frames
        if f.laser == -1
    ]
    assert len(found) == 16 and all(found)


def test_fixture_is_what_the_simulator_renders_now(tmp_path):
    """Sweep 0 of the Fig. 10 fixture, rendered again: the same frames, bar float round-off
    between library builds on a few pixels."""
    scene = yaml.safe_load((SCENES / "fig10.yaml").read_text())
    x0 = scene["path"]["x_mm"][0]
    scene["path"]["x_mm"] = [x0, x0]
    path = tmp_path / "fig10-sweep0.yaml"
    path.write_text(yaml.safe_dump(scene))
    simulate(load_scene(path), tmp_path / "session")
    fresh, fixture = SessionReader(tmp_path / "session"), SessionReader(SESSIONS / "fig10")
    for new, old in zip(fresh.frames, fixture.sweeps()[0], strict=True):
        assert (new.camera, new.laser, new.pose) == (old.camera, old.laser, old.pose)
        difference = np.abs(fresh.read_image(new).astype(int) - fixture.read_image(old))
        assert difference.max() <= 1 and np.mean(difference > 0) < 1e-3
