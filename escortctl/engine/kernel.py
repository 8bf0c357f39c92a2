r"""The engine's inner loop compiled with numba: optional (``pip install 'escortctl[fast]'``).

The numpy blocks (:mod:`~escortctl.method.controller`, :mod:`~escortctl.method.unicycle`,
:mod:`~escortctl.method.estimator`, :mod:`~escortctl.method.differentiator`) stay the
reference. This module
evaluates *the same expressions in the same order* robot by robot, fused into one loop over
steps, so the Python and numpy overhead per step (about 60 array operations) disappears:

- the law (18)-(28) exactly as :func:`escortctl.method.controller.commands` writes it: every edge
  term of e_i (18) and e_i-dot is wrapped once and summed through the rows of the incidence
  matrix D in D's own order, as the sparse product does;
- the plant: exact arcs (:mod:`escortctl.method.unicycle`);
- the estimator with ideal links and exact target measurements: its exact step and its
  closed-form rates (:meth:`escortctl.method.estimator.Estimator.exact_rates`), with c = H^-1 a;
- the tracking differentiator, fhan or sign form (:mod:`escortctl.method.differentiator`);
- actuator limits, peaks, saturation counts, pose noise drawn by the caller.

Lossy or late links and noisy target measurements (which need a solve of (5) each step) are
left to the numpy engine; :func:`escortctl.engine.simulate` chooses. Results agree with the
numpy path to rounding: the transcendental functions come from different libraries, so the
last bits differ, and the tests bound the difference over whole runs of every bundled scenario
(1e-9). Compiled code is cached on disk by numba (``cache=True``), so only the first run on a
machine pays the compile time.

Loops over robots use ``prange``: the ``parallel`` variant spreads them over the cores, the
serial variant (the same code, compiled without ``parallel``) avoids the thread start-up for
small teams.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from escortctl.method.angles import SERIES_BELOW

METHODS = {"tracking-differentiator": 0, "estimator": 1, "exact": 2}
H_KINDS = {"tanh": 0, "atan": 1, "algebraic": 2}
TD_FORMS = {"fhan": 0, "sign": 1}
PI = math.pi
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always", error_model="numpy")
def _wrap(x: float) -> float:
    wrapped = x - TWO_PI * math.floor((x + PI) / TWO_PI)  # as escortctl.method.angles.wrap
    if wrapped < -PI:
        return wrapped + TWO_PI
    return wrapped - TWO_PI if wrapped >= PI else wrapped


@njit(cache=True, inline="always", error_model="numpy")
def _sin_over(x: float, sin_x: float) -> float:
    return 1.0 if x == 0.0 else sin_x / x  # as escortctl.method.angles.sin_over


@njit(cache=True, inline="always", error_model="numpy")
def _one_minus_cos_over(x: float, sin_x: float, cos_x: float) -> float:
    if x == 0.0:  # as escortctl.method.angles.one_minus_cos_over
        return 0.0
    return (sin_x * sin_x / (1.0 + cos_x) if cos_x > 0.0 else 1.0 - cos_x) / x


@njit(cache=True, inline="always", error_model="numpy")
def _small_cos_sin(x: float) -> tuple[float, float]:
    if abs(x) < SERIES_BELOW:  # as escortctl.method.angles.small_cos_sin
        x2 = x * x
        return 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0), x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0))
    return math.cos(x), math.sin(x)


@njit(cache=True, inline="always", error_model="numpy")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (x if x != x else 0.0))


@njit(cache=True, inline="always", error_model="numpy")
def _fhan(error: float, rate: float, speed: float, h0: float) -> float:
    d = speed * h0
    d0 = h0 * d
    y = error + h0 * rate
    a0 = math.sqrt(d * d + 8.0 * speed * abs(y))
    a = rate + 0.5 * (a0 - d) * _sign(y) if abs(y) > d0 else rate + y / h0
    return -speed * _sign(a) if abs(a) > d else -speed * a / d


@njit(cache=True, inline="always", error_model="numpy")
def _h(kind: int, gain: float, e: float) -> float:
    if kind == 0:
        return gain * math.tanh(e)
    if kind == 1:
        return gain * (2.0 / np.pi) * math.atan(e)
    return gain * e / math.sqrt(1.0 + e * e)


@njit(cache=True, inline="always", error_model="numpy")
def _h_derivative(kind: int, gain: float, e: float) -> float:
    if kind == 0:
        t = math.tanh(e)
        return gain * (1.0 - t * t)
    if kind == 1:
        return gain * (2.0 / np.pi) / (1.0 + e * e)
    return gain / (1.0 + e * e) ** 1.5


@njit(cache=True, inline="always", error_model="numpy")
def _observe(b, i, row, pose, estimate, td_position, td_rate, noise, has_noise, tx, ty, tvx,
             tvy, tax, tay, ones_response, method, td_form, td_speed, dt, gain, phi, keep):
    """Pass 1 for robot i of member b: its bearing phi_i, and into ``keep`` what passes 2
    and 3 need: r_i, cos and sin of phi_i, the (measured) heading with its cosine and sine,
    and the target velocity and acceleration estimates u_i, a_i by the scenario's method."""
    px, py, th = pose[b, i, 0], pose[b, i, 1], pose[b, i, 2]
    if has_noise:
        px = px + noise[row, b, i, 0]
        py = py + noise[row, b, i, 1]
        th = th + noise[row, b, i, 2]
    ex, ey = estimate[b, i, 0], estimate[b, i, 1]
    c = ones_response[i]
    if method == 0:  # tracking differentiator: its state, and fhan as acceleration
        ux, uy = td_rate[b, i, 0], td_rate[b, i, 1]
        if td_form == 0:
            ax = _fhan(td_position[b, i, 0] - ex, ux, td_speed, dt)
            ay = _fhan(td_position[b, i, 1] - ey, uy, td_speed, dt)
        else:
            ax = -td_speed * _sign(td_position[b, i, 0] - ex
                                   + ux * abs(ux) / (2.0 * td_speed))
            ay = -td_speed * _sign(td_position[b, i, 1] - ey
                                   + uy * abs(uy) / (2.0 * td_speed))
    elif method == 1:  # the estimator's closed-form rates
        ux = -gain * (ex - c * tx) + c * tvx
        uy = -gain * (ey - c * ty) + c * tvy
        ax = -gain * (ux - c * tvx) + c * tax
        ay = -gain * (uy - c * tvy) + c * tay
    else:
        ux, uy, ax, ay = tvx, tvy, tax, tay
    dx = px - ex
    dy = py - ey
    r = math.sqrt(dx * dx + dy * dy)
    phi[b, i] = math.atan2(dy, dx)
    kp = keep[b, i]
    kp[0], kp[1], kp[2], kp[3] = r, dx / r, dy / r, th
    kp[19], kp[20] = math.cos(th), math.sin(th)
    kp[4], kp[5], kp[6], kp[7] = ux, uy, ax, ay


