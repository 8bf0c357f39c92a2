"""escortctl sweep (issue 6): draws, batches, executors, kept logs, resume, summary."""

from __future__ import annotations

import csv
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from escortctl import files, scenario
from escortctl.evaluation.criteria import CRITERIA
from escortctl.log import reader as logreader
from escortctl.reports import check
from escortctl.scenario.errors import ScenarioError
from escortctl.sweep import executors
from escortctl.sweep import results as sweepreport
from escortctl.sweep import run as sweeprun
from escortctl.sweep import spec as sweep

from .commandline import cli
from .conftest import PAPER, ROOT

CASE4 = PAPER / "case-4.yaml"
#: A sweep with passing, failing and invalid trials, short enough for a test: random poses;
#: k1 drawn partly negative (invalid); a criteria start drawn partly before the spacing
#: settles (about 5 s), so those fail.
MIXED = f"""base: {CASE4}
trials: 16
seed: 7
vary:
  robots: {{random_box: [-10, 10, -10, 10]}}
  control.k1: {{uniform: [-1, 8]}}
  criteria.after: {{uniform: [2, 7.5]}}
  simulation.duration: {{grid: [8]}}
"""


def write(tmp_path: Path, text: str, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def rows_of(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open() as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize(("vary", "message"), [
    ("  control.k1: {gaussian: [1, 2]}", "vary.control.k1: give exactly one distribution"),
    ("  control.k1: {uniform: [3, 1]}", "vary.control.k1.uniform: needs low < high"),
    ("  control.k1: {uniform: [1, 2], grid: [1]}", "give exactly one distribution"),
    ("  control.k1: {random_box: [0, 1, 0, 1]}", "use it on 'robots' only"),
    ("  robots: {uniform: [0, 1]}", "robots takes random_box"),
    ("  control.k1: {log_uniform: [0, 2]}", "log_uniform needs 0 < low < high"),
    ("  control.k1: {integer: [1.5, 3]}", "whole numbers"),
    ("  control.k1: {grid: []}", "non-empty list"),
])
def test_bad_sweep_files_get_one_line_with_the_line_number(tmp_path, vary, message):
    path = write(tmp_path, f"base: {CASE4}\ntrials: 3\nvary:\n{vary}\n")
    with pytest.raises(ScenarioError) as info:
        sweep.load(path)
    text = str(info.value.issues[0])
    assert message in text and text.startswith(f"{path}:4:"), text
    done = cli("sweep", str(path), "-o", str(tmp_path / "out"))
    assert done.returncode == 1 and message in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_sweep_file_structure_and_base_errors(tmp_path):
    path = write(tmp_path, f"base: {CASE4}\ntrails: 3\n")
    with pytest.raises(ScenarioError, match=r"sweep.yaml:2:1: trails: unknown key 'trails'; "
                                            "did you mean 'trials'"):
        sweep.load(path)
    path = write(tmp_path, "base: nowhere.yaml\ntrials: 3\n")
    with pytest.raises(ScenarioError, match=r"sweep.yaml:1:7: base: the base scenario .*"
                                            "nowhere.yaml is invalid: .*cannot read"):
        sweep.load(path)
    path = write(tmp_path, f"base: {CASE4}\ntrials: 0\n")
    with pytest.raises(ScenarioError, match=r"sweep.yaml:2:9: trials: must be >= 1"):
        sweep.load(path)
    # A scenario given for a sweep is said to be one (it was a dozen unknown keys).
    with pytest.raises(ScenarioError) as given:
        sweep.load(CASE4)
    (issue,) = given.value.issues
    assert issue.message.startswith("this is a scenario, not a sweep file: a sweep names its "
                                    "scenario (base: FILE)")


def test_draws_depend_only_on_the_file_and_the_trial(tmp_path):
    spec = sweep.load(write(tmp_path, f"""base: {CASE4}
trials: 12
seed: 3
vary:
  robots: {{random_box: [-10, 10, -5, 5]}}
  control.k1: {{uniform: [2, 8]}}
  mission.radius: {{grid: [2, 3]}}
  control.k3: {{grid: [1, 2, 3]}}
  control.h.kind: {{choice: [tanh, atan]}}
  disturbances.seed: {{integer: [0, 9]}}
"""))
    assert spec.cells == 6
    trials = [sweep.draw(spec, i) for i in range(12)]
    again = sweep.draw(spec, 7)
    assert again.values == trials[7].values and (again.pose == trials[7].pose).all()
    assert [t.cell for t in trials] == [i % 6 for i in range(12)]
    cells = {(t.values["mission.radius"], t.values["control.k3"]) for t in trials[:6]}
    assert len(cells) == 6  # every combination of the grids, once per round
    for t in trials:
        assert 2 <= t.values["control.k1"] <= 8
        assert (np.abs(t.pose[:, 0]) <= 10).all() and (np.abs(t.pose[:, 1]) <= 5).all()
        assert t.seed == t.values["disturbances.seed"] and 0 <= t.seed <= 9
        assert "control.h.kind=" + ('"tanh"' if t.values["control.h.kind"] == "tanh"
                                    else '"atan"') in t.overrides
    assert len({t.values["control.k1"] for t in trials}) == 12


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """The MIXED sweep run in this process, once, with its logs kept for the failures."""
    folder = tmp_path_factory.mktemp("mixed")
    spec = sweep.load(write(folder, MIXED))
    outcome = sweeprun.run(spec, folder / "out", keep_logs="failed", batch_size=4)
    return spec, folder / "out", outcome


def test_a_mixed_sweep_reports_passes_failures_and_invalid_draws(mixed):
    _, folder, outcome = mixed
    rows = rows_of(folder)
    assert [int(r["trial"]) for r in rows] == list(range(16))
    status = {r["status"] for r in rows}
    assert status == {"completed", "invalid"}
    invalid = [r for r in rows if r["status"] == "invalid"]
    assert invalid and all(float(r["control.k1"]) <= 0 for r in invalid)
    assert all("control.k1: must be > 0" in r["error"] for r in invalid)
    ran = [r for r in rows if r["status"] == "completed"]
    failed = [r for r in ran if r["passed"] == "false"]
    assert failed and len(failed) < len(ran)
    for r in ran:  # a trial passes exactly when each criterion it judges passes
        assert (r["passed"] == "true") == all(r[f"{c}.passed"] == "true" for c in CRITERIA
                                              if r[f"{c}.passed"] != "")
        assert float(r["peak_speed"]) > 0 and float(r["peak_turn_rate"]) > 0
    # Logs are kept for the failed trials only.
    assert all(r["log"] for r in failed) and not any(r["log"] for r in rows if r not in failed)
    summary = (folder / "summary.md").read_text()
    passed = sum(r["passed"] == "true" for r in ran)
    low, high = sweepreport.wilson(passed, len(ran))
    assert f"| all | {passed} / {len(ran)} | {100 * passed / len(ran):.1f} % | " \
           f"{100 * low:.1f} - {100 * high:.1f} % |" in summary
    # One line for the draws that fail alike, listing their values, in the sweep's words.
    (line,) = [x for x in summary.splitlines() if "x invalid:" in x]
    assert line.startswith(f"- {len(invalid)} x invalid:") and "(set with --set)" not in line
    assert "(as the sweep set it: a draw or --set)" in line
    assert all(r["control.k1"][:6] in line for r in invalid[:5]) and "\x00" not in summary
    assert {p.name for p in outcome.plots} >= {"success-control-k1.png", "settling-radius.png",
                                               "success-criteria-after.png",
                                               "success-simulation-duration.png"}
    assert all(p.stat().st_size > 10_000 for p in outcome.plots)


def test_sweep_plots_bin_random_draws_and_keep_grids_as_they_are():
    rows = [{"k": str(x), "g": g} for x, g in zip(np.linspace(-1, 8, 40), "ab" * 20,
                                                     strict=True)]
    centres, labels, which = sweepreport._groups(sweep.Variation("k", "uniform", (-1, 8)), rows)
    assert labels == [] and len(centres) == 10 and np.bincount(which).tolist() == [4] * 10
    centres, labels, which = sweepreport._groups(sweep.Variation("g", "grid", ("a", "b")), rows)
    assert labels == ["a", "b"] and which.tolist() == [0, 1] * 20


def test_a_kept_log_reproduces_its_row(mixed):
    _, folder, _ = mixed
    row = next(r for r in rows_of(folder) if r["log"])
    assert logreader.read(folder / row["log"]).status == "completed"
    result = check.check_log(folder / row["log"])
    assert result.outcome == "fail"
    by_criterion: dict[str, list] = {}
    for v in result.verdicts:
        by_criterion.setdefault(v.criterion, []).append(v)
    for c, verdicts in by_criterion.items():
        assert row[f"{c}.passed"] == ("true" if all(v.passed for v in verdicts) else "false")
        times = [v.settling_time for v in verdicts]
        expected = "never" if None in times else max(times)
        assert row[f"{c}.settling_time"] == str(expected)
        assert float(row[f"{c}.worst"]) == pytest.approx(max(v.worst for v in verdicts),
                                                         rel=1e-12)


def test_wilson_interval_matches_the_formula():
    k, n, z = 37, 50, 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low, high = sweepreport.wilson(k, n)
    assert low == pytest.approx(centre - half, abs=1e-12)
    assert high == pytest.approx(centre + half, abs=1e-12)
    assert sweepreport.wilson(0, 10)[0] == 0.0 and sweepreport.wilson(10, 10)[1] == 1.0


def _without_logs(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "log"} for r in rows]


def test_rows_do_not_depend_on_batching_or_executor(mixed, tmp_path):
    spec, folder, _ = mixed
    reference = rows_of(folder)
    # (No plots: the rows are compared; the fixture's run draws and checks them.)
    single = sweeprun.run(spec, tmp_path / "single", keep_logs="failed", batch_size=1,
                          plots=False)
    assert single.rows == reference  # kept logs land on the same relative paths too
    processes = sweeprun.run(spec, tmp_path / "processes", keep_logs="none", workers=2,
                             batch_size=3, plots=False)
    assert _without_logs(processes.rows) == _without_logs(reference)


# slow: starts a local Dask cluster.
@pytest.mark.slow
def test_the_dask_executor_gives_the_same_rows(mixed, tmp_path):
    distributed = pytest.importorskip("distributed")
    spec, folder, _ = mixed
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        outcome = sweeprun.run(spec, tmp_path / "dask", keep_logs="failed", batch_size=3,
                               scheduler=cluster.scheduler_address, plots=False)
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    assert outcome.rows == rows_of(folder)


def test_a_scheduler_that_is_not_an_address_is_refused_before_anything_is_written(
        mixed, tmp_path):
    pytest.importorskip("distributed")
    spec, _, _ = mixed
    with pytest.raises(files.UsageError, match=r"--scheduler notanaddress: not a scheduler's "
                                                "address .*missing port"):
        sweeprun.run(spec, tmp_path / "out", scheduler="notanaddress")
    with pytest.raises(files.UsageError, match="port 99999 is not between 1 and 65535"):
        sweeprun.run(spec, tmp_path / "out", scheduler="localhost:99999")
    assert not (tmp_path / "out").exists()


def test_an_interrupted_sweep_keeps_its_rows_and_resumes(mixed, tmp_path):
    spec, folder, _ = mixed
    out = tmp_path / "resumed"

    def stop_after_two_batches(done: int, total: int) -> None:
        if done >= 8:
            raise KeyboardInterrupt

    first = sweeprun.run(spec, out, keep_logs="failed", batch_size=4,
                         on_progress=stop_after_two_batches)
    assert first.interrupted and len(first.rows) == 8
    assert [int(r["trial"]) for r in rows_of(out)] == list(range(8))
    # A crash mid-write leaves a cut line: it is dropped, and the trial run again.
    with (out / "results.csv").open("a") as handle:
        handle.write("8,0,completed,tr")
    with pytest.raises(sweeprun.SweepError, match="use --resume"):
        sweeprun.run(spec, out)
    second = sweeprun.run(spec, out, keep_logs="failed", batch_size=4, resume=True,
                          plots=False)
    assert not second.interrupted and second.done_before == 8 and second.ran == 8
    assert second.rows == rows_of(folder)
    # A changed sweep refuses to resume in that folder.
    other = sweep.load(write(tmp_path, MIXED.replace("seed: 7", "seed: 8"), "other.yaml"))
    with pytest.raises(sweeprun.SweepError, match="another sweep"):
        sweeprun.run(other, out, resume=True)
    # The same --set settings in another order are the same sweep.
    assert (sweep.load(spec.file, ["simulation.dt=0.002", "control.k2=4"]).fingerprint
            == sweep.load(spec.file, ["control.k2=4", "simulation.dt=0.002"]).fingerprint)
    # The same sweep with other --set settings is told which.
    reset = sweep.load(spec.file, ["simulation.dt=0.002"])
    with pytest.raises(sweeprun.SweepError, match=r"was run with no --set, this sweep with "
                                                  r"--set simulation\.dt=0\.002; give the same"):
        sweeprun.run(reset, out, resume=True)


def _short_trials(tmp_path: Path, trials: int) -> Path:
    """Short trials, one engine call each (k1 differs): a signal lands mid-sweep."""
    return write(tmp_path, f"""base: {CASE4}
trials: {trials}
seed: 2
vary:
  robots: {{random_box: [-10, 10, -10, 10]}}
  control.k1: {{uniform: [3, 6]}}
  simulation.duration: {{grid: [6]}}
  criteria.after: {{grid: [4]}}
""")


# slow: a real sweep process and a real SIGINT, then the resume.
@pytest.mark.slow
def test_sigint_to_a_sweep_process_then_resume(tmp_path):
    # Short trials, one engine call each (k1 differs): the interrupt lands mid-sweep, after
    # the first rows, and the resume has little left to run.
    path = _short_trials(tmp_path, 60)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "escortctl", "sweep", str(path), "-o", str(out), "-q",
         "--keep-logs", "none"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not ((out / "results.csv").exists() and len(rows_of(out)) >= 3):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    kept = rows_of(out)
    assert 3 <= len(kept) < 60
    done = cli("sweep", str(path), "-o", str(out), "-q", "--resume", "--keep-logs", "none",
               "--no-plots")
    assert done.returncode == 0, done.stderr
    assert f"resumed: {len(kept)} trials were done" in done.stdout
    assert not list(out.glob("*.png")) and (out / "summary.md").exists()  # --no-plots
    rows = rows_of(out)
    assert [int(r["trial"]) for r in rows] == list(range(60))
    by_trial = {r["trial"]: r for r in rows}
    assert all(by_trial[r["trial"]] == r for r in kept)  # finished rows are kept as they were


def test_the_bundled_sweeps_validate():
    for path in sorted((ROOT / "sweeps").glob("*.yaml")):
        spec = sweep.load(path)
        assert spec.trials >= 100 and spec.box_robots


# slow: two sweeps with their plots and kept logs.
@pytest.mark.slow
def test_overwrite_runs_a_finished_sweep_again_and_removes_only_its_own_files(tmp_path):
    spec = sweep.load(write(tmp_path, f"""base: {CASE4}
trials: 3
seed: 1
vary:
  control.k1: {{grid: [2, 4, 6]}}
  simulation.duration: {{grid: [2]}}
  criteria.after: {{grid: [1]}}
"""))
    out = tmp_path / "out"
    first = sweeprun.run(spec, out, keep_logs="all")
    assert len(first.rows) == 3 and len(list((out / "logs").glob("trial-*.mcap"))) == 3
    (out / "notes.txt").write_text("mine")
    with pytest.raises(sweeprun.SweepError, match="--overwrite to run it again"):
        sweeprun.run(spec, out)
    with pytest.raises(files.UsageError, match="--resume and --overwrite: choose one"):
        sweeprun.run(spec, out, resume=True, overwrite=True)
    again = sweeprun.run(spec, out, keep_logs="none", overwrite=True)
    assert again.done_before == 0 and again.ran == 3
    assert [r["log"] for r in rows_of(out)] == ["", "", ""]
    assert not (out / "logs").exists()  # the kept logs were the sweep's, and it kept none now
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [".sweep.lock", "notes.txt", "results.csv", "summary.md", "sweep.json",
         *(p.name for p in again.plots)])


