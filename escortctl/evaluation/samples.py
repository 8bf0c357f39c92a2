"""The samples a run is judged on, and the one collector that keeps them.

A run's judgement is computed from the raw logged samples only (robot poses, estimates, the
true target and which robots and edges were still in the team), never from convenience
fields. The same :class:`Samples` come from three places, so that ``run``'s summary, a sweep's
row and ``check`` on the log agree: the :class:`Collector` fed by the engine's ``on_frame``
(``escortctl run`` and a sweep's batches) and :meth:`escortctl.log.reader.Log.samples`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from escortctl.engine import Frame, Result
    from escortctl.problem import Problem


@dataclass(frozen=True)
class Samples:
    """Logged samples of one run: F times, n robots, m edges."""

    t: np.ndarray  # (F,)
    pose: np.ndarray  # (F, n, 3)
    estimate: np.ndarray  # (F, n, 2)
    target: np.ndarray  # (F, 2)
    active: np.ndarray | None = None  # (F, n): robots not failed (None: all)
    delta: np.ndarray | None = None  # (F, m): spacings in force (None: the scenario's)
    edge_active: np.ndarray | None = None  # (F, m): edges not cut (None: all)
    #: The separation the engine measured at every step (not only the logged ones): the
    #: smallest gap |q_i - q_j| - r_i - r_j over the steps since the previous sample, this one
    #: included, and its pair (i, j), i < j (None: not measured, e.g. an older log).
    min_gap: np.ndarray | None = None  # (F,), m; +inf for a robot alone
    min_gap_pair: np.ndarray | None = None  # (F, 2) robot indices; -1 for a robot alone
    body_radius: np.ndarray | None = None  # (n,), m: r_i (None: points)
    #: The linear velocities applied and the target's velocity, for the bearing rate at each
    #: sample (16) (None: not given; the rate is then the bearings' central differences).
    v: np.ndarray | None = None  # (F, n) m/s
    target_velocity: np.ndarray | None = None  # (F, 2) m/s
    #: The farthest a robot moved in one engine step (m; :func:`step_travel`): the separation
    #: is measured at the steps, and a pass between two of them can come closer by up to this
    #: (None: not known, e.g. an older log).
    step_travel: float | None = None
    #: The run's smallest gap as the engine measured it over every step (m), its pair (robot
    #: indices) and the step it was first reached at (s): the samples hold it at the end of
    #: its interval, or not at all when the run stopped before the next sample (None: not
    #: known).
    closest_gap: float | None = None
    closest_pair: tuple[int, int] | None = None
    closest_time: float | None = None
    #: The largest turn a robot made in one step (rad, |w| dt as applied): above half a turn
    #: the fixed step cannot resolve the motion (method.md#one-step; None: not known).
    step_turn: float | None = None

    @cached_property
    def _separation(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.min_gap is None or self.min_gap_pair is None:
            return None
        return clearance(self.pose[..., :2], self.radii, self.min_gap, self.min_gap_pair)

    @property
    def radii(self) -> np.ndarray:
        """(n,) m: the body radii (zeros for points)."""
        n = self.pose.shape[1]
        return np.zeros(n) if self.body_radius is None else np.asarray(self.body_radius, float)

    @property
    def clearance(self) -> np.ndarray | None:
        """(F, n) m: each robot's clearance at each sample (see :func:`clearance`); None when
        the separation was not measured."""
        found = self._separation
        return None if found is None else found[0]

    @property
    def nearest(self) -> np.ndarray | None:
        """(F, n): the robot each clearance is to (-1 for a robot alone)."""
        found = self._separation
        return None if found is None else found[1]

    @classmethod
    def empty(cls, n: int) -> Samples:
        """No samples (a run that ended before its first log frame)."""
        return cls(np.zeros(0), np.zeros((0, n, 3)), np.zeros((0, n, 2)), np.zeros((0, 2)))


class Collector:
    """Keeps the logged frames of the first ``members`` members of a batch.

    Pass :meth:`add` as the engine's ``on_frame``; :meth:`samples` then gives each member's
    :class:`Samples`. ``escortctl run`` keeps member 0 only; a sweep batch keeps every member.
    """

    def __init__(self, n: int, m: int, members: int = 1,
                 body_radius: np.ndarray | None = None) -> None:
        self.n, self.m, self.members = n, m, members
        self.body_radius = body_radius
        # One tuple per frame, appended in one call: a Ctrl-C or SIGTERM between two
        # appends to parallel lists would leave them of different lengths.
        self.frames: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                                np.ndarray | None, np.ndarray | None, np.ndarray | None,
                                np.ndarray | None]] = []

    def add(self, frame: Frame) -> None:
        """Keep one frame (the engine reuses its arrays, so the batch rows are copied)."""
        self.frames.append((frame.t, frame.pose[: self.members].copy(),
                            frame.estimate[: self.members].copy(), np.array(frame.target),
                            frame.active, frame.delta, frame.edge_active,
                            _rows(frame.min_gap, self.members),
                            _rows(frame.min_gap_pair, self.members),
                            frame.v[: self.members].copy(), np.array(frame.target_velocity)))

    def samples(self, member: int = 0, steps: EveryStep | None = None) -> Samples:
        """The samples of batch member ``member``, with what the engine measured of it at
        every step (:func:`every_step`)."""
        if not self.frames:
            return Samples.empty(self.n)
        (t, pose, estimate, target, active, delta, edge_active, gap, pair, v,
         target_velocity) = zip(*self.frames, strict=True)
        measured = all(g is not None for g in gap)
        return Samples(np.array(t), np.array([p[member] for p in pose]),
                       np.array([e[member] for e in estimate]), np.array(target),
                       _stacked(list(active), self.n), _stacked(list(delta), self.m),
                       _stacked(list(edge_active), self.m),
                       np.array([g[member] for g in gap]) if measured else None,
                       np.array([p[member] for p in pair]).reshape(-1, 2) if measured else None,
                       self.body_radius, np.array([row[member] for row in v]),
                       np.array(target_velocity, dtype=float),
                       **(steps._asdict() if steps is not None else {}))


def step_travel(peak_speed: np.ndarray, v_max: float, dt: float) -> float:
    """The farthest any robot moved in one step (m): :func:`largest_step` of the largest |v|
    asked for, the length of the arc it drove.

    Over a step robots i and j drive arcs of lengths |v_i| dt and |v_j| dt, so their relative
    position q_i - q_j moves along a curve at most L = (|v_i| + |v_j|) dt long. Every point of
    a curve is within half its length of one of its ends (along it, so in the plane too), and
    the gap |q_i - q_j| - r_i - r_j changes no faster than q_i - q_j does: between two steps
    the gap is at least the smaller of its gaps at the two steps less L / 2 <= max |v| dt.
    So the gap measured at every step is exact to within this."""
    return largest_step(peak_speed, v_max, dt)


def largest_step(peaks: np.ndarray, limit: float, dt: float) -> float:
    """The most any robot's command moved it in one step: its peak clipped to the actuator's
    ``limit``, as applied, times ``dt`` (m for |v|, rad for |w|; 0 for no robots)."""
    return float(np.minimum(np.max(peaks), limit) * dt) if peaks.size else 0.0


class EveryStep(NamedTuple):
    """What the engine measured at every step that the samples need (:class:`Samples`' fields
    of these names): the largest move and turn of a step, and the run's closest pass."""

    step_travel: float | None
    step_turn: float | None
    closest_gap: float | None = None
    closest_pair: tuple[int, int] | None = None
    closest_time: float | None = None

    @classmethod
    def of(cls, problem: Problem, peak_speed: np.ndarray | None,
           peak_turn_rate: np.ndarray | None, closest: tuple[float, tuple[int, int], float]
           | None = None) -> EveryStep:
        """From each robot's peak |v| and |w| (None: not known) and the closest pass (gap,
        pair, time), under ``problem``'s step and actuator limits."""
        limits = problem.imperfections
        return cls(None if peak_speed is None else step_travel(peak_speed, limits.v_max,
                                                               problem.dt),
                   None if peak_turn_rate is None else largest_step(peak_turn_rate,
                                                                    limits.w_max, problem.dt),
                   *(closest or ()))


