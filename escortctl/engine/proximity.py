r"""The compiled engine's separation measure (:mod:`escortctl.method.separation`) at every step.

Teams of at most :data:`ALL_PAIRS_UP_TO` robots are measured over all pairs (``tally``).
Larger ones search a cell index (``cells``) through neighbour lists (Verlet lists), rebuilt only
when a robot has outgrown its allowance, or, if lists would not last a step, a new index a step.

**What a step needs.** The engine keeps, per batch member, each robot's closest approach
m_i (its smallest nearest-neighbour gap so far), the smallest gap g of the step and its pair
(for the run's and the frame's minimum), and the pairs in contact (gap < 0). None of these
needs a robot's nearest gap when it is above m_i, the step's g and 0, so at step k robot i
looks only for partners with gap <= T_i(k) = max(m_i(k-1), G(k), 0), where G(k) >= g(k) is
the gap, at step k, of the pair that was closest at step k - 1. Whatever it finds below T_i
is exact: a robot's nearest gap when it is a new closest approach, the step's pair (found
from its lower robot, since g(k) <= G(k) <= T_i), every contact.

**The lists and why they are exact.** At a build (step b) each robot gets an allowance
D_i > 0 and a cutoff C_i = max(m_i(b-1), U, 0) (m_i as it stands when step b is measured:
through step b - 1), where U = G(b) + :data:`MARGIN` D (D the
median allowance) + s, with s the slack of "Rounding" below. The list of robot i holds every
robot j with

    gap_ij(b) <= C_i + D_i + D_j + s,                                         (L)

found among the cells within C_i + D_i + max_l D_l + r_i + max_l r_l + s of it. Gaps do not
change under a rigid motion (a rotation and a translation) of the whole team: for any rigid
map T of the plane |T x - T y| = |x - y|. So whatever rigid map T_k is chosen at step k, with
e_l(k) = |q_l(k) - T_k q_l(b)| how far robot l is from where T_k carries it from the build,

    |gap_ij(k) - gap_ij(b)| <= e_i(k) + e_j(k)                                 (M)

(the triangle inequality: |q_i(k) - q_j(k)| is within e_i + e_j of
|T_k q_i(b) - T_k q_j(b)| = |q_i(b) - q_j(b)|). The lists are valid at step k while every
robot is within its allowance, e_l(k) <= D_l, and G(k) <= U; once step k - 1 is measured
both are checked for step k, and lists that fail are rebuilt before step k is. While valid,

- T_i(k) = max(m_i(k-1), G(k), 0) <= max(m_i(b-1), U, 0) = C_i (k >= b, and m_i only
  decreases);
- any j with gap_ij(k) <= T_i(k) <= C_i has gap_ij(b) <= C_i + D_i + D_j by (M): it meets
  (L), and is in the list.

So every partner robot i looks for at step k is in its list: the reported values are the true
ones, not an approximation. U is a budget, not a bound: the closest pair's gap is small and
changes slowly (0.2 mm, a few mm in 64 steps, on the benchmark's ring), so a margin far below
the allowances keeps the cutoffs, and the lists, short. At the run's first step m_i and G are
unknown; m_i is then bounded by the gap to any robot found in the index near i, and U by the
smallest of those gaps plus twice the largest allowance (a bound on g(0), and G is taken no
larger than U).

**The frame.** (M) needs one map for all robots at a step, and nothing more: any rigid map,
and another at each step. The build picks one of two: the identity (e_l: how far robot l
moved since the build), or the target's frame: the rotation by w_d (k - b) dt about the
target's position c_b at the build, then the translation by its displacement since, T_k x =
c_k + R(w_d (k - b) dt) (x - c_b). A team escorting the target moves with it and circles it
at w_d, so in that frame a robot moves only as much as it drifts within the formation (the
benchmark's ring, R = 40 m, w_d = 0.5 rad/s: 20 m/s, drifts a few m/s while it forms, less
once formed). The build takes the one in which the team's median speed is the smaller: |v_i|
or |u_i|, u_i = v_i - (v_t + w_d x (q_i - c_b)), with v_i = v_i (cos theta_i, sin theta_i)
and v_t the target's velocity. A bad choice (a transient, a robot leaving the formation)
costs rebuilds, never exactness: the check measures what each robot did, whatever the frame.

**Rounding.** The build keeps rho_l = fl(q_l(b) - c_b), and the check computes, in floating
point, ~e_l = |q_l(k) - (o + ~R rho_l)|: o = c_k and ~R from the computed cosine and sine in
the target's frame, o = c_b and ~R = I in the identity. Take for T_k the exact map x -> o +
R (x - c_b), R the exact rotation by the angle of the computed (cos, sin): ~e_l differs from
e_l(k) by less than d_l = 10 eps (|o| + 2 |rho_l| + |q_l(k)| + 1), eps = 2^-53 (a few
roundings in each term, and |(cos, sin)| within 2 eps of 1). A robot that passes the check
has |q_l(k) - o| <= |rho_l| + D_l (+ d_l); with S = 1 + |c_b|_1 + max_l rho_l + max_l D_l
(at the build) and |o|_1 <= 64 S (checked every step, else a rebuild), d_i + d_j < 3e-13 S,
below the slack s = :data:`~escortctl.engine.cells.SLACK` S = 1e-12 S of (L) and the search
radius. So ~e_l <= D_l gives e_l <= D_l + d_l, and the second bullet holds with D + d for D,
which s covers (G and U are compared as computed, and T_i takes that G). The build's and the
scans' expressions carry a relative slack of SLACK too, far above the few units in the last
place they involve, so a partner on a boundary is never lost. Each D_l is at least s: a
robot at rest (~e_l a rounding error) keeps its list.

**Without lists.** An index built at the very step it is searched needs no allowance
(:mod:`~escortctl.engine.probing`): what makes 100,000 robots affordable, which pass each other
farther in a step than they are apart (the kernel sorts it beside the law: :attr:`Search.defer`).

**Allowances.** D_i = theta dt |u_i| in the frame chosen (|v_i| in the identity), with |u_i|
taken at least the team's median (a robot about to speed up does not end the lists early) and
at most :data:`FAST` times it (one fast robot does not widen every search by its allowance):
most allowances last about theta steps. Beyond the entries the cutoffs alone bring in (few:
U is a budget, and the closest approaches shrink), a list grows about linearly with theta,
and lasts about theta steps; so the scans plus the rebuilds (:data:`BUILD_COST` entries per
robot) cost least per step when the entries the allowances bring in equal BUILD_COST /
period: :func:`retune` doubles theta while they are fewer and halves it while they are
more, down to 0, no lists, when lists cost more per step than searching a new index
(:data:`DIRECT_COST`); lists are tried again once the robots move less in a step than a
quarter of their searches' reach. The choice changes speed, never the result.

The kernel's compiled code freezes this module's in, and listing's and probing's; its cache
folder is keyed on these files too (:mod:`escortctl.engine.jit`). Without numba the
decorators are no-ops, so ``tests/test_separation.py`` runs these as plain Python against
the reference.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from escortctl.engine.cells import RUNS, SLACK, index, query_once, sample
from escortctl.engine.jit import PRANGE_ONLY, njit, prange
from escortctl.engine.listing import BLOCK, LISTED, list_block, polar_block

#: Teams of at most this many robots are measured over all pairs each step.
ALL_PAIRS_UP_TO = 16
#: A rebuild costs about this many list entries scanned, per robot, and a step without lists
#: (a new index, searched directly) about DIRECT_COST (for :func:`retune`; measured in the
#: kernel on the benchmark's rings, bench/separation.py and bench/RESULTS.md).
BUILD_COST = 100.0
DIRECT_COST = 40.0
#: The allowances' speeds lie between the team's median speed and this many times it.
FAST = 4.0
#: theta, the allowances in steps, is at most this (:func:`retune`).
LONGEST = 1024.0
#: The target's frame holds while its origin stays within this many S of 0 (the rounding the
#: slack covers; see "Rounding").
GROWTH = 64.0
#: U exceeds the last closest pair's gap at the build by this many median allowances.
MARGIN = 0.25


class Search(NamedTuple):
    """The index and the lists of each batch member (B), built at a step, for n robots."""

    order: np.ndarray  # (B, n): the robots sorted by cell
    start: np.ndarray  # (B, 2n + 2): cell c holds order[start[c]:start[c + 1]]
    band_base: np.ndarray  # (B, n + 2): band j's cells are band_base[j]:band_base[j + 1]
    band_low: np.ndarray  # (B, n + 1): the smallest pseudo-angle in band j
    band_next: np.ndarray  # (B, n + 2): the first band from j on that holds a robot (or bands)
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
    reference: np.ndarray  # (B, n, 2): rho_l, the positions at the build less c_b
    allowance: np.ndarray  # (B, n): D_i
    cutoff: np.ndarray  # (B, n): C_i
    limit: np.ndarray  # (B,): U
    built: np.ndarray  # (B,): the step of the build
    listed: np.ndarray  # (B,): the lists' mean length
    direct: np.ndarray  # (B,): no lists: each step rebuilds the index, scanned directly
    moving: np.ndarray  # (B,): m, the median distance a robot moves in a step, in the frame
    reach: np.ndarray  # (B,): m, the median reach of a robot's search
    disc: np.ndarray  # (n,): scratch, the radii (L)
    cell: np.ndarray  # (n,): scratch
    core: np.ndarray  # (B,): of the lists' mean length, the entries within the cutoffs alone
    spin: np.ndarray  # (B,): rad/s, the frame's rate of turn (0: the identity)
    carried: np.ndarray  # (B,): whether the frame is the target's (else: the identity)
    bound: np.ndarray  # (B,): the largest |o|_1 of the target's frame the slack covers
    motion: np.ndarray  # (B, 4): o (x, y), cos and sin of the frame's map at the step checked
    drift: np.ndarray  # (2, n): scratch, each robot's speed in either frame
    own: np.ndarray  # (n, 4): scratch, T_i, rho_i, pseudo-angle, r_i in the index's order
    found: np.ndarray  # (n, 2): scratch, the partner and the contacts, in that order (a
    # build's counts, too)
    defer: np.ndarray  # (B,): builds without lists leave their index to the caller (the kernel)
    pending: np.ndarray  # (B,): the last build left its index to be built (cells.sort)


@njit(cache=True)
def allocate(batch: int, n: int, defer: bool = False) -> Search:
    """An empty :class:`Search` for ``batch`` teams of ``n`` robots (``defer``: its field)."""
    return Search(np.zeros((batch, n), np.int64), np.zeros((batch, 2 * n + 2), np.int64),
                  np.zeros((batch, n + 2), np.int64), np.zeros((batch, n + 1)),
                  np.zeros((batch, n + 2), np.int64),
                  np.zeros((batch, n + 1)), np.zeros((batch, n)), np.zeros((batch, n)),
                  np.zeros((batch, 4)), np.zeros(batch, np.int64), np.zeros((batch, n, 3)),
                  np.zeros((batch, n, RUNS, 2), np.int64), np.zeros((batch, n), np.int64),
                  np.zeros((batch, n, LISTED), np.int64), np.zeros((batch, n), np.int64),
                  np.zeros((batch, n, 2)), np.zeros((batch, n)), np.zeros((batch, n)),
                  np.zeros(batch), np.full(batch, -1, np.int64), np.zeros(batch),
                  np.zeros(batch, np.bool_), np.zeros(batch), np.zeros(batch), np.zeros(n),
                  np.zeros(n, np.int64), np.zeros(batch), np.zeros(batch),
                  np.zeros(batch, np.bool_), np.full(batch, np.inf), np.zeros((batch, 4)),
                  np.zeros((2, n)), np.zeros((n, 4)), np.zeros((n, 2), np.int64),
                  np.full(batch, defer, np.bool_), np.zeros(batch, np.bool_))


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
        count = query_once(search.rho[b, i], search.angle[b, i], reach, search.frame[b],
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
           pair: np.ndarray, velocity: np.ndarray, dt: float, theta: float,
           target: tuple[float, float, float, float, float], search: Search) -> None:
    """Build member b's index and lists at step k (positions ``pose[b]``; ``target`` holds
    the target's position c_b, its velocity and w_d), for allowances of ``theta`` steps at
    each robot's speed in the frame chosen (from ``velocity``, (B, n, 2)); ``closest`` holds
    m_i and ``pair`` the last closest pair (-1: none yet). With theta = 0 there are no lists:
    the index alone, to be searched at this very step (:mod:`~escortctl.engine.probing`).
    Non-finite positions leave nothing to search (the step fails on them anyway)."""
    n = pose.shape[1]
    cx, cy, _, _, spin = target
    allowance, cutoff, disc = search.allowance[b], search.cutoff[b], search.disc
    run_count, length, drift = search.run_count[b], search.length[b], search.drift
    rho, angle, reference = search.rho[b], search.angle[b], search.reference[b]
    direct = theta == 0.0
    # No array expressions here: with parallel=True each would be a loop on every core of
    # its own, and their starts cost more than the work. The passes over the robots are
    # calls, a block of robots each (escortctl.engine.listing: why); the rest is serial.
    rho_min, rho_max, finite = np.inf, 0.0, 0
    for block in prange((n + BLOCK - 1) // BLOCK):
        low, high, count = polar_block(b, np.int64(block), pose, velocity, target, rho,
                                       angle, reference, drift)
        rho_min = min(rho_min, low)  # reductions, safe across threads
        rho_max = max(rho_max, high)
        finite += count
    still, turning = sample(drift[0], 0.5), sample(drift[1], 0.5)
    carried = turning < still
    typical = turning if carried else still
    speed = drift[1] if carried else drift[0]
    largest, widest = 0.0, 0.0  # max_l D_l, max_l r_l
    for i in range(n):
        allowance[i] = theta * dt * min(max(speed[i], typical), FAST * typical)
        largest, widest = max(largest, allowance[i]), max(widest, radius[i])
    search.built[b] = k
    search.direct[b] = direct
    search.moving[b] = typical * dt
    search.carried[b] = carried
    search.spin[b] = spin if carried else 0.0
    if finite < n:
        run_count[:] = 0
        length[:] = 0
        search.bands[b] = 0
        return
    size = 1.0 + abs(cx) + abs(cy) + rho_max + largest  # S
    slack = SLACK * size
    search.bound[b] = GROWTH * size if carried else np.inf
    if not direct:  # (without lists, allowance + radius is the radius: see probing)
        largest = max(largest, slack)
    search.frame[b, 0], search.frame[b, 1] = cx, cy
    p, q = pair[b, 0], pair[b, 1]
    if p >= 0:
        limit = (_gap(pose[b, p, 0], pose[b, p, 1], pose[b, q, 0], pose[b, q, 1],
                      radius[p] + radius[q]) + MARGIN * theta * dt * typical + slack)
    else:  # the run's first step: m_i unknown, bounded by a gap to a robot nearby
        index(b, n, (rho_max - rho_min) / math.sqrt(n), pose, radius, search)
        limit = np.inf
        for i in range(n):  # (once a run, on one core)
            disc[i] = _seed(b, i, pose, radius, search)  # a gap: U bounds the least
            cutoff[i] = min(closest[b, i], disc[i])
            limit = min(limit, disc[i])
        limit += 2.0 * largest + slack
    farthest = largest + widest + slack
    for i in range(n):
        if not direct:
            allowance[i] = max(allowance[i], slack)
        if p >= 0:
            cutoff[i] = np.inf if direct else closest[b, i]
        if direct:  # the reach of this step's search (see probing)
            disc[i] = max(min(closest[b, i], cutoff[i]), limit, 0.0) + radius[i] + farthest
        else:
            cutoff[i] = max(cutoff[i], limit, 0.0)
            disc[i] = (cutoff[i] + allowance[i] + radius[i] + farthest) * (1.0 + SLACK)
        drift[0, i] = allowance[i] + radius[i]  # (the index's third column)
    search.limit[b] = limit
    search.reach[b] = sample(disc, 0.5)
    search.pending[b] = direct and search.defer[b]
    if search.pending[b]:  # (the caller builds the index: see Search.defer)
        return
    index(b, n, search.reach[b], pose, drift[0], search)
    if direct:
        return
    for block in prange((n + BLOCK - 1) // BLOCK):
        list_block(b, np.int64(block), pose, radius, widest, slack, search)
    # The robots' counts, summed here (integers: the same in any order).
    counts = search.found
    listed, core = 0, 0
    for i in range(n):
        listed += counts[i, 0]
        core += counts[i, 1]
    search.listed[b], search.core[b] = listed / n, core / n


#: :func:`_build` on one core, and on every core (the kernel's every-core variant, for teams
#: from :data:`~escortctl.engine.compiled.PARALLEL_FROM`). Only the first is cached on its
#: own: a cached function that calls a parallel one, loaded from the disk cache by a process
#: that compiles a cached caller, makes the caller's cache entry segfault when it is loaded
#: (numba #8578, #10128). The parallel one is compiled into the kernel's cached code, in the
#: kernel's process (``tests/test_kernel.py`` checks the rule).
build = njit(cache=True, error_model="numpy")(_build)
build_parallel = njit(parallel=PRANGE_ONLY, error_model="numpy")(_build)


@njit(cache=True)
def retune(tuning: np.ndarray, b: int, period: int, search: Search) -> float:
    """theta (``tuning[b, 0]``) for member b's next lists, from its last ones (they lasted
    ``period`` steps): doubled while the entries the allowances brought in cost less per step
    than the rebuilds, halved while they cost more (see "Allowances"), and 0 (no lists, a new
    index every step) once lists at theta = 1 cost more than that; lists again (theta = 1) once
    the robots move less in a step than a quarter of the reach of their searches."""
    theta, rebuilds = tuning[b, 0], BUILD_COST / max(period, 1)
    if search.direct[b]:
        theta = 1.0 if search.moving[b] < 0.25 * search.reach[b] else 0.0
    elif search.listed[b] + rebuilds > DIRECT_COST:  # lists cost more than none
        theta = 0.0 if theta <= 1.0 else theta / 2.0
    elif search.listed[b] - search.core[b] > rebuilds:
        theta = max(1.0, theta / 2.0)
    else:
        theta = min(LONGEST, 2.0 * theta)
    tuning[b, 0] = theta
    return theta


@njit(cache=True, error_model="numpy")
def carry(b: int, k: int, x: float, y: float, dt: float, search: Search) -> bool:
    """The frame's map T_k for member b's check at step k, the target then at (x, y), into
    ``search.motion[b]``: o and the cosine and sine of R (see "Rounding"). False when the
    lists no longer hold for it (the target's frame beyond :attr:`Search.bound`)."""
    motion = search.motion[b]
    if not search.carried[b]:
        motion[0], motion[1], motion[2], motion[3] = (search.frame[b, 0], search.frame[b, 1],
                                                      1.0, 0.0)
        return True
    turn = search.spin[b] * ((k - search.built[b]) * dt)
    motion[0], motion[1], motion[2], motion[3] = x, y, math.cos(turn), math.sin(turn)
    return abs(x) + abs(y) <= search.bound[b]


@njit(cache=True, inline="always", error_model="numpy")
def outgrown(x: float, y: float, ox: float, oy: float, cos_turn: float, sin_turn: float,
             rx: float, ry: float, allowance: float) -> bool:
    """Whether a robot now at (x, y), at rho_l = (rx, ry) at the build, is farther than its
    ``allowance`` from where the frame's map (o = (ox, oy), R's cosine and sine: :func:`carry`)
    takes it: ~e_l > D_l. (Scalars: see :func:`consider`.)"""
    dx = x - (ox + (cos_turn * rx - sin_turn * ry))  # o + R rho, R = [[c, -s], [s, c]]
    dy = y - (oy + (sin_turn * rx + cos_turn * ry))
    return dx * dx + dy * dy > allowance * allowance


@njit(cache=True, error_model="numpy")
def due(b: int, pose: np.ndarray, outgrown: int, bodies: tuple, search: Search) -> bool:
    """Whether member b's lists cannot serve the step of ``pose``: there are none, a robot
    has outgrown its allowance, or the last closest pair's gap G is above U."""
    p, q = bodies.last_pair[b, 0], bodies.last_pair[b, 1]
    return search.direct[b] or outgrown > 0 or (p >= 0 and _gap(
        pose[b, p, 0], pose[b, p, 1], pose[b, q, 0], pose[b, q, 1],
        bodies.radius[p] + bodies.radius[q]) > search.limit[b])


@njit(cache=True, error_model="numpy")
def relist(b: int, k: int, pose: np.ndarray, near: np.ndarray, search: Search, bodies: tuple,
           fresh: bool) -> float:
    """theta for member b's lists built at step k, counting the build in ``tuning[b, 1]``:
    ``fresh``, the first of a stretch, the last theta; else (lists outgrown) retuned, with this
    step's nearest gaps ``near`` folded into the closest approaches first (for the cutoffs)."""
    theta = bodies.tuning[b, 0]
    if not fresh:
        for i in range(pose.shape[1]):
            bodies.closest[b, i] = min(bodies.closest[b, i], near[b, i])
        theta = retune(bodies.tuning, b, k - search.built[b], search)
    bodies.tuning[b, 1] += 1.0
    return theta


@njit(cache=True, inline="always", error_model="numpy")  # (see rebuild_parallel)
def rebuild(b: int, k: int, pose: np.ndarray, near: np.ndarray, velocity: np.ndarray,
            dt: float, target: tuple[float, float, float, float, float], search: Search,
            bodies: tuple, fresh: bool) -> None:
    """Build member b's lists at step k on one core (:func:`build`, theta by :func:`relist`)."""
    theta = relist(b, k, pose, near, search, bodies, fresh)
    build(b, k, pose, bodies.radius, bodies.closest, bodies.last_pair, velocity, dt, theta,
          target, search)


@njit(inline="always", error_model="numpy")
def rebuild_parallel(b: int, k: int, pose: np.ndarray, near: np.ndarray, velocity: np.ndarray,
                     dt: float, target: tuple[float, float, float, float, float],
                     search: Search, bodies: tuple, fresh: bool) -> None:
    """:func:`rebuild` on every core (:func:`build_parallel`); not cached (see :data:`build`).
    Both inlined: on their own, their callees went through LLVM again in them (2.4-2.5 s)."""
    theta = relist(b, k, pose, near, search, bodies, fresh)
    build_parallel(b, k, pose, bodies.radius, bodies.closest, bodies.last_pair, velocity, dt,
                   theta, target, search)


@njit(cache=True, inline="always", error_model="numpy")
def consider(i: int, j: int, dx: float, dy: float, threshold: float, ri: float, rj: float,
             best: float, partner: int, touching: int) -> tuple[float, int, int]:
    """Fold robot j, at (dx, dy) from robot i, into i's scan: the kernel's pass 3
    (:func:`escortctl.engine.passes.move`) writes :func:`scan` out around this, because every
    array a function inlined there takes costs numba two reference counts per robot and step
    (docs/performance.md)."""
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
    partners above i in contact); (inf, -1, 0) when none is that close. The kernel's pass 3
    (:func:`escortctl.engine.passes.move`) writes this very loop out around :func:`consider`
    (see there). ``tests/test_separation.py`` measures with this one against brute force, and
    checks the kernel's written-out copy too: its random teams run both variants of the
    compiled engine against brute force at every step, as ``tests/test_kernel.py`` runs them
    against the numpy engine."""
    x, y, ri = pose[b, i, 0], pose[b, i, 1], radius[i]
    threshold = threshold * (1.0 + SLACK) + SLACK
    best, partner, touching = np.inf, -1, 0
    m = length[b, i]
    if m >= 0:
        for s in range(m):
            j = listing[b, i, s]
            best, partner, touching = consider(i, j, pose[b, j, 0] - x, pose[b, j, 1] - y,
                                               threshold, ri, radius[j], best, partner,
                                               touching)
        return best, partner, touching
    for r in range(run_count[b, i]):  # a long list: its cells
        for s in range(runs[b, i, r, 0], runs[b, i, r, 1]):
            j = order[b, s]
            best, partner, touching = consider(i, j, pose[b, j, 0] - x, pose[b, j, 1] - y,
                                               threshold, ri, radius[j], best, partner,
                                               touching)
    return best, partner, touching
