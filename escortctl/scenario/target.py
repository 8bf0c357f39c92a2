"""The target's motion q_t(t) and its exact first and second derivatives: the registry of
target-motion kinds.

Each kind is one section under ``target:`` in a scenario file, declared once in
:data:`TARGET_KINDS` with :func:`register_target`: the pydantic type of its section (from which
the scenario model's ``Target`` fields and the JSON Schema are derived), a description, and a
builder that turns the validated section into a :class:`~escortctl.problem.TargetMotion`.
Today's kinds:

- ``trajectory``: expressions of ``t`` for x and y, differentiated exactly
  (:mod:`escortctl.scenario.symbolic`);
- ``waypoints``: timed points joined by a C2 cubic spline
  (:class:`scipy.interpolate.CubicSpline`, whose derivatives are exact for the spline).

To add a kind, write its section type and one decorated builder here (or, from outside the
package, call :func:`register_target` before :mod:`escortctl.scenario.model` is first imported:
the model is built once, at import). The model, the schema and the compiler
(:func:`escortctl.scenario.compile.compile_scenario`, which also checks that position, velocity
and acceleration are finite over the run) pick it up.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import Field

from escortctl.problem import Function, TargetMotion
from escortctl.scenario import singular, symbolic
from escortctl.scenario.errors import FieldPath
from escortctl.scenario.fields import Model, Number, TimeExpression

#: Problems a builder found, each at a path relative to its section.
Problems = list[tuple[FieldPath, str]]
Builder = Callable[[Any, Mapping[str, float], float], tuple[TargetMotion | None, Problems]]


@dataclass(frozen=True)
class TargetKind:
    """One way of giving the target's motion: the section under ``target:`` and its builder."""

    section: Any  # the pydantic type of the section
    description: str | None
    build: Builder  # (section, params, duration) -> (motion or None, problems)
    per_axis: bool  # a non-finite x or y is reported at the section's ``x`` / ``y`` key


#: Target-motion kinds by their key under ``target:``, in the order of the schema.
TARGET_KINDS: dict[str, TargetKind] = {}


def register_target(key: str, section: Any, description: str | None = None, *,
                    per_axis: bool = False) -> Callable[[Builder], Builder]:
    """Declare the target-motion kind ``key`` (a decorator on its builder)."""

    def decorate(build: Builder) -> Builder:
        if key in TARGET_KINDS:
            raise ValueError(f"target kind {key!r} is already registered")
        TARGET_KINDS[key] = TargetKind(section, description, build, per_axis)
        return build

    return decorate


class Trajectory(Model):
    """The target's position q_t(t) = (x(t), y(t)) in m, as expressions of t in s."""

    x: TimeExpression
    y: TimeExpression


Waypoint = Annotated[tuple[Number, Number, Number], Field(description="[t, x, y]")]
Waypoints = Annotated[list[Waypoint], Field(min_length=2)]


#: What the trees of :class:`~escortctl.scenario.symbolic.Derivatives` are, in order.
ORDERS = ("position", "velocity", "acceleration")


@register_target("trajectory", Trajectory, per_axis=True)
def _trajectory(section: Trajectory, params: Mapping[str, float], duration: float,
                ) -> tuple[TargetMotion | None, Problems]:
    from escortctl.scenario.errors import ExpressionError

    derived = {}
    for axis in ("x", "y"):
        try:
            derived[axis] = _derive(getattr(section, axis), params)
        except ExpressionError as exc:  # at the axis's own line (a derivative not real, say)
            return None, [((axis,), str(exc))]
    dx, dy = derived["x"], derived["y"]
    # Poles and domain edges from the expressions' form, between the samples too; the
    # compiler's sampled check stays for what has no such form (exp(t**3) overflowing).
    found = [(failure.t, order, axis, failure) for axis, d in (("x", dx), ("y", dy))
             if (hit := singular.first_failure(d.trees, duration)) is not None
             for order, failure in [hit]]
    problems: Problems = []
    if found:
        _, order, axis, failure = min(found, key=lambda f: f[:2])
        what = "jumps" if failure.condition.kind == singular.CUT else "is not finite"
        problems.append(((axis,), f"the target's {ORDERS[order]} ({axis}) {what} at "
                                  f"t = {failure.when} s: {failure.describe()} (the controller "
                                  "needs position, velocity and acceleration)"))
    return _motion(dx, dy), problems


@register_target("waypoints", Waypoints,
                 "[[t, x, y], ...]: a C2 cubic spline through timed points")
def _waypoints(section: list[tuple[float, float, float]], params: Mapping[str, float],
               duration: float) -> tuple[TargetMotion | None, Problems]:
    times = [w[0] for w in section]
    for k in range(1, len(times)):
        if times[k] <= times[k - 1]:
            return None, [((k, 0), f"waypoint times must increase strictly: {times[k]:g} s "
                                   f"comes after {times[k - 1]:g} s")]
    problems: Problems = []
    if times[0] > 0 or times[-1] < duration:
        problems.append(((), f"the waypoints cover [{times[0]:g}, {times[-1]:g}] s but the run "
                             f"needs [0, {duration:g}] s"))
    return from_waypoints(section), problems


def _derive(text: str, params: Mapping[str, float]) -> symbolic.Derivatives:
    from escortctl.scenario import cache

    return symbolic.derivatives(text, params, cache.default("derivatives"))


def _motion(dx: symbolic.Derivatives, dy: symbolic.Derivatives) -> TargetMotion:
    return TargetMotion((dx.value, dx.first, dx.second), (dy.value, dy.first, dy.second))


def from_expressions(x: str, y: str, params: Mapping[str, float]) -> TargetMotion:
    """Target motion from expressions of ``t`` (already checked by the scenario model); the
    derivatives are cached on disk (:mod:`escortctl.scenario.cache`)."""
    return _motion(_derive(x, params), _derive(y, params))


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
