"""Verdicts a user can trust on their own team (issue 13): a single robot, a robot that
starts on its estimate."""

import json

import numpy as np
import pytest

from escortctl import scenario
from escortctl.scenario.errors import ScenarioError

from .commandline import cli
from .conftest import PAPER

SOLO = """name: solo
robots:
  - {id: r1, x: -2, y: -6, theta: 0}
graph: {edges: []}
target:
  trajectory: {x: 0.3*t, y: 0}
  links: {r1: 1}
mission: {radius: 3, angular_velocity: 1.5}
simulation: {duration: 6}
criteria: {after: 4, radius: 0.05, angular_velocity: 0.05, spacing: 0.05, estimation: 0.01}
"""


def test_a_single_robot_runs_and_is_judged_without_spacing(tmp_path):
    path = tmp_path / "solo.yaml"
    path.write_text(SOLO)
    log = tmp_path / "solo.mcap"
    done = cli("run", "-q", str(path), "-o", str(log))
    assert done.returncode == 0, done.stderr
    assert "PASS  radius" in done.stdout and "PASS  angular_velocity" in done.stdout
    assert "spacing: not judged: the team has no edges (a single robot has no spacing)" in (
        done.stdout)
    assert "Traceback" not in done.stderr and not list(tmp_path.glob(".*partial*"))
    checked = cli("check", str(log))
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "NOT JUDGED spacing" in checked.stdout and "all 3 criteria met" in checked.stdout
    report = json.loads(cli("check", "--json", str(log)).stdout)
    (target,) = report["targets"]
    assert target["not_judged"] == {
        "spacing": "the team has no edges (a single robot has no spacing)"}
    assert {c["criterion"] for c in target["criteria"]} == {"radius", "angular_velocity",
                                                             "estimation"}


@pytest.mark.parametrize("where", ["[0, 0]", "[1e-10, 0]"])
def test_a_robot_starting_on_its_estimate_is_refused_with_its_line(where):
    text = SOLO.replace("x: -2, y: -6", f"x: {where[1:-1].split(',')[0]}, y: 0")
    with pytest.raises(ScenarioError) as info:
        scenario.load_bytes(text.encode(), "solo.yaml")
    (issue,) = info.value.issues
    assert issue.line == 3 and issue.path == ("robots", 0)
    assert "starts on its initial estimate" in issue.message
    assert "set estimation.initial elsewhere" in issue.message
    # A millimetre off is fine: the bearing is defined.
    scenario.load_bytes(SOLO.replace("x: -2, y: -6", "x: 0.001, y: 0").encode(), "solo.yaml")


def test_the_steady_state_demand_is_what_the_robots_do_in_formation(tmp_path):
    from escortctl import run
    from escortctl.evaluation.predict import steady_demand
    from escortctl.log import reader

    loaded = scenario.load(PAPER / "case-4.yaml")
    run.run(loaded, tmp_path / "c4.mcap")
    log = reader.read(tmp_path / "c4.mcap")
    settled = log.t >= 10.0
    # In formation each robot's v is |q_t-dot + R w_d (-sin phi, cos phi)| at its own bearing.
    offset = log.pose[settled, :, :2] - log.target[settled, None, :]
    phi = np.arctan2(offset[..., 1], offset[..., 0])
    radius, w_d = loaded.problem.gains.radius, loaded.problem.gains.angular_velocity
    u = log.target_velocity[settled, None, :] + radius * w_d * np.stack(
        [-np.sin(phi), np.cos(phi)], axis=-1)
    np.testing.assert_allclose(log.v[settled], np.hypot(u[..., 0], u[..., 1]), rtol=0.01)
    demand = steady_demand(loaded.problem)
    assert log.v[settled].max() <= demand.speed * 1.001
    assert np.abs(log.w[settled]).max() <= demand.turn_rate * 1.01
    # About |w_d| R plus the target's speed, and w_d plus the target's turning.
    assert abs(w_d) * radius < demand.speed <= abs(w_d) * radius + loaded.facts.peak_target_speed


