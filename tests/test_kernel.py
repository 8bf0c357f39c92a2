"""The compiled engine against the numpy reference (issue 6): same runs to 1e-9, same events,
same failures, and a compile cache that a second process uses."""

from __future__ import annotations

import contextlib
import fnmatch
import functools
import importlib.util
import itertools
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl import run as runner
from escortctl.engine import (
    compiled,
    contract,
    disturbances,
    jit,
    kernel,
    listing,
    passes,
    probing,
    proximity,
    tally,
    twins,
)
from escortctl.method.estimator import Estimator
from escortctl.problem import Problem

from .commandline import cli, python_output
from .conftest import PAPER, ROOT, SCENARIOS

#: The tests that run the compiled kernel; the others (and tests/test_kernel_primitives.py, the
#: scalar twins one by one) run without numba too.
needs_numba = pytest.mark.skipif(not kernel.NUMBA, reason="numba is not installed")

#: Both engines see the first seconds of every bundled scenario: the transient with the
#: largest commands (hundreds of rad/s), failures, saturation and most of the convergence.
SHORT = ["simulation.duration=5", "criteria.after=2"]
TOLERANCE = 1e-9


def frames(loaded: scenario.LoadedScenario, name: str, pose: np.ndarray | None = None
           ) -> tuple[engine.Result, list[engine.Frame]]:
    out: list[engine.Frame] = []
    result = engine.simulate(loaded.problem, pose, on_frame=out.append, engine=name)
    return result, out


def seeded_runs(problem: Problem, pose: np.ndarray, seeds: list[int],
                names: tuple[str, ...] = ("numpy", "compiled"),
                ) -> dict[str, tuple[engine.Result, list[engine.Frame]]]:
    """A batch from ``pose`` with its members' ``seeds`` on each engine of ``names``: its
    result and every frame."""
    runs = {}
    for name in names:
        out: list[engine.Frame] = []
        result = engine.simulate(problem, pose, engine=name, seeds=seeds,
                                 on_frame=lambda f, out=out: out.append(f.copy(len(f.pose))))
        runs[name] = (result, out)
    return runs


def _relative(x: np.ndarray, y: np.ndarray) -> float:
    """Largest difference, relative to the frame's largest value of that quantity (or 1)."""
    return float(np.abs(x - y).max()) / max(1.0, float(np.abs(x).max()))


def assert_same_run(a: tuple[engine.Result, list[engine.Frame]],
                    b: tuple[engine.Result, list[engine.Frame]]) -> float:
    (ra, fa), (rb, fb) = a, b
    assert (ra.status, ra.steps, ra.reason) == (rb.status, rb.steps, rb.reason)
    assert [(e.t, e.level, e.message, e.member, e.pair) for e in ra.events] == \
        [(e.t, e.level, e.message, e.member, e.pair) for e in rb.events]
    assert len(fa) == len(fb) and [f.step for f in fa] == [f.step for f in fb]
    worst = 0.0
    for x, y in zip(fa, fb, strict=True):
        heading = np.abs(np.angle(np.exp(1j * (x.pose[..., 2] - y.pose[..., 2]))))
        worst = max(worst, float(heading.max()), *(
            _relative(getattr(x, name), getattr(y, name))
            for name in ("estimate", "velocity_estimate", "v", "w")),
            _relative(x.pose[..., :2], y.pose[..., :2]))
        assert (x.active == y.active).all() and (x.edge_active == y.edge_active).all()
        assert (x.saturated is None) == (y.saturated is None)
        if x.saturated is not None:
            assert (x.saturated == y.saturated).all()
        # The smallest gap of every step since the last frame, and its pair (issue 13).
        worst = max(worst, _relative(x.min_gap, y.min_gap))
        assert (x.min_gap_pair == y.min_gap_pair).all()
    np.testing.assert_allclose(ra.min_gap, rb.min_gap, rtol=TOLERANCE, atol=TOLERANCE)
    np.testing.assert_array_equal(ra.min_gap_pair, rb.min_gap_pair)
    np.testing.assert_array_equal(ra.min_gap_time, rb.min_gap_time)
    np.testing.assert_allclose(ra.closest_approach, rb.closest_approach, rtol=TOLERANCE,
                               atol=TOLERANCE)
    np.testing.assert_array_equal(ra.contacts, rb.contacts)
    np.testing.assert_allclose(ra.peak_speed, rb.peak_speed, rtol=TOLERANCE, atol=TOLERANCE)
    np.testing.assert_allclose(ra.peak_turn_rate, rb.peak_turn_rate, rtol=TOLERANCE,
                               atol=TOLERANCE)
    np.testing.assert_array_equal(ra.saturated_steps, rb.saturated_steps)
    assert worst <= TOLERANCE, f"engines differ by {worst:.3g}"
    return worst


@needs_numba
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_compiled_engine_agrees_with_numpy_on_every_bundled_scenario(path):
    full = scenario.load(path).problem
    last_failure = max((step * full.dt for _, step in full.imperfections.failures), default=0)
    # 2 s: the transient, where the commands are largest and saturate (the hand-over is at
    # 1.2-1.5 s), and any failure with 1.5 s after it (5 s, then 3 s until 2026-12-18: the
    # numpy runs are a large share of the suite's CPU), a failure no later than 4.5 s. Under
    # 4,096 steps the target's samples are one block (common.BLOCK); dropout (its failure at
    # 4.5 s, 6 s) still crosses blocks here, and
    # test_pose_noise_runs_compiled_with_the_same_draws (5 s) crosses them with noise.
    earlier = [f"failures.{k}.at={min(step * full.dt, 4.5):g}"
               for k, (_, step) in enumerate(full.imperfections.failures)]
    duration = min(full.duration, max(2.0, min(last_failure, 4.5) + 1.5))
    loaded = scenario.load(path, [f"simulation.duration={duration:g}", "criteria.after=1",
                                  *earlier])
    gap = engine.unavailable(loaded.problem, "compiled")
    if gap:
        # Those run on numpy whatever the user asks for "auto"; "compiled" says why not.
        assert engine.choose_engine(loaded.problem) == "numpy"
        with pytest.raises(engine.EngineUnavailableError, match="numpy engine"):
            engine.choose_engine(loaded.problem, "compiled")
        return
    assert engine.choose_engine(loaded.problem) == "compiled"
    assert_same_run(frames(loaded, "numpy"), frames(loaded, "compiled"))


@needs_numba
@pytest.mark.parametrize("method", ["tracking-differentiator", "estimator"])
def test_noisy_target_measurements_run_compiled_as_numpy_solves_them(method, monkeypatch):
    # Until 2026-12-18 noisy target measurements ran on numpy only (about 2,600 steps/s for
    # three robots). The kernel takes each step's anchors p = H^-1 (a o m) (disturbances.response)
    # from the very draws numpy takes, poses' and measurements' in its order, so the runs
    # differ by rounding only: two members with their own seeds, two linked robots, a
    # failure that re-solves H, stretches cut short (disturbances.MOST_DRAWS) and whole.
    noise = ROOT / "scenarios" / "robustness" / "noise.yaml"
    loaded = scenario.load(noise, ["simulation.duration=3", "criteria.after=2",
                                   f"estimation.velocity.method={method}",
                                   "target.links={r1: 1.0, r2: 0.5}",
                                   "failures=[{robot: r3, at: 1.5}]"])
    assert engine.choose_engine(loaded.problem) == "compiled"
    pose = engine.initial_state(loaded.problem, 2)
    runs = seeded_runs(loaded.problem, pose, [3, 8])
    assert_same_run(runs["numpy"], runs["compiled"])
    assert not np.allclose(runs["compiled"][1][-1].pose[0], runs["compiled"][1][-1].pose[1])
    monkeypatch.setattr(disturbances, "MOST_DRAWS", 100)  # stretches of 6 steps
    out = []
    engine.simulate(loaded.problem, pose, engine="compiled", seeds=[3, 8],
                    on_frame=lambda f: out.append(f.copy(len(f.pose))))
    for x, y in zip(out, runs["compiled"][1], strict=True):
        assert (x.pose == y.pose).all() and (x.estimate == y.estimate).all()


@needs_numba
@pytest.mark.parametrize(("method", "noise"), [
    # (the draws step by step: the measurements', then the links'; the bundled lossy-links
    # scenario, compared above, draws the links' alone, in blocks)
    ("tracking-differentiator", ""), ("estimator", "disturbances.position_noise=0.01")])
def test_lossy_links_run_compiled_as_numpy_delivers_them(method, noise):
    # Until 2026-12-18 links that lose or delay messages ran on numpy only. The kernel keeps
    # what every robot sent and every receiver holds (contract.Network) and takes the numpy
    # engine's draws in its order (disturbances.draws: the noise's, then the links'), so the
    # runs differ by rounding only: two members with their own seeds, noisy measurements by
    # two linked robots, a failure that cuts links, loss with and without a delay.
    path = ROOT / "scenarios" / "robustness" / "lossy-links.yaml"
    for delay in ("disturbances.delay=0.02", "disturbances.delay=0"):
        loaded = scenario.load(path, [
            "simulation.duration=2", "criteria.after=1", f"estimation.velocity.method={method}",
            "disturbances.target_noise=0.05", "target.links={r1: 1.0, r3: 0.5}",
            "failures=[{robot: r1, at: 1.2}]", delay, *([noise] if noise else [])])
        assert engine.choose_engine(loaded.problem) == "compiled"
        runs = seeded_runs(loaded.problem, engine.initial_state(loaded.problem, 2), [5, 9])
        assert_same_run(runs["numpy"], runs["compiled"])
        last = runs["compiled"][1][-1]
        assert not np.allclose(last.estimate[0], last.estimate[1])  # two draws of the links


