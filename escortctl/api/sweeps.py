"""Sweeps from Python: :func:`sweep` runs a sweep file and returns its results.csv as a
DataFrame; :func:`load_sweep` gives its trials as scenarios, for :func:`escortctl.simulate`.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from escortctl.api.scenarios import Overrides, Scenario, settings
from escortctl.api.tables import pandas

__all__ = ["load_sweep", "sweep"]


def sweep(path: str | Path, folder: str | Path | None = None, *,
          overrides: Overrides | None = None, jobs: int = 1, engine: str = "auto",
          batch: int = 250, keep_logs: str | None = None, resume: bool = False,
          overwrite: bool = False, allow_assumption_violations: bool = False,
          max_work: float | None = None) -> Any:
    """Run the sweep file at ``path`` as ``escortctl sweep`` does and return its results.

    Parameters
    ----------
    path : str or Path
        A sweep file (docs/sweeps.md).
    folder : path, optional
        The results folder (results.csv, summary.md, plots, kept logs), as ``-o``. Without
        it the sweep runs in a temporary folder that is removed afterwards (no plots, no
        logs).
    overrides : mapping or sequence of str, optional
        Fields of the base scenario to change before each trial's values (``--set``).
    jobs, engine, batch, keep_logs, resume, overwrite, allow_assumption_violations, max_work
        As ``-j``, ``--engine``, ``--batch``, ``--keep-logs`` (default ``failed`` with a
        ``folder``), ``--resume``, ``--overwrite``, ``--allow-assumption-violations`` and
        ``--max-work`` (default 1e10 robot-steps, each trial's own draw included).

    Returns
    -------
    pandas.DataFrame
        One row per trial, the columns of results.csv (``pandas.read_csv`` of it), each
        ``*.settling_time`` a float column: inf where results.csv says ``never``.

    Raises
    ------
    ScenarioError
        An invalid sweep file or base scenario.
    SweepError
        A folder in use, a resume that does not match, a sweep above ``max_work``.
    MissingExtraError
        Without pandas (``pip install 'escortctl[data]'``).
    KeyboardInterrupt
        Ctrl-C (the finished rows stay in ``folder``).
    """
    import escortctl.run as running
    from escortctl.api.simulation import _notice, python_words
    from escortctl.sweep import results, run, spec

    pd = pandas()
    loaded = spec.load(path, settings(overrides))
    limit = running.MAX_WORK if max_work is None else max_work

    def into(where: Path, keep: str, plots: bool) -> Any:
        with python_words(run.SweepError):
            outcome = run.run(loaded, where, keep_logs=keep, resume=resume,
                              overwrite=overwrite, max_work=limit, workers=jobs,
                              batch_size=batch, engine=engine,
                              allow_assumption_violations=allow_assumption_violations,
                              plots=plots, on_notice=_notice)
        if outcome.interrupted:
            raise KeyboardInterrupt
        return _typed(pd.read_csv(where / results.RESULTS))

    if folder is not None:
        return into(Path(folder), keep_logs or "failed", True)
    with tempfile.TemporaryDirectory(prefix="escortctl-sweep-") as where:
        return into(Path(where), keep_logs or "none", False)


def _typed(frame: Any) -> Any:
    """results.csv's table with each settling time a number: ``never`` (the error was outside
    its tolerance at the end) is inf, so that the column is a float one (NaN: not judged)."""
    from pandas.api.types import is_numeric_dtype

    for column in frame.columns:
        if column.endswith(".settling_time") and not is_numeric_dtype(frame[column]):
            frame[column] = frame[column].replace("never", "inf").astype(float)
    return frame


def load_sweep(path: str | Path, overrides: Overrides | None = None, *,
               allow_assumption_violations: bool = False) -> list[Scenario]:
    """The trials of the sweep file at ``path`` as scenarios, in trial order: give them to
    :func:`escortctl.simulate`, which runs those that differ only in initial poses and seed
    in one engine call (the batch axis).

    Parameters
    ----------
    path : str or Path
        A sweep file.
    overrides : mapping or sequence of str, optional
        Fields of the base scenario to change first (``--set``).
    allow_assumption_violations : bool
        As ``--allow-assumption-violations``.

    Raises
    ------
    ScenarioError
        An invalid sweep file, base scenario or trial.
    """
    from escortctl.api.scenarios import load_scenario
    from escortctl.sweep import spec

    loaded = spec.load(path, settings(overrides))
    base = load_scenario(loaded.base_file, list(loaded.overrides),
                         allow_assumption_violations=allow_assumption_violations)
    trials = [spec.draw(loaded, k) for k in range(loaded.trials)]
    return [base.with_overrides(trial.all_overrides()[len(loaded.overrides):])
            for trial in trials]
