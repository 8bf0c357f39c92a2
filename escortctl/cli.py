"""The ``escortctl`` command line: options in, one library call, lines out, an exit code.

Each command parses its options, calls the library (the rules live there, with their tests),
prints the lines it gets back and maps errors and outcomes to exit codes
(:mod:`escortctl.terminal`). Heavy modules (numpy, pydantic, matplotlib, the engine) are
imported inside the commands that use them, so that ``escortctl --help`` stays fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from escortctl import __version__, terminal

app = typer.Typer(
    name="escortctl",
    help="Simulate teams of unicycle robots escorting and patrolling a moving target, "
    "and check that they did it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    cls=terminal.OneLineUsage,  # usage errors in one line; SIGTERM like Ctrl-C
)


def _engines() -> tuple[str, ...]:
    from escortctl.engine import ENGINES

    return ENGINES


#: Which engine simulates: escortctl.engine.ENGINES (see escortctl.engine.choose_engine).
Engine = terminal.deferred_enum("Engine", _engines)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="PATH=VALUE", callback=terminal.check_settings,
                 help="Override a scenario field, e.g. --set control.k1=4 (repeatable)."),
]
EngineOption = Annotated[Engine, typer.Option(
    "--engine", envvar="ESCORTCTL_ENGINE",
    help="auto: the compiled kernel when numba is installed and the scenario allows it, else "
         "numpy; numpy: the reference; compiled: the kernel or an error.")]
AllowOption = Annotated[
    bool,
    typer.Option("--allow-assumption-violations",
                 help="Report violations of Assumption 3 as warnings instead of errors."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]
NoLogOption = Annotated[bool, typer.Option(
    "--no-log", help="Simulate and judge without writing a log.")]
MaxWorkOption = Annotated[float, typer.Option("--max-work", min=0, help="Refuse runs of more "
                          "robot-steps, steps x (robots + 100): 1e10 is ~17 min compiled.")]
FormatOption = Annotated[str, typer.Option("--format", help="png, svg or pdf.")]
PanelsOption = Annotated[list[str] | None, typer.Option(
    "--panels", help="Panels to draw (repeatable): trajectories, radius, angular-velocity, "
    "spacing, estimation, separation, inputs, sheet. Default: all.")]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"escortctl {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Simulate teams of unicycle robots escorting and patrolling a moving target."""
    terminal.ignore_file_size_signal()


@app.command("validate")
def validate_command(
    files: Annotated[list[Path], typer.Argument(help="Scenario files (.yaml).",
                                                show_default=False)],
    set_: SetOption = None,
    allow_assumption_violations: AllowOption = False,
) -> None:
    """Check scenario files; print every problem as FILE:LINE:COL: field: message.

    Exit 0 when every file is valid, 1 when any is not, 2 on usage errors.
    """
    from escortctl.reports.validation import validate

    failed = 0
    for file in files:
        valid, lines = validate(file, set_ or [], allow_assumption_violations)
        failed += not valid
        terminal.echo(lines)
    if failed and len(files) > 1:
        terminal.err(f"{failed} of {len(files)} files are invalid")
    if failed:
        raise typer.Exit(1)


@app.command("analyze")
def analyze_command(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (.yaml).", show_default=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON (methods, seconds).")] = False,
    set_: SetOption = None,
    allow_assumption_violations: AllowOption = False,
) -> None:
    """Predict before running: assumptions with their margins, this start's settling times
    against the tolerances and whether it ends twisted, and the commands at t = 0.

    Exit 0 (warnings included), 1 on an invalid scenario.
    """
    from escortctl.evaluation.predict import report

    loaded = terminal.load_or_exit(scenario, set_, allow_assumption_violations)
    for warning in loaded.warnings:
        terminal.err(str(warning))
    typer.echo(report(str(scenario), loaded, as_json))


