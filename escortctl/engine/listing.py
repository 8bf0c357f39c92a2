"""A build's passes over the robots (:func:`escortctl.engine.proximity.build`), a block of
:data:`BLOCK` robots per call.

A build makes two passes over its member's robots: their polar coordinates about the target
and their speeds (:func:`polar_block`), then, once the index is sorted, their lists
(:func:`list_block`). Each is a loop over blocks whose body is one call of a function
here, in both of the build's variants: on one core the blocks run in turn, on every core
(``proximity.build_parallel``) in a parallel loop. numba compiles these functions once, for
the one-core variant, and the every-core variant links them in: a parallel loop that held
the robots' code itself made numba's parallel lowering type and compile all of it again
(9.8 s of the every-core variant's first compile for the build; 6.2 s with these calls:
docs/performance.md, bench/RESULTS.md, 2026-12-18). Each robot's numbers depend on its own
row alone, and what the caller takes over the blocks (a smallest and a largest distance, and
counts) is the same in any order, so the split changes no result.

``search`` is :class:`escortctl.engine.proximity.Search` (not imported: proximity imports
this module).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from escortctl.engine.cells import SLACK, pseudo_angle, query
from escortctl.engine.jit import njit

#: Robots per call of :func:`polar_block` and :func:`list_block`: enough work per call that
#: its cost (numba's reference counts of its arrays, well under a microsecond) is lost in
#: it, and enough blocks that two threads share them about evenly from the every-core
#: variant's 512 robots on (numba gives each thread a contiguous share of the blocks: 600
#: robots in blocks of 256 were 512 on one thread and 88 on the other). On many more threads
#: the shares are coarser (600 robots: 10 blocks); only the speed depends on it.
BLOCK = 64
#: Robots listed per robot; a longer list is scanned through its runs instead.
LISTED = 32


@njit(cache=True, error_model="numpy")
def polar_block(b: int, block: int, pose: np.ndarray, velocity: np.ndarray,
                target: tuple[float, float, float, float, float], rho: np.ndarray,
                angle: np.ndarray, reference: np.ndarray, drift: np.ndarray
                ) -> tuple[float, float, int]:
    """Robots ``block`` * :data:`BLOCK` on of member b: each robot's distance ``rho`` and
    pseudo-angle about the target's position c_b, its offset from it (``reference``), and
    its speed in the identity and in the target's frame (``drift``, (2, n)). Returns the
    block's smallest and largest rho and how many of them are finite. (The arrays one by
    one, not the Search: a build without lists runs every step, and numba counts a
    reference to each array a call is given.)"""
    n = pose.shape[1]
    cx, cy, vx, vy, spin = target
    rho_min, rho_max, finite = np.inf, 0.0, 0
    for i in range(block * BLOCK, min((block + 1) * BLOCK, n)):
        dx, dy = pose[b, i, 0] - cx, pose[b, i, 1] - cy
        r = math.sqrt(dx * dx + dy * dy)
        rho[i], angle[i] = r, pseudo_angle(dx, dy)
        reference[i, 0], reference[i, 1] = dx, dy
        rho_min = min(rho_min, r)
        rho_max = max(rho_max, r)
        finite += 1 if r < np.inf else 0
        # The robot's speed in the identity, and relative to the target's frame:
        # u_i = v_i - (v_t + w_d x (q_i - c_b)). (Not finite: 0; the step fails anyway.)
        ux, uy = velocity[b, i, 0], velocity[b, i, 1]
        still = math.sqrt(ux * ux + uy * uy)
        ux, uy = ux - vx + spin * dy, uy - vy - spin * dx
        turning = math.sqrt(ux * ux + uy * uy)
        drift[0, i] = still if still < np.inf else 0.0
        drift[1, i] = turning if turning < np.inf else 0.0
    return rho_min, rho_max, finite


@njit(cache=True, error_model="numpy")
def list_block(b: int, block: int, pose: np.ndarray, radius: np.ndarray, widest: float,
               slack: float, search: Any) -> None:
    """The lists of robots ``block`` * :data:`BLOCK` on of member b, from the index: the
    robots of the cells within each one's search disc that meet (L) with their own allowance
    (``widest``: the largest radius, ``slack``: s). Per robot, into ``found``: the entries a
    scan reads (the list, or its runs when it is long), and those within the cutoffs alone
    (with the largest radius); the caller sums them."""
    n = pose.shape[1]
    cutoff, allowance, disc = search.cutoff[b], search.allowance[b], search.disc
    rho, angle, run_count = search.rho[b], search.angle[b], search.run_count[b]
    runs, order = search.runs[b], search.order[b]
    listing, length, ordered = search.listing[b], search.length[b], search.sorted[b]
    geometry, bands, base, low, scale, start = (search.frame[b], search.bands[b],
                                                search.band_base[b], search.band_low[b],
                                                search.band_scale[b], search.start[b])
    counts = search.found
    for i in range(block * BLOCK, min((block + 1) * BLOCK, n)):
        count = query(rho[i], angle[i], disc[i], geometry, bands, base, low, scale, start,
                      runs[i])
        run_count[i] = count
        # The list: the robots of those cells that meet (L) with their own allowance.
        x, y = pose[b, i, 0], pose[b, i, 1]
        own = (cutoff[i] + allowance[i] + radius[i] + slack) * (1.0 + SLACK)
        bare = (cutoff[i] + radius[i] + widest) ** 2  # (L) without the allowances, about
        m, row, candidates, inner = 0, listing[i], 0, 0
        for r in range(count):
            # Slices, so that numba knows the indices are not negative (no wrap-around).
            a, z = runs[i, r, 0], runs[i, r, 1]
            candidates += z - a
            robots, near = order[a:z], ordered[a:z]
            for t in range(z - a):
                dx, dy = near[t, 0] - x, near[t, 1] - y
                reach = own + near[t, 2] * (1.0 + SLACK)
                # Branch-free (about one in four is kept: a branch would be mispredicted):
                # every candidate is written, and kept by counting it; beyond LISTED the
                # row wraps around, and the list is not used.
                row[m % LISTED] = robots[t]
                d2 = dx * dx + dy * dy
                m += (d2 <= reach * reach) & (robots[t] != i)
                inner += (d2 <= bare) & (robots[t] != i)
        length[i] = m if m < LISTED else -1  # a full list may have lost its last entry
        counts[i, 0], counts[i, 1] = m if m < LISTED else candidates, inner
