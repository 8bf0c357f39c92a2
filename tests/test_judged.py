"""One judged run (issue 12): a run, its log and a sweep's row are judged by the one
evaluation.judge, and a criterion registered once reaches every report."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from escortctl import run, scenario
from escortctl.evaluation import criteria
from escortctl.evaluation.judged import Mission, judge
from escortctl.evaluation.predict import Prediction
from escortctl.evaluation.samples import Samples
from escortctl.log import reader
from escortctl.method.angles import wrap
from escortctl.reports import check, summary
from escortctl.scenario.model import Criteria
from escortctl.sweep import spec

from .commandline import cli
from .conftest import PAPER

SHORT = ["simulation.duration=2", "criteria.after=1"]


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    """Case 1 for 2 s: its run report and its log."""
    path = tmp_path_factory.mktemp("judged") / "case-1.mcap"
    loaded = scenario.load(PAPER / "case-1.yaml", SHORT)
    return loaded, run.run(loaded, path), path


def test_a_run_that_ends_before_criteria_after_verifies_nothing(case1):
    # An interrupted or failed run whose last sample is before criteria.after (1 s) never
    # reached the window its criteria hold over: they fail, saying why, with no verdict (the
    # last sample's used to read PASS).
    loaded, report, _ = case1
    samples = report.judged.samples
    frames = samples.t.size
    early = {f.name: value[:26] if isinstance(value, np.ndarray) and f.name != "body_radius"
             and value.shape[:1] == (frames,) else value
             for f in dataclasses.fields(samples) for value in [getattr(samples, f.name)]}
    judged = judge(Samples(**early), Mission.of(loaded.problem))
    assert not judged.passed and judged.verdicts == [] and judged.by_criterion == {}
    assert set(judged.unmeasured) == {"radius", "angular_velocity", "spacing", "estimation"}
    assert judged.unmeasured["radius"] == ("the run's samples end at t = 0.5 s, before "
                                           "criteria.after (1 s), so it cannot be verified")
    result = check.judged_result("x", judged, "interrupted", "", None)
    assert result.message == ("x: radius, angular_velocity, spacing, estimation: the run's "
                              "samples end at t = 0.5 s, before criteria.after (1 s), so it "
                              "cannot be verified; the run was interrupted")
    # Its stop, an event in the log too, is said once: in that line, not as a WARNING.
    stopped = check.judged_result("x", judged, "interrupted", "stopped by SIGTERM", None, [
        "t = 66.212 s: the run was stopped by SIGTERM at t = 66.212 s",
        "t = 1.000 s: collision r1-r2: gap -0.1 m"])
    assert stopped.warnings == ["t = 1.000 s: collision r1-r2: gap -0.1 m"]


def test_the_registry_holds_the_scenario_criteria():
    # The scenario model's Criteria is built from the registry: its fields are the
    # registered criteria, in the same order.
    assert list(criteria.CRITERIA) == [f for f in Criteria.model_fields if f != "after"]
    assert {f.name for f in dataclasses.fields(Prediction)} <= set(criteria.CRITERIA)
    assert [c.panel for c in criteria.CRITERIA.values()] == [
        "radius", "angular-velocity", "spacing", "estimation", "separation"]
    with pytest.raises(ValueError, match="registered already"):
        criteria.register(criteria.CRITERIA["radius"])
    with pytest.raises(ValueError, match="subject must be"):
        criteria.register(criteria.Criterion("x", "m", "x m", "team", lambda m: m.distance))


def test_a_run_and_its_log_are_judged_alike(case1):
    _, report, path = case1
    again = reader.read(path).judged().judged
    assert again.verdicts == report.verdicts and report.verdicts
    assert again.by_criterion == report.judged.by_criterion
    assert [str(t) for t in again.twists] == [str(t) for t in report.judged.twists]
    np.testing.assert_array_equal(again.windings, report.judged.windings)


def test_a_sweep_row_is_the_judgement_of_its_run(case1):
    loaded, report, _ = case1
    trial = spec.Trial(0, 0, {}, tuple(SHORT), loaded.scenario.disturbances.seed)
    job = spec.BatchJob(loaded.file, loaded.source, [trial])
    (row,) = spec.run_batch(job)
    for name, overall in report.judged.by_criterion.items():
        assert row[f"{name}.passed"] == overall.passed
        settled = overall.settling_time
        assert row[f"{name}.settling_time"] == ("never" if settled is None else settled)
        assert row[f"{name}.worst"] == overall.worst.worst
    assert row["passed"] == report.passed


def test_no_samples_no_verdicts(case1):
    loaded, _, _ = case1
    judged = judge(Samples.empty(loaded.problem.n), Mission.of(loaded.problem))
    assert judged.verdicts == [] and judged.by_criterion == {} and judged.twists == []
    assert judged.settling("radius") is None


def test_the_engine_is_chosen_once_per_run(monkeypatch, case1):
    loaded, _, _ = case1
    choices, asked = [], []
    choose, simulate = run.choose_engine, run.simulate

    def counting_choose(problem, name="auto"):
        choices.append(name)
        return choose(problem, name)

    def recording_simulate(problem, *args, **kwargs):
        asked.append(kwargs["engine"])
        return simulate(problem, *args, **kwargs)

    monkeypatch.setattr(run, "choose_engine", counting_choose)  # where run looks them up
    monkeypatch.setattr(run, "simulate", recording_simulate)
    report = run.run(loaded, None)
    assert choices == ["auto"] and asked == [report.engine]
    assert report.engine in ("numpy", "compiled")


@pytest.fixture
def heading_error():
    """A toy criterion registered through the public registry, with its own tolerance (the
    scenario's criteria: cannot name it: the model forbids unknown keys)."""
    toy = criteria.register(criteria.Criterion(
        "heading_error", "rad", "heading rad", "robot",
        lambda m: np.abs(wrap(m.samples.pose[..., 2] - m.bearing
                              - np.sign(m.desired_angular_velocity) * np.pi / 2)),
        tolerance=np.pi))
    yield toy
    criteria.unregister(toy.name)


def test_a_registered_criterion_is_in_check_json(case1, heading_error):
    # In-process, through typer's runner: the registry is this process's, so the toy is
    # registered (and removed) around the very `escortctl check --json` the CLI run.
    _, _, path = case1
    done = cli("check", str(path), "--json")
    assert done.returncode in (0, 1), done.stdout + done.stderr
    judged = json.loads(done.stdout)["targets"][0]["criteria"]
    toy = [c for c in judged if c["criterion"] == "heading_error"]
    assert [c["subject"] for c in toy] == ["r1", "r2", "r3"]
    assert all(c["unit"] == "rad" and c["tolerance"] == np.pi and c["passed"] for c in toy)
    # case 1 gives the paper's four tolerances (no separation floor); the toy has its own.
    assert {c["criterion"] for c in judged} == {"radius", "angular_velocity", "spacing",
                                                "estimation", "heading_error"}
    text = [line.text for line in check.text_lines(check.check_log(path))]
    assert any(line.split()[:2] == ["heading_error", "r1"] for line in text)


def test_a_registered_criterion_is_in_the_run_summary(case1, heading_error):
    loaded, _, _ = case1
    report = run.run(loaded, None)
    assert "heading rad" in [c.header for c in summary.robot_table(report).columns]
    assert any(line.text.startswith("PASS  heading_error: worst")
               for line in summary.run_lines(report))
    columns = spec.columns(spec.Sweep("s.yaml", b"", loaded.file, loaded.source, 1, 0, (),
                                      loaded.problem.ids, False))
    assert "heading_error.settling_time" in columns


def test_a_registered_criterion_with_a_panel_is_drawn(case1):
    from escortctl.reports import plot

    toy = criteria.register(criteria.Criterion(
        "spread", "m", "spread m", "edge", lambda m: np.abs(m.edge_difference) * 0 + 0.01,
        panel="spread", tolerance=0.05))
    try:
        assert plot.panels()[-3:] == ("spread", "inputs", "sheet")
        figure = plot.draw("spread", reader.read(case1[2]).judged())
        (axes,) = figure.axes
        assert axes.get_title() == "spread error" and axes.get_ylabel() == "spread (m)"
        assert [t.get_text() for t in axes.get_legend().get_texts()][:2] == ["r1-r2", "r2-r3"]
    finally:
        criteria.unregister(toy.name)


def test_the_line_of_robots_on_one_point_stays_readable_for_a_large_team():
    from escortctl.evaluation.judged import collocated_lines

    assert collocated_lines([]) == []
    assert collocated_lines([("r1", "r4"), ("r2", "r5")]) == [
        "robots on the same point at the end (they collided): r1 = r4; r2 = r5"]
    big = tuple(f"r{k}" for k in range(1, 11))  # 10 robots on one point
    groups = [big] + [(f"a{k}", f"b{k}") for k in range(13)]
    (line,) = collocated_lines(groups)
    assert line.startswith("robots on the same point at the end (they collided): "
                           "r1 = r2 = r3 = r4 = r5 = r6 = r7 = r8 = ... (10 robots); a0 = b0; ")
    assert "a8 = b8;" in line and "a9" not in line
    assert line.endswith("; and 4 more groups (8 robots; `escortctl check --json` lists them all)")
    (line,) = collocated_lines(groups[:11])
    assert line.endswith("; and 1 more group (2 robots; `escortctl check --json` lists them all)")


def test_robots_on_one_point_are_close_to_their_group_s_first_robot_not_chained():
    from escortctl.evaluation.measures import collocated, one_point

    radius = 40.0
    assert one_point(radius, 3) == pytest.approx(0.4)  # 1 % of R for small teams
    assert one_point(radius, 1000) == pytest.approx(0.1 * 2 * radius * np.sin(np.pi / 1000))
    # A crowded ring, 2.5 mm apart: neighbours are within 1 % of R, yet no two are on one point.
    angle = np.linspace(0, 2 * np.pi, 100_000, endpoint=False)
    ring = radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    assert collocated(ring, radius) == []
    # A row of 30 robots 10 cm apart (within 1 % of R of the next, as in a chain): groups no
    # wider than twice the distance, each robot in one group at most.
    row = np.stack([0.1 * np.arange(30), np.zeros(30)], axis=1)
    groups = collocated(row, radius)
    members = [r for g in groups for r in g]
    assert len(groups) > 1 and len(members) == len(set(members)) > 20
    assert all(np.ptp(row[g, 0]) <= 2 * one_point(radius, 30) for g in groups)
    # The whole team on one point is one group, robots far apart are in none, failed robots
    # are left out, and bodies add their radii.
    assert collocated(np.zeros((500, 2)), radius) == [list(range(500))]
    pairs = np.array([[0, 0], [10, 0], [0, 1e-6], [10, 1e-3], [-10, 0]])
    assert collocated(pairs, radius) == [[0, 2], [1, 3]]
    assert collocated(pairs, radius, active=np.array([1, 1, 0, 1, 1], bool)) == [[1, 3]]
    # Robots that coincide are grouped before a robot near the edge of the distance can take
    # some of them (it would have left the one 1 cm away out), whatever their order.
    edge = np.array([[5.0 - 0.395, 0.0], [5.0, 0.0], [5.0, 0.0], [5.01, 0.0]])
    assert collocated(edge, radius) == [[0, 1, 2, 3]]
    assert collocated(edge[[1, 2, 3, 0]], radius) == [[0, 1, 2, 3]]
    far = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert collocated(far, radius) == []
    assert collocated(far, radius, body=np.array([0.35, 0.35])) == [[0, 1]]


def test_the_grid_finds_the_groups_the_tree_finds(monkeypatch):
    from escortctl.evaluation import measures

    rng = np.random.default_rng(17)
    radius = 2.0
    for trial in range(150):
        n = int(rng.integers(2, 400))
        base = measures.one_point(radius, n)
        # Clusters of robots within a few reaches of points spread over a box whose size
        # varies (sparse to crowded), some exactly on their point, some on a cell's border.
        centres = rng.uniform(-1, 1, (max(1, n // int(rng.integers(1, 6))), 2)) * rng.choice(
            [0.05, 0.5, 5.0, 50.0])
        position = centres[rng.integers(0, len(centres), n)] + rng.normal(
            0, base * rng.choice([0.0, 0.3, 1.0, 3.0]), (n, 2))
        if trial % 5 == 0:
            position = np.round(position / base) * base  # on the grid's own spacing
        body = rng.uniform(0, 2 * base, n) if trial % 3 == 0 else None
        active = rng.random(n) > 0.1 if trial % 4 == 0 else None
        grid = measures.collocated(position, radius, body, active)
        with monkeypatch.context() as patch:
            patch.setattr(measures, "GRID_PAIRS", -1)  # every search by the tree
            tree = measures.collocated(position, radius, body, active)
        assert grid == tree, trial
    # Crowded beyond GRID_PAIRS: the tree, and a whole team on one point is one group.
    assert measures.collocated(np.zeros((3_000, 2)), radius) == [list(range(3_000))]


def test_twisted_judging_imports_no_scipy_spatial():
    from .commandline import python_output

    code = ("import sys, numpy as np\nfrom escortctl.evaluation.measures import collocated\n"
            "angle = np.linspace(0, 2 * np.pi, 1000, endpoint=False)\n"
            "ring = 40 * np.stack([np.cos(angle), np.sin(angle)], axis=1)\n"
            "ring[::2] = ring[1::2]\n"
            "print(len(collocated(ring, 40.0)), 'scipy.spatial' in sys.modules)\n")
    assert python_output(code).split() == ["500", "False"]


def test_the_angular_velocity_judged_is_the_robots_rate_at_each_sample_at_any_log_rate():
    # Found by an audit: the bearings' central differences between samples averaged away the
    # commands' step-to-step jitter, so the noisy scenario passed at 50 Hz (0.048 rad/s) and
    # failed at 1 kHz (0.17). The rate at an instant does not depend on the other samples.
    noisy = PAPER.parent / "robustness" / "noise.yaml"
    rates = {}
    for hz in (50, 250):
        report = run.run(scenario.load(noisy, [*SHORT, f"simulation.log_rate={hz}"]), None)
        judged = report.judged
        rates[hz] = (judged.samples.t, judged.measures.of("angular_velocity"))
    (t50, e50), (t250, e250) = rates[50], rates[250]
    common = np.isin(np.round(t250, 9), np.round(t50, 9))
    assert common.sum() == t50.size and np.array_equal(e250[common], e50)
    # It is the log's phi_dot and the Python API's bearing_rate (|phi_i-dot - w_d|).
    w_d = scenario.load(noisy).problem.gains.angular_velocity
    import escortctl as ec

    r = ec.simulate(ec.load_scenario(noisy, [*SHORT, "simulation.log_rate=50"]))
    np.testing.assert_allclose(np.abs(r.bearing_rate - w_d), e50, rtol=0, atol=1e-12)


def test_a_criterion_with_nothing_left_to_judge_fails_the_run_everywhere(tmp_path):
    # Found by a review: check failed it ("spacing: no robot or edge is left to judge") while
    # Judged.passed, and so a sweep's row and the Python API, said it passed.
    dropout = PAPER.parent / "robustness" / "dropout.yaml"
    settings = ["simulation.duration=3", "criteria.after=2", "criteria.radius=10",
                "criteria.angular_velocity=100", "criteria.spacing=3",
                "criteria.estimation=10", "failures=[{robot: r2, at: 1.0}, {robot: r3, at: 1.0}]"]
    log = tmp_path / "drop.mcap"
    report = run.run(scenario.load(dropout, settings), log)
    line = "spacing: no robot or edge is left to judge after 2 s"
    assert not report.judged.passed and report.judged.problems() == [line]
    assert not reader.read(log).judged().judged.passed
    result = check.check_log(log)
    assert result.outcome == check.FAIL and result.message.endswith(line)
    assert "FAIL  " + line in summary.verdict_lines(report)
