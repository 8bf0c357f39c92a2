"""escortctl analyze (issues 7 and 18): predictions the simulation confirms, on the paper's
cases and beyond them (paths, rings, stars and complete graphs of 3 to 30 robots), the twist
of a start, and the graph's cycles."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl import run as runner
from escortctl.evaluation import forecast, phase, transient
from escortctl.evaluation import predict as analysis
from escortctl.method import graph
from escortctl.reports import check

from .commandline import cli
from .conftest import PAPER, ROOT, SCENARIOS, twisted_ring_start


def _family():  # experiments/analyze_family.py: the family the docs' table is measured on
    spec = importlib.util.spec_from_file_location(
        "analyze_family", ROOT / "experiments" / "analyze_family.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


family = _family()


def measured_settling(loaded: scenario.LoadedScenario) -> dict[str, float]:
    """Each criterion's latest settling time in a run of ``loaded``."""
    return _latest_settling(runner.run(loaded, None).verdicts)


def checked_settling(path: Path, log: Path) -> dict[str, float]:
    """As :func:`measured_settling`, judged as ``escortctl check PATH`` judges it (from its
    log, read back), and asserting that check passes it."""
    result = check.run_scenario(str(path), [], str(log))
    assert result.outcome == check.PASS, result.message
    return _latest_settling(result.verdicts)


def _latest_settling(verdicts) -> dict[str, float]:
    out: dict[str, float] = {}
    for v in verdicts:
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
# the first compiles the kernel.
# The same run, through `escortctl check`'s own judgement from the log, shows that each
# bundled scenario, as shipped, passes check.
@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_bundled_scenarios_pass_check_and_settle_as_predicted(path, tmp_path):
    loaded = scenario.load(path)
    compared = assert_within_factor(analysis.predict(loaded),
                                    checked_settling(path, tmp_path / "check.mcap"), str(path))
    assert compared >= 1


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
    # q_it-dot(0) = q_t-dot(0) + 5 (q_t(0) - q_it(0)), as vectors: far above R (|w_d| - h0).
    p = case4.problem
    start, velocity = p.target.position(np.array([0.0]))[0], p.target.velocity(np.array([0.0]))[0]
    exact = np.hypot(*(velocity + 5 * (start - p.initial_estimate)))
    assert transient[0].value == pytest.approx(exact, rel=1e-12)
    assert 16 < exact < 5 * np.hypot(1.913, 3) + np.hypot(*velocity)  # below the old bound
    start = case4.problem.target.position(np.array([0.0]))[0]
    near = scenario.load(PAPER / "case-4.yaml",
                           [f"estimation.initial=[{float(start[0])!r}, {float(start[1])!r}]"])
    assert not [f for f in analysis.analyze(near) if "speed of the estimate" in f.quantity]


def test_commands_at_t0_are_the_engine_s_first_commands():
    # (A run of a few steps: only its first frame is compared.)
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.01",
                                                     "criteria.after=0"])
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


def test_analyze_and_validate_commands():
    ring = str(ROOT / "scenarios" / "examples" / "ring-6.yaml")
    done = cli("analyze", ring)
    assert done.returncode == 0, done.stderr
    assert "WARNING graph: independent cycles" in done.stdout
    assert "predicted spacing settling time" in done.stdout
    # lambda_2 of a ring of n: 2 - 2 cos(2 pi / n), 1 for six robots (validate leaves it out).
    assert "INFO    graph: algebraic connectivity lambda_2(L) = 1  [" in done.stdout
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


