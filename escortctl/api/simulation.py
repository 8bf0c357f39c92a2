"""Simulation from Python: :func:`simulate` (in memory, optionally with a log; one scenario or
a batch on the engine's batch axis), as ``escortctl run`` does.

One scenario goes through :func:`escortctl.run.run`, the command line's own runner, with a
:class:`~escortctl.api.runs.Frames` keeping every logged frame: the same numbers as ``escortctl
run``, and with ``log=`` the same log. A batch of scenarios that differ only in their initial
poses and ``disturbances.seed`` is one engine call along the batch axis (as a sweep's trials
are), each member judged on its own, with its own events; a batch that stops on a non-finite
state, or whose members' contacts are more than are listed one by one, is run again member by
member, so that each gets the run it would get alone.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from escortctl.api.runs import Frames, Run, given, judged_again
from escortctl.api.scenarios import Scenario, load_scenario
from escortctl.engine import Frame

if TYPE_CHECKING:
    from escortctl.run import Report

__all__ = ["simulate"]

#: The command line's options that the runner's messages name, and the arguments a Python
#: caller gives instead.
_ARGUMENTS = (("--max-work", "max_work"), ("--max-log-size", "max_log_size"))


@contextlib.contextmanager
def python_words(*errors: type[Exception]) -> Iterator[None]:
    """``errors`` raised again with their options named as Python arguments: ``more than
    --max-work 10; ... or raise --max-work`` reads ``more than max_work=10; ... or raise
    max_work`` (as a scenario's errors say ``(set by the overrides)``). Only an option that
    stands as a word is rewritten, never one inside a path (``run--max-work/x.mcap``)."""
    try:
        yield
    except errors as exc:
        text = str(exc)
        for option, argument in _ARGUMENTS:
            word = rf"(?<![^\s(]){option}(?![\w-])"
            text = re.sub(rf"{word} (?=[0-9])", f"{argument}=", text)
            text = re.sub(word, argument, text)
        raise type(exc)(text) from None


@overload
def simulate(scenario: Scenario | Mapping[str, Any] | str | Path, *, log: str | Path | None = None,
             engine: str = "auto", on_progress: Callable[[int], None] | None = None,
             max_log_size: str = "2GB", max_work: float | None = None) -> Run: ...


@overload
def simulate(scenario: Sequence[Scenario | Mapping[str, Any] | str | Path], *,
             log: Sequence[str | Path] | None = None,
             engine: str = "auto", on_progress: Callable[[int], None] | None = None,
             max_log_size: str = "2GB", max_work: float | None = None) -> list[Run]: ...


def simulate(scenario: Scenario | Mapping[str, Any] | str | Path
             | Sequence[Scenario | Mapping[str, Any] | str | Path], *,
             log: str | Path | Sequence[str | Path] | None = None, engine: str = "auto",
             on_progress: Callable[[int], None] | None = None, max_log_size: str = "2GB",
             max_work: float | None = None) -> Run | list[Run]:
    """Simulate a scenario in memory, as ``escortctl run`` does (the same numbers), or a batch.

    Parameters
    ----------
    scenario : Scenario, mapping, path, or sequence of them
        One scenario (a mapping is built with ``Scenario(data)``, a path loaded with
        :func:`load_scenario`), or a batch: scenarios
        that differ only in their initial poses and ``disturbances.seed`` share one engine
        call along the batch axis (as a sweep's trials do); the others run one by one.
    log : path or sequence of paths, optional
        Also write the MCAP log there (one path per scenario for a batch; each is then run
        on its own). No file is written without it.
    engine : {"auto", "numpy", "compiled"}
        As ``--engine``.
    on_progress : callable, optional
        Called with the number of steps done as the run goes (one scenario only): about 200
        times a long run, and at most every 500 steps on the compiled engine, which returns
        to Python between stretches of steps (9 times for 4,000 steps).
    max_log_size, max_work
        As ``--max-log-size`` and ``--max-work`` (default 1e10 robot-steps).

    Returns
    -------
    Run or list of Run
        A list, in order, for a sequence of scenarios.

    Raises
    ------
    ScenarioError
        A path to an invalid scenario.
    RefusedError
        A run above ``max_work``, or a log that cannot go where asked (one-line message).
    KeyboardInterrupt
        Ctrl-C (a log being written is still finished, as interrupted).
    """
    import escortctl.run as running

    try:  # (first: for a batch without logs too)
        running.parse_size(max_log_size)
    except (running.SizeError, TypeError):
        raise running.SizeError(f"max_log_size={max_log_size!r}: expected a size such as "
                                "'500MB' or '4GB'") from None
    if max_work is not None and not (isinstance(max_work, int | float)
                                     and 0 < max_work < math.inf):
        raise ValueError(f"max_work={max_work!r}: give a positive number of robot-steps "
                         "(the default is 1e10)")
    with python_words(running.RefusedError):
        limit = running.MAX_WORK if max_work is None else max_work
        if isinstance(scenario, Scenario | Mapping | str | Path):
            if log is not None and not isinstance(log, str | Path):
                raise TypeError("log: give one path for one scenario")
            return _one(_scenario(scenario), None if log is None else Path(log), engine,
                        on_progress, max_log_size, limit)
        if not isinstance(scenario, Iterable):
            raise TypeError(f"simulate: expected a Scenario, a mapping, a path or a sequence "
                            f"of them, not {type(scenario).__name__}")
        batch = [_scenario(s) for s in scenario]  # (a generator too)
        if log is not None:
            paths = [log] if isinstance(log, str | Path) else list(log)
            if len(paths) != len(batch):
                raise ValueError(f"log: {len(paths)} paths for {len(batch)} scenarios")
            return [_one(s, Path(p), engine, None, max_log_size, limit)
                    for s, p in zip(batch, paths, strict=True)]
        runs: dict[int, Run] = {}
        for group in _groups(batch):
            made = _batch([batch[k] for k in group], engine, limit)
            for k, one_run in zip(group, made, strict=True):
                runs[k] = one_run
        return [runs[k] for k in range(len(batch))]


def _scenario(given: Scenario | Mapping[str, Any] | str | Path) -> Scenario:
    """A scenario as :func:`simulate` takes one: itself, its sections, or its file."""
    if isinstance(given, Scenario):
        return given
    if isinstance(given, Mapping):
        return Scenario(given)
    if isinstance(given, str | Path):
        return load_scenario(given)
    raise TypeError(f"simulate: expected a Scenario, a mapping or a path, not "
                    f"{type(given).__name__}")


def _one(scenario: Scenario, log: Path | None, engine: str,
         on_progress: Callable[[int], None] | None, max_log_size: str, max_work: float) -> Run:
    import escortctl.run as running

    loaded = scenario.loaded
    destination = running.prepare_log(loaded, log, max_log_size, log=log is not None,
                                      max_work=max_work)
    frames = Frames(loaded.problem)
    # A large team whose every-core variant is not built yet runs on the one-core one while
    # it builds (the same run to the bit); never on numpy for the compile's sake, so that
    # two calls give the same numbers.
    report = running.run(loaded, destination, engine=engine, on_progress=on_progress,
                         on_frame=frames.add, on_notice=_notice, allow_stand_in=True)
    if report.status == "interrupted":
        raise KeyboardInterrupt
    return frames.run(0, **_outcome(report, scenario))


def _notice(text: str) -> None:
    """What ``escortctl run`` says before a long first compile, on stderr."""
    import sys

    print(f"escortctl: {text}", file=sys.stderr)


def _outcome(report: Report, scenario: Scenario) -> dict[str, Any]:
    return {"status": report.status, "reason": report.reason, "engine": report.engine,
            "events": tuple(replace(e, member=None) for e in report.events),  # (a Run is one)
            "log": report.log_path, "peak_speed": np.array(report.peak_speed, dtype=float),
            "peak_turn_rate": np.array(report.peak_turn_rate, dtype=float),
            "_scenario": functools.partial(given, scenario),
            "_judge": functools.partial(judged_again, report.judged, scenario)}




def _batch_key(scenario: Scenario) -> str:
    """What must be equal for scenarios to share an engine call: all but the initial poses and
    ``disturbances.seed``."""
    resolved = scenario.to_dict()
    resolved["disturbances"].pop("seed", None)
    robots = resolved["robots"]
    if isinstance(robots, list):
        resolved["robots"] = [{**r, "x": None, "y": None, "theta": None} for r in robots]
    else:
        resolved["robots"] = {"count": robots["count"]}
    return json.dumps(resolved, sort_keys=True)


def _groups(batch: Sequence[Scenario]) -> list[list[int]]:
    groups: dict[str, list[int]] = {}
    for k, member in enumerate(batch):
        groups.setdefault(_batch_key(member), []).append(k)
    return list(groups.values())


def _batch(members: list[Scenario], engine: str, max_work: float) -> list[Run]:
    """Scenarios of one group in one engine call, judged one by one."""
    import escortctl.run as running
    from escortctl.engine import choose_engine
    from escortctl.engine import simulate as engine_simulate
    from escortctl.engine.bodies import LISTED_CONTACTS
    from escortctl.evaluation.judged import Mission, judge
    from escortctl.evaluation.samples import Collector, every_step

    problem = members[0].problem
    running.check_work(members[0].file, problem, max_work, len(members))
    chosen, variant = choose_engine(problem, engine), None
    if chosen == "compiled":  # said when it compiles; the one-core variant may stand in
        chosen, variant = running.while_compiling(problem, engine, _notice, False, True)
    frames = Frames(problem, len(members))
    collector = Collector(problem.n, problem.edges.count, len(members), problem.body_radius)

    def on_frame(frame: Frame) -> None:
        collector.add(frame)
        frames.add(frame)

    result = engine_simulate(problem, np.stack([s.problem.initial_pose for s in members]),
                             on_frame=on_frame, engine=chosen, variant=variant,
                             seeds=[s.problem.imperfections.seed for s in members])
    if result.status == "interrupted":
        raise KeyboardInterrupt
    shared = result.contacts is not None and int(result.contacts.sum()) > LISTED_CONTACTS
    if len(members) > 1 and (result.status == "failed" or shared):
        # A non-finite state stops the whole batch, and the first LISTED_CONTACTS contacts are
        # listed one by one for the batch, not for each member: each member is then run again
        # alone, so that every one gets the run (and the events) it would get alone.
        return [run for member in members for run in _batch([member], engine, max_work)]
    mission = Mission.of(problem)
    runs = []
    for b, member in enumerate(members):
        judged = judge(collector.samples(b, every_step(result, b, problem)), mission)

        events = tuple(replace(e, member=None) for e in result.events
                       if e.member is None or e.member == b)  # its own, as if run alone
        runs.append(frames.run(b, status=result.status, reason=result.reason, engine=chosen,
                               events=events, log=None,
                               peak_speed=np.array(result.peak_speed[b], dtype=float),
                               peak_turn_rate=np.array(result.peak_turn_rate[b], dtype=float),
                               _scenario=functools.partial(given, member),
                               _judge=functools.partial(judged_again, judged, member)))
    return runs
