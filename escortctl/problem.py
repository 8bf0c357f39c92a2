"""The compiled problem: the one contract between the input side and the engine.

:func:`escortctl.scenario.compile.compile_scenario` builds a :class:`Problem` from a validated
scenario; the engine, the log writer and the evaluation read it. It holds numbers, arrays and
callables only, never the pydantic model, so the engine does not depend on the input format.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from escortctl.method import graph as graphs
from escortctl.method.controller import Gains

Function = Callable[[np.ndarray], np.ndarray]
#: What an edge costs a step, in robots: measured on complete graphs of 200 and 1,000 robots
#: against rings of as many, 0.05-0.07 on both engines (the law's sum over the neighbours, the
#: exchange of bearings), rounded up.
EDGE_SHARE = 0.1


@dataclass(frozen=True)
class TargetMotion:
    """q_t(t), its velocity and acceleration; each maps times ``(...)`` to ``(..., 2)``."""

    _x: tuple[Function, Function, Function]
    _y: tuple[Function, Function, Function]

    def _eval(self, order: int, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.stack([self._x[order](t), self._y[order](t)], axis=-1)

    def position(self, t: np.ndarray | float) -> np.ndarray:
        return self._eval(0, t)

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        return self._eval(1, t)

    def acceleration(self, t: np.ndarray | float) -> np.ndarray:
        return self._eval(2, t)



@dataclass(frozen=True)
class Tolerances:
    """The criteria of a scenario: a bound per criterion given, held from ``after`` (s) on."""

    after: float = 0.0
    bounds: Mapping[str, float] = field(default_factory=dict)  # criterion name -> tolerance

    def get(self, criterion: str) -> float | None:
        """The tolerance of ``criterion``, or None when it is not checked."""
        return self.bounds.get(criterion)


@dataclass(frozen=True)
class Imperfections:
    """Disturbances, actuator limits and failures (all zero / infinite / empty: the ideal)."""

    seed: int = 0
    position_noise: float = 0.0
    heading_noise: float = 0.0
    target_noise: float = 0.0
    packet_loss: float = 0.0
    delay_steps: int = 0
    v_max: float = np.inf
    w_max: float = np.inf
    failures: tuple[tuple[int, int], ...] = ()  # (robot index, step)

    @property
    def lossy_links(self) -> bool:
        """Whether messages between robots can be lost or late."""
        return self.packet_loss > 0 or self.delay_steps > 0

    @property
    def noisy(self) -> bool:
        return bool(self.position_noise or self.heading_noise or self.target_noise)


def counted(count: int, noun: str, grouped: bool = False) -> str:
    """``1 robot``, ``3 robots`` (``grouped``: ``1,000 robots``): a team's size in a line."""
    number = f"{count:,}" if grouped else f"{count}"
    return f"{number} {noun}" + ("" if count == 1 else "s")


@dataclass(frozen=True)
class Problem:
    """Everything the engine needs, as arrays (n robots, m edges)."""

    name: str
    ids: tuple[str, ...]
    initial_pose: np.ndarray  # (n, 3): x, y, theta
    body_radius: np.ndarray  # (n,): m, the robots' discs (0: a point)
    edges: graphs.EdgeList  # m undirected edges, a_ij = a_ji = w
    links: np.ndarray  # (n,): a_i0
    delta: np.ndarray  # (m,): delta_ij for edge (i[k], j[k])
    gains: Gains  # R, w_d, k1, k2, k3 and h of (19)-(28)
    estimator_gain: float
    initial_estimate: np.ndarray  # (2,)
    velocity_method: str
    differentiator_speed: float
    differentiator_form: str
    duration: float
    dt: float
    steps: int
    log_every: int
    target: TargetMotion
    tolerances: Tolerances
    imperfections: Imperfections = field(default_factory=lambda: Imperfections())
    even_spacing: bool = True

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def size(self) -> float:
        """What a step of this team costs, in robots: n, and :data:`EDGE_SHARE` of a robot per
        edge (a complete graph of 1,000 robots has 499,500 edges: about 51,000 robots' worth),
        for the estimates of how long a run takes (``--max-work``, the notices, which engine
        runs a first run)."""
        return self.n + EDGE_SHARE * self.edges.count


@dataclass(frozen=True)
class Facts:
    """Numbers that validation reports about a problem."""

    smallest_eigenvalue: float  # of H (Lemma 1)
    peak_target_speed: float  # max ||q_t-dot|| over [0, duration]
    peak_speed_time: float
