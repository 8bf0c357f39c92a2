"""The numpy engine: the reference loop over steps, every batch member and robot at once.

Each step k (t = k dt), for every team of the batch at once:

1. failures due at this step: the robot stops, its links are cut, the survivors re-space (for
   ``spacing: even``, evenly over the survivors in their list order, i.e. their order around
   the circle), and the estimator is rebuilt; events report a disconnected graph or survivors
   that no longer reach the target;
2. the target's true position, velocity and acceleration at t (precomputed in blocks), and the
   robots' measurements: their own pose and, for linked robots, the target, with noise;
3. messages over the links, when they lose or delay messages (:mod:`escortctl.method.network`);
4. each robot's estimate of the target velocity and acceleration, by the scenario's method:
   the tracking differentiator (8) on q_it, the estimator (5), or the true values (oracle);
5. the commands v (23) and w (28) from :func:`escortctl.method.controller.commands`, clipped to the
   actuator limits;
6. the separation of the robots' bodies (:mod:`escortctl.engine.bodies`; a team of points,
   which cannot touch, a stretch of steps at a time, before each frame), and a frame for
   the log every ``log_every`` steps (through a callback: no I/O here);
7. the robots drive exact arcs under the held commands (:mod:`escortctl.method.unicycle`); the
   estimates advance (below); the differentiator takes its step.

The estimator advances in one of three ways (:mod:`escortctl.method.estimator`):

- ``exact``: ideal links and sensing: the exact solution of (5) over the step;
- ``solved``: ideal links, noisy target measurements: (5) solved for the derivative, Euler step;
- ``distributed``: links that lose or delay messages, or a part of the graph with no robot
  linked to the target: every robot evaluates its row of (5) with the values it last received,
  Euler step. This is what a real team runs; the solve is the ideal it approximates.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from escortctl.engine.common import (
    Frame,
    NonFiniteError,
    Result,
    Run,
    TargetError,
    check_finite,
    differentiator_step,
)
from escortctl.method import bearings, controller, unicycle
from escortctl.method.estimator import distributed_derivative
from escortctl.method.network import Network
from escortctl.problem import Problem


def unavailable(problem: Problem) -> str:
    """The numpy engine runs every problem."""
    return ""


def drive(run: Run, on_frame: Callable[[Frame], None] | None,
          on_progress: Callable[[int], None] | None) -> Result:
    """Step ``run`` to its end with numpy (see the module docstring)."""
    problem, topology, rng = run.problem, run.topology, run.rng
    pose, estimate, td_position, td_rate = run.pose, run.estimate, run.td_position, run.td_rate
    batch, n = pose.shape[:2]
    imp = problem.imperfections
    gains = problem.gains
    estimate_rate = np.zeros_like(estimate)  # q_it-dot of the last step (distributed form)
    td_step = differentiator_step(problem)
    method = problem.velocity_method
    dt, steps = problem.dt, problem.steps
    peak_speed, peak_turn, saturated_steps = run.peak_speed, run.peak_turn, run.saturated_steps
    first_saturation = np.zeros((batch, n), dtype=bool)
    report_every = max(1, steps // 200)
    limited = bool(np.isfinite(imp.v_max) or np.isfinite(imp.w_max))
    all_active = bool(topology.active.all())  # robots that failed (below) change it
    bearing_rate_sent = np.zeros((batch, n))
    # control.bearings: continuous: lifted bearings and their slots (method.bearings); the
    # robots' messages then carry their offsets psi_i - s_i in place of their bearings.
    continuous = gains.bearings == "continuous"
    lifted = controller.bearing(pose, estimate)
    slots = topology.slots(lifted) if continuous else None
    offsets = lifted - slots if slots is not None else None
    network = (Network(topology.directed, imp.delay_steps, imp.packet_loss, rng, {
        "estimate": estimate, "estimate_rate": estimate_rate,
        "bearing": lifted if offsets is None else offsets, "bearing_rate": bearing_rate_sent})
        if imp.lossy_links else None)

    k = 0
    # Non-finite values are detected and reported below, so numpy need not warn about them.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        try:
            for k in range(steps + 1):
                t = k * dt
                changed = run.fail_due(k)
                if changed:
                    all_active = bool(topology.active.all())
                    if network is not None:
                        network.links = topology.directed
                active = topology.active
                target, target_velocity, target_acceleration, target_next = run.samples.at(k)

                measured_pose = pose
                if imp.position_noise or imp.heading_noise:
                    noise = rng.normal((n, 3)) * np.array(
                        [imp.position_noise, imp.position_noise, imp.heading_noise])
                    measured_pose = pose + noise
                if continuous:
                    if changed:  # the graph in force, and maybe its spacings, changed: slots
                        # from the bearings last lifted (the kernel's driver has no others)
                        fresh = topology.slots(lifted, slots)
                        if network is not None:  # what is in flight, against the new slots
                            network.shift("bearing", fresh - slots)
                        slots = fresh
                    lifted = bearings.lift(lifted, controller.bearing(measured_pose, estimate))
                    offsets = lifted - slots
                measured_target = None  # every robot's measurement of the target, if needed
                if imp.target_noise:
                    measured_target = target + imp.target_noise * rng.normal((n, 2))

                neighbours = received = None
                if network is not None:
                    held = network.exchange(k, {
                        "estimate": estimate, "estimate_rate": estimate_rate,
                        "bearing": (controller.bearing(measured_pose, estimate)
                                    if offsets is None else offsets),
                        "bearing_rate": bearing_rate_sent})
                    # Messages are time-stamped, and every value is brought forward over its age:
                    # bearings with the sender's rate, a neighbour's estimate with the receiver's
                    # own last rate (both estimates track q_t, and using the sender's delayed rate
                    # there closes a delayed loop through (5) that diverged in our runs). Without
                    # this a delay tau biases every estimate by about
                    # deg_i |q_t-dot| tau / lambda_min(H).
                    age = network.age * dt
                    own_rate = estimate_rate[:, topology.directed.receiver]
                    received = {"estimate": held["estimate"] + age[..., None] * own_rate,
                                "estimate_rate": held["estimate_rate"]}
                    neighbours = controller.Neighbours(
                        topology.directed, held["bearing"] + age * held["bearing_rate"],
                        held["bearing_rate"])
                mode = ("distributed" if network is not None or topology.estimator is None
                        else "solved" if imp.target_noise else "exact")
                if mode != "exact" and measured_target is None:
                    measured_target = np.broadcast_to(target, (batch, n, 2))
                if mode == "distributed":
                    if received is None:  # ideal links, but a part of the graph is unlinked
                        received = {"estimate": estimate[:, topology.directed.sender],
                                    "estimate_rate": estimate_rate[:, topology.directed.sender]}
                    rate_now = distributed_derivative(
                        topology.directed, topology.links, problem.estimator_gain, estimate,
                        received["estimate"], received["estimate_rate"], measured_target,
                        target_velocity)
                elif mode == "solved":
                    rate_now = topology.estimator.derivative(estimate, measured_target,
                                                             target_velocity)
                elif method == "estimator":
                    rate_now, exact_acceleration = topology.estimator.exact_rates(
                        estimate, target, target_velocity, target_acceleration)
                else:
                    rate_now = None

                if method == "tracking-differentiator":
                    td_next, td_rate_next, acceleration = td_step(
                        td_position, td_rate, estimate, problem.differentiator_speed, dt)
                    velocity = td_rate
                elif method == "estimator":
                    velocity = rate_now
                    if mode == "distributed":
                        acceleration = (rate_now - estimate_rate) / dt if k else 0 * rate_now
                    elif mode == "exact":
                        acceleration = exact_acceleration
                    else:
                        acceleration = topology.estimator.second_derivative(
                            estimate, measured_target, target_velocity, target_acceleration)
                else:
                    velocity = np.broadcast_to(target_velocity, estimate.shape)
                    acceleration = np.broadcast_to(target_acceleration, estimate.shape)

                # cos and sin of the headings, for the law and the robots' step alike (when
                # the law sees the true poses).
                direction = unicycle.heading(pose)
                cmd = controller.commands(measured_pose, estimate, velocity, acceleration,
                                          topology.formation, gains, neighbours,
                                          direction if measured_pose is pose else None,
                                          offsets)
                check_finite(problem, t, pose, estimate, cmd, active)
                v, w = cmd.v, cmd.w
                if not all_active:
                    v, w = np.where(active, v, 0.0), np.where(active, w, 0.0)
                np.maximum(peak_speed, np.abs(v), out=peak_speed)
                np.maximum(peak_turn, np.abs(w), out=peak_turn)
                saturated = None
                if limited:
                    saturated = (np.abs(v) > imp.v_max) | (np.abs(w) > imp.w_max)
                    v = np.clip(v, -imp.v_max, imp.v_max)
                    w = np.clip(w, -imp.w_max, imp.w_max)
                    saturated_steps += saturated
                    new = saturated & ~first_saturation  # each member's own first
                    for b, i in zip(*np.nonzero(new), strict=True):
                        run.event(t, run.saturation_note(i, cmd.v[b, i], cmd.w[b, i]),
                                  member=int(b))
                    first_saturation |= new
                run.measure(k, pose)
                if k % problem.log_every == 0 or k == steps:
                    min_gap, min_pair = run.window()
                    if on_frame is not None:
                        on_frame(Frame(k, t, pose, v, w, estimate, np.asarray(velocity),
                                       target, target_velocity, active.copy(), saturated,
                                       topology.delta.copy(), topology.edge_active.copy(),
                                       min_gap, min_pair))
                if on_progress is not None and (k % report_every == 0 or k == steps):
                    on_progress(k)
                if k == steps:
                    break
                pose = unicycle.step(pose, v, w, dt, direction)
                if mode == "exact":
                    new_estimate = topology.estimator.advance(estimate, target, target_next, dt)
                else:
                    new_estimate = estimate + dt * rate_now
                if not all_active:
                    frozen = ~active
                    new_estimate[:, frozen] = estimate[:, frozen]
                if rate_now is not None:
                    estimate_rate = np.where(active[None, :, None], rate_now, 0.0)
                bearing_rate_sent = cmd.bearing_rate
                if method == "tracking-differentiator":
                    td_position, td_rate = td_next, td_rate_next
                estimate = new_estimate
        except (NonFiniteError, TargetError) as exc:
            return run.failed(k, exc)
        except KeyboardInterrupt:
            return run.interrupted(k)

    return run.result(steps)
