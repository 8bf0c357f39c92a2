"""The engine's own guard on the target's motion (issue 14): a target that stops being finite
or jumps across a pole between two samples fails the run at that time, in both engines."""

import dataclasses

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl.problem import TargetMotion

from .conftest import PAPER

POLE = 1.00012345  # between two steps of dt = 0.001


def _pole_problem(kind: str):
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=2", "criteria.after=1"])
    zero = np.zeros_like

    def x(t):
        t = np.asarray(t, float)
        with np.errstate(divide="ignore"):
            return 1.0 / (t - POLE) if kind == "pole" else np.where(t > POLE, np.nan, t)

    def vx(t):
        t = np.asarray(t, float)
        with np.errstate(divide="ignore"):
            return -1.0 / (t - POLE) ** 2 if kind == "pole" else np.ones_like(t)

    motion = TargetMotion((x, vx, zero), (zero, zero, zero))
    return dataclasses.replace(loaded.problem, target=motion)


@pytest.mark.parametrize("kind", ["pole", "nan"])
@pytest.mark.parametrize("name", ["numpy", "compiled"])
def test_a_target_that_jumps_or_is_not_finite_fails_the_run_at_its_time(kind, name):
    if name == "compiled" and engine.unavailable(_pole_problem(kind), "compiled"):
        pytest.skip("numba is not installed")
    result = engine.simulate(_pole_problem(kind), engine=name)
    assert result.status == "failed"
    assert ("jumps" if kind == "pole" else "not finite") in result.reason
    assert "at t = 1.001 s" in result.reason
    assert result.steps == 1000  # steps 0..999 ran; step 1000 would use the bad sample
