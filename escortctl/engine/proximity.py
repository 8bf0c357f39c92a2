r"""The compiled engine's separation measure (:mod:`escortctl.method.separation`) at every step.

Teams of at most :data:`ALL_PAIRS_UP_TO` robots are measured over all pairs
(:mod:`~escortctl.engine.tally`). Larger teams search a cell index (:mod:`~escortctl.engine.cells`)
either through neighbour lists (Verlet lists), rebuilt only when a robot has moved farther than
its allowance, or, when lists would not last a step, directly, with a new index every step.

**What a step needs.** The engine keeps, per batch member, each robot's closest approach
m_i (its smallest nearest-neighbour gap so far), the smallest gap g of the step and its pair
(for the run's and the frame's minimum), and the pairs in contact (gap < 0). None of these
needs a robot's nearest gap when it is above m_i, the step's g and 0, so at step k robot i
looks only for partners with gap <= T_i(k) = max(m_i(k-1), G(k), 0), where G(k) >= g(k) is
the gap, at step k, of the pair that was closest at step k - 1. Whatever it finds below T_i
is exact: a robot's nearest gap when it is a new closest approach, the step's pair (found
from its lower robot, since g(k) <= G(k) <= T_i), every contact.

**The lists and why they are exact.** At a build (step b) each robot gets an allowance
D_i >= 0 and a cutoff C_i = max(m_i(b), U, 0), where U = gap_pq(b) + D_p + D_q for some
pair (p, q) (the last closest one). The list of robot i holds every robot j with

    gap_ij(b) <= C_i + D_i + D_j,                                             (L)

found among the cells within C_i + D_i + max_l D_l + r_i + max_l r_l of it. The lists stay
valid while every robot is within its allowance of where it was at the build,
|q_l(k) - q_l(b)| <= D_l; each step checks that, and the first step at which a robot is
farther rebuilds before it is measured. While valid, a gap moves by at most D_i + D_j (each
centre moves at most its allowance), so

- U >= g(k) for every valid step: g(k) <= gap_pq(k) <= gap_pq(b) + D_p + D_q = U, and so
  T_i(k) <= C_i (m_i only decreases, and G is taken no larger than U);
- any j with gap_ij(k) <= T_i(k) <= C_i has gap_ij(b) <= C_i + D_i + D_j: it meets (L), and
  is in the list.

So every partner robot i looks for at step k is in its list: the reported values are the true
ones, not an approximation. Floating-point rounding is covered by a slack
(:data:`~escortctl.engine.cells.SLACK`) in the radii and thresholds, far above the few units
in the last place of the expressions involved, so a partner on a boundary is never lost. At
the run's first step m_i is unknown; it is then bounded by the gap to any robot found in the
index near i, and U by the smallest of those gaps.

**Without lists.** An index built at the very step it is searched needs no allowance: robot
i's search covers the cells within T_i + r_i + max_l r_l of it, which hold every partner within
T_i (:func:`probe`). The robots are searched in the index's order, so neighbours' searches
share the cache: what makes 100,000 robots, which pass each other farther in a step than they
are apart, affordable.

**Allowances.** D_i = theta dt |v_i|, with |v_i| taken at least the team's median speed (a
robot about to speed up does not end the lists early) and at most :data:`FAST` times it (one
fast robot does not widen every search by its allowance): most allowances last about theta
steps. theta adapts to what the lists cost (their length against the rebuilds,
:func:`retune`), down to 0, no lists, when the robots move farther in a step than a quarter of
their searches' reach. The choice changes speed, never the result.

The kernel's compiled code freezes this module's in (numba does not follow the calls); its
cache folder is keyed on this file too (:mod:`escortctl.engine.jit`). Without numba the
decorators are no-ops, so ``tests/test_separation.py`` runs these functions as plain Python
against :mod:`escortctl.method.separation`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from escortctl.engine.cells import RUNS, SLACK, index, pseudo_angle, query, sample, sector, span
from escortctl.engine.jit import njit, prange

#: Teams of at most this many robots are measured over all pairs each step.
ALL_PAIRS_UP_TO = 16
#: Robots listed per robot; a longer list is scanned through its runs instead.
LISTED = 32
#: A rebuild costs about this many list entries scanned, per robot (for :func:`retune`).
BUILD_COST = 24.0
#: The allowances' speeds lie between the team's median speed and this many times it.
FAST = 4.0
#: Teams of at least this many robots build their lists on every core.
PARALLEL_FROM = 512


class Search(NamedTuple):
    """The index and the lists of each batch member (B), built at a step, for n robots."""

    order: np.ndarray  # (B, n): the robots sorted by cell
    start: np.ndarray  # (B, 2n + 2): cell c holds order[start[c]:start[c + 1]]
    band_base: np.ndarray  # (B, n + 2): band j's cells are band_base[j]:band_base[j + 1]
    band_low: np.ndarray  # (B, n + 1): the smallest pseudo-angle in band j
    band_scale: np.ndarray  # (B, n + 1): its cells per unit of pseudo-angle
    rho: np.ndarray  # (B, n): each robot's distance from the centre, at the build
    angle: np.ndarray  # (B, n): and its pseudo-angle
    frame: np.ndarray  # (B, 4): the centre (x, y), the smallest rho, bands per unit of rho
    bands: np.ndarray  # (B,)
    sorted: np.ndarray  # (B, n, 3): x, y and D_j + r_j of the robots in ``order``
    runs: np.ndarray  # (B, n, RUNS, 2): the cells near each robot, as runs [a, z) of ``order``
    run_count: np.ndarray  # (B, n)
    listing: np.ndarray  # (B, n, LISTED): each robot's list (the robots meeting (L))
    length: np.ndarray  # (B, n): its length, or -1 when not below LISTED (then: the runs)
    reference: np.ndarray  # (B, n, 2): the positions at the build
    allowance: np.ndarray  # (B, n): D_i
    cutoff: np.ndarray  # (B, n): C_i
    limit: np.ndarray  # (B,): U
    built: np.ndarray  # (B,): the step of the build
    listed: np.ndarray  # (B,): the lists' mean length
    direct: np.ndarray  # (B,): no lists: each step rebuilds the index, scanned directly
    moving: np.ndarray  # (B,): m, the median distance a robot moved in the last step
    reach: np.ndarray  # (B,): m, the median reach of a robot's search
    disc: np.ndarray  # (n,): scratch, the radii (L)
    cell: np.ndarray  # (n,): scratch


@njit(cache=True)
def allocate(batch: int, n: int) -> Search:
    """An empty :class:`Search` for ``batch`` teams of ``n`` robots."""
    return Search(np.zeros((batch, n), np.int64), np.zeros((batch, 2 * n + 2), np.int64),
                  np.zeros((batch, n + 2), np.int64), np.zeros((batch, n + 1)),
                  np.zeros((batch, n + 1)), np.zeros((batch, n)), np.zeros((batch, n)),
                  np.zeros((batch, 4)), np.zeros(batch, np.int64), np.zeros((batch, n, 3)),
                  np.zeros((batch, n, RUNS, 2), np.int64), np.zeros((batch, n), np.int64),
                  np.zeros((batch, n, LISTED), np.int64), np.zeros((batch, n), np.int64),
                  np.zeros((batch, n, 2)), np.zeros((batch, n)), np.zeros((batch, n)),
                  np.zeros(batch), np.full(batch, -1, np.int64), np.zeros(batch),
                  np.zeros(batch, np.bool_), np.zeros(batch), np.zeros(batch), np.zeros(n),
                  np.zeros(n, np.int64))


@njit(cache=True, inline="always", error_model="numpy")
def _gap(xi: float, yi: float, xj: float, yj: float, radius_sum: float) -> float:
    """As escortctl.method.separation.gap (symmetric: the squares and the sum commute)."""
    dx = xj - xi
    dy = yj - yi
    return math.sqrt(dx * dx + dy * dy) - radius_sum


@njit(cache=True, error_model="numpy")
def _seed(b: int, i: int, pose: np.ndarray, radius: np.ndarray, search: Search) -> float:
    """A gap of robot i to some robot near it (an upper bound on its nearest gap), from ever
    wider queries of the index; n >= 2. (Once a run: not inlined.)"""
    runs, order = search.runs[b, i], search.order[b]
    reach = 1.0 / search.frame[b, 3]
    x, y = pose[b, i, 0], pose[b, i, 1]
    while True:
        best = np.inf
        count = query(search.rho[b, i], search.angle[b, i], reach, search.frame[b],
                       search.bands[b], search.band_base[b], search.band_low[b],
                       search.band_scale[b], search.start[b], runs)
        for r in range(count):
            for q in range(runs[r, 0], runs[r, 1]):
                j = order[q]
                if j != i:
                    best = min(best, _gap(x, y, pose[b, j, 0], pose[b, j, 1],
                                          radius[i] + radius[j]))
        if best < np.inf:
            return best
        reach *= 2.0


def _build(b: int, k: int, pose: np.ndarray, radius: np.ndarray, closest: np.ndarray,
           pair: np.ndarray, speed: np.ndarray, dt: float, theta: float, cx: float, cy: float,
           search: Search) -> None:
    """Build member b's index and lists at step k (positions ``pose[b]``, centre (cx, cy)),
    for allowances of ``theta`` steps at each robot's ``speed``; ``closest`` holds m_i and
    ``pair`` the last closest pair (-1: none yet). With theta = 0 there are no lists: the
    index alone, to be searched at this very step (:func:`probe`). Non-finite positions
    leave nothing to search (the step fails on them anyway)."""
    n = pose.shape[1]
    allowance, cutoff, disc = search.allowance[b], search.cutoff[b], search.disc
    rho, angle, run_count = search.rho[b], search.angle[b], search.run_count[b]
    runs, reference, order = search.runs[b], search.reference[b], search.order[b]
    listing, length, ordered = search.listing[b], search.length[b], search.sorted[b]
    direct = theta == 0.0
    typical = sample(speed[b], 0.5)
    for i in range(n):
        allowance[i] = theta * dt * min(max(speed[b, i], typical), FAST * typical)
    for i in prange(n):
        dx, dy = pose[b, i, 0] - cx, pose[b, i, 1] - cy
        rho[i] = math.sqrt(dx * dx + dy * dy)
        angle[i] = pseudo_angle(dx, dy)
    search.built[b] = k
    search.direct[b] = direct
    search.moving[b] = typical * dt
    if not np.isfinite(rho.sum()):
        run_count[:] = 0
        length[:] = 0
        search.bands[b] = 0
        return
    search.frame[b, 0], search.frame[b, 1] = cx, cy
    p, q = pair[b, 0], pair[b, 1]
    if p >= 0:
        if direct:
            cutoff[:] = np.inf
        else:
            cutoff[:] = closest[b]
        limit = (_gap(pose[b, p, 0], pose[b, p, 1], pose[b, q, 0], pose[b, q, 1],
                      radius[p] + radius[q]) + allowance[p] + allowance[q])
    else:  # the run's first step: m_i unknown, bounded by a gap to a robot nearby
        index(b, n, (rho.max() - rho.min()) / math.sqrt(n), pose, radius, search)
        for i in prange(n):
            disc[i] = _seed(b, i, pose, radius, search)  # a gap: U bounds the smallest
            cutoff[i] = min(closest[b, i], disc[i])
        limit = disc.min() + 2.0 * allowance.max()
    slack = SLACK * (1.0 + abs(cx) + abs(cy) + rho.max())
    farthest = allowance.max() + radius.max() + slack
    for i in range(n):
        if direct:  # the reach of this step's search (see probe)
            disc[i] = max(min(closest[b, i], cutoff[i]), limit, 0.0) + radius[i] + farthest
        else:
            cutoff[i] = max(cutoff[i], limit, 0.0)
            disc[i] = (cutoff[i] + allowance[i] + radius[i] + farthest) * (1.0 + SLACK)
    search.limit[b] = limit
    search.reach[b] = sample(disc, 0.5)
    index(b, n, search.reach[b], pose, allowance + radius, search)
    if direct:
        return
    geometry, bands, base, low, scale, start = (search.frame[b], search.bands[b],
                                                search.band_base[b], search.band_low[b],
                                                search.band_scale[b], search.start[b])
    listed = 0
    for i in prange(n):
        count = query(rho[i], angle[i], disc[i], geometry, bands, base, low, scale, start,
                       runs[i])
        run_count[i] = count
        # The list: the robots of those cells that meet (L) with their own allowance.
        x, y = pose[b, i, 0], pose[b, i, 1]
        own = (cutoff[i] + allowance[i] + radius[i] + slack) * (1.0 + SLACK)
        m, row = 0, listing[i]
        for r in range(count):
            # Slices, so that numba knows the indices are not negative (no wrap-around).
            a, z = runs[i, r, 0], runs[i, r, 1]
            robots, near = order[a:z], ordered[a:z]
            for t in range(z - a):
                dx, dy = near[t, 0] - x, near[t, 1] - y
                reach = own + near[t, 2] * (1.0 + SLACK)
                # Branch-free (about one in four is kept: a branch would be mispredicted):
                # every candidate is written, and kept by counting it; beyond LISTED the
                # row wraps around, and the list is not used.
                row[m % LISTED] = robots[t]
                m += (dx * dx + dy * dy <= reach * reach) & (robots[t] != i)
        length[i] = m if m < LISTED else -1  # a full list may have lost its last entry
        listed += m
        reference[i, 0] = pose[b, i, 0]
        reference[i, 1] = pose[b, i, 1]
    search.listed[b] = listed / n


_serial = njit(error_model="numpy")(_build)
_parallel = njit(parallel=True, error_model="numpy")(_build)


@njit(cache=True, error_model="numpy")
def build(b: int, k: int, pose: np.ndarray, radius: np.ndarray, closest: np.ndarray,
          pair: np.ndarray, speed: np.ndarray, dt: float, theta: float, cx: float, cy: float,
          search: Search) -> None:
    """:func:`_build`, on every core for teams of at least :data:`PARALLEL_FROM` robots."""
    if pose.shape[1] >= PARALLEL_FROM:
        _parallel(b, k, pose, radius, closest, pair, speed, dt, theta, cx, cy, search)
    else:
        _serial(b, k, pose, radius, closest, pair, speed, dt, theta, cx, cy, search)


@njit(cache=True)
def retune(tuning: np.ndarray, b: int, period: int, search: Search) -> float:
    """theta for member b's next lists, from its last ones (they lasted ``period`` steps):
    doubled while rebuilds cost more than scans, halved while scans cost more, and 0 (no
    lists, a new index every step) below 0.5. Lists are tried again (theta = 1) once the
    robots move less in a step than a quarter of the reach of their searches. ``tuning[b]``
    holds theta."""
    theta = tuning[b, 0]
    if search.direct[b]:
        theta = 1.0 if search.moving[b] < 0.25 * search.reach[b] else 0.0
    elif search.listed[b] > BUILD_COST / max(period, 1):
        theta = 0.0 if theta <= 0.5 else theta / 2.0
    else:
        theta = min(64.0, 2.0 * theta)
    tuning[b, 0] = theta
    return theta


@njit(cache=True, inline="always", error_model="numpy")
def _consider(i: int, j: int, dx: float, dy: float, threshold: float, ri: float, rj: float,
              best: float, partner: int, touching: int) -> tuple[float, int, int]:
    """Fold robot j, at (dx, dy) from robot i, into i's scan."""
    d2 = dx * dx + dy * dy
    reach = threshold + ri + rj
    if d2 <= reach * reach and j != i:
        g = math.sqrt(d2) - (ri + rj)  # as _gap
        if g < best or (g == best and j < partner):
            best, partner = g, j
        if g < 0.0 and j > i:
            touching += 1
    return best, partner, touching


