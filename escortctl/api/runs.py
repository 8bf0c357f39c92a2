"""Runs from Python: the :class:`Run` that :func:`escortctl.simulate` and :func:`read_log`
return, its tables, and :func:`check`.

A :class:`Run` holds a run's logged frames as arrays, T frames of n robots and m edges: from
:func:`simulate` the frames the engine gave the log (``escortctl run``'s, the same numbers),
from :func:`read_log` those of ``/escort/state`` (equal to them: the log keeps every raw float
exactly, as a protobuf double, or in JSON logs as its shortest round-trip text). Derived
series (radius, bearing, bearing rate, edge errors) are computed from those arrays the same
way for both, as the recorder computes the log's convenience fields
(:func:`escortctl.evaluation.measures.geometry`).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.api import tables
from escortctl.api.scenarios import Overrides, Scenario, only_criteria, settings
from escortctl.engine import Event, Frame
from escortctl.problem import counted

if TYPE_CHECKING:
    from escortctl.evaluation.judged import Judged
    from escortctl.evaluation.measures import Geometry
    from escortctl.evaluation.samples import Samples
    from escortctl.log.reader import Log
    from escortctl.problem import Problem

__all__ = ["Frames", "Run", "read_log"]


@dataclass(frozen=True, eq=False)
class Run:
    """One run's logged frames as arrays (T frames, n robots, m edges), its outcome and events.

    Build one with :func:`simulate` or :func:`read_log`. Units: m, s, rad (angles), m/s and
    rad/s; times are the logged instants ``t``.
    """

    t: np.ndarray  #: (T,) s
    robot_ids: tuple[str, ...]  #: (n,) in the scenario's order
    pose: np.ndarray  #: (T, n, 3): x, y (m) and theta (rad)
    v: np.ndarray  #: (T, n) m/s, the linear velocity applied
    w: np.ndarray  #: (T, n) rad/s, the angular velocity applied
    estimate: np.ndarray  #: (T, n, 2) m, each robot's estimate q_it of the target
    velocity_estimate: np.ndarray  #: (T, n, 2) m/s, the target velocity its controller used
    target: np.ndarray  #: (T, 2) m, the true target position q_t
    target_velocity: np.ndarray  #: (T, 2) m/s
    active: np.ndarray  #: (T, n) bool, robots that have not failed
    saturated: np.ndarray  #: (T, n) bool, a command was clipped at this frame
    edge_index: np.ndarray  #: (m, 2) robot indices (i, j) of each edge
    edge_delta: np.ndarray  #: (T, m) rad, the spacings delta_ij in force
    edge_active: np.ndarray  #: (T, m) bool, edges not cut by a failure
    #: (T,) m: the smallest gap |q_i - q_j| - r_i - r_j between two robots over every engine
    #: step since the previous frame (this one included); +inf for a lone robot, nan in a log
    #: written before the separation was measured.
    min_separation: np.ndarray
    min_separation_pair: np.ndarray  #: (T, 2) robot indices of that gap (-1: none)
    status: str  #: completed | failed | interrupted
    reason: str  #: why it did not complete ('' when it did)
    engine: str  #: the engine that ran it: numpy | compiled
    events: tuple[Event, ...]  #: what happened, in time order (failures, collisions, ...)
    log: Path | None  #: the log it was read from or written to
    #: (n,) m/s and rad/s: each robot's largest |v| and |w| asked for over every engine step,
    #: not only the logged frames (the run summary's peak columns; NaN in a log without them)
    peak_speed: np.ndarray
    peak_turn_rate: np.ndarray
    _scenario: Callable[[], Scenario] = field(repr=False)
    _judge: Callable[[Sequence[str]], Judged] = field(repr=False)

    # ------------------------------------------------------------------------------ the team

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name

    @cached_property
    def scenario(self) -> Scenario:
        """The scenario that ran (from a log: its attachment with the run's overrides)."""
        return self._scenario()

    @property
    def body_radius(self) -> np.ndarray:
        """(n,) m: the robots' discs (zeros: points), from the scenario."""
        return self.scenario.problem.body_radius

    @property
    def x(self) -> np.ndarray:
        """(T, n) m."""
        return self.pose[..., 0]

    @property
    def y(self) -> np.ndarray:
        """(T, n) m."""
        return self.pose[..., 1]

    @property
    def theta(self) -> np.ndarray:
        """(T, n) rad, the headings."""
        return self.pose[..., 2]

    @property
    def edges(self) -> tuple[tuple[str, str, float], ...]:
        """The graph's edges as (i, j, delta_ij) with robot ids and the spacing (rad) in force
        at the first frame."""
        first = self.edge_delta[0] if len(self.t) else self.scenario.problem.delta
        return tuple((self.robot_ids[i], self.robot_ids[j], float(d))
                     for (i, j), d in zip(self.edge_index.tolist(), first.tolist(), strict=True))

    # ------------------------------------------------------------------------ derived series

    @cached_property
    def _geometry(self) -> Geometry:
        from escortctl.evaluation.measures import geometry

        i, j = self.edge_index[:, 0], self.edge_index[:, 1]
        return geometry(self.pose, self.v, self.target.T[:, :, None],
                        self.target_velocity.T[:, :, None], i, j, self.edge_delta, None,
                        self.edge_active, self.active)

    @property
    def radius(self) -> np.ndarray:
        """(T, n) m: r_i = |q_i - q_t|, the distance to the true target, (15)."""
        return self._geometry.radius

    @property
    def bearing(self) -> np.ndarray:
        """(T, n) rad: phi_i, the bearing around the true target, in [-pi, pi]."""
        return self._geometry.bearing

    @property
    def bearing_rate(self) -> np.ndarray:
        """(T, n) rad/s: phi_i-dot = (q~ x q~-dot) / r^2 from the applied velocities, (16)."""
        return self._geometry.bearing_rate

    @property
    def edge_error(self) -> np.ndarray:
        """(T, m) rad: wrap(phi_i - phi_j - delta_ij) of (17); NaN once the edge is cut (its
        robots keep no spacing: the number would saw between -pi and pi)."""
        return self._geometry.edge_error

    @cached_property
    def spacing_error(self) -> np.ndarray:
        """(T, n) rad: e_i of (18) from the true bearings, over the edges in force (needs the
        scenario's graph); NaN once the robot failed."""
        from escortctl.evaluation.measures import spacing_errors
        from escortctl.method.graph import incidence

        return spacing_errors(self._geometry.edge_error, incidence(self.scenario.problem.edges),
                              self.edge_active, self.active)

    @property
    def samples(self) -> Samples:
        """The raw samples the run is judged on (:mod:`escortctl.evaluation`), with what the
        engine measured at every step (the closest pass, the farthest and largest move of a
        step): those of :meth:`judged`."""
        return self._judge(()).samples

    def plot(self, panel: str = "sheet", **options: Any) -> Any:
        """A panel of ``escortctl plot`` as a matplotlib Figure (the same figure as of the
        run's log).

        Parameters
        ----------
        panel : str
            ``trajectories``, ``radius``, ``angular-velocity``, ``spacing``, ``estimation``,
            ``separation``, ``inputs`` or ``sheet`` (the paper's Fig. 4 panels together).
        **options
            ``size`` (inches), ``font_size``, ``style`` (a matplotlib style sheet),
            ``window`` (t0, t1 in s) and ``snapshots`` (times of the formation drawn on the
            trajectories), as ``escortctl plot``'s options.
        """
        from escortctl.api.figures import plot

        return plot(self.as_log(), self.judged(), panel, **options)

    def as_log(self) -> Log:
        """The :class:`~escortctl.log.reader.Log` that the run's log holds (or would hold): its
        frames, status and every step's peaks and closest pass (what ``escortctl plot``
        draws)."""
        from escortctl.log.reader import Log

        samples = self.samples
        separation: dict[str, Any] = {}
        if samples.closest_gap is not None and samples.closest_pair is not None:
            i, j = samples.closest_pair
            separation = {"min_gap": samples.closest_gap, "time": samples.closest_time,
                          "pair": [self.robot_ids[i], self.robot_ids[j]]}
        peaks = {rid: {"peak_speed": float(v), "peak_turn_rate": float(w)}
                 for rid, v, w in zip(self.robot_ids, self.peak_speed, self.peak_turn_rate,
                                      strict=True)}
        measured = np.isfinite(self.min_separation).any()
        loaded = self.scenario.loaded
        return Log(
            self.log or Path(f"{self.name}.mcap"),
            {"status": self.status, "reason": self.reason, "engine": self.engine,
             "scenario": self.name},
            {"separation": json.dumps(separation), "peaks": json.dumps(peaks)},
            loaded.source, self.robot_ids, self.edge_index[:, 0].copy(),
            self.edge_index[:, 1].copy(), loaded.problem.delta, self.t, self.pose, self.v,
            self.w, self.estimate, self.velocity_estimate, self.target, self.target_velocity,
            self.active, self.saturated, self.edge_delta, self.edge_active, [],
            self.min_separation if measured else None,
            self.min_separation_pair if measured else None)

    # ------------------------------------------------------------------------------ tables

    def table(self, what: str = "robots", units: bool = False) -> tables.Table:
        """The columns of one table of the run (see :func:`escortctl.api.tables.table`)."""
        return table(self, what, units)

    def to_pandas(self, what: str = "robots", units: bool = False) -> Any:
        """A long :class:`pandas.DataFrame`: one row per (t, robot) for ``robots`` (the
        default), per (t, edge) for ``edges``, per t for ``target``, per event, or per
        criterion and subject for ``summary``.

        Columns are named as in the log (``x``, ``estimate_x``, ``phi_dot``, ...); with
        ``units`` they carry their unit (``x_m``, ``phi_dot_rad_per_s``), as ``escortctl
        export`` writes them. ``frame.attrs["units"]`` maps each column to its unit.

        Raises
        ------
        MissingExtraError
            Without pandas (``pip install 'escortctl[data]'``).
        """
        return self.table(what, units).to_pandas()

    def edges_to_pandas(self, units: bool = False) -> Any:
        """:meth:`to_pandas` of the edges: one row per (t, edge)."""
        return self.to_pandas("edges", units)

    def __repr__(self) -> str:
        n = len(self.robot_ids)
        return (f"<Run of {counted(n, 'robot')}, {len(self.t)} frames, {self.status}"
                + (f", log {self.log}" if self.log is not None else "") + ">")

    def __reduce__(self) -> tuple[Any, ...]:
        # Its scenario and judgement are functions (closures over a report or a log): a
        # pickle holds what they give.
        values = {f.name: getattr(self, f.name) for f in fields(self)
                  if not f.name.startswith("_")}
        return (_restored, (values, self.scenario, self._judge(())))

    def judged(self, overrides: Overrides | None = None) -> Judged:
        """The run judged against its scenario's criteria (``criteria.*`` ``overrides``
        change them), as ``escortctl check`` judges it."""
        return self._judge(settings(overrides))


def given(value: Any) -> Any:
    """``value`` (what a run's ``_scenario`` gives, as a picklable partial)."""
    return value


def judged_again(judged: Judged, scenario: Scenario, extra: Sequence[str]) -> Judged:
    """``judged``, or with ``criteria.*`` settings ``extra``, the same samples judged again."""
    from escortctl.evaluation.judged import Mission, judge

    if not extra:
        return judged
    only_criteria(extra)
    return judge(judged.samples, Mission.of(scenario.with_overrides(list(extra)).problem))


def _restored(values: dict[str, Any], scenario: Scenario, judged: Judged) -> Run:
    return Run(**values, _scenario=functools.partial(given, scenario),
               _judge=functools.partial(judged_again, judged, scenario))


class Frames:
    """Keeps every logged frame of the first ``members`` members of a batch (copies: the
    engine reuses its arrays). Pass :meth:`add` as an ``on_frame``."""

    def __init__(self, problem: Problem, members: int = 1) -> None:
        self.problem, self.members = problem, members
        self.kept: list[tuple[Any, ...]] = []

    def add(self, frame: Frame) -> None:
        p, b = self.problem, self.members
        n, m = p.n, p.edges.count
        self.kept.append((
            frame.step * p.dt, frame.pose[:b].copy(), frame.v[:b].copy(), frame.w[:b].copy(),
            frame.estimate[:b].copy(), frame.velocity_estimate[:b].copy(),
            np.array(frame.target, dtype=float), np.array(frame.target_velocity, dtype=float),
            np.ones(n, bool) if frame.active is None else frame.active.copy(),
            np.zeros((b, n), bool) if frame.saturated is None else frame.saturated[:b].copy(),
            p.delta.copy() if frame.delta is None else np.array(frame.delta, dtype=float),
            np.ones(m, bool) if frame.edge_active is None else frame.edge_active.copy(),
            np.full(b, np.inf) if frame.min_gap is None else frame.min_gap[:b].copy(),
            np.full((b, 2), -1) if frame.min_gap_pair is None else frame.min_gap_pair[:b].copy()))

    def run(self, member: int, **outcome: Any) -> Run:
        """Batch member ``member``'s :class:`Run`; ``outcome`` gives the rest of its fields."""
        p, b = self.problem, member
        n, m, count = p.n, p.edges.count, len(self.kept)
        columns = list(zip(*self.kept, strict=True)) if self.kept else [[]] * 14

        def stack(k: int, shape: tuple[int, ...], member_axis: bool = True,
                  dtype: Any = float) -> np.ndarray:
            rows = [c[b] for c in columns[k]] if member_axis else list(columns[k])
            return np.array(rows, dtype=dtype).reshape(count, *shape)

        return Run(
            np.array(columns[0], dtype=float), p.ids, stack(1, (n, 3)), stack(2, (n,)),
            stack(3, (n,)), stack(4, (n, 2)), stack(5, (n, 2)), stack(6, (2,), False),
            stack(7, (2,), False), stack(8, (n,), False, bool), stack(9, (n,), True, bool),
            np.column_stack([p.edges.i, p.edges.j]).astype(np.int64).reshape(m, 2),
            stack(10, (m,), False), stack(11, (m,), False, bool), stack(12, ()),
            stack(13, (2,), True, np.int64), **outcome)


# ------------------------------------------------------------------------------ tables


def table(run: Run, what: str = "robots", units: bool = False) -> tables.Table:
    """The table ``what`` (one of :data:`escortctl.api.tables.TABLES`) of ``run``: see
    :mod:`escortctl.api.tables`."""
    if what not in tables.TABLES:
        raise ValueError(f"unknown table {what!r}; choose one of {', '.join(tables.TABLES)}")
    return {"robots": _robots, "edges": _edges, "target": _target, "events": _events,
            "summary": _summary}[what](run, units)


def _robots(run: Run, units: bool) -> tables.Table:
    frames, n = run.pose.shape[:2]

    def flat(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values).reshape(frames * n)

    return tables.make("robots", [
        ("t", "s", np.repeat(run.t, n)),
        ("robot", "", np.tile(np.array(run.robot_ids, dtype=str), frames)),
        ("x", "m", flat(run.x)), ("y", "m", flat(run.y)), ("theta", "rad", flat(run.theta)),
        ("v", "m/s", flat(run.v)), ("w", "rad/s", flat(run.w)),
        ("estimate_x", "m", flat(run.estimate[..., 0])),
        ("estimate_y", "m", flat(run.estimate[..., 1])),
        ("velocity_estimate_x", "m/s", flat(run.velocity_estimate[..., 0])),
        ("velocity_estimate_y", "m/s", flat(run.velocity_estimate[..., 1])),
        ("radius", "m", flat(run.radius)), ("phi", "rad", flat(run.bearing)),
        ("phi_dot", "rad/s", flat(run.bearing_rate)),
        ("spacing_error", "rad", flat(run.spacing_error)),
        ("active", "", flat(run.active)), ("saturated", "", flat(run.saturated)),
    ], units)


def _edges(run: Run, units: bool) -> tables.Table:
    frames, m = run.edge_delta.shape

    def flat(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values).reshape(frames * m)

    return tables.make("edges", [
        ("t", "s", np.repeat(run.t, m)),
        ("i", "", np.tile(tables.ids_at(run.robot_ids, run.edge_index[:, 0]), frames)),
        ("j", "", np.tile(tables.ids_at(run.robot_ids, run.edge_index[:, 1]), frames)),
        ("delta", "rad", flat(run.edge_delta)), ("error", "rad", flat(run.edge_error)),
        ("active", "", flat(run.edge_active)),
    ], units)


def _target(run: Run, units: bool) -> tables.Table:
    return tables.make("target", [
        ("t", "s", run.t), ("x", "m", run.target[:, 0]), ("y", "m", run.target[:, 1]),
        ("vx", "m/s", run.target_velocity[:, 0]), ("vy", "m/s", run.target_velocity[:, 1]),
        ("min_gap", "m", run.min_separation),
        ("min_gap_i", "", tables.ids_at(run.robot_ids, run.min_separation_pair[:, 0])),
        ("min_gap_j", "", tables.ids_at(run.robot_ids, run.min_separation_pair[:, 1])),
    ], units)


def _events(run: Run, units: bool) -> tables.Table:
    return events_table(run.events, units)


def events_table(events: Sequence[Event], units: bool = False) -> tables.Table:
    """The ``events`` table of ``events`` (a run's, or a log's that holds no samples)."""
    return tables.make("events", [
        ("t", "s", np.array([e.t for e in events], dtype=float)),
        ("level", "", np.array([e.level for e in events], dtype=str)),
        ("message", "", np.array([e.message for e in events], dtype=str)),
    ], units)


def _summary(run: Run, units: bool) -> tables.Table:
    from escortctl.evaluation.criteria import CRITERIA

    verdicts = run.judged().verdicts

    def column(get: Any, dtype: Any = float) -> np.ndarray:
        return np.array([get(v) for v in verdicts], dtype=dtype)

    return tables.make("summary", [
        ("criterion", "", column(lambda v: v.criterion, str)),
        ("subject", "", column(lambda v: v.subject, str)),
        ("partner", "", column(lambda v: v.partner, str)),
        ("worst", "", column(lambda v: v.worst)),
        ("final", "", column(lambda v: v.final)),
        ("tolerance", "", column(lambda v: v.tolerance)),
        ("unit", "", column(lambda v: CRITERIA[v.criterion].unit, str)),
        ("bound", "", column(lambda v: "at least" if v.at_least else "at most", str)),
        ("settling_time", "s", column(lambda v: np.nan if v.settling_time is None
                                      else v.settling_time)),
        ("time", "s", column(lambda v: np.nan if v.time is None else v.time)),
        ("passed", "", column(lambda v: v.passed, bool)),
    ], units)


# ------------------------------------------------------------------------------ read_log


def read_log(path: str | Path) -> Run:
    """The :class:`Run` recorded in the MCAP log at ``path``.

    Raises
    ------
    escortctl.log.reader.LogError
        A log that cannot be read (missing, truncated, corrupt, not escortctl's), with the
        command line's one-line message.
    """
    from escortctl.log import reader

    if not isinstance(path, str | Path):
        raise TypeError(f"read_log: expected the path of a log, not {type(path).__name__}"
                        + (" (a Run is read already)" if isinstance(path, Run) else ""))
    return of_log(reader.read(path))


def of_log(log: Log) -> Run:
    """The :class:`Run` of a log already read."""
    frames, n = log.pose.shape[:2]
    if log.min_gap is not None and log.min_gap_pair is not None:
        gap, pair = log.min_gap, log.min_gap_pair
    else:
        gap = np.full(frames, np.inf if n < 2 else np.nan)
        pair = np.full((frames, 2), -1, dtype=np.int64)
    m = len(log.edge_i)

    def scenario() -> Scenario:
        return Scenario._of(log.loaded(), True)

    def judge(extra: Sequence[str]) -> Judged:
        from escortctl.scenario.loader import PYTHON_WORDING

        only_criteria(extra)
        return log.judged(extra, PYTHON_WORDING).judged

    return Run(
        log.t, log.ids, log.pose, log.v, log.w, log.estimate, log.velocity_estimate,
        log.target, log.target_velocity,
        np.ones((frames, n), bool) if log.active is None else log.active,
        np.zeros((frames, n), bool) if log.saturated is None else log.saturated,
        np.column_stack([log.edge_i, log.edge_j]).astype(np.int64).reshape(m, 2),
        np.broadcast_to(log.delta, (frames, m)) if log.edge_delta is None else log.edge_delta,
        np.ones((frames, m), bool) if log.edge_active is None else log.edge_active,
        gap, pair, log.status, log.metadata.get("reason", ""),
        log.metadata.get("engine", ""), tuple(_logged_events(log)), log.path,
        _peaks(log, "peak_speed"), _peaks(log, "peak_turn_rate"),
        _scenario=scenario, _judge=judge)


def _peaks(log: Log, field: str) -> np.ndarray:
    values = log.peaks(field)
    return np.full(len(log.ids), np.nan) if values is None else values


def _logged_events(log: Log) -> list[Event]:
    """The run's events from the log's summary record."""
    return summary_events(log.summary)


def summary_events(summary: Mapping[str, str]) -> list[Event]:
    """The events of a log's summary record (none if it holds none, or is not readable)."""
    try:
        items = json.loads(summary.get("events", "[]"))
        return [Event(float(e["t"]), str(e["level"]), str(e["message"]),
                      (int(e["pair"][0]), int(e["pair"][1])) if "pair" in e else None,
                      (float(e["where"][0]), float(e["where"][1])) if "where" in e else None)
                for e in items]
    except (ValueError, KeyError, TypeError):
        return []