def test_a_large_noisy_lossy_teams_stretch_draws_a_bounded_number():
    # The numpy engine draws one step at a time; the kernel's driver a stretch at a time, so
    # a large team's stretch is cut shorter (disturbances.stretch_end): 20,000 robots'
    # 500-step stretch held 314 MB of draws.
    from escortctl.engine.common import Run

    text = bench_ring_text(600, 1.0)
    loaded = scenario.load_bytes(text.encode(), "ring.yaml", [
        "disturbances={seed: 1, packet_loss: 0.2, delay: 0.002, position_noise: 0.01}"])
    run = Run(loaded.problem, engine.initial_state(loaded.problem, 2), None, None)
    per_step = 2 * (600 * 3 + 2 * 600)  # two members: pose noise and the 1,200 links
    end = disturbances.stretch_end(run, 10, 900)
    assert end == 10 + disturbances.MOST_DRAWS // per_step < 900
    pose, target, uniform = disturbances.draws(run, 10, end)
    assert pose.size + uniform.size <= disturbances.MOST_DRAWS and target is None
    assert disturbances.stretch_end(run, 10, 20) == 20


@needs_numba
def test_a_lone_robot_over_lossy_links_estimates_from_its_own_link():
    # A team without edges has no directed link: its target link must still count.
    solo = ("name: solo\nrobots: [{id: r1, x: -2, y: -6, theta: 0}]\ngraph: {edges: []}\n"
            "target: {trajectory: {x: 0.3*t, y: 0}, links: {r1: 1}}\n"
            "mission: {radius: 3, angular_velocity: 1.5}\nsimulation: {duration: 1}\n"
            "disturbances: {seed: 1, packet_loss: 0.1, delay: 0.02}\n")
    loaded = scenario.load_bytes(solo.encode(), "solo.yaml")
    (_, by_numpy), (_, compiled_) = (frames(loaded, name) for name in ("numpy", "compiled"))
    for x, y in zip(by_numpy, compiled_, strict=True):  # (a lone robot has no separation)
        np.testing.assert_allclose(y.estimate, x.estimate, rtol=TOLERANCE, atol=TOLERANCE)
        np.testing.assert_allclose(y.pose, x.pose, rtol=TOLERANCE, atol=TOLERANCE)
    assert abs(compiled_[-1].estimate[0, 0, 0] - 0.3) < 0.05  # it tracks the target


@needs_numba
def test_a_lossy_run_that_blows_up_names_the_robot_and_quantity_as_numpy_does():
    # The driver's diagnosis evaluates the failing step from what each robot held.
    loaded = scenario.load(ROOT / "scenarios" / "robustness" / "lossy-links.yaml", [
        "simulation.duration=1.5", "criteria.after=1", "estimation.velocity.method=estimator",
        "disturbances.delay=0.6", "disturbances.packet_loss=0.3",
        "target.links={r1: 1.0, r3: 0.5}", "failures=[{robot: r1, at: 1.0}]"])
    pose = engine.initial_state(loaded.problem, 2)
    results = [engine.simulate(loaded.problem, pose, engine=name, seeds=[5, 9])
               for name in ("numpy", "compiled")]
    assert results[0].status == "failed" and "robot r2" in results[0].reason
    assert (results[1].status, results[1].steps, results[1].reason) == (
        results[0].status, results[0].steps, results[0].reason)


@needs_numba
def test_pose_noise_runs_compiled_with_the_same_draws():
    # Noisy poses only (no target noise): the kernel takes the very same draws, in blocks.
    loaded = scenario.load(ROOT / "scenarios" / "robustness" / "noise.yaml",
                             [*SHORT, "disturbances.target_noise=0"])
    assert loaded.problem.imperfections.position_noise > 0
    assert engine.choose_engine(loaded.problem) == "compiled"
    assert_same_run(frames(loaded, "numpy"), frames(loaded, "compiled"))


# slow on a fresh machine: the parallel variant is compiled here unless the session's
# background compile (conftest.py) has it already (numba, about 48 s idle).
@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_a_batch_of_random_teams_agrees_in_both_kernel_variants(monkeypatch, parallel):
    monkeypatch.setattr(engine.compiled, "PARALLEL_FROM", 1 if parallel else 10**9)
    # Short: the parallel variant syncs its threads several times a step, which on a team of 6
    # costs more than the step itself (and far more on a loaded machine).
    loaded = scenario.load(ROOT / "scenarios" / "examples" / "ring-6.yaml",
                             ["simulation.duration=0.6", "criteria.after=0.3"])
    rng = np.random.default_rng(5)
    pose = np.concatenate([rng.uniform(-8, 8, (4, 6, 2)), rng.uniform(-3, 3, (4, 6, 1))], -1)
    assert_same_run(frames(loaded, "numpy", pose), frames(loaded, "compiled", pose))


def circle_team(n: int) -> str:
    """n robots near their slots on a circle of 5 m about a slow target, 0.8 m apart."""
    turn = 2 * np.pi / n
    rows = "\n".join(f"  - {{id: r{k + 1}, x: {5.2 * np.cos(turn * k):.4f}, "
                     f"y: {4.9 * np.sin(turn * k):.4f}, theta: {turn * k:.4f}}}"
                     for k in range(n))
    return (f"name: circle-{n}\nrobots:\n{rows}\ngraph: {{topology: ring}}\n"
            "target:\n  trajectory: {x: 0.2*t, y: 0}\n  links: {r1: 1.0}\n"
            "mission: {radius: 5, angular_velocity: 1.0, spacing: even}\n"
            "control: {h: {kind: tanh, gain: 0.2}}\n"
            "simulation: {duration: 2, dt: 0.001}\n")


@needs_numba
@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_bodies_and_collisions_agree_on_the_neighbour_lists(monkeypatch, parallel):
    # 40 robots: the compiled engine measures them through neighbour lists (more than
    # proximity.ALL_PAIRS_UP_TO), on every core or on one; bodies 0.4 m wide touch.
    monkeypatch.setattr(engine.compiled, "PARALLEL_FROM", 1 if parallel else 10**9)
    loaded = scenario.load_bytes(circle_team(40).encode(), "circle.yaml",
                                 ["team.radius=0.4", "simulation.duration=0.6"])
    rng = np.random.default_rng(8)
    nudge = np.concatenate([rng.uniform(-0.2, 0.2, (2, 40, 2)), np.zeros((2, 40, 1))], -1)
    pose = engine.initial_state(loaded.problem, 2) + nudge
    a = frames(loaded, "numpy", pose)
    assert_same_run(a, frames(loaded, "compiled", pose))
    assert (a[0].contacts > 0).all()
    assert {e.member for e in a[0].events if e.message.startswith("collision ")} == {0, 1}


def assert_identical(a: tuple[engine.Result, list[engine.Frame]],
                     b: tuple[engine.Result, list[engine.Frame]]) -> None:
    """Two runs the same to the bit: every field of every frame and of the result."""
    (ra, fa), (rb, fb) = a, b
    assert len(fa) == len(fb) > 0
    for x, y in zip(fa, fb, strict=True):
        for name in engine.Frame.__dataclass_fields__:
            u, v = getattr(x, name), getattr(y, name)
            assert (u is None) == (v is None), name
            if u is not None:
                assert np.array_equal(np.asarray(u), np.asarray(v), equal_nan=True), (
                    f"frame at step {x.step}: {name}")
    for name in engine.Result.__dataclass_fields__:
        if name == "compile_time":
            continue
        u, v = getattr(ra, name), getattr(rb, name)
        if isinstance(u, np.ndarray) or isinstance(v, np.ndarray):
            assert np.array_equal(u, v, equal_nan=True), name
        else:
            assert u == v, name


#: A team of 600 in a square metre: no neighbour lists, a fresh index searched every step.
PACKED = ("name: packed\nrobots: {count: 600, seed: 3, box: [-0.5, 0.5, -0.5, 0.5]}\n"
          "graph: {topology: ring}\ntarget:\n  trajectory: {x: 0.5*t, y: 0}\n"
          "  links: {r1: 1.0}\nmission: {radius: 6, angular_velocity: 0.5, spacing: even}\n"
          "control: {h: {kind: tanh, gain: 0.2}}\nsimulation: {duration: 0.05, dt: 0.001}\n")


# slow on a fresh machine: both variants compile here unless the session's background
# compiles (conftest.py) have them already (numba, 34 s and 48 s idle).
@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("case", ["case-4", "saturation", "dropout", "noise", "lossy-links",
                                  "circle-40", "packed-600", "continuous"])
def test_both_kernel_variants_give_the_same_run_to_the_bit(case):
    # A run whose variant is not compiled yet takes the other one (run._stand_in), and
    # promises the same run, byte for byte in its log: all pairs (case-4), limits, failures
    # with bodies, pose noise, neighbour lists with contacts over a batch of 2, and the
    # search without lists.
    pose = None
    if case == "circle-40":
        loaded = scenario.load_bytes(circle_team(40).encode(), "circle.yaml",
                                     ["team.radius=0.4", "simulation.duration=0.6"])
        rng = np.random.default_rng(8)
        pose = engine.initial_state(loaded.problem, 2) + np.concatenate(
            [rng.uniform(-0.2, 0.2, (2, 40, 2)), np.zeros((2, 40, 1))], -1)
    elif case == "packed-600":
        loaded = scenario.load_bytes(PACKED.encode(), "packed.yaml", ["team.radius=0.002"])
    elif case == "case-4":
        loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=1",
                                                       "criteria.after=0.5"])
    elif case == "continuous":  # lifted bearings, a failure's new slots, late messages
        path, overrides = PLAIN_CASES["continuous"]
        loaded = scenario.load(path, overrides)
    else:
        # 1.5 s: limits bind in the first instants, the failure is at 1 s, and noise and
        # lost messages are drawn every step (5 s until 2026-12-18: the every-core variant's
        # threads meet twice a step, slow for a small team).
        extra = {"dropout": ["failures.0.at=1"]}
        loaded = scenario.load(ROOT / "scenarios" / "robustness" / f"{case}.yaml",
                               ["simulation.duration=1.5", "criteria.after=1",
                                "team.radius=0.3", *extra.get(case, [])])
    assert engine.choose_engine(loaded.problem) == "compiled"
    if jit.threads() < 2:
        pytest.skip("one thread: the every-core variant runs one slice, as the one-core one")
    runs = []
    for variant in compiled.VARIANTS:
        out: list[engine.Frame] = []
        result = engine.simulate(loaded.problem, pose, engine="compiled", variant=variant,
                                 on_frame=lambda frame, out=out: out.append(
                                     frame.copy(len(frame.pose))))
        runs.append((result, out))
    assert_identical(*runs)
    if case == "circle-40":
        assert (runs[0][0].contacts > 0).all()


