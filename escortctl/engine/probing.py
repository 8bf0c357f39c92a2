r"""The compiled engine's separation measure without neighbour lists: a direct search, at the
step it was built, of the cell index of :func:`escortctl.engine.proximity.build` with theta =
0, for teams whose robots pass each other farther in a step than they are apart (lists would
not last a step; see :mod:`~escortctl.engine.proximity`, whose thresholds T_i it serves).

An index built at the very step it is searched needs no allowance: robot i's search covers
the cells within T_i + r_i + max_l r_l of it, which hold every partner within T_i (the
index's queries never miss a robot, :mod:`~escortctl.engine.cells`). The robots are searched
in the index's order, so neighbours' searches share the cache: what makes 100,000 robots
affordable. Without lists the index's third column is the radius r_j (the allowances are 0).
"""

from __future__ import annotations

import numpy as np

from escortctl.engine.cells import SLACK, sector, span
from escortctl.engine.jit import PRANGE_ONLY, njit, prange
from escortctl.engine.proximity import Search, _consider


@njit(cache=True, error_model="numpy")
def _probe(b: int, s: int, i: int, threshold: float, radius: np.ndarray, farthest: float,
           search: Search) -> tuple[float, int, int]:
    """As :func:`~escortctl.engine.proximity.scan`, without lists: a search of an index built
    at this very step, within ``threshold`` + r_i + ``farthest`` (the largest radius) of
    robot i, the robot at position s of the index's order."""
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
    share cells, so their searches share the cache): ``near``, ``partner`` and ``touching``
    as :func:`~escortctl.engine.proximity.scan` gives them, with their reductions (the
    smallest gap, the contacts)."""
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


#: :func:`_probe_all` on one core, and on every core (for teams from
#: :data:`~escortctl.engine.proximity.PARALLEL_FROM`).
#: Only the first is cached on its own (why: :data:`escortctl.engine.proximity.build`).
probe = njit(cache=True, error_model="numpy")(_probe_all)
probe_parallel = njit(parallel=PRANGE_ONLY, error_model="numpy")(_probe_all)
