"""Run a sweep into a folder: draw, batch, execute, record rows as they finish, keep logs,
resume, summarise. The command ``escortctl sweep`` is a thin layer over :func:`run`.

The folder holds ``sweep.json`` (the sweep's fingerprint, so that ``--resume`` refuses a changed
sweep), ``results.csv``, ``summary.md``, the plots and ``logs/trial-NNNN.mcap``; ``--overwrite``
removes exactly those files (never anything else in the folder) and runs the sweep afresh. Logs are
written here, by this process, after a trial's row arrives: a trial is run again alone, with
the recorder, from the settings in its row (``escortctl check`` on the log reproduces the row;
a test checks it), so a Dask worker never needs this folder.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from escortctl import files
from escortctl.sweep import results, spec
from escortctl.sweep.results import MANIFEST, RESULTS, SUMMARY, Outcome, ResultsFile

KEEP = ("failed", "all", "none")
#: The plots a sweep writes into its folder (:func:`escortctl.sweep.results.plot`).
PLOTS = ("success-*.png", "twist.png", "settling-*.png")


class SweepError(RuntimeError):
    """A sweep that cannot start (a folder in use, a resume that does not match, too much
    work)."""


def check_options(keep_logs: str, resume: bool, overwrite: bool,
                  scheduler: str | None = None) -> None:
    """Raise :class:`escortctl.files.UsageError` for options that are not choices or do not
    fit together, or a ``scheduler`` that is not an address."""
    if scheduler:
        from escortctl.sweep import executors

        executors.check_scheduler(scheduler)
    if keep_logs not in KEEP:
        raise files.UsageError(f"--keep-logs {keep_logs}: choose one of {', '.join(KEEP)}")
    if resume and overwrite:
        raise files.UsageError("--resume and --overwrite: choose one (--resume continues the "
                               "sweep in the folder, --overwrite starts it again)")


def outputs(folder: Path, sweep: spec.Sweep | None = None) -> list[tuple[str, Path]]:
    """The files of a sweep folder whose names are fixed, and with ``sweep`` its plots (named
    after its variations; its logs after its trials)."""
    names = [MANIFEST, RESULTS, SUMMARY, *(results.plot_names(sweep) if sweep else [])]
    return [("the output", folder / name) for name in names]


def clear(folder: Path) -> None:
    """Remove what a sweep wrote into ``folder``, and nothing else (``--overwrite``)."""
    for name in (MANIFEST, RESULTS, SUMMARY):
        (folder / name).unlink(missing_ok=True)
    for pattern in PLOTS:
        for path in folder.glob(pattern):
            path.unlink()
    logs = folder / "logs"
    if logs.is_dir():
        for path in logs.glob("trial-*.mcap"):
            path.unlink()
        if not any(logs.iterdir()):
            logs.rmdir()


def default_folder(sweep_file: Path) -> Path:
    """runs/sweep-<name>: the folder of a sweep when none is given."""
    from escortctl.run import LOG_FOLDER

    return LOG_FOLDER / f"sweep-{sweep_file.stem}"


def run(sweep: spec.Sweep, folder: Path, *, keep_logs: str = "failed", resume: bool = False,
        overwrite: bool = False, max_work: float = math.inf, workers: int = 1,
        scheduler: str | None = None, batch_size: int = 250, engine: str = "auto",
        allow_assumption_violations: bool = False,
        on_progress: Callable[[int, int], None] | None = None, plots: bool = True,
        on_notice: Callable[[str], None] | None = None) -> Outcome:
    """Run the trials of ``sweep`` not yet in ``folder``; see the module docstring.

    ``on_progress(done, total)`` is called as rows arrive; ``plots=False`` draws none
    (:func:`escortctl.sweep` into a temporary folder); ``on_notice`` hears, before the first
    batch, that the kernel compiles first on this machine
    (:func:`escortctl.run.compile_notice`: a first sweep after an install otherwise shows no
    progress for the compile's minute). Ctrl-C (or SIGTERM) stops the executors; the rows
    already written stay, and the outcome says ``interrupted``. Before anything is written:
    :class:`escortctl.files.UsageError` for options that do not fit or an output that is the
    sweep file or its base, :class:`SweepError` for a sweep of more than ``max_work``
    robot-steps (:func:`escortctl.run.work`, from the base scenario).
    """
    import escortctl.run

    check_options(keep_logs, resume, overwrite, scheduler)
    files.refuse_same_files([("the sweep file", Path(sweep.file)),
                             ("its base scenario", Path(sweep.base_file))],
                            [("-o", folder), *outputs(folder, sweep)])
    columns = spec.columns(sweep)
    written = ResultsFile(folder / RESULTS, columns)
    manifest = {"sweep": str(sweep.file), "fingerprint": sweep.fingerprint,
                "trials": sweep.trials, "columns": columns, "overrides": list(sweep.overrides)}
    existing = _existing(sweep, folder, written, resume, overwrite)
    if sweep.base is not None:  # before drawing: ten million draws take minutes
        left = sweep.trials - len(existing)
        try:
            escortctl.run.check_work(sweep.file, sweep.base, max_work, left,
                                     math.ceil(left / batch_size))
        except escortctl.run.RefusedError as exc:
            raise SweepError(str(exc)) from None
    folder.mkdir(parents=True, exist_ok=True)
    with _only_sweep(folder):
        # (again, holding the folder: another sweep may have written it since)
        existing = _existing(sweep, folder, written, resume, overwrite)
        return _run(sweep, folder, written, manifest, existing, keep_logs, overwrite, workers,
                    scheduler, batch_size, engine, allow_assumption_violations, on_progress,
                    plots, on_notice, max_work)


#: The file a sweep holds an exclusive lock on while it writes its folder.
LOCK = ".sweep.lock"


@contextmanager
def _only_sweep(folder: Path) -> Iterator[None]:
    """Hold ``folder`` for this sweep alone: two sweeps writing one folder at once wrote each
    trial twice, and the summary's rates counted both (exit 0). Without ``fcntl`` (Windows)
    there is no lock."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with (folder / LOCK).open("a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"{folder}: another sweep is writing there now; wait for it to "
                             "end, or use another -o folder") from None
        yield  # (released as the file closes, or as the process dies)


