r"""One step's passes over the robots, shared by the kernel's two variants.

:mod:`~escortctl.engine.kernel` steps a stretch of steps; each step runs three passes over the
robots, written here: (1) :func:`_observe`, the bearings phi_i (with continuous bearings,
lifted, less their slots: :func:`observe_first`) and the target's estimated velocity and
acceleration; (2) :func:`law`: e_i of (18), v_i (23) and phi_i-dot (14); (3)
:func:`move`: e_i-dot and w_i (28), limits, peaks, the frame, the separation of the step, the
next state, and pass 1 of the next step for the same robot.

Passes 2 and 3 are functions of their own, compiled and cached once for both variants: the
one-core variant calls each for the whole batch, the every-core one for one slice of a
member's robots per thread, in a parallel loop whose body is only that call (so numba's
parallel lowering, slow to compile, sees little code: the every-core variant compiles in about
26-28 s once the one-core one is cached, not 57-62 s). Three rules keep them as fast as numba's own
parallel loops:

- they inline functions of scalars only: every array a function inlined in the robot loop
  takes costs numba two reference counts (atomic operations) per robot and step, which it
  does not prune outside its parallel loops (they were 40 % of the one-core variant's time:
  docs/performance.md). So :func:`_observe` takes and returns floats, and the neighbour-list
  scan is written out in :func:`move` around :func:`escortctl.engine.proximity.consider`;
- robots are numbered with unsigned integers (:data:`UNSIGNED_ONE`);
- the scratch arrays travel as a :class:`Scratch` made where the parallel loop is.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from escortctl.engine import proximity, twins
from escortctl.engine.cells import SLACK
from escortctl.engine.jit import njit

__all__ = ["METHODS", "SLOTS", "TD_FORMS", "Scratch", "exchange", "law", "move",
           "observe_first"]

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
RATE_X, RATE_Y = 19, 20  # q_it-dot of (5), for the Euler step (noisy measurements, lossy links)
SLOTS = 21
#: The passes number robots with unsigned integers (``i + UNSIGNED_ONE``: an int64 1 would
#: make it a float): numba wraps a negative signed index around, a compare and a select on
#: each of the fifty or so accesses of a robot's step, as numba's own parallel loops do not.
UNSIGNED_ONE = np.uint64(1)


@njit(cache=True, inline="always", error_model="numpy")  # the loop, from here
def _observe(px, py, th, ex, ey, td_x, td_y, td_ux, td_uy, c, qx, qy, tvx, tvy, tax, tay,
             params):
    """Pass 1 for one robot, from its (measured) pose, its estimate q_it, the
    differentiator's state (x1, x2), its c_i = (H^-1 a)_i, the anchor (qx, qy) of its
    estimate (c_i q_t; p_i with noisy target measurements: :func:`twins.exact_rates`) and the
    target's motion: (phi_i, r_i, cos phi_i, sin phi_i, cos theta_i, sin theta_i, u_i, a_i,
    q_it-dot), the bearing and what passes 2 and 3 need, with the target's velocity and
    acceleration estimates u_i and a_i by the scenario's method, and the estimate's rate of
    (5) for the Euler step that noisy measurements take (pass 3; over lossy links
    :func:`exchange` makes it again from what each robot holds). Scalars in, scalars out:
    every array a function inlined in the robot loop takes costs numba two reference counts
    per robot and step, which the one-core variant does not prune (docs/performance.md)."""
    gain = params.estimator_gain
    rate_x = -gain * (ex - qx) + c * tvx  # (as twins.exact_rates's u_i)
    rate_y = -gain * (ey - qy) + c * tvy
    if params.velocity_method == TRACKING_DIFFERENTIATOR:  # its state; x2's rate as a_i
        ux, uy = td_ux, td_uy
        if params.td_form == FHAN:
            ax = twins.fhan(td_x - ex, ux, params.td_speed, params.dt)
            ay = twins.fhan(td_y - ey, uy, params.td_speed, params.dt)
        else:
            ax = twins.sign_form(td_x - ex, ux, params.td_speed)
            ay = twins.sign_form(td_y - ey, uy, params.td_speed)
    elif params.velocity_method == ESTIMATOR:
        ux, uy, ax, ay = twins.exact_rates(ex, ey, c, qx, qy, tvx, tvy, tax, tay, gain)
    else:
        ux, uy, ax, ay = tvx, tvy, tax, tay
    dx = px - ex
    dy = py - ey
    r = math.sqrt(dx * dx + dy * dy)
    return (math.atan2(dy, dx), r, dx / r, dy / r, math.cos(th), math.sin(th), ux, uy, ax,
            ay, rate_x, rate_y)


@njit(cache=True, error_model="numpy")
def observe_first(b, i, k, pose, estimate, td_position, td_rate, noise, has_noise, anchor,
                  has_anchor, target_now, ones_response, params, phi, keep, lifted,
                  bearing_slots):
    """:func:`_observe` for robot i of member b at a chunk's first step k, into ``phi`` and
    ``keep`` (later steps are observed by pass 3). With continuous bearings
    (``params.continuous``) it lifts the bearing from ``lifted[(k - 1) % 3]`` into
    ``lifted[k % 3]`` (:func:`escortctl.method.bearings.lift`) and ``phi`` gets psi_i - s_i,
    as the numpy engine's offsets: (18) sums their raw differences and the messages carry
    them (:func:`exchange`). Out of line: inlining it twice costs
    compile time only; cached, so that the second variant to compile loads it (2 s)."""
    px, py, th = pose[b, i, 0], pose[b, i, 1], pose[b, i, 2]
    if has_noise:
        px, py, th = px + noise[0, b, i, 0], py + noise[0, b, i, 1], th + noise[0, b, i, 2]
    tx, ty, tvx, tvy, tax, tay = target_now
    c = ones_response[i]
    qx, qy = (anchor[0, b, i, 0], anchor[0, b, i, 1]) if has_anchor else (c * tx, c * ty)
    (bearing, keep[b, i, R_I], keep[b, i, COS_PHI], keep[b, i, SIN_PHI],
     keep[b, i, COS_THETA], keep[b, i, SIN_THETA], keep[b, i, UX], keep[b, i, UY],
     keep[b, i, AX], keep[b, i, AY], keep[b, i, RATE_X], keep[b, i, RATE_Y]) = _observe(
        px, py, th, estimate[b, i, 0], estimate[b, i, 1], td_position[b, i, 0],
        td_position[b, i, 1], td_rate[b, i, 0], td_rate[b, i, 1], c, qx, qy, tvx, tvy, tax,
        tay, params)
    if params.continuous:
        psi = twins.lift(lifted[(k + 2) % 3, b, i], bearing)  # (step k - 1's row)
        lifted[k % 3, b, i] = psi
        bearing = psi - bearing_slots[b, i]
    phi[b, i] = bearing


@njit(cache=True, error_model="numpy")
def exchange(b, k, start, estimate, phi, keep, network, target_now, params):
    """Member b's messages of step k over links that lose or delay them, as
    :meth:`escortctl.method.network.Network.exchange` sends and delivers them, then what each
    robot makes of what it holds, as the numpy engine does: e_i of (18) from its neighbours'
    bearings as received, each brought forward over its age with the sender's rate, into
    ``network.link_error``; and q_it-dot of (5) as a real team evaluates it, row by row from
    the estimates received (brought forward with the receiver's own last rate) and their
    rates (:func:`escortctl.method.estimator.distributed_derivative`), into ``keep``'s
    RATE_X and RATE_Y, and for the estimator method into u_i, with a_i its change over the
    step. Once a step, on one core, after pass 1 (the bearings) and before pass 2."""
    (sender, weight, delta, into_start, into_link, degree, target_links, delay, history, held,
     sent_step, last_rate, last_phi_rate, rate_before, link_error, delivered,
     measured) = network
    n = phi.shape[1]
    slot = k % (delay + 1)
    for i in range(n):
        sent = history[slot, b, i]
        sent[0], sent[1] = estimate[b, i, 0], estimate[b, i, 1]
        sent[2], sent[3] = last_rate[b, i, 0], last_rate[b, i, 1]
        sent[4], sent[5] = phi[b, i], last_phi_rate[b, i]
    row = k - start
    if k >= delay:
        arriving = (k - delay) % (delay + 1)
        every = delivered.shape[0] == 0  # (no loss: every message arrives)
        for d in range(sender.shape[0]):
            if every or delivered[row, b, d]:
                for f in range(6):
                    held[b, d, f] = history[arriving, b, sender[d], f]
                sent_step[b, d] = k - delay
    tx, ty, tvx, tvy = target_now
    dt, gain = params.dt, params.estimator_gain
    noisy = measured.shape[0] > 0
    for i in range(n):
        own_x, own_y = last_rate[b, i, 0], last_rate[b, i, 1]
        rate_before[b, i, 0], rate_before[b, i, 1] = own_x, own_y
        e, sum_x, sum_y, rate_sum_x, rate_sum_y = 0.0, 0.0, 0.0, 0.0, 0.0
        for p in range(into_start[i], into_start[i + 1]):
            d = into_link[p]
            w, age = weight[d], (k - sent_step[b, d]) * dt
            if params.continuous:  # offsets psi_i - s_i: the raw differences of (18)
                e += w * (phi[b, i] - (held[b, d, 4] + age * held[b, d, 5]))
            else:
                e += w * twins.wrap(phi[b, i] - (held[b, d, 4] + age * held[b, d, 5])
                                    - delta[d])
            sum_x += w * (held[b, d, 0] + age * own_x)
            sum_y += w * (held[b, d, 1] + age * own_y)
            rate_sum_x += w * held[b, d, 2]
            rate_sum_y += w * held[b, d, 3]
        link_error[b, i] = e
        a, ex, ey = target_links[i], estimate[b, i, 0], estimate[b, i, 1]
        mx, my = (measured[row, b, i, 0], measured[row, b, i, 1]) if noisy else (tx, ty)
        lam = degree[i] + a
        rate_x, rate_y = 0.0, 0.0  # (no neighbour and no link: the estimate stays)
        if lam != 0.0:
            rate_x = (-gain * (degree[i] * ex - sum_x + a * (ex - mx)) + rate_sum_x
                      + a * tvx) / lam
            rate_y = (-gain * (degree[i] * ey - sum_y + a * (ey - my)) + rate_sum_y
                      + a * tvy) / lam
        kp = keep[b, i]
        kp[RATE_X], kp[RATE_Y] = rate_x, rate_y
        if params.velocity_method == ESTIMATOR:
            kp[UX], kp[UY] = rate_x, rate_y
            kp[AX] = (rate_x - own_x) / dt if k > 0 else 0.0 * rate_x
            kp[AY] = (rate_y - own_y) / dt if k > 0 else 0.0 * rate_y


class Scratch(NamedTuple):
    """A stretch's working arrays, by member b and robot i, shared by the passes."""

    keep: np.ndarray  # (B, n, SLOTS): what pass 3 needs of robot i from passes 1 and 2
    phi: np.ndarray  # (B, n): the bearings phi_i
    rate_of_phi: np.ndarray  # (B, n): phi_i-dot (14)
    velocity: np.ndarray  # (B, n, 2): v_i (cos, sin) of the heading, for the allowances
    near: np.ndarray  # (B, n): each robot's nearest gap found, at most T_i
    partner: np.ndarray  # (B, n): and its partner
    touching: np.ndarray  # (B, n): its partners above it in contact
    saturated: np.ndarray  # (B, n): whether its commands were clipped at the step
    command_v: np.ndarray  # (B, n): its commands before the limits (for the event)
    command_w: np.ndarray
    speed_now: np.ndarray  # (B, n): |v|, |w| of the last step, for the peaks one step late
    turn_now: np.ndarray
    tallies: np.ndarray  # (B, slices, 4): per slice of robots, pass 3's bad, moved, least
    # and touched (the counts as floats: exact far beyond any team's size)


@njit(cache=True, error_model="numpy")
def law(b0, b1, lo, hi, wiring, params, scratch, link_error):
    """Pass 2 for robots lo <= i < hi of members b0 <= b < b1: e_i of (18), v_i (23),
    phi_i-dot (14), and what pass 3 needs of them, from pass 1's ``scratch.keep``.

    A function of its own, not inlined, so that both variants share its compiled code: the
    one-core one calls it for every robot of every member at once, the every-core one for a
    slice of one member's robots per thread (:func:`escortctl.engine.kernel._chunk`)."""
    edge_i, edge_j, delta, row_start, row_edge, row_weight, active, _, _ = wiring
    radius, angular_velocity, k1 = params.radius, params.angular_velocity, params.k1
    h_code, h_gain, v_max = params.h_code, params.h_gain, params.v_max
    keep, phi, rate_of_phi, velocity = (scratch.keep, scratch.phi, scratch.rate_of_phi,
                                        scratch.velocity)
    for b in range(b0, b1):
        for i in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: see UNSIGNED_ONE)
            kp = keep[b, i]
            r, cos_phi, sin_phi = kp[R_I], kp[COS_PHI], kp[SIN_PHI]
            ux, uy = kp[UX], kp[UY]
            e = 0.0
            if params.lossy:  # from the bearings received (exchange)
                e = link_error[b, i]
            elif params.continuous:  # phi holds psi_i - s_i: the raw differences of (18)
                for p in range(row_start[i], row_start[i + UNSIGNED_ONE]):
                    q = row_edge[p]
                    e += row_weight[p] * (phi[b, edge_i[q]] - phi[b, edge_j[q]])
            else:
                for p in range(row_start[i], row_start[i + UNSIGNED_ONE]):
                    q = row_edge[p]
                    e += row_weight[p] * twins.wrap(phi[b, edge_i[q]] - phi[b, edge_j[q]]
                                                    - delta[q])
            psi = ux * cos_phi + uy * sin_phi  # (13)
            big_phi = uy * cos_phi - ux * sin_phi  # (14)
            h, h_slope = twins.h_and_slope(h_code, h_gain, e)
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
            kp[S_I], kp[H_SLOPE] = s, h_slope
            speed = min(v, v_max) if active[i] else 0.0  # as applied, or about
            velocity[b, i, 0], velocity[b, i, 1] = speed * cos_theta, speed * sin_theta


