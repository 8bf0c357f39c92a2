"""Scenarios from Python: :func:`load_scenario` (a file), :class:`Scenario` (dicts), overrides
and the resolved scenario as YAML or JSON.

A :class:`Scenario` is validated and compiled exactly as ``escortctl validate`` and ``run`` do
(:func:`escortctl.scenario.load_bytes`); an invalid one raises :class:`ScenarioError`, whose
``issues`` are the command line's lines (``FILE:LINE:COL: field: message``). A scenario never
changes: :meth:`Scenario.with_overrides` returns a new one.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from escortctl.scenario.errors import Issue, ScenarioError

if TYPE_CHECKING:
    from escortctl.problem import Problem
    from escortctl.scenario import LoadedScenario
    from escortctl.scenario.model import Scenario as Model

__all__ = ["Overrides", "Scenario", "ScenarioError", "ScenarioWarning", "load_scenario",
           "settings"]

#: Overrides as a mapping of dotted paths to values (``{"control.k1": 3}``) or as the
#: command line's ``--set`` settings (``["control.k1=3"]``).
Overrides = Mapping[str, Any] | Sequence[str]

#: The file name in the messages of a scenario built from dicts (its lines would be those of
#: a YAML text the user never saw, so they are left out).
PYTHON = "<Scenario>"


class ScenarioWarning(UserWarning):
    """What validation warns of, as :attr:`Scenario.warnings` holds it (degrees typed as
    radians, overlapping bodies, ...), said as a Python warning when a scenario is made, as
    ``escortctl run`` says it on stderr."""


def _said(loaded: LoadedScenario, stacklevel: int) -> LoadedScenario:
    """``loaded``, its warnings said as :class:`ScenarioWarning` (at the caller's caller's
    line: ``stacklevel`` counts this function)."""
    import warnings

    for issue in loaded.warnings:
        warnings.warn(str(issue), ScenarioWarning, stacklevel=stacklevel + 1)
    return loaded


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays, tuples and paths turned into YAML's types."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays
    if callable(tolist) and not isinstance(value, str | bytes):
        return _plain(tolist())
    return value


def _yaml_value(value: Any) -> str:
    """``value`` as the YAML text of one ``--set`` value (a number, a string, a list, ...)."""
    import yaml

    plain = _plain(value)
    if isinstance(plain, float) and not math.isfinite(plain):
        return ".nan" if plain != plain else (".inf" if plain > 0 else "-.inf")
    text = yaml.safe_dump(plain, default_flow_style=True, width=math.inf, allow_unicode=True)
    return text.removesuffix("\n").removesuffix("\n...").strip()


def settings(overrides: Overrides | None) -> list[str]:
    """The ``--set PATH=VALUE`` settings of ``overrides`` (a mapping or settings already)."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, Mapping):
        return [f"{path}={_yaml_value(value)}" for path, value in overrides.items()]
    return [str(item) for item in overrides]


def only_criteria(extra: Sequence[str]) -> None:
    """On a run, as on a log, only ``criteria.*`` can be changed: ValueError otherwise, in
    Python's words."""
    from escortctl.reports.check import UsageError, check_overrides

    try:
        check_overrides(["a run.mcap"], extra)
    except UsageError:
        wrong = next(t for t in extra if not t.split("=", 1)[0].strip().startswith("criteria.")
                     or "=" not in t)
        raise ValueError(f"{wrong}: a run or a log is judged again with other criteria.* "
                         "only (e.g. {'criteria.radius': 0.02}); to change anything else, "
                         "simulate scenario.with_overrides(...)") from None


