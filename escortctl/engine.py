"""The fixed-step simulation: plant, estimator, differentiator and controller wired together.

Each step k (t = k dt), for every team of the batch at once:

1. the target's true position, velocity and acceleration at t (precomputed in blocks);
2. each robot's estimate of the target velocity and acceleration, by the scenario's method:
   the tracking differentiator (8) on q_it, the solve of (5), or the true values (oracle);
3. the commands v (23) and w (28) from :func:`escortctl.controller.commands`;
4. a frame for the log every ``log_every`` steps (through a callback: no I/O here);
5. the robots drive exact arcs under the held commands (:mod:`escortctl.unicycle`), the
   estimates follow the exact solution of (5) (:mod:`escortctl.estimator`), and the
   differentiator takes its step.

State arrays carry a leading batch axis B (1 for one run): poses ``(B, n, 3)``, estimates and
differentiator states ``(B, n, 2)``. Time is k * dt, never accumulated, so runs are
reproducible bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from escortctl import controller, differentiator, unicycle
from escortctl.estimator import Estimator
from escortctl.problem import Problem

#: Target samples are computed this many steps at a time.
BLOCK = 4096


@dataclass(frozen=True)
class Frame:
    """What the log records at one instant (arrays keep the batch axis)."""

    step: int
    t: float
    pose: np.ndarray  # (B, n, 3)
    v: np.ndarray  # (B, n)
    w: np.ndarray  # (B, n)
    estimate: np.ndarray  # (B, n, 2): q_it
    velocity_estimate: np.ndarray  # (B, n, 2): the target velocity the controller used
    target: np.ndarray  # (2,): q_t
    target_velocity: np.ndarray  # (2,)


class NonFiniteError(RuntimeError):
    """A NaN or inf appeared; names the robot, the quantity and the time."""

    def __init__(self, robot: str, quantity: str, t: float, batch: int = 0) -> None:
        where = f" (batch member {batch})" if batch else ""
        super().__init__(f"non-finite {quantity} of robot {robot} at t = {t:.6g} s{where}")
        self.robot, self.quantity, self.t = robot, quantity, t


@dataclass
class Result:
    """How a run ended and what it peaked at, per batch member and robot."""

    steps: int  # steps completed
    t: float  # simulated time reached
    peak_speed: np.ndarray  # (B, n): max |v_i| over every step
    peak_turn_rate: np.ndarray  # (B, n): max |w_i| over every step
    frames: int = 0
    status: str = "completed"  # completed | failed (non-finite state) | interrupted (Ctrl-C)
    reason: str = ""


class _TargetSamples:
    """The target's position, velocity and acceleration at steps, computed a block at a time."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.start = -(2 * BLOCK)
        self.position = self.velocity = self.acceleration = np.zeros((0, 2))

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not (self.start <= k < self.start + BLOCK):
            self.start = k
            t = (k + np.arange(BLOCK + 1)) * self.problem.dt
            motion = self.problem.target
            self.position = motion.position(t)
            self.velocity = motion.velocity(t)
            self.acceleration = motion.acceleration(t)
        o = k - self.start
        return self.position[o], self.velocity[o], self.acceleration[o], self.position[o + 1]


def initial_state(problem: Problem, batch: int = 1) -> np.ndarray:
    """The scenario's initial poses, repeated over a batch: ``(B, n, 3)``."""
    return np.repeat(problem.initial_pose[None], batch, axis=0)


