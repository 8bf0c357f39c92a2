r"""The compiled engine's separation measure without neighbour lists: a direct search, at the
step it was built, of the cell index of :func:`escortctl.engine.proximity.build` with theta =
0, for teams whose robots pass each other farther in a step than they are apart (lists would
not last a step; see :mod:`~escortctl.engine.proximity`, whose thresholds T_i it serves).

An index built at the very step it is searched needs no allowance: robot i's search covers
the cells within T_i + r_i + max_l r_l of it, which hold every partner within T_i (the
index's queries never miss a robot, :mod:`~escortctl.engine.cells`). The robots are searched
in the index's order, so neighbours' searches share the cache: what makes 100,000 robots
affordable. Without lists the index's third column is the radius r_j (the allowances are 0).

**In the index's order throughout.** A robot's own numbers (its threshold, distance, pseudo-angle
and radius) are indexed by robot, and the robots' numbering has nothing to do with where they
are: read inside the search, each was a cache miss that the search then waited for. So a first
pass copies them into the index's order, a second searches, reading memory in sequence and
writing its results in that order too, and a third hands them back to the robots: loops of
independent loads and stores, whose misses overlap. And a robot far from the formation, whose
threshold is wide, visits its bands through ``band_next`` (the next band that holds a robot)
instead of walking every empty band in between (the benchmark's 100,000 robots at t = 2 s:
60,025 bands, 2,507 of them not empty). Together: 20-29 ms a step on one core instead of
22-50 ms, 10-18 ms on two instead of 11-30 (``bench/probe.py``, bench/RESULTS.md). The results
are the same to the bit: only where the numbers are kept, and which empty bands are looked at,
changed. Later the index's bands were widened where its cells were long and thin
(:data:`~escortctl.engine.cells.WIDER`): a search crosses 1.5-2.4 bands instead of 3.5-8.4,
15 ms a step on one core instead of 20-31, 9-10 on two instead of 12-20, again to the bit;
and the searches run in blocks of :data:`BLOCK` robots, a call each (:func:`_probe_block`,
compiled once for both variants, the search inlined in it): 14-17.6 ms on one core and 8-9.5
on two, when the call for each robot took 16-22 and 11-14 in the same hour.
"""

from __future__ import annotations

import numpy as np

from escortctl.engine.cells import SLACK, sector, span
from escortctl.engine.jit import PRANGE_ONLY, njit, prange
from escortctl.engine.proximity import Search, consider

#: Robots searched per call of :func:`_probe_block`: enough that a call's cost (its arrays
#: passed, about 10 ns) is spread thin, few enough that the cores' shares stay even.
BLOCK = 256


@njit(cache=True, inline="always", error_model="numpy")
def _probe(s: int, i: int, own: np.ndarray, farthest: float, order: np.ndarray,
           ordered: np.ndarray, start: np.ndarray, base: np.ndarray, low: np.ndarray,
           scale: np.ndarray, following: np.ndarray, geometry: np.ndarray,
           bands: int) -> tuple[float, int, int]:
    """As :func:`~escortctl.engine.proximity.scan`, without lists: a search of an index built
    at this very step (its rows ``order`` .. ``bands``), within T_i + r_i + ``farthest`` (the
    largest radius) of robot i, the robot at position s of the index's order; ``own[s]``
    holds T_i, rho_i, the pseudo-angle and r_i. The bands are visited through ``following``
    (the next band that holds a robot), so a wide search does not walk every empty band
    between the formation and a robot far from it. Inlined into :func:`_probe_block`, so it
    takes no slices and no rows (each a reference count: see :mod:`~escortctl.engine.passes`),
    and counts positions unsigned (no wrap-around)."""
    x, y, ri = ordered[s, 0], ordered[s, 1], own[s, 3]
    threshold = own[s, 0] * (1.0 + SLACK) + SLACK
    reach = (threshold + ri + farthest) * (1.0 + SLACK)
    first, last, whole, u0, v0, u1, v1 = span(own[s, 1], own[s, 2], reach, geometry, bands)
    best, partner, touching = np.inf, -1, 0
    j = following[min(first, bands)]
    while j <= last:
        cell, cells = base[j], base[j + 1] - base[j]
        for piece in range(1 if whole else 2):
            a, z = start[cell], start[cell + cells]
            if not whole:
                u, v = (u0, v0) if piece == 0 else (u1, v1)
                if v < u:
                    continue
                a = start[cell + sector(u, low[j], scale[j], cells)]
                z = start[cell + sector(v, low[j], scale[j], cells) + 1]
            for t in range(np.uint64(a), np.uint64(z)):
                best, partner, touching = consider(i, order[t], ordered[t, 0] - x,
                                                   ordered[t, 1] - y, threshold, ri,
                                                   ordered[t, 2], best, partner, touching)
        j = following[j + 1]
    return best, partner, touching


