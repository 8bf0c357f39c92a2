"""Separation: how close the robots' bodies come to each other (issue 13).

The paper treats robots as points; real ones are discs. Robot i has a body radius r_i (0: a
point), and the **gap** of robots i and j is

    gap_ij = |q_i - q_j| - r_i - r_j    (m),

the free distance between their discs (their centre distance for points). A pair is in
**contact** (a collision) when gap_ij < 0. Each robot's **nearest-neighbour gap** is
min_j gap_ij, and the team's **minimum gap** is the smallest over all pairs, attained by its
**pair**.

This module is the reference: arrays in, arrays out, no state and no I/O. Positions carry a
leading batch axis, ``(B, n, 2)``, radii are ``(n,)``. Small teams are measured over all
pairs at once (:func:`all_pairs`); larger ones with a k-d tree per batch member
(:func:`nearest`), O(n log n), which returns exactly what :func:`all_pairs` returns.
The compiled engine measures the same with a neighbour list (:mod:`escortctl.engine.proximity`).

Every gap is computed by one expression, :func:`gap`, on the pair in index order (lower index
first), so a pair's gap is the same number whichever robot asks. Ties are broken towards
lower indices: a robot's partner is the lowest-indexed robot at its nearest gap, and the
team's pair is the lexicographically smallest (i, j), i < j, at the minimum gap.
A lone robot has no neighbour: its gap is +inf and its partner -1.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

#: Teams of at most this many robots are measured over all pairs at once.
ALL_PAIRS_UP_TO = 64
#: Batches of teams of at least this many robots, and of at least THREADED_WORK robots in
#: all, are measured one member per core, in threads (the k-d tree's build and queries
#: release the GIL). On this project's 2 cores: a log's 11 samples of 100,000 robots 0.9 s
#: instead of 1.65 s, 201 samples of 1,000 robots 0.12 s instead of 0.20 s, of 500 robots
#: 0.08 s instead of 0.12 s; at 200 robots even, at 65 slower (numpy's calls hold the GIL).
THREADED_FROM = 500
THREADED_WORK = 20_000
#: Neighbours asked of the k-d tree per robot before falling back to a ball query.
_ASK = 4


def gap(lower: np.ndarray, upper: np.ndarray, radius_sum: np.ndarray) -> np.ndarray:
    """The gap |q_upper - q_lower| - (r_lower + r_upper) of pairs given lower index first:
    positions ``(..., 2)``, the radius sums ``(...)``. Always this expression, in this order
    (the compiled engine's twin writes the very same), so both engines agree bit for bit on
    equal positions."""
    offset = upper - lower  # (dx, dy) in one call: the same numbers as one per component
    squares = offset * offset
    return np.sqrt(squares[..., 0] + squares[..., 1]) - radius_sum


@dataclass(frozen=True)
class Nearest:
    """Each robot's nearest neighbour at one instant, per batch member."""

    gap: np.ndarray  # (B, n): m, each robot's nearest-neighbour gap (+inf alone)
    partner: np.ndarray  # (B, n): the neighbour at that gap (-1 alone)

    @property
    def robot(self) -> np.ndarray:
        """(B,): the lower robot of the team's pair: the first robot at the minimum gap."""
        return np.argmin(self.gap, axis=1) if self.gap.shape[1] else np.zeros(0, int)

    @property
    def min_gap(self) -> np.ndarray:
        """(B,): m, the smallest gap over all pairs (+inf for fewer than two robots)."""
        return np.min(self.gap, axis=1, initial=np.inf)

    @property
    def pair(self) -> np.ndarray:
        """(B, 2): the pair (i, j), i < j, at the minimum gap ((-1, -1) for a lone robot)."""
        batch = self.gap.shape[0]
        if self.gap.shape[1] < 2:
            return np.full((batch, 2), -1)
        i = self.robot
        j = self.partner[np.arange(batch), i]
        return np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1)


