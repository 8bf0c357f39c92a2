r"""The scalar twins of :mod:`escortctl.method`'s primitives, each "as" its original.

The compiled kernel (:mod:`~escortctl.engine.kernel`) evaluates the method robot by robot, so
every small numpy function of ``method/`` it needs has a twin here on plain floats, written
with the same expressions in the same order. ``tests/test_kernel_primitives.py`` compares each
twin with its original on edge cases and random inputs (bit for bit, or to a few units in the
last place where :mod:`math` and numpy evaluate a transcendental function differently).

All are inlined into the kernel (``inline="always"``) and take scalars only: an array argument
of a function inlined in the robot loop costs numba two reference counts per robot and step
(docs/performance.md). Without numba the decorators are no-ops and these are plain Python.

The h kinds with a twin are those whose :data:`escortctl.method.hfunction.REGISTRY` code is in
:data:`H_CODES`; a kind without one runs on the numpy engine.
"""

from __future__ import annotations

import math

import numpy as np

from escortctl.engine.jit import njit
from escortctl.method import hfunction
from escortctl.method.angles import SERIES_BELOW

__all__ = ["H_CODES", "advance", "arc", "exact_rates", "fhan", "h_and_slope",
           "lift", "one_minus_cos_over", "sign", "sign_form", "sin_over", "small_cos_sin", "wrap"]

# The h kinds with a twin in h_and_slope, by their codes in escortctl.method.hfunction.REGISTRY.
TANH, ATAN, ALGEBRAIC = (hfunction.REGISTRY[name].code for name in ("tanh", "atan", "algebraic"))
H_CODES = frozenset((TANH, ATAN, ALGEBRAIC))

PI = math.pi
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always", error_model="numpy")
def wrap(x: float) -> float:
    # As escortctl.method.angles.wrap. (np.floor, not math.floor: numba's math.floor is an
    # int64, which overflows for angles beyond 5.8e19 rad, reached by runs that blow up.)
    wrapped = x - TWO_PI * np.floor((x + PI) / TWO_PI)
    if wrapped < -PI:
        return wrapped + TWO_PI
    return wrapped - TWO_PI if wrapped >= PI else wrapped


@njit(cache=True, inline="always", error_model="numpy")
def lift(previous: float, bearing: float) -> float:
    return previous + wrap(bearing - previous)  # as escortctl.method.bearings.lift


@njit(cache=True, inline="always", error_model="numpy")
def sin_over(x: float, sin_x: float) -> float:
    return 1.0 if x == 0.0 else sin_x / x  # as escortctl.method.angles.sin_over


@njit(cache=True, inline="always", error_model="numpy")
def one_minus_cos_over(x: float, sin_x: float, cos_x: float) -> float:
    if x == 0.0:  # as escortctl.method.angles.one_minus_cos_over
        return 0.0
    return (sin_x * sin_x / (1.0 + cos_x) if cos_x > 0.0 else 1.0 - cos_x) / x


@njit(cache=True, inline="always", error_model="numpy")
def small_cos_sin(x: float) -> tuple[float, float]:
    if abs(x) < SERIES_BELOW:  # as escortctl.method.angles.small_cos_sin
        x2 = x * x
        return 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0), x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0))
    return math.cos(x), math.sin(x)


@njit(cache=True, inline="always", error_model="numpy")
def sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (x if x != x else 0.0))  # as np.sign


@njit(cache=True, inline="always", error_model="numpy")
def fhan(error: float, rate: float, speed: float, h0: float) -> float:
    d = speed * h0  # as escortctl.method.differentiator.fhan
    d0 = h0 * d
    y = error + h0 * rate
    a0 = math.sqrt(d * d + 8.0 * speed * abs(y))
    a = rate + 0.5 * (a0 - d) * sign(y) if abs(y) > d0 else rate + y / h0
    return -speed * sign(a) if abs(a) > d else -speed * a / d


@njit(cache=True, inline="always", error_model="numpy")
def sign_form(error: float, rate: float, speed: float) -> float:
    # x2's rate in escortctl.method.differentiator.step_sign, (8) as written
    return -speed * sign(error + rate * abs(rate) / (2.0 * speed))


@njit(cache=True, inline="always", error_model="numpy")
def h_and_slope(code: int, gain: float, e: float) -> tuple[float, float]:
    """(h(e), h'(e)), each as the entries of escortctl.method.hfunction.REGISTRY: one function,
    so that tanh(e) is computed once (two calls of their own left LLVM two calls of libm's
    tanh, about 15 ns each: a sixteenth of a robot's step)."""
    if code == TANH:
        t = math.tanh(e)
        return gain * t, gain * (1.0 - t * t)
    if code == ATAN:
        return gain * (2.0 / np.pi) * math.atan(e), gain * (2.0 / np.pi) / (1.0 + e * e)
    if code == ALGEBRAIC:
        return gain * e / math.sqrt(1.0 + e * e), gain / (1.0 + e * e) ** 1.5
    return math.nan, math.nan  # a code without a twin: compiled.unavailable declines it first


@njit(cache=True, inline="always", error_model="numpy")
def arc(x: float, y: float, th: float, cos_theta: float, sin_theta: float, v: float, w: float,
         dt: float) -> tuple[float, float, float]:
    """The pose after dt, as escortctl.method.unicycle.step, given cos and sin of th."""
    turn = w * dt
    half = 0.5 * turn
    cos_half, sin_half = small_cos_sin(half)
    length = v * dt * (1.0 if half == 0.0 else sin_half / half)
    cos_mid = cos_theta * cos_half - sin_theta * sin_half
    sin_mid = sin_theta * cos_half + cos_theta * sin_half
    return x + length * cos_mid, y + length * sin_mid, wrap(th + turn)


@njit(cache=True, inline="always", error_model="numpy")
def exact_rates(ex: float, ey: float, c: float, qx: float, qy: float, tvx: float, tvy: float,
                 tax: float, tay: float, gain: float) -> tuple[float, float, float, float]:
    """q_it-dot and q_it-ddot, as escortctl.method.estimator.Estimator.exact_rates, given the
    anchor (qx, qy) of robot i's estimate: c_i q_t (computed by the caller, so the very
    numbers of ``-gain * (ex - c * tx)``), or with noisy target measurements p_i
    (:mod:`escortctl.engine.compiled`'s ``anchors``: then the rates of the solve of (5))."""
    ux = -gain * (ex - qx) + c * tvx
    uy = -gain * (ey - qy) + c * tvy
    return ux, uy, -gain * (ux - c * tvx) + c * tax, -gain * (uy - c * tvy) + c * tay


@njit(cache=True, inline="always", error_model="numpy")
def advance(ex: float, ey: float, c: float, tx: float, ty: float, nx: float, ny: float,
             decay: float) -> tuple[float, float]:
    """q_it after dt, as escortctl.method.estimator.Estimator.advance."""
    return decay * (ex - c * tx) + c * nx, decay * (ey - c * ty) + c * ny
