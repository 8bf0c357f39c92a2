r"""The first seconds of a run, before the reduced phase dynamics hold: the radius, heading and
estimation transient, predicted for :mod:`escortctl.evaluation.phase`.

The reduced dynamics phi_i-dot = w_d - h(e_i) need r_i = R, s_i = 0 and the estimate on the
target: (33) reads phi_i-dot = w_d - h(e_i) + xi_i with xi_i -> 0 only as chi_i and s_i of
(25), (27) decay (rates k1 and k2) and q_it -> q_t (rate ``gain``, (6)). Which bearing each
robot has when they have decayed decides everything after: on random starts the robots turn
by up to a radian while they reach the circle (a robot far out lags, one inside leads, one that
starts heading away swings round), and from the bearings at t = 0 the reduced dynamics name the
wrong twist on half of random ring-6 starts and two thirds of ring-12 ones (docs/analyze.md;
stepped, on none of 400). So the transient is stepped with the law itself, (23) and (28) from
:func:`escortctl.method.controller.commands` and the exact arcs of (3), at the scenario's own
step ``dt`` (the discrete loop is what the run does: a coarser step moves single robots by a
radian), with:

- every estimate in the closed form of (5): q_it(t) = q_t(t) + (q_it(0) - q_t(0)) e^{-gain t}
  (H c = a gives c = 1, so every estimate converges at exactly rate ``gain``, as in the
  engine's exact mode), and the velocity and acceleration the controller uses from the
  tracking differentiator (8) on it (run once: every robot sees the same estimate), from (5),
  or the target's own, as ``estimation.velocity.method`` says;
- failures applied at their step (the graph in force: :class:`escortctl.engine.common.Topology`),
  commands clipped to ``actuators``;
- no sensor noise, lost or late messages, and no contacts (assumptions, said in the report);
- with ``control.bearings: continuous``, the bearings lifted every step and their slots as
  the engines keep them (:mod:`escortctl.method.bearings`): the hand-over gives the lifted
  bearings about the target and the slot differences s_i - s_j in place of the spacings,
  which the phase dynamics then read unwrapped (:class:`escortctl.evaluation.phase.Graph`).

It stops when every robot is within 1 % of R, heads within 0.01 rad of the field and the
estimate is within 1 % of R of the target (:data:`SETTLED`), or at :func:`cap`. A team too large
to step for that long within :data:`BUDGET` robot-steps (about a second) is not stepped: its
bearings about the target are advanced by the radial lag of the aligned field instead,
r_i-dot = -k1 chi_i and r_i phi_i-dot = R w_d give phi_i(t) - w_d t -> phi_i(0) - (w_d / k1)
ln(r_i(0) / R) (:func:`radial_lag`). About the target, not the initial estimate: the estimate
converges at rate ``gain``, as fast as the radius (5 /s each by default), so the robots reach
the circle about the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from escortctl.method import bearings, controller, differentiator, unicycle
from escortctl.method.angles import wrap
from escortctl.problem import Problem

#: Hand over when max |r_i - R| / R, max |s_i| (rad) and |q_it - q_t| / R are all below this.
SETTLED = 0.01
#: The transient is stepped only when n x its expected steps stays below this (~1 s of numpy).
BUDGET = 3_000_000
#: The criteria's errors are sampled this often (s) during the transient (the logs' rate is
#: 20-50 Hz).
SAMPLE = 0.01


@dataclass(frozen=True)
class Transient:
    """The predicted first seconds: the hand-over state and the errors of two criteria."""

    handover: float  # t_h (s): the reduced dynamics start here
    bearing: np.ndarray  # (n,) phi_i about the true target at t_h (lifted: continuous)
    active: np.ndarray  # (n,) robots still in the team at t_h
    weights: np.ndarray  # (m,) edge weights in force at t_h (0: cut)
    delta: np.ndarray  # (m,) spacings in force at t_h (continuous: slot differences)
    t: np.ndarray  # (K,) sample times in [0, t_h]
    spacing: np.ndarray  # (K,) max over the edges in force of |wrap(phi_i - phi_j - delta_ij)|
    angular: np.ndarray  # (K,) max over the robots of |phi_i-dot - w_d|
    settled: bool  # the hand-over condition held (else the cap was reached)
    method: str  # how it was predicted, in one line


def expected_duration(problem: Problem) -> float:
    """When the hand-over condition should hold: chi, s and the estimate error decay at k1, k2
    and ``gain`` from their starting values (s at most pi) down to :data:`SETTLED`."""
    p, g = problem, problem.gains
    target0 = p.target.position(np.array([0.0]))[0]
    offset = p.initial_pose[:, :2] - p.initial_estimate
    chi0 = float(np.max(np.abs(np.hypot(offset[:, 0], offset[:, 1]) - g.radius), initial=0.0))
    e0 = float(np.hypot(*(target0 - p.initial_estimate)))
    floor = SETTLED * g.radius

    def ln(x0: float, tol: float) -> float:
        return math.log(x0 / tol) if x0 > tol else 0.0

    return max(ln(chi0 + e0, floor) / g.k1, ln(math.pi, SETTLED) / g.k2,
               ln(e0, floor) / p.estimator_gain)


def cap(problem: Problem) -> float:
    """The longest transient stepped: three times the expected one, and at least 2 s."""
    return max(2.0, 3.0 * expected_duration(problem))


def affordable(problem: Problem) -> bool:
    """Whether stepping the transient stays within :data:`BUDGET` robot-steps."""
    return problem.n * expected_duration(problem) / problem.dt <= BUDGET


class EstimateSignals:
    """q_it, and the velocity and acceleration the controller uses, step by step (every robot
    sees the same: they share q_it(0), and the estimator converges at one rate)."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.td = (differentiator.step_fhan if problem.differentiator_form == "fhan"
                   else differentiator.step_sign)
        target0 = problem.target.position(np.array([0.0]))[0]
        self.offset0 = problem.initial_estimate - target0
        self.x1 = problem.initial_estimate.astype(float).copy()  # the TD starts at rest on q_it(0)
        self.x2 = np.zeros(2)
        self.k = 0

    def at(self, k: int, target: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At step ``k`` (called with k = 0, 1, 2, ... in order), from the target's state."""
        p = self.problem
        offset = self.offset0 * math.exp(-p.estimator_gain * k * p.dt)
        estimate = target + offset
        if p.velocity_method == "exact":
            return estimate, velocity, acceleration
        if p.velocity_method == "estimator":  # (5) solved: q_it-dot = q_t-dot - gain (q_it - q_t)
            gain = p.estimator_gain
            return estimate, velocity - gain * offset, acceleration + gain * gain * offset
        x1, x2, rate = self.td(self.x1, self.x2, estimate, p.differentiator_speed, p.dt)
        out = estimate, self.x2, rate
        self.x1, self.x2 = x1, x2
        return out


def simulate(problem: Problem) -> Transient:
    """Step the law (23), (28) and the plant (3) from the initial poses until the hand-over
    condition holds (module docstring).

    Parameters
    ----------
    problem
        The compiled scenario (its dt, gains, target, estimator, failures, actuators).

    Returns
    -------
    Transient
        The hand-over state and the largest spacing and angular-velocity errors of (17) and
        (16) about the true target, every :data:`SAMPLE` seconds.

    Raises
    ------
    FloatingPointError
        When the state leaves the finite numbers (the engine stops the run there too).
    """
    from escortctl.engine.common import TargetSamples, Topology

    p, g = problem, problem.gains
    limit = math.ceil(cap(p) / p.dt)
    signals = EstimateSignals(p)
    samples = TargetSamples(p)
    topology = Topology(p)
    failures = list(p.imperfections.failures)
    v_max, w_max = p.imperfections.v_max, p.imperfections.w_max
    pose = p.initial_pose[None].astype(float).copy()
    times, spacing, angular = [], [], []
    every = max(1, round(SAMPLE / p.dt))
    settled = False
    k = 0
    chi = np.zeros(0)
    phi = np.zeros(p.n)
    continuous = g.bearings == "continuous"  # (lifted, and slotted, as the engines do)
    lifted = controller.bearing(pose, p.initial_estimate[None, None])
    slots = topology.slots(lifted) if continuous else None
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(limit + 1):
            target, target_velocity, target_acceleration, _ = samples.at(k)
            estimate, velocity, acceleration = signals.at(k, target, target_velocity,
                                                          target_acceleration)
            cut = bool(failures) and failures[0][1] <= k
            while failures and failures[0][1] <= k:
                topology.cut(failures.pop(0)[0])
            if slots is not None:
                slots = topology.slots(lifted, slots) if cut else slots
                lifted = bearings.lift(lifted, controller.bearing(pose, estimate[None, None]))
            active = topology.active
            cmd = controller.commands(pose, estimate[None, None], velocity[None, None],
                                      acceleration[None, None], topology.formation, g,
                                      offsets=None if slots is None else lifted - slots)
            v = np.clip(np.where(active, cmd.v, 0.0), -v_max, v_max)
            w = np.clip(np.where(active, cmd.w, 0.0), -w_max, w_max)
            gap = float(np.hypot(*(estimate - target)))
            chi = np.abs(cmd.radius_error[0])[active]
            s = np.abs(cmd.heading_error[0])[active]
            done = (chi.max(initial=0.0) <= SETTLED * g.radius and gap <= SETTLED * g.radius
                    and s.max(initial=0.0) <= SETTLED)
            if k % every == 0 or done or k == limit:
                # The criteria's quantities, about the true target: phi_i, and phi_i-dot from
                # the commanded velocity relative to the target's, (q~ x q~-dot) / r^2.
                dx, dy = pose[0, :, 0] - target[0], pose[0, :, 1] - target[1]
                vx = v[0] * np.cos(pose[0, :, 2]) - target_velocity[0]
                vy = v[0] * np.sin(pose[0, :, 2]) - target_velocity[1]
                rate = (dx * vy - dy * vx) / (dx * dx + dy * dy)
                phi = np.arctan2(dy, dx)
                on = topology.edge_active
                error = np.abs(wrap(phi[p.edges.i] - phi[p.edges.j] - topology.delta))[on]
                times.append(k * p.dt)
                spacing.append(float(error.max(initial=0.0)))
                angular.append(float(np.max(np.abs(rate - g.angular_velocity)[active],
                                            initial=0.0)))
            if done:
                settled = True
                break
            if k < limit:
                pose = unicycle.step(pose, v, w, p.dt)
    if not np.isfinite(pose).all():
        raise FloatingPointError("the predicted transient left the finite numbers")
    how = ("the robots start on the circle, heading along the field (no transient)"
           if settled and k == 0 else
           f"the law (23), (28) stepped at dt = {p.dt:g} s to t = {k * p.dt:.3g} s"
           + ("" if settled else f" (the cap; max |r - R| = {chi.max(initial=0.0):.3g} m there)"))
    delta = topology.delta.copy()
    if slots is not None:  # about the target, on the branch of the lifted bearings
        phi = bearings.lift(lifted[0], phi)
        delta = slots[0, p.edges.i] - slots[0, p.edges.j]
    return Transient(k * p.dt, phi, topology.active.copy(), topology.weights.copy(),
                     delta, np.array(times), np.array(spacing), np.array(angular), settled,
                     how)


def radial_lag(problem: Problem) -> Transient:
    """No steps: the bearings about the target at t = 0, each advanced by its radial lag
    -(w_d / k1) ln(r_i(0) / R) (the aligned field: r_i-dot = -k1 chi_i, r_i phi_i-dot = R w_d,
    integrated over the whole approach), handed over at t = 0. Failures are left to the phase
    dynamics."""
    p, g = problem, problem.gains
    target0 = p.target.position(np.array([0.0]))[0]
    offset = p.initial_pose[:, :2] - target0
    r0 = np.maximum(np.hypot(offset[:, 0], offset[:, 1]), 0.05 * g.radius)
    phi = np.arctan2(offset[:, 1], offset[:, 0])
    lag = g.angular_velocity / g.k1 * np.log(r0 / g.radius)
    delta, bearing = p.delta.copy(), wrap(phi - lag)
    if g.bearings == "continuous":  # the engines' slots, of the bearings about q_it(0)
        from escortctl.engine.common import Topology

        lifted = controller.bearing(p.initial_pose[None], p.initial_estimate[None, None])
        slots = Topology(p).slots(lifted)[0]
        delta, bearing = slots[p.edges.i] - slots[p.edges.j], bearings.lift(lifted[0], phi) - lag
    none = np.zeros(0)
    return Transient(0.0, bearing, np.ones(p.n, bool), p.edges.w.copy(), delta,
                     none, none, none, False,
                     "not stepped" + ("" if affordable(p) else
                                      f" ({p.n} robots x {expected_duration(p):.3g} s / dt is "
                                      f"above {BUDGET:.0e} robot-steps)")
                     + ": bearings at t = 0 with the radial lag -(w_d / k1) ln(r_i(0) / R)")