@pytest.mark.parametrize("file", ["paper/case-4.yaml", "examples/clockwise-patrol.yaml",
                                  "examples/waypoints.yaml", "examples/star-bodies.yaml"])
def test_the_steady_state_demand_is_the_peak_over_every_phase(file):
    # Against u and u-dot written out on a fine grid of phases: the closed-form peak speed is
    # the grid's to within its step, never below it, and the turn rate's harmonics are exact.
    from escortctl.evaluation.predict import steady_demand

    problem = scenario.load(PAPER.parent / file).problem
    demand = steady_demand(problem, times=401, phases=72)
    t = np.linspace(0.0, problem.duration, 401)
    radius, w_d = problem.gains.radius, problem.gains.angular_velocity

    def grid(phases: int) -> tuple[np.ndarray, np.ndarray]:
        phi = np.linspace(0.0, 2.0 * np.pi, phases, endpoint=False)[None, :, None]
        p = np.concatenate([np.cos(phi), np.sin(phi)], axis=-1)
        turned = np.concatenate([-np.sin(phi), np.cos(phi)], axis=-1)
        u = problem.target.velocity(t)[:, None, :] + radius * w_d * turned
        u_dot = problem.target.acceleration(t)[:, None, :] - radius * w_d**2 * p
        speed = np.hypot(u[..., 0], u[..., 1])
        return speed, np.abs(u[..., 0] * u_dot[..., 1] - u[..., 1] * u_dot[..., 0]) / speed**2

    fine, _ = grid(3600)
    assert fine.max() <= demand.speed <= fine.max() * (1 + 1e-6)
    _, turn = grid(72)
    np.testing.assert_allclose(demand.turn_rate, turn.max(), rtol=1e-12)
    assert demand.turn_time == t[np.unravel_index(np.argmax(turn), turn.shape)[0]]


def test_analyze_and_validate_say_when_the_actuators_cannot_follow_the_formation():
    limits = ["--set", "actuators.v_max=8", "--set", "actuators.w_max=50"]
    done = cli("validate", str(PAPER / "case-4.yaml"), *limits)
    assert done.returncode == 0
    assert ("warning: commands: |v| in formation on the circle = 9.509 m/s; at t = 0.97 s the "
            "mission needs |v| = 9.51 m/s, more than actuators.v_max = 8") in done.stderr
    assert "|w| in formation" not in done.stderr  # 3.4 rad/s is within 50
    plain = cli("analyze", str(PAPER / "case-4.yaml"))
    assert "INFO    commands: |v| in formation on the circle = 9.509 m/s" in plain.stdout
    assert "(no actuator limits given)" in plain.stdout


K5 = """name: k5
robots: {count: 5, seed: 4, box: [-10, 10, -10, 10]}
graph: {topology: complete}
target:
  trajectory: {x: 0.3*t, y: 0}
  links: {r1: 1}
mission: {radius: 2, angular_velocity: -1.5}
simulation: {duration: 20, dt: 0.002}
criteria: {after: 15, spacing: 0.05}
"""


def test_a_twisted_complete_graph_names_the_robots_it_put_on_one_point(tmp_path):
    path, log = tmp_path / "k5.yaml", tmp_path / "k5.mcap"
    path.write_text(K5)
    done = cli("run", "-q", str(path), "-o", str(log))
    line = "robots on the same point at the end (they collided): r1 = r2; r3 = r5"
    assert f"FAIL  {line}" in done.stdout  # (they collided: the run fails)
    checked = cli("check", str(log))
    assert checked.returncode == 1 and f"TWISTED {line}" in checked.stdout
    (target,) = json.loads(cli("check", "--json", str(log)).stdout)["targets"]
    assert target["collocated"] == [["r1", "r2"], ["r3", "r5"]]
    # Robots on one point collided, points or not: with every criterion met the target
    # still fails (it passed when the radius was all it asked for).
    radius_only = cli("check", str(log), "--set", "criteria.spacing=null", "--set",
                      "criteria.radius=0.05")
    assert radius_only.returncode == 1, radius_only.stdout
    assert f"FAIL {log}: {line}" in radius_only.stdout and "criteria failed" not in (
        radius_only.stdout)
    # On the trajectories panel the robots under others still show, and the legend says so.
    import matplotlib

    matplotlib.use("Agg")
    from escortctl.log import reader
    from escortctl.reports import plot

    figure = plot.draw("trajectories", reader.read(log).judged())
    labels = [t.get_text() for t in figure.axes[0].get_legend().get_texts()]
    assert "r2 (ends on r1)" in labels and "r5 (ends on r3)" in labels
    names = {t.get_text() for t in figure.axes[0].texts}
    assert {"r2", "r5"} <= names