@needs_numba
def test_every_core_members_of_a_batch_search_their_own_index():
    # Until 2026-12-18 the every-core variant sorted a member's index for a step without
    # lists (Search.defer, beside the law) with the radii D_j + r_j of the member built last
    # (the scratch Search.drift): in a batch of two, member 0's closest approaches came out
    # up to 0.13 m short. 40 robots near a circle of 30 m, winding 1 and 2 (found by review).
    if jit.threads() < 2:
        pytest.skip("one thread: the every-core variant runs one slice, as the one-core one")
    n = 40
    links = "{" + ", ".join(f"r{i}: 1" for i in range(1, n + 1, 7)) + "}"
    loaded = scenario.load(ROOT / "scenarios" / "examples" / "random-team.yaml", [
        f"robots={{count: {n}, seed: 4, box: [-60, 60, -60, 60]}}", "graph={topology: ring}",
        "simulation.duration=0.2", "criteria.after=0.1", "mission.radius=30",
        f"target.links={links}"], allow_assumption_violations=True)
    rng = np.random.default_rng(1)
    pose = np.empty((2, n, 3))
    for b in range(2):
        phi = -2 * np.pi * (1 + b) * np.arange(n) / n + 0.02 * rng.standard_normal(n)
        pose[b] = np.stack([30 * np.cos(phi), 30 * np.sin(phi), phi + np.pi / 2], -1)
    runs = []
    for variant in compiled.VARIANTS:
        out: list[engine.Frame] = []
        result = engine.simulate(loaded.problem, pose, engine="compiled", variant=variant,
                                 seeds=[0, 1], on_frame=lambda f, out=out: out.append(
                                     f.copy(len(f.pose))))
        runs.append((result, out))
    assert_identical(*runs)


@needs_numba
@pytest.mark.parametrize("case", ["case-4", "circle-40"])
def test_without_the_separation_measure_the_run_is_the_same_but_unmeasured(monkeypatch, case):
    # bench/run.py times the engine with and without the measure (issue 17's 10 %), so the
    # switch must take the measure away and nothing else.
    loaded = (scenario.load(PAPER / "case-4.yaml", ["simulation.duration=1", "criteria.after=0.5"])
              if case == "case-4" else
              scenario.load_bytes(circle_team(40).encode(), "circle.yaml",
                                  ["team.radius=0.4", "simulation.duration=0.6"]))
    measured = frames(loaded, "compiled")
    real = compiled.kernel_params
    monkeypatch.setattr(compiled, "kernel_params",
                        lambda problem: real(problem)._replace(separation=False))
    bare = frames(loaded, "compiled")
    for x, y in zip(measured[1], bare[1], strict=True):
        for name in ("pose", "v", "w", "estimate", "velocity_estimate"):
            assert np.array_equal(getattr(x, name), getattr(y, name)), name
        assert (y.min_gap == np.inf).all() and (x.min_gap < np.inf).all()
    assert (bare[0].closest_approach == np.inf).all() and (bare[0].contacts == 0).all()
    assert (measured[0].closest_approach < np.inf).all()
    if case == "circle-40":
        assert measured[0].contacts[0] > 0


def test_a_variant_is_one_of_the_two_and_each_has_its_speed():
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.01",
                                                   "criteria.after=0"])
    with pytest.raises(ValueError, match="unknown variant 'two-core'; choose one of one-core"):
        engine.simulate(loaded.problem, engine="numpy", variant="two-core")
    from escortctl.engine import warm

    assert set(warm.KERNEL_STEP) == set(warm.KERNEL_ROBOT_STEP) == set(compiled.VARIANTS)


