"""The communication graph: Laplacian L (1), the pinned matrix H = L + diag(a) (2), and
the structural facts the paper relies on (Assumption 1, Lemma 1).

Graphs are edge lists: integer arrays ``i``, ``j`` (each undirected edge once) and weights
``w`` (a_ij = a_ji). Matrices are scipy sparse, so nothing here is O(n^2) in memory; teams
up to :data:`DENSE_UP_TO` robots are also checked with dense numpy (a few kB), so that
``escortctl validate`` need not import scipy (slow to import).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np

from escortctl.method.angles import TWO_PI, wrap

if TYPE_CHECKING:
    import scipy.sparse as sp

#: Teams up to this size: dense H and a union-find for the components, no scipy.
DENSE_UP_TO = 2000
#: :meth:`Cycles.sums` goes node by node (in Python) rather than level by level (numpy calls)
#: when the nodes are fewer than this many times the levels: a level costs about as many
#: numpy calls as 50 nodes cost Python steps.
NODE_BY_NODE = 50
#: lambda_2 densely up to this size: a dense eigvalsh of 1,000 robots takes 0.2-0.5 s, the
#: sparse route below 10 ms (``escortctl analyze`` asks for it).
DENSE_CONNECTIVITY_UP_TO = 300


@dataclass(frozen=True)
class EdgeList:
    """Undirected edges (i[k], j[k]) with weights w[k] over ``n`` nodes."""

    n: int
    i: np.ndarray
    j: np.ndarray
    w: np.ndarray

    @property
    def count(self) -> int:
        return int(self.i.size)


def topology_edges(kind: str, n: int, weight: float = 1.0) -> EdgeList:
    """Edges of a ``path``, ``ring``, ``complete`` or ``star`` (centre node 0) graph."""
    if kind == "path":
        i = np.arange(n - 1)
        j = i + 1
    elif kind == "ring":
        i = np.arange(n)
        j = (i + 1) % n
        if n < 3:
            raise ValueError("a ring needs at least 3 robots")
    elif kind == "star":
        j = np.arange(1, n)
        i = np.zeros_like(j)
    elif kind == "complete":
        i, j = np.triu_indices(n, k=1)
    else:
        raise ValueError(f"unknown topology {kind!r}")
    return EdgeList(n, i.astype(np.int64), j.astype(np.int64), np.full(i.size, float(weight)))


def laplacian(edges: EdgeList) -> sp.csr_matrix:
    """L of (1): l_ii = sum_j a_ij, l_ij = -a_ij."""
    import scipy.sparse as sp

    n = edges.n
    adjacency = sp.coo_matrix(
        (np.concatenate([edges.w, edges.w]),
         (np.concatenate([edges.i, edges.j]), np.concatenate([edges.j, edges.i]))),
        shape=(n, n),
    ).tocsr()
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    return (sp.diags(degree) - adjacency).tocsr()


def pinned_matrix(edges: EdgeList, links: np.ndarray) -> sp.csr_matrix:
    """H = L + diag(a) of (2); ``links`` is a = [a_10, ..., a_n0]."""
    import scipy.sparse as sp

    return (laplacian(edges) + sp.diags(np.asarray(links, dtype=float))).tocsr()


def pinned_dense(edges: EdgeList, links: np.ndarray) -> np.ndarray:
    """H of (2) as a dense array (for small teams)."""
    n = edges.n
    h = np.zeros((n, n))
    np.add.at(h, (edges.i, edges.j), -edges.w)
    np.add.at(h, (edges.j, edges.i), -edges.w)
    degree = np.zeros(n)
    np.add.at(degree, edges.i, edges.w)
    np.add.at(degree, edges.j, edges.w)
    h[np.diag_indices(n)] += degree + np.asarray(links, dtype=float)
    return h


def components(edges: EdgeList) -> np.ndarray:
    """Connected-component label of every node (0, 1, ... in order of their lowest node)."""
    if edges.n <= DENSE_UP_TO:
        parent = list(range(edges.n))

        def root(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for a, b in zip(edges.i.tolist(), edges.j.tolist(), strict=True):
            ra, rb = root(a), root(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
        labels: dict[int, int] = {}
        return np.array([labels.setdefault(root(x), len(labels)) for x in range(edges.n)],
                        dtype=np.int64)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    graph = sp.coo_matrix((np.ones(edges.count), (edges.i, edges.j)), shape=(edges.n, edges.n))
    _, labels = connected_components(graph, directed=False)
    return labels


@dataclass(frozen=True)
class RowSums:
    """A sparse n x m matrix that sums edge (or link) values into robots, in numpy alone.

    Entries are sorted by row, then column (the layout of a CSR matrix: ``row_start``,
    ``column``, ``value``), and :meth:`apply` adds each row's terms one after another in that
    order, starting from 0, exactly as a CSR product and the compiled kernel do, so the three
    agree bit for bit.
    """

    n: int
    m: int
    row: np.ndarray  # (nnz,) the row of each entry
    column: np.ndarray  # (nnz,)
    value: np.ndarray  # (nnz,)
    #: :meth:`apply`'s bins by batch size, made once: the engine applies the same matrix to a
    #: batch of the same size every step.
    _bins: dict[int, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def of(cls, n: int, m: int, row: np.ndarray, column: np.ndarray, value: np.ndarray,
           ) -> RowSums:
        order = np.lexsort((column, row))
        return cls(n, m, row[order].astype(np.int64), column[order].astype(np.int64),
                   np.asarray(value, dtype=float)[order])

    @property
    def row_start(self) -> np.ndarray:
        """CSR row pointers, ``(n + 1,)``."""
        return np.concatenate([[0], np.cumsum(np.bincount(self.row, minlength=self.n))])

    def apply(self, values: np.ndarray) -> np.ndarray:
        """The matrix times ``values`` of shape ``(B, m)``: ``(B, n)``."""
        batch = values.shape[0]
        bins = self._bins.get(batch)
        if bins is None:
            if len(self._bins) > 8:  # a few batch sizes at a time
                self._bins.clear()
            bins = self._bins[batch] = (np.arange(batch)[:, None] * self.n + self.row).ravel()
        terms = self.value * values.take(self.column, axis=1)
        return np.bincount(bins, weights=terms.ravel(), minlength=batch * self.n
                           ).reshape(batch, self.n)

    def toarray(self) -> np.ndarray:
        out = np.zeros((self.n, self.m))
        np.add.at(out, (self.row, self.column), self.value)
        return out


def incidence(edges: EdgeList) -> RowSums:
    """Signed, weighted incidence D (n x m): D[i_k, k] = w_k, D[j_k, k] = -w_k.

    ``D @ x`` for edge values x adds each edge's value to its first robot and subtracts it from
    its second, so the node sums add up to zero exactly (used for e_i of (18)).
    """
    m = edges.count
    return RowSums.of(edges.n, m, np.concatenate([edges.i, edges.j]),
                      np.concatenate([np.arange(m), np.arange(m)]),
                      np.concatenate([edges.w, -edges.w]))


def smallest_eigenvalue(matrix: sp.spmatrix | np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric matrix (Lemma 1: > 0 iff Assumption 1 holds)."""
    n = matrix.shape[0]
    if isinstance(matrix, np.ndarray):
        return float(np.linalg.eigvalsh(matrix)[0])
    if n <= DENSE_UP_TO:
        return float(np.linalg.eigvalsh(matrix.toarray())[0])
    from scipy.sparse.linalg import eigsh

    # Shift-invert around 0 converges in a few iterations for the smallest eigenvalue of an
    # SPD matrix; fall back to plain Lanczos if the factorisation fails (singular H). Six
    # Lanczos vectors and a relative accuracy of 1e-6 are plenty for a number printed with
    # four digits and compared with the rounding level, and three times faster than
    # ARPACK's defaults (a 100,000-robot ring: 0.15 s).
    try:
        return float(eigsh(matrix.tocsc(), k=1, sigma=0.0, which="LM", ncv=min(6, n - 1),
                           tol=1e-6, return_eigenvectors=False)[0])
    except RuntimeError:
        return float(eigsh(matrix, k=1, which="SA", return_eigenvectors=False)[0])


