"""Poles and domain edges of a trajectory, found from its form between the samples too
(escortctl.scenario.singular), and never in a trajectory that has none."""

from __future__ import annotations

import math

import pytest

from escortctl.scenario import singular, symbolic

#: (expression, run length, the tree that fails first: 0 position, 1 velocity, 2 acceleration,
#: the time, what the message says about the sub-expression).
SINGULAR = [
    ("1/(t - 1.00012345)", 20, 0, 1.00012345, "`t - 1.00012345` reaches 0 there, in a "
                                                 "denominator"),
    ("0.01/(1 + cos(t))", 20, 0, math.pi, "`1 + cos(t)` reaches 0 there, in a denominator"),
    ("1e-6/((t - 7.00031)*(t - 7.00032))", 20, 0, 7.00031, "in a denominator"),
    ("log((t - 7.00003)**2)", 20, 0, 7.00003, "`(t - 7.00003)**2` reaches 0 there, under log"),
    ("log(t)", 20, 0, 0.0, "`t` reaches 0 there, under log"),
    ("sqrt(5 - t)", 20, 1, 5.0, "`5 - t` reaches 0 there, under sqrt, in a denominator"),
    ("asin(t/15)", 20, 1, 15.0, "reaches 0 there, under sqrt, in a denominator"),
    ("0.01*tan(t/4)", 20, 0, 2 * math.pi, "`cos(0.25*t)` reaches 0 there, where tan has a pole"),
    ("t**1.5", 20, 2, 0.0, "`t` reaches 0 there, under sqrt, in a denominator"),
    ("sqrt(t - 2)", 20, 0, 0.0, "`t - 2` is negative there, under sqrt"),
    ("sqrt(5 - t) + 1/(t - 5)", 20, 0, 5.0, "`t - 5` reaches 0 there, in a denominator"),
    # atan2's jumps: finite everywhere, and its exact velocity never sees them.
    ("atan2(sin(0.5*t), cos(0.5*t))", 20, 0, 2 * math.pi,
     "jumps between pi and -pi there, as `sin(0.5*t)` changes sign while `cos(0.5*t)` is "
     "negative"),
    ("3*atan2(t - 3.00012345, -1)", 20, 0, 3.00012345, "jumps between pi and -pi there"),
    ("atan2(0, t - 5)", 20, 0, 5.0, "`atan2(0, t - 5)` jumps by pi through (0, 0) there, as "
                                    "`t - 5` changes sign"),
    ("atan2(t - 5, t - 5)", 20, 0, 5.0, "through (0, 0) there, as `t - 5` changes sign where "
                                        "`t - 5` is 0"),
]


@pytest.mark.parametrize(("text", "duration", "order", "t", "why"), SINGULAR,
                         ids=[s[0] for s in SINGULAR])
def test_a_singularity_is_found_with_its_time(text, duration, order, t, why):
    found = singular.first_failure(symbolic.derivatives(text).trees, duration)
    assert found is not None
    first, failure = found
    assert first == order
    assert failure.t == pytest.approx(t, abs=1e-7)
    assert why in failure.describe()


@pytest.mark.parametrize("text", [
    "5*sin(0.4*t - pi/8)", "3 - 0.7*tanh(-0.3*t)", "1/(t + 1)", "0.01/(1.001 + cos(t))",
    "log(2 + sin(t))", "sqrt(4 + cos(7*t))", "asin(t/100)", "abs(t - 3)", "min(t, 5)",
    "1/(t - 40.5)", "2**t", "t**2", "atan2(1, t)",
    # atan2 across its cut where x > 0, touching it without crossing, at the origin without
    # crossing it, and beyond the run's end.
    "atan2(t - 3, 1)", "atan2((t - 3)**2, -1)", "atan2(-(t - 3)**2, -1)", "atan2(0, (t - 5)**2)",
    "atan2(sin(0.1*t), cos(0.1*t))",
    # atan2 inside something its jump leaves continuous: smooth, or a kink at most.
    "sin(2*atan2(sin(t), cos(t)))", "cos(atan2(sin(t), cos(t)) + 1)",
    "abs(atan2(sin(t), cos(t)))", "atan2(sin(t), cos(t))**2"])
def test_a_finite_trajectory_has_none(text):
    assert singular.first_failure(symbolic.derivatives(text).trees, 20.0) is None


def test_the_sub_expressions_read_as_written():
    def written(text: str) -> str:
        return singular.text(symbolic.to_tree(symbolic.to_sympy(text)))

    assert written("5 - t") == "5 - t"
    assert written("t - 5") == "t - 5"
    assert written("1 - t**2/225") == "1 - 0.00444444*t**2"
    assert written("2*cos(t/4)") == "2*cos(0.25*t)"
    assert written("1/(t + 1)") == "1/(1 + t)"