@njit(cache=True, inline="always", error_model="numpy")
def scan(b: int, i: int, pose: np.ndarray, radius: np.ndarray, threshold: float,
         listing: np.ndarray, length: np.ndarray, order: np.ndarray, runs: np.ndarray,
         run_count: np.ndarray) -> tuple[float, int, int]:
    """Robot i's nearest gap at most ``threshold`` (T_i) over its list: (gap, partner, the
    partners above i in contact); (inf, -1, 0) when none is that close."""
    x, y, ri = pose[b, i, 0], pose[b, i, 1], radius[i]
    threshold = threshold * (1.0 + SLACK) + SLACK
    best, partner, touching = np.inf, -1, 0
    m = length[b, i]
    if m >= 0:
        for s in range(m):
            j = listing[b, i, s]
            best, partner, touching = _consider(i, j, pose[b, j, 0] - x, pose[b, j, 1] - y,
                                                threshold, ri, radius[j], best, partner,
                                                touching)
        return best, partner, touching
    for r in range(run_count[b, i]):  # a long list: its cells
        for s in range(runs[b, i, r, 0], runs[b, i, r, 1]):
            j = order[b, s]
            best, partner, touching = _consider(i, j, pose[b, j, 0] - x, pose[b, j, 1] - y,
                                                threshold, ri, radius[j], best, partner,
                                                touching)
    return best, partner, touching