# slow: each case simulated until it settles (up to 6 minutes of simulated time on the
# compiled engine, 0.1-0.5 s each).
@pytest.mark.slow
@pytest.mark.parametrize("case", family.FAMILY, ids=lambda c: c.name.replace(" ", "_"))
def test_forecasts_hold_beyond_three_robots(case):
    # Issue 18: from the team's own start, spacing within 25 % and angular velocity within a
    # factor 2 of the run, and the same twist. A start that crosses a balance at +-pi (complete
    # graphs) lingers there in the run for a time the reduced dynamics cannot say: the forecast
    # says so, and is held to 50 %.
    row = family.compare(case, seed=1)
    (spacing, angular), (run_spacing, run_angular) = row.predicted, row.measured
    assert row.twist_agrees, f"{case.name}: twist {row.twist}"
    assert (spacing == math.inf) == (run_spacing == math.inf), (spacing, run_spacing)
    if math.isfinite(run_spacing):
        allowed = 0.5 if row.balances else analysis.SPACING_ACCURACY
        assert abs(spacing / run_spacing - 1) <= allowed, (
            f"{case.name}: spacing predicted {spacing:.3g} s, simulated {run_spacing:.3g} s")
    assert 0.5 <= angular / run_angular <= 2, (
        f"{case.name}: angular velocity predicted {angular:.3g} s, simulated {run_angular:.3g} s")


def test_the_family_spans_what_issue_18_asks():
    cases = family.FAMILY
    assert {c.topology for c in cases} == {"path", "ring", "star", "complete"}
    assert min(c.n for c in cases) == 3 and max(c.n for c in cases) == 30
    assert any(c.angular_velocity < 0 for c in cases) and len({c.gain for c in cases}) >= 3
    assert {c.kind for c in cases} == set(h_kinds())


def h_kinds() -> list[str]:
    from escortctl.method import hfunction

    return list(hfunction.REGISTRY)


# slow: 40 runs of ring-6 in one batch (25 s each) and 40 forecasts.
@pytest.mark.slow
def test_the_twist_forecast_agrees_with_random_ring_starts():
    starts, twisted, agree, unstepped = family.ring_starts(6, 40)
    assert 0.25 * starts < twisted < 0.75 * starts  # about 45 % of ring-6's starts twist
    assert agree >= 0.9 * starts
    # From the bearings at t = 0 (the transient not stepped) it would be a coin toss.
    assert unstepped < agree


def test_the_issue_s_path_is_not_a_false_alarm():
    # Issue 18: a 20-robot path (R = 6, w_d = 1, h0 = 0.8) whose criteria pass after 105 s was
    # told they would likely fail. The run settles its spacing in 108 s on this start
    # (test_forecasts_hold_beyond_three_robots): after 105 s is a warning, after 140 s not.
    case = next(c for c in family.FAMILY if c.topology == "path" and c.n == 20)
    for after, warned in ((105, True), (140, False)):
        doc = family.document(case, 1, duration=after + 20)
        doc["criteria"]["after"] = after
        loaded = scenario.load_bytes(json.dumps(doc).encode())
        findings = analysis.analyze(loaded, commands=False)
        warnings = [f for f in findings if f.quantity.startswith("criteria.after shorter")]
        assert bool(warnings) == warned
    spacing = next(f for f in findings if f.quantity == "predicted spacing settling time")
    assert 100 < spacing.value < 116 and spacing.method.startswith("stepped law")


def test_a_twisted_start_is_named_with_the_robots_it_would_put_on_one_point():
    ring = ROOT / "scenarios" / "examples" / "ring-6.yaml"
    loaded = scenario.load(ring, twisted_ring_start())
    findings = analysis.analyze(loaded, commands=False)
    start = next(f for f in findings if f.quantity.startswith("this start"))
    assert start.verdict == "warning"
    assert start.quantity == "this start: ends twisted (winding +1 on cycle r1-r2-r3-r4-r5-r6-r1)"
    assert "r1 = r4; r2 = r5; r3 = r6" in start.note
    assert "the spacing criterion cannot pass" in start.note
    spacing = next(f for f in findings if f.quantity == "predicted spacing settling time")
    assert spacing.value == math.inf and "never" in spacing.line()
    # The bundled start untwists: an OK line, and the general warning about cycles stays.
    plain = analysis.analyze(scenario.load(ring), commands=False)
    assert next(f for f in plain if f.quantity.startswith("this start")).quantity == (
        "this start: untwisted")
    assert any(f.quantity.startswith("independent cycles") and f.verdict == "warning"
               for f in plain)


