"""control.bearings: continuous, the paper's reading of (18) on lifted bearings
(escortctl.method.bearings): no twisted equilibria, and both engines run it alike."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from escortctl import engine, scenario
from escortctl import run as runner
from escortctl.evaluation import predict as analysis
from escortctl.method import bearings, graph
from escortctl.method.angles import wrap
from escortctl.reports import check

from .conftest import PAPER, ROOT, twisted_ring_start
from .test_kernel import assert_same_run, needs_numba, seeded_runs

RING = ROOT / "scenarios" / "examples" / "ring-6.yaml"


@st.composite
def spaced_graphs(draw: st.DrawFn) -> tuple[graph.EdgeList, np.ndarray, np.ndarray]:
    """A graph (cycles, several parts, lone robots), spacings consistent mod 2 pi (slots plus
    whole turns) and two members' bearings."""
    n = draw(st.integers(1, 8))
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=len(pairs))
                  ) if pairs else []
    i = np.array([a for a, _ in chosen], dtype=int)
    j = np.array([b for _, b in chosen], dtype=int)
    angles = st.floats(-math.pi, math.pi, exclude_max=True)
    slot = np.array(draw(st.lists(angles, min_size=n, max_size=n)))
    turns = np.array(draw(st.lists(st.integers(-2, 2), min_size=len(chosen),
                                   max_size=len(chosen))), dtype=float)
    delta = slot[i] - slot[j] + 2 * math.pi * turns
    bearing = np.array(draw(st.lists(angles, min_size=2 * n, max_size=2 * n))).reshape(2, n)
    return graph.EdgeList(n, i, j, np.ones(len(chosen))), delta, bearing


@given(spaced_graphs())
def test_slots_start_the_trees_edges_at_their_wrapped_errors(case):
    edges, delta, bearing = case
    slots = bearings.slots(bearing, edges, delta)
    offset = bearing - slots
    error = offset[:, edges.i] - offset[:, edges.j]
    tree = graph.cycles(edges).tree
    wrapped = wrap(bearing[:, edges.i] - bearing[:, edges.j] - delta)
    # The forest's edges start as the wrapped law sees them; every slot difference is the
    # spacing mod 2 pi, so the formation the law drives to is the one asked for.
    np.testing.assert_allclose(error[:, tree], wrapped[:, tree], atol=1e-12)
    turns = (slots[:, edges.i] - slots[:, edges.j] - delta) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.rint(turns), atol=1e-9)


def test_lifting_follows_a_bearing_round_every_lap():
    truth = np.linspace(0.0, 25.0, 2_001)[:, None] * np.array([1.0, -0.7])  # both senses
    lifted = wrap(truth[0])
    for row in truth[1:]:
        lifted = bearings.lift(lifted, wrap(row))
    np.testing.assert_allclose(lifted, truth[-1], atol=1e-9)


def _twisted_start(*extra: str) -> scenario.LoadedScenario:
    """conftest's twisted ring-6 start, which the wrapped law keeps for ever
    (tests/test_twists.py), with continuous bearings."""
    return scenario.load(RING, [*twisted_ring_start(), "simulation.dt=0.002",
                                "control.bearings=continuous", *extra])


def test_continuous_bearings_unwind_a_twisted_ring_through_a_failure_and_lossy_links(
        tmp_path: Path):
    # The start the wrapped law holds twisted, r4 failing at 2 s (the survivors re-space to
    # 72 degrees: new slots) and messages lost and late (offsets sent in place of bearings).
    loaded = _twisted_start("simulation.duration=12", "criteria.after=10",
                            "failures=[{robot: r4, at: 2.0}]",
                            "disturbances={seed: 5, packet_loss: 0.1, delay: 0.02}")
    runner.run(loaded, tmp_path / "ring.mcap")
    result = check.check_log(tmp_path / "ring.mcap")  # judged from the log, as check does
    assert result.passed and not result.twists, result.message


def test_a_run_cut_short_names_its_winding_as_no_equilibrium(tmp_path: Path):
    outcome = runner.run(_twisted_start("simulation.duration=0.5", "criteria.after=0.2"),
                         tmp_path / "short.mcap")
    lines = [str(t) for t in outcome.judged.twists]
    assert lines and "with control.bearings: continuous this is no equilibrium" in lines[0]


def test_on_a_tree_the_two_readings_run_alike():
    def case4(law: str) -> scenario.LoadedScenario:
        return scenario.load(PAPER / "case-4.yaml", ["simulation.duration=3",
                                                    "criteria.after=2",
                                                    f"control.bearings={law}"])

    def poses(problem) -> np.ndarray:
        frames: list[np.ndarray] = []
        engine.simulate(problem, engine="numpy",
                        on_frame=lambda f: frames.append(f.pose[0].copy()))
        return np.array(frames)

    # A path: every edge is on the tree, and no edge error passes pi in case 4.
    np.testing.assert_allclose(poses(case4("continuous").problem),
                               poses(case4("wrapped").problem), rtol=0, atol=1e-9)


@needs_numba
@pytest.mark.parametrize("extra", [
    ["failures=[{robot: r4, at: 1.0}]"],
    ["failures=[{robot: r4, at: 1.0}]",
     "disturbances={seed: 5, packet_loss: 0.1, delay: 0.02, position_noise: 0.01}"]],
    ids=["failure", "failure-lossy-noisy"])