@njit(cache=True, error_model="numpy")
def _probe(b: int, s: int, i: int, threshold: float, radius: np.ndarray, farthest: float,
           search: Search) -> tuple[float, int, int]:
    """As :func:`scan`, without lists: a search of an index built at this very step, within
    ``threshold`` + r_i + ``farthest`` (the largest radius) of robot i, the robot at
    position s of the index's order."""
    order, ordered, start = search.order[b], search.sorted[b], search.start[b]
    base, low, scale = search.band_base[b], search.band_low[b], search.band_scale[b]
    x, y, ri = ordered[s, 0], ordered[s, 1], radius[i]
    threshold = threshold * (1.0 + SLACK) + SLACK
    reach = (threshold + ri + farthest) * (1.0 + SLACK)
    first, last, whole, u0, v0, u1, v1 = span(search.rho[b, i], search.angle[b, i], reach,
                                               search.frame[b], search.bands[b])
    best, partner, touching = np.inf, -1, 0
    for j in range(first, last + 1):
        cell, cells = base[j], base[j + 1] - base[j]
        for piece in range(1 if whole else 2):
            a, z = start[cell], start[cell + cells]
            if not whole:
                u, v = (u0, v0) if piece == 0 else (u1, v1)
                if v < u:
                    continue
                a = start[cell + sector(u, low[j], scale[j], cells)]
                z = start[cell + sector(v, low[j], scale[j], cells) + 1]
            robots, near = order[a:z], ordered[a:z]
            for t in range(z - a):
                best, partner, touching = _consider(i, robots[t], near[t, 0] - x,
                                                    near[t, 1] - y, threshold, ri,
                                                    near[t, 2], best, partner, touching)
    return best, partner, touching