_connectivity: dict[int, tuple[EdgeList, float]] = {}


def algebraic_connectivity(edges: EdgeList) -> float:
    """lambda_2(L), the second smallest eigenvalue of the graph Laplacian (0 if disconnected).

    A large connected graph's is the largest eigenvalue of the pseudo-inverse L+ (the
    smallest, 0, belongs to the constant vector, which L+ maps to 0): each product with L+ is
    one solve with the grounded Laplacian (L without node 0's row and column, positive
    definite), factorised once. Shift-invert around a small negative shift, which was used
    before, separates 0 from a lambda_2 of 4e-9 (a 100,000-robot ring) so badly that ARPACK
    needed 600 iterations; this takes a few. The last graph's value is kept (prediction and
    analysis both ask for it).
    """
    kept = _connectivity.get(id(edges))
    if kept is not None and kept[0] is edges:
        return kept[1]
    value = _algebraic_connectivity(edges)
    _connectivity.clear()
    _connectivity[id(edges)] = (edges, value)
    return value


def _algebraic_connectivity(edges: EdgeList) -> float:
    n = edges.n
    if n < 2:
        return 0.0
    if n <= DENSE_CONNECTIVITY_UP_TO:
        return float(np.linalg.eigvalsh(pinned_dense(edges, np.zeros(n)))[1])
    if components(edges).max() > 0:
        return 0.0
    from scipy.sparse.linalg import LinearOperator, eigsh, splu

    grounded = splu(laplacian(edges)[1:, 1:].tocsc())

    def pseudo_inverse(b: np.ndarray) -> np.ndarray:
        b = np.ravel(b) - np.mean(b)
        x = np.zeros_like(b)
        x[1:] = grounded.solve(b[1:])
        return x - x.mean()

    top = eigsh(LinearOperator((n, n), matvec=pseudo_inverse, dtype=float), k=1, which="LA",
                ncv=6, tol=1e-6, return_eigenvectors=False)[0]
    return float(1.0 / top)