@needs_numba
def test_with_numbas_compiler_off_the_run_takes_numpy_and_compiled_says_why(tmp_path):
    # NUMBA_DISABLE_JIT=1, as one sets it to debug numba code: escortctl runs on numpy, and
    # --engine compiled is refused in one line (it raised AttributeError from jit.njit).
    quiet = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    command = [sys.executable, "-m", "escortctl", "run", str(PAPER / "case-1.yaml"),
               "--set", "simulation.duration=0.5", "--set", "criteria.after=0.2"]
    auto = subprocess.run([*command, "-o", str(tmp_path / "a.mcap")], env=quiet,
                          capture_output=True, text=True, timeout=120)
    assert auto.returncode == 0 and "numpy engine" in auto.stdout, auto.stderr
    # So too on a machine where nothing is compiled yet, background compiles on: until
    # 2026-12-18 such a first run took the kernel as plain Python, said it was not compiled
    # "yet", and started a background compile that could not compile anything.
    fresh = {**quiet, "NUMBA_CACHE_DIR": str(tmp_path / "empty"),
             "ESCORTCTL_BACKGROUND_COMPILE": "1"}
    first = subprocess.run([*command, "-o", str(tmp_path / "f.mcap")], env=fresh,
                           capture_output=True, text=True, timeout=120)
    assert first.returncode == 0 and "numpy engine" in first.stdout, first.stderr
    assert "plain Python" not in first.stdout + first.stderr
    assert "background" not in first.stderr, first.stderr
    assert not list((tmp_path / "empty").rglob("*.pid")), "a background compile was started"
    refused = subprocess.run([*command, "-o", str(tmp_path / "b.mcap"), "--engine", "compiled"],
                             env=quiet, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert refused.stderr.strip().endswith(
        "numba's compiler is off here (NUMBA_DISABLE_JIT is set)"), refused.stderr
    assert not (tmp_path / "b.mcap").exists()


@needs_numba
def test_the_compiled_engine_reports_a_nonfinite_state_like_numpy(tmp_path):
    loaded = scenario.load(PAPER / "case-4.yaml", ["control.k1=1e300"])
    a, b = frames(loaded, "numpy"), frames(loaded, "compiled")
    assert a[0].status == b[0].status == "failed"
    assert_same_run(a, b)
    report = runner.run(loaded, tmp_path / "nan.mcap", engine="compiled")
    assert report.engine == "compiled"
    assert "non-finite linear velocity v of robot r1" in report.reason


@needs_numba
def test_a_nonfinite_state_mid_run_stops_at_the_same_step():
    # A target that runs away exponentially: v_i overflows near t = 2.9 s.
    loaded = scenario.load(PAPER / "case-4.yaml", [*SHORT, "target.trajectory.x=exp(120*t)"],
                             allow_assumption_violations=True)
    a, b = frames(loaded, "numpy"), frames(loaded, "compiled")
    assert a[0].status == "failed" and 2000 < a[0].steps < 5000
    # The same step and reason. (Not the same frames: with accelerations growing 120-fold a
    # second, the differentiator amplifies last-bit differences to 1e-4 within 0.06 s.)
    assert (a[0].steps, a[0].reason) == (b[0].steps, b[0].reason)
    assert len(a[1]) == len(b[1])


def test_unknown_engine_names_are_refused():
    loaded = scenario.load(PAPER / "case-4.yaml", SHORT)
    with pytest.raises(ValueError, match="unknown engine 'fortran'"):
        engine.choose_engine(loaded.problem, "fortran")


def test_the_engines_come_from_the_registry():
    assert engine.ENGINES == ("auto", "numpy", "compiled")
    assert set(engine.REGISTRY) == set(engine.ENGINES[1:])
    loaded = scenario.load(PAPER / "case-4.yaml", SHORT)
    assert engine.choose_engine(loaded.problem, "numpy") == "numpy"
    assert engine.unavailable(loaded.problem, "numpy") == ""


def test_choosing_an_engine_builds_no_estimator(monkeypatch):
    # The choice is asked by the CLI, the runner and simulate(): it must stay cheap, also for
    # failures, which it replays on the graph alone.
    def build(*args: object, **kwargs: object) -> None:
        raise AssertionError("choose_engine built an estimator")

    monkeypatch.setattr(Estimator, "build", build)
    dropout = scenario.load(ROOT / "scenarios" / "robustness" / "dropout.yaml").problem
    assert dropout.imperfections.failures
    assert engine.choose_engine(dropout) == ("compiled" if kernel.NUMBA else "numpy")
    # The only robot linked to the target fails: the rest of the team is left unlinked.
    cut = scenario.load(ROOT / "scenarios" / "robustness" / "dropout.yaml",
                        ["failures.0.robot=r1"]).problem
    assert "no link to the target" in engine.unavailable(cut, "compiled")
    assert engine.choose_engine(cut) == "numpy"


def test_without_numba_auto_runs_numpy_and_compiled_says_why():
    script = (
        "import sys\nsys.modules['numba'] = None\n"
        "from escortctl import engine, scenario\n"
        f"problem = scenario.load({str(PAPER / 'case-4.yaml')!r}, "
        "['simulation.duration=0.2', 'criteria.after=0.1']).problem\n"
        "print(engine.choose_engine(problem), engine.simulate(problem).status)\n"
        "try:\n    engine.choose_engine(problem, 'compiled')\n"
        "except engine.EngineUnavailableError as exc:\n    print(exc)\n")
    assert python_output(script).splitlines() == [
        "numpy completed",
        "the compiled engine cannot run this scenario: numba is not installed "
        "(pip install 'escortctl[fast]')"]


@needs_numba
def test_a_second_process_loads_the_compiled_kernel_from_the_cache():
    script = (
        "from escortctl import engine\nfrom escortctl.engine import kernel\n"
        "from escortctl import scenario\n"
        f"loaded = scenario.load({str(PAPER / 'case-4.yaml')!r}, "
        "['simulation.duration=0.1', 'criteria.after=0.05'])\n"
        "engine.simulate(loaded.problem, engine='compiled')\n"
        "stats = kernel.chunk_serial.stats\n"
        "print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))\n")
    for _ in range(2):  # the first may compile (a fresh machine); the second must not
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    hits, misses = done.stdout.split()
    # ... and a new process knows, before it runs, that it need not compile.
    probe = ("from escortctl import scenario\nfrom escortctl.engine import compiled\n"
             f"loaded = scenario.load({str(PAPER / 'case-4.yaml')!r})\n"
             "print(compiled.needs_compiling(loaded.problem))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.stdout.strip() == "False", done.stdout + done.stderr
    assert misses == "0" and int(hits) >= 1, done.stdout


def test_loading_the_kernel_imports_no_scipy_linalg_and_leaves_it_importable():
    script = (
        "import sys\nfrom escortctl import engine, scenario\n"
        f"loaded = scenario.load({str(PAPER / 'case-4.yaml')!r}, "
        "['simulation.duration=0.1', 'criteria.after=0.05'])\n"
        "engine.simulate(loaded.problem, engine='compiled')\n"
        "print('scipy.linalg' in sys.modules)\n"
        "import scipy.linalg\nprint(scipy.linalg.solve([[2.0]], [4.0])[0])\n")
    assert python_output(script).split() == ["False", "2.0"]
    # Where scipy.linalg is already imported, the block leaves it be.
    import scipy.linalg

    with jit._without_scipy_linalg():
        assert sys.modules["scipy.linalg"] is scipy.linalg
    assert sys.modules["scipy.linalg"] is scipy.linalg


def test_a_cached_kernel_loads_without_numbas_refresh():
    # numba's refresh imports its typed containers (numba.typed.typeddict among them); a
    # load from the cache does without, and a function compiled afterwards in the same
    # process gets them all the same (numba's compiler refreshes itself).
    script = (
        "import sys\nfrom escortctl import engine, scenario\n"
        "from escortctl.engine import kernel\n"
        f"loaded = scenario.load({str(PAPER / 'case-4.yaml')!r}, "
        "['simulation.duration=0.1', 'criteria.after=0.05'])\n"
        "result = engine.simulate(loaded.problem, engine='compiled')\n"
        "stats = kernel.chunk_serial.stats\n"
        "print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()),\n"
        "      'numba.typed.typeddict' in sys.modules)\n"
        "import numba\n"
        "@numba.njit\n"
        "def doubled(n):\n"
        "    table = {}\n"
        "    for i in range(n):\n"
        "        table[i] = 2.0 * i\n"
        "    total = 0.0\n"
        "    for value in table.values():\n"
        "        total += value\n"
        "    return total\n"
        "print(doubled(4), 'numba.typed.typeddict' in sys.modules)\n"
        "print(repr([*result.peak_speed[0].tolist(), *result.closest_approach[0].tolist()]))\n")
    printed = python_output(script).splitlines()
    if printed[0].split()[1] != "0":  # it compiled (a fresh machine): the next must load
        printed = python_output(script).splitlines()
    # (a numba later than the one whose load_overload was read loads as numba does)
    assert printed[0].split() == ["1", "0", str(not jit.loads_lightly())], printed
    assert printed[1].split() == ["12.0", "True"], printed
    loaded = scenario.load(PAPER / "case-4.yaml",
                           ["simulation.duration=0.1", "criteria.after=0.05"])
    here = engine.simulate(loaded.problem, engine="compiled")
    assert printed[2] == repr([*here.peak_speed[0].tolist(), *here.closest_approach[0].tolist()])


@pytest.mark.skipif(not jit.NUMBA, reason="numba is not installed")
def test_a_later_numba_loads_as_numba_does(monkeypatch):
    def twice(x):
        return 2.0 * x

    monkeypatch.setattr(jit, "LIGHT_LOAD_UP_TO", (0, 99))
    light = jit.njit(cache=True)(twice)
    assert "load_overload" in vars(light._cache)  # (the instance's own: the light load)
    monkeypatch.setattr(jit, "LIGHT_LOAD_UP_TO", (0, 1))
    stock = jit.njit(cache=True)(twice)
    assert "load_overload" not in vars(stock._cache)


def test_cli_engine_option(tmp_path):
    # The one case the kernel leaves to numpy: a failure that unlinks part of the team.
    done = cli("run", "-q", str(PAPER / "case-4.yaml"), "--set", "failures=[{robot: r1, at: 1}]",
               "--engine", "compiled", "-o", str(tmp_path / "x.mcap"))
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert ("the compiled engine cannot run this scenario: after a failure part of the team "
            "has no link to the target") in done.stderr
    assert not (tmp_path / "x.mcap").exists()
    done = cli("run", "-q", str(PAPER / "case-4.yaml"), "--set", "simulation.duration=1",
               "--set", "criteria.after=0.5", "--engine", "numpy", "-o", str(tmp_path / "y.mcap"))
    assert "numpy engine" in done.stdout, done.stdout + done.stderr


@needs_numba
def test_the_compiled_code_is_cached_under_a_digest_of_every_file_compiled_into_it():
    # numba keys a cache on the defining file alone; the kernel freezes in proximity.py's code
    # (say), so an edit there with kernel.py unchanged must not load the old machine code.
    import numba

    folder = jit.cache_directory(numba.config.CACHE_DIR)
    assert folder is not None and folder.name == jit.sources_digest()[:16]
    for function in (kernel.chunk_serial, kernel.chunk_parallel, proximity.build, tally.fold):
        assert Path(function._cache._cache_path).is_relative_to(folder)
    elsewhere = tempfile.mkdtemp(prefix="escortctl-numba-")
    assert jit.cache_directory(elsewhere).is_relative_to(elsewhere)  # NUMBA_CACHE_DIR


def test_a_cache_folder_that_cannot_be_written_falls_back_to_the_temporary_one(tmp_path,
                                                                             monkeypatch):
    # numba, finding no writable folder of escortctl's, cached beside the sources, keyed on
    # each function's own file alone: an edit of a file the kernel calls then loaded stale
    # code, and every small team's run said the engine was not compiled yet.
    from escortctl.engine import digest, warm

    (tmp_path / "a-file").write_text("")
    under_a_file = str(tmp_path / "a-file" / "cache")  # cannot be made, even by root
    system = tmp_path / "tmp"
    system.mkdir()
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(system))
    digest._own_temporary_folder.cache_clear()
    monkeypatch.setattr(digest, "_own_temporary_folder", functools.cache(
        digest._own_temporary_folder.__wrapped__))
    spare = digest.cache_directory(under_a_file)
    assert spare is not None and spare.is_relative_to(system)
    assert spare.name == digest.sources_digest()[:16]
    if hasattr(os, "getuid"):  # made private to this user
        assert spare.parent.parent.name == f"escortctl-{os.getuid()}"
        assert os.lstat(spare.parent.parent).st_mode & 0o777 == 0o700
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("ESCORTCTL_CACHE", "")  # no cache of escortctl's at all
    assert digest.cache_directory() == spare
    # One that others may write is not taken (another user could plant machine code: numba
    # unpickles its cache), nor a link.
    if hasattr(os, "getuid"):
        for planted in ("open", "linked"):
            digest._own_temporary_folder.cache_clear()
            other = tmp_path / planted
            other.mkdir()
            monkeypatch.setattr(tempfile, "gettempdir", lambda other=other: str(other))
            if planted == "open":
                (other / f"escortctl-{os.getuid()}").mkdir(mode=0o777)
                os.chmod(other / f"escortctl-{os.getuid()}", 0o777)
            else:
                (other / f"escortctl-{os.getuid()}").symlink_to(system / f"escortctl-{os.getuid()}")
            assert digest.cache_directory() is None, planted
    # Neither: not cached (jit.njit compiles with cache=False), and no background compile.
    digest._own_temporary_folder.cache_clear()
    monkeypatch.setattr(tempfile, "gettempdir", lambda: under_a_file)
    assert digest.cache_directory() is None
    assert not warm.start("anywhere")
    # A short run then takes numpy, saying why, and a compile says it keeps nothing.
    from escortctl.engine import compiled

    told: list[str] = []
    case4 = scenario.load(PAPER / "case-4.yaml").problem
    assert runner._in_background(case4, "", told.append)
    assert "cannot be kept on this machine" in told[-1] and "numpy engine" in told[-1]
    assert "no cache folder can be written" in runner._compiling(case4, "")
    assert compiled.cache_folder(case4) != ""  # (this process's kernel, cached before)


def test_the_digest_changes_with_numbas_version(tmp_path, monkeypatch):
    # A numba upgrade left the folder as it was: its entries would not load (numba checks its
    # version), so a first run compiled for 40 s in the foreground without a word.
    from escortctl.engine import digest

    stamp = digest.numba_stamp()
    if importlib.util.find_spec("numba") is not None:
        assert b"version" in stamp
    before = digest.sources_digest()
    digest.sources_digest.cache_clear()
    monkeypatch.setattr(digest, "numba_stamp", lambda: stamp + b"another numba")
    try:
        assert digest.sources_digest() != before
    finally:
        digest.sources_digest.cache_clear()
    monkeypatch.undo()
    assert digest.sources_digest() == before


def test_a_first_run_is_told_the_engine_compiles_and_its_rate_counts_the_simulation(
        monkeypatch, tmp_path):
    from types import SimpleNamespace

    from escortctl.engine import compiled
    from escortctl.reports.summary import run_lines

    never_compiled = SimpleNamespace(signatures=[], _cache=SimpleNamespace(
        _cache_file=SimpleNamespace(_index_path=str(tmp_path / "none.nbi")),
        _cache_path=str(tmp_path)))
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.2",
                                                   "criteria.after=0.1"])
    monkeypatch.setattr(compiled, "variant", lambda n, chosen=None: never_compiled)
    assert compiled.needs_compiling(loaded.problem)
    told: list[str] = []
    report = runner.run(loaded, None, engine="numpy", on_notice=told.append)
    assert told == []  # the numpy engine compiles nothing
    monkeypatch.setattr(runner, "choose_engine", lambda problem, engine: "compiled")
    monkeypatch.setattr(runner, "simulate", lambda problem, **kw: engine.simulate(
        problem, **{**kw, "engine": "numpy"}))
    runner.run(loaded, None, on_notice=told.append)
    assert len(told) == 1 and "compiling the engine" in told[0] and str(tmp_path) in told[0]
    import dataclasses

    slow = dataclasses.replace(report, wall_time=10.0, compile_time=9.0)
    assert slow.steps_per_second == pytest.approx(report.steps / 1.0)
    assert "(9.0 s of it compiling the engine, once)" in run_lines(slow)[-1].text
    assert run_lines(report)[-1].text.endswith("robot-steps/s, numpy engine)")
    stood = dataclasses.replace(report, engine="compiled", stand_in="one-core")
    assert run_lines(stood)[-1].text.endswith(
        "robot-steps/s, compiled engine, its one-core variant standing in)")


