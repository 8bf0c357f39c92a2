"""The h registry: every kind meets Assumption 2, and a new kind is one registry entry."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from escortctl.method import hfunction
from escortctl.scenario.model import HFunction

from .conftest import PAPER


@pytest.mark.parametrize("kind", list(hfunction.REGISTRY.values()), ids=lambda k: k.name)
def test_every_kind_meets_assumption_2_with_gain_as_its_bound(kind: hfunction.HKind):
    e = np.concatenate([np.linspace(-30, 30, 6001), [0.0, 1e-12, -1e-12]])
    for gain in (0.8, 0.05, 4.0):
        h, slope = kind.value(gain, e), kind.derivative(gain, e)
        assert kind.value(gain, np.array(0.0)) == 0.0
        assert (np.abs(h) <= gain).all() and (h * e >= 0).all()  # |h| <= h0, h(e) e >= 0
        assert (slope[np.abs(e) <= 10] > 0).all()  # h' > 0
        # gain is the least upper bound: |h| comes within 1 % of it.
        assert np.abs(kind.value(gain, np.array([1e4, -1e4]))).min() >= 0.99 * gain
        # The derivative is h's: against central differences.
        step = 1e-6
        numeric = (kind.value(gain, e + step) - kind.value(gain, e - step)) / (2 * step)
        np.testing.assert_allclose(slope, numeric, rtol=1e-6, atol=1e-9)


def test_the_model_lists_the_registered_kinds():
    assert hfunction.names()[:3] == ("tanh", "atan", "algebraic")  # the paper's first
    assert HFunction.model_json_schema()["properties"]["kind"]["enum"] == list(hfunction.names())


def test_a_name_or_a_code_is_taken_once():
    with pytest.raises(ValueError, match="already registered"):
        hfunction.register(hfunction.REGISTRY["tanh"])
    with pytest.raises(ValueError, match=r"code 0 .* already taken"):
        hfunction.register(hfunction.HKind("twin-of-tanh", np.tanh, np.tanh, code=0))
    assert "twin-of-tanh" not in hfunction.REGISTRY
    with pytest.raises(ValueError, match="unknown h kind 'tahn'"):
        hfunction.value("tahn", 0.8, np.zeros(1))


def test_a_kind_registered_through_the_registry_is_accepted_and_runs_on_numpy():
    # In a fresh process: the scenario model reads the registry once, when it is imported.
    # A toy kind (the softsign h0 e / (1 + |e|)) with no kernel twin.
    script = f"""
import numpy as np
from escortctl.method import hfunction

hfunction.register(hfunction.HKind(
    "toy", value=lambda gain, e: gain * e / (1.0 + np.abs(e)),
    derivative=lambda gain, e: gain / (1.0 + np.abs(e)) ** 2, code=None))

from escortctl import engine, scenario
from escortctl.scenario.errors import ScenarioError
from escortctl.scenario.model import json_schema

short = ["simulation.duration=1", "criteria.after=0.5"]
loaded = scenario.load({str(PAPER / 'case-4.yaml')!r}, [*short, "control.h.kind=toy"])
assert loaded.problem.gains.h_kind == "toy"
assert "toy" in json_schema()["$defs"]["HFunction"]["properties"]["kind"]["enum"]
print(engine.choose_engine(loaded.problem))
print(engine.unavailable(loaded.problem, "compiled"))
frames = []
result = engine.simulate(loaded.problem, on_frame=frames.append)
tanh = scenario.load({str(PAPER / 'case-4.yaml')!r}, short).problem
other = []
engine.simulate(tanh, on_frame=other.append, engine="numpy")
print(result.status, bool(np.abs(frames[-1].w - other[-1].w).max() > 1e-6))
try:
    scenario.load({str(PAPER / 'case-4.yaml')!r}, [*short, "control.h.kind=tyo"])
except ScenarioError as exc:
    print(exc.issues[0].message)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "numpy",
        "h kind 'toy' has no compiled twin; it needs the numpy engine",
        "completed True",
        "must be one of tanh, atan, algebraic, toy (got 'tyo'); did you mean 'toy'? "
        "(set with --set)"]
