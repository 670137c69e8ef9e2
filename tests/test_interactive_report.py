"""report.html: one self-contained file that opens offline in headless Chromium with no console
errors and draws the voxels, the objects and the model in WebGL."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from stripescan.config.replay_config import ReplayConfig
from stripescan.workflows.replay import replay
from tests.conftest import SESSIONS
from tests.helpers.headless_chromium import open_page

CONFIG = ReplayConfig()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "fig10"
    config = replace(CONFIG, model=replace(CONFIG.model, nodes=(50, 250)))
    result = replay(SESSIONS / "fig10", out, config)
    assert result.report["files"]["interactive"] == "report.html"
    return out / "report.html"


def test_the_page_holds_everything_it_needs(report):
    text = report.read_text(encoding="utf-8")
    # No script or style loaded from elsewhere: plotly's own code is in the page.
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=", text)
    assert "Plotly.newPlot" in text and "object 1 voxels" in text and "model, 250 nodes" in text


def test_headless_chromium_opens_it_without_errors_and_draws_the_objects(report):
    page = open_page(report)
    errors = [m for m in page.console if re.search(r"error|uncaught|not supported", m, re.I)]
    assert errors == [], errors
    assert 'class="gl-container"' in page.dom  # plotly's WebGL scene was made
    for name in ("CAD voxels", "object 0 voxels", "object 1 voxels", "model, 250 nodes"):
        assert name in page.dom
    # The first two objects' colours (the meshes' and pictures' palette) are drawn, many pixels
    # of each: the scene was rendered, not only laid out.
    image = page.screenshot.astype(int)
    for colour in ((31, 119, 180), (255, 127, 14)):
        close = np.abs(image - colour).sum(axis=2) < 60
        assert np.count_nonzero(close) > 2000, colour
