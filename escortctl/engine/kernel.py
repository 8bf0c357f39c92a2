r"""The engine's inner loop compiled with numba: optional (``pip install 'escortctl[fast]'``).

The numpy blocks (:mod:`~escortctl.method.controller`, :mod:`~escortctl.method.unicycle`,
:mod:`~escortctl.method.estimator`, :mod:`~escortctl.method.differentiator`) stay the
reference. This module evaluates *the same expressions in the same order* robot by robot,
fused into one loop over steps, so the Python and numpy overhead of every step disappears:

- the law (18)-(28) exactly as :func:`escortctl.method.controller.commands` writes it: every edge
  term of e_i (18) and e_i-dot is wrapped once and summed through the rows of the incidence
  matrix D in D's own order, as the sparse product does;
- the plant: exact arcs (:mod:`escortctl.method.unicycle`);
- the estimator with ideal links and exact target measurements: its exact step and its
  closed-form rates (:meth:`escortctl.method.estimator.Estimator.exact_rates`), with c = H^-1 a;
- the tracking differentiator, fhan or sign form (:mod:`escortctl.method.differentiator`);
- actuator limits, peaks, saturation counts, pose noise drawn by the caller.

Lossy or late links and noisy target measurements (which need a solve of (5) each step) are
left to the numpy engine; :func:`escortctl.engine.choose_engine` chooses. Results agree with the
numpy path to rounding: the transcendental functions come from different libraries, so the
last bits differ, and the tests bound the difference over whole runs of every bundled scenario
(1e-9).

The driver (:mod:`escortctl.engine.compiled`) hands the kernel the named structures of
:mod:`escortctl.engine.contract`. Each small function of ``method/`` the loop needs has a
scalar twin in :mod:`~escortctl.engine.twins` ("as" its original), which
``tests/test_kernel_primitives.py`` compares with it; without numba the decorators are no-ops,
so this module imports and those tests run as plain Python (with numba, through ``.py_func``).
The robot loop inlines only functions of scalars: every array a function inlined there takes
costs numba two reference counts (atomic operations) per robot and step, which the one-core
variant does not prune; they were 40 % of its time (docs/performance.md). So pass 1
(:func:`_observe`) takes and returns floats, and the neighbour-list scan is written out in
pass 3 around :func:`escortctl.engine.proximity.consider`.

Compiled code is cached on disk (``cache=True``): only a machine's first run compiles. It
freezes in the twins, the separation search (``proximity``, ``probing``, ``cells``,
``tally``) and ``method/``'s constants, so its folder is keyed on all those files
(:mod:`~escortctl.engine.jit`).

Loops over robots use ``prange``: the ``parallel`` variant spreads them over the cores; the
serial one (the same code, compiled without ``parallel``) spares small teams the threads.
"""

from __future__ import annotations

import math

import numpy as np

from escortctl.engine import probing, proximity, tally, twins
from escortctl.engine.cells import SLACK
from escortctl.engine.jit import NUMBA, PRANGE_ONLY, njit, prange

__all__ = ["METHODS", "NUMBA", "TD_FORMS", "chunk_parallel", "chunk_serial"]

# Codes of the scenario's choices. numba folds these module constants into the code.
TRACKING_DIFFERENTIATOR, ESTIMATOR, EXACT = 0, 1, 2
METHODS = {"tracking-differentiator": TRACKING_DIFFERENTIATOR, "estimator": ESTIMATOR,
           "exact": EXACT}
FHAN, SIGN = 0, 1
TD_FORMS = {"fhan": FHAN, "sign": SIGN}
# The scratch slots: what pass 3 needs of robot i from passes 1 and 2, in keep[b, i, SLOT].
R_I, COS_PHI, SIN_PHI = 0, 1, 2  # r_i and the cosine and sine of phi_i
UX, UY, AX, AY = 3, 4, 5, 6  # the estimated target velocity u_i and acceleration a_i
PSI, BIG_PHI, V_I, COS_ALPHA = 7, 8, 9, 10  # Psi_i (13), Phi_i (14), v_i (23), cos alpha_i
G_I, BIG_A, BIG_B, CHI = 11, 12, 13, 14  # g_i (25), A_i and B_i of (23), chi_i (19)
S_I, H_SLOPE = 15, 16  # s_i and h'(e_i)
COS_THETA, SIN_THETA = 17, 18  # of the measured heading
SLOTS = 19