def even_slots(n: int) -> np.ndarray:
    """Slot angles of ``spacing: even``: robot k (0-based) sits at -2*pi*k/n."""
    return -TWO_PI * np.arange(n) / n


@dataclass(frozen=True)
class Cycles:
    """The fundamental cycles of a breadth-first spanning forest: one per edge off the tree.

    The cycle of non-tree edge k = (a, b) runs a -> b along k, then back up and down the tree
    to a. As a signed edge vector c (c_e = +1 when the cycle crosses edge e = (i, j) from i to
    j, -1 the other way) it satisfies B c = 0 for the incidence matrix B, so for any angles
    phi the differences phi_i - phi_j sum to exactly zero around it: c^T B^T phi = 0. The
    vectors of the |E| - n + 1 cycles (one per component less) are a basis of the cycle space.

    :meth:`sums` gives c^T x for every cycle and any edge values x ``(..., m)`` at once: with
    U_v the signed sum of x along the tree path from node v to its root (computed level by
    level), c_k^T x = x_k + U_b - U_a.
    """

    n: int
    tree: np.ndarray  # (m,) bool: the edge is in the spanning forest
    parent: np.ndarray  # (n,) parent node in the forest, -1 at a root
    parent_edge: np.ndarray  # (n,) the tree edge to the parent, -1 at a root
    parent_sign: np.ndarray  # (n,) +1 when that edge is (node, parent), -1 when (parent, node)
    levels: tuple[np.ndarray, ...]  # nodes by depth, roots excluded
    closing: np.ndarray  # (c,) the non-tree edge of each cycle
    edge_i: np.ndarray
    edge_j: np.ndarray

    @property
    def count(self) -> int:
        return int(self.closing.size)

    def sums(self, values: np.ndarray) -> np.ndarray:
        """c^T x for every cycle: ``values`` ``(..., m)`` -> ``(..., c)``."""
        up = np.zeros((*values.shape[:-1], self.n))
        rows = int(np.prod(values.shape[:-1]))
        if rows * (self.n - len(self.levels)) < NODE_BY_NODE * len(self.levels):
            # A deep forest (a ring of n robots has n / 2 levels): node by node, parents
            # first, each U_v by the very expression of the levels' (the same bits).
            nodes = np.concatenate(self.levels) if self.levels else np.zeros(0, np.int64)
            steps = list(zip(nodes.tolist(), self.parent[nodes].tolist(),
                             self.parent_sign[nodes].tolist(),
                             self.parent_edge[nodes].tolist(), strict=True))
            flat_up = up.reshape(rows, self.n)
            flat_values = values.reshape(rows, values.shape[-1])
            for row in range(rows):
                u, x = flat_up[row].tolist(), flat_values[row].tolist()
                for node, above, sign, edge in steps:
                    u[node] = u[above] + sign * x[edge]
                flat_up[row] = u
        else:
            for nodes in self.levels:
                up[..., nodes] = (up[..., self.parent[nodes]] + self.parent_sign[nodes]
                                  * values[..., self.parent_edge[nodes]])
        a, b = self.edge_i[self.closing], self.edge_j[self.closing]
        return values[..., self.closing] + up[..., b] - up[..., a]

    def edges_of(self, k: int) -> np.ndarray:
        """The edges around cycle ``k`` (its closing edge first)."""
        up_a, up_b, common = self._paths(k)
        path = up_b[: up_b.index(common)] + up_a[: up_a.index(common)]
        return np.array([int(self.closing[k])] + [int(self.parent_edge[x]) for x in path])

    def nodes_of(self, k: int) -> list[int]:
        """The nodes around cycle ``k``: a, b, up to the common ancestor, down to a."""
        up_a, up_b, common = self._paths(k)
        back = up_b[: up_b.index(common) + 1] + up_a[: up_a.index(common)][::-1]  # b ... a
        return [up_a[0], *back[:-1]]

    def _paths(self, k: int) -> tuple[list[int], list[int], int]:
        """The tree paths from the closing edge's ends a and b to the root, and where they
        meet."""
        up_a = self._to_root(int(self.edge_i[self.closing[k]]))
        up_b = self._to_root(int(self.edge_j[self.closing[k]]))
        ancestors = set(up_a)
        return up_a, up_b, next(x for x in up_b if x in ancestors)

    def _to_root(self, node: int) -> list[int]:
        out = [node]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        return out


