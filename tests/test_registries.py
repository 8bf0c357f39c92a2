"""Extension points are declared once: a new kind registered in its registry reaches the model,
the JSON Schema and the engine with no other change."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper"

TOY_TARGET = """
from pydantic import Field
from escortctl.problem import TargetMotion
from escortctl.scenario.fields import Model, Number
from escortctl.scenario.target import register_target
import numpy as np

class Line(Model):
    speed: Number = Field(description="m/s along x")

@register_target("line", Line, "a straight line along x from the origin")
def build(section, params, duration):
    v = section.speed
    zero = lambda t: np.zeros_like(t)
    return TargetMotion((lambda t: v * t, lambda t: np.full_like(t, v), zero),
                        (zero, zero, zero)), []

import json
from escortctl import scenario
from escortctl.scenario.model import json_schema
text = open({case4!r}).read()
text = text.replace("  trajectory:", "  line: {{speed: 0.5}}\\n  unused:")
text = text[:text.index("  unused:")] + text[text.index("  links:"):]
loaded = scenario.load_bytes(text.encode(), "toy.yaml",
                             ["simulation.duration=2", "criteria.after=1"])
from escortctl import engine
result = engine.simulate(loaded.problem, engine="numpy")
print(json.dumps({{"kinds": sorted(json_schema()["$defs"]["Target"]["properties"]),
                  "status": result.status,
                  "target_at_end": loaded.problem.target.position(2.0).tolist()}}))
"""


def test_a_target_kind_registered_once_reaches_the_model_schema_and_engine():
    code = TOY_TARGET.format(case4=str(PAPER / "case-4.yaml"))
    # In a fresh process: the model is built from the registry when first imported.
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["kinds"] == ["line", "links", "trajectory", "waypoints"]
    assert out["status"] == "completed"
    assert out["target_at_end"] == [1.0, 0.0]


def test_registering_a_target_kind_twice_is_refused():
    from escortctl.scenario.target import TARGET_KINDS, register_target

    with pytest.raises(ValueError, match="already registered"):
        register_target("waypoints", TARGET_KINDS["waypoints"].section)(lambda *a: (None, []))