def test_a_second_sweep_into_a_folder_in_use_is_refused(tmp_path):
    # Two sweeps writing one folder at once wrote each trial twice, and summary.md's rates
    # counted both, exit 0: the folder is held by one sweep at a time.
    spec = sweep.load(write(tmp_path, f"base: {CASE4}\ntrials: 2\n"))
    out = tmp_path / "out"
    out.mkdir()
    with sweeprun._only_sweep(out), pytest.raises(sweeprun.SweepError) as refused:
        sweeprun.run(spec, out, plots=False)
    assert str(refused.value) == (f"{out}: another sweep is writing there now; wait for it to "
                                  "end, or use another -o folder")
    assert sorted(p.name for p in out.iterdir()) == [".sweep.lock"]  # nothing else written


def test_a_sweep_of_too_much_work_is_refused_before_anything_is_written(tmp_path):
    spec = sweep.load(write(tmp_path, f"base: {CASE4}\ntrials: 10000000\n"))
    with pytest.raises(sweeprun.SweepError) as refused:
        sweeprun.run(spec, tmp_path / "out", max_work=1e10)
    assert "10000000 trials of 2e+04 steps of 3 robots is about 7.2e+11 robot-steps" in str(
        refused.value) and "use fewer trials, a larger simulation.dt" in str(refused.value)
    assert not (tmp_path / "out").exists()


