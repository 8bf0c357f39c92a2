import numpy as np
import pytest

from escortctl.method import graph
from escortctl.method.angles import wrap


def test_laplacian_and_pinned_matrix_of_the_paper():
    edges = graph.EdgeList(3, np.array([0, 1]), np.array([1, 2]), np.array([1.0, 1.0]))
    lap = graph.laplacian(edges).toarray()
    np.testing.assert_array_equal(lap, [[1, -1, 0], [-1, 2, -1], [0, -1, 1]])
    h = graph.pinned_matrix(edges, np.array([1.0, 0, 0])).toarray()
    np.testing.assert_array_equal(h, [[2, -1, 0], [-1, 2, -1], [0, -1, 1]])
    # eigenvalues of that H: 2 - 2cos(k pi / 7)-type family; smallest is 0.1981
    assert graph.smallest_eigenvalue(graph.pinned_matrix(edges, np.array([1.0, 0, 0]))) == (
        pytest.approx(0.198062264195, abs=1e-9))


@pytest.mark.parametrize(("kind", "n", "m"), [("path", 5, 4), ("ring", 5, 5), ("star", 5, 4),
                                             ("complete", 5, 10)])
def test_topologies(kind, n, m):
    edges = graph.topology_edges(kind, n)
    assert edges.count == m
    assert (graph.components(edges) == 0).all()
    assert (edges.i != edges.j).all()


def test_components_of_disconnected_graph():
    edges = graph.EdgeList(4, np.array([0, 2]), np.array([1, 3]), np.ones(2))
    labels = graph.components(edges)
    assert labels[0] == labels[1] != labels[2] == labels[3]


def test_even_slots_match_the_paper():
    slots = graph.even_slots(3)
    assert slots[0] - slots[1] == pytest.approx(2 * np.pi / 3)
    assert slots[1] - slots[2] == pytest.approx(2 * np.pi / 3)


def test_wrap_is_half_open():
    np.testing.assert_allclose(wrap(np.array([np.pi, -np.pi, 3 * np.pi, 0.5])),
                               [-np.pi, -np.pi, -np.pi, 0.5])


def test_inconsistent_cycle_is_named():
    ring = graph.topology_edges("ring", 4)
    good = np.full(4, np.pi / 2)  # four quarter turns: sums to 2 pi
    assert graph.inconsistent_cycle(ring, good) is None
    bad = np.array([np.pi / 2, np.pi / 2, np.pi / 2, 1.0])
    nodes, residual = graph.inconsistent_cycle(ring, bad)
    assert nodes[0] == nodes[-1] and sorted(set(nodes)) == [0, 1, 2, 3]
    assert abs(residual) == pytest.approx(abs(wrap(3 * np.pi / 2 + 1.0)))


def test_sparse_eigenvalue_for_large_graphs():
    edges = graph.topology_edges("path", 3000)
    links = np.zeros(3000)
    links[0] = 1.0
    value = graph.smallest_eigenvalue(graph.pinned_matrix(edges, links))
    # path pinned at one end: lambda_min = 2 - 2 cos(pi / (2n + 1))
    assert value == pytest.approx(2 - 2 * np.cos(np.pi / 6001), rel=1e-6)


@pytest.mark.parametrize(("kind", "n", "exact"), [
    ("ring", 3000, 2 - 2 * np.cos(2 * np.pi / 3000)),
    ("path", 2500, 2 - 2 * np.cos(np.pi / 2500)),
    ("ring", 12, 2 - 2 * np.cos(2 * np.pi / 12))])
def test_algebraic_connectivity_sparse_and_dense(kind, n, exact):
    # Above DENSE_UP_TO lambda_2 comes from the grounded Laplacian's pseudo-inverse.
    edges = graph.topology_edges(kind, n)
    assert graph.algebraic_connectivity(edges) == pytest.approx(exact, rel=1e-5)
    apart = graph.EdgeList(n, edges.i[1:-1], edges.j[1:-1], edges.w[1:-1])
    assert graph.algebraic_connectivity(apart) == pytest.approx(0.0, abs=1e-9)
