"""The target's motion q_t(t) and its exact first and second derivatives.

Either expressions of ``t`` (differentiated symbolically, see
:mod:`escortctl.scenario.expressions`) or
timed waypoints joined by a C2 cubic spline (:class:`scipy.interpolate.CubicSpline`, whose
derivatives are exact for the spline).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from escortctl.problem import Function, TargetMotion
from escortctl.scenario import expressions


def from_expressions(x: str, y: str, params: Mapping[str, float]) -> TargetMotion:
    """Target motion from expressions of ``t`` (already checked by the scenario model); the
    derivatives are cached on disk (:mod:`escortctl.scenario.cache`)."""
    from escortctl.scenario import cache

    store = cache.default("derivatives")
    dx = expressions.derivatives(x, params, store)
    dy = expressions.derivatives(y, params, store)
    return TargetMotion((dx.value, dx.first, dx.second), (dy.value, dy.first, dy.second))


def from_waypoints(points: Sequence[Sequence[float]]) -> TargetMotion:
    """Target motion through timed waypoints ``[[t, x, y], ...]`` (a C2 cubic spline).

    The end conditions are "not-a-knot": with two points the spline is the straight line
    between them, with three the parabola through them.
    """
    from scipy.interpolate import CubicSpline

    data = np.asarray(points, dtype=float)
    spline = CubicSpline(data[:, 0], data[:, 1:], bc_type="not-a-knot", extrapolate=True)
    d1, d2 = spline.derivative(1), spline.derivative(2)

    def component(f: Callable[[np.ndarray], np.ndarray], k: int) -> Function:
        return lambda t: f(t)[..., k]

    return TargetMotion(
        (component(spline, 0), component(d1, 0), component(d2, 0)),
        (component(spline, 1), component(d1, 1), component(d2, 1)),
    )


def check_grid(duration: float, dt: float, most: int = 200_001) -> np.ndarray:
    """Times at which a trajectory is checked: every step, or ``most`` evenly spaced."""
    count = min(round(duration / dt) + 1, most)
    return np.linspace(0.0, duration, max(count, 2))