@needs_numba
def test_a_compiled_run_reports_its_compile_time_apart():
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.1",
                                                   "criteria.after=0.05"])
    result = engine.simulate(loaded.problem, engine="compiled")
    assert result.compile_time >= 0.0
    from escortctl.engine import compiled

    assert not compiled.needs_compiling(loaded.problem)  # compiled (or loaded) by now


def test_a_first_run_after_an_install_decides_without_numba(monkeypatch, tmp_path):
    # An empty cache folder: the kernel was never compiled here. The run takes numpy and
    # starts the background compile without choose_engine or needs_compiling, which import
    # numba (0.3 s this run does not need).
    from escortctl.engine import compiled, digest, warm

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "1")
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.05",
                                                   "criteria.after=0"])
    assert compiled.not_compiled_yet(loaded.problem) == (
        importlib.util.find_spec("numba") is not None)
    unlinked = scenario.load(PAPER / "case-4.yaml", ["failures=[{robot: r1, at: 1}]"]).problem
    assert not compiled.not_compiled_yet(unlinked)  # numpy anyway: nothing to compile for it
    if not compiled.not_compiled_yet(loaded.problem):
        return

    def numba_needed(*args: object) -> None:
        raise AssertionError("the first run imported the kernel")

    monkeypatch.setattr(runner, "choose_engine", numba_needed)
    monkeypatch.setattr(compiled, "needs_compiling", numba_needed)
    started: list[str] = []
    monkeypatch.setattr(warm, "start", lambda folder, every_core=False: started.append(
        (folder, every_core)) or True)
    told: list[str] = []
    report = runner.run(loaded, None, on_notice=told.append, compile_in_background=True)
    assert report.engine == "numpy" and started == [(str(digest.cache_directory()), False)]
    assert "builds in the background" in told[0]
    assert warm.lock_path("elsewhere").parent == digest.cache_directory()  # one lock
    # While the first compile goes on, the functions the kernel calls are saved first, and
    # the other variant may be: this variant is still surely not compiled.
    # (numba's subfolder for this copy's engine/: another install's, sharing the cache, has
    # its own, whose entries do not count: that first run took numpy, not the plain kernel)
    elsewhere = digest.cache_directory() / digest.numba_folder("/another/install/engine")
    elsewhere.mkdir(parents=True)
    (elsewhere / "kernel.chunk_serial-1.py311.nbi").write_bytes(b"")
    engine_folder = os.path.dirname(compiled.__file__)
    folder = digest.cache_directory() / digest.numba_folder(engine_folder)
    folder.mkdir(parents=True)
    for name in ("cells.index-162.py311.nbi", "passes.move-173.py311.nbi",
                 "kernel._restore-265.py311.nbi", "kernel._chunk-61.py311.nbi"):
        (folder / name).write_bytes(b"")
    assert compiled.not_compiled_yet(loaded.problem)
    (folder / "kernel.chunk_serial-1.py311.nbi").write_bytes(b"")
    assert not compiled.not_compiled_yet(loaded.problem)  # perhaps compiled: ask numba
    # A large team: the one-core variant, compiled, stands in for the every-core one.
    (folder / "kernel._chunk-61.py311.nbi").unlink()
    assert not compiled.not_compiled_yet(bench_ring(compiled.PARALLEL_FROM, 0.01))
    (folder / "kernel.chunk_serial-1.py311.nbi").unlink()
    assert compiled.not_compiled_yet(bench_ring(compiled.PARALLEL_FROM, 0.01))
    # The names it looks for are numba's for the two variants, in numba's subfolder.
    for n in (3, compiled.PARALLEL_FROM):
        entry = compiled.ENTRY_NAMES[compiled.variant_name(n)]
        index = Path(jit.index_path(compiled.variant(n)))
        assert fnmatch.fnmatch(index.name, f"kernel.{entry}-*.nbi")
        assert index.parent.name == digest.numba_folder(engine_folder)


#: Small teams the kernel runs as plain Python on a first run (escortctl.engine.plain): the
#: law, limits, bodies and contacts, pose and target noise, a failure, and runs that end
#: non-finite at once and mid-run. (None of them makes plain Python raise where compiled code
#: carries NaN on: test_a_plain_stretch_that_raises_ends_before_the_step_that_raises checks
#: that path.)
PLAIN_CASES = {
    "case-4": (PAPER / "case-4.yaml", ["simulation.duration=1", "criteria.after=0.5"]),
    "saturation": (ROOT / "scenarios" / "robustness" / "saturation.yaml",
                   ["simulation.duration=1", "criteria.after=0.5"]),
    "bodies": (ROOT / "scenarios" / "examples" / "star-bodies.yaml",
               ["simulation.duration=1", "criteria.after=0.5", "team.radius=0.9"]),
    "pose-noise": (ROOT / "scenarios" / "robustness" / "noise.yaml",
                   ["simulation.duration=1", "criteria.after=0.5",
                    "disturbances.target_noise=0"]),
    "dropout": (ROOT / "scenarios" / "robustness" / "dropout.yaml",
                ["simulation.duration=1", "criteria.after=0.5", "failures.0.at=0.5"]),
    "target-noise": (ROOT / "scenarios" / "robustness" / "noise.yaml",
                     ["simulation.duration=1", "criteria.after=0.5"]),
    "lossy-links": (ROOT / "scenarios" / "robustness" / "lossy-links.yaml",
                    ["simulation.duration=1", "criteria.after=0.5",
                     "disturbances.target_noise=0.05", "failures=[{robot: r3, at: 0.5}]"]),
    "continuous": (ROOT / "scenarios" / "robustness" / "dropout.yaml",
                   ["simulation.duration=1", "criteria.after=0.5", "failures.0.at=0.5",
                    "graph.topology=ring", "control.bearings=continuous",
                    "disturbances={seed: 2, packet_loss: 0.1, delay: 0.01}"]),
    "k1": (PAPER / "case-4.yaml", ["control.k1=1e300"]),
    "runaway": (PAPER / "case-4.yaml", ["simulation.duration=3.2", "criteria.after=1",
                                        "target.trajectory.x=exp(120*t)"]),
}


def plain_runs() -> dict[str, np.ndarray]:
    """Every frame's and the result's arrays of :data:`PLAIN_CASES` on the compiled engine
    (compiled, or as plain Python in a process that asked for it), by "case.field"."""
    out: dict[str, np.ndarray] = {}
    for name, (path, overrides) in PLAIN_CASES.items():
        loaded = scenario.load(path, overrides, allow_assumption_violations=True)
        result, frames_ = frames(loaded, "compiled")
        for field in ("pose", "v", "w", "estimate", "velocity_estimate", "min_gap",
                      "min_gap_pair", "active"):
            out[f"{name}.{field}"] = np.array([getattr(f, field) for f in frames_])
        for field in ("peak_speed", "peak_turn_rate", "min_gap", "min_gap_time",
                      "closest_approach", "contacts", "saturated_steps"):
            out[f"{name}.result.{field}"] = np.asarray(getattr(result, field))
        out[f"{name}.ending"] = np.array(
            [result.status, result.reason, str(result.steps),
             repr([(e.t, e.level, e.message) for e in result.events])])
    out["diagnosis.offsets"] = diagnosis_offsets()
    return out


def diagnosis_offsets() -> np.ndarray:
    """The offsets psi_i - s_i the driver gives its diagnosis (compiled._diagnose) of a
    continuous run whose second member starts with an infinite heading: plain Python raises
    at its cosine, compiled code carries it on, and both must hand over step 0's. (Until
    2026-12-18 the plain kernel's ended a row short: an uninitialised one at step 0.)"""
    loaded = scenario.load(ROOT / "scenarios" / "examples" / "random-team.yaml", [
        "robots={count: 5, seed: 4, box: [-6, 6, -6, 6]}", "graph={topology: ring}",
        "control.bearings=continuous", "simulation.duration=0.1", "criteria.after=0.05",
        "target.links={r1: 1}"], allow_assumption_violations=True)
    seen: dict[str, np.ndarray] = {}
    original = compiled._diagnose

    def spy(*args: Any, offsets: np.ndarray | None = None) -> None:
        assert offsets is not None
        seen["offsets"] = offsets.copy()
        original(*args, offsets=offsets)

    pose = engine.initial_state(loaded.problem, 2)
    pose[1, 2, 2] = np.inf
    compiled._diagnose = spy
    try:
        result = engine.simulate(loaded.problem, pose, engine="compiled")
    finally:
        compiled._diagnose = original
    assert result.reason.startswith("non-finite heading of robot r3 at t = 0 s"), result.reason
    return seen["offsets"]


# slow: seven small runs as plain Python, in a process of their own.
@pytest.mark.slow
@needs_numba
def test_the_kernel_as_plain_python_gives_the_compiled_run_to_the_bit(tmp_path):
    script = ("from escortctl.engine import plain\nassert plain.ask()\n"
              "import sys\nimport numpy as np\nfrom tests.test_kernel import plain_runs\n"
              "np.savez(sys.argv[1], **plain_runs())\n"
              "from escortctl import engine\nfrom escortctl.engine import jit, warm\n"
              "wide = warm._ring(12).problem\n"  # (check's next scenario, in that process)
              "print(jit.PLAIN, 'numba' in sys.modules, engine.choose_engine(wide))\n")
    done = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", script,
                           str(tmp_path / "plain.npz")], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    # Plain, numba never imported, and a larger team in that process takes numpy.
    assert done.stdout.split() == ["True", "False", "numpy"]
    ours, theirs = plain_runs(), np.load(tmp_path / "plain.npz")
    assert sorted(theirs.files) == sorted(ours)
    for key, value in ours.items():
        np.testing.assert_array_equal(theirs[key], value, err_msg=key)
    assert ours["k1.ending"][0] == ours["runaway.ending"][0] == "failed"
    assert 2000 < int(ours["runaway.ending"][2]) < 3200  # mid-run, past a stretch's start
    assert int(ours["bodies.result.contacts"][0]) > 0
    assert ours["diagnosis.offsets"][0, 0] == 0.0  # r1, the root: its slot is its bearing