@njit(cache=True, error_model="numpy")
def _probe_block(block: int, own: np.ndarray, farthest: float, order: np.ndarray,
                 ordered: np.ndarray, start: np.ndarray, base: np.ndarray, low: np.ndarray,
                 scale: np.ndarray, following: np.ndarray, geometry: np.ndarray, bands: int,
                 found: np.ndarray) -> tuple[float, int]:
    """:func:`_probe` the robots of positions ``block`` * :data:`BLOCK` on (:data:`BLOCK` of
    them, or to the last) of the index's order: each one's gap into ``own[s, 0]``, its
    partner and contacts into ``found[s]``; return their smallest gap and their contacts.
    Compiled once for both variants: the every-core one calls it from its parallel loop,
    whose body is then only this call."""
    least, touched = np.inf, 0
    for s in range(np.uint64(block * BLOCK), np.uint64(min((block + 1) * BLOCK, order.size))):
        gap, found[s, 0], found[s, 1] = _probe(s, order[s], own, farthest, order, ordered,
                                               start, base, low, scale, following, geometry,
                                               bands)
        own[s, 0] = gap
        least = min(least, gap)
        touched += found[s, 1]
    return least, touched


def _probe_all(b: int, radius: np.ndarray, closest: np.ndarray, level: float,
               search: Search, near: np.ndarray, partner: np.ndarray,
               touching: np.ndarray) -> tuple[float, int]:
    """:func:`_probe` every robot of member b, in the index's order (neighbouring robots
    share cells, so their searches share the cache): ``near``, ``partner`` and ``touching``
    as :func:`~escortctl.engine.proximity.scan` gives them, with their reductions (the
    smallest gap, the contacts). Three passes, so that each reads or writes a robot's own
    numbers once, apart from the search (see "In the index's order throughout")."""
    order, cutoff, rho, angle = search.order[b], search.cutoff[b], search.rho[b], search.angle[b]
    ordered, start, geometry, bands = (search.sorted[b], search.start[b], search.frame[b],
                                       search.bands[b])
    base, low, scale = search.band_base[b], search.band_low[b], search.band_scale[b]
    following, own, found = search.band_next[b], search.own, search.found
    closest_b, near_b, partner_b, touching_b = closest[b], near[b], partner[b], touching[b]
    farthest = radius.max()
    n = order.size
    for s in prange(n):  # each robot's own numbers, into the index's order
        i = order[s]
        row = own[s]
        row[0] = max(min(closest_b[i], cutoff[i]), level, 0.0)  # T_i
        row[1], row[2], row[3] = rho[i], angle[i], radius[i]
    least, touched = np.inf, 0
    for block in prange((n + BLOCK - 1) // BLOCK):  # (np.int64: numba's parallel loops
        # count in uint64, and a second type of the index would compile the block twice)
        block_least, block_touched = _probe_block(np.int64(block), own, farthest, order,
                                                  ordered, start, base, low, scale,
                                                  following, geometry, bands, found)
        least = min(least, block_least)  # reductions, safe across threads
        touched += block_touched
    for s in prange(n):  # and back to the robots
        i = order[s]
        near_b[i], partner_b[i], touching_b[i] = own[s, 0], found[s, 0], found[s, 1]
    return least, touched


#: :func:`_probe_all` on one core, and on every core (the kernel's every-core variant).
#: Only the first is cached on its own (why: :data:`escortctl.engine.proximity.build`).
probe = njit(cache=True, error_model="numpy")(_probe_all)
probe_parallel = njit(parallel=PRANGE_ONLY, error_model="numpy")(_probe_all)