def test_hidden_under_finds_the_robot_beneath():
    from escortctl.reports.plot import hidden_under

    final = np.array([[0.0, 0.0], [5.0, 0.0], [0.001, 0.0], [5.0, 0.002], [9.0, 9.0]])
    assert hidden_under(final, 0.01) == {2: 0, 3: 1}


def test_a_separation_floor_that_was_not_measured_fails(tmp_path):
    # A floor the run did not measure (a log written before separation was, say) is never
    # reported as met.
    from escortctl.evaluation.judged import Mission, judge
    from escortctl.evaluation.samples import Samples

    path = tmp_path / "pair.yaml"
    path.write_text(SOLO.replace("- {id: r1, x: -2, y: -6, theta: 0}",
                                 "- {id: r1, x: -2, y: -6, theta: 0}\n  - {id: r2, x: 4, y: 4}")
                    .replace("graph: {edges: []}", "graph: {edges: [[r1, r2]]}")
                    .replace("estimation: 0.01}", "estimation: 0.01, separation: 0.1}"))
    problem = scenario.load(path).problem
    pose = np.tile(problem.initial_pose, (3, 1, 1))
    samples = Samples(np.arange(3.0) * 3, pose, pose[..., :2], np.zeros((3, 2)))
    judged = judge(samples, Mission.of(problem))
    assert judged.unmeasured == {
        "separation": "not measured in this run or log, so it cannot be verified"}
    assert not judged.passed
    done = cli("check", str(path), "--no-log")  # a run measures it: judged, not unmeasured
    assert "not measured" not in done.stdout, done.stdout


@pytest.mark.parametrize("name", ["numpy", "compiled"])
def test_a_turn_of_more_than_half_a_turn_a_step_is_said(name):
    # Case 4 at a coarse dt of 0.02 s (typed by habit) passes every criterion, while r3 is
    # asked for 422 rad/s: 8.4 rad a step, more than a whole turn, which the sampled loop
    # cannot resolve. Said after the run, by both engines, and by analyze before it; not at
    # the bundled 1 ms (0.27 rad), nor with actuators.w_max below pi / dt (clipped).
    from escortctl import engine
    from escortctl.evaluation import predict

    def said(*extra: str) -> list[str]:
        loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=2",
                                                      "criteria.after=1", *extra])
        result = engine.simulate(loaded.problem, engine=name)
        return [e.message for e in result.events if e.level == "warning"]

    coarse = said("simulation.dt=0.02")
    assert len(coarse) == 1 and coarse[0].startswith(
        "robot r3 turned up to 8.44 rad in one step of 0.02 s over the run (|w| = 422 rad/s): "
        "more than half a turn a step"), coarse
    assert coarse[0].endswith("or set actuators.w_max below pi / dt = 157 rad/s")
    assert said() == []
    assert not any("half a turn" in m for m in said("simulation.dt=0.02",
                                                    "actuators={w_max: 150}"))
    if name == "numpy":
        loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.dt=0.02"])
        turn = next(f for f in predict.analyze(loaded) if f.quantity.startswith("|w| at t = 0"))
        assert turn.verdict == "warning" and "more than half a turn" in turn.note
