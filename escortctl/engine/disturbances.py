"""The compiled engine's side of a scenario's ``disturbances``: what the kernel needs of noisy
sensing and of links that lose or delay messages, made a stretch of steps at a time with
numpy (no numba here).

- **The draws**, in the numpy engine's order (:mod:`escortctl.engine.reference`): each step
  a member's generator draws the poses' noise ``(n, 3)``, then the target measurements'
  ``(n, 2)``, then, from step ``delay`` on, one uniform number per directed link for its loss
  ``(2m,)``; :func:`draws` takes a stretch's draws in that order (in blocks when one kind is
  drawn, step by step when several are), so both engines see the same numbers.
- **Noisy target measurements** with ideal links: the anchors p = H^-1 (a o m) of the
  estimates (:func:`response`, :func:`anchors`).
- **Lossy or late links**: the kernel's :class:`~escortctl.engine.contract.Network`, what
  every robot sent and what every receiver holds, over the whole run (:func:`network`,
  :func:`in_force` after a failure), as :class:`escortctl.method.network.Network` keeps it.
"""

from __future__ import annotations

import numpy as np

from escortctl.engine.common import Run, Topology
from escortctl.engine.contract import Network
from escortctl.method import controller

#: With noisy target measurements: the most entries of H^-1 diag(a) kept (robots times
#: linked robots, :func:`response`).
MOST_RESPONSES = 10_000_000
#: The most numbers a stretch draws (:func:`draws`) or makes of them (its measurements and
#: anchors), 8 bytes each: a large team's stretch is cut shorter (:func:`stretch_end`).
MOST_DRAWS = 2_000_000


