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


def _random_graph(rng: np.random.Generator, deep: bool) -> graph.EdgeList:
    """Edges in any order, repeated and self-looped some of the time, several components;
    ``deep``: a path with a few chords (half as many levels as nodes)."""
    n = int(rng.integers(1, 70))
    if deep:
        i, j = np.arange(n - 1), np.arange(1, n)
        chords = int(rng.integers(0, 4))
        i, j = np.r_[i, rng.integers(0, n, chords)], np.r_[j, rng.integers(0, n, chords)]
    else:
        m = int(rng.integers(0, 3 * n))
        i, j = rng.integers(0, n, m), rng.integers(0, n, m)
    return graph.EdgeList(n, i, j, np.ones(i.size))


def test_the_compiled_forest_is_the_python_forest():
    rng = np.random.default_rng(3)
    for trial in range(300):
        edges = _random_graph(rng, trial % 3 == 0)
        python, compiled = graph._forest(edges), graph._forest_compiled(edges)
        for name, a, b in zip(("parent", "edge", "sign", "depth", "tree"), python, compiled,
                              strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b), (trial, name)


def test_the_cycle_sums_node_by_node_are_the_levels_sums(monkeypatch):
    rng = np.random.default_rng(4)
    for trial in range(150):
        basis = graph.cycles(_random_graph(rng, trial % 2 == 0))
        m = basis.edge_i.size
        for shape in ((m,), (3, m), (2, 2, m), (0, m)):
            x = rng.normal(size=shape)
            monkeypatch.setattr(graph, "NODE_BY_NODE", 10**9)
            node_by_node = basis.sums(x)
            monkeypatch.setattr(graph, "NODE_BY_NODE", 0)
            by_levels = basis.sums(x)
            assert node_by_node.shape == by_levels.shape == (*shape[:-1], basis.count)
            np.testing.assert_array_equal(node_by_node, by_levels)
            # c^T x around each cycle, from its edges: the definition
            for k in range(basis.count):
                edges = basis.edges_of(k)
                signs = _signs(basis, k, edges)
                np.testing.assert_allclose(by_levels[..., k], x[..., edges] @ signs,
                                           atol=1e-9)


def _signs(basis: graph.Cycles, k: int, edges: np.ndarray) -> np.ndarray:
    """+1 where cycle k (a -> b over its closing edge, up the tree from b, down to a) crosses
    an edge from its i end to its j end, -1 the other way, for ``edges_of(k)``'s order: the
    closing edge, b's path upwards, a's path upwards."""
    up_a, up_b, common = basis._paths(k)
    upwards = up_b[: up_b.index(common)]  # crossed from the node to its parent
    downwards = up_a[: up_a.index(common)]  # crossed from the parent to the node
    signs = [1.0] + [basis.parent_sign[x] for x in upwards] + [
        -basis.parent_sign[x] for x in downwards]
    assert len(signs) == len(edges)
    return np.array(signs)
