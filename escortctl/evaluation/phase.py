r"""The reduced phase dynamics of the team on its circle, and when they meet (16) and (17).

Once r_i = R, s_i = 0 and q_it = q_t (:mod:`escortctl.evaluation.transient` predicts when),
(22) makes the tangential speed R (w_d - h(e_i)) plus the target's, and (33) reads
phi_i-dot = w_d - h(e_i). In the rotating frame psi_i = phi_i - w_d t, with x the edge errors
of (17) and e the spacing errors of (18),

    psi-dot = -h(e),   e = D x,   x = wrap(B^T psi - delta)                              (P)

where B is the unweighted signed incidence matrix (x_k = phi_i - phi_j - delta_ij on edge
k = (i, j)) and D the weighted one of :func:`escortctl.method.graph.incidence` (e_i = sum_j a_ij
x_ij, each edge wrapped once, as the controller does). The angular-velocity error of (16) is
phi_i-dot - w_d = -h(e_i), the spacing error of (17) is |x_k|. (P) is n equations over the
graph's m edges: every evaluation is O(n + m).

**Two facts that bound what can still happen.** (a) V = sum_k a_k x_k^2 never increases:
while no x_k wraps, V = psi^T L psi and dV/dt = 2 e^T psi-dot = -2 sum_i e_i h(e_i) <= 0
(Assumption 2, h(e) e >= 0), and a wrap (x_k from pi to -pi) leaves it unchanged. So once
V < pi^2 min a_k no edge can wrap again, and the winding numbers of x around the graph's
cycles (:func:`escortctl.evaluation.measures.windings`) are final. (b) Where every |e_i| is
at most :func:`linear_limit` (h(e) = h'(0) e within 2 %), (P) is linear on a fixed branch
b = B^T psi - x:

    psi-dot = -c (L psi - D b),  c = h'(0),  L = D B^T                                    (L)

whose solution is modal: with L = V diag(lambda_k) V^T and psi* = L^+ D b, psi(t) = psi* +
V exp(-c Lambda t) V^T (psi(t1) - psi*): the edge errors decay to x* = B^T psi* - b at the rates
h'(0) lambda_k, and e = L (psi - psi*) to 0. x* is zero when every winding number is, and
otherwise the twisted equilibrium (every e_i = 0, some |x_k| >= 2 pi |q| / cycle length). Along
(L), sum_k a_k (x_k - x*_k)^2 and |e|_2 never increase either, so a bound below the tolerance
at one time holds for good.

**How it is integrated.** (P) with the classical Runge-Kutta method (RK4) at the fixed step
dt = 1 / (max h' * 2 max_i sum_j a_ij): the right side's Jacobian is -diag(h'(e)) L, whose
eigenvalues are real, at most h' max * lambda_max(L) <= h' max * 2 max degree (Gershgorin),
so every mode has |dt rate| <= 1, inside RK4's stability interval (2.78) and with a per-step
error of 2 % on the fastest mode, 1e-6 on a mode ten times slower. A fixed step suffices
because the rates are known in advance; an adaptive one would spend its effort on the same
fastest mode. When the team enters the linear regime (b) after the last failure, (L) takes
over: its modal solution above for small graphs (n m <= :data:`MODAL_WORK`, a dense
eigendecomposition), else implicit (backward) Euler on (L) with a factorised sparse
I + c dt L, the step growing fourfold every :data:`LEVEL` steps up to 0.02 / (c lambda_2) (the
slow modes, which decide the settling, then err by 1 %; the fast ones it damps, as they are,
and at each step size the modes fast enough to be damped wrongly have decayed by e^-20). RK4
there would need lambda_max / lambda_2 steps per time constant: 4 10^5 on a 1,000-robot path.

**Balances at pi.** On dense graphs (P) can stall with an edge error at exactly the wrap point
pi and every e_i = 0: its push on that edge reverses as the edge wraps, so the discontinuous
(P) holds it there, where (L) would carry it across. The run leaves such a balance after a
while, through the small terms (P) leaves out; :func:`integrate` crosses over as soon as it
arrives and counts it (the report says the time is then a guess).

The settling times are read off the samples as the criteria read them
(:func:`escortctl.evaluation.forecast.settling`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from escortctl.method import hfunction
from escortctl.method.angles import wrap
from escortctl.method.graph import Cycles, EdgeList, cycles

#: The linear regime: |e_i| up to where h(e) stays within this fraction of h'(0) e.
LINEARITY = 0.02
#: The modal solution is used when n x m (dense eigenvectors times edges) is at most this.
MODAL_WORK = 200_000
#: Implicit Euler: its largest step is CAP / (c lambda_2), where the slowest mode's rate errs
#: by CAP / 2 (1 %); it takes LEVEL steps at each step size before it grows by GROWTH.
CAP = 0.02
LEVEL = 24
GROWTH = 4.0
#: Work limits: RK4 node-steps (n x steps), implicit Euler steps.
RK4_WORK = 30_000_000
IMPLICIT_STEPS = 4000
#: An edge error within this of pi, in the linear regime, is a balance (see integrate).
BALANCE = 1e-2
#: RK4 steps before (L) is tried again when it would have wrapped.
RETRY = 20
#: Samples of the modal solution between the switch and the last possible crossing.
MODAL_SAMPLES = 256


@dataclass(frozen=True)
class Shape:
    """h of (18) and the numbers the integration needs from it."""

    kind: str
    gain: float
    slope: float  # c = h'(0)
    steepest: float  # max h' (the step's rate)
    linear: float  # |e| up to which h(e) = c e within LINEARITY

    @classmethod
    def of(cls, kind: str, gain: float) -> Shape:
        e = np.linspace(0.0, 10.0, 4001)
        slope = float(hfunction.derivative(kind, gain, np.array(0.0)))
        steepest = float(np.max(hfunction.derivative(kind, gain, e)))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = hfunction.value(kind, gain, e[1:]) / (slope * e[1:])
        outside = np.flatnonzero(np.abs(ratio - 1.0) > LINEARITY)
        linear = float(e[1:][outside[0] - 1]) if outside.size and outside[0] else 0.0
        return cls(kind, gain, slope, steepest, linear if outside.size else math.inf)

    def h(self, e: np.ndarray) -> np.ndarray:
        return hfunction.value(self.kind, self.gain, e)


@dataclass
class Graph:
    """The graph in force: edges (i, j), weights a_ij (0: cut) and spacings delta_ij, over n
    robots of which ``active`` are still in the team.

    ``continuous``: the law reads (18) on lifted bearings (``control.bearings: continuous``,
    :mod:`escortctl.method.bearings`), and ``delta`` holds the slot differences s_i - s_j
    (delta_ij plus whole turns, :meth:`slotted`). Then x = B^T psi - delta is not wrapped:
    (P) is (L) with b = delta and no wrap, every cycle sums x to 0 (no twisted limit, no
    balance at pi), and only the spacing the criteria measure is wrapped (:meth:`measured`).
    """

    n: int
    i: np.ndarray
    j: np.ndarray
    w: np.ndarray
    delta: np.ndarray
    active: np.ndarray
    continuous: bool = False

    def __post_init__(self) -> None:
        self.on = self.w > 0
        self.modes: tuple[np.ndarray, np.ndarray] | None = None  # eigh(L), once asked for
        self._cycles: Cycles | None = None

    def differences(self, psi: np.ndarray) -> np.ndarray:
        """psi_i - psi_j - delta_ij, unwrapped, every edge."""
        return psi[self.i] - psi[self.j] - self.delta

    def errors(self, psi: np.ndarray) -> np.ndarray:
        """x = wrap(psi_i - psi_j - delta_ij) of (17), every edge (not wrapped when
        ``continuous``)."""
        raw = self.differences(psi)
        return raw if self.continuous else wrap(raw)

    def measured(self, x: np.ndarray) -> np.ndarray:
        """The spacing errors of (17) that the criteria measure, for edge errors x."""
        return wrap(x) if self.continuous else x

    def slotted(self, psi: np.ndarray) -> Graph:
        """This graph, continuous, with the slot differences of slots built from ``psi`` on
        the edges in force (:func:`escortctl.method.bearings.slots`), as the engines build
        them at the start and after a failure."""
        from escortctl.method import bearings

        slots = bearings.slots(psi[None], self.in_force(), self.delta[self.on])[0]
        return Graph(self.n, self.i, self.j, self.w, slots[self.i] - slots[self.j],
                     self.active, True)

    def spacing_error(self, x: np.ndarray) -> np.ndarray:
        """e = D x of (18): each edge's a_ij x_ij added to robot i, subtracted from j."""
        weighted = self.w * x
        return (np.bincount(self.i, weighted, self.n)
                - np.bincount(self.j, weighted, self.n))

    def cycles(self) -> Cycles:
        """The fundamental cycles of the edges in force (built once)."""
        if self._cycles is None:
            self._cycles = cycles(self.in_force())
        return self._cycles

    def in_force(self) -> EdgeList:
        k = np.flatnonzero(self.on)
        return EdgeList(self.n, self.i[k], self.j[k], self.w[k])

    def degree_bound(self) -> float:
        """2 max_i sum_j a_ij >= lambda_max(L) (Gershgorin)."""
        degree = np.bincount(self.i, self.w, self.n) + np.bincount(self.j, self.w, self.n)
        return 2.0 * float(degree.max(initial=0.0))