def test_no_warning_where_the_forecast_says_the_criteria_pass():
    for path in (PAPER / "case-4.yaml", ROOT / "scenarios" / "examples" / "ring-6.yaml"):
        findings = analysis.analyze(scenario.load(path), commands=False)
        assert not [f for f in findings if f.topic == "settling" and f.verdict == "warning"]
        for f in findings:
            if f.topic == "settling" and f.value is not None:
                assert f.method and f.assumptions and f.formula  # each says how, and on what


def test_the_transient_is_the_engine_s_run():
    # The hand-over bearings are the law itself stepped at the scenario's dt: the engine's run
    # (with its estimator and tracking differentiator) agrees to a few mrad there.
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=2", "criteria.after=1"])
    first = transient.simulate(loaded.problem)
    assert first.settled and 0.5 < first.handover < 2
    frames: list[engine.Frame] = []
    engine.simulate(loaded.problem, on_frame=frames.append, engine="numpy")
    frame = min(frames, key=lambda f: abs(f.t - first.handover))
    offset = frame.pose[0, :, :2] - frame.target
    bearing = np.arctan2(offset[:, 1], offset[:, 0])
    drift = abs(frame.t - first.handover) * loaded.problem.gains.angular_velocity
    assert np.abs(np.angle(np.exp(1j * (bearing - first.bearing)))).max() < 0.01 + drift


def _ring_start(n: int = 12, seed: int = 4) -> tuple[phase.Graph, np.ndarray]:
    edges = graph.topology_edges("ring", n)
    delta = graph.even_slots(n)[edges.i] - graph.even_slots(n)[edges.j]
    psi = np.random.default_rng(seed).uniform(-math.pi, math.pi, n)
    return phase.Graph(n, edges.i, edges.j, edges.w, delta, np.ones(n, bool)), psi


def test_v_never_increases_along_the_phase_dynamics():
    # Fact (a) of the phase module: V = sum a_k x_k^2 never increases along (P), wraps
    # included, which is what makes the winding numbers final once V < pi^2 min a.
    ring, psi = _ring_start()
    shape = phase.Shape.of("tanh", 0.8)
    dt = 1 / (shape.steepest * ring.degree_bound())

    def f(p: np.ndarray) -> np.ndarray:
        return -shape.h(ring.spacing_error(ring.errors(p)))

    values = []
    for _ in range(400):
        values.append(float(np.sum(ring.w * ring.errors(psi) ** 2)))
        psi = phase.rk4_step(f, psi, dt)
    assert np.all(np.diff(values) <= 1e-9 * values[0]) and values[-1] < 0.5 * values[0]
    assert np.abs(ring.spacing_error(ring.errors(psi))).max() < 1e-6  # at an equilibrium


def test_the_linear_limit_of_each_h():
    # h(e) = h'(0) e within 2 % up to |e| = 0.246 for tanh (tanh(e) / e = 0.98 there).
    assert phase.Shape.of("tanh", 0.8).linear == pytest.approx(0.2465, abs=0.003)
    for kind in h_kinds():
        shape = phase.Shape.of(kind, 0.5)
        e = np.linspace(1e-3, shape.linear, 50)
        assert np.all(np.abs(shape.h(e) / (shape.slope * e) - 1) <= phase.LINEARITY + 1e-9)


@pytest.mark.parametrize("topology", ["path", "ring", "star", "complete"])
def test_the_modal_and_the_implicit_tails_agree(topology, monkeypatch):
    n = 12
    edges = graph.topology_edges(topology, n)
    delta = graph.even_slots(n)[edges.i] - graph.even_slots(n)[edges.j]
    g = phase.Graph(n, edges.i, edges.j, edges.w, delta, np.ones(n, bool))
    psi = graph.even_slots(n) + np.random.default_rng(2).normal(0, 0.05, n)
    shape = phase.Shape.of("tanh", 0.8)
    lam2 = graph.algebraic_connectivity(edges)
    modal = phase.integrate(psi, 0.0, g, shape, (0.01, 0.01), [], lam2)
    monkeypatch.setattr(phase, "MODAL_WORK", 0)
    implicit = phase.integrate(psi, 0.0, phase.Graph(n, edges.i, edges.j, edges.w, delta,
                                                     np.ones(n, bool)), shape, (0.01, 0.01),
                               [], lam2)
    assert "modes" in modal.method and "implicit Euler" in implicit.method
    for tol, k in ((0.01, "spacing"), (0.01, "angular")):
        a = forecast.settling(modal.t, getattr(modal, k), tol)
        b = forecast.settling(implicit.t, getattr(implicit, k), tol)
        assert b == pytest.approx(a, rel=0.05), (k, a, b)


