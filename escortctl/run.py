"""Run a validated scenario: the engine, wired to the log recorder and the evaluation.

This is the glue between the blocks (engine -> recorder, engine -> evaluation); the engine
knows nothing of files and the recorder nothing of control.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from escortctl import engine as simulation
from escortctl.evaluation import measures as evaluation
from escortctl.method.controller import formation
from escortctl.scenario import LoadedScenario


@dataclass
class Report:
    """What a run did: its verdicts, peaks, timing and how it ended."""

    loaded: LoadedScenario
    log_path: Path | None
    status: str  # completed | failed | interrupted
    reason: str
    steps: int
    wall_time: float
    peak_speed: np.ndarray  # (n,)
    peak_turn_rate: np.ndarray  # (n,)
    samples: evaluation.Samples
    measures: evaluation.Measures
    verdicts: list[evaluation.Verdict] = field(default_factory=list)
    saturated_steps: np.ndarray | None = None  # (n,)
    events: list[simulation.Event] = field(default_factory=list)
    engine: str = "numpy"  # the engine that ran: numpy | compiled

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def passed(self) -> bool:
        return self.status == "completed" and all(v.passed for v in self.verdicts)


class _SampleCollector:
    """Keeps the logged samples of batch member 0 for the summary."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.pose: list[np.ndarray] = []
        self.estimate: list[np.ndarray] = []
        self.target: list[np.ndarray] = []
        self.active: list[np.ndarray] = []
        self.delta: list[np.ndarray] = []
        self.edge_active: list[np.ndarray] = []

    def add(self, frame: simulation.Frame) -> None:
        self.t.append(frame.t)
        self.pose.append(frame.pose[0].copy())
        self.estimate.append(frame.estimate[0].copy())
        self.target.append(np.array(frame.target))
        self.active.append(frame.active)
        self.delta.append(frame.delta)
        self.edge_active.append(frame.edge_active)

    def samples(self, n: int, m: int) -> evaluation.Samples:
        if not self.t:
            return evaluation.Samples(np.zeros(0), np.zeros((0, n, 3)), np.zeros((0, n, 2)),
                                      np.zeros((0, 2)))
        return evaluation.Samples(np.array(self.t), np.array(self.pose), np.array(self.estimate),
                                  np.array(self.target), np.array(self.active),
                                  np.array(self.delta).reshape(-1, m),
                                  np.array(self.edge_active).reshape(-1, m))


def run(loaded: LoadedScenario, log_path: Path | None, *,
        on_progress: Callable[[int], None] | None = None, engine: str = "auto") -> Report:
    """Simulate ``loaded``, write its log to ``log_path`` (if given) and evaluate it.

    The log is written to a temporary file beside ``log_path`` and renamed into place when
    finished, so an existing log is never left half-overwritten. A Ctrl-C or a non-finite
    state ends the run early; the log is still finished, with that status.
    """
    from escortctl.log.writer import Recorder

    problem = loaded.problem
    collector = _SampleCollector()
    shape = formation(problem.edges, problem.delta)
    recorder = Recorder(log_path, loaded) if log_path is not None else None

    def on_frame(frame: simulation.Frame) -> None:
        collector.add(frame)
        if recorder is not None:
            delta = shape.delta if frame.delta is None else frame.delta
            geometry = evaluation.geometry(frame.pose, frame.v, frame.target,
                                           frame.target_velocity, shape.i, shape.j, delta,
                                           shape.incidence)
            recorder.write(frame, geometry)

    start = time.perf_counter()
    try:
        chosen = simulation.choose_engine(problem, engine)
        result = simulation.simulate(
            problem, on_frame=on_frame, on_progress=on_progress,
            on_event=recorder.event if recorder is not None else None, engine=chosen)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    wall = time.perf_counter() - start
    samples = collector.samples(problem.n, problem.edges.count)
    measures, verdicts = evaluation.assess(samples, problem.ids, problem.edges.i,
                                           problem.edges.j, problem.delta,
                                           problem.gains.radius,
                                           problem.gains.angular_velocity, problem.tolerances)
    report = Report(loaded, log_path, result.status, result.reason, result.steps, wall,
                    result.peak_speed[0], result.peak_turn_rate[0], samples, measures, verdicts,
                    None if result.saturated_steps is None else result.saturated_steps[0],
                    result.events, chosen)
    if recorder is not None:
        recorder.finish(report)
    return report