# slow: a real sweep process on two worker processes, and a real SIGTERM.
@pytest.mark.slow
def test_sigterm_to_a_sweep_on_workers_keeps_its_rows(tmp_path):
    path = _short_trials(tmp_path, 150)  # two workers: more trials, so that it is stopped midway
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "escortctl", "sweep", str(path), "-o", str(out), "-q",
         "--keep-logs", "none", "-j", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    deadline = time.monotonic() + 120
    while not ((out / "results.csv").exists() and len(rows_of(out)) >= 3):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)  # to the main process only, as timeout and CI do
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert "--resume" in err and "Traceback" not in err and "Exception" not in err
    assert 3 <= len(rows_of(out)) < 150


def test_a_sweep_that_compiles_the_kernel_first_says_so(tmp_path, monkeypatch):
    # A first sweep after an install sat at 0/1000 for the compile's minute, saying nothing.
    from escortctl import run as runner
    from escortctl.engine import compiled

    path = write(tmp_path, f"""base: {CASE4}
trials: 2
vary:
  control.k1: {{grid: [4, 5]}}
  simulation.duration: {{grid: [0.2]}}
  criteria.after: {{grid: [0.1]}}
""")
    base = sweep.load(path).base
    assert runner.compile_notice(base, "numpy") == ""
    assert runner.compile_notice(base, "auto") == (
        "" if not compiled.needs_compiling(base) else runner.compile_notice(base, "compiled"))
    monkeypatch.setattr(compiled, "needs_compiling", lambda problem, chosen=None: True)
    told = runner.compile_notice(base, "auto")
    assert told.startswith("compiling the engine for this machine, once (about ")
    assert "later runs load it from" in told
    done = cli("sweep", str(path), "-o", str(tmp_path / "a"), "--no-plots")
    assert done.returncode == 0 and told in done.stderr
    for quiet in (["-q"], ["--engine", "numpy"]):
        done = cli("sweep", str(path), "-o", str(tmp_path / quiet[-1]), "--no-plots", *quiet)
        assert done.returncode == 0 and "compiling the engine" not in done.stderr
    unlinked = scenario.load(CASE4, ["failures=[{robot: r1, at: 1}]"]).problem
    assert runner.compile_notice(unlinked, "auto") == ""  # numpy: nothing to compile


