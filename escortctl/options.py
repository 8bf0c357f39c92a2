"""The options the commands share, declared once so that they mean the same everywhere.

Every command that runs a scenario (``run``, ``check``, ``sweep``) takes ``--set``,
``--engine``, ``--allow-assumption-violations``, ``-q`` and ``-o``; those that only read one
(``validate``, ``analyze``, ``show``) take ``--set`` and ``--allow-assumption-violations``;
those that draw (``plot``, ``compare``) take ``--format``, ``--panels`` and the figure options
(declared in :mod:`escortctl.terminal`, with :func:`~escortctl.terminal.figure_options`).
Only typer is imported here (``--engine``'s names are looked up when a command's help or
options need them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from escortctl import terminal


def _version(value: bool) -> None:
    if value:
        from escortctl.version import __version__

        typer.echo(f"escortctl {__version__}")
        raise typer.Exit()


#: The one scenario a command reads, and the one log.
ScenarioArgument = Annotated[Path, typer.Argument(help="Scenario file (.yaml).",
                                                  show_default=False)]
LogArgument = Annotated[Path, typer.Argument(help="Log file (.mcap).", show_default=False)]

VersionOption = Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                             help="Print the version and exit.")]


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
                          "robot-steps, steps x (robots + edges / 10 + 100): 1e10 is ~17 min "
                          "compiled.")]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON instead.")]

# run
LogFileOption = Annotated[Path | None, typer.Option(
    "-o", "--output", help="Log file to write (default: runs/<name>.mcap).")]
MaxLogSizeOption = Annotated[str, typer.Option(
    "--max-log-size", help="Refuse runs whose log would be larger (e.g. 500MB, 4GB).")]

# check
LogFolderOption = Annotated[Path | None, typer.Option(
    "-o", "--output", help="Folder for the logs of scenario targets (default: runs).")]
JunitOption = Annotated[Path | None, typer.Option("--junit", help="Write a JUnit XML report.")]
BriefOption = Annotated[bool, typer.Option(
    "--quiet", "-q", help="Only the PASS, FAIL or ERROR line of each target and the count.")]
BaselineOption = Annotated[Path | None, typer.Option(
    "--baseline", help="Fail when a settling time is later than this baseline's by more than "
                       "--baseline-tolerance, or a passing criterion now fails.")]
BaselineToleranceOption = Annotated[float, typer.Option(
    "--baseline-tolerance", min=0.0, help="Allowed slow-down, as a fraction.")]
WriteBaselineOption = Annotated[Path | None, typer.Option(
    "--write-baseline", help="Record these settling times as a baseline file.")]

# sweep
KeepLogsOption = Annotated[str, typer.Option(
    "--keep-logs", metavar="failed|all|none",
    help="Keep MCAP logs of the failed trials, all or none.")]
ResumeOption = Annotated[bool, typer.Option(
    "--resume", help="Continue an interrupted sweep in its folder.")]
NoPlotsOption = Annotated[bool, typer.Option(
    "--no-plots", help="Write results.csv and summary.md only, without the PNG plots (a "
    "second or two less; a sweep of many values, or one judged in CI).")]
OverwriteOption = Annotated[bool, typer.Option(
    "--overwrite", help="Run again into a folder that holds a sweep's results, replacing them "
                        "(only the files a sweep writes are removed).")]
SchedulerOption = Annotated[str | None, typer.Option(
    "--scheduler", metavar="ADDRESS", help="A Dask distributed scheduler, e.g. "
    "tcp://host:8786 (extra escortctl[dask]).")]
BatchOption = Annotated[int, typer.Option(
    "--batch", min=1, help="Most trials per engine call (trials that differ only in initial "
                           "poses and seed share one).")]

# export
ExportOutputOption = Annotated[Path | None, typer.Option(
    "-o", "--output", help="The file to write, - for stdout (default: beside the log, "
    "<log name>-<what>.<format>).")]
TableFormatOption = Annotated[str | None, typer.Option(
    "--format", metavar="csv|parquet|npz|json", help="Default: from -o's suffix (csv "
    "without one; a suffix that is no format, or another format's, is refused); parquet "
    "needs pyarrow (extra escortctl[data]).")]
WhatOption = Annotated[str, typer.Option(
    "--what", metavar="robots|edges|target|events|summary", help="One row per (t, robot), "
    "(t, edge), t (the target and the smallest gap), event, or criterion and subject.")]
