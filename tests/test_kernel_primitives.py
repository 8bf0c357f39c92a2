"""The compiled kernel's scalar twins, one by one, against their numpy originals in method/.

These run without numba: twins.py then leaves its functions as plain Python, and with numba
each is called through ``.py_func``, so the same expressions are compared either way. (The
compiled code itself is compared with numpy over whole runs in tests/test_kernel.py.) Pure
arithmetic must agree bit for bit; where the twin calls :mod:`math` for a transcendental
function that numpy evaluates with its own routines, to a few units in the last place.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from escortctl.engine import twins
from escortctl.method import angles, differentiator, hfunction, unicycle
from escortctl.method.estimator import Estimator

RNG = np.random.default_rng(20240612)
PI = np.pi
#: 0, the tiniest, +-pi and its neighbours, the series switch, and large values.
EDGES = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-12, -1e-12,
                  angles.SERIES_BELOW, -angles.SERIES_BELOW,
                  np.nextafter(angles.SERIES_BELOW, 0), -np.nextafter(angles.SERIES_BELOW, 0),
                  PI, -PI, np.nextafter(PI, 0), np.nextafter(-PI, 0), np.nextafter(PI, 4),
                  np.nextafter(-PI, -4), 2 * PI, -2 * PI, 3 * PI, -3 * PI, 0.5, -2.0,
                  1e3, -1e3, 1e6, -1e6, 1e15, -1e15, 1e300, -1e300])


def sample(size: int = 3000) -> np.ndarray:
    """Edge cases, then values of every scale from 1e-300 to 1e300, then angles in [-20, 20]."""
    magnitude = 10.0 ** RNG.uniform(-300, 300, size // 3)
    signed = magnitude * RNG.choice([-1.0, 1.0], magnitude.size)
    return np.concatenate([EDGES, signed, RNG.uniform(-20, 20, size - signed.size)])


def plain(function: Callable[..., Any]) -> Callable[..., Any]:
    """The Python function behind a numba dispatcher (or the function itself without numba)."""
    return getattr(function, "py_func", function)


def twin(function: Callable[..., Any], *columns: np.ndarray) -> np.ndarray:
    """``function`` of the kernel on each row of ``columns``, as an array (one column per
    output)."""
    out = [plain(function)(*(float(c[k]) for c in columns)) for k in range(len(columns[0]))]
    return np.array(out, dtype=float)


def assert_close(actual: np.ndarray, expected: np.ndarray, ulps: int = 0,
                 atol: float = 0.0) -> None:
    """Equal (NaN to NaN, -0 to 0), or within ``ulps`` units in the last place or ``atol``."""
    actual, expected = np.broadcast_arrays(np.asarray(actual, float), np.asarray(expected, float))
    if ulps == 0 and atol == 0:
        np.testing.assert_array_equal(actual, expected)
        return
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    gap = np.abs(actual - expected)
    scale = np.spacing(np.maximum(np.abs(actual), np.abs(expected)))
    bad = ~same & ~(gap <= ulps * scale) & ~(gap <= atol)
    assert not bad.any(), (f"{bad.sum()} differ, e.g. {actual[bad][:3]} against "
                           f"{expected[bad][:3]}")


def test_wrap():
    x = sample()
    assert_close(twin(twins.wrap, x), angles.wrap(x))


def test_lift():
    from escortctl.method import bearings

    previous, bearing = sample(), angles.wrap(sample()[::-1])
    assert_close(twin(twins.lift, previous, bearing), bearings.lift(previous, bearing), ulps=0)


def test_sinc_forms():
    x = sample()
    sin_x, cos_x = np.sin(x), np.cos(x)
    with np.errstate(invalid="ignore"):
        assert_close(twin(twins.sin_over, x, sin_x), angles.sin_over(x, sin_x))
        assert_close(twin(twins.one_minus_cos_over, x, sin_x, cos_x),
                     angles.one_minus_cos_over(x, sin_x, cos_x))


def test_small_cos_sin():
    x = np.concatenate([sample(), RNG.uniform(-2e-3, 2e-3, 2000)])
    cos_x, sin_x = twin(twins.small_cos_sin, x).T
    with np.errstate(over="ignore", invalid="ignore"):  # the series, unused, of huge x
        expected_cos, expected_sin = angles.small_cos_sin(x)
    series = np.abs(x) < angles.SERIES_BELOW
    assert_close(cos_x[series], expected_cos[series])  # the series: pure arithmetic
    assert_close(sin_x[series], expected_sin[series])
    assert_close(cos_x, expected_cos, ulps=2)  # math.cos and np.cos elsewhere
    assert_close(sin_x, expected_sin, ulps=2)


def test_sign():
    x = np.concatenate([sample(), [np.nan, np.inf, -np.inf]])
    assert_close(twin(twins.sign, x), np.sign(x))


def differentiator_inputs(size: int = 3000) -> tuple[np.ndarray, ...]:
    error = np.concatenate([EDGES, RNG.normal(0, 1, size) * 10.0 ** RNG.uniform(-8, 3, size)])
    rate = np.concatenate([EDGES[::-1], RNG.normal(0, 1, size) * 10.0 ** RNG.uniform(-8, 3,
                                                                                       size)])
    speed = 10.0 ** RNG.uniform(0, 3, error.size)
    dt = 10.0 ** RNG.uniform(-4, -2, error.size)
    return error, rate, speed, dt


def test_fhan():
    error, rate, speed, dt = differentiator_inputs()
    # The boundaries |y| = d0 and |a| = d of the two branches, with y = error + h0 rate.
    d = speed * dt
    on_y = dt * d - dt * rate
    error = np.concatenate([error, on_y, -on_y])
    rate, speed, dt = (np.tile(a, 3) for a in (rate, speed, dt))
    with np.errstate(over="ignore", invalid="ignore"):
        expected = differentiator.fhan(error, rate, speed, dt)
        assert_close(twin(twins.fhan, error, rate, speed, dt), expected)


def test_sign_form():
    error, rate, speed, dt = differentiator_inputs()
    with np.errstate(over="ignore", invalid="ignore"):
        _, _, expected = differentiator.step_sign(error, rate, np.zeros_like(error), speed, dt)
        assert_close(twin(twins.sign_form, error, rate, speed), expected)


def compiled_kinds() -> list[hfunction.HKind]:
    return [k for k in hfunction.REGISTRY.values() if k.code is not None]


def test_the_kernel_has_a_twin_for_every_code_of_the_h_registry():
    assert {k.code for k in compiled_kinds()} == twins.H_CODES
    unknown = max(twins.H_CODES) + 1  # NaN, never another kind in silence
    both = plain(twins.h_and_slope)(unknown, 1.0, 0.5)
    assert len(both) == 2 and all(math.isnan(x) for x in both)


@pytest.mark.parametrize("kind", compiled_kinds(), ids=lambda k: k.name)
def test_h_and_its_derivative(kind: hfunction.HKind):
    e = sample()
    # Plain Python raises OverflowError for (1 + e^2) ** 1.5 beyond |e| ~ 1e102, where numba
    # (error_model="numpy") and numpy give inf and so h' = 0: those are checked compiled.
    huge = np.abs(e) >= 1e100
    moderate = e[~huge]
    eps = np.finfo(float).eps
    for gain in (0.8, 0.05, 3.0):
        code, gains = np.full(e.size, kind.code), np.full(e.size, gain)
        both = twin(twins.h_and_slope, code[:moderate.size], gains[:moderate.size], moderate)
        with np.errstate(over="ignore"):
            assert_close(both[:, 0], kind.value(gain, moderate), ulps=2)
            # 1 - tanh^2 near |tanh| = 1 turns a last-bit difference of tanh into a few eps.
            assert_close(both[:, 1], kind.derivative(gain, moderate), ulps=4,
                         atol=4 * eps * gain)
            if twins.h_and_slope is not plain(twins.h_and_slope):  # numba: compiled
                far = np.array([twins.h_and_slope(kind.code, gain, x) for x in e[huge]])
                assert_close(far[:, 0], kind.value(gain, e[huge]), ulps=2)
                assert_close(far[:, 1], kind.derivative(gain, e[huge]), ulps=4)


def test_arc():
    size = 3000
    pose = np.stack([RNG.uniform(-1e3, 1e3, size), RNG.uniform(-1e3, 1e3, size),
                     RNG.uniform(-PI, PI, size)], axis=-1)
    v = RNG.normal(0, 5, size)
    w = np.concatenate([[0.0, -0.0, 1e-300, 1.99e-3, -2e-3, 2.01e-3],
                        RNG.normal(0, 1, size - 6) * 10.0 ** RNG.uniform(-6, 3, size - 6)])
    dt = 10.0 ** RNG.uniform(-4, -1, size)
    theta = pose[:, 2]
    actual = twin(twins.arc, pose[:, 0], pose[:, 1], theta, np.cos(theta), np.sin(theta), v,
                  w, dt)
    expected = unicycle.step(pose, v, w, dt)
    series = np.abs(0.5 * w * dt) < angles.SERIES_BELOW
    assert_close(actual[series], expected[series])
    # A half turn beyond the series: cos and sin from math against numpy's.
    np.testing.assert_allclose(actual[:, :2], expected[:, :2], rtol=0, atol=1e-12)
    assert_close(actual[:, 2], expected[:, 2], ulps=2)


def estimator_inputs(size: int = 2000) -> tuple[np.ndarray, ...]:
    estimate = RNG.normal(0, 10, (1, size, 2))
    target = RNG.normal(0, 10, 2)
    velocity, acceleration, following = RNG.normal(0, 1, (3, 2))
    c = np.concatenate([[0.0, 1.0], RNG.uniform(0, 1.5, size - 2)])
    return estimate, target, velocity, acceleration, following, c


def test_exact_rates_and_advance():
    estimate, target, velocity, acceleration, following, c = estimator_inputs()
    n = c.size
    gain, dt = 5.0, 1e-3
    estimator = Estimator(np.eye(n), np.ones(n), gain, c)
    rates = estimator.exact_rates(estimate, target, velocity, acceleration)
    anchor = (c * target[0], c * target[1])  # c_i q_t, as the kernel's passes make it
    columns = (estimate[0, :, 0], estimate[0, :, 1], c, *anchor, *(np.full(n, value) for value
               in (*velocity, *acceleration, gain)))
    actual = twin(twins.exact_rates, *columns)
    assert_close(actual[:, :2], rates[0][0])
    assert_close(actual[:, 2:], rates[1][0])
    # With noisy measurements m the anchor is p = H^-1 (a o m) (here H = I, a = 1: p = m,
    # c = 1), and the rates are those of the solve of (5) and of its time derivative.
    ones = np.ones(n)
    noisy = Estimator(np.eye(n), ones, gain, ones)
    measured = target + 0.05 * np.random.default_rng(4).standard_normal((1, n, 2))
    columns = (estimate[0, :, 0], estimate[0, :, 1], ones, measured[0, :, 0], measured[0, :, 1],
               *(np.full(n, value) for value in (*velocity, *acceleration, gain)))
    actual = twin(twins.exact_rates, *columns)
    assert_close(actual[:, :2], noisy.derivative(estimate, measured, velocity)[0])
    assert_close(actual[:, 2:], noisy.second_derivative(estimate, measured, velocity,
                                                        acceleration)[0])
    decay = float(np.exp(-gain * dt))  # as compiled.kernel_params
    advanced = estimator.advance(estimate, target, following, dt)
    columns = (estimate[0, :, 0], estimate[0, :, 1], c,
               *(np.full(n, value) for value in (*target, *following, decay)))
    assert_close(twin(twins.advance, *columns), advanced[0])