@njit(cache=True, error_model="numpy")
def move(b0, b1, lo, hi, slot, k, start, stop, frame, is_frame, pending, now, current, spare,
          noise, anchor, wiring, params, totals, frames, scratch, bodies, lists, level,
          network, lifted):
    """Pass 3 for robots lo <= i < hi of members b0 <= b < b1 (shared by both variants, as
    :func:`law` is): e_i-dot and w_i (28), limits, peaks, the frame, the separation of the
    step, the next state into ``spare``, and pass 1 of the next step. ``now`` holds the
    target's samples of this step and the next; ``level`` is G(k) by member. Into
    ``scratch.tallies[b, slot]``: the robots whose commands or pose are not finite, those
    beyond their allowance, the smallest gap found and the pairs in contact. ``lists`` holds
    the arrays of the :class:`~escortctl.engine.proximity.Search` that the scan reads, as a
    plain tuple: numba's parallel loops rebuild a named tuple by its class's name, which
    they find only for a tuple made by calling the class where the loop is."""
    tx, ty, nx, ny, next_vx, next_vy, next_ax, next_ay = now
    cur_pose, cur_estimate, cur_td_position, cur_td_rate = current
    new_pose, new_estimate, new_td_position, new_td_rate = spare
    (edge_i, edge_j, _, row_start, row_edge, row_weight, active, ones_response,
     bearing_slots) = wiring
    steps, dt, radius = params.steps, params.dt, params.radius
    k1, k2, k3 = params.k1, params.k2, params.k3
    limited, v_max, w_max = params.limited, params.v_max, params.w_max
    peak_speed, peak_turn = totals.peak_speed, totals.peak_turn
    keep, phi, rate_of_phi = scratch.keep, scratch.phi, scratch.rate_of_phi
    near, partner, touching = scratch.near, scratch.partner, scratch.touching
    saturated, command_v, command_w = scratch.saturated, scratch.command_v, scratch.command_w
    speed_now, turn_now = scratch.speed_now, scratch.turn_now
    body, closest = bodies.radius, bodies.closest
    order, runs, run_count, listing, length, cutoff, direct, reference, allowance, motion = (
        lists)
    has_noise = noise.shape[0] > 0
    has_anchor = anchor.shape[0] > 0
    lossy = params.lossy
    link_weight, into_start, into_link = network.weight, network.into_start, network.into_link
    held, last_rate, last_phi_rate = network.held, network.last_rate, network.last_phi_rate
    # (else: all pairs, in tally.fold; or no measure at all, to time the rest: bench/run.py)
    listed = cur_pose.shape[1] > proximity.ALL_PAIRS_UP_TO and params.separation
    for b in range(b0, b1):
        bad, moved, least, touched = 0, 0, np.inf, 0
        if listed:  # the frame's map for the check (proximity.carry)
            origin_x, origin_y, turn_cos, turn_sin = (motion[b, 0], motion[b, 1],
                                                      motion[b, 2], motion[b, 3])
        for i in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: see UNSIGNED_ONE)
            kp = keep[b, i]
            cos_phi, sin_phi = kp[COS_PHI], kp[SIN_PHI]
            ax, ay = kp[AX], kp[AY]
            psi, big_phi, v, cos_alpha = kp[PSI], kp[BIG_PHI], kp[V_I], kp[COS_ALPHA]
            g, big_a, big_b, chi, s = kp[G_I], kp[BIG_A], kp[BIG_B], kp[CHI], kp[S_I]
            rate = rate_of_phi[b, i]
            e_rate = 0.0
            if lossy:  # the neighbours' rates as received
                for p in range(into_start[i], into_start[i + UNSIGNED_ONE]):
                    d = into_link[p]
                    e_rate += link_weight[d] * (rate - held[b, d, 5])
            else:
                for p in range(row_start[i], row_start[i + UNSIGNED_ONE]):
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
                bad += 1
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
                frames.pose[frame, b, i, 0], frames.pose[frame, b, i, 1] = x, y
                frames.pose[frame, b, i, 2] = th
                frames.v[frame, b, i], frames.w[frame, b, i] = v_out, w_out
                frames.estimate[frame, b, i, 0] = cur_estimate[b, i, 0]
                frames.estimate[frame, b, i, 1] = cur_estimate[b, i, 1]
                frames.velocity[frame, b, i, 0] = kp[UX]
                frames.velocity[frame, b, i, 1] = kp[UY]
                frames.saturated[frame, b, i] = saturated[b, i]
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
                    robot = np.int64(i)  # (signed, to compare with its partners' numbers)
                    if length[b, i] >= 0:
                        for entry in range(length[b, i]):
                            j = listing[b, i, entry]
                            found, mate, touch = proximity.consider(
                                robot, j, cur_pose[b, j, 0] - x, cur_pose[b, j, 1] - y, threshold,
                                own_radius, body[j], found, mate, touch)
                    else:  # a long list: its cells
                        for cells_run in range(run_count[b, i]):
                            for entry in range(runs[b, i, cells_run, 0],
                                               runs[b, i, cells_run, 1]):
                                j = order[b, entry]
                                found, mate, touch = proximity.consider(
                                    robot, j, cur_pose[b, j, 0] - x, cur_pose[b, j, 1] - y,
                                    threshold, own_radius, body[j], found, mate, touch)
                    near[b, i], partner[b, i], touching[b, i] = found, mate, touch
                    least = min(least, found)
                    touched += touch
                    if proximity.outgrown(next_x, next_y, origin_x, origin_y, turn_cos,
                                          turn_sin, reference[b, i, 0], reference[b, i, 1],
                                          allowance[b, i]):
                        moved += 1
            ex, ey = cur_estimate[b, i, 0], cur_estimate[b, i, 1]
            c = ones_response[i]
            # Noisy target measurements ((5) solved) or lossy links ((5) row by row): an
            # Euler step, as the numpy engine takes.
            if on and (has_anchor or lossy):
                ex, ey = ex + dt * kp[RATE_X], ey + dt * kp[RATE_Y]
            elif on:
                ex, ey = twins.advance(ex, ey, c, tx, ty, nx, ny, params.decay)
            if lossy:  # what robot i sends next step: this step's rates
                last_rate[b, i, 0] = kp[RATE_X] if on else 0.0
                last_rate[b, i, 1] = kp[RATE_Y] if on else 0.0
                last_phi_rate[b, i] = rate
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
                if has_anchor:
                    qx, qy = anchor[k + 1 - start, b, i, 0], anchor[k + 1 - start, b, i, 1]
                else:
                    qx, qy = c * nx, c * ny
                (bearing, kp[R_I], kp[COS_PHI], kp[SIN_PHI], kp[COS_THETA], kp[SIN_THETA],
                 kp[UX], kp[UY], kp[AX], kp[AY], kp[RATE_X], kp[RATE_Y]) = _observe(
                    x, y, th, ex, ey, td_x, td_y, td_ux, td_uy, c, qx, qy, next_vx, next_vy,
                    next_ax, next_ay, params)
                if params.continuous:  # (as observe_first: psi of step k + 1, then s_i off)
                    psi = twins.lift(lifted[k % 3, b, i], bearing)
                    lifted[(k + 1) % 3, b, i] = psi
                    bearing = psi - bearing_slots[b, i]
                phi[b, i] = bearing
        tallies = scratch.tallies
        tallies[b, slot, 0], tallies[b, slot, 1] = bad, moved
        tallies[b, slot, 2], tallies[b, slot, 3] = least, touched