def test_analyze_json_gives_every_prediction_with_its_method_and_time():
    ring = str(ROOT / "scenarios" / "examples" / "ring-6.yaml")
    data = json.loads(cli("analyze", ring, "--json").stdout)
    assert data["seconds"] > 0
    predictions = [f for f in data["findings"] if f["topic"] == "settling" and f["value"]]
    assert {f["quantity"] for f in predictions} >= {"predicted spacing settling time",
                                                    "predicted angular_velocity settling time"}
    for f in predictions:
        assert f["method"] and f["assumptions"] and f["formula"]
        if "spacing" in f["quantity"] or "angular" in f["quantity"]:
            assert f["seconds"] > 0
    start = next(f for f in data["findings"] if f["quantity"].startswith("this start"))
    assert start["verdict"] == "ok" and start["method"]


def test_a_twisted_start_is_never_in_json():
    ring = str(ROOT / "scenarios" / "examples" / "ring-6.yaml")
    settings = [arg for setting in twisted_ring_start() for arg in ("--set", setting)]
    done = cli("analyze", ring, *settings, "--json")
    assert done.returncode == 0, done.stderr
    spacing = next(f for f in json.loads(done.stdout)["findings"]
                   if f["quantity"] == "predicted spacing settling time")
    assert spacing["value"] is None and spacing["never"] is True


def test_a_large_team_is_forecast_without_stepping_its_transient():
    loaded = scenario.load(ROOT / "scenarios" / "examples" / "random-team.yaml",
                           ["robots.count=6000", "criteria.spacing=0.05"])
    ahead = forecast.forecast(loaded.problem, 0.05, None)
    assert not transient.affordable(loaded.problem)
    assert ahead.transient.startswith("not stepped") and ahead.kind.startswith("radial lag")
    assert math.isfinite(ahead.spacing) and ahead.angular_velocity is None


def test_a_failure_changes_the_graph_in_force_at_its_time():
    dropout = scenario.load(ROOT / "scenarios" / "robustness" / "dropout.yaml")
    ahead = analysis.forecast(dropout)
    # r4 fails at 12 s and the three survivors re-space to 120 degrees: not before then.
    assert 12 < ahead.spacing < 24 and 12 < ahead.angular_velocity < 24
    cut = dataclasses.replace(dropout.problem, imperfections=dataclasses.replace(
        dropout.problem.imperfections, failures=()))
    assert forecast.forecast(cut, 0.05, 0.05).spacing < 12


def test_a_forecast_from_a_transient_that_never_settled_is_called_a_guess():
    # Robots that cannot turn (w_max 0.2 rad/s) never reach the circle: the stepped transient
    # stops at its cap and the phase dynamics start from robots far off it. The number was
    # printed as an ordinary forecast (its method said "the cap"); it is now a warning.
    loaded = scenario.load(PAPER / "case-4.yaml", ["actuators={w_max: 0.2}"])
    spacing = next(f for f in analysis.analyze(loaded, commands=False)
                   if f.quantity == "predicted spacing settling time")
    assert spacing.verdict == "warning" and "a guess: the transient had not settled" in (
        spacing.note), spacing
    settled = next(f for f in analysis.analyze(scenario.load(PAPER / "case-4.yaml"),
                                               commands=False)
                   if f.quantity == "predicted spacing settling time")
    assert settled.verdict == "info" and "a guess" not in settled.note