def test_a_trial_whose_draw_asks_for_too_much_work_is_refused_as_run_refuses_it(tmp_path):
    # The sweep's estimate is its base scenario's; a drawn simulation.dt of 1e-9 s (10^9 steps)
    # used to run until killed. Now that trial is refused, the other runs.
    spec = sweep.load(write(tmp_path, f"base: {CASE4}\ntrials: 2\nvary:\n  simulation.dt: "
                                      "{grid: [1.0e-9, 0.001]}\n"),
                      ["simulation.duration=1", "criteria.after=0.5", "simulation.log_rate=10"])
    outcome = sweeprun.run(spec, tmp_path / "out", max_work=1e8, plots=False)
    by_dt = {row["simulation.dt"]: row for row in outcome.rows}
    assert set(by_dt) == {"1e-09", "0.001"}, by_dt.keys()
    refused, ran = by_dt["1e-09"], by_dt["0.001"]
    assert refused["status"] == "invalid" and "more than --max-work 1e+08" in refused["error"]
    assert ran["status"] == "completed"
    # Each trial's own work, whatever the batch: two trials of 10 s (about 1.03e6 robot-steps
    # each, 1.06e6 as a batch of two) under a limit of 1.05e6 both run.
    spec = sweep.load(write(tmp_path, f"base: {CASE4}\ntrials: 4\nvary:\n  "
                                      "simulation.duration: {grid: [1, 10]}\n", "ten.yaml"),
                      ["simulation.duration=1", "criteria.after=0.5", "simulation.log_rate=10"])
    outcome = sweeprun.run(spec, tmp_path / "ten", max_work=1.05e6, batch_size=2, plots=False)
    assert {row["status"] for row in outcome.rows} == {"completed"}


