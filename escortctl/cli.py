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

from escortctl import options, process, terminal

#: Which engine simulates (escortctl.options.Engine).
Engine = options.Engine

app = typer.Typer(
    name="escortctl",
    help="Simulate teams of unicycle robots escorting and patrolling a moving target, "
    "and check that they did it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    rich_markup_mode=None,  # help text is plain: "escortctl[dask]" is not markup
    cls=terminal.OneLineUsage,  # usage errors in one line; SIGTERM like Ctrl-C
)


@app.callback()
def main(
    version: options.VersionOption = False,
) -> None:
    """Simulate teams of unicycle robots escorting and patrolling a moving target."""
    process.ignore_file_size_signal()
    process.one_blas_thread()


@app.command("validate")
def validate_command(
    files: Annotated[list[Path], typer.Argument(help="Scenario files (.yaml).",
                                                show_default=False)],
    set_: options.SetOption = None,
    allow_assumption_violations: options.AllowOption = False,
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
    scenario: options.ScenarioArgument,
    as_json: options.JsonOption = False,
    set_: options.SetOption = None,
    allow_assumption_violations: options.AllowOption = False,
) -> None:
    """Predict before running: assumptions with their margins, this start's settling times
    against the tolerances and whether it ends twisted, and the commands at t = 0.

    Exit 0 (warnings included), 1 on an invalid scenario.
    """
    from escortctl.evaluation.predict import report

    loaded = terminal.load_or_exit(scenario, set_, allow_assumption_violations, warn=True)
    typer.echo(report(str(scenario), loaded, as_json))


@app.command("show")
def show_command(
    scenario: options.ScenarioArgument,
    set_: options.SetOption = None,
    as_json: options.JsonOption = False,
    allow_assumption_violations: options.AllowOption = False,
) -> None:
    """Print the resolved scenario as YAML: every default filled in, --set applied, numbers
    evaluated (angles in rad); what actually runs. It validates like run.

    Exit 0 (warnings on stderr), 1 on an invalid scenario.
    """
    from escortctl.api.scenarios import Scenario

    loaded = terminal.load_or_exit(scenario, set_, allow_assumption_violations, warn=True)
    resolved = Scenario._of(loaded, allow_assumption_violations)
    sys.stdout.write(resolved.to_json() if as_json else resolved.to_yaml(terminal.ascii_out()))


