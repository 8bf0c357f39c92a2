"""The input format: scenario bytes -> validated model -> compiled
:class:`~escortctl.problem.Problem`.

Every problem found on the way is an :class:`~escortctl.scenario.errors.Issue` that names its
``FILE:LINE:COL`` and field. The way in is :func:`load` (a file) or :func:`load_bytes`; both
return a :class:`LoadedScenario` or raise :class:`~escortctl.scenario.errors.ScenarioError`.

The modules, in the order the bytes pass through them: ``yamlio`` (YAML with positions),
``model`` (the pydantic model, built from ``fields``), ``expressions`` (the safe expression
language), ``target`` (the registry of target motions), ``symbolic`` (exact derivatives of
expressions of ``t``), ``compile`` (model -> Problem: cross-field rules, Assumption 3),
``loader`` (the stages wired together, ``--set`` overrides, messages); ``errors`` and ``cache``
serve them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from escortctl.scenario.loader import LoadedScenario, load, load_bytes

__all__ = ["LoadedScenario", "load", "load_bytes"]


def __getattr__(name: str) -> Any:
    # Lazily, so that importing a light module of the package (errors, yamlio) does not pull in
    # pydantic, numpy and the compiler.
    if name in __all__:
        from escortctl.scenario import loader

        return getattr(loader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