@njit(cache=True, inline="always", error_model="numpy")  # the loop, from here
def _observe(px, py, th, ex, ey, td_x, td_y, td_ux, td_uy, c, tx, ty, tvx, tvy, tax, tay,
             params):
    """Pass 1 for one robot, from its (measured) pose, its estimate q_it, the
    differentiator's state (x1, x2), its c_i = (H^-1 a)_i and the target's motion:
    (phi_i, r_i, cos phi_i, sin phi_i, cos theta_i, sin theta_i, u_i, a_i), the bearing and
    what passes 2 and 3 need, with the target's velocity and acceleration estimates u_i and
    a_i by the scenario's method. Scalars in, scalars out: every array a function inlined in
    the robot loop takes costs numba two reference counts per robot and step, which the
    one-core variant does not prune (docs/performance.md)."""
    if params.velocity_method == TRACKING_DIFFERENTIATOR:  # its state; x2's rate as a_i
        ux, uy = td_ux, td_uy
        if params.td_form == FHAN:
            ax = twins.fhan(td_x - ex, ux, params.td_speed, params.dt)
            ay = twins.fhan(td_y - ey, uy, params.td_speed, params.dt)
        else:
            ax = twins.sign_form(td_x - ex, ux, params.td_speed)
            ay = twins.sign_form(td_y - ey, uy, params.td_speed)
    elif params.velocity_method == ESTIMATOR:
        ux, uy, ax, ay = twins.exact_rates(ex, ey, c, tx, ty, tvx, tvy, tax, tay,
                                           params.estimator_gain)
    else:
        ux, uy, ax, ay = tvx, tvy, tax, tay
    dx = px - ex
    dy = py - ey
    r = math.sqrt(dx * dx + dy * dy)
    return (math.atan2(dy, dx), r, dx / r, dy / r, math.cos(th), math.sin(th), ux, uy, ax,
            ay)


@njit(error_model="numpy")
def _observe_first(b, i, pose, estimate, td_position, td_rate, noise, has_noise, target_now,
                   ones_response, params, phi, keep):
    """:func:`_observe` for robot i of member b at a chunk's first step, into ``phi`` and
    ``keep`` (later steps are observed by pass 3). Out of line: inlining it twice costs
    compile time only."""
    px, py, th = pose[b, i, 0], pose[b, i, 1], pose[b, i, 2]
    if has_noise:
        px, py, th = px + noise[0, b, i, 0], py + noise[0, b, i, 1], th + noise[0, b, i, 2]
    tx, ty, tvx, tvy, tax, tay = target_now
    (phi[b, i], keep[b, i, R_I], keep[b, i, COS_PHI], keep[b, i, SIN_PHI],
     keep[b, i, COS_THETA], keep[b, i, SIN_THETA], keep[b, i, UX], keep[b, i, UY],
     keep[b, i, AX], keep[b, i, AY]) = _observe(
        px, py, th, estimate[b, i, 0], estimate[b, i, 1], td_position[b, i, 0],
        td_position[b, i, 1], td_rate[b, i, 0], td_rate[b, i, 1], ones_response[i], tx, ty,
        tvx, tvy, tax, tay, params)


