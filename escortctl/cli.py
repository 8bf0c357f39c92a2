"""The ``escortctl`` command line: parses arguments and calls the library.

Heavy modules (scipy, sympy, matplotlib, the engine) are imported inside the commands that use
them, so that ``escortctl --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from escortctl import __version__

if TYPE_CHECKING:  # imported lazily at run time, to keep --help fast
    from escortctl.reports.check import TargetResult
    from escortctl.run import Report
    from escortctl.scenario import LoadedScenario

app = typer.Typer(
    name="escortctl",
    help="Simulate teams of unicycle robots escorting and patrolling a moving target, "
    "and check that they did it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="PATH=VALUE",
                 help="Override a scenario field, e.g. --set control.k1=4 (repeatable)."),
]


class Engine(StrEnum):
    """Which engine simulates (see escortctl.engine.choose_engine)."""

    auto = "auto"
    numpy = "numpy"
    compiled = "compiled"


EngineOption = Annotated[Engine, typer.Option(
    "--engine", envvar="ESCORTCTL_ENGINE",
    help="auto: the compiled kernel when numba is installed and the scenario allows it, else "
         "numpy; numpy: the reference; compiled: the kernel or an error.")]

AllowOption = Annotated[
    bool,
    typer.Option("--allow-assumption-violations",
                 help="Report violations of Assumption 3 as warnings instead of errors."),
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"escortctl {__version__}")
        raise typer.Exit()


def _ignore_file_size_signal() -> None:
    # Past `ulimit -f` the kernel sends SIGXFSZ, which kills the process mid-write; ignored,
    # the write fails with EFBIG instead and is reported like a full disk.
    import signal

    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Simulate teams of unicycle robots escorting and patrolling a moving target."""
    _ignore_file_size_signal()


def _err(line: str) -> None:
    typer.echo(line, err=True)


def _check_set_syntax(settings: list[str] | None) -> list[str]:
    """--set PATH=VALUE with a dotted PATH of non-empty parts; otherwise a usage error."""
    for text in settings or []:
        path = text.split("=", 1)[0].strip()
        if "=" not in text or not path or any(not part for part in path.split(".")):
            _err(f"--set {text}: expected PATH=VALUE with a dotted path, e.g. control.k1=4")
            raise typer.Exit(2)
    return list(settings or [])


def _refuse_special(path: Path) -> None:
    """Logs are replaced atomically by renaming; never rename over a device or a link."""
    if path.is_symlink() or (path.exists() and not path.is_file()):
        _err(f"{path}: is not a regular file; give the path of a file to write")
        raise typer.Exit(1)


@app.command()
def validate(
    files: Annotated[list[Path], typer.Argument(help="Scenario files (.yaml).",
                                                show_default=False)],
    set_: SetOption = None,
    allow_assumption_violations: AllowOption = False,
) -> None:
    """Check scenario files; print every problem as FILE:LINE:COL: field: message.

    Exit 0 when every file is valid, 1 when any is not, 2 on usage errors.
    """
    from escortctl.scenario import load
    from escortctl.scenario.errors import ScenarioError

    settings = _check_set_syntax(set_)
    failed = 0
    for file in files:
        try:
            loaded = load(file, settings,
                          allow_assumption_violations=allow_assumption_violations)
        except ScenarioError as exc:
            failed += 1
            for issue in exc.issues:
                _err(str(issue))
            continue
        for warning in loaded.warnings:
            _err(str(warning))
        from escortctl.evaluation.predict import analyze

        imp = loaded.problem.imperfections
        limited = math.isfinite(imp.v_max) or math.isfinite(imp.w_max)
        for finding in analyze(loaded, commands=limited):
            if finding.verdict == "warning":
                _err(f"{file}: warning: {finding.topic}: {finding.quantity}"
                     + (f" = {finding.value:.4g}{finding.unit}" if finding.value is not None
                        else "") + (f"; {finding.note}" if finding.note else "")
                     + " (escortctl analyze for the rest)")
        p = loaded.problem
        typer.echo(f"{file}: valid ({p.n} robots, {p.edges.count} edges, smallest eigenvalue "
                   f"of H = {loaded.facts.smallest_eigenvalue:.4g}, peak target speed "
                   f"{loaded.facts.peak_target_speed:.4g} m/s)")
    if failed:
        if len(files) > 1:
            _err(f"{failed} of {len(files)} files are invalid")
        raise typer.Exit(1)


