"""The rules behind the commands, tested as library functions (no subprocess): where a log may
go and how large it may be, baseline gating, and the lines check, run and sweep print."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from pathlib import Path

import pytest

from escortctl import run, scenario
from escortctl.evaluation.measures import Verdict
from escortctl.reports import Line, animation, baseline, check, comparison, plot, summary
from escortctl.sweep import results

from .commandline import cli
from .conftest import PAPER


@pytest.fixture(scope="module")
def case4():
    return scenario.load(PAPER / "case-4.yaml")


@pytest.mark.parametrize(("text", "size"), [
    ("500MB", 500_000_000), ("4GB", 4_000_000_000), ("2 gb", 2_000_000_000),
    ("1.5GiB", int(1.5 * 1024**3)), ("10k", 10_000), ("123", 123), (" 7 TB ", 7 * 10**12)])
def test_sizes(text, size):
    assert run.parse_size(text) == size


@pytest.mark.parametrize("text", ["1.5.5GB", ".", "9" * 400 + "GB", "abc", "5PB", ""])
def test_bad_sizes(text):
    with pytest.raises(run.SizeError) as refused:
        run.parse_size(text)
    assert str(refused.value) == f"--max-log-size {text}: expected a size such as 500MB or 4GB"


def test_human_sizes():
    assert [run.human(x) for x in (999, 1500, 2.1e9, 5e15)] == [
        "999 B", "1.5 kB", "2.1 GB", "5e+03 TB"]


def test_the_default_log_is_made_room_for(case4, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run.default_log_path("x") == Path("runs/x.mcap")
    assert run.prepare_log(case4, None) == Path("runs/paper-case-4.mcap")
    assert (tmp_path / "runs").is_dir()
    (tmp_path / "runs").rmdir()
    (tmp_path / "runs").write_text("a file")
    with pytest.raises(run.RefusedError, match=r"^runs: cannot create the log directory: "):
        run.prepare_log(case4, None)


def test_destinations(case4, tmp_path):
    assert run.prepare_log(case4, tmp_path / "a.mcap") == tmp_path / "a.mcap"
    (tmp_path / "file").write_text("")
    (tmp_path / "real.mcap").write_text("keep me")
    (tmp_path / "link.mcap").symlink_to(tmp_path / "real.mcap")
    for output, message in [
            (tmp_path / "nope" / "x.mcap", f"{tmp_path}/nope/x.mcap: {tmp_path}/nope does not "
                                           "exist (create it first: only runs/, the default, "
                                           "is made)"),
            (tmp_path / "file" / "x.mcap", f"{tmp_path}/file/x.mcap: {tmp_path}/file is not a "
                                           "directory"),
            (tmp_path, f"{tmp_path}: is a directory; give a file name such as run.mcap"),
            (tmp_path / "link.mcap", f"{tmp_path}/link.mcap: is not a regular file; give the "
                                     "path of a file to write")]:
        with pytest.raises(run.RefusedError) as refused:
            run.prepare_log(case4, output)
        assert str(refused.value) == message
    if os.path.exists("/dev/null"):
        with pytest.raises(run.RefusedError, match="not a regular file; remove it"):
            run.refuse_special(Path("/dev/null"), "remove it")


def test_log_size_limits(case4, tmp_path):
    with pytest.raises(run.RefusedError) as refused:
        run.prepare_log(case4, tmp_path / "x.mcap", "1MB")
    assert str(refused.value) == (
        f"{case4.file}: the log would hold 1001 frames of 3 robots, about 1.42 MB (20000 "
        "steps), more than --max-log-size 1MB; lower simulation.log_rate (now 50 Hz) or shorten "
        "simulation.duration (now 20 s), or raise --max-log-size")
    with pytest.raises(run.SizeError):
        run.prepare_log(case4, tmp_path / "x.mcap", "lots")


def _result(outcome: str = check.PASS, settled: float | None = 2.0, passed: bool = True,
            ) -> check.TargetResult:
    verdicts = [Verdict("radius", "r1", 0.01 if passed else 0.2, 0.01, settled, 0.05)]
    message = "t.mcap: the 1 criterion met" if outcome == check.PASS else "t.mcap: failed"
    return check.TargetResult("t.mcap", outcome, message, Path("t.mcap"), "case", "completed",
                              1.0, verdicts)


def test_baseline_gating():
    reference = baseline.record([_result()])
    slower = baseline.apply([_result(settled=2.5)], reference, 0.1, Path("base.json"))[0]
    assert slower.outcome == check.FAIL and slower.regressions == [
        "radius r1: settles at 2.5 s, 25 % later than the baseline's 2 s (tolerance 10 %)"]
    assert slower.message.startswith("t.mcap: 1 regression against base.json: radius r1: "
                                     "settles")
    same = baseline.apply([_result(settled=2.1)], reference, 0.1, Path("base.json"))[0]
    assert same.outcome == check.PASS and same.regressions == []
    failing = baseline.apply([_result(check.FAIL, passed=False)], reference, 0.1,
                             Path("b.json"))[0]
    assert failing.message == "t.mcap: failed"  # a failure keeps its own message
    assert failing.regressions == ["radius r1: passed in the baseline, fails now"]



def test_a_baseline_gate_never_waves_through_what_it_cannot_compare(tmp_path):
    # A settling time of 0 in the baseline (an estimate exact from the start) that is later
    # now is a regression (it divided by zero); a target the baseline does not know (a new or
    # renamed scenario) and a criterion judged then and not now are regressions too.
    reference = baseline.record([_result(settled=0.0)])
    (later,) = baseline.apply([_result(settled=0.5)], reference, 0.1, Path("b.json"))
    assert later.regressions == [
        "radius r1: settles at 0.5 s, later than the baseline's 0 s (tolerance 10 %)"]
    renamed = dataclasses.replace(_result(), scenario="renamed")
    (unknown,) = baseline.apply([renamed], reference, 0.1, Path("b.json"))
    assert unknown.outcome == check.FAIL and unknown.regressions == [
        "renamed: not in the baseline (a new or renamed scenario: write the baseline again "
        "with --write-baseline)"]
    (dropped,) = baseline.apply([dataclasses.replace(_result(), verdicts=[])], reference, 0.1,
                                Path("b.json"))
    assert dropped.regressions == [
        "radius r1: judged in the baseline, not now (a criterion or subject removed)"]
    # A criterion said not to apply now (a lone robot's separation, judged by older versions)
    # is not one removed.
    (moot,) = baseline.apply([dataclasses.replace(
        _result(), verdicts=[], not_judged={"radius": "a single robot has no other robot"})],
        reference, 0.1, Path("b.json"))
    assert moot.regressions == [] and moot.outcome == check.PASS
    with pytest.raises(ValueError, match="two targets are named 'case'"):
        baseline.record([_result(), _result()])
    for bad, said in [({"case": []}, "targets.case: expected a mapping of criteria"),
                      ({"case": {"radius r1": {"passed": "yes", "settling_time": 1}}},
                       "targets.case.radius r1: expected {passed: true or false"),
                      ({"case": {"radius r1": {"passed": True}}},  # (a KeyError once)
                       "targets.case.radius r1: expected {passed: true or false, settling_time"),
                      ({"case": {"radius r1": {"passed": True, "settling_time": "soon"}}},
                       'settling_time: expected a number of seconds >= 0 or null, got "soon"'),
                      ({"case": {"radius r1": {"passed": True, "settling_time": float("nan")}}},
                       "got NaN")]:
        path = tmp_path / "bad.json"
        path.write_text(json.dumps({"escortctl_baseline": 1, "targets": bad}))
        with pytest.raises(ValueError, match=re.escape(said)):
            baseline.read(path)


def test_check_text_lines():
    lines = check.text_lines(_result())
    assert [line.error for line in lines] == [False] * 4
    assert lines[0].text == "== t.mcap (log t.mcap, run completed, criteria after 1 s)"
    assert lines[2].text.split() == ["radius", "r1", "0.01", "2.00", "s", "0.05", "PASS", "(m)"]
    assert lines[-1].text == "PASS t.mcap: the 1 criterion met"
    unreadable = check.TargetResult("x.mcap", check.ERROR, "x.mcap: no such file")
    assert check.text_lines(unreadable) == [Line("ERROR x.mcap: no such file", error=True)]
    everything = [_result(), _result(check.FAIL), unreadable]
    assert check.count_line(everything) == "1 passed, 1 failed, 1 unreadable"
    assert [check.exit_code(everything[:k]) for k in (1, 2, 3)] == [0, 1, 2]


def test_check_targets_and_overrides(tmp_path):
    (tmp_path / "a.mcap").write_text("")
    (tmp_path / "b.mcap").write_text("")
    assert check.expand([str(tmp_path / "*.mcap"), "missing-*.yaml"]) == [
        str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "missing-*.yaml"]
    check.check_overrides(["a.yaml"], ["control.k1=3"])  # a scenario may change anything
    check.check_overrides(["a.mcap"], ["criteria.after=3"])
    with pytest.raises(check.UsageError, match=r"only criteria\.\* can be changed"):
        check.check_overrides(["a.mcap"], ["control.k1=3"])


def _outcome(rows: list[dict[str, str]], **kwargs) -> results.Outcome:
    return results.Outcome(Path("out"), kwargs.pop("trials", len(rows)), kwargs.pop("done", 0),
                           len(rows), rows, [], **kwargs)


def test_sweep_summary_lines():
    rows = [{"status": "completed", "passed": "true"}] * 7 + [
        {"status": "completed", "passed": "false"}] * 3 + [
        {"status": "invalid", "passed": "", "error": "bad"}]
    assert results.summary_lines(_outcome(rows)) == [
        Line("success 7 / 10 = 70.0 % (95 % Wilson interval 39.7 - 89.2 %); 1 invalid draws"),
        Line("results: out/results.csv, out/summary.md")]
    # How long the trials took (the bar that showed it is gone once the sweep ends).
    assert Line("11 trials run in 3.4 s") in results.summary_lines(_outcome(rows, seconds=3.42))
    invalid = [{"status": "invalid", "passed": "", "error": "control.k1: must be > 0"}]
    stopped = results.summary_lines(_outcome(invalid, trials=5, done=1, interrupted=True))
    assert stopped == [
        Line("all 1 draws are invalid; first: control.k1: must be > 0"),
        Line("resumed: 1 trials were done, 1 run now"),
        Line("results: out/results.csv, out/summary.md"),
        Line("interrupted: 1 of 5 trials are in out/results.csv; run again with --resume to "
             "finish", error=True)]


def test_run_lines():
    short = scenario.load(PAPER / "case-4.yaml", ["control.k1=1e300"])
    report = run.run(short, None)
    lines = summary.run_lines(report)
    (reason,) = [line for line in lines if line.error]
    assert reason.text.startswith(f"{short.file}: run failed: non-finite")
    assert lines[-2:] == [Line("log: none (--no-log)"), lines[-1]]
    assert lines[-1].text.startswith("simulated in ") and lines[-1].text.endswith(" engine)")
    assert lines.index(reason) == len(lines) - 3  # after the verdicts, before the log


def test_the_summary_table_cuts_no_number_short_on_an_80_column_terminal():
    # rich cut the cells to fit: "4.44e-..." for 4.44e-14, "0.0003..." for 0.000328.
    import io

    from rich.console import Console

    report = run.run(scenario.load(PAPER / "case-4.yaml", [
        "simulation.duration=2", "criteria.after=1"]), None)
    texts = {}
    for width in (80, 150):
        console = Console(width=width, file=io.StringIO(), record=True, color_system=None)
        console.print(summary.fitted_table(report, console))
        texts[width] = console.export_text()
        assert "…" not in texts[width]
        assert max(len(line) for line in texts[width].splitlines()) <= width
    # Each error with its settling time beside it at 150 columns, under it at 80.
    cells = re.findall(r"([-+.e\d]+) (\((?:[\d.]+ s|never)\))", texts[150])
    assert len(cells) >= 12
    for number, settled in cells:
        assert number in texts[80] and settled in texts[80]
        assert f"{number} {settled}" not in texts[80]


def test_a_notice_while_the_bar_draws_goes_above_it_on_stderr(monkeypatch, capsys):
    # A first run's notice (its engine, the compile) is said while the progress bar draws:
    # click's echo wrote it beneath rich, glued onto the bar, which then drew over it; and
    # a bar on stdout printed it there, though stderr went to a file.
    import sys

    from escortctl import terminal

    monkeypatch.setenv("FORCE_COLOR", "1")  # (rich draws the bar as on a terminal)
    with terminal.progress("case-4", 10, True) as update:
        update(3)
        terminal.err("the compiled engine is not built on this machine yet")
    out, err = capsys.readouterr()
    assert "case-4" in err and "engine" not in out
    lines = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", err).replace("\r", "\n").splitlines()
    assert "the compiled engine is not built on this machine yet" in lines
    # With stderr closed (Python makes it None) a notice is dropped, not an error.
    monkeypatch.setattr(sys, "stderr", None)
    terminal.err("a notice nobody can read")


def test_option_rules(tmp_path):
    assert plot.choose_panels(["radius,spacing", "inputs"], "svg") == (
        "radius", "spacing", "inputs")
    assert plot.choose_panels(None, "png") == plot.panels()
    with pytest.raises(ValueError, match="--panels nope: not a panel; choose from trajectories, "
                                         "radius, angular-velocity"):
        plot.choose_panels(["nope"], "png")
    with pytest.raises(ValueError, match="--format bmp: not a figure format; choose from png, "
                                         "svg, pdf"):
        plot.choose_panels(None, "bmp")
    assert comparison.labels(Path("x/a.mcap"), Path("y/b.mcap"), None) == ["a", "b"]
    assert comparison.labels(Path("x/a.mcap"), Path("y/a.mcap"), None) == ["A", "B"]
    assert comparison.labels(Path("a.mcap"), Path("b.mcap"), ["one", "two"]) == ["one", "two"]
    for given in (["one"], ["same", "same"]):
        with pytest.raises(ValueError, match="give --label twice"):
            comparison.labels(Path("a.mcap"), Path("b.mcap"), given)
    with pytest.raises(animation.AnimationError, match="is a directory; give a file such as"):
        animation.plan(None, tmp_path, 2.0)  # type: ignore[arg-type]
    with pytest.raises(animation.AnimationError, match="nope does not exist"):
        animation.plan(None, tmp_path / "nope" / "a.gif", 2.0)  # type: ignore[arg-type]


def test_the_panels_help_names_every_panel():
    import typer

    from escortctl.cli import app

    commands = typer.main.get_command(app).commands
    for name in ("plot", "compare"):
        (option,) = [p for p in commands[name].params if p.name == "panels"]
        assert option.help.split(": ")[1].split(". ")[0] == ", ".join(plot.panels())


# ------------------------------------------------------------------ usage errors, one line

#: A usage error of every command: (argv, the start of its one line).
USAGE = [
    (["validate", "--bogus", "x.yaml"], "escortctl validate: --bogus: no such option; the "
                                        "options are --allow-assumption-violations, --set"),
    (["validate"], "escortctl validate: missing argument FILES: scenario files (.yaml)"),
    (["analyze", "x.yaml", "--json", "--set", "k1"], "escortctl analyze: --set k1: expected "
                                                     "PATH=VALUE with a dotted path"),
    (["run"], "escortctl run: missing argument SCENARIO"),
    (["run", "x.yaml", "--max-log-size"], "escortctl run: --max-log-size: needs a value "
                                          "(refuse runs whose log would be larger"),
    (["run", "x.yaml", "--enigne", "numpy"], "escortctl run: --enigne: no such option; did "
                                             "you mean --engine?"),
    (["run", "x.yaml", "--engine", "fast"], "escortctl run: --engine fast: 'fast' is not one "
                                            "of 'auto', 'numpy', 'compiled'"),
    (["run", "x.yaml", "extra"], "escortctl run: unexpected extra argument extra"),
    (["run", "x.yaml", "--max-work", "lots"], "escortctl run: --max-work lots: expected a "
                                              "number"),
    (["check", "x.mcap", "-j", "0"], "escortctl check: -j/--jobs 0: must be >= 1"),
    (["check", "x.mcap", "-j", "two"], "escortctl check: -j/--jobs two: expected a whole "
                                       "number"),
    (["check", "x.mcap", "--set", "control.k1=3"], "escortctl check: --set control.k1=3: on a "
                                                   "log only criteria.* can be changed"),
    (["sweep", "x.yaml", "--keep-logs", "some"], "escortctl sweep: --keep-logs some: choose "
                                                 "one of failed, all, none"),
    (["sweep", "x.yaml", "--resume", "--overwrite"], "escortctl sweep: --resume and "
                                                     "--overwrite: choose one"),
    (["plot", "x.mcap", "--panels", "nope"], "escortctl plot: --panels nope: not a panel; "
                                             "choose from trajectories"),
    (["animate", "x.mcap", "-o", "a.avi"], "escortctl animate: -o a.avi: the file must end in "
                                           ".gif or .mp4"),
    (["compare", "a.mcap"], "escortctl compare: missing argument LOG_B"),
    (["compare", "a.mcap", "b.mcap", "--label", "one"], "escortctl compare: give --label "
                                                        "twice"),
    (["animate", "x.mcap", "--speed", "0"], "escortctl animate: --speed 0: must be >= 0.01"),
    (["schema", "--stat"], "escortctl schema: --stat: no such option; did you mean --state?"),
    (["nope"], "escortctl: no such command 'nope'; the commands are validate, analyze, show, "
                "run"),
    (["--bogus"], "escortctl: --bogus: no such option"),
]


@pytest.mark.parametrize(("argv", "start"), USAGE, ids=[" ".join(a) for a, _ in USAGE])
def test_every_usage_error_is_one_line(argv, start):
    result = cli(*argv)
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(start), line
    assert result.stdout == ""


def test_the_max_work_default_is_the_library_s():
    import typer

    from escortctl.cli import app

    for command in typer.main.get_command(app).commands.values():
        for param in command.params:
            if param.name == "max_work":
                assert param.default == run.MAX_WORK, command.name


# ------------------------------------------------------------------ logs: names, none, work


def test_default_logs_are_named_after_the_overrides(case4, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run.overrides_tag([]) == ""
    tag = run.overrides_tag(["control.k1=4"])
    assert len(tag) == 8 and tag == run.overrides_tag([" control.k1 = 4 "])
    assert tag != run.overrides_tag(["control.k1=5"])
    # The same settings in another order are the same run, unless the order matters (a path
    # set twice, or a section and a field inside it).
    assert (run.overrides_tag(["control.k2=1", "simulation.duration=30"])
            == run.overrides_tag(["simulation.duration=30", "control.k2=1"]))
    for pair in (["control.k1=1", "control.k1=2"], ["robots={count: 3}", "robots.0.x=1"],
                 ["robots.0.x=1", "robots.00.x=2"]):  # (robots.00 is robots.0)
        assert run.overrides_tag(pair) != run.overrides_tag(pair[::-1])
    assert run.default_log_path("x", ["control.k1=4"]) == Path(f"runs/x-{tag}.mcap")
    assert run.default_log_path("x", [], "check") == Path("runs/x.check.mcap")
    assert check.log_paths(["a.yaml", "b.yaml"], ["control.k1=4"]) == {
        "a.yaml": Path(f"runs/a-{tag}.check.mcap"), "b.yaml": Path(f"runs/b-{tag}.check.mcap")}
    changed = scenario.load(PAPER / "case-4.yaml", ["control.k1=4"])
    assert run.prepare_log(changed, None) == Path(f"runs/paper-case-4-{tag}.mcap")


def test_a_run_says_when_it_replaces_a_log(tmp_path):
    short = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=1", "criteria.after=0.5"])
    first = run.run(short, tmp_path / "x.mcap", engine="numpy")
    again = run.run(short, tmp_path / "x.mcap", engine="numpy")
    assert not first.replaced and again.replaced
    assert Line(f"log: {tmp_path / 'x.mcap'} (replaced the earlier log there)") in (
        summary.run_lines(again))
    assert Line(f"log: {tmp_path / 'x.mcap'}") in summary.run_lines(first)


def test_no_log(case4, tmp_path):
    assert run.prepare_log(case4, None, log=False) is None
    with pytest.raises(run.OptionError, match=r"-o .*x.mcap and --no-log: choose one"):
        run.prepare_log(case4, tmp_path / "x.mcap", log=False)
    with pytest.raises(run.SizeError):  # a bad size is a usage error, log or not
        run.prepare_log(case4, None, "lots", log=False)


def test_a_run_of_too_much_work_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # 2e9 steps of 3 robots: hours, at the step cap, accepted by validation.
    long = scenario.load(PAPER / "case-4.yaml", ["simulation.dt=1e-9", "simulation.duration=2",
                                                 "criteria.after=1"])
    assert run.work(long.problem) == pytest.approx(2e9 * (long.problem.size + run.STEP_COST))
    with pytest.raises(run.RefusedError) as refused:
        run.prepare_log(long, None)
    assert str(refused.value) == (
        f"{long.file}: 2e+09 steps of 3 robots is about 2.1e+11 robot-steps of work (roughly "
        "5.73 hours on the compiled engine), more than --max-work 1e+10; use a larger "
        "simulation.dt (now 1e-09 s) or a shorter simulation.duration (now 2 s), or raise "
        "--max-work")
    assert not (tmp_path / "runs").exists()
    assert run.prepare_log(long, None, max_work=math.inf, log=False) is None
    result = check.run_scenario(str(PAPER / "case-4.yaml"), ["simulation.dt=1e-9",
                                "simulation.duration=2", "criteria.after=1"], "x.mcap")
    assert result.outcome == check.ERROR and "--max-work" in result.message
    assert not (tmp_path / "x.mcap").exists()


def test_check_without_a_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    settings = ["simulation.duration=12", "criteria.after=11"]
    (result,) = check.check_targets([str(PAPER / "case-4.yaml")], settings, 1, log=False)
    assert result.outcome == check.PASS and result.log_path is None
    assert check.text_lines(result)[0].text.startswith(f"== {PAPER / 'case-4.yaml'} (no log, "
                                                       "run completed")
    assert not list(tmp_path.iterdir())


def test_one_file_named_two_ways_without_a_link_is_the_same_file(tmp_path, monkeypatch):
    from escortctl import files

    (tmp_path / "io").mkdir()
    (tmp_path / "io" / "s.yaml").write_text("x")
    monkeypatch.chdir(tmp_path / "io")
    assert files.same_file(Path("../io/s.yaml"), Path("s.yaml")) == "same"
    (tmp_path / "link.yaml").symlink_to(tmp_path / "io" / "s.yaml")
    assert files.same_file(tmp_path / "link.yaml", Path("s.yaml")) == "through a symlink"


def test_the_work_of_a_run_counts_its_edges(tmp_path):
    # A complete graph of 1,000 robots costs a step as about 51,000 robots: estimated by its
    # robots alone, its run said "under a second" and took 11 s.
    from escortctl.problem import EDGE_SHARE

    text = (PAPER / "case-4.yaml").read_text()
    ring = scenario.load_bytes(text.encode(), "ring.yaml", [
        "robots={count: 60, seed: 1, box: [-5, 5, -5, 5]}", "graph={topology: ring}",
        "mission.spacing=even", "target.links={r1: 1}"]).problem
    complete = scenario.load_bytes(text.encode(), "complete.yaml", [
        "robots={count: 60, seed: 1, box: [-5, 5, -5, 5]}", "graph={topology: complete}",
        "mission.spacing=even", "target.links={r1: 1}"]).problem
    assert complete.edges.count == 1770 and complete.size == 60 + EDGE_SHARE * 1770
    assert run.work(complete) - run.work(ring) == complete.steps * EDGE_SHARE * (1770 - 60)