@app.command("run")
def run_command(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (.yaml).", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Log file to write (default: runs/<name>.mcap).")] = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
    allow_assumption_violations: AllowOption = False,
    max_log_size: Annotated[str, typer.Option(
        "--max-log-size", help="Refuse runs whose log would be larger (e.g. 500MB, 4GB).")
                            ] = "2GB",
    engine: EngineOption = "auto",
    no_log: NoLogOption = False,
    max_work: MaxWorkOption = 1e10,
) -> None:
    """Validate and simulate a scenario, write its MCAP log (default runs/<name>.mcap, with
    --set runs/<name>-<hash>.mcap; it says when it replaces one) and print a summary.

    Exit 0 when the run completed, 1 on invalid input, a refused run (--max-work, log size)
    or a failed one (non-finite state), 2 on a usage error (-o the scenario), 130 when
    interrupted by Ctrl-C, 143 by SIGTERM (the log is still finished and valid).
    """
    from rich.console import Console

    from escortctl import run
    from escortctl.engine import EngineUnavailableError
    from escortctl.reports import summary

    loaded = terminal.load_or_exit(scenario, set_, allow_assumption_violations)
    for warning in loaded.warnings:
        terminal.err(str(warning))
    with terminal.usage_errors(), terminal.exit_on(run.RefusedError, 1):
        log = run.prepare_log(loaded, output, max_log_size, log=not no_log, max_work=max_work)
    show = not quiet and sys.stdout.isatty()
    with (terminal.exit_on(OSError, 1, lambda exc: terminal.cannot_write(log, "the log", exc)),
          terminal.exit_on(EngineUnavailableError, 1,
                           lambda exc: f"{loaded.file}: --engine compiled: {exc}"),
          terminal.progress(loaded.problem.name, loaded.problem.steps, show) as update):
        report = run.run(loaded, log, engine=engine.value, on_progress=update)
    # Off a terminal rich would wrap at 80 columns; logs and CI pages are wider.
    console = Console(highlight=False, width=None if sys.stdout.isatty() else 150)
    console.print(summary.robot_table(report))
    terminal.echo(summary.run_lines(report), console)
    if report.status != "completed":
        raise typer.Exit(130 if report.status == "interrupted" else 1)


@app.command("check")
def check_command(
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
    baseline_file: Annotated[Path | None, typer.Option(
        "--baseline", help="Fail when a settling time is later than this baseline's by more "
                           "than --baseline-tolerance, or a passing criterion now fails.")
                             ] = None,
    baseline_tolerance: Annotated[float, typer.Option(
        "--baseline-tolerance", min=0.0, help="Allowed slow-down, as a fraction.")] = 0.10,
    write_baseline: Annotated[Path | None, typer.Option(
        "--write-baseline", help="Record these settling times as a baseline file.")] = None,
    no_log: NoLogOption = False,
    max_work: MaxWorkOption = 1e10,
) -> None:
    """Check runs against their scenario's criteria (a scenario is run first, into
    runs/<name>[-<hash of --set>].check.mcap); exit 0 all pass, 1 any fails (or regresses
    against --baseline), 2 any target cannot be read (missing, truncated or corrupt log,
    invalid or refused scenario) or a usage error (an output that is an input), 130 when
    interrupted by Ctrl-C, 143 by SIGTERM."""
    from escortctl.reports import baseline, check

    overrides = set_ or []
    expanded = check.expand(targets)
    # A --set a log cannot take (check.UsageError), or a file that is not a baseline.
    with terminal.exit_on(ValueError, 2, terminal.usage):
        check.check_overrides(expanded, overrides)
        check.refuse_same_files(expanded, overrides, baseline_file,
                                [("--junit", junit), ("--write-baseline", write_baseline)],
                                log=not no_log)
        reference = None if baseline_file is None else baseline.read(baseline_file)
    with terminal.exit_on(KeyboardInterrupt, 130,
                          lambda _: "escortctl check: interrupted; no verdict"):
        results = check.check_targets(expanded, overrides, jobs, log=not no_log,
                                      max_work=max_work)
    if reference is not None:
        results = baseline.apply(results, reference, baseline_tolerance, baseline_file)
    if write_baseline is not None:
        terminal.write_or_exit(write_baseline, "the baseline", baseline.dumps(results))
    if as_json:
        sys.stdout.write(check.dump_json(results))
    else:
        for result in results:
            terminal.echo(check.text_lines(result))
        typer.echo(check.count_line(results))
    if junit is not None:
        terminal.write_or_exit(junit, "the JUnit report", check.junit_xml(results))
    raise typer.Exit(check.exit_code(results))


