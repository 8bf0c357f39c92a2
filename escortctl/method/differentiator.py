"""The tracking differentiator (8): velocity and acceleration of each robot's estimate q_it.

The paper's (8) is the continuous-time form

    x1-dot = x2,   x2-dot = -gamma sign(x1 - v0 + x2 |x2| / (2 gamma)),

where x1 tracks the input v0 = q_it and x2 its derivative. Stepped with Euler at any finite dt
the sign() law falls into a limit cycle around the switching curve: x2 chatters by about
gamma dt, and the velocity estimate errs by tenths of m/s at dt = 1e-3 (form ``sign``).

The default (form ``fhan``) is Han's discrete-time tracking differentiator, which is the
time-optimal solution of the same double integrator *for the sampled system*, so it settles
without chattering:

    x1[k+1] = x1[k] + h x2[k]
    x2[k+1] = x2[k] + h fhan(x1[k] - v0[k], x2[k], r, h0)

with ``r`` = gamma (``estimation.velocity.speed``) and the filter factor h0 = h = dt, and

    d = r h0,  d0 = h0 d,  y = x1 + h0 x2,  a0 = sqrt(d^2 + 8 r |y|),
    a = x2 + (a0 - d) / 2 sign(y)   if |y| > d0,   else x2 + y / h0,
    fhan = -r sign(a)               if |a| > d,    else -r a / d.

fhan itself is x2's rate, so it is the estimate of q_it-ddot that beta-dot in (28) needs.
Arrays are ``(B, n, 2)``.
"""

from __future__ import annotations

import numpy as np


def fhan(error: np.ndarray, rate: np.ndarray, speed: float, h0: float) -> np.ndarray:
    """Han's time-optimal synthesis function fhan(x1 - v0, x2, r, h0)."""
    d = speed * h0
    d0 = h0 * d
    y = error + h0 * rate
    abs_y = np.abs(y)
    a0 = np.sqrt(d * d + 8.0 * speed * abs_y)
    a = np.where(abs_y > d0, rate + 0.5 * (a0 - d) * np.sign(y), rate + y / h0)
    outside = np.abs(a) > d
    if np.count_nonzero(outside) == 0:  # the usual case once tracking: the linear zone only
        return -speed * a / d
    return np.where(outside, -speed * np.sign(a), -speed * a / d)


def step_fhan(position: np.ndarray, rate: np.ndarray, signal: np.ndarray, speed: float,
              dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of Han's discrete TD; returns (x1, x2) at k+1 and the rate of x2 at k."""
    acceleration = fhan(position - signal, rate, speed, dt)
    return position + dt * rate, rate + dt * acceleration, acceleration


def step_sign(position: np.ndarray, rate: np.ndarray, signal: np.ndarray, speed: float,
              dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Euler step of (8) as written; returns (x1, x2) at k+1 and x2's rate at k."""
    acceleration = -speed * np.sign(position - signal + rate * np.abs(rate) / (2.0 * speed))
    return position + dt * rate, rate + dt * acceleration, acceleration