def _load_or_exit(scenario: Path, settings: list[str], allow: bool) -> LoadedScenario:
    """The validated scenario, or its problems one per line and exit 1."""
    from escortctl.scenario import load
    from escortctl.scenario.errors import ScenarioError

    try:
        return load(scenario, settings, allow_assumption_violations=allow)
    except ScenarioError as exc:
        for issue in exc.issues:
            _err(str(issue))
        raise typer.Exit(1) from None


@app.command()
def analyze(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (.yaml).", show_default=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead.")] = False,
    set_: SetOption = None,
    allow_assumption_violations: AllowOption = False,
) -> None:
    """Predict before running: assumptions with their margins, settling times against the
    tolerances, the graph's cycles (twisted equilibria) and the commands at t = 0.

    Exit 0 (warnings included), 1 on an invalid scenario.
    """
    from escortctl.evaluation.predict import analyze as findings_of

    loaded = _load_or_exit(scenario, _check_set_syntax(set_), allow_assumption_violations)
    findings = findings_of(loaded)
    if as_json:
        typer.echo(json.dumps({"scenario": str(scenario),
                               "findings": [f.as_dict() for f in findings]}, indent=2))
        return
    typer.echo(f"{scenario}: {loaded.problem.n} robots, {loaded.problem.edges.count} edges")
    for finding in findings:
        typer.echo(finding.line())


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (.yaml).", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Log file to write (default: runs/<name>.mcap).")] = None,
    set_: SetOption = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    allow_assumption_violations: AllowOption = False,
    max_log_size: Annotated[str, typer.Option(
        "--max-log-size", help="Refuse runs whose log would be larger (e.g. 500MB, 4GB).")
                            ] = "2GB",
    engine: EngineOption = Engine.auto,
) -> None:
    """Validate and simulate a scenario, write its MCAP log and print a summary.

    Exit 0 when the run completed, 1 on invalid input or a failed run (non-finite state),
    130 when interrupted (the log is still finished and valid).
    """
    loaded = _load_or_exit(scenario, _check_set_syntax(set_), allow_assumption_violations)
    for warning in loaded.warnings:
        _err(str(warning))
    destination = output if output is not None else Path("runs") / f"{loaded.problem.name}.mcap"
    if output is None:
        try:
            destination.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            _err(f"{destination.parent}: cannot create the log directory: "
                 f"{exc.strerror or exc}")
            raise typer.Exit(1) from None
    elif not destination.parent.is_dir():
        problem = "is not a directory" if destination.parent.exists() else "does not exist"
        _err(f"{destination}: {destination.parent} {problem}")
        raise typer.Exit(1)
    if destination.is_dir():
        _err(f"{destination}: is a directory; give a file name such as run.mcap")
        raise typer.Exit(1)
    _refuse_special(destination)
    _check_log_size(loaded, destination, max_log_size)
    report = _simulate(loaded, destination, quiet, engine.value)
    _print_report(report)
    if report.status == "interrupted":
        raise typer.Exit(130)
    if report.status != "completed":
        raise typer.Exit(1)


def _parse_size(text: str) -> int:
    import re

    match = re.fullmatch(r"\s*([0-9.]+)\s*([kKmMgGtT]?)(i?)[bB]?\s*", text)
    if not match:
        _err(f"--max-log-size {text}: expected a size such as 500MB or 4GB")
        raise typer.Exit(2)
    number, unit, binary = match.groups()
    base = 1024 if binary else 1000
    try:
        return int(float(number) * base ** " kmgt".index(unit.lower() or " "))
    except (ValueError, OverflowError):
        _err(f"--max-log-size {text}: expected a size such as 500MB or 4GB")
        raise typer.Exit(2) from None