def _probe_all(b: int, radius: np.ndarray, closest: np.ndarray, level: float,
               search: Search, near: np.ndarray, partner: np.ndarray,
               touching: np.ndarray) -> tuple[float, int]:
    """:func:`_probe` every robot of member b, in the index's order (neighbouring robots
    share cells, so their searches share the cache): ``near``, ``partner`` and
    ``touching`` as :func:`scan` gives them, with their reductions (the smallest gap, the
    contacts)."""
    order, cutoff = search.order[b], search.cutoff[b]
    farthest = radius.max()
    least, touched = np.inf, 0
    for s in prange(order.size):
        i = order[s]
        threshold = max(min(closest[b, i], cutoff[i]), level, 0.0)
        found, partner[b, i], touch = _probe(b, s, i, threshold, radius, farthest, search)
        near[b, i], touching[b, i] = found, touch
        least = min(least, found)
        touched += touch
    return least, touched


#: :func:`_probe_all` on one core, and on every core (for teams from :data:`PARALLEL_FROM`).
_probe_serial = njit(error_model="numpy")(_probe_all)
_probe_parallel = njit(parallel=True, error_model="numpy")(_probe_all)


@njit(cache=True, error_model="numpy")
def probe(b: int, radius: np.ndarray, closest: np.ndarray, level: float, search: Search,
          near: np.ndarray, partner: np.ndarray, touching: np.ndarray) -> tuple[float, int]:
    """Member b's separation at the step of its index, without lists (:func:`_probe_all`)."""
    if search.order.shape[1] >= PARALLEL_FROM:
        return _probe_parallel(b, radius, closest, level, search, near, partner, touching)
    return _probe_serial(b, radius, closest, level, search, near, partner, touching)
