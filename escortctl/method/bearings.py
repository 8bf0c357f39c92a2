r"""Continuous bearings: the paper's reading of (18) (``control.bearings: continuous``).

(18) sums e_i = sum_j a_ij (phi_i - phi_j - delta_ij) over raw differences, and (16)
differentiates phi_i, so the paper's bearings are continuous real angles. The proof's last
step, e_i = 0 for every i implies phi_i - phi_j = delta_ij, holds for such angles on any
connected graph once the spacings add up to exactly 0 around every cycle: with delta_ij =
s_i - s_j for slots s, e = L (phi - s) (L the weighted Laplacian), and e = 0 puts phi - s in
the kernel of L, a constant. escortctl's default wraps each edge term instead
(:func:`escortctl.method.controller.commands`), which is the physical spacing error but has
twisted equilibria on graphs with cycles (docs/twisted-states.md).

Bearings from atan2 jump by 2 pi each lap, so this module lifts them step by step,
psi_i(k) = psi_i(k-1) + wrap(phi_i(k) - psi_i(k-1)) (:func:`lift`: continuous as long as no
robot turns half a lap about its estimate in one step), and gives each robot a slot s_i
(:func:`slots`). The spacings are only given mod 2 pi (validation checks the cycles' sums mod
2 pi), so the slots are built along a breadth-first spanning forest of the edges in force
(:func:`escortctl.method.graph.cycles`'s), such that every tree edge starts with its wrapped
error: psi_i - s_i - (psi_j - s_j) = wrap(psi_i - psi_j - delta_ij). Then

    e_i = sum_j a_ij ((psi_i - s_i) - (psi_j - s_j)),

every slot difference s_i - s_j is delta_ij mod 2 pi, and a cycle's edges start with errors
that add up to exactly 0: a start that the wrapped law would hold twisted (winding q) has
one edge off its spacing by about 2 pi q here, which the law unwinds. On a tree the two
readings start alike and differ only if an edge error passes pi. After a failure the slots
are built again on the graph in force (the spacings may have changed), from the bearings as
last lifted, those of the step before the failure's: both engines build them there, between
steps (the compiled kernel lifts each bearing inside its step, in pass 1).
"""

from __future__ import annotations

import numpy as np

from escortctl.method import graph
from escortctl.method.angles import wrap


def lift(previous: np.ndarray, bearing: np.ndarray) -> np.ndarray:
    """psi(k) from psi(k-1) and the bearings phi(k) in [-pi, pi): the nearest continuation."""
    return previous + wrap(bearing - previous)


def slots(lifted: np.ndarray, edges: graph.EdgeList, delta: np.ndarray,
          previous: np.ndarray | None = None) -> np.ndarray:
    """Slots s, ``(B, n)``, for lifted bearings ``(B, n)`` and the edges in force with their
    spacings delta_ij: every edge of the breadth-first forest starts at its wrapped error
    (module docstring). Each root keeps its ``previous`` slot (built again after a failure:
    the offsets psi_i - s_i go on from where they were), else its slot is its bearing; so is a
    robot's with no edge in force."""
    forest = graph.cycles(edges)
    offset = np.zeros_like(lifted)  # psi_i - s_i; at each root 0, or as it was
    if previous is not None:
        roots = forest.parent < 0
        offset[:, roots] = lifted[:, roots] - previous[:, roots]
    for level in forest.levels:  # depth 1, 2, ... (the roots are not in them)
        parent, edge = forest.parent[level], forest.parent_edge[level]
        # edge k = (i_k, j_k): its error x_k = offset[i_k] - offset[j_k]; the node is j_k
        # when the sign is -1 (reached from i_k), i_k when +1.
        error = wrap(lifted[:, edges.i[edge]] - lifted[:, edges.j[edge]] - delta[edge])
        offset[:, level] = offset[:, parent] + forest.parent_sign[level] * error
    return lifted - offset
