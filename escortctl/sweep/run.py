"""Run a sweep into a folder: draw, batch, execute, record rows as they finish, keep logs,
resume, summarise. The command ``escortctl sweep`` is a thin layer over :func:`run`.

The folder holds ``sweep.json`` (the sweep's fingerprint, so that ``--resume`` refuses a changed
sweep), ``results.csv``, ``summary.md``, the plots and ``logs/trial-NNNN.mcap``. Logs are
written here, by this process, after a trial's row arrives: a trial is run again alone, with
the recorder, from the settings in its row (``escortctl check`` on the log reproduces the row;
a test checks it), so a Dask worker never needs this folder.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from escortctl.sweep import results, spec
from escortctl.sweep.results import MANIFEST, RESULTS, SUMMARY, Outcome, ResultsFile

KEEP = ("failed", "all", "none")


class SweepError(RuntimeError):
    """A sweep that cannot start (a folder in use, a resume that does not match)."""


def default_folder(sweep_file: Path) -> Path:
    """runs/sweep-<name>: the folder of a sweep when none is given."""
    from escortctl.run import LOG_FOLDER

    return LOG_FOLDER / f"sweep-{sweep_file.stem}"


def run(sweep: spec.Sweep, folder: Path, *, keep_logs: str = "failed", resume: bool = False,
        workers: int = 1, scheduler: str | None = None, batch_size: int = 250,
        engine: str = "auto", allow_assumption_violations: bool = False,
        on_progress: Callable[[int, int], None] | None = None) -> Outcome:
    """Run the trials of ``sweep`` not yet in ``folder``; see the module docstring.

    ``on_progress(done, total)`` is called as rows arrive. Ctrl-C stops the executors; the rows
    already written stay, and the outcome says ``interrupted``.
    """
    from escortctl.sweep import executors

    if keep_logs not in KEEP:
        raise ValueError(f"keep_logs must be one of {KEEP}")
    folder.mkdir(parents=True, exist_ok=True)
    columns = spec.columns(sweep)
    written = ResultsFile(folder / RESULTS, columns)
    manifest = {"sweep": str(sweep.file), "fingerprint": sweep.fingerprint,
                "trials": sweep.trials, "columns": columns}
    manifest_path = folder / MANIFEST
    existing: list[dict[str, str]] = []
    if written.path.exists() and written.path.stat().st_size > 0:
        if not resume:
            raise SweepError(f"{folder}: holds the results of a sweep already; use --resume to "
                             "continue it, or another -o folder")
        previous = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
        if previous.get("fingerprint") != sweep.fingerprint:
            raise SweepError(f"{folder}: was written by another sweep (or the sweep file or "
                             "its base scenario changed since); use another -o folder")
        try:
            existing = written.read()
        except ValueError as exc:
            raise SweepError(str(exc)) from None
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    done = {int(r["trial"]) for r in existing}
    todo = [spec.draw(sweep, i) for i in range(sweep.trials) if i not in done]
    value_columns = sweep.value_columns()
    jobs = [spec.BatchJob(sweep.base_file, sweep.base_source, members, engine,
                            allow_assumption_violations, value_columns)
            for members in spec.batches(todo, batch_size)]
    trials = {t.index: t for t in todo}
    count = len(existing)
    logs = folder / "logs"

    def on_rows(rows: list[dict[str, Any]]) -> None:
        nonlocal count
        for row in rows:
            if _keep(row, keep_logs):
                row["log"] = _write_log(sweep, trials[row["trial"]], logs, engine,
                                        allow_assumption_violations)
        written.append(rows)
        count += len(rows)
        if on_progress is not None:
            on_progress(count, sweep.trials)

    if on_progress is not None:
        on_progress(count, sweep.trials)
    interrupted = False
    try:
        if scheduler:
            executors.run_on_dask(jobs, scheduler, on_rows)
        elif workers > 1:
            executors.run_in_processes(jobs, workers, on_rows)
        else:
            executors.run_in_process(jobs, on_rows)
    except KeyboardInterrupt:
        interrupted = True
    rows = written.finish() if written.path.exists() else []
    plots = [] if interrupted else results.plot(sweep, rows, folder)
    (folder / SUMMARY).write_text(results.summary(sweep, rows, plots))
    return Outcome(folder, sweep.trials, len(existing), count - len(existing), rows, plots,
                   interrupted)


def _keep(row: dict[str, Any], policy: str) -> bool:
    if row["status"] == "invalid" or policy == "none":
        return False
    return policy == "all" or not row["passed"]


def _write_log(sweep: spec.Sweep, trial: spec.Trial, logs: Path, engine: str,
               allow: bool) -> str:
    """Run ``trial`` alone with the recorder into logs/trial-NNNN.mcap; its path, relative to
    the sweep folder."""
    import escortctl.run
    from escortctl import scenario

    logs.mkdir(exist_ok=True)
    width = max(4, len(str(sweep.trials - 1)))
    destination = logs / f"trial-{trial.index:0{width}d}.mcap"
    loaded = scenario.load_bytes(sweep.base_source, sweep.base_file, trial.all_overrides(),
                                   allow_assumption_violations=allow)
    report = escortctl.run.run(loaded, destination, engine=engine)
    if report.status == "interrupted":
        raise KeyboardInterrupt
    return f"logs/{destination.name}"