class Scenario:
    """A validated scenario: built from dicts, or read from a file by :func:`load_scenario`.

    Parameters
    ----------
    data : mapping, optional
        The scenario's sections as a file would hold them (``{"name": ..., "robots": [...],
        ...}``); values may be numbers, expressions (``"pi/2"``, ``"5*sin(0.4*t)"``) or
        angles with units (``"90deg"``), as in YAML.
    allow_assumption_violations : bool
        Report violations of Assumption 3 as :attr:`warnings` instead of raising.
    **sections
        Sections given as keywords; they replace those of ``data``.

    Raises
    ------
    ScenarioError
        With every problem found, one :class:`~escortctl.scenario.errors.Issue` each.

    Examples
    --------
    >>> sc = Scenario({"name": "pair", "robots": [{"id": "r1", "x": 1, "y": 0},
    ...                                           {"id": "r2", "x": -1, "y": 0}],
    ...                "graph": {"edges": [["r1", "r2"]]},
    ...                "target": {"trajectory": {"x": "0.1*t", "y": 0}, "links": {"r1": 1}},
    ...                "mission": {"radius": 2, "angular_velocity": 1, "spacing": "even"}})
    >>> sc.robot_ids
    ('r1', 'r2')
    """

    __slots__ = ("_allow", "_loaded")

    def __init__(self, data: Mapping[str, Any] | None = None, /, *,
                 allow_assumption_violations: bool = False, **sections: Any) -> None:
        import yaml

        if data is not None and not isinstance(data, Mapping):
            hint = (": read a file with ec.load_scenario(path)"
                    if isinstance(data, str | os.PathLike) else "")
            raise TypeError(f"Scenario: expected a mapping of sections, not "
                            f"{type(data).__name__}{hint}")
        content = _plain({**(data or {}), **sections})
        source = yaml.safe_dump(content, sort_keys=False, allow_unicode=True).encode()
        self._allow = allow_assumption_violations
        self._loaded = _said(_load(source, PYTHON, (), allow_assumption_violations), 2)

    @classmethod
    def _of(cls, loaded: LoadedScenario, allow: bool) -> Scenario:
        made = cls.__new__(cls)
        made._loaded, made._allow = loaded, allow
        return made

    # ---------------------------------------------------------------------------- what it is

    @property
    def name(self) -> str:
        """The scenario's ``name``."""
        return self._loaded.problem.name

    @property
    def file(self) -> str:
        """The file it was read from (``<Scenario>`` when built from dicts)."""
        return self._loaded.file

    @property
    def overrides(self) -> tuple[str, ...]:
        """The ``--set`` settings applied on top of the file, in order."""
        return self._loaded.overrides

    @property
    def robot_ids(self) -> tuple[str, ...]:
        """The robots' ids, in the scenario's order."""
        return self._loaded.problem.ids

    @property
    def warnings(self) -> list[Issue]:
        """What validation warned of (degrees typed as radians; with
        ``allow_assumption_violations``, the violations of Assumption 3), each also said as a
        :class:`ScenarioWarning` when the scenario was made."""
        return list(self._loaded.warnings)

    @property
    def model(self) -> Model:
        """The validated pydantic model (every default filled in)."""
        return self._loaded.scenario

    @property
    def problem(self) -> Problem:
        """The compiled problem the engine runs (numbers and arrays)."""
        return self._loaded.problem

    @property
    def loaded(self) -> LoadedScenario:
        """What the command line works on (file, bytes, model, problem, warnings)."""
        return self._loaded

    def __reduce__(self) -> tuple[Any, ...]:
        # Its compiled problem holds functions made as it compiled: a pickle (for
        # multiprocessing or joblib) holds what it was made from, and compiles it again.
        loaded = self._loaded
        return (_rebuilt, (loaded.source, loaded.file, loaded.overrides, self._allow))

    def __repr__(self) -> str:
        more = f", overrides={list(self.overrides)!r}" if self.overrides else ""
        return f"<Scenario {self.name!r} from {self.file}{more}>"

    # ------------------------------------------------------------------------------ changing

    def with_overrides(self, overrides: Overrides) -> Scenario:
        """A new scenario with ``overrides`` applied on top of this one's (this one is
        unchanged), validated again.

        Parameters
        ----------
        overrides : mapping or sequence of str
            ``{"mission.radius": 4, "robots.0.x": 1}`` or ``["mission.radius=4"]``: dotted
            paths as for ``--set``.

        Returns
        -------
        Scenario

        Raises
        ------
        ScenarioError
            When the result is invalid (the message says ``set by the overrides``).
        """
        loaded = self._loaded
        return Scenario._of(_said(_load(loaded.source, loaded.file,
                                        (*loaded.overrides, *settings(overrides)), self._allow),
                                  2), self._allow)

    # ------------------------------------------------------------------------------ as text

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario: every field with its default filled in, overrides applied,
        numbers evaluated (angles in rad); trajectories stay expressions of ``t``."""
        return self.model.model_dump(mode="json")

    def to_yaml(self, ascii_only: bool = False) -> str:
        """:meth:`to_dict` as YAML (``escortctl show``); it loads back to the same scenario.
        ``ascii_only``: other characters as YAML's escapes (``"\xFC"``), for a stream that
        cannot encode them."""
        import yaml

        return yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=not ascii_only,
                              width=100)

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON (``escortctl show --json``)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"


def _rebuilt(source: bytes, file: str, overrides: Sequence[str], allow: bool) -> Scenario:
    """A pickled :class:`Scenario` (its warnings were said when it was first made)."""
    return Scenario._of(_load(source, file, overrides, allow), allow)


def _load(source: bytes, file: str, overrides: Sequence[str], allow: bool) -> LoadedScenario:
    from escortctl.scenario import load_bytes
    from escortctl.scenario.loader import PYTHON_WORDING

    def unplaced(issues: Sequence[Issue]) -> list[Issue]:
        # Positions in a YAML text of our own making would only mislead.
        return [Issue(i.path, i.message, i.file, None, None, i.warning) for i in issues]

    try:
        loaded = load_bytes(source, file, overrides, allow_assumption_violations=allow,
                            wording=PYTHON_WORDING)
    except ScenarioError as exc:
        if file != PYTHON:
            raise
        raise ScenarioError(unplaced(exc.issues)) from None
    return loaded if file != PYTHON else replace(loaded, warnings=unplaced(loaded.warnings))


def load_scenario(path: str | Path, overrides: Overrides | None = None, *,
                  allow_assumption_violations: bool = False) -> Scenario:
    """Read, validate and compile the scenario file at ``path``.

    Parameters
    ----------
    path : str or Path
        A scenario file (.yaml).
    overrides : mapping or sequence of str, optional
        Fields to change, as :meth:`Scenario.with_overrides` takes them (``--set``).
    allow_assumption_violations : bool
        Report violations of Assumption 3 as warnings instead of raising.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        With every problem, as ``escortctl validate`` prints them.
    """
    from escortctl.scenario import load
    from escortctl.scenario.loader import PYTHON_WORDING

    if not isinstance(path, str | os.PathLike):
        hint = ": build one from sections with ec.Scenario(data)" if isinstance(
            path, Mapping) else ""
        raise TypeError(f"load_scenario: expected a path, not {type(path).__name__}{hint}")
    allow = allow_assumption_violations
    return Scenario._of(_said(load(path, settings(overrides), allow_assumption_violations=allow,
                                   wording=PYTHON_WORDING), 2), allow)