@app.command("sweep")
def sweep_command(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep file (.yaml).", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Folder for the results (default: runs/sweep-<name>).")] = None,
    keep_logs: Annotated[str, typer.Option(
        "--keep-logs", help="Keep MCAP logs of the failed trials, all or none.")] = "failed",
    resume: Annotated[bool, typer.Option(
        "--resume", help="Continue an interrupted sweep in its folder.")] = False,
    overwrite: Annotated[bool, typer.Option(
        "--overwrite", help="Run again into a folder that holds a sweep's results, replacing "
                            "them (only the files a sweep writes are removed).")] = False,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1,
                                      help="Run batches in N local processes.")] = 1,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="A Dask distributed scheduler, e.g. tcp://host:8786 "
                            "(extra escortctl[dask]).")] = None,
    batch: Annotated[int, typer.Option(
        "--batch", min=1, help="Most trials per engine call (trials that differ only in "
                               "initial poses and seed share one).")] = 250,
    quiet: QuietOption = False,
    allow_assumption_violations: AllowOption = False,
    engine: EngineOption = "auto",
    max_work: MaxWorkOption = 1e10,
) -> None:
    """Run many trials of a scenario with drawn parameters or initial poses; write
    results.csv, summary.md (success rates with 95 % Wilson intervals, settling-time
    quantiles) and plots.

    Exit 0 when every trial has a row, 1 on an invalid sweep file or folder or a refused
    sweep (--max-work), 2 on a usage error, 130 when interrupted by Ctrl-C, 143 by SIGTERM
    (finished rows are kept; --resume continues).
    """
    from escortctl.sweep import results, run, spec

    with terminal.usage_errors():
        run.check_options(keep_logs, resume, overwrite)
    with terminal.exit_on_issues():
        sweep = spec.load(sweep_file)
    show = not quiet and sys.stdout.isatty()
    with (terminal.usage_errors(),
          terminal.exit_on((run.SweepError, RuntimeError, OSError), 1,
                           lambda exc: f"escortctl sweep: {exc}"),
          terminal.progress(f"sweep {sweep_file.stem}", sweep.trials, show, elapsed=True)
          as update):
        outcome = run.run(
            sweep, output or run.default_folder(sweep_file), keep_logs=keep_logs, resume=resume,
            overwrite=overwrite, max_work=max_work, workers=jobs, scheduler=scheduler,
            batch_size=batch, engine=engine.value,
            allow_assumption_violations=allow_assumption_violations,
            on_progress=None if update is None else lambda done, _total: update(done))
    terminal.echo(results.summary_lines(outcome))
    if outcome.interrupted:
        raise typer.Exit(130)


@app.command("plot")
def plot_command(
    log: Annotated[Path, typer.Argument(help="Log file (.mcap).", show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the images.")
                      ] = Path("runs/plots"),
    fmt: FormatOption = "png",
    panels: PanelsOption = None,
) -> None:
    """Draw the paper's figures from a log (headless); prints the files written.

    Exit 0 on success, 1 when the images cannot be written, 2 on a usage error (a bad option,
    an image that would be written over the log) or when the log cannot be read.
    """
    from escortctl.log import reader
    from escortctl.reports import plot

    chosen = terminal.panels_or_exit(panels, fmt)
    terminal.distinct([("the log", log)], plot.render_paths(log, output, chosen, fmt))
    with terminal.reading_log_writing(output, "the images"):
        written = plot.render(reader.read(log), output, chosen, fmt)
    for path in written:
        typer.echo(str(path))


@app.command("compare")
def compare_command(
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

    Exit 0 on success, 1 on an unwritable output, 2 on a usage error (a bad option, an output
    that is one of the logs) or when a log cannot be read.
    """
    from rich.console import Console

    from escortctl.reports import comparison, plot

    chosen = terminal.panels_or_exit(panels, fmt)
    with terminal.exit_on(ValueError, 2, terminal.usage):
        names = comparison.labels(log_a, log_b, labels)
    terminal.distinct([("LOG_A", log_a), ("LOG_B", log_b)],
                      plot.compare_paths(names, output, chosen, fmt))
    with terminal.reading_log_writing(output, "the comparison"):
        table, written = plot.compare([log_a, log_b], names, output, chosen, fmt)
    if as_json:
        sys.stdout.write(comparison.as_json(table, names, [str(log_a), str(log_b)]))
        return
    Console(width=max(100, Console().width)).print(comparison.rich_table(table, names))
    for path in written:
        typer.echo(str(path))


@app.command("animate")
def animate_command(
    log: Annotated[Path, typer.Argument(help="Log file (.mcap).", show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="The .gif (or .mp4) to write.")
                      ] = Path("runs/animation.gif"),
    speed: Annotated[float, typer.Option("--speed", min=0.01,
                                         help="Simulated seconds per second of animation.")
                     ] = 2.0,
    quiet: QuietOption = False,
) -> None:
    """Animate the trajectories of a log: robots, fading trails, target, circle, estimates.

    Exit 0 on success, 1 on a bad option or unwritable output, 2 on a usage error (-o the log
    itself) or when the log cannot be read.
    """
    from escortctl.log import reader
    from escortctl.reports import animation

    terminal.distinct([("the log", log)], [("-o", output)])
    with (terminal.reading_log_writing(output, "the animation"),
          terminal.exit_on(animation.AnimationError, 1)):
        data = reader.read(log)
        total = animation.plan(data, output, speed)
        with terminal.progress("frames", total, not quiet and sys.stderr.isatty()) as update:
            animation.animate(data, output, speed=speed, on_progress=None if update is None
                              else lambda done, _total: update(done))
    typer.echo(f"{output} ({total} frames)")


@app.command("schema")
def schema_command(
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
    else:
        terminal.write_or_exit(output, "the schema", text, 1)