def test_a_plain_stretch_that_raises_ends_before_the_step_that_raises():
    # A stand-in for the kernel's stretch: each step adds 1 to every array it updates in
    # place; step 7 raises, as plain Python does where compiled code carries NaN on. The
    # stretch from step 3 ends at 7 with the state of step 7 (four steps, once each), as the
    # compiled kernel returns the step whose state is not finite.
    fault: dict[str, Any] = {"calls": 0, "interrupt_at_call": 0}

    def stretch(start, stop, state, target, wiring, params, totals, frames, bodies_, links,
                cores):
        fault["calls"] += 1
        for step in range(start, stop):
            if fault["calls"] == fault["interrupt_at_call"] and step == start + 1:
                raise KeyboardInterrupt
            if step == fault["step"]:
                raise fault["error"]("math domain error")
            for array in (*state[:4], state.lifted, *totals, *bodies_, *links[8:15]):
                array += 1.0
        return stop

    state = contract.State(*(np.zeros((1, 3, 2)) for _ in range(7)))
    totals, bodies_ = (np.zeros(3), np.zeros((1, 3))), (np.zeros(2), np.zeros((1, 2)))
    # (a contract.Network's place: what the lossy links keep over the run, [8:15], too)
    links = (*([None] * 8), *(np.zeros((1, 4)) for _ in range(7)), None, None)
    arguments = (state, None, None, None, totals, None, bodies_, links, None)
    everything = (*state[:4], state.lifted, *totals, *bodies_, *links[8:15])
    for failing, error, ends, added in ((7, ValueError, 7, 4.0), (3, OverflowError, 3, 0.0),
                                        (99, ValueError, 12, 9.0)):
        fault.update(step=failing, error=error)
        for array in everything:
            array[...] = 0.0
        assert compiled._plain_stretch(stretch, 3, 12, arguments) == ends
        assert all((array == added).all() for array in everything), (failing, added)
    # Ctrl-C mid-stretch, in its first try or in the bisection's second: the state of the
    # stretch's start, and the interrupt goes on.
    for failing, error, call in ((6, KeyboardInterrupt, 0), (7, ValueError, 2)):
        fault.update(step=failing, error=error, calls=0, interrupt_at_call=call)
        for array in everything:
            array[...] = 0.0
        with pytest.raises(KeyboardInterrupt):
            compiled._plain_stretch(stretch, 3, 12, arguments)
        assert all((array == 0.0).all() for array in everything), call


@needs_numba
def test_a_small_teams_first_run_takes_the_kernel_as_plain_python(tmp_path):
    # An empty cache: the kernel was never compiled here. Case 4 runs its kernel as plain
    # Python in the run's process, which never imports numba (the background compile is
    # stubbed out here), and writes the very log the compiled engine writes.
    script = ("import sys\nfrom escortctl.engine import warm\n"
              "warm.start = lambda folder, every_core=False: True\n"
              "from escortctl.cli import app\ncode = 0\n"
              "try:\n    app(sys.argv[1:], prog_name='escortctl')\n"
              "except SystemExit as exc:\n    code = exc.code\n"
              "print('numba' in sys.modules, code)\n")
    overrides = ["--set", "simulation.duration=1", "--set", "criteria.after=0.5"]
    first = tmp_path / "first.mcap"
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty"),
                   "ESCORTCTL_BACKGROUND_COMPILE": "1"}
    done = subprocess.run([sys.executable, "-c", script, "run", str(PAPER / "case-4.yaml"),
                           "-o", str(first), *overrides], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env=environment)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.splitlines()[-1] == "False 0", done.stdout[-2000:]
    assert "this run takes its kernel as plain Python" in done.stderr
    assert "compiled engine, its kernel as plain Python (not compiled here yet)" in done.stdout
    later = tmp_path / "later.mcap"
    assert cli("run", PAPER / "case-4.yaml", "-o", later, "-q", *overrides).returncode == 0
    assert first.read_bytes() == later.read_bytes()


def test_a_short_first_run_takes_numpy_while_the_kernel_compiles_in_the_background(
        monkeypatch):
    from escortctl.engine import compiled, warm

    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "1")
    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: True)
    monkeypatch.setattr(compiled, "cache_folder", lambda problem: "/cache/here")
    started: list[tuple[str, bool]] = []
    monkeypatch.setattr(warm, "start", lambda folder, every_core=False: started.append(
        (folder, every_core)) or True)
    told: list[str] = []
    short = scenario.load(PAPER / "case-4.yaml").problem  # about 2 s on numpy
    assert runner.while_compiling(short, "auto", told.append, True, True) == ("numpy", None)
    assert started == [("/cache/here", False)] and "builds in the background" in told[-1]
    assert f"for the next runs (about {warm.compile_estimate(short):.0f} s, into /cache/here)" in (
        told[-1])
    # A large team's short run builds the variant it runs on: the every-core one (before,
    # it built the one-core variant, and every later run of the team took numpy again).
    wide = warm._ring(compiled.PARALLEL_FROM).problem
    assert compiled.every_core(wide.n) and not compiled.every_core(short.n)
    assert runner.while_compiling(wide, "auto", told.append, True, True) == ("numpy", None)
    assert started[-1] == ("/cache/here", True)
    assert warm.lock_path("/cache/here", True) != warm.lock_path("/cache/here")
    with monkeypatch.context() as patched:  # a 45 s run on numpy: quicker than its compile
        patched.setattr(warm, "numpy_seconds", lambda problem: 45.0)
        assert warm.numpy_is_quicker(wide) and not warm.numpy_is_quicker(short)
    started.clear()
    # Asked for by name, or too long for numpy: compiled, after saying it compiles.
    assert runner.while_compiling(short, "compiled", told.append, True, True) == (
        "compiled", None)
    long = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=600"]).problem
    assert not warm.numpy_is_quicker(long)
    assert runner.while_compiling(long, "auto", told.append, True, True) == ("compiled", None)
    assert "compiling the engine for this machine, once" in told[-1] and started == []
    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "0")  # CI: the engine asked for
    assert runner.while_compiling(short, "auto", told.append, True, True) == ("compiled", None)


def test_a_run_whose_variant_is_not_built_takes_the_other_while_it_builds(monkeypatch):
    # A user who ran case 4 (the one-core variant compiled) then a 1,000-robot ring waited
    # 26 s for it on numpy while the every-core variant compiled; the one-core one runs it
    # in about 5 s, the same run to the bit.
    from escortctl.engine import warm

    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "1")
    built = {"one-core"}
    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: (
        compiled.variant_name(problem.n, chosen) not in built))
    monkeypatch.setattr(compiled, "cache_folder", lambda problem: "/cache/here")
    started: list[tuple[str, bool]] = []
    monkeypatch.setattr(warm, "start", lambda folder, every_core=False: started.append(
        (folder, every_core)) or True)
    told: list[str] = []
    ring = bench_ring(1000, 20.0)
    assert warm.numpy_is_quicker(ring)  # else numpy, about 24 s
    assert compiled.stand_in(ring) == "one-core"
    for asked in ("auto", "compiled"):
        assert runner.while_compiling(ring, asked, told.append, True, True) == (
            "compiled", "one-core")
        assert started[-1] == ("/cache/here", True)  # the variant it needs, for the next runs
        assert told[-1].startswith("the compiled engine's every-core variant is not built on "
                                   "this machine yet: this run takes its one-core variant")
    # How long, as the other notices say it ("about 0 s" until 2026-12-18 for a short run).
    assert re.search(r"variant \(about [1-9][0-9]* s;", told[-1]), told[-1]
    short = bench_ring(1000, 0.2)
    runner.while_compiling(short, "auto", told.append, True, True)
    assert "variant (under a second;" in told[-1], told[-1]
    # Once the variant it needs is built, it runs on that one.
    built.add("every-core")
    assert compiled.stand_in(ring) is None
    assert runner.while_compiling(ring, "auto", told.append, True, True) == ("compiled", None)
    # Not the other way round (a small team on the every-core variant, whose threads meet
    # twice a step, beside the compile on the other core: 75 times slower), nor when neither
    # is built: numpy for a short run, as before.
    short = scenario.load(PAPER / "case-4.yaml").problem
    for cached in ({"every-core"}, set()):
        built.clear()
        built.update(cached)
        assert compiled.stand_in(short) is None and compiled.stand_in(ring) is None
        assert runner.while_compiling(short, "auto", told.append, True, True) == ("numpy", None)
        assert started[-1] == ("/cache/here", False)
    # So long a run that compiling the variant it needs first is quicker: that.
    built.add("one-core")
    days = bench_ring(1000, 3000.0)
    assert not warm.stand_in_is_quicker(days)
    assert runner.while_compiling(days, "auto", told.append, True, True) == ("compiled", None)
    assert "compiling the engine for this machine, once" in told[-1]
    # Not allowed (sweeps): the variant the team's size picks, compiled first; and so
    # without background compiles (CI, this test suite), whatever the caller allows.
    count = len(started)
    assert runner.while_compiling(ring, "auto", told.append, False, False) == ("compiled", None)
    assert len(started) == count
    assert runner.while_compiling(ring, "auto", told.append, False, True) == (
        "compiled", "one-core")
    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "0")
    assert runner.while_compiling(ring, "auto", told.append, True, True) == ("compiled", None)


@needs_numba
def test_the_python_api_stands_in_too_and_never_takes_numpy(monkeypatch, tmp_path, capsys):
    # ec.simulate compiles first rather than take numpy (two calls give the same numbers), so
    # a notebook's first large team waited for the every-core compile; the one-core variant
    # gives the same run to the bit at once.
    from escortctl.engine import warm

    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "1")
    built = {"one-core"}
    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: (
        compiled.variant_name(problem.n, chosen) not in built))
    started: list[bool] = []
    monkeypatch.setattr(warm, "start", lambda folder, every_core=False: started.append(
        every_core) or True)
    real, variants = runner.simulate, []
    monkeypatch.setattr(runner, "simulate", lambda problem, **options: variants.append(
        (options["engine"], options["variant"])) or real(problem, **options))
    path = tmp_path / "ring.yaml"
    path.write_text(bench_ring_text(compiled.PARALLEL_FROM, 0.05))
    import escortctl as ec

    made = ec.simulate(path)
    assert made.status == "completed" and made.engine == "compiled"
    assert variants == [("compiled", "one-core")] and started == [True]
    assert "its one-core variant" in capsys.readouterr().err
    real_engine, batched = engine.simulate, []
    monkeypatch.setattr(engine, "simulate", lambda problem, *args, **options: batched.append(
        options["variant"]) or real_engine(problem, *args, **options))
    both = ec.simulate([ec.load_scenario(path)] * 2)  # a batch: one engine call for both
    assert [r.status for r in both] == ["completed"] * 2 and batched == ["one-core"]
    assert "its one-core variant" in capsys.readouterr().err
    # Neither variant built: it compiles first, as before (numpy only from the command line).
    built.clear()

    class ChosenError(Exception):
        pass

    def chosen(problem: Problem, **options: object) -> None:
        raise ChosenError(options["engine"], options["variant"])

    monkeypatch.setattr(runner, "simulate", chosen)
    with pytest.raises(ChosenError) as raised:  # (not compiled here: only the choice is seen)
        ec.simulate(path)
    assert raised.value.args == ("compiled", None)
    assert "compiling the engine for this machine, once" in capsys.readouterr().err


