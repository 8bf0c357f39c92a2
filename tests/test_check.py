"""check, plot and animate, all from logs: known settling times, failures, unreadable logs."""

import json
import struct
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from escortctl import engine, run, scenario
from escortctl.evaluation import measures as evaluation
from escortctl.evaluation.judged import Mission, judge
from escortctl.evaluation.samples import Samples
from escortctl.log import reader as logreader
from escortctl.log.writer import Recorder
from escortctl.reports import check, plot
from escortctl.reports.animation import animate, frame_indices

from .commandline import cli, process
from .conftest import PAPER, ROOT


def test_settling_time_definition():
    t = np.arange(6) * 1.0
    values = np.array([[5, 0, 0], [5, 5, 0], [0, 5, 0], [5, 0, 0], [0, 0, 0], [0, 0, 5]],
                      dtype=float)
    np.testing.assert_array_equal(evaluation.settling_time(t, values, 1.0)[:2], [4.0, 3.0])
    assert np.isnan(evaluation.settling_time(t, values, 1.0)[2])  # outside at the end: never
    assert evaluation.settling_time(t, np.zeros((6, 1)), 1.0)[0] == 0.0
    assert np.isnan(evaluation.settling_time(t, np.full((6, 1), np.nan), 1.0)[0])


def synthetic_log(path, radius_settles=2.0, estimate_settles=1.5):
    """A log of case 1 whose robots sit on the exact formation, except that every radius is
    R + 0.5 until ``radius_settles`` and r2's estimate is 0.1 m off until ``estimate_settles``.
    """
    loaded = scenario.load(PAPER / "case-1.yaml", ["simulation.duration=4",
                                                     "criteria.after=1"])
    problem = loaded.problem
    recorder = Recorder(path, loaded)
    slots = -2 * np.pi * np.arange(3) / 3
    steps = problem.steps
    for k in range(0, steps + 1, problem.log_every):
        t = k * problem.dt
        target = np.array([2 * t, 0.5 * t])
        velocity = np.array([2.0, 0.5])
        phi = slots + problem.gains.angular_velocity * t
        r = problem.gains.radius + (0.5 if t < radius_settles - 1e-9 else 0.0)
        # Each robot moves with the target and around it at w_d: its velocity, so its
        # heading and v, follow (the bearing rate is judged from them).
        w_d = problem.gains.angular_velocity
        moving = velocity + r * w_d * np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        pose = np.stack([target[0] + r * np.cos(phi), target[1] + r * np.sin(phi),
                         np.arctan2(moving[:, 1], moving[:, 0])], axis=-1)[None]
        estimate = np.broadcast_to(target, (1, 3, 2)).copy()
        if t < estimate_settles - 1e-9:
            estimate[0, 1, 0] += 0.1
        v = np.hypot(moving[:, 0], moving[:, 1])[None]
        frame = engine.Frame(k, t, pose, v, v / 3, estimate, estimate * 0 + velocity, target,
                             velocity)
        recorder.write(frame)
    nothing = judge(Samples.empty(problem.n), Mission.of(problem))  # no verdicts recorded
    recorder.finish(engine.Result(steps, np.zeros((1, 3)), np.zeros((1, 3))), nothing, "numpy")
    return path


def test_known_settling_times_from_a_synthetic_log(tmp_path):
    path = synthetic_log(tmp_path / "synthetic.mcap")
    result = check.check_log(path)
    assert result.outcome == check.FAIL
    by = {(v.criterion, v.subject): v for v in result.verdicts}
    for rid in ("r1", "r2", "r3"):
        assert by[("radius", rid)].settling_time == pytest.approx(2.0)
        assert by[("radius", rid)].worst == pytest.approx(0.5)
        assert not by[("radius", rid)].passed
        assert by[("angular_velocity", rid)].worst < 1e-9
    assert by[("estimation", "r2")].settling_time == pytest.approx(1.5)
    assert by[("estimation", "r1")].settling_time == 0.0
    assert by[("spacing", "r1-r2")].worst < 1e-9
    # radius for every robot, and r2's estimate between 1 s and 1.5 s
    assert "4 of 11 criteria failed: radius r1 worst 0.5 > 0.05 m after 1 s (settled 2 s)" in (
        result.message)
    later = check.check_log(path, ["criteria.after=2"])
    assert later.outcome == check.PASS, later.message


@pytest.fixture(scope="module")
def short_case4(tmp_path_factory):
    """Case 4 cut to 6 s with criteria from 5 s: the circular velocity (5.5 s) and the
    spacing (5.8 s) have not settled yet, so it must fail."""
    folder = tmp_path_factory.mktemp("short")
    result = cli("check", str(PAPER / "case-4.yaml"), "--set", "simulation.duration=6",
                 "--set", "criteria.after=5", "--junit", str(folder / "report.xml"), cwd=folder)
    return folder, result