def cycles(edges: EdgeList) -> Cycles:
    """The fundamental cycles of ``edges`` relative to a breadth-first spanning forest: from
    each node not yet reached, in ascending order, a breadth-first search that meets each
    node's edges in the order of the edge list. Up to :data:`DENSE_UP_TO` robots in Python,
    beyond with scipy's compiled search (the same forest: ``tests/test_graph.py``; a ring of
    100,000 robots took 0.37 s in Python)."""
    if edges.n <= DENSE_UP_TO:
        parent, parent_edge, parent_sign, depth, tree = _forest(edges)
    else:
        parent, parent_edge, parent_sign, depth, tree = _forest_compiled(edges)
    order = np.argsort(depth, kind="stable")
    cuts = np.searchsorted(depth[order], np.arange(1, int(depth.max(initial=0)) + 2)).tolist()
    # (slices: np.split costs 3 us a piece, 0.14 s for the 50,000 levels of a ring)
    levels = tuple(order[a:z] for a, z in pairwise(cuts) if z > a)
    return Cycles(edges.n, tree, parent, parent_edge, parent_sign, levels,
                  np.flatnonzero(~tree), edges.i, edges.j)


Forest = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _forest(edges: EdgeList) -> Forest:
    """The breadth-first forest of :func:`cycles`: each node's parent, the tree edge to it
    and that edge's sign, its depth, and which edges are in the forest."""
    n = edges.n
    neighbours: list[list[tuple[int, int, int]]] = [[] for _ in range(n)]
    for k, (a, b) in enumerate(zip(edges.i.tolist(), edges.j.tolist(), strict=True)):
        neighbours[a].append((b, k, -1))  # reaching b from a: edge (a, b) is (parent, node)
        neighbours[b].append((a, k, 1))
    parent = np.full(n, -1, dtype=np.int64)
    parent_edge = np.full(n, -1, dtype=np.int64)
    parent_sign = np.zeros(n)
    depth = np.full(n, -1, dtype=np.int64)
    tree = np.zeros(edges.count, dtype=bool)
    for root in range(n):
        if depth[root] >= 0:
            continue
        depth[root] = 0
        queue = deque([root])
        while queue:
            a = queue.popleft()
            for b, k, sign in neighbours[a]:
                if depth[b] < 0:
                    depth[b] = depth[a] + 1
                    parent[b], parent_edge[b], parent_sign[b] = a, k, sign
                    tree[k] = True
                    queue.append(b)
    return parent, parent_edge, parent_sign, depth, tree


