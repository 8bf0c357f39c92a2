"""The links between robots when they are imperfect: lost and late messages.

Every undirected edge (i, j) carries two directed links, i -> j and j -> i. Each step every
robot sends a message (a few named arrays) to its neighbours. A message is delivered after
``delay`` steps, unless it is lost (independently on each directed link and step, with
probability ``loss``); the receiver keeps the last value it got. Until the first message
arrives, a receiver holds the sender's initial values (the team starts with a handshake).

Arrays: values sent ``(B, n, ...)``; values received ``(B, 2m, ...)``, one per directed link.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from escortctl.method.graph import EdgeList, RowSums


@dataclass(frozen=True)
class DirectedLinks:
    """The 2m directed links of m undirected edges: link d goes from sender[d] to receiver[d].

    ``delta[d]`` is delta_{receiver, sender} (delta_ji = -delta_ij), ``weight[d]`` is a_ij.
    """

    receiver: np.ndarray
    sender: np.ndarray
    weight: np.ndarray
    delta: np.ndarray
    n: int
    matrix: RowSums  # (n, 2m): weight[d] at (receiver[d], d)

    @classmethod
    def of(cls, edges: EdgeList, delta: np.ndarray) -> DirectedLinks:
        receiver = np.concatenate([edges.i, edges.j])
        weight = np.concatenate([edges.w, edges.w])
        matrix = RowSums.of(edges.n, receiver.size, receiver, np.arange(receiver.size), weight)
        return cls(receiver, np.concatenate([edges.j, edges.i]), weight,
                   np.concatenate([delta, -delta]), edges.n, matrix)

    def sum_into_receivers(self, values: np.ndarray) -> np.ndarray:
        """sum over links d into robot receiver[d] of weight[d] * values[..., d]: ``(B, n)``."""
        return self.matrix.apply(values)

    def degree(self) -> np.ndarray:
        """sum_j a_ij per robot, shape ``(n,)``."""
        return np.bincount(self.receiver, weights=self.weight, minlength=self.n)


class Network:
    """Delivers messages over :class:`DirectedLinks` with delay and loss."""

    def __init__(self, links: DirectedLinks, delay_steps: int, loss: float,
                 rng: Any, initial: dict[str, np.ndarray]) -> None:
        self.links = links
        self.delay = delay_steps
        self.loss = loss
        self.rng = rng
        self.history = {name: np.repeat(value[None], delay_steps + 1, axis=0)
                        for name, value in initial.items()}
        self.received = {name: value[:, links.sender].copy() for name, value in initial.items()}
        batch = next(iter(initial.values())).shape[0]
        self.sent_step = np.zeros((batch, links.sender.size), dtype=np.int64)
        self.age = np.zeros((batch, links.sender.size), dtype=np.int64)

    def shift(self, name: str, by: np.ndarray) -> None:
        """Take ``by`` ``(B, n)``, per sender, off every ``name`` sent and held: values measured
        from a reference that moved (continuous bearings' slots, rebuilt after a failure), so
        that what is in flight or was last received reads as it would have been sent now."""
        self.history[name] -= by[None]
        self.received[name] = self.received[name] - by[:, self.links.sender]

    def exchange(self, step: int, sent: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Send this step's messages; return what every receiver now holds."""
        slot = step % (self.delay + 1)
        for name, value in sent.items():
            self.history[name][slot] = value
        if step >= self.delay:
            arriving = (step - self.delay) % (self.delay + 1)
            batch = next(iter(sent.values())).shape[0]
            delivered = (self.rng.uniform((self.links.sender.size,)) >= self.loss
                         if self.loss > 0 else np.ones((batch, self.links.sender.size), bool))
            for name in sent:
                value = self.history[name][arriving][:, self.links.sender]
                mask = delivered.reshape(delivered.shape + (1,) * (value.ndim - 2))
                self.received[name] = np.where(mask, value, self.received[name])
            self.sent_step = np.where(delivered, step - self.delay, self.sent_step)
        self.age = step - self.sent_step
        return self.received