def every_step(result: Result, member: int, problem: Problem) -> EveryStep:
    """The :class:`EveryStep` of batch member ``member`` of a run's ``result``."""
    peaks = result.peak_speed[member], result.peak_turn_rate[member]
    if result.min_gap is None or result.min_gap_pair is None or result.min_gap_time is None:
        return EveryStep.of(problem, *peaks)
    gap, time = float(result.min_gap[member]), float(result.min_gap_time[member])
    i, j = (int(k) for k in result.min_gap_pair[member])
    if not (np.isfinite(gap) and np.isfinite(time) and i >= 0 and j >= 0):
        return EveryStep.of(problem, *peaks)
    return EveryStep.of(problem, *peaks, (gap, (i, j), time))


def _stacked(rows: list[np.ndarray | None], width: int) -> np.ndarray | None:
    """``(F, width)`` from one row per frame; None when the engine did not give them."""
    if any(row is None for row in rows):
        return None
    return np.array(rows).reshape(len(rows), width)  # width 0: a team without edges


def _rows(values: np.ndarray | None, members: int) -> np.ndarray | None:
    return None if values is None else np.array(values[:members])


def clearance(points: np.ndarray, radius: np.ndarray, min_gap: np.ndarray,
              min_gap_pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's clearance at each sample, ``(F, n)`` m, and the robot it is to.

    A robot's clearance at sample f is its nearest-neighbour gap at that instant (from the
    logged positions ``points`` ``(F, n, 2)``, :func:`escortctl.method.separation.nearest`),
    except for the two robots of the interval's closest pair (``min_gap_pair``, the engine's
    measure over every step since sample f - 1): theirs is that interval's smallest gap
    ``min_gap``. So the team's smallest clearance over the samples is the run's smallest gap
    over every step, exactly, and a robot's smallest is its closest approach whenever it was
    in the closest pair of an interval (otherwise its closest at the logged instants, which
    can only be larger: the team's worst is never missed).
    """
    from escortctl.method import separation

    frames, n = points.shape[:2]
    if n < 2:
        return np.full((frames, n), np.inf), np.full((frames, n), -1)
    found = separation.nearest(points, radius)
    gap, partner = found.gap.copy(), found.partner.copy()
    rows = np.flatnonzero((min_gap_pair[:, 0] >= 0) & np.isfinite(min_gap))
    for a, b in ((0, 1), (1, 0)):
        robot, other = min_gap_pair[rows, a], min_gap_pair[rows, b]
        closer = min_gap[rows] < gap[rows, robot]
        gap[rows[closer], robot[closer]] = min_gap[rows[closer]]
        partner[rows[closer], robot[closer]] = other[closer]
    return gap, partner
