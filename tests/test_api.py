"""The Python API (issue 15): the same numbers as the command line, logs read back exactly,
scenarios from dicts and overrides, batches on the batch axis, tables and their exports
round-tripping, and ``escortctl show`` / ``export``."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import yaml

import escortctl as ec
from escortctl.api import writing
from escortctl.reports import check as checking

from .commandline import cli, python_output
from .conftest import PAPER, ROOT, state_dict

#: Case 4, short: 2,000 numpy steps (a fraction of a second).
SHORT = {"simulation.duration": 2, "criteria.after": 1}
#: Shorter still, for the tests that run several.
SHORTER = {"simulation.duration": 1, "criteria.after": 0.5}
ARRAYS = ("t", "pose", "v", "w", "estimate", "velocity_estimate", "target", "target_velocity",
          "active", "saturated", "edge_index", "edge_delta", "edge_active", "min_separation",
          "min_separation_pair", "radius", "bearing", "bearing_rate", "edge_error",
          "spacing_error", "peak_speed", "peak_turn_rate")


def same_run(a: ec.Run, b: ec.Run) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.robot_ids == b.robot_ids and a.edges == b.edges
    assert (a.status, a.reason, a.engine) == (b.status, b.reason, b.engine)
    assert [(e.t, e.level, e.message, e.member, e.pair, e.where) for e in a.events] == [
        (e.t, e.level, e.message, e.member, e.pair, e.where) for e in b.events]


@pytest.fixture(scope="module")
def case4() -> ec.Scenario:
    return ec.load_scenario(PAPER / "case-4.yaml", SHORT)


@pytest.fixture(scope="module")
def logged(case4, tmp_path_factory) -> ec.Run:
    """Case 4, short, simulated in memory with its log written too."""
    return ec.simulate(case4, log=tmp_path_factory.mktemp("api") / "c4.mcap")


def test_import_is_cheap_and_the_names_are_there():
    code = ("import sys, escortctl as ec\n"
            "assert not {'numpy', 'pydantic', 'pandas'} & set(sys.modules), sys.modules\n"
            "names = [n for n in ec.__all__ if n != '__version__']\n"
            "assert all(callable(getattr(ec, n)) for n in names)\n"
            "print(sorted(names))\n")
    said = python_output(code)
    assert "load_scenario" in said and "read_log" in said
    import escortctl.sweep.spec  # noqa: F401  # binds ec.sweep to the subpackage: still callable

    assert callable(ec.sweep)


def test_simulate_gives_the_numbers_of_escortctl_run(logged, tmp_path):
    """``escortctl run`` with the same --set, read back; and the API's own log read back."""
    settings = [f"--set={k}={v}" for k, v in SHORT.items()]
    done = cli("run", str(PAPER / "case-4.yaml"), *settings, "-o", str(tmp_path / "cli.mcap"))
    assert done.returncode == 0, done.stderr
    from_cli = ec.read_log(tmp_path / "cli.mcap")
    same_run(logged, from_cli)
    same_run(logged, ec.read_log(logged.log))
    memory = ec.simulate(ec.load_scenario(PAPER / "case-4.yaml", SHORT))
    same_run(memory, logged)
    assert memory.log is None
    assert ec.check(memory).verdicts == ec.check(from_cli).verdicts
    assert ec.check(from_cli).message == checking.check_log(from_cli.log).message
    # The peaks of every step, as the run summary prints them (the frames' can miss them:
    # case 4's r3 asks for 268 rad/s between two frames).
    peaks = [line.split("│")[-3:-1] for line in done.stdout.splitlines() if "│ r" in line]
    assert [[f"{v:.3g}", f"{w:.3g}"] for v, w in zip(memory.peak_speed, memory.peak_turn_rate,
                                                     strict=True)] == [
        [cell.strip() for cell in row] for row in peaks]
    assert (memory.peak_turn_rate > np.abs(memory.w).max(axis=0)).any()


