"""The replay configuration file: defaults written out, read back, and every bad key named."""

from __future__ import annotations

import pytest
import yaml

from stripescan.config.replay_config import (
    ReplayConfig,
    default_config_text,
    gng_defaults,
    load_replay_config,
)
from stripescan.utils.validation import FieldError


def _write(tmp_path, text: str):
    path = tmp_path / "replay.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_printed_defaults_read_back_as_the_defaults(tmp_path):
    text = default_config_text()
    assert load_replay_config(_write(tmp_path, text)) == ReplayConfig()
    data = yaml.safe_load(text)
    assert list(data) == ["triangulation", "voxels", "cad", "density", "gng", "model", "pictures"]
    assert data["triangulation"]["stripes"]["method"] == "gaussian"
    assert data["gng"] == gng_defaults() and "max_nodes" not in data["gng"]


def test_an_empty_file_is_the_defaults(tmp_path):
    assert load_replay_config(_write(tmp_path, "")) == ReplayConfig()


def test_a_partial_file_changes_only_what_it_names(tmp_path):
    config = load_replay_config(
        _write(
            tmp_path,
            "triangulation: {stripes: {method: steger}, cross_check: false, bounds_mm: null}\n"
            "model: {nodes: [50, 100]}\ngng: {insertion_interval: 300, n_signals: 1000}\n",
        )
    )
    assert config.triangulation.stripes.method == "steger"
    assert config.triangulation.stripes.threshold_sigma == 6.0
    assert config.triangulation.cross_check is False and config.triangulation.bounds_mm is None
    assert config.model.nodes == (50, 100) and config.model.seed == 0
    assert config.gng["insertion_interval"] == 300 and config.gng["n_signals"] == 1000
    assert config.gng["epsilon_b"] == 0.05
    assert config.density == ReplayConfig().density


@pytest.mark.parametrize(
    ("text", "field", "expected"),
    [
        ("voxel: {min_hits: 2}\n", "voxel", "a known key"),
        ("triangulation: {stripes: {methods: 1}}\n", "triangulation.stripes.methods", "known"),
        ("triangulation: {stripes: {method: fancy}}\n", "triangulation.stripes", "method must be"),
        ("triangulation: {cross_check: 1}\n", "triangulation.cross_check", "true or false"),
        ("triangulation: {lattice: {voxel_mm: ten}}\n", "triangulation.lattice.voxel_mm", "number"),
        ("triangulation: {bounds_mm: [[0, 0, 0]]}\n", "triangulation.bounds_mm", "2 rows"),
        ("voxels: {min_hits: 0}\n", "voxels", "at least 1"),
        ("model: {nodes: [50, x]}\n", "model.nodes[1]", "an integer"),
        ("model: {nodes: 50}\n", "model.nodes", "a list"),
        ("gng: {insertion_interval: 0.5}\n", "gng.insertion_interval", "an integer"),
        ("gng: {max_nodes: 100}\n", "gng.max_nodes", "known key"),
        ("gng: {epsilon_b: 2.0}\n", "gng", "GrowingNeuralGas accepts"),
        ("pictures: {renderer: vulkan}\n", "pictures", "renderer must be"),
        ("density: [1, 2]\n", "density", "a mapping"),
    ],
)
def test_a_bad_value_names_the_file_and_the_key(tmp_path, text, field, expected):
    path = _write(tmp_path, text)
    with pytest.raises(FieldError) as error:
        load_replay_config(path)
    assert error.value.field == field
    assert expected in str(error.value) and str(path) in str(error.value)


def test_a_yaml_syntax_error_names_the_file(tmp_path):
    path = _write(tmp_path, "model: {nodes: [50\n")
    with pytest.raises(ValueError, match="replay.yaml"):
        load_replay_config(path)