def _chunk(start, stop, state, target, wiring, params, totals, frames, bodies, cores):
    """Steps start <= k < stop of :func:`escortctl.engine.simulate`, in place; returns stop, or
    the first step whose commands or pose are not finite (its state is left as it was).

    Three passes over the robots per step, each parallel: (1) :func:`_observe`, the bearings
    phi_i; (2) e_i of (18), v_i (23) and phi_i-dot (14); (3) e_i-dot and w_i (28), limits,
    peaks, the frame, and the next state, written to a second buffer so that a step that
    fails leaves the state as it was. Pass 1 only needs the robot's own state, so pass 3 ends
    by observing the next step for its robot: two hand-overs between threads per step, not
    three. The edge terms of e_i and e_i-dot are evaluated at each end of the edge, with the
    very same expression, which spares a pass over the edges.

    Pass 3 also measures the separation of the step (:mod:`~escortctl.engine.proximity`):
    each robot scans its neighbour list and checks that it stays within its allowance of
    where the lists' frame takes it; the step's smallest gap, the closest approaches and the
    contacts are then folded in serially (:func:`escortctl.engine.tally.fold`), and lists a
    robot has outgrown are rebuilt before the next step (the first, once pass 2 has the
    speeds).

    The arguments are the :mod:`~escortctl.engine.contract`'s :class:`State`,
    :class:`TargetBlock`, :class:`Wiring`, :class:`KernelParams`, :class:`Totals`,
    :class:`Frames` and :class:`Bodies`, and ``cores``: None in the one-core variant (teams
    smaller than :data:`~escortctl.engine.compiled.PARALLEL_FROM`), True in the every-core
    one. numba prunes the branches on ``cores is not None`` before it types them,
    so each variant compiles only its own build and search of the separation measure.
    """
    pose, estimate, td_position, td_rate, noise = state
    edge_i, edge_j, delta, row_start, row_edge, row_weight, active, ones_response = wiring
    steps, dt, log_every = params.steps, params.dt, params.log_every
    radius, angular_velocity = params.radius, params.angular_velocity
    k1, k2, k3 = params.k1, params.k2, params.k3
    h_code, h_gain = params.h_code, params.h_gain
    limited, v_max, w_max = params.limited, params.v_max, params.w_max
    (peak_speed, peak_turn, saturated_steps, first_saturation, saturation_v,
     saturation_w) = totals
    (frame_pose, frame_v, frame_w, frame_estimate, frame_velocity, frame_saturated,
     frame_gap, frame_pair) = frames
    body, closest, window, window_pair = (bodies.radius, bodies.closest, bodies.window,
                                          bodies.window_pair)
    batch, n = pose.shape[0], pose.shape[1]
    listed = n > proximity.ALL_PAIRS_UP_TO  # else: all pairs, in _fold
    search = proximity.allocate(batch if listed else 0, n if listed else 0)
    order, runs, run_count, listing, length, cutoff, direct = (
        search.order, search.runs, search.run_count, search.listing, search.length,
        search.cutoff, search.direct)
    reference, allowance, motion = search.reference, search.allowance, search.motion
    velocity = np.zeros((batch, n, 2))  # v_i (cos, sin) of the heading: for the allowances
    near = np.full((batch, n), np.inf)  # each robot's nearest gap found, at most T_i
    partner = np.full((batch, n), -1, np.int64)
    touching = np.zeros((batch, n), np.int64)  # its partners above it in contact
    level = np.zeros(batch)  # G(k): the gap now of the last step's closest pair
    outgrown = np.zeros(batch, np.int64)  # robots beyond their allowance, by member
    step_least = np.full(batch, np.inf)  # the step's smallest gap, by member
    step_touched = np.zeros(batch, np.int64)  # and the pairs found in contact
    has_noise = noise.shape[0] > 0
    phi, rate_of_phi = np.empty((batch, n)), np.empty((batch, n))
    keep = np.empty((batch, n, SLOTS))  # per robot: what pass 3 needs from passes 1 and 2
    saturated = np.zeros((batch, n), dtype=np.bool_)
    command_v, command_w = np.empty((batch, n)), np.empty((batch, n))  # unclipped: the event
    current = (pose, estimate, td_position, td_rate)  # swapped with spare each step
    spare = (pose.copy(), estimate.copy(), td_position.copy(), td_rate.copy())
    # |v|, |w| of the last step, folded into the peaks one step late (by pass 3 of the next
    # step, or at the end), so that a step that fails does not count, as in numpy.
    speed_now, turn_now = np.zeros((batch, n)), np.zeros((batch, n))
    pending = False
    frame = 0
    for k in range(start, stop):
        cur_pose, cur_estimate, cur_td_position, cur_td_rate = current
        new_pose, new_estimate, new_td_position, new_td_rate = spare
        o = k - target.start
        tx, ty = target.position[o, 0], target.position[o, 1]
        tvx, tvy = target.velocity[o, 0], target.velocity[o, 1]
        tax, tay = target.acceleration[o, 0], target.acceleration[o, 1]
        nx, ny = target.position[o + 1, 0], target.position[o + 1, 1]
        next_vx, next_vy = target.velocity[o + 1, 0], target.velocity[o + 1, 1]
        next_ax, next_ay = target.acceleration[o + 1, 0], target.acceleration[o + 1, 1]
        if k == start:  # later steps are observed at the end of pass 3, robot by robot
            for b in range(batch):
                for i in prange(n):  # (np.int64: as in probing._probe_all)
                    _observe_first(b, np.int64(i), cur_pose, cur_estimate, cur_td_position,
                                   cur_td_rate, noise, has_noise, (tx, ty, tvx, tvy, tax, tay),
                                   ones_response, params, phi, keep)
        for b in range(batch):
            for i in prange(n):
                kp = keep[b, i]
                r, cos_phi, sin_phi = kp[R_I], kp[COS_PHI], kp[SIN_PHI]
                ux, uy = kp[UX], kp[UY]
                e = 0.0
                for p in range(row_start[i], row_start[i + 1]):
                    q = row_edge[p]
                    e += row_weight[p] * twins.wrap(phi[b, edge_i[q]] - phi[b, edge_j[q]]
                                                    - delta[q])
                psi = ux * cos_phi + uy * sin_phi  # (13)
                big_phi = uy * cos_phi - ux * sin_phi  # (14)
                h = twins.h(h_code, h_gain, e)
                chi = r - radius  # (19)
                big_a = -k1 * chi + psi
                big_b = radius * (angular_velocity - h) + big_phi
                v = math.sqrt(big_a * big_a + big_b * big_b)  # (23)
                # The angles through their sines and cosines, as escortctl.method.controller does.
                cos_theta, sin_theta = kp[COS_THETA], kp[SIN_THETA]
                cos_alpha = cos_theta * cos_phi + sin_theta * sin_phi  # alpha = theta - phi
                sin_alpha = sin_theta * cos_phi - cos_theta * sin_phi
                cos_beta, sin_beta = big_a / v, big_b / v
                sin_s = sin_alpha * cos_beta - cos_alpha * sin_beta  # s = alpha - beta
                cos_s = cos_alpha * cos_beta + sin_alpha * sin_beta
                s = math.atan2(sin_s, cos_s)
                g = (cos_alpha * twins.one_minus_cos_over(s, sin_s, cos_s)
                     - sin_alpha * twins.sin_over(s, sin_s))  # (25)
                rate_of_phi[b, i] = (v * sin_alpha - big_phi) / r  # (14)
                kp[PSI], kp[BIG_PHI], kp[V_I], kp[COS_ALPHA] = psi, big_phi, v, cos_alpha
                kp[G_I], kp[BIG_A], kp[BIG_B], kp[CHI] = g, big_a, big_b, chi
                kp[S_I], kp[H_SLOPE] = s, twins.dh(h_code, h_gain, e)
                speed = min(v, v_max) if active[i] else 0.0  # as applied, or about
                velocity[b, i, 0], velocity[b, i, 1] = speed * cos_theta, speed * sin_theta
        bad = 0
        is_frame = k % log_every == 0 or k == steps
        if listed:
            for b in range(batch if k == start else 0):  # the stretch's first lists
                if cores is not None:
                    proximity.rebuild_parallel(b, k, cur_pose, near, velocity, dt, (
                        tx, ty, tvx, tvy, angular_velocity), search, bodies, True)
                else:
                    proximity.rebuild(b, k, cur_pose, near, velocity, dt,
                                      (tx, ty, tvx, tvy, angular_velocity), search, bodies, True)
            tally.level(cur_pose, body, bodies.last_pair, search.limit, level)
        for b in range(batch):  # (the frame's map for the check: proximity.carry)
            holds = not listed or direct[b] or proximity.carry(b, k + 1, nx, ny, dt, search)
            moved, least, touched = 0 if holds else 1, np.inf, 0
            origin_x, origin_y, turn_cos, turn_sin = (motion[b, 0], motion[b, 1], motion[b, 2],
                                                      motion[b, 3])
            for i in prange(n):
                kp = keep[b, i]
                cos_phi, sin_phi = kp[COS_PHI], kp[SIN_PHI]
                ax, ay = kp[AX], kp[AY]
                psi, big_phi, v, cos_alpha = kp[PSI], kp[BIG_PHI], kp[V_I], kp[COS_ALPHA]
                g, big_a, big_b, chi, s = kp[G_I], kp[BIG_A], kp[BIG_B], kp[CHI], kp[S_I]
                rate = rate_of_phi[b, i]
                e_rate = 0.0
                for p in range(row_start[i], row_start[i + 1]):
                    q = row_edge[p]
                    e_rate += row_weight[p] * (rate_of_phi[b, edge_i[q]]
                                               - rate_of_phi[b, edge_j[q]])
                r_rate = v * cos_alpha - psi  # (13)
                psi_rate = ax * cos_phi + ay * sin_phi + rate * big_phi
                big_phi_rate = ay * cos_phi - ax * sin_phi - rate * psi
                a_rate = -k1 * r_rate + psi_rate
                b_rate = -radius * kp[H_SLOPE] * e_rate + big_phi_rate
                beta_rate = (big_a * b_rate - big_b * a_rate) / (v * v)
                w = rate + beta_rate - k2 * s - k3 * v * g * chi  # (28)
                if limited:
                    command_v[b, i], command_w[b, i] = v, w
                on = active[i]
                v_out = v if on else 0.0
                w_out = w if on else 0.0
                x, y, th = cur_pose[b, i, 0], cur_pose[b, i, 1], cur_pose[b, i, 2]
                if ((on and not (math.isfinite(v) and math.isfinite(w)))
                        or not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th))):
                    bad += 1  # a reduction, safe across threads
                if pending:
                    peak_speed[b, i] = max(peak_speed[b, i], speed_now[b, i])
                    peak_turn[b, i] = max(peak_turn[b, i], turn_now[b, i])
                speed_now[b, i], turn_now[b, i] = abs(v_out), abs(w_out)
                if limited:
                    clipped = abs(v_out) > v_max or abs(w_out) > w_max
                    saturated[b, i] = clipped
                    v_out = min(max(v_out, -v_max), v_max)
                    w_out = min(max(w_out, -w_max), w_max)
                if is_frame:
                    fp = frame_pose[frame, b, i]
                    fp[0], fp[1], fp[2] = x, y, th
                    frame_v[frame, b, i], frame_w[frame, b, i] = v_out, w_out
                    fe = frame_estimate[frame, b, i]  # (by element: see _restore)
                    fe[0], fe[1] = cur_estimate[b, i, 0], cur_estimate[b, i, 1]
                    frame_velocity[frame, b, i, 0], frame_velocity[frame, b, i, 1] = kp[UX], kp[UY]
                    frame_saturated[frame, b, i] = saturated[b, i]
                # The next state (unicycle.step, Estimator.advance, the differentiator).
                if has_noise:  # the controller saw a noisy heading; the plant turns the true one
                    cos_theta, sin_theta = math.cos(th), math.sin(th)
                else:
                    cos_theta, sin_theta = kp[COS_THETA], kp[SIN_THETA]
                next_x, next_y, next_th = twins.arc(x, y, th, cos_theta, sin_theta, v_out, w_out,
                                                    dt)
                new_pose[b, i, 0], new_pose[b, i, 1], new_pose[b, i, 2] = next_x, next_y, next_th
                if listed:  # the separation of this step, and whether the list still holds
                    # The last step's nearest gap, folded in one step late, as the peaks are.
                    closest[b, i] = min(closest[b, i], near[b, i])
                    if not direct[b]:  # (else: after this pass, probing.probe)
                        # proximity.scan written out (its arrays, inlined, would cost numba's
                        # reference counts: see _observe): robot i's nearest gap at most T_i.
                        threshold = (max(min(closest[b, i], cutoff[b, i]), level[b], 0.0)
                                     * (1.0 + SLACK) + SLACK)
                        found, mate, touch, own_radius = np.inf, -1, 0, body[i]
                        if length[b, i] >= 0:
                            for entry in range(length[b, i]):
                                j = listing[b, i, entry]
                                found, mate, touch = proximity.consider(
                                    i, j, cur_pose[b, j, 0] - x, cur_pose[b, j, 1] - y,
                                    threshold, own_radius, body[j], found, mate, touch)
                        else:  # a long list: its cells
                            for cells_run in range(run_count[b, i]):
                                for entry in range(runs[b, i, cells_run, 0],
                                                   runs[b, i, cells_run, 1]):
                                    j = order[b, entry]
                                    found, mate, touch = proximity.consider(
                                        i, j, cur_pose[b, j, 0] - x, cur_pose[b, j, 1] - y,
                                        threshold, own_radius, body[j], found, mate, touch)
                        near[b, i], partner[b, i], touching[b, i] = found, mate, touch
                        least = min(least, found)  # reductions, safe across threads
                        touched += touch
                        if proximity.outgrown(next_x, next_y, origin_x, origin_y, turn_cos,
                                              turn_sin, reference[b, i, 0], reference[b, i, 1],
                                              allowance[b, i]):
                            moved += 1
                ex, ey = cur_estimate[b, i, 0], cur_estimate[b, i, 1]
                if on:
                    ex, ey = twins.advance(ex, ey, ones_response[i], tx, ty, nx, ny, params.decay)
                new_estimate[b, i, 0], new_estimate[b, i, 1] = ex, ey
                td_x, td_y = cur_td_position[b, i, 0], cur_td_position[b, i, 1]
                td_ux, td_uy = cur_td_rate[b, i, 0], cur_td_rate[b, i, 1]
                if params.velocity_method == TRACKING_DIFFERENTIATOR:
                    td_x, td_y = td_x + dt * td_ux, td_y + dt * td_uy
                    td_ux, td_uy = td_ux + dt * kp[AX], td_uy + dt * kp[AY]
                    new_td_position[b, i, 0], new_td_position[b, i, 1] = td_x, td_y
                    new_td_rate[b, i, 0], new_td_rate[b, i, 1] = td_ux, td_uy
                if k + 1 < stop and k < steps:  # pass 1 of the next step, for this robot only
                    x, y, th = next_x, next_y, next_th
                    if has_noise:
                        row = k + 1 - start
                        x, y, th = (x + noise[row, b, i, 0], y + noise[row, b, i, 1],
                                    th + noise[row, b, i, 2])
                    (phi[b, i], kp[R_I], kp[COS_PHI], kp[SIN_PHI], kp[COS_THETA],
                     kp[SIN_THETA], kp[UX], kp[UY], kp[AX], kp[AY]) = _observe(
                        x, y, th, ex, ey, td_x, td_y, td_ux, td_uy, ones_response[i], nx, ny,
                        next_vx, next_vy, next_ax, next_ay, params)
            outgrown[b], step_least[b], step_touched[b] = moved, least, touched
        if bad > 0:
            _restore(current, pose, estimate, td_position, td_rate)
            return k
        pending = True
        if limited:
            for b in range(batch):
                for i in range(n):
                    if saturated[b, i]:
                        saturated_steps[b, i] += 1
                        if first_saturation[i] < 0:
                            first_saturation[i] = k
                            saturation_v[i], saturation_w[i] = command_v[0, i], command_w[0, i]
        for b in range(batch):  # the members without lists: a search of this step's index
            if listed and direct[b]:
                if cores is not None:
                    step_least[b], step_touched[b] = probing.probe_parallel(
                        b, body, closest, level[b], search, near, partner, touching)
                else:
                    step_least[b], step_touched[b] = probing.probe(
                        b, body, closest, level[b], search, near, partner, touching)
        tally.fold(k, cur_pose, listed, near, partner, touching, step_least, step_touched,
                   search, bodies)
        if is_frame:
            for b in range(batch):
                frame_gap[frame, b] = window[b]
                frame_pair[frame, b, 0] = window_pair[b, 0]
                frame_pair[frame, b, 1] = window_pair[b, 1]
                window[b] = np.inf
                window_pair[b, 0] = window_pair[b, 1] = -1
            frame += 1
        if k == steps:
            break
        current, spare = spare, current
        for b in range(batch):  # lists a robot has outgrown, rebuilt for step k + 1
            if listed and proximity.due(b, current[0], outgrown[b], bodies, search):
                if cores is not None:
                    proximity.rebuild_parallel(b, k + 1, current[0], near, velocity, dt, (
                        nx, ny, next_vx, next_vy, angular_velocity), search, bodies, False)
                else:
                    proximity.rebuild(b, k + 1, current[0], near, velocity, dt, (
                        nx, ny, next_vx, next_vy, angular_velocity), search, bodies, False)
    for b in range(batch):
        for i in prange(n):
            peak_speed[b, i] = max(peak_speed[b, i], speed_now[b, i])
            peak_turn[b, i] = max(peak_turn[b, i], turn_now[b, i])
            if listed:
                closest[b, i] = min(closest[b, i], near[b, i])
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


_serial = njit(nogil=True, error_model="numpy")(_chunk)


@njit(cache=True, nogil=True, error_model="numpy")
def chunk_serial(start, stop, state, target, wiring, params, totals, frames, bodies, cores):
    """:func:`_chunk` on one core (a separate cached function: numba keeps one cache entry per
    Python function, so the two variants cannot share ``_chunk``'s); ``cores`` is ignored."""
    return _serial(start, stop, state, target, wiring, params, totals, frames, bodies, None)


chunk_parallel = njit(cache=True, nogil=True, parallel=PRANGE_ONLY, error_model="numpy")(_chunk)