#: What a linear tail gives: times, the two largest errors, x and psi at the end, how, and
#: whether the bounds held at the end.
Tail = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, str, bool]


@dataclass(frozen=True)
class PhaseRun:
    """The reduced dynamics from the hand-over on: the largest errors at sample times, and
    the state at the end."""

    t: np.ndarray  # (K,) s
    spacing: np.ndarray  # (K,) max over the edges in force of |x_k|
    angular: np.ndarray  # (K,) max over the robots in the team of |h(e_i)|
    x: np.ndarray  # (m,) edge errors at the end (the modal solution's limit x*)
    psi: np.ndarray  # (n,) bearings at the end, rotating frame (the equilibrium psi*)
    graph: Graph  # in force at the end
    method: str  # what was integrated how, in one line
    linear_from: float | None  # when (L) took over (None: never)
    complete: bool  # both criteria are settled for good, or the spacing provably never is
    balances: int = 0  # balances at +-pi crossed (see integrate)


def rk4_step(f: Callable[[np.ndarray], np.ndarray], psi: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of psi-dot = f(psi)."""
    k1 = f(psi)
    k2 = f(psi + 0.5 * dt * k1)
    k3 = f(psi + 0.5 * dt * k2)
    k4 = f(psi + dt * k3)
    return psi + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def integrate(psi: np.ndarray, t0: float, graph: Graph, shape: Shape,
              tolerance: tuple[float, float], cuts: list[tuple[float, Graph]],
              connectivity: float) -> PhaseRun:
    """Integrate (P), then (L) once it holds (module docstring).

    Parameters
    ----------
    psi
        (n,) bearings in the rotating frame, phi_i - w_d t0, at the hand-over.
    t0
        The hand-over time (s).
    graph
        The graph in force at ``t0``.
    shape
        h of (18).
    tolerance
        (spacing (rad), angular velocity (rad/s)): the run stops when the bounds say both
        stay within them (or the spacing never will).
    cuts
        (time, graph in force from then on) of each later failure, in order; (L) takes over
        only after the last.
    connectivity
        lambda_2 of the final graph (the implicit step's limit).

    Returns
    -------
    PhaseRun
        The largest errors at sample times, the state at the end and how it was integrated.
    """
    rate = shape.steepest * max(max(g.degree_bound() for g in [graph, *(c for _, c in cuts)]),
                                1e-12)
    dt = 1.0 / rate
    times, spacing, angular = [], [], []
    t, psi = t0, psi.astype(float).copy()
    pending = list(cuts)
    limit = max(10, int(RK4_WORK / max(graph.n, 1)))

    def f(p: np.ndarray) -> np.ndarray:
        return np.where(graph.active, -shape.h(graph.spacing_error(graph.errors(p))), 0.0)

    steps, retry, nudged, head_note = 0, 0, [], ""
    tail: Tail | None = None
    while True:
        while pending and pending[0][0] <= t + 1e-12:
            graph = pending.pop(0)[1]
            graph = graph.slotted(psi) if graph.continuous else graph
        x = graph.errors(psi)
        e = graph.spacing_error(x)
        times.append(t)
        spacing.append(float(np.abs(graph.measured(x)[graph.on]).max(initial=0.0)))
        angular.append(float(np.abs(shape.h(e[graph.active])).max(initial=0.0)))
        if not graph.on.any():
            break
        largest_e = float(np.abs(e[graph.active]).max(initial=0.0))
        if largest_e <= shape.linear and not pending and steps >= retry:
            tail = linear_tail(psi, t, graph, shape, tolerance, dt, connectivity)
            if tail is not None:
                break
            retry = steps + RETRY  # an edge error would reach pi: (P) goes on a while
        if steps >= limit:
            tail = implicit(psi, t, graph, shape, tolerance, dt, connectivity)
            head_note = (f" (the work limit, max |e_i| = {largest_e:.3g} > {shape.linear:.3g}:"
                         " linearised there)")
            break
        edge = np.flatnonzero(graph.on & (np.abs(x) >= math.pi - BALANCE)
                              & (not graph.continuous))
        if largest_e <= shape.linear and edge.size:
            # A balance: an edge error at the wrap point pi in the linear regime, where (L)
            # would carry it past pi (the modal tail said so) and (P), whose push reverses
            # there, holds it: an equilibrium only of the discontinuous (P). The run leaves
            # it, after a while and by perturbations (P) leaves out; cross over at once.
            k = int(edge[0])
            psi[graph.i[k]] += math.copysign(math.pi - abs(x[k]) + 1e-3, x[k])
            nudged.append(k)
        psi = rk4_step(f, psi, dt)
        t += dt
        steps += 1
    head = f"(P) by RK4 at dt = {dt:.3g} s to t = {t:.4g} s{head_note}"
    if nudged:
        head += (f" (crossing {len(nudged)} balance(s) at +-pi as soon as reached; the run "
                 "lingers there for a time (P) cannot say)")
    if tail is None:
        return PhaseRun(np.array(times), np.array(spacing), np.array(angular), x, psi, graph,
                        head + " (no edges in force)", None, True, len(nudged))
    t_tail, s_tail, w_tail, x_end, psi_end, how, complete = tail
    skip = 1  # the tail's first sample is the switch, already recorded
    return PhaseRun(np.concatenate([times, t_tail[skip:]]),
                    np.concatenate([spacing, s_tail[skip:]]),
                    np.concatenate([angular, w_tail[skip:]]), x_end, psi_end, graph,
                    (f"{head}, then " if steps else "") + how, t, complete, len(nudged))


def linear_tail(psi: np.ndarray, t: float, graph: Graph, shape: Shape,
                tolerance: tuple[float, float], dt: float, connectivity: float,
                ) -> Tail | None:
    """(L) from ``psi`` at ``t``: its modes on small graphs (None when an edge error would
    reach pi), else implicit Euler."""
    if graph.n * int(graph.on.sum()) <= MODAL_WORK:
        return modal(psi, t, graph, shape, tolerance)
    return implicit(psi, t, graph, shape, tolerance, dt, connectivity)


def modal(psi: np.ndarray, t1: float, graph: Graph, shape: Shape,
          tolerance: tuple[float, float]) -> Tail | None:
    """The exact solution of (L) from ``psi`` at ``t1``, sampled up to when the bounds say both
    criteria stay settled; None when an edge error would reach pi (a wrap: (L) does not hold)."""
    c = shape.slope
    k = np.flatnonzero(graph.on)
    i, j, w = graph.i[k], graph.j[k], graph.w[k]
    if graph.modes is None:
        laplacian = np.zeros((graph.n, graph.n))
        np.add.at(laplacian, (i, j), -w)
        np.add.at(laplacian, (j, i), -w)
        np.add.at(laplacian, (i, i), w)
        np.add.at(laplacian, (j, j), w)
        graph.modes = np.linalg.eigh(laplacian)
    lam, vectors = graph.modes
    x0 = graph.errors(psi)[k]
    branch = psi[i] - psi[j] - graph.delta[k] - x0  # 2 pi times whole numbers
    pushed = np.bincount(i, w * (graph.delta[k] + branch), graph.n) - np.bincount(
        j, w * (graph.delta[k] + branch), graph.n)  # D b
    nonzero = lam > 1e-9 * max(float(lam.max(initial=0.0)), 1e-300)
    rates = c * lam[nonzero]
    basis = vectors[:, nonzero]
    star = basis @ ((basis.T @ pushed) / lam[nonzero])  # psi* = L^+ D b
    amplitude = basis.T @ (psi - star)
    x_star = star[i] - star[j] - graph.delta[k] - branch
    edge_modes = basis[i] - basis[j]  # (m, modes): B^T V
    floor = float(w.min(initial=1.0))
    tol_s, tol_w = tolerance
    residual = float(np.abs(x_star).max(initial=0.0))

    def spacing_bound(tau: float) -> float:  # |x - x*|_inf <= sqrt(sum a (x - x*)^2 / min a)
        return math.sqrt(float(np.sum(lam[nonzero] * amplitude**2 * np.exp(-2 * rates * tau)))
                         / floor)

    def angular_bound(tau: float) -> float:  # c |e|_inf <= c |e|_2
        return c * math.sqrt(float(np.sum((lam[nonzero] * amplitude) ** 2
                                          * np.exp(-2 * rates * tau))))

    needs = [lambda tau: angular_bound(tau) > tol_w]
    if residual < tol_s:
        needs.append(lambda tau: residual + spacing_bound(tau) > tol_s)
    end = max(_first_false(need, 1.0 / max(float(rates.min(initial=1.0)), 1e-300))
              for need in needs)
    # Even samples, and denser early on where the fast modes still count.
    tau = np.unique(np.concatenate([np.linspace(0.0, end, MODAL_SAMPLES // 2 + 1),
                                    np.geomspace(1e-4 * end, end, MODAL_SAMPLES // 2)
                                    if end > 0 else []]))
    decay = np.exp(-np.outer(rates, tau)) * amplitude[:, None]  # (modes, samples)
    x = x_star[:, None] + edge_modes @ decay
    if not graph.continuous and max(float(np.abs(x).max(initial=0.0)),
                                    residual) >= math.pi - BALANCE:
        return None
    e = basis @ (lam[nonzero, None] * decay)
    spacing = np.abs(graph.measured(x)).max(axis=0, initial=0.0)
    angular = c * np.abs(e[graph.active]).max(axis=0, initial=0.0)
    full_x = np.zeros(graph.i.size)
    full_x[k] = x_star
    how = (f"(L) solved by its modes (h'(0) lambda_k, {int(nonzero.sum())} of them) from "
           f"t = {t1:.4g} s")
    return t1 + tau, spacing, angular, full_x, star, how, True


def _first_false(need: Callable[[float], bool], scale: float) -> float:
    """The least tau >= 0 where the non-increasing condition ``need`` is false (to 0.1 %)."""
    if not need(0.0):
        return 0.0
    high = scale
    while need(high):
        high *= 2.0
        if high > 1e18:
            return high
    low = 0.0
    while high - low > 1e-3 * high:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if need(mid) else (low, mid)
    return high


def implicit(psi: np.ndarray, t1: float, graph: Graph, shape: Shape,
             tolerance: tuple[float, float], dt: float, connectivity: float) -> Tail:
    """Backward Euler on (L) from ``psi`` at ``t1``: (I + c dt L) psi' = psi + c dt D b, the
    branch b = B^T psi - x read off each step (a wrap is followed), the step growing every
    :data:`LEVEL` steps by :data:`GROWTH` up to :data:`CAP` / (c lambda_2), until the bounds say
    both criteria stay where they are: sum a (x - x*)^2 within the spacing tolerance left
    above max |x*| (x* = 0 untwisted, else x - B^T L^+ e, :func:`_gradient`), or max |x*| above
    it (never), and |e|_2 h'(0) within the angular-velocity one."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from escortctl.method.graph import laplacian

    c = shape.slope
    edges = graph.in_force()
    on = graph.on
    lap = laplacian(edges).tocsc()
    eye = sp.identity(graph.n, format="csc")  # csc + csc stays csc: no conversion per level
    largest = CAP / (c * connectivity) if connectivity > 0 else dt * GROWTH**20
    tol_s, tol_w = tolerance
    floor = float(edges.w.min(initial=1.0))
    basis = graph.cycles()
    times, spacing, angular = [], [], []
    t, step, taken, complete = t1, dt, 0, False
    factor, branch, pushed = None, None, np.zeros(graph.n)
    twisted, residual, grounded = False, 0.0, None
    while taken <= IMPLICIT_STEPS:
        raw = graph.differences(psi)
        x = graph.errors(psi)
        e = graph.spacing_error(x)
        times.append(t)
        spacing.append(float(np.abs(graph.measured(x)[on]).max(initial=0.0)))
        angular.append(c * float(np.abs(e[graph.active]).max(initial=0.0)))
        wound = raw - x
        if branch is None or np.any(wound != branch):  # b, x* and the windings change only
            branch = wound                              # on a wrap
            pushed = graph.spacing_error(raw + graph.delta - x)  # D b, b = delta + 2 pi k
            twisted = bool(basis.count) and bool(np.any(np.rint(
                basis.sums(x[on]) / (2 * math.pi)) != 0))
            if twisted:
                grounded = grounded or _grounded(lap, edges)
                residual = float(np.abs((x - _gradient(grounded, graph, e))[on]).max())
        if taken % LEVEL == 0 or step >= largest:
            done_w = c * math.sqrt(float(np.sum(e * e))) <= tol_w  # |h(e)| <= c |e|_2
            if twisted and residual > tol_s:
                done_s = True  # x -> x*, beyond the tolerance: never settles
            else:  # max |x - x*| <= sqrt(sum a (x - x*)^2 / min a), which never increases
                away = _gradient(grounded, graph, e) if twisted else x  # x - x*
                done_s = math.sqrt(float(np.sum(edges.w * away[on] ** 2)) / floor) <= (
                    tol_s - residual)
            if done_s and done_w:
                complete = True
                break
        if factor is None or (taken % LEVEL == 0 and step < largest):
            # The first steps a sixteenth of RK4's: backward Euler errs by about c lambda dt / 2
            # on a mode's rate, and the fastest still count right after the switch.
            step = dt / GROWTH**2 if factor is None else min(GROWTH * step, largest)
            # A symmetric ordering: COLAMD fills a ring's factor, and its solves take 7x as long.
            factor = splu(eye + (c * step) * lap, permc_spec="MMD_AT_PLUS_A")
        psi = factor.solve(psi + c * step * pushed)
        t += step
        taken += 1
    how = (f"(L) by implicit Euler from t = {t1:.4g} s ({taken} steps, up to {step:.3g} s)"
           + ("" if complete else ", stopped before the bounds held"))
    return (np.array(times), np.array(spacing), np.array(angular), graph.errors(psi), psi,
            how, complete)


#: A grounded Laplacian: the robots kept, and the factor (scipy's SuperLU).
Grounded = tuple[np.ndarray, Any]


def _grounded(lap: Any, edges: EdgeList) -> Grounded:
    """L with one robot of each connected part left out, factorised: L y = e is solved there
    (e sums to 0 over each part)."""
    from scipy.sparse.linalg import splu

    from escortctl.method.graph import components

    labels = components(edges)
    first = np.unique(labels, return_index=True)[1]
    keep = np.setdiff1d(np.arange(edges.n), first)
    return keep, splu(lap[keep][:, keep].tocsc(), permc_spec="MMD_AT_PLUS_A")


def _gradient(grounded: Grounded | None, graph: Graph, e: np.ndarray) -> np.ndarray:
    """B^T y with L y = e: the part of x that (L) removes (x - B^T y = x*, the twisted limit,
    since D x* = 0 and the cycle sums of B^T y are 0)."""
    assert grounded is not None
    keep, factor = grounded
    y = np.zeros(graph.n)
    y[keep] = factor.solve(e[keep])
    return y[graph.i] - y[graph.j]