def _human(size: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if size < 1000 or unit == "TB":
            return f"{size:.3g} {unit}"
        size /= 1000
    return f"{size:.3g} TB"


def _check_log_size(loaded: LoadedScenario, destination: Path, limit_text: str) -> None:
    """Refuse, before simulating, a run whose log would exceed the limit or the free space."""
    import shutil

    from escortctl.log.writer import estimated_size

    p = loaded.problem
    frames = p.steps // p.log_every + 1
    size = estimated_size(p.n, frames)
    limit = _parse_size(limit_text)
    rate = 1.0 / (p.dt * p.log_every)
    advice = (f"lower simulation.log_rate (now {rate:g} Hz) or shorten simulation.duration "
              f"(now {p.duration:g} s)")
    if size > limit:
        _err(f"{loaded.file}: the log would hold {frames} frames of {p.n} robots, about "
             f"{_human(size)} ({p.steps} steps), more than --max-log-size {limit_text}; "
             f"{advice}, or raise --max-log-size")
        raise typer.Exit(1)
    free = shutil.disk_usage(destination.parent).free
    if size > free:
        _err(f"{destination}: the log would need about {_human(size)} but only {_human(free)} "
             f"is free; {advice}")
        raise typer.Exit(1)


def _simulate(loaded: LoadedScenario, destination: Path, quiet: bool, engine: str) -> Report:
    from escortctl import run as runner
    from escortctl.engine import EngineUnavailableError, choose_engine

    try:
        choose_engine(loaded.problem, engine)
    except EngineUnavailableError as exc:
        _err(f"{loaded.file}: --engine compiled: {exc}")
        raise typer.Exit(1) from None
    steps = loaded.problem.steps
    show = not quiet and sys.stdout.isatty()
    try:
        if not show:
            return runner.run(loaded, destination, engine=engine)
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeRemainingColumn(), transient=True) as progress:
            task = progress.add_task(loaded.problem.name, total=steps)
            return runner.run(loaded, destination, engine=engine,
                              on_progress=lambda k: progress.update(task, completed=k))
    except OSError as exc:
        _err(f"{destination}: cannot write the log: {exc.strerror or exc}")
        raise typer.Exit(1) from None


def _print_report(report: Report) -> None:
    from rich.console import Console

    from escortctl.reports import summary

    # Off a terminal rich would wrap at 80 columns; logs and CI pages are wider.
    console = Console(highlight=False, width=None if sys.stdout.isatty() else 150)
    console.print(summary.robot_table(report))
    for line in (summary.event_lines(report) + summary.verdict_lines(report)
                 + summary.twist_lines(report)):
        console.print(line, markup=False)
    if report.reason:
        _err(f"{report.loaded.file}: run {report.status}: {report.reason}")
    console.print(f"log: {report.log_path}", markup=False)
    console.print(f"wall time {report.wall_time:.2f} s, {report.steps_per_second:,.0f} steps/s "
                  f"({report.steps_per_second * report.loaded.problem.n:,.0f} robot-steps/s, "
                  f"{report.engine} engine)",
                  markup=False)