def test_read_log_equals_the_frames_and_the_logs_own_fields(logged):
    from escortctl.log import reader

    raw = reader.read(logged.log)
    assert np.array_equal(logged.pose, raw.pose) and np.array_equal(logged.t, raw.t)
    assert logged.x.shape == (101, 3) and logged.estimate.shape == (101, 3, 2)
    assert logged.target.shape == (2 * 50 + 1, 2) and logged.edge_error.shape == (101, 2)
    # The convenience fields the recorder wrote are what the Run computes.
    from mcap.reader import make_reader

    with open(logged.log, "rb") as handle:
        states = [state_dict(m.data, c.message_encoding, s.data)
                  for s, c, m in make_reader(handle).iter_messages(topics=["/escort/state"])]
    # The log has them as float32 (issue 17: derived, for plots), which protobuf's JSON
    # mapping prints to 7 digits.
    for name, key in (("radius", "radius"), ("bearing", "phi"), ("bearing_rate", "phi_dot"),
                      ("spacing_error", "spacing_error")):
        field = np.array([[r[key] for r in s["robots"]] for s in states])
        np.testing.assert_allclose(getattr(logged, name), field, rtol=3e-7, atol=1e-30)
    edge = np.array([[e["error"] for e in s["edges"]] for s in states])
    np.testing.assert_allclose(logged.edge_error, edge, rtol=3e-7, atol=1e-30)
    assert logged.min_separation.shape == (101,) and np.isfinite(logged.min_separation).all()


def test_scenarios_overrides_and_errors(case4):
    wider = case4.with_overrides({"mission.radius": 4, "robots.0.theta": "90deg"})
    assert case4.model.mission.radius == 3.0 and wider.model.mission.radius == 4.0
    assert wider.model.robots[0].theta == pytest.approx(np.pi / 2)
    assert wider.overrides[-2:] == ("mission.radius=4", "robots.0.theta=90deg")
    assert case4.with_overrides(["mission.radius=4"]).model == wider.with_overrides(
        {"robots.0.theta": "pi/2"}).model
    with pytest.raises(ec.ScenarioError) as bad:
        ec.load_scenario(PAPER / "case-4.yaml", {"control.k1": -1})
    from escortctl.reports.validation import validate

    _, lines = validate(PAPER / "case-4.yaml", ["control.k1=-1"], False)
    # the command line's line, in Python's words for what the caller set
    assert str(bad.value) == lines[0].text.replace("(set with --set)", "(set by the overrides)")
    assert bad.value.issues[0].path == ("control", "k1")
    # An override that is no PATH=VALUE, in Python's words too.
    with pytest.raises(ec.ScenarioError, match=r"overrides 'control\.k1': expected path=value"):
        case4.with_overrides(["control.k1"])
    # A refused run names its arguments as Python gives them, under a public name.
    with pytest.raises(ec.RefusedError, match=r"more than max_work=10; .* or raise max_work$"):
        ec.simulate(case4, max_work=10)
    # A log folder whose name holds an option's is named as it is (python_words rewrote it).
    with pytest.raises(ec.RefusedError, match=r"x--max-log-size does not exist"):
        ec.simulate(case4, log=ROOT / "runs" / "x--max-log-size" / "m.mcap")
    for bad in ("abc", -1, float("nan")):  # ('abc' was a TypeError from a comparison)
        with pytest.raises(ValueError, match=r"^max_work=.*: give a positive number"):
            ec.simulate(case4, max_work=bad)
    # A size that is not one, quoted as given, for a batch without logs too (it was taken).
    for batch in (case4, [case4, case4]):
        with pytest.raises(ValueError, match=r"^max_log_size='lots': expected a size such as "
                                             r"'500MB' or '4GB'$"):
            ec.simulate(batch, max_log_size="lots")
    with pytest.raises(ec.ScenarioError) as typo:
        ec.load_scenario(ROOT / "tests" / "bad" / "71-h-kind-typo.yaml")
    issue = typo.value.issues[0]
    assert issue.file.endswith("71-h-kind-typo.yaml") and issue.line and issue.column


def test_a_scenario_from_dicts_and_back_to_yaml(case4):
    again = ec.Scenario(yaml.safe_load(case4.to_yaml()))
    assert again.model == case4.model
    assert np.array_equal(again.problem.initial_pose, case4.problem.initial_pose)
    assert json.loads(case4.to_json()) == case4.to_dict()
    resolved = case4.to_dict()
    assert resolved["disturbances"]["seed"] == 0 and resolved["control"]["k1"] == 5.0
    assert ec.Scenario(resolved, name="renamed").name == "renamed"
    with pytest.raises(ec.ScenarioError) as bad:
        ec.Scenario({**resolved, "mission": {**resolved["mission"], "radius": -2}})
    assert str(bad.value) == "<Scenario>: mission.radius: must be > 0 (got -2)"


