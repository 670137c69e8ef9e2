"""A GNG graph as obstacles (connected components) and polygon patches (triangles)."""

from __future__ import annotations

import numpy as np
import pytest

from modeling.gng import GrowingNeuralGas
from modeling.patches import model_graph


def test_components_are_clusters_and_triangles_are_patches():
    # Nodes 0-3: two triangles sharing edge 1-2; nodes 4-6: a chain; node 7: alone.
    edges = np.array([[0, 1], [1, 2], [2, 0], [1, 3], [3, 2], [4, 5], [6, 5]])
    model = model_graph(8, edges)
    assert model.n_clusters == 3
    assert model.cluster.tolist() == [0, 0, 0, 0, 1, 1, 1, 2]
    assert model.triangles.tolist() == [[0, 1, 2], [1, 2, 3]]


def test_left_out_nodes_take_their_edges_with_them():
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 4]])
    keep = np.array([True, True, True, False, True])
    model = model_graph(5, edges, keep)
    assert model.cluster.tolist() == [0, 0, 0, -1, 1]
    assert model.triangles.tolist() == [[0, 1, 2]]


def test_bad_edges_are_refused():
    with pytest.raises(ValueError, match="node indices"):
        model_graph(3, np.array([[0, 3]]))


def test_a_gng_of_two_boxes_makes_two_obstacles_with_patches():
    rng = np.random.default_rng(2)
    boxes = [rng.uniform(0, 50, (3000, 3)), rng.uniform(0, 50, (3000, 3)) + [300, 0, 0]]
    points = np.vstack(boxes)
    gng = GrowingNeuralGas(60, n_signals=80_000, random_state=1).fit(points)
    winners = np.zeros(len(gng.nodes_), dtype=bool)
    winners[np.unique(gng.predict(points))] = True
    model = model_graph(len(gng.nodes_), gng.edges_, winners)
    assert model.n_clusters == 2
    sides = gng.nodes_[winners, 0] > 150
    labels = model.cluster[winners]
    assert len(set(labels[sides])) == 1 and len(set(labels[~sides])) == 1
    assert len(model.triangles) > 10