@app.command()
def check(
    targets: Annotated[list[str], typer.Argument(
        help="Logs (.mcap) or scenarios (.yaml, run first); globs are expanded.",
        show_default=False)],
    junit: Annotated[Path | None, typer.Option("--junit", help="Write a JUnit XML report.")
                     ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON report instead.")
                       ] = False,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1,
                                      help="Run scenarios in N parallel processes.")] = 1,
    set_: SetOption = None,
    baseline: Annotated[Path | None, typer.Option(
        "--baseline", help="Fail when a settling time is later than this baseline's by more "
                           "than --baseline-tolerance, or a passing criterion now fails.")
                        ] = None,
    baseline_tolerance: Annotated[float, typer.Option(
        "--baseline-tolerance", min=0.0, help="Allowed slow-down, as a fraction.")] = 0.10,
    write_baseline: Annotated[Path | None, typer.Option(
        "--write-baseline", help="Record these settling times as a baseline file.")] = None,
) -> None:
    """Check runs against their scenario's criteria; exit 0 all pass, 1 any fails (or regresses
    against --baseline), 2 any target cannot be read (missing, truncated or corrupt log,
    invalid scenario), 130 when interrupted."""
    import glob

    from escortctl.reports import check as checking

    overrides = _check_set_syntax(set_)
    expanded: list[str] = []
    for target in targets:
        matches = sorted(glob.glob(target)) if glob.has_magic(target) else [target]
        expanded += matches or [target]
    logs = [t for t in expanded if t.endswith(".mcap")]
    if logs and overrides:
        try:
            checking.check_overrides(overrides)
        except checking.UsageError as exc:
            _err(f"escortctl check: {exc}")
            raise typer.Exit(2) from None
    from escortctl.reports import baseline as baselines

    reference = None
    if baseline is not None:
        try:
            reference = baselines.read(baseline)
        except ValueError as exc:
            _err(f"escortctl check: {exc}")
            raise typer.Exit(2) from None
    try:
        results = checking.check_targets(expanded, overrides, jobs)
    except KeyboardInterrupt:
        _err("escortctl check: interrupted; no verdict")
        raise typer.Exit(130) from None
    if reference is not None:
        for result in results:
            result.regressions = baselines.regressions(result, reference, baseline_tolerance)
            if result.regressions and result.outcome == "pass":
                result.outcome = "fail"
                result.message = (f"{len(result.regressions)} regressions against "
                                  f"{baseline}: {result.regressions[0]}")
    if write_baseline is not None:
        try:
            baselines.write(write_baseline, results)
        except OSError as exc:
            _err(f"{write_baseline}: cannot write the baseline: {exc.strerror or exc}")
            raise typer.Exit(2) from None
    if as_json:
        sys.stdout.write(checking.dump_json(results))
    else:
        for result in results:
            _print_check(result)
        counts = {o: sum(r.outcome == o for r in results) for o in ("pass", "fail", "error")}
        typer.echo(f"{counts['pass']} passed, {counts['fail']} failed, {counts['error']} "
                   "unreadable")
    if junit is not None:
        try:
            junit.write_text(checking.junit_xml(results))
        except OSError as exc:
            _err(f"{junit}: cannot write the JUnit report: {exc.strerror or exc}")
            raise typer.Exit(2) from None
    outcomes = {r.outcome for r in results}
    raise typer.Exit(2 if "error" in outcomes else 1 if "fail" in outcomes else 0)


def _print_check(result: TargetResult) -> None:
    from escortctl.evaluation.measures import UNITS

    if result.outcome == "error":
        _err(f"ERROR {result.message}")
        return
    typer.echo(f"== {result.target} (log {result.log_path}, run {result.run_status}"
               + (f", criteria after {result.after:g} s)" if result.verdicts else ")"))
    if result.verdicts:
        typer.echo(f"   {'criterion':<17} {'subject':<12} {'worst':>10}  {'settled':>9}  "
                   f"{'tolerance':>9}  result")
    for v in result.verdicts:
        settled = "never" if v.settling_time is None else f"{v.settling_time:.2f} s"
        typer.echo(f"   {v.criterion:<17} {v.subject:<12} {v.worst:>10.3g}  {settled:>9}  "
                   f"{v.tolerance:>9g}  {'PASS' if v.passed else 'FAIL'}  "
                   f"({UNITS[v.criterion]})")
    for line in result.twists:
        typer.echo(f"   TWISTED {line}")
    for line in result.regressions:
        typer.echo(f"   REGRESSION {line}")
    typer.echo(f"{'PASS' if result.outcome == 'pass' else 'FAIL'} {result.message}")