def test_a_batch_runs_in_one_engine_call_and_equals_the_runs_alone(case4, monkeypatch):
    import escortctl.engine

    case4 = case4.with_overrides(SHORTER)
    members = [case4.with_overrides({"robots.0.x": x, "disturbances.seed": s})
               for x, s in ((-2, 0), (1, 5), (4, 9))]
    other = case4.with_overrides({"control.k1": 4})
    calls = []
    real = escortctl.engine.simulate

    def counted(problem, pose=None, **kw):
        calls.append(None if pose is None else pose.shape[0])
        return real(problem, pose, **kw)

    monkeypatch.setattr(escortctl.engine, "simulate", counted)
    runs = ec.simulate([*members, other])
    assert sorted(calls) == [1, 3]  # the three poses together, the other gain alone
    monkeypatch.setattr(escortctl.engine, "simulate", real)
    for batched, member in zip(runs, [*members, other], strict=True):
        alone = ec.simulate(member)
        for name in ("pose", "v", "w", "estimate", "radius", "min_separation"):
            np.testing.assert_allclose(getattr(batched, name), getattr(alone, name),
                                       rtol=1e-12, atol=1e-12, err_msg=name)
        assert ec.check(batched).passed == ec.check(alone).passed
        assert batched.scenario is member


def test_validation_warnings_are_python_warnings_and_dicts_have_no_lines(case4):
    with pytest.warns(ec.ScenarioWarning, match=r"case-4.yaml: warning: robots\[0\].theta: 90 "
                      r"rad is more than a full turn; if you meant degrees, write 90deg"):
        turned = case4.with_overrides({"robots.0.theta": 90})
    assert [w.line for w in turned.warnings] == [None]  # an override has no line of the file
    with pytest.warns(ec.ScenarioWarning) as said:
        from_dicts = ec.Scenario({**turned.to_dict(), "name": "dicts"})
    (issue,) = from_dicts.warnings
    assert (issue.file, issue.line, issue.column) == ("<Scenario>", None, None)
    assert [str(w.message) for w in said] == [str(issue)]


def test_a_lone_robots_separation_is_not_judged_the_same_in_memory_and_in_its_log(tmp_path):
    alone = ec.Scenario({
        "name": "solo", "robots": [{"id": "a", "x": 2, "y": 0, "theta": 0}],
        "graph": {"edges": []}, "target": {"trajectory": {"x": "0", "y": 0}, "links": {"a": 1}},
        "mission": {"radius": 2, "angular_velocity": 1}, "criteria": {"radius": 0.5,
                                                                      "separation": 0.5},
        "simulation": {"duration": 0.5, "dt": 0.001, "log_rate": 10}})
    run = ec.simulate(alone, log=tmp_path / "solo.mcap")
    in_memory, from_log = ec.check(run), ec.check(tmp_path / "solo.mcap")
    assert [v.criterion for v in in_memory.verdicts] == ["radius"]
    assert [(v.criterion, v.subject, v.passed) for v in in_memory.verdicts] == [
        (v.criterion, v.subject, v.passed) for v in from_log.verdicts]
    assert in_memory.passed == from_log.passed


def test_a_batch_member_that_diverges_leaves_the_others_their_runs():
    # One member's state goes non-finite at its first step (the huge gain at 2 km), which
    # stops the engine call for the whole batch: each member is then run alone.
    base = ec.Scenario({
        "name": "pair", "robots": [{"id": "a", "x": 2, "y": 0, "theta": "90deg"},
                                   {"id": "b", "x": -2, "y": 0, "theta": "-90deg"}],
        "graph": {"edges": [["a", "b"]]},
        "target": {"trajectory": {"x": "0", "y": 0}, "links": {"a": 1, "b": 1}},
        "mission": {"radius": 2, "angular_velocity": 1}, "control": {"k1": 1e306},
        "estimation": {"velocity": {"method": "exact"}},
        "simulation": {"duration": 0.002, "dt": 0.001, "log_rate": 1000}})
    bad = base.with_overrides({"robots.0.x": 2000})
    good, failed = ec.simulate([base, bad])
    alone = ec.simulate(base)
    assert (good.status, len(good.t)) == ("completed", 3)
    same_run(good, alone)
    assert failed.status == "failed" and "batch member" not in failed.reason
    assert failed.reason == ec.simulate(bad).reason


