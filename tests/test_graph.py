import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from netmarl.graph import AgentGraph


def test_chain_neighbours_and_distances():
    g = AgentGraph.chain(8)
    assert g.neighbors[0] == (1,) and g.neighbors[7] == (6,) and g.neighbors[3] == (2, 4)
    i, j = np.indices((8, 8))
    np.testing.assert_array_equal(g.distances, np.abs(i - j))
    assert g.is_symmetric


@given(st.integers(1, 6), st.integers(1, 6))
def test_grid_distances_are_manhattan(n_rows, n_cols):
    g = AgentGraph.grid(n_rows, n_cols)
    k = np.arange(n_rows * n_cols)
    r, c = k // n_cols, k % n_cols
    manhattan = np.abs(r[:, None] - r[None, :]) + np.abs(c[:, None] - c[None, :])
    np.testing.assert_array_equal(g.distances, manhattan)


def test_grid_neighbour_order_matches_reference():
    # docs/environments.md, "ATSC Grid: neighbours and distances": N, E, S, W, skipping missing
    # sides.
    g = AgentGraph.grid(5, 5)
    names = lambda a: [g.agent_ids[j] for j in g.listed_neighbors[g.index[a]]]  # noqa: E731
    assert names("nt1") == ["nt6", "nt2"]
    assert names("nt5") == ["nt10", "nt4"]
    assert names("nt21") == ["nt22", "nt16"]
    assert names("nt25") == ["nt20", "nt24"]
    assert names("nt10") == ["nt15", "nt5", "nt9"]
    assert names("nt22") == ["nt23", "nt17", "nt21"]
    assert names("nt13") == ["nt18", "nt14", "nt8", "nt12"]
    assert sorted(g.degrees.tolist()) == [2] * 4 + [3] * 12 + [4] * 9
    assert g.distances.max() == 8


def test_directed_graph_with_unreachable_pairs():
    g = AgentGraph(["a", "b", "c", "d"], {"a": ["b"], "b": ["c"], "d": []})
    d = g.distances
    assert d[0].tolist() == [0, 1, 2, -1]
    assert d[2].tolist() == [-1, -1, 0, -1]
    assert d[3].tolist() == [-1, -1, -1, 0]
    assert not g.is_symmetric
    assert g.adjacency[0, 1] and not g.adjacency[1, 0]


def test_padded_neighbour_index_and_k_hop():
    g = AgentGraph.chain(5)
    index, mask = g.neighbor_index()
    assert index.shape == mask.shape == (5, 2)
    assert mask.sum() == 8
    assert index[0].tolist() == [1, 0] and mask[0].tolist() == [True, False]
    g2 = g.k_hop(2)
    assert g2.neighbors[2] == (0, 1, 3, 4)
    assert g2.neighbors[0] == (1, 2)
    # listed order is kept separately from the model's ascending order
    grid = AgentGraph.grid(3, 3)
    li, _ = grid.neighbor_index("listed")
    ai, _ = grid.neighbor_index("ascending")
    assert li[4].tolist() == [7, 5, 1, 3] and ai[4].tolist() == [1, 3, 5, 7]


@pytest.mark.parametrize("neighbors, message", [
    ({"a": ["z"]}, "unknown neighbour id 'z'"),
    ({"a": ["a"]}, "self-loop"),
    ({"a": ["b", "b"]}, "lists neighbour 'b' twice"),
    ({"q": ["a"]}, "unknown agent id 'q'"),
])
def test_validation_errors(neighbors, message):
    with pytest.raises(ValueError, match=message):
        AgentGraph(["a", "b"], neighbors)