def stretch_end(run: Run, k: int, end: int) -> int:
    """``end``, or fewer steps after k, so that the stretch draws at most :data:`MOST_DRAWS`
    numbers (the numpy engine draws one step at a time)."""
    problem = run.problem
    imp, n, batch = problem.imperfections, problem.n, run.pose.shape[0]
    per_step = n * ((3 if imp.position_noise or imp.heading_noise else 0)
                    + (2 if imp.target_noise else 0))
    if imp.lossy_links and imp.packet_loss > 0:
        per_step += 2 * problem.edges.count
    return end if not per_step else min(end, k + max(1, MOST_DRAWS // (batch * per_step)))


def draws(run: Run, k: int, end: int) -> tuple[np.ndarray | None, np.ndarray | None,
                                               np.ndarray | None]:
    """Steps k <= s < ``end``'s standard normal draws of the poses' noise ``(K, B, n, 3)``
    and of the target measurements ``(K, B, n, 2)``, and the links' uniform draws
    ``(K, B, 2m)`` (rows before step ``delay`` unused, 1 there), each None when not drawn."""
    problem = run.problem
    imp, n, batch, steps = problem.imperfections, problem.n, run.pose.shape[0], end - k
    pose = bool(imp.position_noise or imp.heading_noise)
    target = bool(imp.target_noise)
    links = 2 * problem.edges.count if imp.lossy_links and imp.packet_loss > 0 else 0
    first = min(max(k, imp.delay_steps), end)  # the first step that draws for the links
    uniform = np.ones((steps, batch, links)) if links else None
    if not links or (not pose and not target):  # one kind of draw: in blocks
        width = (3 if pose else 0) + (2 if target else 0)
        normal = (np.moveaxis(run.rng.normal((steps, n * width)), 1, 0) if width
                  else np.zeros((steps, batch, 0)))
        if links and end > first:
            uniform[first - k:] = np.moveaxis(run.rng.uniform((end - first, links)), 1, 0)
    else:  # step by step, in the numpy engine's order
        normal = np.empty((steps, batch, n * ((3 if pose else 0) + (2 if target else 0))))
        for s in range(k, end):
            row = normal[s - k]
            if pose:
                row[:, :3 * n] = run.rng.normal((n, 3)).reshape(batch, 3 * n)
            if target:
                row[:, -2 * n:] = run.rng.normal((n, 2)).reshape(batch, 2 * n)
            if s >= imp.delay_steps:
                uniform[s - k] = run.rng.uniform((links,))
    pose_draws = normal[..., :3 * n].reshape(steps, batch, n, 3) if pose else None
    target_draws = normal[..., normal.shape[-1] - 2 * n:].reshape(steps, batch, n, 2) if (
        target) else None
    return pose_draws, target_draws, uniform


def response(topology: Topology) -> tuple[np.ndarray, np.ndarray]:
    """The robots linked to the target and M = H^-1 diag(a) restricted to their columns,
    ``(n, L)``, of the graph in force: what noisy target measurements m enter (5) by.

    With ideal links, (5) for the whole team is the linear system (*) of
    :mod:`escortctl.method.estimator`, (H kron I2) q-dot = -Gamma e + (a kron 1) q_t-dot,
    whose right side, e = (H kron I2) q - (a o m) with each linked robot's own measurement
    m_i in place of q_t in (4), gives

        q-dot = -gain q + gain H^-1 (a o m) + c q_t-dot = -gain (q - p) + c q_t-dot,
        p = H^-1 (a o m) = M m_linked,

    (c = H^-1 a = 1, 0 for a failed robot) and by the time derivative of (*),
    q-ddot = -gain (q-dot - c q_t-dot) + c q_t-ddot: the closed form of the exact rates
    (:meth:`~escortctl.method.estimator.Estimator.exact_rates`) with the anchor p_i in place
    of c_i q_t, which it is when every m_i = q_t. The numpy engine solves (*) each step
    (``Estimator.derivative``, a Cholesky or sparse LU factor of H); the kernel takes p_i,
    made here a stretch at a time (:func:`anchors`), and the same Euler step of q, so the two
    differ by rounding only."""
    estimator = topology.estimator
    n = estimator.links.size
    linked = np.flatnonzero(estimator.links)
    columns = np.zeros((n, linked.size))
    columns[linked, np.arange(linked.size)] = estimator.links[linked]
    return linked, estimator.solve_columns(columns)


def measurements(target: np.ndarray, scale: float, target_draws: np.ndarray) -> np.ndarray:
    """Every robot's measurement m = q_t + scale z of q_t ``(K, 2)`` at a stretch's steps,
    as the numpy engine makes it, ``(K, B, n, 2)``."""
    return np.ascontiguousarray(target[:, None, None, :] + scale * target_draws)


def anchors(linked: np.ndarray, matrix: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """p = M m of :func:`response` for a stretch's ``measured`` targets ``(K, B, n, 2)``."""
    return np.ascontiguousarray(np.einsum("il,kbld->kbid", matrix, measured[:, :, linked]))


def network(run: Run, ideal: bool, slots: np.ndarray | None = None) -> Network:
    """The kernel's :class:`~escortctl.engine.contract.Network` at the start of ``run``: every
    link holds its sender's initial values (the team starts with a handshake: its estimate,
    its bearing from the true pose, less its slot with continuous bearings' ``slots``, zero
    rates), as :class:`escortctl.method.network.Network` starts. With ``ideal`` links,
    empty."""
    problem, topology = run.problem, run.topology
    batch, n = run.pose.shape[:2]
    if ideal:
        empty = np.zeros(0, dtype=np.int64)
        return Network(empty, np.zeros(0), np.zeros(0), np.zeros(n + 1, dtype=np.int64), empty,
                       np.zeros(n), np.zeros(n), 0, np.zeros((1, batch, n, 6)),
                       np.zeros((batch, 0, 6)), np.zeros((batch, 0), dtype=np.int64),
                       np.zeros((batch, n, 2)), np.zeros((batch, n)), np.zeros((batch, n, 2)),
                       np.zeros((batch, n)), np.zeros((0, batch, 0), dtype=np.bool_),
                       np.zeros((0, batch, n, 2)))
    directed = topology.directed
    sent = np.zeros((batch, n, 6))
    sent[..., :2] = run.estimate
    sent[..., 4] = controller.bearing(run.pose, run.estimate)
    if slots is not None:
        sent[..., 4] -= slots
    history = np.repeat(sent[None], problem.imperfections.delay_steps + 1, axis=0)
    links = directed.sender.size
    return in_force(Network(
        directed.sender.astype(np.int64), np.zeros(links), np.zeros(links),
        np.zeros(n + 1, dtype=np.int64), np.zeros(links, dtype=np.int64), np.zeros(n),
        np.zeros(n), int(problem.imperfections.delay_steps), history,
        np.ascontiguousarray(sent[:, directed.sender]), np.zeros((batch, links), np.int64),
        np.zeros((batch, n, 2)), np.zeros((batch, n)), np.zeros((batch, n, 2)),
        np.zeros((batch, n)), np.zeros((0, batch, links), dtype=np.bool_),
        np.zeros((0, batch, n, 2))), topology)


def in_force(network: Network, topology: Topology) -> Network:
    """``network`` with the links of the graph in force (after a failure: cut links weigh 0,
    survivors re-spaced), summed into each receiver in the order the numpy engine sums them
    (:class:`escortctl.method.graph.RowSums`: by receiver, then link)."""
    directed = topology.directed
    matrix = directed.matrix
    return network._replace(
        weight=directed.weight.astype(float), delta=directed.delta.astype(float),
        into_start=matrix.row_start.astype(np.int64), into_link=matrix.column.astype(np.int64),
        degree=directed.degree().astype(float), target_links=topology.links.astype(float))


def shift_bearings(network: Network, by: np.ndarray) -> None:
    """Take ``by`` ``(B, n)``, per sender, off every bearing sent and held, in place: the
    continuous bearings' offsets once their slots are built again after a failure, as
    :meth:`escortctl.method.network.Network.shift` shifts the numpy engine's."""
    network.history[..., 4] -= by[None]
    network.held[..., 4] -= by[:, network.sender]