def _existing(sweep: spec.Sweep, folder: Path, written: ResultsFile, resume: bool,
              overwrite: bool) -> list[dict[str, str]]:
    """The rows already in ``folder`` that this sweep continues (--resume), or [];
    :class:`SweepError` for a folder that holds another sweep's, or results without
    --resume."""
    if overwrite or not written.path.exists() or written.path.stat().st_size == 0:
        return []
    if not resume:
        raise SweepError(f"{folder}: holds the results of a sweep already; use --resume to "
                         "continue it, --overwrite to run it again, or another -o folder")
    manifest_path = folder / MANIFEST
    previous = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    if previous.get("fingerprint") != sweep.fingerprint:
        from escortctl.run import canonical_settings

        before = previous.get("overrides")
        if isinstance(before, list) and (canonical_settings(before)
                                         != canonical_settings(sweep.overrides)):
            def said(settings: list[str]) -> str:
                return " ".join(f"--set {s}" for s in settings) or "no --set"

            raise SweepError(f"{folder}: was run with {said(before)}, this sweep with "
                             f"{said(list(sweep.overrides))}; give the same to resume, or use "
                             "another -o folder")
        raise SweepError(f"{folder}: was written by another sweep (or the sweep file or "
                         "its base scenario changed since); use another -o folder")
    try:
        return written.read()
    except ValueError as exc:
        raise SweepError(str(exc)) from None


def _run(sweep: spec.Sweep, folder: Path, written: ResultsFile, manifest: dict[str, Any],
         existing: list[dict[str, str]], keep_logs: str, overwrite: bool, workers: int,
         scheduler: str | None, batch_size: int, engine: str,
         allow_assumption_violations: bool, on_progress: Callable[[int, int], None] | None,
         plots: bool, on_notice: Callable[[str], None] | None, max_work: float) -> Outcome:
    """:func:`run` once the folder is this sweep's."""
    import escortctl.run
    from escortctl.sweep import executors

    manifest_path = folder / MANIFEST
    if overwrite:
        clear(folder)
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    started = time.perf_counter()
    done = {int(r["trial"]) for r in existing}
    todo = [spec.draw(sweep, i) for i in range(sweep.trials) if i not in done]
    value_columns = sweep.value_columns()
    jobs = [spec.BatchJob(sweep.base_file, sweep.base_source, members, engine,
                            allow_assumption_violations, value_columns, max_work)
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
    if on_notice is not None and jobs and sweep.base is not None and not scheduler:
        # (a scheduler's workers compile on their own machines, in their own caches)
        told = escortctl.run.compile_notice(sweep.base, engine)
        if told:
            on_notice(told)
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
    seconds = time.perf_counter() - started
    drawn = [] if interrupted or not plots else results.plot(sweep, rows, folder)
    (folder / SUMMARY).write_text(results.summary(sweep, rows, drawn))
    return Outcome(folder, sweep.trials, len(existing), count - len(existing), rows, drawn,
                   interrupted, results.unresolved(sweep, rows), seconds)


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