@contextmanager
def _reading_log_writing(output: Path, what: str) -> Iterator[None]:
    """Exit 2 with one line for a log that cannot be read, 1 for output that cannot be
    written."""
    from escortctl.log import reader as logreader

    try:
        yield
    except logreader.LogError as exc:
        _err(str(exc))
        raise typer.Exit(2) from None
    except OSError as exc:
        _err(f"{output}: cannot write {what}: {exc.strerror or exc}")
        raise typer.Exit(1) from None


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep file (.yaml).", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Folder for the results (default: runs/sweep-<name>).")] = None,
    keep_logs: Annotated[str, typer.Option(
        "--keep-logs", help="Keep MCAP logs of the failed trials, all or none.")] = "failed",
    resume: Annotated[bool, typer.Option(
        "--resume", help="Continue an interrupted sweep in its folder.")] = False,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1,
                                      help="Run batches in N local processes.")] = 1,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="A Dask distributed scheduler, e.g. tcp://host:8786 "
                            "(extra escortctl[dask]).")] = None,
    batch: Annotated[int, typer.Option(
        "--batch", min=1, help="Most trials per engine call (trials that differ only in "
                               "initial poses and seed share one).")] = 250,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    allow_assumption_violations: AllowOption = False,
    engine: EngineOption = Engine.auto,
) -> None:
    """Run many trials of a scenario with drawn parameters or initial poses; write
    results.csv, summary.md (success rates with 95 % Wilson intervals, settling-time
    quantiles) and plots.

    Exit 0 when every trial has a row, 1 on an invalid sweep file or folder, 130 when
    interrupted (finished rows are kept; --resume continues).
    """
    from escortctl.scenario.errors import ScenarioError
    from escortctl.sweep import run as sweeprun
    from escortctl.sweep import spec as sweeps

    if keep_logs not in sweeprun.KEEP:
        _err(f"--keep-logs {keep_logs}: choose one of {', '.join(sweeprun.KEEP)}")
        raise typer.Exit(2)
    try:
        spec = sweeps.load(sweep_file)
    except ScenarioError as exc:
        for issue in exc.issues:
            _err(str(issue))
        raise typer.Exit(1) from None
    folder = output if output is not None else Path("runs") / f"sweep-{sweep_file.stem}"
    show = not quiet and sys.stdout.isatty()
    try:
        if show:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                          MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                          transient=True) as progress:
                task = progress.add_task(f"sweep {sweep_file.stem}", total=spec.trials)
                outcome = sweeprun.run(
                    spec, folder, keep_logs=keep_logs, resume=resume, workers=jobs,
                    scheduler=scheduler, batch_size=batch, engine=engine.value,
                    allow_assumption_violations=allow_assumption_violations,
                    on_progress=lambda done, total: progress.update(task, completed=done))
        else:
            outcome = sweeprun.run(
                spec, folder, keep_logs=keep_logs, resume=resume, workers=jobs,
                scheduler=scheduler, batch_size=batch, engine=engine.value,
                allow_assumption_violations=allow_assumption_violations)
    except (sweeprun.SweepError, RuntimeError, OSError) as exc:
        _err(f"escortctl sweep: {exc}")
        raise typer.Exit(1) from None
    _print_sweep(outcome)
    if outcome.interrupted:
        _err(f"interrupted: {len(outcome.rows)} of {spec.trials} trials are in "
             f"{folder / 'results.csv'}; run again with --resume to finish")
        raise typer.Exit(130)