@app.command("run")
def run_command(
    scenario: options.ScenarioArgument,
    output: options.LogFileOption = None,
    set_: options.SetOption = None,
    quiet: options.QuietOption = False,
    allow_assumption_violations: options.AllowOption = False,
    max_log_size: options.MaxLogSizeOption = "2GB",
    engine: options.EngineOption = "auto",
    no_log: options.NoLogOption = False,
    max_work: options.MaxWorkOption = 1e10,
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

    loaded = terminal.load_or_exit(scenario, set_, allow_assumption_violations, warn=True)
    with terminal.usage_errors(), terminal.exit_on(run.RefusedError, 1):
        log = run.prepare_log(loaded, output, max_log_size, log=not no_log, max_work=max_work)
    show = not quiet and sys.stdout.isatty() and sys.stderr.isatty()
    with (terminal.exit_on(OSError, 1, lambda exc: terminal.cannot_write(log, "the log", exc)),
          terminal.exit_on(EngineUnavailableError, 1,
                           lambda exc: f"{loaded.file}: --engine compiled: {exc}"),
          terminal.progress(loaded.problem.name, loaded.problem.steps, show) as update):
        report = run.run(loaded, log, engine=engine.value, on_progress=update,
                         on_notice=None if quiet else terminal.err,
                         compile_in_background=True, allow_plain=True)
    # Off a terminal rich would wrap at 80 columns; logs and CI pages are wider (no :emoji:s).
    console = Console(highlight=False, emoji=False, width=None if sys.stdout.isatty() else 150)
    console.print(summary.fitted_table(report, console))
    terminal.echo(summary.run_lines(report), console)
    if report.status != "completed":
        raise typer.Exit(130 if report.status == "interrupted" else 1)


@app.command("check")
def check_command(
    targets: Annotated[list[str], typer.Argument(
        help="Logs (.mcap) or scenarios (.yaml, run first); globs are expanded.",
        show_default=False)],
    junit: options.JunitOption = None,
    as_json: options.JsonOption = False,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1,
                                      help="Run scenarios in N parallel processes.")] = 1,
    output: options.LogFolderOption = None,
    set_: options.SetOption = None,
    quiet: options.BriefOption = False,
    allow_assumption_violations: options.AllowOption = False,
    engine: options.EngineOption = "auto",
    baseline_file: options.BaselineOption = None,
    baseline_tolerance: options.BaselineToleranceOption = 0.10,
    write_baseline: options.WriteBaselineOption = None,
    no_log: options.NoLogOption = False,
    max_work: options.MaxWorkOption = 1e10,
) -> None:
    """Check runs against their scenario's criteria (a scenario is run first, into
    runs/<name>[-<hash of --set>].check.mcap, or the -o folder); exit 0 all pass, 1 any fails
    (or regresses against --baseline), 2 any target cannot be read (missing, truncated or
    corrupt log, invalid or refused scenario) or a usage error (an output that is an input),
    130 when interrupted by Ctrl-C, 143 by SIGTERM."""
    from escortctl.reports import baseline, check

    overrides, expanded = set_ or [], check.expand(targets)
    how = {"log": not no_log, "folder": output}
    running = {**how, "max_work": max_work, "engine": engine.value, "on_notice": terminal.err,
               "allow_assumption_violations": allow_assumption_violations}
    # A --set a log cannot take (check.UsageError), or a file that is not a baseline.
    with terminal.exit_on(ValueError, 2, terminal.usage):
        check.check_overrides(expanded, overrides)
        check.refuse_same_files(expanded, overrides, baseline_file,
                                [("--junit", junit), ("--write-baseline", write_baseline)], **how)
        reference = None if baseline_file is None else baseline.read(baseline_file)
    with terminal.exit_on(KeyboardInterrupt, 130,
                          lambda _: "escortctl check: interrupted; no verdict"):
        results = check.check_targets(expanded, overrides, jobs, **running)
    if reference is not None:
        results = baseline.apply(results, reference, baseline_tolerance, baseline_file)
    if write_baseline is not None:  # (a ValueError: two targets of one name)
        with terminal.exit_on(ValueError, 2, terminal.usage):
            terminal.write_or_exit(write_baseline, "the baseline", baseline.dumps(results))
    if as_json:
        sys.stdout.write(check.dump_json(results))
    else:
        for result in results:
            terminal.echo(check.text_lines(result)[-1:] if quiet else check.text_lines(result))
        typer.echo(check.count_line(results))
    if junit is not None:
        terminal.write_or_exit(junit, "the JUnit report", check.junit_xml(results))
    raise typer.Exit(check.exit_code(results))


@app.command("sweep")
def sweep_command(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep file (.yaml).", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Folder for the results (default: runs/sweep-<name>).")] = None,
    keep_logs: options.KeepLogsOption = "failed",
    resume: options.ResumeOption = False,
    overwrite: options.OverwriteOption = False,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1,
                                      help="Run batches in N local processes.")] = 1,
    scheduler: options.SchedulerOption = None,
    batch: options.BatchOption = 250,
    set_: options.SetOption = None,
    quiet: options.QuietOption = False,
    allow_assumption_violations: options.AllowOption = False,
    engine: options.EngineOption = "auto",
    max_work: options.MaxWorkOption = 1e10, no_plots: options.NoPlotsOption = False,
) -> None:
    """Run many trials of a scenario with drawn parameters or initial poses (--set changes
    the base scenario first); write results.csv, summary.md (success rates with 95 % Wilson
    intervals, settling-time quantiles) and plots.

    Exit 0 when every trial has a row, 1 on an invalid sweep file or folder, a refused sweep
    (--max-work) or when every draw is invalid, 2 on a usage error, 130 when interrupted by
    Ctrl-C, 143 by SIGTERM (finished rows are kept; --resume continues).
    """
    from escortctl.sweep import results, run, spec

    with terminal.usage_errors():
        run.check_options(keep_logs, resume, overwrite)
    with terminal.exit_on_issues():
        sweep = spec.load(sweep_file, set_ or [])
    show = not quiet and sys.stdout.isatty() and sys.stderr.isatty()
    with (terminal.usage_errors(),
          terminal.exit_on((run.SweepError, RuntimeError, OSError), 1,
                           lambda exc: f"escortctl sweep: {exc}"),
          terminal.progress(f"sweep {sweep_file.stem}", sweep.trials, show, elapsed=True)
          as update):
        outcome = run.run(
            sweep, output or run.default_folder(sweep_file), keep_logs=keep_logs, resume=resume,
            overwrite=overwrite, max_work=max_work, workers=jobs, scheduler=scheduler,
            batch_size=batch, engine=engine.value, plots=not no_plots,
            allow_assumption_violations=allow_assumption_violations, on_notice=None if quiet
            else terminal.err, on_progress=None if update is None else lambda d, _t: update(d))
    terminal.echo(results.summary_lines(outcome))
    raise typer.Exit(results.exit_code(outcome))


