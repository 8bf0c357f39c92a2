"""Collisions and separation from end to end (issue 13): a run's bodies and collisions in the
log, in check (text, JSON, JUnit), in the scene, in a sweep, and the clearances of a log."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as examples
from hypothesis import strategies as st
from mcap.reader import make_reader

from escortctl import engine, scenario
from escortctl import run as runner
from escortctl.evaluation.judged import Mission, judge
from escortctl.evaluation.samples import Samples, clearance
from escortctl.log import reader
from escortctl.method import separation
from escortctl.sweep import run as sweeprun
from escortctl.sweep import spec as sweep

from .commandline import cli
from .conftest import ROOT

STAR = ROOT / "scenarios" / "examples" / "star-bodies.yaml"
VERIFIER = ROOT.parent / "shared" / "tools" / "mcap-verify" / "run"
#: Short enough for a test, long enough to settle (about 5 s) and be judged after it.
SHORT = ["simulation.duration=8", "criteria.after=6", "simulation.dt=0.002"]
#: Discs of 1.3 m do not fit five to a circle of 2 m (the chord is 2.35 m).
TOO_LARGE = [*SHORT, "team.radius=1.3"]
#: They fit on a circle of 6 m (slower, so that v_max = 6 m/s still allows it; judged on
#: separation alone: the spacing takes longer than this run to settle).
WIDER = [*TOO_LARGE, "mission.radius=6", "mission.angular_velocity=-0.9",
         "control.h.gain=0.5", "criteria.radius=null", "criteria.angular_velocity=null",
         "criteria.spacing=null"]


@pytest.fixture(scope="module")
def star_logs(tmp_path_factory):
    """The bundled star with bodies, as given, with discs too large, and with those discs on a
    circle large enough for them."""
    folder = tmp_path_factory.mktemp("star")
    out = {}
    for name, settings in (("fits", SHORT), ("too-large", TOO_LARGE),
                           ("wider", WIDER)):
        path = folder / f"{name}.mcap"
        out[name] = (runner.run(scenario.load(STAR, settings), path), path)
    return out


def test_the_log_carries_every_steps_separation_and_check_judges_it_like_the_run(star_logs):
    report, path = star_logs["fits"]
    log = reader.read(path)
    assert log.min_gap is not None and log.min_gap.shape == log.t.shape
    record = log.separation
    # The log's per-interval minima contain the run's minimum (every step), at its pair.
    assert log.min_gap.min() == pytest.approx(record["min_gap"], abs=0)
    k = int(np.argmin(log.min_gap))
    assert [log.ids[i] for i in log.min_gap_pair[k]] == record["pair"]
    assert record["contacts"] == 0 and record["min_gap"] > 0.5
    assert set(record["closest_approach"]) == set(log.ids)
    run_verdict = report.judged.by_criterion["separation"]
    log_verdict = log.judged().judged.by_criterion["separation"]
    assert run_verdict.worst.worst == log_verdict.worst.worst == record["min_gap"]
    done = cli("check", str(path))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "separation" in done.stdout


def test_bodies_too_large_fail_check_naming_the_pair_the_gap_and_the_time(star_logs, tmp_path):
    _, path = star_logs["too-large"]
    done = cli("check", str(path))
    assert done.returncode == 1
    line = done.stdout.splitlines()[-2]
    assert "separation r" in line and " to r" in line and "at t = " in line, line
    assert "over the whole run" in line
    done = cli("check", str(path), "--json")
    # The failures it names and the ones it counts add up to the total (a pair each of whose
    # robots is the other's closest fails both, and is named once).
    failed = {(c["criterion"], c["subject"], c["partner"])
              for c in json.loads(done.stdout)["targets"][0]["criteria"] if not c["passed"]}
    total = int(re.search(r": (\d+) of \d+ criteria failed", line).group(1))
    counted, listed = re.split(r"criteria failed(?= \(|: )", line, maxsplit=1)[1].split(": ", 1)
    shown = listed.split("; ")
    more = re.fullmatch(r"and (\d+) more", shown[-1])
    named = {tuple(re.match(r"(\w+) (\w+) to (\w+)", p).groups()) for p in shown
             if " to " in p}
    covered = named | {(c, j, i) for c, i, j in named if (c, j, i) in failed}
    assert total == len(failed) == len(covered) + (int(more.group(1)) if more else 0), line
    # ... and the count says why it is more than the lines named (they read "3 and 1 more").
    assert (counted == " (a pair too close fails both its robots)") is (len(covered) > len(named))
    rows = [c for c in json.loads(done.stdout)["targets"][0]["criteria"]
            if c["criterion"] == "separation"]
    assert rows and all(r["bound"] == "at least" and r["window"] == "whole run" for r in rows)
    assert min(r["worst"] for r in rows) < 0 and all(r["partner"] for r in rows)
    junit = tmp_path / "junit.xml"
    done = cli("check", str(path), "--junit", str(junit))
    assert done.returncode == 1 and "separation" in junit.read_text()


def test_the_count_explains_a_pair_only_where_a_named_pair_stands_for_two(tmp_path):
    # Stopped 0.5 s in, every robot fails its radius first: the three lines named are radii
    # and "and 16 more" counts verdicts, 3 + 16 = 19: no pair is there to explain.
    from escortctl.reports import check

    result = check.run_scenario(str(STAR), [
        "simulation.duration=1", "criteria.after=0.5", "simulation.dt=0.002",
        "team.radius=1.3"], str(tmp_path / "mix.mcap"))
    assert result.outcome == check.FAIL and any(v.partner for v in result.failures)
    assert "19 of 19 criteria failed: radius r1 " in result.message, result.message
    assert result.message.endswith("; and 16 more")


def test_a_collision_is_an_event_and_a_lasting_marker_in_the_scene(star_logs):
    _, path = star_logs["too-large"]
    log = reader.read(path)
    assert log.separation["contacts"] >= 1
    collisions = [e for e in log.events if "collision" in e]
    assert collisions and " m (centres " in collisions[0]
    times, marked, outlines = [], [], 0
    with path.open("rb") as handle:  # protobuf keeps the entities' ids as plain bytes
        for _, _, message in make_reader(handle).iter_messages(topics=["/scene"]):
            times.append(message.log_time / 1e9)
            marked.append(b"collision/1" in message.data)
            outlines += b"body/r1" in message.data
    first = float(collisions[0].split(" s:")[0].removeprefix("t = "))
    # From the first frame at or after the contact on, every /scene message carries the marker
    # (after a seek Foxglove shows only the latest message of a topic).
    assert marked == [t >= first - 1e-9 for t in times]
    assert outlines == len(times)  # each robot's body outline, in every message


def test_the_same_discs_on_a_wider_circle_pass(star_logs):
    _, path = star_logs["wider"]
    done = cli("check", str(path))
    assert done.returncode == 0, done.stdout


@pytest.mark.skipif(not VERIFIER.exists() or shutil.which("node") is None,
                    reason="the shared mcap-verify tool and Node.js are not on this machine")
def test_a_log_with_collisions_passes_the_independent_verifier(star_logs):
    _, path = star_logs["too-large"]
    result = subprocess.run([str(VERIFIER), str(path), "--strict"], capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]


def test_a_sweep_reports_each_trials_smallest_gap_and_its_collisions(tmp_path):
    spec_file = tmp_path / "sweep.yaml"
    spec_file.write_text(f"base: {STAR}\ntrials: 2\nseed: 1\nvary:\n"
                         "  team.radius: {grid: [0.3, 1.3]}\n"
                         "  simulation.duration: {grid: [3]}\n"
                         "  simulation.dt: {grid: [0.002]}\n"
                         "  criteria.after: {grid: [2]}\n")
    sweeprun.run(sweep.load(spec_file), tmp_path / "out", keep_logs="none")
    with (tmp_path / "out" / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    by_radius = {r["team.radius"]: r for r in rows}
    assert float(by_radius["0.3"]["min_separation"]) > 0.5
    assert by_radius["0.3"]["contacts"] == "0"
    assert float(by_radius["1.3"]["min_separation"]) < 0
    assert int(by_radius["1.3"]["contacts"]) >= 1
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "## Separation" in summary and "1 of them had a collision" in summary


def test_clearances_hold_every_steps_closest_pair_and_the_instant_nearest_otherwise():
    rng = np.random.default_rng(3)
    points = rng.uniform(-3, 3, (6, 9, 2))
    radius = rng.uniform(0, 0.2, 9)
    instant = separation.nearest(points, radius)
    gap = instant.min_gap - rng.uniform(0, 0.5, 6)  # a closer pass between the samples
    pair = np.sort(np.stack([rng.permutation(9)[:2] for _ in range(6)]), axis=1)
    found, partner = clearance(points, radius, gap, pair)
    np.testing.assert_array_equal(found.min(axis=1), gap)  # the team's worst is never missed
    for f in range(6):
        i, j = pair[f]
        assert found[f, i] == found[f, j] == gap[f]
        assert partner[f, i] == j and partner[f, j] == i
        others = np.setdiff1d(np.arange(9), pair[f])
        np.testing.assert_array_equal(found[f, others], instant.gap[f, others])


def test_a_lone_robot_has_no_separation_in_its_log(tmp_path):
    loaded = scenario.load(STAR, [*SHORT, "graph.topology=null", "graph.edges=[]",
                                  "robots=[{id: r1, x: 5, y: 0, theta: 0}]",
                                  "mission.spacing=[]", "criteria.spacing=null",
                                  "criteria.separation=null"])
    result = engine.simulate(loaded.problem)
    assert np.isinf(result.min_gap).all()


def test_the_run_summary_names_the_closest_pass_of_case_4_even_without_a_floor(tmp_path):
    # The observation: the paper's own case 4 has r2 and r3 pass 0.21 m apart at about
    # t = 0.65 s; real robots of 0.2 m radius would have collided there.
    from escortctl.reports.summary import verdict_lines

    loaded = scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml",
                           ["simulation.duration=1", "criteria.after=0.5"])
    report = runner.run(loaded, None)
    assert report.separation is not None
    assert report.separation.pair == ("r2", "r3") and 0.2 < report.separation.gap < 0.22
    assert report.separation.time == pytest.approx(0.645, abs=0.01)
    line = next(x for x in verdict_lines(report) if "separation" in x)
    assert line.startswith("-     separation: closest 0.214 m (r2-r3 at t = 0.645 s, every step)")
    # A floor's verdict on the run's closest pair gives that step's time, from the run and
    # from its log alike (it gave the time of the frame after it, 0.66 s).
    floored = scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml",
                            ["simulation.duration=1", "criteria.after=0.5",
                             "criteria.separation=0.3"])
    log = tmp_path / "c4.mcap"
    judged = runner.run(floored, log).judged
    for verdicts in (judged.verdicts, reader.read(log).judged().judged.verdicts):
        times = {v.subject: v.time for v in verdicts if v.criterion == "separation"}
        assert times["r2"] == times["r3"] == report.separation.time
    floor = scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml",
                          ["simulation.duration=1", "criteria.after=0.5", "team.radius=0.2"])
    report = runner.run(floor, None)
    assert report.separation is not None and report.separation.contacts == 1


def test_bodies_that_overlap_at_the_start_are_warned_with_their_line(tmp_path):
    path = tmp_path / "overlap.yaml"
    path.write_text(STAR.read_text().replace("{id: r2, x: 3.83, y: -3.21",
                                             "{id: r2, x: 4.7, y: -0.2"))
    done = cli("validate", str(path))
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stderr.splitlines() if "overlapping" in x)
    assert line.startswith(f"{path}:13:5: warning: robots[1]: robots r1 and r2 start overlapping")
    assert "radii 0.3 + 0.3 (a collision at t = 0)" in line


def test_a_separation_floor_of_0_means_no_contact(star_logs):
    # An error's tolerance must be above 0; a floor of 0 (no contact) is meaningful.
    _, touching = star_logs["too-large"]
    _, apart = star_logs["fits"]
    done = cli("check", str(touching), "--set", "criteria.separation=0")
    assert done.returncode == 1 and "separation r" in done.stdout.splitlines()[-2]
    done = cli("check", str(apart), "--set", "criteria.separation=0")
    assert done.returncode == 0, done.stdout


def test_bodies_without_a_floor_are_judged_on_no_contact(tmp_path):
    # A PASS is a promise that the robots did not collide: with bodies and no floor set, the
    # floor is 0. Points without a floor have no separation verdict.
    case4 = ROOT / "scenarios" / "paper" / "case-4.yaml"
    short = ["simulation.duration=1", "criteria.after=0.5", "criteria.radius=null",
             "criteria.angular_velocity=null", "criteria.spacing=null",
             "criteria.estimation=null"]
    points = runner.run(scenario.load(case4, short), None)
    assert "separation" not in points.judged.by_criterion and points.judged.passed
    touching = runner.run(scenario.load(case4, [*short, "team.radius=0.2"]), None)
    verdict = touching.judged.by_criterion["separation"]
    assert not verdict.passed and verdict.worst.tolerance == 0.0
    assert not touching.judged.passed
    # A floor given is that floor.
    given = runner.run(scenario.load(case4, [*short, "team.radius=0.05",
                                             "criteria.separation=0.2"]), None)
    assert given.judged.by_criterion["separation"].worst.tolerance == 0.2


TUNNEL = """name: tunnel4
robots: {count: 4, seed: 7, box: [-10, 10, -10, 10]}
team: {radius: 0.03}
graph: {topology: complete}
target: {trajectory: {x: 0.5*t, y: 0}, links: {r1: 1.0}}
mission: {radius: 5.0, angular_velocity: 1.0, spacing: even}
actuators: {v_max: 30, w_max: 60}
simulation: {duration: 1.2, dt: 0.02, log_rate: 50}
criteria: {separation: 0.0}
"""


def test_a_floor_met_at_the_steps_by_less_than_a_step_travels_is_not_verified(tmp_path):
    # Found by an audit: at dt = 0.02 r1 (8.7 m/s) passed through r2 between two steps, gap
    # -0.022 m at t = 1.0137 s, while every step showed 0.0038 m or more; at dt = 0.001 the
    # contact is at the steps.
    path = tmp_path / "tunnel.yaml"
    path.write_text(TUNNEL)
    log = tmp_path / "tunnel.mcap"
    done = cli("run", "-q", str(path), "-o", str(log))
    line = next(x for x in done.stdout.splitlines() if "separation" in x)
    assert line.startswith("FAIL  separation: closest 0.00376 m at a step, 0.00376 m above "
                           "the floor, but a robot moved up to 0.6 m in one step"), line
    checked = cli("check", str(log))
    assert checked.returncode == 1 and "lower simulation.dt" in checked.stdout
    fine = cli("check", "--no-log", str(path), "--set", "simulation.dt=0.001")
    assert fine.returncode == 1 and "separation r1 to r2 closest -0.0232 < 0 m" in fine.stdout


@examples(max_examples=300, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=8, max_size=8))
def test_a_pass_between_two_steps_is_within_half_the_pairs_travel_of_the_steps(values):
    # The bound behind Samples.step_travel: for a relative motion from d0 to d1 along a
    # segment, the closest distance is at least min(|d0|, |d1|) - |d1 - d0| / 2.
    a0, a1, b0, b1 = (np.array(values[k:k + 2]) for k in range(0, 8, 2))
    d0, d1 = a0 - b0, a1 - b1
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    closest = np.hypot(*(d0 + s * (d1 - d0)).T).min()
    travel = max(np.hypot(*(a1 - a0)), np.hypot(*(b1 - b0)))
    assert closest >= min(np.hypot(*d0), np.hypot(*d1)) - travel - 1e-9


def test_the_engines_closest_pass_holds_where_the_samples_stop_before_it():
    # Found by a review: a run stopped (SIGTERM, a failure) after its closest pass and before
    # the next sample had that pass in the engine's record only; its verdict read the samples'
    # larger gap (a floor between the two passed), and the exact time went to another gap.
    loaded = scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml",
                           ["simulation.duration=1", "criteria.after=0.5",
                            "criteria.separation=0.3"])
    report = runner.run(loaded, None)
    samples = report.judged.samples
    assert samples.closest_pair == (1, 2) and samples.closest_time == pytest.approx(0.645)
    frames = int(np.searchsorted(samples.t, 0.6))  # (stopped at 0.62 s: before the pass)
    cut = {f.name: value[:frames] if isinstance(value, np.ndarray) and f.name != "body_radius"
           and value.shape[:1] == (samples.t.size,) else value
           for f in dataclasses.fields(samples) for value in [getattr(samples, f.name)]}
    early = judge(Samples(**cut), Mission.of(loaded.problem))
    by = {v.subject: v for v in early.verdicts if v.criterion == "separation"}
    for robot, other in (("r2", "r3"), ("r3", "r2")):
        assert by[robot].worst == samples.closest_gap and by[robot].partner == other
        assert by[robot].time == samples.closest_time and not by[robot].passed
    assert by["r1"].worst > samples.closest_gap  # (the others keep their own)


def test_the_closest_pass_is_not_a_verdict_of_a_robot_that_had_failed():
    # Found by a review: r2 passed 6 mm from r1's stopped body at 3.3 s, 2.3 s after r1 failed;
    # the pass fails r2, and r1 (not judged after it fails) kept its own closest, 0.716 m.
    loaded = scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml", [
        "simulation.duration=4", "criteria.after=3", "criteria.separation=0.3",
        "criteria.radius=null", "criteria.angular_velocity=null", "criteria.spacing=null",
        "criteria.estimation=null", "failures=[{robot: r1, at: 1.0}]"])
    judged = runner.run(loaded, None).judged
    assert judged.samples.closest_pair == (0, 1) and judged.samples.closest_time > 3
    by = {v.subject: v for v in judged.verdicts}
    assert by["r2"].worst == judged.samples.closest_gap and by["r2"].partner == "r1"
    assert by["r1"].passed and by["r1"].worst > 0.7 and by["r1"].time < 1
