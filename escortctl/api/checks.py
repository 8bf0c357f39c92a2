"""Judging runs from Python: :func:`check`, as ``escortctl check`` judges, of a run in memory,
a log, or a scenario (run first)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from escortctl.api.runs import Run
from escortctl.api.scenarios import PYTHON, Overrides, Scenario, only_criteria, settings
from escortctl.reports.check import TargetResult

__all__ = ["CheckResult", "check"]

#: What :func:`check` returns: the outcome (pass, fail or error), the one-line message and a
#: verdict per criterion and robot or edge, as ``escortctl check`` reports them.
CheckResult = TargetResult


def check(target: Run | Scenario | Mapping[str, Any] | str | Path,
          overrides: Overrides | None = None, *,
          allow_assumption_violations: bool = False) -> CheckResult:
    """Judge a run against its scenario's criteria, as ``escortctl check`` does.

    Parameters
    ----------
    target : Run, Scenario, mapping, or path of a log (.mcap) or a scenario (.yaml)
        A scenario (a :class:`Scenario`, the sections of one as ``Scenario(data)`` takes
        them, or a file) is run first, in memory (``check --no-log``). A path with neither
        suffix is a log if it begins as MCAP files do, else a scenario.
    overrides : mapping or sequence of str, optional
        On a run or a log, ``criteria.*`` only (``{"criteria.radius": 0.02}``); on a scenario
        any field.
    allow_assumption_violations : bool
        A scenario that violates Assumption 3 runs, its violations as warnings (as for
        :func:`load_scenario`; a :class:`Scenario` keeps its own choice).

    Returns
    -------
    CheckResult
        ``.passed``, ``.outcome`` (pass, fail or error: an invalid scenario or override, an
        unreadable log), ``.message`` (the line ``check`` prints), ``.verdicts`` (one per
        criterion and robot or edge), ``.problems`` (what fails it beside its verdicts, a line
        each), ``.twists`` (the twisted cycles, a line each) and ``.collocated`` (the robots
        on one point at the end, a list of ids per point).

    Raises
    ------
    TypeError
        ``target`` is none of those.
    ValueError
        An override of a run or a log that is not ``criteria.*``.
    """
    from escortctl import run as running
    from escortctl.reports import check as checking
    from escortctl.scenario.errors import ScenarioError
    from escortctl.scenario.loader import PYTHON_WORDING

    extra = settings(overrides)
    if isinstance(target, Run):
        only_criteria(extra)
        name = str(target.log) if target.log is not None else target.name
        try:
            judged = target.judged(extra)
        except ScenarioError as exc:  # (an invalid criteria.* value: as for a log's path)
            return TargetResult(name, checking.ERROR, exc.line())
        return checking.judged_result(name, judged, target.status, target.reason, target.log,
                                      checking.warning_lines(target.events))
    if isinstance(target, Scenario | Mapping):
        from escortctl.api.simulation import simulate

        name = target.file if isinstance(target, Scenario) else PYTHON
        try:
            scenario = (target if isinstance(target, Scenario) else
                        Scenario(target, allow_assumption_violations=allow_assumption_violations))
            return check(simulate(scenario.with_overrides(extra) if extra else scenario))
        except ScenarioError as exc:
            return TargetResult(name, checking.ERROR, exc.line())
        except running.RefusedError as exc:
            return TargetResult(name, checking.ERROR, str(exc))
    if not isinstance(target, str | Path):
        raise TypeError(f"check: expected a Run, a Scenario, a mapping or a path, not "
                        f"{type(target).__name__}")
    text = str(target)
    if text.endswith(".mcap") or (not text.endswith((".yaml", ".yml")) and _is_mcap(text)):
        only_criteria(extra)
        return checking.check_log(Path(text), extra, text, PYTHON_WORDING)
    return checking.run_scenario(text, extra, None, wording=PYTHON_WORDING,
                                 allow_assumption_violations=allow_assumption_violations)


def _is_mcap(path: str) -> bool:
    """Whether the file at ``path`` begins with MCAP's magic (False when it cannot be read)."""
    from mcap.writer import MCAP0_MAGIC

    try:
        with open(path, "rb") as handle:
            return handle.read(len(MCAP0_MAGIC)) == MCAP0_MAGIC
    except OSError:
        return False