def _forest_compiled(edges: EdgeList) -> Forest:
    """:func:`_forest` with scipy's breadth-first search, the same forest.

    Each node's neighbours are stored in the order :func:`_forest` appends them (edge by
    edge, the i end first), in a CSR matrix built by hand, which scipy's search walks in
    storage order. One search from an extra node whose neighbours are the components' lowest
    nodes, in ascending order, stands for one search per component in turn: the components
    never meet, so each one's nodes enter the queue in the order its own search would put
    them. A node's parent is then the first node of the queue with an edge to it, and its
    tree edge the first such edge of the parent's."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order

    n, m = edges.n, edges.count
    rows = np.empty(2 * m, dtype=np.int64)
    rows[0::2], rows[1::2] = edges.i, edges.j
    cols = np.empty(2 * m, dtype=np.int64)
    cols[0::2], cols[1::2] = edges.j, edges.i
    kept = np.argsort(rows, kind="stable")  # by node, in the order of appending
    rows, cols = rows[kept], cols[kept]
    edge, sign = kept // 2, np.where(kept % 2 == 0, -1.0, 1.0)
    labels = components(edges)
    roots = np.unique(labels, return_index=True)[1]  # (numbered in order of the lowest)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n)),
                             [2 * m + roots.size]])
    graph = sp.csr_matrix((np.ones(2 * m + roots.size), np.concatenate([cols, roots]), indptr),
                          shape=(n + 1, n + 1))
    queue, before = breadth_first_order(graph, n, directed=True, return_predecessors=True)
    parent = before[:n].astype(np.int64)
    parent[parent == n] = -1  # the roots
    # each node's tree edge: the first entry of its parent's row that reaches it
    leads = np.flatnonzero((parent[cols] == rows) & (parent[cols] >= 0))
    reached, first = np.unique(cols[leads], return_index=True)
    parent_edge = np.full(n, -1, dtype=np.int64)
    parent_sign = np.zeros(n)
    parent_edge[reached] = edge[leads[first]]
    parent_sign[reached] = sign[leads[first]]
    tree = np.zeros(m, dtype=bool)
    tree[parent_edge[reached]] = True
    depth = np.zeros(n + 1, dtype=np.int64)
    for node in queue[1:].tolist():  # (in queue order: a parent before its children)
        depth[node] = depth[before[node]] + 1
    return parent, parent_edge, parent_sign, depth[:n] - 1, tree


def inconsistent_cycle(edges: EdgeList, delta: np.ndarray, tol: float = 1e-9,
                       ) -> tuple[list[int], float] | None:
    """A cycle whose spacings do not sum to 0 mod 2*pi, or None if all are consistent.

    (17) asks phi_i - phi_j = delta_ij on every edge; around a cycle the left sides sum to zero
    exactly (:class:`Cycles`), so the deltas must sum to 0 mod 2*pi too, and it suffices to
    check the fundamental cycles. Returns the cycle's nodes (first node repeated at the end)
    and its wrapped sum.
    """
    basis = cycles(edges)
    # Listed against the cycle's orientation (a, then down the tree path, b, back over the
    # closing edge), so the residual is the sum of -c^T delta.
    residual = wrap(-basis.sums(delta))
    bad = np.flatnonzero(np.abs(residual) > tol)
    if bad.size == 0:
        return None
    k = int(bad[0])
    nodes = basis.nodes_of(k)
    return [nodes[0], *nodes[:0:-1], nodes[0]], float(residual[k])
