"""The fixed-step simulation: plant, estimator, differentiator and controller wired together.

:func:`simulate` runs a :class:`~escortctl.problem.Problem` on one of the engines of the
registry below, which all step the same :class:`~escortctl.engine.common.Run` (set up once,
in :mod:`~escortctl.engine.common`) and give the same run up to rounding:

- ``numpy`` (:mod:`~escortctl.engine.reference`): the reference, vectorised over the batch and
  the robots; it runs every scenario;
- ``compiled`` (:mod:`~escortctl.engine.compiled`, :mod:`~escortctl.engine.kernel`): the same
  expressions fused into one numba loop, for the scenarios it covers when numba is installed.

``auto`` takes the compiled engine when it can run the problem, else numpy.

State arrays carry a leading batch axis B (1 for one run): poses ``(B, n, 3)``, estimates and
differentiator states ``(B, n, 2)``. Time is k * dt, never accumulated; all randomness comes
from one generator seeded by ``disturbances.seed``, so runs are reproducible bit for bit.
Adding an engine is one module beside these two with a ``drive(run, on_frame, on_progress)``
and an ``unavailable(problem)`` check, and one :class:`Engine` entry in :data:`REGISTRY`.

The registry names each engine's module, which is imported when the engine is first asked
for, and the names this package exports from :mod:`~escortctl.engine.common` are imported on
first use too: a command that only lists the engines (``--engine``'s choices: ``escortctl
check`` of logs, which runs nothing) imports neither numpy nor the engines here (about 50 ms
of it on the AMD machine of ``docs/performance.md``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from escortctl.engine.common import Event, Frame, NonFiniteError, Result, Run, initial_state
    from escortctl.problem import Problem

__all__ = ["ENGINES", "REGISTRY", "Engine", "EngineUnavailableError", "Event", "Frame",
           "NonFiniteError", "Result", "choose_engine", "initial_state", "simulate",
           "unavailable"]

#: What this package exports from :mod:`~escortctl.engine.common` (imported on first use).
_FROM_COMMON = ("Event", "Frame", "NonFiniteError", "Result", "Run", "initial_state")


def __getattr__(name: str) -> Any:
    if name in _FROM_COMMON:
        from escortctl.engine import common

        return getattr(common, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_FROM_COMMON})


@dataclass(frozen=True)
class Engine:
    """One engine: its module, ``escortctl.engine.<module>``, whose ``drive(run, on_frame,
    on_progress)`` steps a run and whose ``unavailable(problem)`` says why it cannot run a
    problem ('' when it can; cheap: asked on every simulate() call), and its rank for
    ``auto``."""

    module: str
    auto_rank: int  # ``auto`` takes the available engine of highest rank

    @property
    def drive(self) -> Callable[[Run, Callable[[Frame], None] | None,
                                 Callable[[int], None] | None], Result]:
        return importlib.import_module(f"{__name__}.{self.module}").drive

    @property
    def unavailable(self) -> Callable[[Problem], str]:
        return importlib.import_module(f"{__name__}.{self.module}").unavailable


#: The engines by name, in the order :data:`ENGINES` lists them.
REGISTRY: dict[str, Engine] = {
    "numpy": Engine("reference", auto_rank=0),
    "compiled": Engine("compiled", auto_rank=1),
}

#: The names :func:`simulate` accepts: ``auto`` takes the compiled kernel when numba is
#: installed and the scenario is one it covers, else numpy (the reference).
ENGINES = ("auto", *REGISTRY)


class EngineUnavailableError(RuntimeError):
    """An engine was asked for by name but cannot run this scenario here."""


def unavailable(problem: Problem, engine: str) -> str:
    """Why the engine named ``engine`` cannot run ``problem`` here ('' when it can)."""
    return REGISTRY[engine].unavailable(problem)


def choose_engine(problem: Problem, engine: str = "auto") -> str:
    """The concrete engine (a key of :data:`REGISTRY`) that runs ``problem`` for ``engine``
    (one of :data:`ENGINES`); raises :class:`EngineUnavailableError` when an engine named
    explicitly cannot. Cheap: no topology or estimator is built, so callers may ask first
    and pass the answer on to :func:`simulate`, which checks it again at no cost."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if engine != "auto":
        gap = unavailable(problem, engine)
        if gap:
            raise EngineUnavailableError(f"the {engine} engine cannot run this scenario: {gap}")
        return engine
    available = [name for name in REGISTRY if not unavailable(problem, name)]  # numpy always
    return max(available, key=lambda name: REGISTRY[name].auto_rank)


def simulate(problem: Problem, initial_pose: np.ndarray | None = None, *,
             on_frame: Callable[[Frame], None] | None = None,
             on_progress: Callable[[int], None] | None = None,
             on_event: Callable[[Event], None] | None = None,
             engine: str = "auto", seeds: Sequence[int] | None = None,
             variant: str | None = None) -> Result:
    """Run ``problem`` from ``initial_pose`` ``(B, n, 3)`` (default: the scenario's, B = 1).

    ``on_frame`` receives every logged :class:`Frame`, ``on_event`` every :class:`Event`, and
    ``on_progress`` the number of steps done, about 200 times a run. A NaN or inf ends the run
    with status ``failed`` and a reason naming the robot, quantity and time; Ctrl-C ends it
    with status ``interrupted``. Either way the result covers the steps simulated so far.
    ``engine`` picks the numpy reference or the compiled kernel (:func:`choose_engine`); both
    give the same run up to rounding. ``seeds`` gives every batch member its own
    ``disturbances.seed`` (default: members spawned from the scenario's seed). ``variant``
    picks the compiled engine's variant, ``"one-core"`` or ``"every-core"``
    (:data:`~escortctl.engine.compiled.VARIANTS`; default: every core from
    :data:`~escortctl.engine.compiled.PARALLEL_FROM` robots); both give the same run to the
    bit, and the numpy engine ignores it.
    """
    import numpy as np

    from escortctl.engine.common import Run, initial_state

    pose = np.array(initial_state(problem) if initial_pose is None else initial_pose, dtype=float)
    if pose.ndim != 3 or pose.shape[1:] != (problem.n, 3):
        raise ValueError(f"initial_pose must have shape (B, {problem.n}, 3), not {pose.shape}")
    if seeds is not None and len(seeds) != pose.shape[0]:
        raise ValueError(f"{len(seeds)} seeds for a batch of {pose.shape[0]}")
    if variant is not None:
        from escortctl.engine import compiled

        compiled.check_variant(variant)
    chosen = REGISTRY[choose_engine(problem, engine)]
    return chosen.drive(Run(problem, pose, on_event, seeds, variant), on_frame, on_progress)