def bench_ring_text(n: int, duration: float) -> str:
    """bench/run.py's ring of n robots for ``duration`` s, log at 10 Hz, as YAML."""
    text = (ROOT / "bench" / "run.py").read_text()
    ring = text[text.index('RING = """') + 10:]
    return ring[:ring.index('"""')].format(n=n, duration=duration, rate=10)


def bench_ring(n: int, duration: float) -> Problem:
    """bench/run.py's ring of n robots for ``duration`` s, log at 10 Hz."""
    return scenario.load_bytes(bench_ring_text(n, duration).encode(), "ring.yaml").problem


def test_a_first_check_of_a_short_scenario_takes_numpy_too_and_says_so(monkeypatch):
    # The README's second command, a check of a scenario, waited 40 s for the compile on a
    # fresh install, saying nothing.
    from escortctl.engine import compiled, warm
    from escortctl.reports import check

    monkeypatch.setenv("ESCORTCTL_BACKGROUND_COMPILE", "1")
    monkeypatch.setattr(compiled, "not_compiled_yet", lambda problem: False)
    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: True)
    monkeypatch.setattr(compiled, "cache_folder", lambda problem: "/cache/here")
    started: list[str] = []
    monkeypatch.setattr(warm, "start", lambda folder, every_core=False: started.append(
        folder) or True)
    told: list[str] = []
    real, engines = runner.simulate, []
    monkeypatch.setattr(runner, "simulate", lambda problem, **options: engines.append(
        options["engine"]) or real(problem, **options))
    case = str(PAPER / "case-4.yaml")
    (result,) = check.check_targets([case], ["simulation.duration=2", "criteria.after=1"], 1,
                                    log=False, on_notice=told.append)
    assert result.outcome in (check.PASS, check.FAIL) and engines == ["numpy"]
    assert started == ["/cache/here"]
    assert told[0].startswith(f"{case}: the compiled engine is not built on this machine yet:")


class _InProcessPool:
    """concurrent.futures.ProcessPoolExecutor's map and submit, here (for what check gives its
    workers)."""

    def __init__(self, max_workers: int, initializer: Any = None) -> None:
        pass

    def __enter__(self) -> _InProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def map(self, function: Any, *iterables: Any) -> Any:
        return map(function, *iterables)

    def submit(self, function: Any, *arguments: Any) -> Any:
        import concurrent.futures

        done: concurrent.futures.Future = concurrent.futures.Future()
        done.set_result(function(*arguments))
        return done

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


def test_the_workers_of_check_j_say_that_they_compile_first(monkeypatch):
    # `escortctl check a.yaml b.yaml -j 2` on a fresh machine (a CI job) waited for the
    # compile in silence: its workers, which compile first, now say so.
    import concurrent.futures

    from escortctl.engine import compiled
    from escortctl.reports import check

    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: True)
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InProcessPool)
    real, engines = runner.simulate, []
    monkeypatch.setattr(runner, "simulate", lambda problem, **options: engines.append(
        options["engine"]) or real(problem, **options))
    told: list[str] = []
    cases = [str(PAPER / "case-4.yaml"), str(ROOT / "scenarios" / "examples" / "waypoints.yaml")]
    results = check.check_targets(cases, ["simulation.duration=0.5", "criteria.after=0.2"], 2,
                                  log=False, on_notice=told.append)
    assert [r.outcome in (check.PASS, check.FAIL) for r in results] == [True, True]
    assert engines == ["compiled", "compiled"]  # no numpy for the compile's sake in a worker
    assert [t.split(": ")[0] for t in told] == cases
    assert all(": compiling the engine for this machine, once (about " in t for t in told)


@needs_numba
def test_a_process_waits_for_another_compiling_or_loading_the_kernel(tmp_path):
    # numba's cache segfaults when processes compile into it at once (numba #4807, #10128):
    # while one process holds the kernel's lock, a run in another waits for it, then loads.
    import fcntl

    from escortctl.engine import compiled, jit

    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.1",
                                                   "criteria.after=0.05"])
    engine.simulate(loaded.problem, engine="compiled")  # the cache holds the kernel now
    lock = jit.lock_path(compiled.variant(loaded.problem.n))
    assert Path(lock).parent == Path(compiled.cache_folder(loaded.problem))
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        child = subprocess.Popen(
            [sys.executable, "-m", "escortctl", "run", "-q", str(PAPER / "case-4.yaml"),
             "--set", "simulation.duration=0.1", "--set", "criteria.after=0.05",
             "--engine", "compiled", "--no-log"], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        try:  # (the run takes about 1.5 s when it need not wait)
            child.wait(timeout=4)
            waited = False
        except subprocess.TimeoutExpired:
            waited = True
        fcntl.flock(held, fcntl.LOCK_UN)
    out, err = child.communicate(timeout=120)
    assert waited, out + err
    assert child.returncode == 0, out + err


@needs_numba
def test_every_cached_function_compiles_holding_its_own_lock(monkeypatch):
    # Two processes compiling new specialisations of one function both write its cache
    # entry 1 (the segfault of numba #4807): a cached function compiles, or loads from the
    # disk cache, holding the lock beside its own index; once in memory, it takes no lock.
    from escortctl.engine import bodies

    held: list[str] = []
    real = jit.hold

    @contextlib.contextmanager
    def spy(path: str):
        held.append(path)
        with real(path):
            yield

    monkeypatch.setattr(jit, "hold", spy)
    due = proximity.due
    # float32 poses: a specialisation the engine never makes, so new to this process.
    pose = np.zeros((1, 3, 3), np.float32)
    args = (0, pose, 0, bodies.allocate(np.zeros(3), 1), proximity.allocate(1, 3))
    due(*args)
    assert held.count(jit.lock_path(due)) == 1, held
    assert jit.lock_path(due).endswith(".nbi.lock")
    assert Path(jit.lock_path(due)).is_file()
    held.clear()
    due(*args)
    assert held == []


def test_the_background_compile_removes_its_lock_file_when_it_ends(tmp_path):
    # Else a pid the system reuses later reads as a compile still running.
    from escortctl.engine import warm

    lock = tmp_path / "warming.pid"
    lock.write_text("4242")
    warm.done(4243, lock)  # another compile's file: kept
    assert lock.exists()
    warm.done(4242, lock)
    assert not lock.exists()
    warm.done(4242, lock)  # already gone: nothing to do


def test_each_variant_s_background_compile_has_its_command_and_its_own_pid_file(
        tmp_path, monkeypatch):
    from escortctl.engine import digest, warm

    monkeypatch.setattr(digest, "cache_directory", lambda *args: tmp_path)
    commands: list[list[str]] = []

    class Child:  # what subprocess.Popen returns, with a live pid: it reads as running
        pid = os.getpid()

        def __init__(self, command: list[str], **options: object) -> None:
            commands.append(command)

    monkeypatch.setattr(warm.subprocess, "Popen", Child)
    monkeypatch.setattr(warm, "_runs_warmer", lambda pid: True)  # (this process stands in)
    for every_core, flag, name in ((False, [], "warming.pid"),
                                   (True, ["--every-core"], "warming-every-core.pid")):
        assert warm.start("elsewhere", every_core)
        assert commands[-1] == [sys.executable, "-m", "escortctl.engine.warm", *flag,
                                "--lock", str(tmp_path / name)]
        assert warm.lock_path("elsewhere", every_core) == tmp_path / name
        assert (tmp_path / name).read_text() == str(os.getpid())
        assert warm.warming("elsewhere", every_core)
    assert warm.start("elsewhere", True) and len(commands) == 2  # one runs: no second
    # Each warmer removes its own variant's pid file as it ends, and only that one.
    monkeypatch.setattr(engine, "simulate", lambda *args, **options: None)
    monkeypatch.setattr(jit, "hold", lambda path: contextlib.nullcontext())
    monkeypatch.setattr(jit, "lock_path", lambda dispatcher: "")
    warm.main(["--every-core"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["warming.pid"]
    warm.main([])
    assert list(tmp_path.iterdir()) == []
    # The warmer is told where its pid file is (--lock), and removes that one.
    assert warm.start("elsewhere")
    assert commands[-1][-2:] == ["--lock", str(tmp_path / "warming.pid")]
    warm.main(commands[-1][3:])
    assert list(tmp_path.iterdir()) == []
    # Without a digest folder nothing would be cached (escortctl.engine.digest): no warmer.
    monkeypatch.setattr(digest, "cache_directory", lambda *args: None)
    started = len(commands)
    assert not warm.start(str(tmp_path / "numba")) and len(commands) == started
    assert list(tmp_path.iterdir()) == []


def test_a_pid_file_counts_only_while_its_process_is_a_background_compile(tmp_path,
                                                                         monkeypatch):
    # A pid file outlives its compile when the system stops it outright or reboots, and
    # the system gives its number to another process: then no compile ever started again,
    # while every run said one was building.
    from escortctl.engine import digest, warm

    monkeypatch.setattr(digest, "cache_directory", lambda *args: tmp_path)
    lock = warm.lock_path("elsewhere")
    lock.write_text(str(os.getpid()))  # alive, but not a compile (this test's process)
    if Path(f"/proc/{os.getpid()}/cmdline").exists():
        assert not warm.warming("elsewhere")
    looks_like = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)",
                                   "-m", warm.COMMAND])
    try:
        lock.write_text(str(looks_like.pid))
        assert warm.warming("elsewhere")
    finally:
        looks_like.kill()
        looks_like.wait()
    assert not warm.warming("elsewhere")  # gone


