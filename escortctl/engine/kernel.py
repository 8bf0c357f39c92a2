r"""The engine's inner loop compiled with numba: optional (``pip install 'escortctl[fast]'``).

The numpy blocks (:mod:`~escortctl.method.controller`, :mod:`~escortctl.method.unicycle`,
:mod:`~escortctl.method.estimator`, :mod:`~escortctl.method.differentiator`) stay the
reference. This module evaluates *the same expressions in the same order* robot by robot,
fused into one loop over steps, so the Python and numpy overhead of every step disappears:

- the law (18)-(28) exactly as :func:`escortctl.method.controller.commands` writes it: every edge
  term of e_i (18) and e_i-dot is wrapped once and summed through the rows of the incidence
  matrix D in D's own order, as the sparse product does (with ``control.bearings:
  continuous``, the raw differences of the lifted bearings less their slots,
  :mod:`escortctl.method.bearings`, each bearing lifted once a step in pass 1);
- the plant: exact arcs (:mod:`escortctl.method.unicycle`);
- the estimator with ideal links and exact target measurements: its exact step and its
  closed-form rates (:meth:`escortctl.method.estimator.Estimator.exact_rates`), with c = H^-1 a;
  with noisy ones, the rates of the solve of (5) from each estimate's anchor p_i, made by the
  caller (:func:`escortctl.engine.disturbances.response`), and the Euler step the numpy engine
  takes;
- over links that lose or delay messages, what each robot last received
  (:mod:`escortctl.method.network`): e_i, e_i-dot and each robot's row of (5) from its
  neighbours' messages (:func:`escortctl.engine.passes.exchange`), the loss drawn by the
  caller (:mod:`escortctl.engine.disturbances`);
- the tracking differentiator, fhan or sign form (:mod:`escortctl.method.differentiator`);
- actuator limits, peaks, saturation counts, pose noise drawn by the caller.

A failure that leaves part of the team with no link to the target is left to the numpy
engine; :func:`escortctl.engine.choose_engine` chooses. Results agree with the numpy path to
rounding: the transcendental functions come from different libraries, so the last bits
differ, and the tests bound the difference over whole runs of every bundled scenario (1e-9).

The driver (:mod:`escortctl.engine.compiled`) hands the kernel the named structures of
:mod:`escortctl.engine.contract`. This module is the loop over steps; the passes over the
robots within a step are :mod:`~escortctl.engine.passes`. Each small function of ``method/``
they need has a scalar twin in :mod:`~escortctl.engine.twins` ("as" its original), which
``tests/test_kernel_primitives.py`` compares with it; without numba the decorators are no-ops,
so these modules import and those tests run as plain Python (with numba, through
``.py_func``).

Compiled code is cached on disk (``cache=True``): only a machine's first run compiles. It
freezes in the passes, the twins, the separation search (``proximity``, ``probing``,
``cells``, ``tally``) and ``method/``'s constants, so its folder is keyed on all those files
(:mod:`~escortctl.engine.jit`).

Two variants: the every-core one spreads passes 2 and 3 over the cores, a slice of the team per
thread (the first step's observation of a stretch runs serially in both); the one-core one (the
same code, compiled without ``parallel``) spares small teams the threads.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np

from escortctl.engine import cells, probing, proximity, tally
from escortctl.engine.jit import NUMBA, PRANGE_ONLY, njit, prange
from escortctl.engine.passes import SLOTS, Scratch, exchange, law, move, observe_first

__all__ = ["NUMBA", "chunk_parallel", "chunk_serial"]

#: A cell index of n robots costs about as much as this many times n robots' laws (pass 2):
#: the every-core variant's first thread builds a deferred one and takes that many fewer
#: robots' laws (for 100,000 robots the sort takes 2.3-2.7 ms of one core, their laws about
#: 12 ms by estimate; a share off the mark only slows a step, the results are the same).
INDEX_SHARE = 0.2


def _chunk(start, stop, state, target, wiring, params, totals, frames, bodies, network,
           cores):
    """Steps start <= k < stop of :func:`escortctl.engine.simulate`, in place; returns stop, or
    the first step whose commands or pose are not finite (its state is left as it was).

    Three passes over the robots per step (:mod:`~escortctl.engine.passes`): (1) the
    bearings phi_i; (2) :func:`~escortctl.engine.passes.law`: e_i of (18), v_i (23) and
    phi_i-dot (14); (3) :func:`~escortctl.engine.passes.move`: e_i-dot
    and w_i (28), limits, peaks, the frame, and the next state, written to a second buffer so
    that a step that fails leaves the state as it was. Pass 1 only needs the robot's own
    state, so pass 3 ends by observing the next step for its robot: two hand-overs between
    threads per step, not three. The edge terms of e_i and e_i-dot are evaluated at each end
    of the edge, with the very same expression, which spares a pass over the edges.

    Pass 3 also measures the separation of the step (:mod:`~escortctl.engine.proximity`):
    each robot scans its neighbour list and checks that it stays within its allowance of
    where the lists' frame takes it; the step's smallest gap, the closest approaches and the
    contacts are then folded in serially (:func:`escortctl.engine.tally.fold`), and lists a
    robot has outgrown are rebuilt before the next step (the first, once pass 2 has the
    speeds). Without lists (a new index every step), the every-core variant leaves the sort of
    the next step's index (:func:`escortctl.engine.cells.sort`, on one core) to that step's
    pass 2, which does not need it: the first thread sorts, then takes fewer robots' laws
    (:data:`INDEX_SHARE`), while the others start theirs, so the sort no longer leaves the
    other cores waiting.

    With links that lose or delay messages (``params.lossy``), each step's messages are
    sent and delivered between passes 1 and 2 (:func:`~escortctl.engine.passes.exchange`, on
    one core), and passes 2 and 3 use what each robot holds.

    The arguments are the :mod:`~escortctl.engine.contract`'s :class:`State`,
    :class:`TargetBlock`, :class:`Wiring`, :class:`KernelParams`, :class:`Totals`,
    :class:`Frames`, :class:`Bodies` and :class:`Network`, and ``cores``: None in the
    one-core variant (teams smaller than :data:`~escortctl.engine.compiled.PARALLEL_FROM`),
    numba's number of threads in the every-core one (given by the caller: numba's
    ``get_num_threads`` in compiled code is a ctypes call, which numba cannot cache). numba
    prunes the branches on ``cores is not None`` before it types them, so each variant
    compiles only its own code.
    The one-core variant runs passes 2 and 3 for the whole batch in one call each; the
    every-core one splits each member's robots into one slice per thread (as numba splits a
    parallel loop) and calls the same two functions on the slices in a parallel loop whose
    body is only that call. So the passes compile once for both variants, and numba's
    parallel lowering, slow to compile, sees little code.
    """
    pose, estimate, td_position, td_rate, noise, anchor, lifted = state
    ones_response = wiring.ones_response
    steps, dt, log_every = params.steps, params.dt, params.log_every
    angular_velocity, limited = params.angular_velocity, params.limited
    first_saturation, saturation_v, saturation_w = (
        totals.first_saturation, totals.saturation_v, totals.saturation_w)
    body, window, window_pair = bodies.radius, bodies.window, bodies.window_pair
    batch, n = pose.shape[0], pose.shape[1]
    measured = params.separation  # (False only to time the rest: bench/run.py)
    listed = n > proximity.ALL_PAIRS_UP_TO and measured  # else: all pairs, in tally.fold
    bodied = n > 0 and body.max() > 0.0
    search = proximity.allocate(batch if listed else 0, n if listed else 0,
                                np.bool_(cores is not None))  # (deferred indexes: Search.defer)
    index_rows, unindexed = cells.rows(search), search.drift[0]  # (plain: see Search.defer)
    direct = search.direct
    lists = (search.order, search.runs, search.run_count, search.listing, search.length,
             search.cutoff, direct, search.reference, search.allowance, search.motion)
    slices = cores if cores is not None else 1  # (pruned, as the branches are)
    scratch = Scratch(
        np.empty((batch, n, SLOTS)), np.empty((batch, n)), np.empty((batch, n)),
        np.zeros((batch, n, 2)), np.full((batch, n), np.inf),
        np.full((batch, n), -1, np.int64), np.zeros((batch, n), np.int64),
        np.zeros((batch, n), dtype=np.bool_), np.empty((batch, n)), np.empty((batch, n)),
        np.zeros((batch, n)), np.zeros((batch, n)), np.zeros((batch, slices, 4)))
    keep, phi, velocity, near = scratch.keep, scratch.phi, scratch.velocity, scratch.near
    partner, touching, saturated = scratch.partner, scratch.touching, scratch.saturated
    speed_now, turn_now, tallies = scratch.speed_now, scratch.turn_now, scratch.tallies
    level = np.zeros(batch)  # G(k): the gap now of the last step's closest pair
    outgrown = np.zeros(batch, np.int64)  # robots beyond their allowance, by member
    step_least = np.full(batch, np.inf)  # the step's smallest gap, by member
    step_touched = np.zeros(batch, np.int64)  # and the pairs found in contact
    has_noise = noise.shape[0] > 0
    has_anchor = anchor.shape[0] > 0
    current = (pose, estimate, td_position, td_rate)  # swapped with spare each step
    spare = (pose.copy(), estimate.copy(), td_position.copy(), td_rate.copy())
    # |v|, |w| of the last step are folded into the peaks one step late (by pass 3 of the
    # next step, or at the end), so that a step that fails does not count, as in numpy.
    # (Typed from the start: a literal 0 or False passed to a pass would compile it once
    # more, for that literal.)
    pending = np.bool_(False)
    frame = np.int64(0)
    first = np.int64(0)
    for k in range(start, stop):
        cur_pose, cur_estimate, cur_td_position, cur_td_rate = current
        o = k - target.start
        tx, ty = target.position[o, 0], target.position[o, 1]
        tvx, tvy = target.velocity[o, 0], target.velocity[o, 1]
        tax, tay = target.acceleration[o, 0], target.acceleration[o, 1]
        nx, ny = target.position[o + 1, 0], target.position[o + 1, 1]
        next_vx, next_vy = target.velocity[o + 1, 0], target.velocity[o + 1, 1]
        next_ax, next_ay = target.acceleration[o + 1, 0], target.acceleration[o + 1, 1]
        now = (tx, ty, nx, ny, next_vx, next_vy, next_ax, next_ay)
        if k == start:  # later steps are observed at the end of pass 3, robot by robot
            for b in range(batch):  # (serially: once a stretch)
                for i in range(n):
                    observe_first(b, i, k, cur_pose, cur_estimate, cur_td_position,
                                  cur_td_rate, noise, has_noise, anchor, has_anchor,
                                  (tx, ty, tvx, tvy, tax, tay), ones_response, params, phi,
                                  keep, lifted, wiring.bearing_slots)
        if params.lossy:
            for b in range(batch):
                exchange(b, k, start, cur_estimate, phi, keep, network, (tx, ty, tvx, tvy),
                         params)
        link_error = network.link_error
        if cores is not None:
            for b in range(batch):
                deferred = listed and search.pending[b]
                reach = search.reach[b] if deferred else 0.0
                if deferred and batch > 1:  # the index's radii D_j + r_j of this member:
                    # the scratch Search.drift holds the last build's, another member's
                    for i in range(n):
                        unindexed[i] = search.allowance[b, i] + body[i]
                # The first thread builds a deferred index (Search.defer) and takes fewer
                # robots' laws, the rest share the others evenly; each robot's law is its own,
                # so the split changes no result.
                own = max(0, int(n * (1.0 + INDEX_SHARE) / slices - n * INDEX_SHARE)) if (
                    deferred) else n // slices
                for s in prange(slices):
                    part = np.int64(s)  # (the one-core variant's types: one compile of each)
                    if part == 0 and deferred:
                        cells.sort(b, n, reach, cur_pose, unindexed, index_rows)
                    lo = 0 if part == 0 else own + (part - 1) * (n - own) // max(1, slices - 1)
                    hi = own + part * (n - own) // max(1, slices - 1)
                    law(b, b + 1, lo, hi, wiring, params, scratch, link_error)
        else:
            law(first, batch, first, n, wiring, params, scratch, link_error)
        is_frame = k % log_every == 0 or k == steps
        if listed:
            # (fresh as a value, not the constant True: numba would compile rebuild and
            # relist once for each constant, 3-5 s more of the first compile.)
            fresh = np.bool_(True)
            for b in range(batch if k == start else 0):  # the stretch's first lists
                if cores is not None:
                    proximity.rebuild_parallel(b, k, cur_pose, near, velocity, dt, (
                        tx, ty, tvx, tvy, angular_velocity), search, bodies, fresh)
                    if search.pending[b]:  # (this step's law is done: its index now)
                        cells.sort(b, n, search.reach[b], cur_pose, unindexed, index_rows)
                else:
                    proximity.rebuild(b, k, cur_pose, near, velocity, dt,
                                      (tx, ty, tvx, tvy, angular_velocity), search, bodies, fresh)
            tally.level(cur_pose, body, bodies.last_pair, search.limit, level)
        for b in range(batch):  # (the frame's map for the check: proximity.carry)
            holds = not listed or direct[b] or proximity.carry(b, k + 1, nx, ny, dt, search)
            outgrown[b] = 0 if holds else 1
        if cores is not None:
            for b in range(batch):
                for s in prange(slices):
                    part = np.int64(s)
                    move(b, b + 1, part * n // slices, (part + 1) * n // slices, part, k,
                         start, stop, frame, is_frame, pending, now, current, spare, noise,
                         anchor, wiring, params, totals, frames, scratch, bodies, lists, level,
                         network, lifted)
        else:
            move(first, batch, first, n, first, k, start, stop, frame, is_frame, pending, now,
                 current, spare, noise, anchor, wiring, params, totals, frames, scratch, bodies,
                 lists, level, network, lifted)
        bad = 0
        for b in range(batch):  # the slices' tallies, in order
            least, touched = np.inf, 0
            for part in range(slices):
                bad += int(tallies[b, part, 0])
                outgrown[b] += int(tallies[b, part, 1])
                least = min(least, tallies[b, part, 2])
                touched += int(tallies[b, part, 3])
            step_least[b], step_touched[b] = least, touched
        if bad > 0:
            _restore(current, pose, estimate, td_position, td_rate)
            return k
        pending = np.bool_(True)
        if limited:
            for b in range(batch):
                for i in range(n):
                    if saturated[b, i]:
                        totals.saturated_steps[b, i] += 1
                        if first_saturation[b, i] < 0:
                            first_saturation[b, i] = k
                            saturation_v[b, i] = scratch.command_v[b, i]
                            saturation_w[b, i] = scratch.command_w[b, i]
        for b in range(batch):  # the members without lists: a search of this step's index
            if listed and direct[b]:
                if cores is not None:
                    step_least[b], step_touched[b] = probing.probe_parallel(
                        b, body, bodies.closest, level[b], search, near, partner, touching)
                else:
                    step_least[b], step_touched[b] = probing.probe(
                        b, body, bodies.closest, level[b], search, near, partner, touching)
        if measured:
            tally.fold(k, cur_pose, listed, bodied, near, partner, touching, step_least,
                       step_touched, search, bodies)
        if is_frame:
            for b in range(batch):
                frames.min_gap[frame, b] = window[b]
                frames.min_pair[frame, b, 0] = window_pair[b, 0]
                frames.min_pair[frame, b, 1] = window_pair[b, 1]
                window[b] = np.inf
                window_pair[b, 0] = window_pair[b, 1] = -1
            frame += 1
        if k == steps:
            break
        current, spare = spare, current
        fresh = np.bool_(False)
        for b in range(batch):  # lists a robot has outgrown, rebuilt for step k + 1
            if listed and proximity.due(b, current[0], outgrown[b], bodies, search):
                if cores is not None:
                    proximity.rebuild_parallel(b, k + 1, current[0], near, velocity, dt, (
                        nx, ny, next_vx, next_vy, angular_velocity), search, bodies, fresh)
                else:
                    proximity.rebuild(b, k + 1, current[0], near, velocity, dt, (
                        nx, ny, next_vx, next_vy, angular_velocity), search, bodies, fresh)
    for b in range(batch):
        for i in range(n):
            totals.peak_speed[b, i] = max(totals.peak_speed[b, i], speed_now[b, i])
            totals.peak_turn[b, i] = max(totals.peak_turn[b, i], turn_now[b, i])
            if listed:
                bodies.closest[b, i] = min(bodies.closest[b, i], near[b, i])
    _restore(current, pose, estimate, td_position, td_rate)
    return stop


@njit(cache=True)
def _restore(current, pose, estimate, td_position, td_rate):
    """Copy the final state into the caller's arrays, if it lives in the spare buffers
    (element by element: an array assigned to an array compiles numba's broadcast and its
    error message, 2-3 s of the first compile)."""
    if current[0] is not pose:
        for b, i in np.ndindex(pose.shape[0], pose.shape[1]):
            for c in range(3):
                pose[b, i, c] = current[0][b, i, c]
            for c in range(2):
                estimate[b, i, c], td_position[b, i, c] = current[1][b, i, c], current[2][b, i, c]
                td_rate[b, i, c] = current[3][b, i, c]


def _named(function: Any, name: str) -> Any:
    """``function`` again, under ``name``: numba keeps one cache entry per Python function
    (by its qualified name and first line), so each variant is compiled from a copy of
    :func:`_chunk` of its own. (Until 2026-12-18 the one-core variant was a cached function
    that called an uncached ``_chunk``, which LLVM then optimised and emitted twice: 4-5 s of
    its first compile.)"""
    copy = types.FunctionType(function.__code__, function.__globals__, name,
                              function.__defaults__, function.__closure__)
    copy.__qualname__, copy.__doc__ = name, function.__doc__
    copy.__module__ = function.__module__
    return copy


#: :func:`_chunk` on one core, for teams under ``PARALLEL_FROM`` robots: called with
#: ``cores=None``, which numba prunes the every-core code by.
chunk_serial = njit(cache=True, nogil=True, error_model="numpy")(_named(_chunk, "chunk_serial"))
chunk_parallel = njit(cache=True, nogil=True, parallel=PRANGE_ONLY, error_model="numpy")(_chunk)