def _print_sweep(outcome: Any) -> None:
    from escortctl.sweep.results import wilson

    rows = outcome.rows
    ran = [r for r in rows if r["status"] != "invalid"]
    passed = sum(r["passed"] == "true" for r in ran)
    invalid = len(rows) - len(ran)
    if ran:
        low, high = wilson(passed, len(ran))
        typer.echo(f"success {passed} / {len(ran)} = {100 * passed / len(ran):.1f} % "
                   f"(95 % Wilson interval {100 * low:.1f} - {100 * high:.1f} %)"
                   + (f"; {invalid} invalid draws" if invalid else ""))
    elif rows:
        typer.echo(f"all {invalid} draws are invalid; first: {rows[0]['error']}")
    if outcome.done_before:
        typer.echo(f"resumed: {outcome.done_before} trials were done, {outcome.ran} run now")
    typer.echo(f"results: {outcome.folder / 'results.csv'}, {outcome.folder / 'summary.md'}"
               + (f", {len(outcome.plots)} plots" if outcome.plots else ""))


FormatOption = Annotated[str, typer.Option("--format", help="png, svg or pdf.")]
PanelsOption = Annotated[list[str] | None, typer.Option(
    "--panels", help="Panels to draw (repeatable): trajectories, radius, angular-velocity, "
    "spacing, estimation, inputs, sheet. Default: all.")]


def _panels_or_exit(command: str, panels: list[str] | None, fmt: str) -> tuple[str, ...]:
    """The chosen panels (comma lists allowed); exit 1 naming an unknown panel or format."""
    from escortctl.reports import plot as plotting

    chosen = tuple(p for item in (panels or []) for p in item.split(",") if p) or plotting.PANELS
    unknown = [p for p in chosen if p not in plotting.PANELS]
    if unknown or fmt not in plotting.FORMATS:
        what = (f"unknown panel {unknown[0]!r}; choose from {', '.join(plotting.PANELS)}"
                if unknown else f"unknown format {fmt!r}; choose from png, svg, pdf")
        _err(f"escortctl {command}: {what}")
        raise typer.Exit(1)
    return chosen


@app.command()
def plot(
    log: Annotated[Path, typer.Argument(help="Log file (.mcap).", show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the images.")
                      ] = Path("runs/plots"),
    fmt: FormatOption = "png",
    panels: PanelsOption = None,
) -> None:
    """Draw the paper's figures from a log (headless); prints the files written.

    Exit 0 on success, 1 on a bad option, 2 when the log cannot be read.
    """
    from escortctl.log import reader as logreader
    from escortctl.reports import plot as plotting

    chosen = _panels_or_exit("plot", panels, fmt)
    with _reading_log_writing(output, "the images"):
        written = plotting.render(logreader.read(log), output, chosen, fmt)
    for path in written:
        typer.echo(str(path))


@app.command()
def compare(
    log_a: Annotated[Path, typer.Argument(help="The first log (.mcap): solid lines, the "
                                          "reference of the change column.", show_default=False)],
    log_b: Annotated[Path, typer.Argument(help="The second log (.mcap): dashed lines.",
                                          show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the images and "
                                         "the table (Markdown).")] = Path("runs/compare"),
    labels: Annotated[list[str] | None, typer.Option(
        "--label", help="Names of the two runs in the legends and the table, given twice "
        "(default: the file names, or A and B when they are the same).")] = None,
    fmt: FormatOption = "png",
    panels: PanelsOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the table as JSON instead.")
                       ] = False,
) -> None:
    """Overlay two runs on the panels of plot and print their settling times and worst errors
    side by side; writes <A>-vs-<B>-<panel>.png and <A>-vs-<B>.md.

    Exit 0 on success, 1 on a bad option or unwritable output, 2 when a log cannot be read.
    """
    from escortctl.log import reader as logreader
    from escortctl.reports import comparison
    from escortctl.reports import plot as plotting

    chosen = _panels_or_exit("compare", panels, fmt)
    if labels is not None and (len(labels) != 2 or labels[0] == labels[1]):
        _err("escortctl compare: give --label twice, with two different names (one per log)")
        raise typer.Exit(1)
    names = labels or ([log_a.stem, log_b.stem] if log_a.stem != log_b.stem else ["A", "B"])
    stem = f"{names[0]}-vs-{names[1]}".replace("/", "_")
    with _reading_log_writing(output, "the comparison"):
        contexts = [plotting.context(logreader.read(log_a)),
                    plotting.context(logreader.read(log_b))]
        table = comparison.rows(*contexts)
        written = plotting.render_overlay(contexts, names, output, stem, chosen, fmt)
        summary = output / f"{stem}.md"
        comparison.write_markdown(summary, table, names, [log_a, log_b])
    if as_json:
        sys.stdout.write(comparison.as_json(table, names, [str(log_a), str(log_b)]))
        return
    _print_comparison(table, names)
    for path in [*written, summary]:
        typer.echo(str(path))


