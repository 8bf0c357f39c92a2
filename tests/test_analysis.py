"""escortctl analyze (issue 7): predictions the simulation confirms, and the graph's cycles."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl import run as runner
from escortctl.evaluation import predict as analysis

from .conftest import PAPER, ROOT, SCENARIOS


def measured_settling(loaded: scenario.LoadedScenario) -> dict[str, float]:
    report = runner.run(loaded, None)
    out: dict[str, float] = {}
    for v in report.verdicts:
        t = v.settling_time if v.settling_time is not None else float("inf")
        out[v.criterion] = max(out.get(v.criterion, 0.0), t)
    return out


def assert_within_factor(prediction: analysis.Prediction, measured: dict[str, float],
                         where: str) -> int:
    compared = 0
    for name in ("estimation", "radius", "spacing", "angular_velocity"):
        predicted = getattr(prediction, name)
        actual = measured.get(name)
        if predicted is None or actual is None or max(predicted, actual) < 0.3:
            continue  # nothing to settle (already within tolerance at t = 0)
        assert actual / analysis.FACTOR <= predicted <= actual * analysis.FACTOR, (
            f"{where}: {name} predicted {predicted:.3g} s, simulated {actual:.3g} s")
        compared += 1
    return compared


# slow: every bundled scenario at its full duration (settling times need the whole run);
# the lossy-links and noise ones run on the numpy engine, and the first compiles the kernel.
@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_predicted_settling_times_match_the_simulation(path):
    loaded = scenario.load(path)
    compared = assert_within_factor(analysis.predict(loaded), measured_settling(loaded),
                                    str(path))
    assert compared >= 1 or path.stem == "estimation-1"


def test_predictions_hold_on_random_path_graphs():
    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(6):
        n = int(rng.integers(3, 8))
        robots = "[" + ", ".join(
            f"{{id: r{k}, x: {rng.uniform(-8, 8):.3f}, y: {rng.uniform(-8, 8):.3f}, "
            f"theta: {rng.uniform(-3, 3):.3f}}}" for k in range(n)) + "]"
        loaded = scenario.load(PAPER / "case-4.yaml", [
            f"robots={robots}", "graph={topology: path}", "target.links={r0: 1.0}",
            "simulation.duration=40", "criteria.after=30"])
        checked += assert_within_factor(analysis.predict(loaded), measured_settling(loaded),
                                        f"random path graph {trial} (n = {n})")
    assert checked >= 12


def test_spacing_slows_with_the_graph_as_predicted():
    # A 12-robot path is lambda_2 = 2 - 2 cos(pi / 12) = 0.068: about 15x slower than 3 robots.
    robots = "[" + ", ".join(f"{{id: r{k}, x: {3 * np.cos(k / 2):.4f}, "
                             f"y: {3 * np.sin(k / 2):.4f}}}" for k in range(12)) + "]"
    loaded = scenario.load(PAPER / "case-4.yaml", [
        f"robots={robots}", "graph={topology: path}", "target.links={r0: 1.0}",
        "simulation.duration=120", "criteria.after=100"])
    assert analysis.algebraic_connectivity(loaded.problem.edges) == pytest.approx(
        2 - 2 * np.cos(np.pi / 12))
    assert_within_factor(analysis.predict(loaded), measured_settling(loaded), "12-robot path")


def test_the_ring_warns_about_cycles_and_its_spanning_tree_is_a_valid_graph():
    ring = ROOT / "scenarios" / "examples" / "ring-6.yaml"
    findings = analysis.analyze(scenario.load(ring))
    cycles = next(f for f in findings if f.quantity.startswith("independent cycles"))
    assert cycles.verdict == "warning" and cycles.value == 1
    assert "twisted equilibria" in cycles.note
    tree = cycles.note.split("graph: ", 1)[1]
    loaded = scenario.load(ring, [f"graph={tree}"])
    assert loaded.problem.edges.count == 5
    after = analysis.analyze(loaded)
    assert next(f for f in after if f.quantity.startswith("independent cycles")).verdict == "ok"


def test_the_estimate_transient_against_assumption_3():
    case4 = scenario.load(PAPER / "case-4.yaml")
    transient = [f for f in analysis.analyze(case4) if "speed of the estimate" in f.quantity]
    assert transient and transient[0].verdict == "warning"
    # 5 x ||(-1.913, 3)|| + the target's own speed: far above R (|w_d| - h0).
    assert transient[0].value == pytest.approx(5 * np.hypot(1.913, 3), rel=0.01, abs=2.1)
    start = case4.problem.target.position(np.array([0.0]))[0]
    near = scenario.load(PAPER / "case-4.yaml",
                           [f"estimation.initial=[{float(start[0])!r}, {float(start[1])!r}]"])
    assert not [f for f in analysis.analyze(near) if "speed of the estimate" in f.quantity]


def test_commands_at_t0_are_the_engine_s_first_commands():
    loaded = scenario.load(PAPER / "case-4.yaml")
    speed, turn = analysis.initial_commands(loaded)
    frames: list[engine.Frame] = []
    engine.simulate(loaded.problem, on_frame=frames.append, engine="numpy")
    np.testing.assert_allclose(speed, np.abs(frames[0].v[0]), rtol=1e-12)
    np.testing.assert_allclose(turn, np.abs(frames[0].w[0]), rtol=1e-12)
    assert turn.max() > 200  # the paper's gains ask for hundreds of rad/s at once


def test_short_criteria_windows_are_flagged():
    loaded = scenario.load(PAPER / "case-4.yaml", ["criteria.after=2"])
    warning = [f for f in analysis.analyze(loaded, commands=False)
               if f.quantity.startswith("criteria.after")]
    assert warning and "set criteria.after to about" in warning[0].note


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "escortctl", *args], capture_output=True,
                          text=True)


def test_analyze_and_validate_commands():
    ring = str(ROOT / "scenarios" / "examples" / "ring-6.yaml")
    done = cli("analyze", ring)
    assert done.returncode == 0, done.stderr
    assert "WARNING graph: independent cycles" in done.stdout
    assert "predicted spacing settling time" in done.stdout
    data = json.loads(cli("analyze", ring, "--json").stdout)
    assert {f["verdict"] for f in data["findings"]} >= {"ok", "info", "warning"}
    validated = cli("validate", ring)
    assert validated.returncode == 0
    warnings = [line for line in validated.stderr.splitlines() if "warning" in line]
    assert any("independent cycles" in line for line in warnings)
    assert all(line.startswith(f"{ring}: warning: ") for line in warnings)
    bad = cli("analyze", ring, "--set", "control.k1=-1")
    assert bad.returncode == 1 and "control.k1: must be > 0" in bad.stderr


def test_a_large_ring_is_told_which_edge_to_drop_in_a_short_line():
    loaded = scenario.load(ROOT / "scenarios" / "examples" / "random-team.yaml",
                           ["robots.count=200", "graph.topology=ring"])
    cycles = next(f for f in analysis.analyze(loaded, commands=False)
                  if f.quantity.startswith("independent cycles"))
    assert cycles.verdict == "warning" and len(cycles.note) < 400
    assert cycles.note.endswith("a spanning tree keeps it valid: drop [r101, r102]")