def test_the_compiled_kernel_runs_continuous_bearings_as_numpy_does(extra):
    # Until 2026-12-18 the kernel wrapped every edge term and declined continuous bearings
    # (a 1,000-trial ring sweep: 79 s on numpy). It now lifts each bearing in pass 1, keeps
    # the last three steps' (contract.State.lifted) and the slots (Wiring.bearing_slots), and
    # its driver builds the slots again at a failure, shifting what is in flight: the same
    # runs to rounding, two members with their own starts and draws.
    loaded = _twisted_start("simulation.duration=2", "criteria.after=1", *extra)
    assert engine.choose_engine(loaded.problem) == "compiled"
    pose = engine.initial_state(loaded.problem, 2)
    pose[1, :, 2] += 0.3
    runs = seeded_runs(loaded.problem, pose, [5, 9])
    assert_same_run(runs["numpy"], runs["compiled"])
    # and not the wrapped run: the twisted start unwinds
    wrapped = scenario.load(RING, [*twisted_ring_start(), "simulation.dt=0.002",
                                   "simulation.duration=2", "criteria.after=1", *extra])
    other = seeded_runs(wrapped.problem, pose, [5, 9], ("compiled",))["compiled"][1]
    assert np.abs(other[-1].pose - runs["compiled"][1][-1].pose).max() > 0.1


@needs_numba
def test_a_continuous_run_that_blows_up_stops_at_the_same_step_and_reason():
    loaded = scenario.load(RING, [*twisted_ring_start(), "simulation.dt=0.002",
                                  "control.bearings=continuous", "simulation.duration=3.2",
                                  "criteria.after=1", "target.trajectory.x=exp(120*t)"],
                           allow_assumption_violations=True)
    a, b = (engine.simulate(loaded.problem, engine=name) for name in ("numpy", "compiled"))
    assert a.status == "failed" and 500 < a.steps < 1600
    assert (a.steps, a.reason) == (b.steps, b.reason)


def test_a_refused_continuous_run_is_timed_on_the_kernel():
    from escortctl import run

    ring = _twisted_start().problem
    with pytest.raises(run.RefusedError, match="on the compiled engine"):
        run.check_work("ring.yaml", ring, 10)


def test_analyze_says_a_ring_with_continuous_bearings_has_no_twisted_equilibria():
    findings = analysis.analyze(_twisted_start(), commands=False)
    cycles = next(f for f in findings if f.quantity == "independent cycles |E| - n + 1")
    assert cycles.verdict == "ok" and "no twisted equilibria" in cycles.note
    assert not any(f.quantity.startswith("this start") for f in findings)


@pytest.mark.parametrize("extra", [[], ["failures=[{robot: r4, at: 2.0}]"]],
                         ids=["twisted", "twisted-failure"])
def test_analyze_forecasts_the_continuous_law_unwinding_a_twisted_start(extra, tmp_path):
    # Until 2026-12-18 analyze gave no forecast for continuous bearings on a graph with cycles
    # (its phase dynamics wrapped every edge error). The transient now lifts the bearings and
    # hands over the slot differences, which (P) reads unwrapped: the start the wrapped law
    # holds twisted is forecast to unwind, and when, as the run does it (6.21 s against 6.22
    # s; 8.61 s against 8.98 s with r4 failing at 2 s, the survivors re-slotted).
    loaded = _twisted_start("simulation.duration=14", "criteria.after=12", *extra)
    predicted = {f.quantity: f.value for f in analysis.analyze(loaded, commands=False)}
    outcome = runner.run(loaded, tmp_path / "ring.mcap")
    for name in ("spacing", "angular_velocity"):
        forecast = predicted[f"predicted {name} settling time"]
        run = outcome.judged.by_criterion[name].settling_time
        assert run is not None and abs(forecast / run - 1) <= 0.06, (name, forecast, run)
    wrapped = scenario.load(RING, [*twisted_ring_start(), "simulation.dt=0.002"])
    assert math.isinf(next(f.value for f in analysis.analyze(wrapped, commands=False)
                           if f.quantity == "predicted spacing settling time"))


def test_a_failure_over_late_links_re_slots_what_is_in_flight_too(monkeypatch):
    # Messages in flight when the slots are built again carried offsets against the old ones:
    # e_i of -78 rad for the delay's steps after a failure at 20 s. At 0 s, ring-6 less r4 is
    # a path from the start, where both readings run alike.
    from escortctl.engine import reference
    from escortctl.method import controller

    said: list[np.ndarray] = []
    commands = controller.commands

    def recorded(*args, **kwargs):
        made = commands(*args, **kwargs)
        said.append(made.spacing_error[0].copy())
        return made

    monkeypatch.setattr(reference.controller, "commands", recorded)

    def ring(law: str, at: float) -> np.ndarray:
        loaded = scenario.load(RING, ["simulation.dt=0.002", f"simulation.duration={at + 0.5}",
                                      "criteria.after=0.1", f"control.bearings={law}",
                                      f"failures=[{{robot: r4, at: {at}}}]",
                                      "disturbances={seed: 1, delay: 0.01, packet_loss: 0.2}"])
        frames: list[np.ndarray] = []
        engine.simulate(loaded.problem, engine="numpy",
                        on_frame=lambda f: frames.append(f.pose[0].copy()))
        return np.array(frames)

    np.testing.assert_allclose(ring("continuous", 0.0), ring("wrapped", 0.0), rtol=0,
                               atol=1e-9)
    said.clear()
    ring("continuous", 6.0)
    after = np.array(said[3000:3020])  # the failure's step, and the delay's after it
    assert np.abs(after).max() < 1.0, np.abs(after).max()