def test_a_sweep_whose_every_draw_is_invalid_exits_1(tmp_path):
    # A typo in a vary path makes every trial invalid: nothing was measured, and CI must see it.
    path = write(tmp_path, f"base: {CASE4}\ntrials: 2\nvary:\n  control.kk: {{uniform: [1, 2]}}\n")
    done = cli("sweep", str(path), "-o", str(tmp_path / "out"), "--no-plots", "-q")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "all 2 draws are invalid; first:" in done.stdout and "unknown key 'kk'" in done.stdout


def test_a_script_that_sweeps_on_workers_without_a_main_guard_is_told_why_they_stop(tmp_path):
    # Each spawned worker imports the script again, which starts a pool of its own: the
    # workers stop, and the sweep used to end in a BrokenProcessPool traceback.
    write(tmp_path, f"base: {CASE4}\ntrials: 2\n", "sw.yaml")
    script = write(tmp_path, "import escortctl as ec\n"
                             "ec.sweep('sw.yaml', jobs=2, batch=1, overrides="
                             "{'simulation.duration': 1, 'criteria.after': 0.5})\n", "script.py")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode != 0
    # (the traceback's last line; multiprocessing's resource tracker may warn after it about
    # the semaphores the dead workers left)
    lines = done.stderr.strip().splitlines()
    assert f"RuntimeError: {executors.WORKER_DIED}" in lines, lines[-5:]