@dataclass(frozen=True)
class Pairs:
    """Every pair (i, j), i < j, of a team of n robots in lexicographic order, with the index
    arrays that the all-pairs measure needs.

    A team is fixed for a run, so the engine builds this once (:meth:`of`) and measures every
    step with it: making these arrays anew each step (``np.triu_indices`` and friends) was a
    third of the numpy engine's step for 3 robots. The measure is the same either way:
    :func:`gap` on each pair, lower index first, and the same order of the candidates.
    """

    n: int
    lower: np.ndarray  # (P,): i of each pair
    upper: np.ndarray  # (P,): j of each pair
    ends: np.ndarray  # (P, 2): (i, j) of each pair
    both: np.ndarray  # (2P,): lower then upper, to take both ends in one call
    radius_sum: np.ndarray  # (P,): r_i + r_j, m
    #: (n, n - 1): robot i's pairs, in the order of its partners (ascending j != i), and those
    #: partners: row i of the (n, n) matrix of gaps without its diagonal.
    robot_pairs: np.ndarray
    robot_partners: np.ndarray
    bodies: bool  # any r_i > 0: only then can two robots touch

    @classmethod
    def of(cls, radii: np.ndarray) -> Pairs:
        """The pairs of a team with these body radii, ``(n,)`` m."""
        radii = np.asarray(radii, dtype=float)
        n = len(radii)
        lower, upper = np.triu_indices(n, 1)
        index = np.zeros((n, n), dtype=np.int64)
        index[lower, upper] = index[upper, lower] = np.arange(lower.size)
        others = ~np.eye(n, dtype=bool)
        shape = (n, max(n - 1, 0))
        partners = np.broadcast_to(np.arange(n), (n, n))[others].reshape(shape)
        return cls(n, lower, upper, np.stack([lower, upper], axis=1),
                   np.concatenate([lower, upper]), radii[lower] + radii[upper],
                   index[others].reshape(shape), partners, bool(radii.max(initial=0.0) > 0.0))

    def gaps(self, points: np.ndarray) -> np.ndarray:
        """(B, P): every pair's gap by :func:`gap`, lower index first."""
        ends = points.take(self.both, axis=1)  # take: a third of the cost of points[:, i]
        count = self.lower.size
        return gap(ends[:, :count], ends[:, count:], self.radius_sum)

    def nearest_gap(self, gaps: np.ndarray) -> np.ndarray:
        """(B, n): each robot's nearest-neighbour gap, from :meth:`gaps`."""
        return gaps.take(self.robot_pairs, axis=1).min(axis=2)

    def nearest(self, gaps: np.ndarray) -> Nearest:
        """Each robot's nearest neighbour, from :meth:`gaps`: the first partner, so the
        lowest index, at a tie."""
        per_robot = gaps.take(self.robot_pairs, axis=1)
        column = np.argmin(per_robot, axis=2)
        return Nearest(np.take_along_axis(per_robot, column[..., None], 2)[..., 0],
                       self.robot_partners[np.arange(self.n), column])

    def closest(self, gaps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The team's smallest gap ``(B,)`` and its pair ``(B, 2)``, from :meth:`gaps`: the
        first pair at the minimum in lexicographic order, which is :attr:`Nearest.pair`."""
        return gaps.min(axis=1), self.ends.take(gaps.argmin(axis=1), axis=0)

    def contacts(self, gaps: np.ndarray) -> np.ndarray:
        """(K, 3): the pairs in contact (gap < 0), rows (b, i, j), as :func:`contacts`."""
        b, k = np.nonzero(gaps < 0)
        return np.stack([b, self.lower[k], self.upper[k]], axis=1)


def all_pairs(points: np.ndarray, radii: np.ndarray, pairs: Pairs | None = None) -> Nearest:
    """Each robot's nearest neighbour over all pairs (the definition), O(B n^2) memory;
    ``pairs``, the team's :class:`Pairs`, when the caller keeps them."""
    if points.shape[1] < 2:
        return Nearest(np.full(points.shape[:2], np.inf), np.full(points.shape[:2], -1))
    pairs = Pairs.of(radii) if pairs is None else pairs
    return pairs.nearest(pairs.gaps(points))


def _nearest_one(points: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nearest` for one team ``(n, 2)``, n > :data:`ALL_PAIRS_UP_TO`, with a k-d tree.

    The tree's nearest centre j0 gives an upper bound u_i = gap_ij0 on robot i's nearest gap,
    and every j with gap_ij <= u_i has |q_i - q_j| <= u_i + r_i + max r. When the tree's
    :data:`_ASK` nearest centres include one farther than that, they include every robot that
    can be nearest (and every tie); otherwise all robots within it are fetched.
    """
    from scipy.spatial import cKDTree  # here: importing scipy.spatial costs a run 0.2-0.4 s

    n = len(points)
    tree = cKDTree(points)
    ask = min(_ASK, n)
    distance, index = tree.query(points, k=ask)
    me = np.arange(n)[:, None]
    others = index != me  # drop the robot itself (not always first: robots may coincide)
    lower, upper = np.minimum(me, index), np.maximum(me, index)
    # take, and minima column by column: 20 and 10 times faster here than points[lower] and
    # min(axis=1) over rows of 4 (the same values).
    gaps = np.where(others, gap(points.take(lower, axis=0), points.take(upper, axis=0),
                                radii.take(lower) + radii.take(upper)), np.inf)
    best = _row_minimum(gaps)
    bound = best + radii + radii.max()
    # Float slack: a robot exactly at the bound must not be missed by rounding.
    bound += 1e-12 * (1.0 + bound + np.abs(points).max())
    partner = _row_minimum(np.where(gaps == best[:, None], index, n))
    unsure = np.flatnonzero((distance[:, -1] <= bound) & (ask < n))
    for i in unsure:
        near = np.array(tree.query_ball_point(points[i], bound[i]), dtype=int)
        near = near[near != i]
        lo, hi = np.minimum(i, near), np.maximum(i, near)
        values = gap(points[lo], points[hi], radii[lo] + radii[hi])
        best[i] = values.min()
        partner[i] = near[values == best[i]].min()
    return best, partner


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # (not on every platform)
        return os.cpu_count() or 1


def _row_minimum(values: np.ndarray) -> np.ndarray:
    """The smallest of each row of ``(rows, k)`` values, k >= 1: ``values.min(axis=1)``."""
    out = values[:, 0].copy()
    for column in range(1, values.shape[1]):
        np.minimum(out, values[:, column], out=out)
    return out


def nearest(points: np.ndarray, radii: np.ndarray, pairs: Pairs | None = None) -> Nearest:
    """Each robot's nearest neighbour, per batch member: :func:`all_pairs` for teams of at
    most :data:`ALL_PAIRS_UP_TO` (with the team's :class:`Pairs` when given), else a k-d tree
    per member (the same values, O(n log n)), the members of a large team's batch in
    threads, one per core (:data:`THREADED_FROM`)."""
    points = np.asarray(points, dtype=float)
    batch, n = points.shape[:2]
    if n <= ALL_PAIRS_UP_TO:
        return all_pairs(points, radii, pairs)
    threads = min(batch, _cores()) if n >= THREADED_FROM and batch * n >= THREADED_WORK else 1
    if threads > 1:
        with ThreadPoolExecutor(threads) as pool:
            found = list(pool.map(lambda b: _nearest_one(points[b], radii), range(batch)))
    else:
        found = [_nearest_one(points[b], radii) for b in range(batch)]
    return Nearest(np.stack([g for g, _ in found]), np.stack([p for _, p in found]))


def contacts(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(K, 3): every pair in contact (gap < 0) as rows (b, i, j), i < j, in that order."""
    points = np.asarray(points, dtype=float)
    batch, n = points.shape[:2]
    reach = 2.0 * float(radii.max(initial=0.0))
    if n < 2 or reach == 0.0:  # points never overlap
        return np.zeros((0, 3), dtype=int)
    rows = []
    for b in range(batch):
        if n <= ALL_PAIRS_UP_TO:
            i, j = np.triu_indices(n, 1)
        else:  # only pairs within the largest radius sum can overlap
            # (imported here: scipy.spatial's import costs 0.25 s, and a small team, whose
            # bodies a scenario's validation checks for overlaps, needs none)
            from scipy.spatial import cKDTree

            found = cKDTree(points[b]).query_pairs(reach * (1 + 1e-12), output_type="ndarray")
            i, j = found.min(axis=1), found.max(axis=1)
        touching = gap(points[b, i], points[b, j], radii[i] + radii[j]) < 0
        rows.append(np.stack([np.full(touching.sum(), b), i[touching], j[touching]], 1))
    out = np.concatenate(rows).astype(int)
    return out[np.lexsort((out[:, 2], out[:, 1], out[:, 0]))]