@app.command("plot")
@terminal.figure_options
def plot_command(
    log: options.LogArgument,
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the images.")
                      ] = Path("runs/plots"),
    fmt: terminal.FormatOption = "png",
    panels: terminal.PanelsOption = None,
    figure: terminal.FigureOptions | None = None,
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
        written = plot.render(reader.read(log), output, chosen, fmt, figure)
    typer.echo("\n".join(map(str, written)))


@app.command("compare")
@terminal.figure_options
def compare_command(
    log_a: Annotated[Path, typer.Argument(help="The first log (.mcap): blue solid lines, the "
                                          "reference of the change column.", show_default=False)],
    log_b: Annotated[Path, typer.Argument(help="The second log (.mcap): orange dashed "
                                          "lines.", show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the images and "
                                         "the table (Markdown).")] = Path("runs/compare"),
    labels: Annotated[list[str] | None, typer.Option(
        "--label", help="Names of the two runs in the legends and the table, given twice "
        "(default: the file names, or A and B when they are the same).")] = None,
    fmt: terminal.FormatOption = "png",
    panels: terminal.PanelsOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the table as JSON instead.")
                       ] = False,
    figure: terminal.FigureOptions | None = None,
) -> None:
    """Overlay two runs on the panels of plot; print the parameters that differ, then the
    settling times and worst errors side by side; writes <A>-vs-<B>-<panel>.png, <A>-vs-<B>.md.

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
        table, written = plot.compare([log_a, log_b], names, output, chosen, fmt, figure)
    if as_json:
        sys.stdout.write(comparison.as_json(table, names, [str(log_a), str(log_b)]))
        return
    Console(emoji=False, width=max(100, Console().width)).print(comparison.rich_table(table, names))
    typer.echo("\n".join(map(str, written)))


@app.command("animate")
def animate_command(
    log: options.LogArgument,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="The .gif (or .mp4) to "
                                                "write (default: runs/<log name>.gif).")] = None,
    speed: Annotated[float, typer.Option("--speed", min=0.01,
                                         help="Simulated seconds per second of animation.")
                     ] = 2.0,
    quiet: options.QuietOption = False,
) -> None:
    """Animate the trajectories of a log: robots, fading trails, target, circle, estimates.

    Exit 0 on success, 1 on an unwritable output (or .mp4 without ffmpeg), 2 on a usage error
    (-o the log itself, not .gif or .mp4) or when the log cannot be read.
    """
    from escortctl.log import reader
    from escortctl.reports import animation

    target = output or animation.default_output(log)
    terminal.distinct([("the log", log)], [("-o" if output else "the animation", target)])
    with (terminal.usage_errors(), terminal.reading_log_writing(target, "the animation"),
          terminal.exit_on(animation.AnimationError, 1)):
        animation.check_output(target)  # (before the log is read)
        data = reader.read(log)
        total = animation.plan(data, target, speed, make_folder=output is None)
        with terminal.progress("frames", total, not quiet and sys.stderr.isatty()) as update:
            animation.animate(data, target, speed=speed, on_progress=None if update is None
                              else lambda done, _total: update(done))
    typer.echo(f"{target} ({total} frames)")


@app.command("export")
def export_command(
    log: options.LogArgument,
    output: options.ExportOutputOption = None,
    fmt: options.TableFormatOption = None,
    what: options.WhatOption = "robots",
) -> None:
    """Write a log's time series as a table a spreadsheet, pandas, polars, MATLAB or R reads
    directly (units in the column names: t_s, x_m, v_m_per_s); prints the file written.

    Exit 0 on success, 1 when the file cannot be written or pyarrow is missing, 2 on a usage
    error (a bad option, -o the log itself) or when the log cannot be read.
    """
    from escortctl.api import writing as export

    with terminal.usage_errors(), terminal.exit_on(ValueError, 2, terminal.usage):
        fmt, output = export.choose(log, output, fmt, what)
    with (terminal.reading_log_writing(output, "the export"),
          terminal.exit_on(export.MissingExtraError, 1, lambda exc: f"{output}: {exc}")):
        export.write(log, output, fmt, what)
    if output != export.STDOUT:
        typer.echo(str(output))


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


def script() -> None:
    """The console script and ``python -m escortctl`` (:func:`terminal.only_the_command`)."""
    process.no_pydantic_plugins()
    process.run_and_exit(terminal.only_the_command(app, sys.argv[1:]))
