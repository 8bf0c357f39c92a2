r"""escortctl from Python: the public API, re-exported by the package (``import escortctl as
ec``) and documented in docs/python-api.md.

These names are the contract that scripts and other tools call; everything else in escortctl
is private. The command line is a layer over the same functions: ``escortctl show`` is
:meth:`Scenario.to_yaml`, ``escortctl export`` is :func:`export`, ``escortctl check`` judges
with :func:`check`'s rules.

- :func:`load_scenario`, :class:`Scenario` (from a file or from dicts), ``with_overrides``,
  ``to_yaml`` (:mod:`escortctl.api.scenarios`);
- :func:`simulate` (one scenario or a batch on the engine's batch axis,
  :mod:`escortctl.api.simulation`), :func:`read_log`, :class:`Run` (the arrays of a run, from
  either) (:mod:`escortctl.api.runs`) and :func:`check` (:mod:`escortctl.api.checks`);
- ``Run.to_pandas()`` and :func:`export`: the time series as tables and files (CSV, Parquet,
  npz, JSON) with units in the column names (:mod:`escortctl.api.tables`,
  :mod:`escortctl.api.writing`);
- :func:`sweep` (results as a DataFrame, as results.csv) and :func:`load_sweep` (its trials
  as scenarios) (:mod:`escortctl.api.sweeps`).

Errors are exceptions with the command line's one-line messages: :class:`ScenarioError`
(``.issues``, each with file, line and column; validation's warnings are
:class:`ScenarioWarning`\ s), :class:`RefusedError` (a run refused before it starts: its work,
its log's size or place), :class:`SweepError`, :class:`LogError` (a log that cannot be read),
and :class:`MissingExtraError` (an ImportError naming the extra to install).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from escortctl.api.checks import CheckResult, check
    from escortctl.api.runs import Run, read_log
    from escortctl.api.scenarios import Scenario, ScenarioError, ScenarioWarning, load_scenario
    from escortctl.api.simulation import simulate
    from escortctl.api.sweeps import load_sweep, sweep
    from escortctl.api.tables import MissingExtraError
    from escortctl.api.writing import export
    from escortctl.log.reader import LogError
    from escortctl.run import RefusedError
    from escortctl.sweep.run import SweepError

#: Where each public name lives.
_HOMES = {"CheckResult": "checks", "Run": "runs", "check": "checks", "read_log": "runs",
          "simulate": "simulation", "Scenario": "scenarios", "ScenarioError": "scenarios",
          "ScenarioWarning": "scenarios",
          "load_scenario": "scenarios", "load_sweep": "sweeps", "sweep": "sweeps",
          "MissingExtraError": "tables", "export": "writing",
          # (the errors live where they are raised)
          "LogError": "escortctl.log.reader", "RefusedError": "escortctl.run",
          "SweepError": "escortctl.sweep.run"}

__all__ = ["CheckResult", "LogError", "MissingExtraError", "RefusedError", "Run", "Scenario",
           "ScenarioError", "ScenarioWarning", "SweepError", "check", "export", "load_scenario",
           "load_sweep", "read_log", "simulate", "sweep"]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(home if "." in home else f"escortctl.api.{home}"),
                   name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