def test_a_background_compile_stopped_by_sigterm_removes_its_pid_file(tmp_path, monkeypatch):
    # pkill, the end of a test session or a shutdown sends SIGTERM, which skipped the
    # warmer's clean-up until 2026-12-18.
    from escortctl.engine import warm

    lock = tmp_path / "warming.pid"
    lock.write_text(str(os.getpid()))
    monkeypatch.setattr(engine, "simulate", lambda *args, **options: os.kill(
        os.getpid(), signal.SIGTERM))
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        warm.main(["--lock", str(lock)])
    assert not lock.exists()
    assert signal.getsignal(signal.SIGTERM) == before  # (the handler before is back)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="Linux's /proc")
def test_a_background_compile_that_ended_unwaited_for_is_not_running(tmp_path, monkeypatch):
    # A compile that died (out of memory, say) under a parent that has not waited for it yet
    # (a notebook's) is a zombie: alive to os.kill, with no command line.
    import time

    from escortctl.engine import digest, warm

    monkeypatch.setattr(digest, "cache_directory", lambda *args: tmp_path)
    ended = subprocess.Popen([sys.executable, "-c", "pass", "-m", warm.COMMAND])
    try:
        deadline = time.monotonic() + 30
        while "Z" not in Path(f"/proc/{ended.pid}/stat").read_text().rpartition(")")[2][:3]:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        warm.lock_path("elsewhere").write_text(str(ended.pid))
        assert not warm.warming("elsewhere")
    finally:
        ended.wait()


def test_the_background_compile_runs_from_beside_this_copy_of_escortctl(tmp_path,
                                                                          monkeypatch):
    # `python -m` imports from the current folder first: run from a folder holding another
    # copy of escortctl (a checkout), the background compile built that copy, into that copy's
    # numba subfolder, and every run kept starting one.
    import escortctl
    from escortctl.engine import digest, warm

    monkeypatch.setattr(digest, "cache_directory", lambda *args: tmp_path)
    monkeypatch.setattr(warm, "_runs_warmer", lambda pid: True)
    seen: dict = {}

    class Child:
        pid = os.getpid()

        def __init__(self, command: list[str], **options: object) -> None:
            seen.update(options)

    monkeypatch.setattr(warm.subprocess, "Popen", Child)
    monkeypatch.chdir(tmp_path)
    assert warm.start("elsewhere")
    assert Path(seen["cwd"]) / "escortctl" == Path(escortctl.__file__).parent


def test_two_runs_starting_at_once_start_one_background_compile(tmp_path, monkeypatch):
    # Both find no compile running; the one that starts second must see the first's pid.
    # A slow fork (0.2 s) holds the window open that a check-then-start would lose.
    import threading
    import time

    from escortctl.engine import digest, warm

    pytest.importorskip("fcntl")  # (without it the runs go on unlocked, as documented)

    monkeypatch.setattr(digest, "cache_directory", lambda *args: tmp_path)
    commands: list[list[str]] = []

    class SlowChild:
        pid = os.getpid()  # alive: reads as running

        def __init__(self, command: list[str], **options: object) -> None:
            time.sleep(0.2)
            commands.append(command)

    monkeypatch.setattr(warm.subprocess, "Popen", SlowChild)
    monkeypatch.setattr(warm, "_runs_warmer", lambda pid: True)  # (this process stands in)
    started: list[bool] = []
    together = threading.Barrier(2)

    def run() -> None:
        together.wait()  # both find no compile running, as two runs at once do
        started.append(warm.start("elsewhere"))

    runs = [threading.Thread(target=run) for _ in range(2)]
    for run in runs:
        run.start()
    for run in runs:
        run.join()
    assert started == [True, True] and len(commands) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["warming.pid"]  # no claim file left
    assert (tmp_path / "warming.pid").read_text() == str(os.getpid())


@needs_numba
def test_no_cached_function_but_the_kernel_reaches_a_parallel_one():
    # A cached function that calls a parallel one, loaded from the disk cache by the process
    # that compiles a cached caller, makes that caller's cache entry segfault when loaded
    # (numba #8578, #10128; seen: probing.probe cached by one test, then the kernel). So only
    # the kernel's entry points, compiled with all they call in one process, may reach one.
    import types

    from numba.core.caching import NullCache
    from numba.core.registry import CPUDispatcher

    from escortctl.engine import cells

    def callees(dispatcher: CPUDispatcher) -> list[CPUDispatcher]:
        function = dispatcher.py_func
        names, codes = set(), [function.__code__]
        while codes:
            code = codes.pop()
            names |= set(code.co_names)
            codes += [c for c in code.co_consts if isinstance(c, types.CodeType)]
        found = []
        for name in names:
            value = function.__globals__.get(name)
            values = [value] + ([getattr(value, n, None) for n in names]
                                if isinstance(value, types.ModuleType) else [])
            found += [v for v in values if isinstance(v, CPUDispatcher)]
        return found

    def reaches_parallel(dispatcher: CPUDispatcher) -> bool:
        seen, todo = set(), callees(dispatcher)
        while todo:
            d = todo.pop()
            if id(d) in seen:
                continue
            seen.add(id(d))
            options = d.targetoptions.get("parallel")
            if options is True or getattr(options, "enabled", False):
                return True
            todo += callees(d)
        return False

    entry = {id(kernel.chunk_serial), id(kernel.chunk_parallel)}
    cached = [d for module in (kernel, passes, twins, proximity, listing, probing, cells,
                                 tally)
              for d in vars(module).values()
              if isinstance(d, CPUDispatcher) and not isinstance(d._cache, NullCache)]
    assert len(cached) > 20 and entry <= {id(d) for d in cached}
    assert reaches_parallel(kernel.chunk_serial)  # (the check sees through the calls)
    offenders = [d.py_func.__qualname__ for d in cached
                 if id(d) not in entry and reaches_parallel(d)]
    assert offenders == []


@needs_numba
def test_the_parallel_variants_run_their_prange_loops_only():
    # numba pops the keys of a dict given as ``parallel``: shared by several functions, the
    # options would be lost after the first compile (and every array expression then run as
    # a loop over the threads). Each compile reads its own copy.
    from numba.core.cpu_options import ParallelOptions

    for function in (kernel.chunk_parallel, probing.probe_parallel, proximity.build_parallel):
        options = function.targetoptions["parallel"]
        assert isinstance(options, ParallelOptions)
        copy = ParallelOptions(options)
        assert copy.prange and not (copy.numpy or copy.setitem or copy.fusion)
        assert options.prange and not options.numpy  # (unchanged by the copy)


def test_the_machine_s_pace_is_its_typical_loop_not_its_quickest(monkeypatch):
    # On a host whose loop took 3.5-8.4 ms from one second to the next, the best of five
    # read its quickest instant: first runs announced as 3 s took 7.7 s.
    from escortctl.engine import warm

    loops = iter([0.005, 0.001, 0.005, 0.009, 0.005, 0.006, 0.004])
    clock = iter(itertools.accumulate(x for loop in loops for x in (0.0, loop)))
    with monkeypatch.context() as patched:  # (the time module's own: only for this call)
        patched.setattr(warm.time, "perf_counter", lambda: next(clock))
        measured = warm.pace.__wrapped__()
    assert measured == pytest.approx(0.005 / warm.REFERENCE_PACE)


def test_what_a_first_run_says_it_takes_is_scaled_to_this_machine(monkeypatch):
    # The estimates' constants are of one machine; the AMD one ran case 4's plain kernel in
    # 2.2-3.9 s while the notice said "about 1 s".
    from escortctl.engine import warm

    assert 0 < warm.pace() < 100 and warm.pace() == warm.pace()  # measured once a process
    monkeypatch.setattr(warm, "pace", lambda: 3.0)
    assert runner._about(1.0) == "about 3 s" and runner._about(0.1) == "under a second"
    short = scenario.load(PAPER / "case-4.yaml").problem
    assert runner._about(warm.plain_seconds(short)) == (
        f"about {3 * warm.plain_seconds(short):.0f} s")
    # The compile's estimate too: "about 40 s" took 95 s on an Intel Xeon at 2.0 GHz (pace
    # 2.95), never less than the idle figure on a quicker machine, and the choice of an
    # engine stays the machine's pace's own (both sides of it scale alike).
    folder = "/cache/here"
    assert "(about 80 s at its pace now)" in runner._compiling(short, folder)
    # A run that does not wait for it says when the next runs are quick (they said nothing).
    assert runner._building(warm.compile_estimate(short), folder) == (
        " while it builds in the background for the next runs (about 80 s, into /cache/here)")
    assert warm.compile_estimate(short, after_one_core=True) == pytest.approx(
        3 / warm.COMPILE_PACE * warm.EVERY_CORE_AFTER_ONE_CORE)
    monkeypatch.setattr(warm, "pace", lambda: 0.5)
    assert "(about 40 s at its pace now)" in runner._compiling(short, folder)
    assert warm.compile_seconds(short) == warm.QUICK


@needs_numba
def test_ctrl_c_while_the_kernel_compiles_still_finishes_the_log(tmp_path, monkeypatch):
    # A foreground compile (--engine compiled on a fresh machine, 40 s) sat outside the
    # stepping loop's Ctrl-C handling: the run ended with no log, where `run --help` promises
    # a finished one. The compile is simulated: a variant not compiled in this process whose
    # call is interrupted.
    from escortctl import run as runner
    from escortctl.engine import compiled
    from escortctl.log import reader as logreader

    class Interrupted:
        signatures = ()

        def __call__(self, *arguments):
            raise KeyboardInterrupt

    monkeypatch.setattr(compiled, "variant", lambda n, chosen=None: Interrupted())
    log = tmp_path / "run.mcap"
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=1",
                                                   "criteria.after=0.5"])
    report = runner.run(loaded, log, engine="compiled")
    assert report.status == "interrupted" and report.steps == 0
    # A finished log, with the run's status in it (no samples: the run took no step).
    with pytest.raises(logreader.EmptyLogError, match=r"no samples \(run interrupted"):
        logreader.read(log)
    assert not list(tmp_path.glob(".*partial*"))