def _print_comparison(table: Any, names: list[str]) -> None:
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    # Plain Text cells: labels and file names are the user's, not rich markup.
    view = Table(title=Text(f"{names[0]} vs {names[1]} (change: {names[1]} against "
                            f"{names[0]})"), title_justify="left")
    view.add_column("measure")
    view.add_column(Text(names[0]), justify="right")
    view.add_column(Text(names[1]), justify="right")
    view.add_column("change", justify="right")
    for row in table:
        view.add_row(Text(f"{row.metric}{f' ({row.unit})' if row.unit else ''}"),
                     Text(row.cell(0)), Text(row.cell(1)),
                     Text(row.change, style="red" if row.worse else ""))
    Console(width=max(100, Console().width)).print(view)


@app.command()
def animate(
    log: Annotated[Path, typer.Argument(help="Log file (.mcap).", show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="The .gif (or .mp4) to write.")
                      ] = Path("runs/animation.gif"),
    speed: Annotated[float, typer.Option("--speed", min=0.01,
                                         help="Simulated seconds per second of animation.")
                     ] = 2.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Animate the trajectories of a log: robots, fading trails, target, circle, estimates.

    Exit 0 on success, 1 on a bad option or unwritable output, 2 when the log cannot be read.
    """
    from escortctl.log import reader as logreader
    from escortctl.reports import animation

    with _reading_log_writing(output, "the animation"):
        data = logreader.read(log)
        if not output.parent.is_dir() or output.is_dir():
            _err(f"{output}: " + ("is a directory; give a file such as case.gif" if
                                  output.is_dir() else f"{output.parent} does not exist"))
            raise typer.Exit(1)
        if data.t.size < 2:
            _err(f"{log}: the log holds {data.t.size} sample; an animation needs two or more")
            raise typer.Exit(1)
        total = len(animation.frame_indices(data.t, speed))
        try:
            if quiet or not sys.stderr.isatty():
                animation.animate(data, output, speed=speed)
            else:
                from rich.progress import (
                    BarColumn,
                    MofNCompleteColumn,
                    Progress,
                    TimeRemainingColumn,
                )

                with Progress("[bold]frames", BarColumn(), MofNCompleteColumn(),
                              TimeRemainingColumn(), transient=True) as progress:
                    task = progress.add_task("frames", total=total)
                    animation.animate(data, output, speed=speed, on_progress=lambda i, n:
                                      progress.update(task, completed=i))
        except animation.AnimationError as exc:
            _err(str(exc))
            raise typer.Exit(1) from None
    typer.echo(f"{output} ({total} frames)")


@app.command()
def schema(
    output: Annotated[Path | None, typer.Option("-o", "--output",
                                                help="Write to this file instead of stdout.")
                      ] = None,
    state: Annotated[bool, typer.Option("--state", help="The schema of the log's "
                                        "/escort/state messages instead.")] = False,
) -> None:
    """Print the JSON Schema of scenario files (for editors and other tools)."""
    if state:
        from escortctl.log.format import state_schema as make
    else:
        from escortctl.scenario.model import json_schema as make

    text = json.dumps(make(), indent=2) + "\n"
    if output is None:
        sys.stdout.write(text)
        return
    try:
        output.write_text(text)
    except OSError as exc:
        _err(f"{output}: cannot write the schema: {exc.strerror or exc}")
        raise typer.Exit(1) from None