SHORT = ["simulation.duration=6", "criteria.after=5"]


def short_log(folder):
    """Where check kept the log of the short run: runs/<name>-<tag of the overrides>.check.mcap,
    never the runs/<name>.mcap of escortctl run."""
    path = folder / run.default_log_path("paper-case-4", SHORT, "check")
    assert path.name == f"paper-case-4-{run.overrides_tag(SHORT)}.check.mcap"
    return path


def test_failing_run_exits_1_with_the_reason_in_one_line(short_case4):
    folder, result = short_case4
    assert result.returncode == 1, result.stderr
    (line,) = [s for s in result.stdout.splitlines() if s.startswith("FAIL ")]
    assert "criteria failed: angular_velocity r1 worst" in line and "(settled 5.46 s)" in line
    assert result.stdout.strip().endswith("0 passed, 1 failed, 0 unreadable")
    root = ET.parse(folder / "report.xml").getroot()
    assert root.tag == "testsuites" and int(root.get("failures")) >= 3
    failures = root.findall(".//failure")
    assert any("tolerance 0.05, settled 5.46 s" in f.get("message") for f in failures)
    assert int(root.get("tests")) == len(root.findall(".//testcase")) == 11


def test_criteria_can_be_changed_on_a_log_only(short_case4):
    folder, _ = short_case4
    log = short_log(folder)
    assert logreader.read(log).overrides == ["simulation.duration=6", "criteria.after=5"]
    relaxed = cli("check", str(log), "--set", "criteria.after=5.9", cwd=folder)
    assert relaxed.returncode == 0, relaxed.stdout
    usage = cli("check", str(log), "--set", "control.k1=3")
    assert usage.returncode == 2 and "only criteria.* can be changed" in usage.stderr
    as_json = json.loads(cli("check", str(log), "--json").stdout)
    assert as_json["passed"] is False and as_json["targets"][0]["run_status"] == "completed"
    assert {c["criterion"] for c in as_json["targets"][0]["criteria"]} == {
        "radius", "angular_velocity", "spacing", "estimation"}


