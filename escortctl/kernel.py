r"""The engine's inner loop compiled with numba: optional (``pip install 'escortctl[fast]'``).

The numpy blocks (:mod:`~escortctl.controller`, :mod:`~escortctl.unicycle`,
:mod:`~escortctl.estimator`, :mod:`~escortctl.differentiator`) stay the reference. This module
evaluates *the same expressions in the same order* robot by robot, fused into one loop over
steps, so the Python and numpy overhead per step (about 60 array operations) disappears:

- the law (18)-(28) exactly as :func:`escortctl.controller.commands` writes it: every edge
  term of e_i (18) and e_i-dot is wrapped once and summed through the rows of the incidence
  matrix D in D's own order, as the sparse product does;
- the plant: exact arcs (:mod:`escortctl.unicycle`);
- the estimator with ideal links and exact target measurements: its exact step and its
  closed-form rates (:meth:`escortctl.estimator.Estimator.exact_rates`), with c = H^-1 a;
- the tracking differentiator, fhan or sign form (:mod:`escortctl.differentiator`);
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

METHODS = {"tracking-differentiator": 0, "estimator": 1, "exact": 2}
H_KINDS = {"tanh": 0, "atan": 1, "algebraic": 2}
TD_FORMS = {"fhan": 0, "sign": 1}
PI = math.pi
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _wrap(x: float) -> float:
    return (x + PI) % TWO_PI - PI


@njit(cache=True, inline="always")
def _sinc(x: float) -> float:
    return 1.0 if x == 0.0 else math.sin(x) / x


@njit(cache=True, inline="always")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (x if x != x else 0.0))


@njit(cache=True, inline="always")
def _fhan(error: float, rate: float, speed: float, h0: float) -> float:
    d = speed * h0
    d0 = h0 * d
    y = error + h0 * rate
    a0 = math.sqrt(d * d + 8.0 * speed * abs(y))
    a = rate + 0.5 * (a0 - d) * _sign(y) if abs(y) > d0 else rate + y / h0
    return -speed * _sign(a) if abs(a) > d else -speed * a / d


@njit(cache=True, inline="always")
def _h(kind: int, gain: float, e: float) -> float:
    if kind == 0:
        return gain * math.tanh(e)
    if kind == 1:
        return gain * (2.0 / np.pi) * math.atan(e)
    return gain * e / math.sqrt(1.0 + e * e)


@njit(cache=True, inline="always")
def _h_derivative(kind: int, gain: float, e: float) -> float:
    if kind == 0:
        c = math.cosh(min(max(e, -350.0), 350.0))
        return gain / (c * c)
    if kind == 1:
        return gain * (2.0 / np.pi) / (1.0 + e * e)
    return gain / (1.0 + e * e) ** 1.5


def _chunk(k0, k1, steps, dt, pose, estimate, td_position, td_rate,
           target_position, target_velocity, target_acceleration, target_start, noise,
           edge_i, edge_j, delta, row_start, row_edge, row_weight, active, ones_response,
           radius, angular_velocity, k1_gain, k2_gain, k3_gain, h_kind, h_gain, decay, gain,
           method, td_form, td_speed, limited, v_max, w_max, log_every,
           peak_speed, peak_turn, saturated_steps, first_saturation,
           saturation_v, saturation_w, frame_pose, frame_v, frame_w, frame_estimate,
           frame_velocity, frame_saturated):
    """Steps k0 <= k < k1 of :func:`escortctl.engine.simulate`, in place; returns k1, or the
    first step whose commands or pose are not finite (its state is left un-advanced)."""
    batch, n = pose.shape[0], pose.shape[1]
    m = edge_i.shape[0]
    has_noise = noise.shape[0] > 0
    phi = np.empty((batch, n))
    rate_of_phi = np.empty((batch, n))
    edge_term = np.empty((batch, m))
    # Per robot: the quantities the second pass needs.
    keep = np.empty((batch, n, 14))
    cmd = np.empty((batch, n, 2))  # v, w before masking
    applied = np.empty((batch, n, 2))
    saturated = np.zeros((batch, n), dtype=np.bool_)
    frame = 0
    for k in range(k0, k1):
        o = k - target_start
        tx, ty = target_position[o, 0], target_position[o, 1]
        tvx, tvy = target_velocity[o, 0], target_velocity[o, 1]
        tax, tay = target_acceleration[o, 0], target_acceleration[o, 1]
        nx, ny = target_position[o + 1, 0], target_position[o + 1, 1]
        for flat in prange(batch * n):
            b, i = flat // n, flat % n
            px, py, th = pose[b, i, 0], pose[b, i, 1], pose[b, i, 2]
            if has_noise:
                px = px + noise[k - k0, b, i, 0]
                py = py + noise[k - k0, b, i, 1]
                th = th + noise[k - k0, b, i, 2]
            ex, ey = estimate[b, i, 0], estimate[b, i, 1]
            c = ones_response[i]
            if method == 0:  # tracking differentiator: its state, and fhan as the acceleration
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
            r = math.hypot(dx, dy)
            bearing = math.atan2(dy, dx)
            cos_phi = dx / r
            sin_phi = dy / r
            phi[b, i] = bearing
            kp = keep[b, i]
            kp[0], kp[1], kp[2], kp[3] = r, cos_phi, sin_phi, th
            kp[4], kp[5], kp[6], kp[7] = ux, uy, ax, ay
        for flat in prange(batch * m):
            b, q = flat // m, flat % m
            edge_term[b, q] = _wrap(phi[b, edge_i[q]] - phi[b, edge_j[q]] - delta[q])
        for flat in prange(batch * n):
            b, i = flat // n, flat % n
            kp = keep[b, i]
            r, cos_phi, sin_phi, th = kp[0], kp[1], kp[2], kp[3]
            ux, uy = kp[4], kp[5]
            e = 0.0
            for p in range(row_start[i], row_start[i + 1]):
                e += row_weight[p] * edge_term[b, row_edge[p]]
            psi = ux * cos_phi + uy * sin_phi  # (13)
            big_phi = uy * cos_phi - ux * sin_phi  # (14)
            h = _h(h_kind, h_gain, e)
            chi = r - radius  # (19)
            big_a = -k1_gain * chi + psi
            big_b = radius * (angular_velocity - h) + big_phi
            v = math.hypot(big_a, big_b)  # (23)
            beta = math.atan2(big_b, big_a)  # (24)
            alpha = th - phi[b, i]
            s = _wrap(alpha - beta)
            cos_alpha, sin_alpha = math.cos(alpha), math.sin(alpha)
            half = 0.5 * s
            g = cos_alpha * (math.sin(half) * _sinc(half)) - sin_alpha * _sinc(s)  # (25)
            rate = (v * sin_alpha - big_phi) / r  # (14)
            rate_of_phi[b, i] = rate
            kp[8], kp[9], kp[10], kp[11] = psi, big_phi, e, v
            kp[12], kp[13] = cos_alpha, g
            cmd[b, i, 0] = v
            # big_a, big_b, chi and s are cheap to recompute below
        for flat in prange(batch * m):
            b, q = flat // m, flat % m
            edge_term[b, q] = rate_of_phi[b, edge_i[q]] - rate_of_phi[b, edge_j[q]]
        bad = False
        for flat in prange(batch * n):
            b, i = flat // n, flat % n
            kp = keep[b, i]
            r, cos_phi, sin_phi, th = kp[0], kp[1], kp[2], kp[3]
            ax, ay = kp[6], kp[7]
            psi, big_phi, e, v, cos_alpha, g = kp[8], kp[9], kp[10], kp[11], kp[12], kp[13]
            rate = rate_of_phi[b, i]
            e_rate = 0.0
            for p in range(row_start[i], row_start[i + 1]):
                e_rate += row_weight[p] * edge_term[b, row_edge[p]]
            chi = r - radius
            big_a = -k1_gain * chi + psi
            big_b = radius * (angular_velocity - _h(h_kind, h_gain, e)) + big_phi
            beta = math.atan2(big_b, big_a)
            s = _wrap(th - phi[b, i] - beta)
            r_rate = v * cos_alpha - psi  # (13)
            psi_rate = ax * cos_phi + ay * sin_phi + rate * big_phi
            big_phi_rate = ay * cos_phi - ax * sin_phi - rate * psi
            a_rate = -k1_gain * r_rate + psi_rate
            b_rate = -radius * _h_derivative(h_kind, h_gain, e) * e_rate + big_phi_rate
            beta_rate = (big_a * b_rate - big_b * a_rate) / (v * v)
            w = rate + beta_rate - k2_gain * s - k3_gain * v * g * chi  # (28)
            cmd[b, i, 1] = w
            on = active[i]
            v_out = v if on else 0.0
            w_out = w if on else 0.0
            if on and not (math.isfinite(v) and math.isfinite(w)):
                bad = True
            if not (math.isfinite(pose[b, i, 0]) and math.isfinite(pose[b, i, 1])
                    and math.isfinite(pose[b, i, 2])):
                bad = True
            peak_speed[b, i] = max(peak_speed[b, i], abs(v_out))
            peak_turn[b, i] = max(peak_turn[b, i], abs(w_out))
            if limited:
                clipped = abs(v_out) > v_max or abs(w_out) > w_max
                saturated[b, i] = clipped
                if clipped:
                    saturated_steps[b, i] += 1
                v_out = min(max(v_out, -v_max), v_max)
                w_out = min(max(w_out, -w_max), w_max)
            applied[b, i, 0] = v_out
            applied[b, i, 1] = w_out
        if bad:
            return k
        if limited:
            for i in range(n):
                if first_saturation[i] < 0:
                    for b in range(batch):
                        if saturated[b, i]:
                            first_saturation[i] = k
                            saturation_v[i] = cmd[0, i, 0]
                            saturation_w[i] = cmd[0, i, 1]
                            break
        if k % log_every == 0 or k == steps:
            for flat in prange(batch * n):
                b, i = flat // n, flat % n
                for c3 in range(3):
                    frame_pose[frame, b, i, c3] = pose[b, i, c3]
                frame_v[frame, b, i] = applied[b, i, 0]
                frame_w[frame, b, i] = applied[b, i, 1]
                frame_estimate[frame, b, i, 0] = estimate[b, i, 0]
                frame_estimate[frame, b, i, 1] = estimate[b, i, 1]
                frame_velocity[frame, b, i, 0] = keep[b, i, 4]
                frame_velocity[frame, b, i, 1] = keep[b, i, 5]
                frame_saturated[frame, b, i] = saturated[b, i]
            frame += 1
        if k == steps:
            return k1
        for flat in prange(batch * n):
            b, i = flat // n, flat % n
            v, w = applied[b, i, 0], applied[b, i, 1]
            x, y, th = pose[b, i, 0], pose[b, i, 1], pose[b, i, 2]
            turn = w * dt
            mid = th + 0.5 * turn
            length = v * dt * _sinc(0.5 * turn)
            pose[b, i, 0] = x + length * math.cos(mid)
            pose[b, i, 1] = y + length * math.sin(mid)
            pose[b, i, 2] = _wrap(th + turn)
            if active[i]:
                c = ones_response[i]
                estimate[b, i, 0] = decay * (estimate[b, i, 0] - c * tx) + c * nx
                estimate[b, i, 1] = decay * (estimate[b, i, 1] - c * ty) + c * ny
            if method == 0:
                for c2 in range(2):
                    position, rate = td_position[b, i, c2], td_rate[b, i, c2]
                    td_position[b, i, c2] = position + dt * rate
                    td_rate[b, i, c2] = rate + dt * keep[b, i, 6 + c2]
    return k1


chunk_serial = njit(cache=True, nogil=True)(_chunk)
chunk_parallel = njit(cache=True, nogil=True, parallel=True)(_chunk)