def _chunk(k0, k1, state, target, wiring, params, totals, frames):
    """Steps k0 <= k < k1 of :func:`escortctl.engine.simulate`, in place; returns k1, or the
    first step whose commands or pose are not finite (its state is left as it was).

    Three passes over the robots per step, each parallel: (1) :func:`_observe`, the bearings
    phi_i; (2) e_i of (18), v_i (23) and phi_i-dot (14); (3) e_i-dot and w_i (28), limits,
    peaks, the frame, and the next state, written to a second buffer so that a step that
    fails leaves the state as it was. Pass 1 only needs the robot's own state, so pass 3 ends
    by observing the next step for its robot: two hand-overs between threads per step, not
    three. The edge terms of e_i and e_i-dot are evaluated at each end of the edge, with the
    very same expression, which spares a pass over the edges.
    """
    pose, estimate, td_position, td_rate, noise = state
    target_position, target_velocity, target_acceleration, target_start = target
    edge_i, edge_j, delta, row_start, row_edge, row_weight, active, ones_response = wiring
    (steps, dt, radius, angular_velocity, k1_gain, k2_gain, k3_gain, h_kind, h_gain, decay,
     gain, method, td_form, td_speed, limited, v_max, w_max, log_every) = params
    (peak_speed, peak_turn, saturated_steps, first_saturation, saturation_v,
     saturation_w) = totals
    frame_pose, frame_v, frame_w, frame_estimate, frame_velocity, frame_saturated = frames
    batch, n = pose.shape[0], pose.shape[1]
    has_noise = noise.shape[0] > 0
    phi = np.empty((batch, n))
    rate_of_phi = np.empty((batch, n))
    keep = np.empty((batch, n, 21))  # per robot: what pass 3 needs from passes 1 and 2
    saturated = np.zeros((batch, n), dtype=np.bool_)
    command_v = np.empty((batch, n))  # member 0's unclipped commands feed the event
    command_w = np.empty((batch, n))
    state = (pose, estimate, td_position, td_rate)  # swapped with spare each step
    spare = (pose.copy(), estimate.copy(), td_position.copy(), td_rate.copy())
    # |v|, |w| of the last step, folded into the peaks one step late (by pass 3 of the next
    # step, or at the end), so that a step that fails does not count, as in numpy.
    speed_now = np.zeros((batch, n))
    turn_now = np.zeros((batch, n))
    pending = False
    frame = 0
    for k in range(k0, k1):
        cur_pose, cur_estimate, cur_td_position, cur_td_rate = state
        new_pose, new_estimate, new_td_position, new_td_rate = spare
        o = k - target_start
        tx, ty = target_position[o, 0], target_position[o, 1]
        tvx, tvy = target_velocity[o, 0], target_velocity[o, 1]
        tax, tay = target_acceleration[o, 0], target_acceleration[o, 1]
        nx, ny = target_position[o + 1, 0], target_position[o + 1, 1]
        next_vx, next_vy = target_velocity[o + 1, 0], target_velocity[o + 1, 1]
        next_ax, next_ay = target_acceleration[o + 1, 0], target_acceleration[o + 1, 1]
        if k == k0:  # later steps are observed at the end of pass 3, robot by robot
            for b in range(batch):
                for i in prange(n):
                    _observe(b, i, k - k0, cur_pose, cur_estimate, cur_td_position,
                             cur_td_rate, noise, has_noise, tx, ty, tvx, tvy, tax, tay,
                             ones_response, method, td_form, td_speed, dt, gain, phi, keep)
        for b in range(batch):
            for i in prange(n):
                kp = keep[b, i]
                r, cos_phi, sin_phi, th = kp[0], kp[1], kp[2], kp[3]
                ux, uy = kp[4], kp[5]
                e = 0.0
                for p in range(row_start[i], row_start[i + 1]):
                    q = row_edge[p]
                    e += row_weight[p] * _wrap(phi[b, edge_i[q]] - phi[b, edge_j[q]] - delta[q])
                psi = ux * cos_phi + uy * sin_phi  # (13)
                big_phi = uy * cos_phi - ux * sin_phi  # (14)
                h = _h(h_kind, h_gain, e)
                chi = r - radius  # (19)
                big_a = -k1_gain * chi + psi
                big_b = radius * (angular_velocity - h) + big_phi
                v = math.sqrt(big_a * big_a + big_b * big_b)  # (23)
                # The angles through their sines and cosines, as escortctl.method.controller does.
                cos_theta, sin_theta = kp[19], kp[20]
                cos_alpha = cos_theta * cos_phi + sin_theta * sin_phi  # alpha = theta - phi
                sin_alpha = sin_theta * cos_phi - cos_theta * sin_phi
                cos_beta, sin_beta = big_a / v, big_b / v
                sin_s = sin_alpha * cos_beta - cos_alpha * sin_beta  # s = alpha - beta
                cos_s = cos_alpha * cos_beta + sin_alpha * sin_beta
                s = math.atan2(sin_s, cos_s)
                g = (cos_alpha * _one_minus_cos_over(s, sin_s, cos_s)
                     - sin_alpha * _sin_over(s, sin_s))  # (25)
                rate_of_phi[b, i] = (v * sin_alpha - big_phi) / r  # (14)
                kp[8], kp[9], kp[10], kp[11] = psi, big_phi, e, v
                kp[12], kp[13], kp[14], kp[15] = cos_alpha, g, big_a, big_b
                kp[16], kp[17] = chi, s
                kp[18] = _h_derivative(h_kind, h_gain, e)  # shares tanh(e) with h
        bad = 0
        is_frame = k % log_every == 0 or k == steps
        for b in range(batch):
            for i in prange(n):
                kp = keep[b, i]
                cos_phi, sin_phi = kp[1], kp[2]
                ax, ay = kp[6], kp[7]
                psi, big_phi, e, v, cos_alpha, g = kp[8], kp[9], kp[10], kp[11], kp[12], kp[13]
                big_a, big_b, chi, s = kp[14], kp[15], kp[16], kp[17]
                rate = rate_of_phi[b, i]
                e_rate = 0.0
                for p in range(row_start[i], row_start[i + 1]):
                    q = row_edge[p]
                    e_rate += row_weight[p] * (rate_of_phi[b, edge_i[q]]
                                               - rate_of_phi[b, edge_j[q]])
                r_rate = v * cos_alpha - psi  # (13)
                psi_rate = ax * cos_phi + ay * sin_phi + rate * big_phi
                big_phi_rate = ay * cos_phi - ax * sin_phi - rate * psi
                a_rate = -k1_gain * r_rate + psi_rate
                b_rate = -radius * kp[18] * e_rate + big_phi_rate
                beta_rate = (big_a * b_rate - big_b * a_rate) / (v * v)
                w = rate + beta_rate - k2_gain * s - k3_gain * v * g * chi  # (28)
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
                    frame_pose[frame, b, i, 0] = x
                    frame_pose[frame, b, i, 1] = y
                    frame_pose[frame, b, i, 2] = th
                    frame_v[frame, b, i] = v_out
                    frame_w[frame, b, i] = w_out
                    frame_estimate[frame, b, i, 0] = cur_estimate[b, i, 0]
                    frame_estimate[frame, b, i, 1] = cur_estimate[b, i, 1]
                    frame_velocity[frame, b, i, 0] = kp[4]
                    frame_velocity[frame, b, i, 1] = kp[5]
                    frame_saturated[frame, b, i] = saturated[b, i]
                # The next state (unicycle.step, Estimator.advance, the differentiator).
                turn = w_out * dt
                half = 0.5 * turn
                cos_half, sin_half = _small_cos_sin(half)
                length = v_out * dt * (1.0 if half == 0.0 else sin_half / half)
                if has_noise:  # the controller saw a noisy heading; the plant turns the true one
                    cos_theta, sin_theta = math.cos(th), math.sin(th)
                else:
                    cos_theta, sin_theta = kp[19], kp[20]
                cos_mid = cos_theta * cos_half - sin_theta * sin_half
                sin_mid = sin_theta * cos_half + cos_theta * sin_half
                new_pose[b, i, 0] = x + length * cos_mid
                new_pose[b, i, 1] = y + length * sin_mid
                new_pose[b, i, 2] = _wrap(th + turn)
                ex, ey = cur_estimate[b, i, 0], cur_estimate[b, i, 1]
                if on:
                    c = ones_response[i]
                    ex = decay * (ex - c * tx) + c * nx
                    ey = decay * (ey - c * ty) + c * ny
                new_estimate[b, i, 0], new_estimate[b, i, 1] = ex, ey
                if method == 0:
                    for c2 in range(2):
                        position, td = cur_td_position[b, i, c2], cur_td_rate[b, i, c2]
                        new_td_position[b, i, c2] = position + dt * td
                        new_td_rate[b, i, c2] = td + dt * kp[6 + c2]
                if k + 1 < k1 and k < steps:  # pass 1 of the next step, for this robot only
                    _observe(b, i, k + 1 - k0, new_pose, new_estimate, new_td_position,
                             new_td_rate, noise, has_noise, nx, ny, next_vx, next_vy,
                             next_ax, next_ay, ones_response, method, td_form, td_speed, dt,
                             gain, phi, keep)
        if bad > 0:
            _restore(state, pose, estimate, td_position, td_rate)
            return k
        pending = True
        if limited:
            for b in range(batch):
                for i in range(n):
                    if saturated[b, i]:
                        saturated_steps[b, i] += 1
                        if first_saturation[i] < 0:
                            first_saturation[i] = k
                            saturation_v[i] = command_v[0, i]
                            saturation_w[i] = command_w[0, i]
        if is_frame:
            frame += 1
        if k == steps:
            break
        state, spare = spare, state
    for b in range(batch):
        for i in prange(n):
            peak_speed[b, i] = max(peak_speed[b, i], speed_now[b, i])
            peak_turn[b, i] = max(peak_turn[b, i], turn_now[b, i])
    _restore(state, pose, estimate, td_position, td_rate)
    return k1


@njit(cache=True)
def _restore(state, pose, estimate, td_position, td_rate):
    """Copy the final state into the caller's arrays, if it lives in the spare buffers."""
    if state[0] is not pose:
        pose[...] = state[0]
        estimate[...] = state[1]
        td_position[...] = state[2]
        td_rate[...] = state[3]


_serial = njit(nogil=True, error_model="numpy")(_chunk)


@njit(cache=True, nogil=True, error_model="numpy")
def chunk_serial(k0, k1, state, target, wiring, params, totals, frames):
    """:func:`_chunk` on one core (a separate cached function: numba keeps one cache entry per
    Python function, so the two variants cannot share ``_chunk``'s)."""
    return _serial(k0, k1, state, target, wiring, params, totals, frames)


chunk_parallel = njit(cache=True, nogil=True, parallel=True, error_model="numpy")(_chunk)