def test_each_batch_member_has_its_own_events():
    # Member 1's robots r1 and r2 start touching; member 0's never touch. Both saturate, each
    # with its own commands.
    base = ec.load_scenario(ROOT / "scenarios" / "examples" / "star-bodies.yaml",
                            {"simulation.duration": 1, "criteria.after": 0.5})
    with pytest.warns(ec.ScenarioWarning, match="start overlapping"):
        touching = base.with_overrides({"robots.1.x": 4.9, "robots.1.y": -0.2,
                                        "robots.2.x": 4.5, "robots.2.y": 0.5})
    runs = ec.simulate([base, touching])
    for batched, member in zip(runs, [base, touching], strict=True):
        alone = ec.simulate(member)
        assert [(e.t, e.level, e.message, e.member, e.pair) for e in batched.events] == [
            (e.t, e.level, e.message, e.member, e.pair) for e in alone.events]
    assert not any("collision" in e.message for e in runs[0].events)
    assert any(e.message.startswith("collision r1-r2") for e in runs[1].events)


def test_tables_exports_round_trip(logged, tmp_path):
    pd = pytest.importorskip("pandas")
    robots = logged.to_pandas(units=True)
    assert len(robots) == 101 * 3 and robots.columns[:4].tolist() == ["t_s", "robot", "x_m",
                                                                        "y_m"]
    assert logged.to_pandas().attrs["units"]["phi_dot"] == "rad/s"
    assert logged.edges_to_pandas().columns.tolist() == ["t", "i", "j", "delta", "error",
                                                         "active"]
    for what in ("robots", "edges", "target", "summary"):
        expected = logged.to_pandas(what, units=True)
        path = ec.export(logged, tmp_path / f"{what}.csv", what=what)
        read = pd.read_csv(path, keep_default_na=False, na_values=["nan"])
        pd.testing.assert_frame_equal(read, expected, check_dtype=False, rtol=0, atol=0)
        data = np.load(ec.export(logged, tmp_path / f"{what}.npz", what=what))
        assert list(data) == list(expected.columns)
        assert all(np.array_equal(data[c], expected[c].to_numpy(), equal_nan=True)
                   for c in expected.columns if expected[c].dtype.kind == "f")
        columns = json.loads((ec.export(logged, tmp_path / f"{what}.json", what=what))
                             .read_text())
        assert list(columns) == list(expected.columns) and len(columns["t_s" if what !=
                                                                      "summary" else
                                                                      "criterion"]) == len(
            expected)
    events = ec.export(logged, tmp_path / "events.csv", what="events")
    assert events.read_text().startswith("t_s,level,message\n")