def test_a_sweep_says_when_its_trials_turned_more_than_half_a_turn_a_step(tmp_path):
    # A sweep at a coarse dt, to go fast, passed 100 % while every trial's robots turned
    # more than half a turn in one step (docs/method.md, One step): said in the summary and
    # on stderr; a trial's own dt or w_max when the sweep varies them; nothing at 1 ms.
    path = write(tmp_path, f"base: {CASE4}\ntrials: 3\nseed: 1\n"
                           "vary:\n  robots: {random_box: [-10, 10, -10, 10]}\n")
    coarse = cli("sweep", path, "--set", "simulation.dt=0.02", "--set",
                 "simulation.duration=2", "--set", "criteria.after=1", "-o", tmp_path / "a",
                 "-q", "--no-plots")
    assert "warning: 3 of 3 trials turned a robot more than half a turn in one step" in (
        coarse.stderr), coarse.stderr
    assert "**3 of 3 trials turned a robot" in (tmp_path / "a" / "summary.md").read_text()
    with open(tmp_path / "a" / "results.csv", newline="") as handle:  # (and none passes)
        assert [row["passed"] for row in csv.DictReader(handle)] == ["false"] * 3
    spec = sweep.load(path)  # (the bundled 1 ms: the first row; the summary of none: below)
    assert "half a turn" not in sweepreport.summary(spec, [])
    rows = [{"peak_turn_rate": "400", "simulation.dt": "0.001"},
            {"peak_turn_rate": "400", "actuators.w_max": "100", "simulation.dt": "0.02"},
            {"peak_turn_rate": "400", "simulation.dt": "0.02"}, {"peak_turn_rate": ""}]
    assert sweepreport.unresolved(spec, rows) == 1
