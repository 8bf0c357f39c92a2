"""escortctl: simulate and check multi-robot escorting and patrolling missions.

The method is Gao, Song & Li, "Cooperative Control of Multiple Nonholonomic Robots for Escorting
and Patrolling Mission Based on Vector Field", IEEE Access.

From Python (docs/python-api.md)::

    import escortctl as ec

    sc = ec.load_scenario("scenarios/paper/case-4.yaml", overrides={"control.k1": 3})
    run = ec.simulate(sc)             # in memory; log="x.mcap" writes a log too
    run = ec.read_log("runs/paper-case-4.mcap")
    verdict = ec.check(run)
    frame = run.to_pandas()           # needs the extra escortctl[data]

The public names (:data:`escortctl.api.__all__`) are imported when first used, so that
``import escortctl`` and ``escortctl --help`` stay fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from escortctl.version import __version__

if TYPE_CHECKING:
    from escortctl.api import (
        CheckResult,
        LogError,
        MissingExtraError,
        RefusedError,
        Run,
        Scenario,
        ScenarioError,
        ScenarioWarning,
        SweepError,
        check,
        export,
        load_scenario,
        load_sweep,
        read_log,
        simulate,
        sweep,
    )

__all__ = ["CheckResult", "LogError", "MissingExtraError", "RefusedError", "Run", "Scenario",
           "ScenarioError", "ScenarioWarning", "SweepError", "__version__", "check", "export",
           "load_scenario", "load_sweep", "read_log", "simulate", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from escortctl import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