def test_parquet_round_trips(logged, tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    for what in ("robots", "edges", "target"):
        path = ec.export(logged, tmp_path / f"{what}.parquet", what=what)
        pd.testing.assert_frame_equal(pd.read_parquet(path), logged.to_pandas(what, units=True),
                                      check_dtype=False, rtol=0, atol=0)


def test_missing_extras_say_what_to_install(logged, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(ec.MissingExtraError, match=r"pip install 'escortctl\[data\]'"):
        logged.to_pandas()
    with pytest.raises(ec.MissingExtraError, match=r"^--format parquet needs pyarrow"):
        ec.export(logged, tmp_path / "x.parquet")
    assert not (tmp_path / "x.parquet").exists()
    done = cli("export", str(logged.log), "-o", str(tmp_path / "y.pq"), "--format", "parquet")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == (
        f"{tmp_path / 'y.pq'}: --format parquet needs pyarrow, which is not installed; "
        "pip install 'escortctl[data]'")


def test_escortctl_export(logged, tmp_path):
    log = tmp_path / "run.mcap"
    log.write_bytes(logged.log.read_bytes())
    done = cli("export", str(log))
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"{tmp_path / 'run-robots.csv'}\n"
    lines = (tmp_path / "run-robots.csv").read_text().splitlines()
    assert len(lines) == 1 + 101 * 3 and lines[0].startswith("t_s,robot,x_m,y_m,theta_rad")
    refused = cli("export", str(log), "-o", str(log))
    assert refused.returncode == 2 and refused.stderr.startswith("escortctl export: -o ")
    assert log.read_bytes() == logged.log.read_bytes()
    missing = cli("export", str(tmp_path / "none.mcap"))
    assert missing.returncode == 2 and missing.stderr == f"{tmp_path / 'none.mcap'}: no such file\n"
    assert cli("export", str(log), "--what", "nope").returncode == 2
    assert cli("export", str(log), "--format", "npz", "-o", "-").returncode == 2
    stdout = cli("export", str(log), "--what", "target", "-o", "-")
    assert stdout.stdout.startswith("t_s,x_m,y_m,vx_m_per_s,vy_m_per_s,min_gap_m,min_gap_i,")
    assert writing.encode(logged.table("target", units=True), "csv").decode() == stdout.stdout
    unwritable = cli("export", str(log), "-o", str(tmp_path / "no" / "x.csv"))
    assert unwritable.returncode == 1 and "cannot write the export" in unwritable.stderr


def test_escortctl_show():
    done = cli("show", str(PAPER / "case-4.yaml"), "--set", "control.k1=3")
    assert done.returncode == 0, done.stderr
    assert ec.Scenario(yaml.safe_load(done.stdout)).model == ec.load_scenario(
        PAPER / "case-4.yaml", {"control.k1": 3}).model
    as_json = cli("show", str(PAPER / "case-4.yaml"), "--json")
    assert json.loads(as_json.stdout)["control"]["k1"] == 5.0
    bad = cli("show", str(PAPER / "case-4.yaml"), "--set", "mission.radius=-1")
    assert bad.returncode == 1 and "mission.radius: must be > 0" in bad.stderr
    # Random robots ({count, seed, box}) printed with a pydantic warning on stderr: its
    # discriminator met the model, not a dict, when serialising.
    random_team = cli("show", str(ROOT / "scenarios" / "examples" / "random-team.yaml"))
    assert random_team.returncode == 0 and random_team.stderr == "", random_team.stderr
    assert yaml.safe_load(random_team.stdout)["robots"]["count"] == 12


def test_check_a_path_and_only_criteria_on_a_run(logged):
    assert ec.check(logged.log).message == ec.check(logged).message.replace(
        str(logged.log), str(logged.log))
    assert not ec.check(logged, {"criteria.radius": 1e-9}).passed
    for target in (logged, logged.log):  # said in Python's words, not --set's
        with pytest.raises(ValueError, match=r"^control.k1=3: a run or a log is judged again "
                                             r"with other criteria.\* only"):
            ec.check(target, {"control.k1": 3})
    assert ec.check("nothing.txt").outcome == checking.ERROR


def test_check_takes_a_scenario_a_mapping_and_a_file_without_its_suffix(case4, logged,
                                                                         tmp_path):
    short = case4.with_overrides(SHORTER)
    sections = yaml.safe_load(short.to_yaml())
    in_memory = ec.check(ec.simulate(short)).message
    assert ec.check(short).message == in_memory  # it was "not a log or a scenario"
    assert ec.check(sections).message == in_memory
    assert ec.simulate(sections).t.size == ec.simulate(short).t.size  # (keys were paths)
    assert ec.check(case4, SHORTER).message == in_memory
    bad = ec.check({**sections, "contrl": 1})
    assert bad.outcome == checking.ERROR and "unknown key 'contrl'" in bad.message
    log = tmp_path / "run-log"
    log.write_bytes(logged.log.read_bytes())
    assert ec.check(log).message == ec.check(logged.log).message.replace(str(logged.log),
                                                                          str(log))
    with pytest.raises(TypeError, match="not int"):
        ec.check(42)
    with pytest.raises(TypeError, match="not int"):
        ec.simulate(42)
    # The other wrong calls a notebook makes say what to call instead.
    with pytest.raises(TypeError, match=r"not str: read a file with ec.load_scenario\(path\)"):
        ec.Scenario("case-4.yaml")
    with pytest.raises(TypeError, match=r"not dict: build one from sections with ec.Scenario"):
        ec.load_scenario(sections)
    with pytest.raises(TypeError, match="not Run"):
        ec.read_log(logged)


def test_a_bad_override_of_a_log_is_said_in_pythons_words_and_the_clis(logged):
    path = logged.log
    said = ec.check(path, {"criteria.radus": 1})
    assert said.outcome == checking.ERROR and said.message.endswith("(set by the overrides)")
    of_run = ec.check(ec.read_log(path), {"criteria.radus": 1})  # (the same on its Run)
    assert (of_run.outcome, of_run.message) == (said.outcome, said.message)
    with pytest.raises(ec.ScenarioError, match=r"radus.*\(set by the overrides\)$"):
        ec.read_log(path).judged({"criteria.radus": 1})  # (was a LogError, --set's words)
    result = cli("check", str(path), "--set", "criteria.radus=1")
    assert result.returncode == 2 and "(set with --set)" in result.stdout + result.stderr
    # Assumption 3 is said with the argument check takes.
    refused = ec.check(PAPER / "case-4.yaml", {"mission.angular_velocity": 0.5, **SHORTER})
    assert refused.message.endswith("(allow_assumption_violations=True to run anyway)")
    assert ec.check(PAPER / "case-4.yaml", {"mission.angular_velocity": 0.5, **SHORTER},
                    allow_assumption_violations=True).outcome != checking.ERROR


def test_sweep_returns_results_csv(tmp_path):
    pd = pytest.importorskip("pandas")
    (tmp_path / "s.yaml").write_text(f"base: {PAPER / 'case-4.yaml'}\ntrials: 2\nseed: 1\n"
                                     "vary:\n  robots: {random_box: [-10, 10, -10, 10]}\n")
    frame = ec.sweep(tmp_path / "s.yaml", overrides=SHORTER)
    kept = ec.sweep(tmp_path / "s.yaml", tmp_path / "out", overrides=SHORTER,
                    keep_logs="none")
    csv = pd.read_csv(tmp_path / "out" / "results.csv")
    settling = [c for c in csv.columns if c.endswith(".settling_time")]
    # results.csv's table, each settling time a float: never (as the CSV says) is inf.
    assert all(frame[c].dtype == float for c in settling)
    never = np.array([(csv[c] == "never").to_numpy() for c in settling])
    assert never.any()  # (this short run has some to read)
    assert np.array_equal(never, np.array([np.isposinf(frame[c]) for c in settling]))
    pd.testing.assert_frame_equal(frame.drop(columns=settling), csv.drop(columns=settling))
    pd.testing.assert_frame_equal(frame, kept)
    runs = ec.simulate(ec.load_sweep(tmp_path / "s.yaml", SHORTER))
    assert [ec.check(r).passed for r in runs] == frame["passed"].tolist()
    assert [r.scenario.model.disturbances.seed for r in runs] == frame["seed"].tolist()
    # sweep --set: the base changed first, and a sweep of its own (--resume refuses it).
    from escortctl.sweep import spec

    plain = spec.load(tmp_path / "s.yaml")
    changed = spec.load(tmp_path / "s.yaml", ["control.k1=4"])
    assert plain.fingerprint != changed.fingerprint
    assert spec.draw(changed, 0).overrides[:1] == ("control.k1=4",)
    done = cli("sweep", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "out"), "--resume",
                  "--set", "simulation.duration=3", "--set", "criteria.after=1")
    assert done.returncode == 1 and "was run with --set " in done.stderr
    assert ("this sweep with --set simulation.duration=3 --set criteria.after=1; give the "
            "same to resume") in done.stderr


def test_a_log_run_knows_its_scenario(logged):
    again = ec.read_log(logged.log)
    assert again.scenario.overrides == logged.scenario.overrides
    assert np.array_equal(again.body_radius, logged.body_radius)
    assert again.name == "paper-case-4" and repr(again).startswith("<Run of 3 robots, 101 ")
    assert again.table("events").columns.keys() == {"t", "level", "message"}


def test_after_a_failure_the_spacing_errors_leave_out_the_cut_edges(tmp_path):
    # r4 fails at 12 s: its edges are cut. e_i of (18) sums the edges in force only, is NaN
    # for r4, and a cut edge's error is NaN (the log leaves it out); the log's spacing_error
    # is the same numbers (0 where undefined).
    sc = ec.load_scenario(ROOT / "scenarios" / "robustness" / "dropout.yaml",
                          {"simulation.duration": 13, "criteria.after": 12.5,
                           "simulation.log_rate": 10})
    run = ec.simulate(sc, log=tmp_path / "dropout.mcap")
    late = run.t > 12.05
    r4 = run.robot_ids.index("r4")
    assert not run.active[late, r4].any() and np.isnan(run.spacing_error[late, r4]).all()
    cut = ~run.edge_active[late]
    assert cut.any() and np.isnan(run.edge_error[late][cut]).all()
    assert np.isfinite(run.edge_error[late][~cut]).all()
    sign = np.zeros((len(run.robot_ids), len(run.edge_index)))
    for e, (i, j) in enumerate(run.edge_index.tolist()):
        sign[i, e], sign[j, e] = 1.0, -1.0
    kept = np.where(run.edge_active, run.edge_error, 0.0)
    alive = np.delete(np.arange(len(run.robot_ids)), r4)
    np.testing.assert_allclose(run.spacing_error[:, alive], (kept @ sign.T)[:, alive],
                               atol=1e-12)
    from mcap.reader import make_reader

    with (tmp_path / "dropout.mcap").open("rb") as handle:
        *_, (schema, channel, message) = make_reader(handle).iter_messages(
            topics=["/escort/state"])
    state = state_dict(message.data, channel.message_encoding, schema.data)
    np.testing.assert_allclose([r.get("spacing_error", 0.0) for r in state["robots"]],
                               np.nan_to_num(run.spacing_error[-1], nan=0.0), rtol=1e-6,
                               atol=1e-6)
    assert all("error" not in e for e in state["edges"] if not e.get("active", False))


def test_a_logs_collision_events_read_back_with_their_pair_and_place(tmp_path):
    sc = ec.load_scenario(ROOT / "scenarios" / "examples" / "star-bodies.yaml",
                          {"team.radius": 1.3, "simulation.duration": 1.5,
                           "criteria.after": 1})
    run = ec.simulate(sc, log=tmp_path / "touch.mcap")
    collisions = [e for e in run.events if e.message.startswith("collision ")]
    assert collisions and all(e.pair is not None and e.where is not None for e in collisions)
    same_run(run, ec.read_log(tmp_path / "touch.mcap"))


def test_an_export_name_of_another_format_is_refused(logged, tmp_path):
    # x.xlsx used to get CSV under that name, writing over whatever the user had there.
    mine = tmp_path / "notes.yaml"
    mine.write_text("mine")
    with pytest.raises(ValueError, match=r"\.yaml is not a format export writes"):
        ec.export(logged, mine)
    assert mine.read_text() == "mine"
    assert ec.export(logged, tmp_path / "x.xlsx", format="csv").read_text().startswith("t")
    # A suffix of another format than the one given: JSON was written into x.csv.
    with pytest.raises(ValueError, match=r"x\.csv: the format json given for a \.csv file"):
        ec.export(logged, tmp_path / "x.csv", format="json")
    assert not (tmp_path / "x.csv").exists()
    assert ec.export(logged, tmp_path / "plain").read_text().startswith("t")  # no suffix: csv
    with pytest.raises(ValueError,
                       match="is the same file as the log"):
        ec.export(logged.log, logged.log)  # said as that, before its suffix
    # The arguments in Python's words (the command line says --format xlsx, --what foo),
    # from a run and a log alike, and a path that holds an option's name left as it is.
    with pytest.raises(ValueError, match=r"^format='x y': choose one of 'csv', 'parquet'"):
        ec.export(logged, tmp_path / "y.csv", format="x y")
    for source in (logged, logged.log):
        with pytest.raises(ValueError, match=r"^what='foo': choose one of 'robots'"):
            ec.export(source, tmp_path / "y.csv", what="foo")
    with pytest.raises(ValueError, match=r"run--formatted\.xlsx: \.xlsx is not a format"):
        ec.export(logged, tmp_path / "run--formatted.xlsx")


def test_a_batch_whose_contacts_overflow_the_list_gives_each_member_its_own(recwarn):
    # Two piles of 11 discs: 55 contacts each, more than bodies.LISTED_CONTACTS (50) between
    # them, a list kept for the batch: each member is run again alone, and its events are the
    # ones it has alone (member 1 used to get none of its collisions, and both a count of 110).
    import math

    n = 11
    pile = ec.Scenario(
        name="pile", team={"radius": 0.3}, graph={"topology": "ring"},
        robots=[{"id": f"r{k}", "x": 0.1 * math.cos(2 * math.pi * k / n) + 10,
                 "y": 0.1 * math.sin(2 * math.pi * k / n), "theta": 0} for k in range(n)],
        target={"trajectory": {"x": "0", "y": "0"}, "links": {"r0": 1.0}},
        mission={"radius": 3.0, "angular_velocity": 1.0, "spacing": "even"},
        simulation={"duration": 0.2, "dt": 0.01, "log_rate": 10})
    other = pile.with_overrides({"disturbances.seed": 3})
    for batched, member in zip(ec.simulate([pile, other]), [pile, other], strict=True):
        alone = ec.simulate(member)
        assert [(e.t, e.message, e.pair) for e in batched.events] == [
            (e.t, e.message, e.pair) for e in alone.events]
        assert any("more collisions after the first 50" in e.message for e in alone.events)


def test_the_events_of_a_run_that_failed_before_its_first_sample_can_be_exported(tmp_path):
    # Its log holds no samples, only the events that say why; export refused it.
    log = tmp_path / "failed.mcap"
    done = cli("run", "-q", str(PAPER / "case-4.yaml"), "--set", "control.k1=1e300", "-o",
               str(log))
    assert done.returncode == 1
    text = ec.export(log, tmp_path / "events.csv", what="events").read_text()
    assert text.startswith("t_s,level,message\n") and "non-finite" in text
    shown = cli("export", str(log), "--what", "events", "-o", "-")
    assert shown.returncode == 0 and shown.stdout == text
    refused = cli("export", str(log), "-o", "-")  # its robots' table has nothing to hold
    assert refused.returncode == 2 and "holds no samples" in refused.stderr


def test_scenarios_and_runs_pickle_for_multiprocessing(case4, logged):
    import pickle

    sections = ec.Scenario(yaml.safe_load(case4.to_yaml()))
    for scenario in (case4, sections):
        again = pickle.loads(pickle.dumps(scenario))
        assert again.to_dict() == scenario.to_dict() and repr(again) == repr(scenario)
    for run in (logged, ec.read_log(logged.log)):
        again = pickle.loads(pickle.dumps(run))
        same_run(again, run)
        assert ec.check(again).message == ec.check(run).message
        stricter = {"criteria.radius": 1e-6}
        assert ec.check(again, stricter).message == ec.check(run, stricter).message
        pickle.loads(pickle.dumps(again))  # (and again)


def drawn(fig) -> list:
    """What a figure shows: each axes' title, lines (data and label) and texts."""
    return [(ax.get_title(), [(line.get_label(), line.get_xydata().tolist())
                              for line in ax.get_lines()], [t.get_text() for t in ax.texts])
            for ax in fig.axes]


def test_a_run_plots_the_panels_of_escortctl_plot_in_memory_as_from_its_log(logged):
    # A notebook had no figures: the paper's sheet came only from `escortctl plot LOG`.
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from escortctl.log import reader
    from escortctl.reports import figure, plot

    options = figure.FigureOptions()
    for panel in ("sheet", "separation", "inputs"):
        with figure.context(options):
            cli_figure = plot.draw(panel, reader.read(logged.log).judged(), options)
        memory, from_log = logged.plot(panel), ec.read_log(logged.log).plot(panel)
        assert drawn(memory) == drawn(from_log) == drawn(cli_figure), panel
        plt.close("all")
    assert logged.plot("radius", window=(0.5, 1.5)).axes[0].get_xlim()[1] < 1.6
    with pytest.raises(ValueError, match="panel 'nope': expected one of trajectories"):
        logged.plot("nope")