def test_unreadable_targets_exit_2(short_case4, tmp_path):
    folder, _ = short_case4
    data = (short_log(folder)).read_bytes()
    (tmp_path / "truncated.mcap").write_bytes(data[: len(data) // 2])
    damaged = bytearray(data)
    damaged[len(data) // 3: len(data) // 3 + 64] = b"\0" * 64
    (tmp_path / "corrupt.mcap").write_bytes(bytes(damaged))
    (tmp_path / "empty.mcap").write_bytes(b"")
    # A byte of the summary (the indexes) flipped: the footer's CRC says so, where reading
    # through the index would return wrong data without a word.
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    flipped = bytearray(data)
    flipped[summary_start + 40] ^= 0x01
    (tmp_path / "summary.mcap").write_bytes(bytes(flipped))
    from mcap.writer import Writer

    with (tmp_path / "foreign.mcap").open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, 1, b"{}", 1)
        writer.finish()
    bad_scenario = tmp_path / "bad.yaml"
    bad_scenario.write_text((PAPER / "case-4.yaml").read_text().replace("k1: 5", "k1: -5"))
    for name, reason in [("truncated.mcap", "truncated"), ("corrupt.mcap", "corrupt"),
                         ("empty.mcap", "not an MCAP file"), ("summary.mcap", "summary's CRC"),
                         ("foreign.mcap", "no /escort/state"),
                         ("missing.mcap", "no such file"), ("bad.yaml", "control.k1")]:
        result = cli("check", str(tmp_path / name), cwd=tmp_path)
        assert result.returncode == 2, (name, result.stdout, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and reason in lines[0], (name, lines)
        assert "Traceback" not in result.stderr
    plotted = cli("plot", str(tmp_path / "corrupt.mcap"), "-o", str(tmp_path))
    assert plotted.returncode == 2 and "corrupt" in plotted.stderr


def test_parallel_check_of_several_scenarios(tmp_path):
    # A process of its own: -j forks its workers, which should not be pytest's.
    result = process("check", str(PAPER / "estimation-*.yaml"), "-j", "2", "--set",
                     "simulation.duration=3", "--set", "criteria.after=2", cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip().endswith("2 passed, 0 failed, 0 unreadable")
    settings = ["simulation.duration=3", "criteria.after=2"]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        run.default_log_path(f"paper-estimation-{k}", settings, "check").name for k in (1, 2)]


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_every_panel_renders(short_case4, tmp_path, fmt):
    folder, _ = short_case4
    log = logreader.read(short_log(folder))
    panels = plot.panels() if fmt == "png" else ("sheet",)
    written = plot.render(log, tmp_path, panels, fmt)
    assert [p.name for p in written] == [f"{log.path.stem}-{p}.{fmt}" for p in panels]
    assert all(p.stat().st_size > 10_000 for p in written)
    if fmt == "png":
        with Image.open(tmp_path / f"{log.path.stem}-sheet.png") as image:
            assert image.size[0] > 1000


def test_animation_frames(short_case4, tmp_path):
    folder, _ = short_case4
    log = logreader.read(short_log(folder))
    short = logreader.Log(**{**log.__dict__, **{k: getattr(log, k)[:51] for k in (
        "t", "pose", "v", "w", "estimate", "velocity_estimate", "target", "target_velocity")}})
    assert len(frame_indices(short.t, speed=2.0)) == 11  # 1 s at 0.1 s per frame
    out = animate(short, tmp_path / "a.gif", speed=2.0)
    with Image.open(out) as gif:
        assert gif.n_frames == 11
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(10)
        last = np.asarray(gif.convert("RGB"))
    assert (first != last).any()
    assert not list(tmp_path.glob(".*partial*"))


def test_only_checks_own_run_may_take_the_kernel_as_plain_python(monkeypatch):
    # A process whose kernel is plain Python cannot compile it for a later run: one that
    # checks several scenarios in turn never asks for it (escortctl.engine.plain).
    seen: list[bool] = []

    def recorded(path, *args, on_notice=None, alone=False):
        seen.append(alone)
        return check.TargetResult(path, check.PASS, "")

    monkeypatch.setattr(check, "run_scenario", recorded)
    one, two = str(PAPER / "case-1.yaml"), str(PAPER / "case-2.yaml")
    check.check_targets([one], [], 1, log=False, on_notice=print)
    check.check_targets([one, two], [], 1, log=False, on_notice=print)
    assert seen == [True, False, False]


def test_check_says_the_runs_warnings_and_not_its_failure_twice(tmp_path):
    # The run's warning events were in its log but not in check's report: a coarse dt whose
    # turns the step cannot resolve (case 4 at 0.02 s passes every criterion), collisions
    # without a separation floor. Now WARNING lines (three, then a count) and --json's
    # "warnings"; a failed run's non-finite warning is its failure line, not said again.
    log = tmp_path / "coarse.mcap"
    cli("run", PAPER / "case-4.yaml", "--set", "simulation.dt=0.02", "--set",
        "simulation.duration=2", "--set", "criteria.after=1", "-o", log)
    text = cli("check", log).stdout.splitlines()
    warned = [line for line in text if line.startswith("   WARNING ")]
    assert len(warned) == 1 and "robot r3 turned up to 8.44 rad in one step" in warned[0]
    # Its criteria (all met over 20 s) are of the step's aliased motion: no pass, said last.
    assert text[-2].startswith(f"FAIL {log}: ") and "; step too coarse: a robot turned up to " \
        "8.44 rad in one step, more than half a turn, which the fixed step cannot" in text[-2]
    report = json.loads(cli("check", log, "--json").stdout)
    assert report["targets"][0]["warnings"] == [warned[0].removeprefix("   WARNING ")]
    cli("check", log, "--junit", tmp_path / "report.xml")  # and in JUnit, the suite's stderr
    (suite,) = ET.parse(tmp_path / "report.xml").getroot().findall("testsuite")
    assert suite.find("system-err").text == warned[0].removeprefix("   ")
    # What fails it beside the verdicts is a case of its own, and in --json's problems.
    (coarse,) = [c for c in suite.findall("testcase") if c.get("name") == "step too coarse"]
    assert coarse.find("failure").get("type") == "target"
    assert int(suite.get("failures")) == 1 + sum(
        c.find("failure") is not None and c.find("failure").get("type") == "criterion"
        for c in suite.findall("testcase"))
    assert [p.split(":")[0] for p in report["targets"][0]["problems"]] == ["step too coarse"]
    assert json.loads(cli("check", PAPER / "case-4.yaml", "--no-log", "--json", "--set",
                          "simulation.duration=2", "--set", "criteria.after=1").stdout
                      )["targets"][0]["warnings"] == []
    failed = tmp_path / "runaway.mcap"  # (v overflows at 2.945 s: a warning event, too)
    cli("run", PAPER / "case-4.yaml", "--set", "target.trajectory.x=exp(120*t)", "--set",
        "simulation.duration=3.2", "--set", "criteria.after=1",
        "--allow-assumption-violations", "-o", failed)
    assert any(": warning: non-finite" in e for e in logreader.read(failed).events)
    assert json.loads(cli("check", failed, "--json").stdout)["targets"][0]["warnings"] == []
    crowded = cli("check", ROOT / "scenarios" / "examples" / "star-bodies.yaml", "--set",
                  "team.radius=1.3", "--set", "simulation.duration=2", "--set",
                  "criteria.after=1", "--no-log").stdout.splitlines()
    assert [line for line in crowded if line.startswith("   WARNING ")][-1].startswith(
        "   WARNING and ")