def simulate(problem: Problem, initial_pose: np.ndarray | None = None, *,
             on_frame: Callable[[Frame], None] | None = None,
             on_progress: Callable[[int], None] | None = None) -> Result:
    """Run ``problem`` from ``initial_pose`` ``(B, n, 3)`` (default: the scenario's, B = 1).

    ``on_frame`` receives every logged :class:`Frame`; ``on_progress`` the number of steps
    done, about 200 times a run. A NaN or inf ends the run with status ``failed`` and a
    reason naming the robot, quantity and time; Ctrl-C ends it with status ``interrupted``.
    Either way the result covers the steps simulated so far.
    """
    pose = np.array(initial_state(problem) if initial_pose is None else initial_pose, dtype=float)
    batch, n = pose.shape[:2]
    estimator = Estimator.build(problem.edges, problem.links, problem.estimator_gain)
    formation = controller.formation(problem.edges, problem.delta)
    gains = controller.Gains(problem.radius, problem.angular_velocity, problem.k1, problem.k2,
                             problem.k3, problem.h_kind, problem.h_gain)
    estimate = np.broadcast_to(problem.initial_estimate, (batch, n, 2)).copy()
    td_position = estimate.copy()
    td_rate = np.zeros_like(estimate)
    td_step = (differentiator.step_fhan if problem.differentiator_form == "fhan"
               else differentiator.step_sign)
    method = problem.velocity_method
    dt, steps = problem.dt, problem.steps
    samples = _TargetSamples(problem)
    peak_speed = np.zeros((batch, n))
    peak_turn = np.zeros((batch, n))
    report_every = max(1, steps // 200)
    frames = 0
    k = 0
    # Non-finite values are detected and reported below, so numpy need not warn about them.
    errstate = np.errstate(divide="ignore", invalid="ignore", over="ignore")
    errstate.__enter__()
    try:
        for k in range(steps + 1):
            t = k * dt
            target, target_velocity, target_acceleration, target_next = samples.at(k)
            if method == "tracking-differentiator":
                td_next, td_rate_next, acceleration = td_step(
                    td_position, td_rate, estimate, problem.differentiator_speed, dt)
                velocity = td_rate
            elif method == "estimator":
                velocity = estimator.derivative(estimate, target, target_velocity)
                acceleration = estimator.second_derivative(estimate, target, target_velocity,
                                                           target_acceleration)
            else:
                velocity = np.broadcast_to(target_velocity, estimate.shape)
                acceleration = np.broadcast_to(target_acceleration, estimate.shape)
            cmd = controller.commands(pose, estimate, velocity, acceleration, formation, gains)
            _check_finite(problem, t, pose, estimate, cmd)
            np.maximum(peak_speed, np.abs(cmd.v), out=peak_speed)
            np.maximum(peak_turn, np.abs(cmd.w), out=peak_turn)
            if on_frame is not None and k % problem.log_every == 0:
                on_frame(Frame(k, t, pose, cmd.v, cmd.w, estimate, np.asarray(velocity), target,
                               target_velocity))
                frames += 1
            if on_progress is not None and (k % report_every == 0 or k == steps):
                on_progress(k)
            if k == steps:
                break
            pose = unicycle.step(pose, cmd.v, cmd.w, dt)
            new_estimate = estimator.advance(estimate, target, target_next, dt)
            if method == "tracking-differentiator":
                td_position, td_rate = td_next, td_rate_next
            estimate = new_estimate
    except NonFiniteError as exc:
        return Result(k, k * dt, peak_speed, peak_turn, frames, "failed", str(exc))
    except KeyboardInterrupt:
        return Result(k, k * dt, peak_speed, peak_turn, frames, "interrupted",
                      "interrupted by the user (SIGINT)")
    finally:
        errstate.__exit__(None, None, None)
    return Result(steps, steps * dt, peak_speed, peak_turn, frames)


def _check_finite(problem: Problem, t: float, pose: np.ndarray, estimate: np.ndarray,
                  cmd: controller.Commands) -> None:
    if np.isfinite(cmd.v).all() and np.isfinite(cmd.w).all():
        return
    # Report the first cause: a bad pose or estimate, then the robot's own bearing rate (which
    # its neighbours' w inherit through e-dot), then the commands.
    for name, values in (("x", pose[..., 0]), ("y", pose[..., 1]), ("heading", pose[..., 2]),
                         ("target estimate", estimate[..., 0] + estimate[..., 1]),
                         ("linear velocity v", cmd.v), ("bearing rate phi-dot", cmd.bearing_rate),
                         ("angular velocity w", cmd.w)):
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            b, i = bad[0]
            hint = (" (the robot is exactly on its estimate of the target, r = 0)"
                    if cmd.radius[b, i] == 0 else "")
            raise NonFiniteError(problem.ids[i], name + hint, t, int(b))
    raise NonFiniteError("?", "state", t)
