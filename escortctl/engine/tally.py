"""The compiled engine's twin of :func:`escortctl.engine.bodies.measure`: a step's separation
folded into the run's :class:`~escortctl.engine.contract.Bodies`, serially, once the step is
known to be finite.

Small teams are measured here over all pairs; larger ones arrive as each robot's scan of its
neighbour list (:func:`escortctl.engine.proximity.scan`, as
:func:`escortctl.engine.passes.move` writes it out), exact wherever it matters (see there). The
same ties, the same order of contact entries ((member, i, j) ascending within a step) and the
same expression for every gap as :mod:`escortctl.method.separation`, so both engines report the
same pairs and events.
"""

from __future__ import annotations

import numpy as np

from escortctl.engine import cells
from escortctl.engine.jit import njit
from escortctl.engine.proximity import _gap


@njit(cache=True, inline="always", error_model="numpy")
def level(pose: np.ndarray, radius: np.ndarray, last_pair: np.ndarray, limit: np.ndarray,
          out: np.ndarray) -> None:
    """G(k) of each member: the gap now of the last step's closest pair, at most the lists'
    bound U (``limit``); an upper bound on the step's smallest gap."""
    for b in range(pose.shape[0]):
        p, q = last_pair[b, 0], last_pair[b, 1]
        out[b] = limit[b]
        if p >= 0:
            out[b] = min(limit[b], _gap(pose[b, p, 0], pose[b, p, 1], pose[b, q, 0],
                                        pose[b, q, 1], radius[p] + radius[q]))


@njit(cache=True)
def _enter(k: int, b: int, i: int, j: int, gap: float, x: float, y: float,
           contacts: np.ndarray, entered: np.ndarray, entered_gap: np.ndarray,
           entered_where: np.ndarray, entered_count: np.ndarray) -> None:
    """As escortctl.engine.bodies.enter."""
    contacts[b] += 1
    count = entered_count[0]
    if count < entered.shape[0]:
        entered[count, 0], entered[count, 1], entered[count, 2] = k, b, i
        entered[count, 3] = j
        entered_gap[count] = gap
        entered_where[count, 0], entered_where[count, 1] = x, y
    entered_count[0] = count + 1


@njit(cache=True, error_model="numpy")
def _contacts(k: int, b: int, pose: np.ndarray, touching: np.ndarray, search: tuple,
              bodies: tuple) -> None:
    """The pairs of member b that came into contact at step k, from the lists (or, without
    lists, a search of the index) of the robots whose scan found partners above them in
    contact. (Rare, so not inlined.)"""
    radius, order, listing, length = bodies.radius, search.order, search.listing, search.length
    largest = radius.max()
    for i in range(pose.shape[1]):
        if touching[b, i] == 0:
            continue
        runs = search.runs[b, i]
        entries = length[b, i]
        if search.direct[b]:
            entries = -1
            runs_count = cells.query_once(
                search.rho[b, i], search.angle[b, i],
                (radius[i] + largest) * (1.0 + cells.SLACK) + cells.SLACK,
                search.frame[b], search.bands[b], search.band_base[b], search.band_low[b],
                search.band_scale[b], search.start[b], runs)
        else:
            runs_count = search.run_count[b, i]
        found = np.empty(pose.shape[1], np.int64)
        m = 0
        total = entries if entries >= 0 else runs_count
        for s in range(total):
            lo, hi = (s, s + 1) if entries >= 0 else (runs[s, 0], runs[s, 1])
            for t in range(lo, hi):
                j = listing[b, i, t] if entries >= 0 else order[b, t]
                if j > i and _gap(pose[b, i, 0], pose[b, i, 1], pose[b, j, 0], pose[b, j, 1],
                                  radius[i] + radius[j]) < 0.0:
                    found[m] = j
                    m += 1
        partners = cells.sort_few(found[:m])  # (a direct search may meet a robot twice)
        for t in range(m):
            if t == 0 or partners[t] != partners[t - 1]:
                _touch(k, b, i, partners[t], pose, bodies)


@njit(cache=True, error_model="numpy")
def _touch(k: int, b: int, i: int, j: int, pose: np.ndarray, bodies: tuple) -> None:
    """Enter pair (i, j) of member b, in contact at step k, if it was not at k - 1."""
    radius, previous = bodies.radius, bodies.previous
    rs = radius[i] + radius[j]
    before = _gap(previous[b, i, 0], previous[b, i, 1], previous[b, j, 0], previous[b, j, 1],
                  rs)
    if k == 0 or before >= 0.0:
        _enter(k, b, i, j, _gap(pose[b, i, 0], pose[b, i, 1], pose[b, j, 0], pose[b, j, 1],
                                rs), 0.5 * (pose[b, i, 0] + pose[b, j, 0]),
               0.5 * (pose[b, i, 1] + pose[b, j, 1]), bodies.contacts, bodies.entered,
               bodies.entered_gap, bodies.entered_where, bodies.entered_count)


@njit(cache=True, inline="always", error_model="numpy")
def fold(k: int, pose: np.ndarray, listed: bool, bodied: bool, near: np.ndarray,
         partner: np.ndarray, touching: np.ndarray, least: np.ndarray, touched: np.ndarray,
         search: tuple, bodies: tuple) -> None:
    """Fold step k (positions ``pose``) into ``bodies``: with ``listed``, from each robot's
    scan (``near``, ``partner``, ``touching``; the kernel folds ``near`` into the closest
    approaches itself) and their reductions by member (``least``, ``touched``); else over
    all pairs. ``bodied``: whether any robot has a body (found once a stretch by the kernel,
    not at every step: it is a pass over the team on one core)."""
    batch, n = pose.shape[0], pose.shape[1]
    radius, closest = bodies.radius, bodies.closest
    if n < 2:
        return
    for b in range(batch):
        best, p, q = np.inf, -1, -1
        if listed:
            best = least[b]
            for i in range(n):  # the first robot at the step's smallest gap
                if near[b, i] == best:
                    p, q = i, partner[b, i]
                    break
            if p < 0:  # cannot happen: G(k) >= the step's smallest gap, so it is found
                continue
            p, q = min(p, q), max(p, q)
            if touched[b] > 0:
                _contacts(k, b, pose, touching, search, bodies)
        else:
            nearest = near[b]
            nearest[:] = np.inf
            for i in range(n):
                for j in range(i + 1, n):
                    g = _gap(pose[b, i, 0], pose[b, i, 1], pose[b, j, 0], pose[b, j, 1],
                             radius[i] + radius[j])
                    nearest[i] = min(nearest[i], g)
                    nearest[j] = min(nearest[j], g)
                    if g < best:
                        best, p, q = g, i, j
                    if g < 0.0 and bodied:
                        _touch(k, b, i, j, pose, bodies)
            for i in range(n):
                closest[b, i] = min(closest[b, i], nearest[i])
        if best < bodies.window[b]:
            bodies.window[b] = best
            bodies.window_pair[b, 0], bodies.window_pair[b, 1] = p, q
        if best < bodies.minimum[b]:
            bodies.minimum[b] = best
            bodies.pair[b, 0], bodies.pair[b, 1] = p, q
            bodies.step[b] = k
        bodies.last_pair[b, 0], bodies.last_pair[b, 1] = p, q
        if bodied:
            for i in range(n):
                bodies.previous[b, i, 0] = pose[b, i, 0]
                bodies.previous[b, i, 1] = pose[b, i, 1]
