"""The samples a run is judged on, and the one collector that keeps them.

A run's judgement is computed from the raw logged samples only (robot poses, estimates, the
true target and which robots and edges were still in the team), never from convenience
fields. The same :class:`Samples` come from three places, so that ``run``'s summary, a sweep's
row and ``check`` on the log agree: the :class:`Collector` fed by the engine's ``on_frame``
(``escortctl run`` and a sweep's batches) and :meth:`escortctl.log.reader.Log.samples`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from escortctl.engine import Frame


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
    #: Each robot's clearance, the smallest gap |q_i - q_j| - r_i - r_j to any other robot
    #: over the steps since the previous sample (every step, not only the logged ones), and
    #: the robot it was to (None: not measured, e.g. a log written before it was).
    clearance: np.ndarray | None = None  # (F, n), m; +inf for a robot alone
    nearest: np.ndarray | None = None  # (F, n) robot indices; -1 for a robot alone

    @classmethod
    def empty(cls, n: int) -> Samples:
        """No samples (a run that ended before its first log frame)."""
        return cls(np.zeros(0), np.zeros((0, n, 3)), np.zeros((0, n, 2)), np.zeros((0, 2)))


class Collector:
    """Keeps the logged frames of the first ``members`` members of a batch.

    Pass :meth:`add` as the engine's ``on_frame``; :meth:`samples` then gives each member's
    :class:`Samples`. ``escortctl run`` keeps member 0 only; a sweep batch keeps every member.
    """

    def __init__(self, n: int, m: int, members: int = 1) -> None:
        self.n, self.m, self.members = n, m, members
        # One tuple per frame, appended in one call: a Ctrl-C or SIGTERM between two
        # appends to parallel lists would leave them of different lengths.
        self.frames: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                                np.ndarray | None, np.ndarray | None]] = []

    def add(self, frame: Frame) -> None:
        """Keep one frame (the engine reuses its arrays, so the batch rows are copied)."""
        self.frames.append((frame.t, frame.pose[: self.members].copy(),
                            frame.estimate[: self.members].copy(), np.array(frame.target),
                            frame.active, frame.delta, frame.edge_active))

    def samples(self, member: int = 0) -> Samples:
        """The samples of batch member ``member``."""
        if not self.frames:
            return Samples.empty(self.n)
        t, pose, estimate, target, active, delta, edge_active = zip(*self.frames, strict=True)
        return Samples(np.array(t), np.array([p[member] for p in pose]),
                       np.array([e[member] for e in estimate]), np.array(target),
                       _stacked(list(active), self.n), _stacked(list(delta), self.m),
                       _stacked(list(edge_active), self.m))


def _stacked(rows: list[np.ndarray | None], width: int) -> np.ndarray | None:
    """``(F, width)`` from one row per frame; None when the engine did not give them."""
    if any(row is None for row in rows):
        return None
    return np.array(rows).reshape(len(rows), width)  # width 0: a team without edges
