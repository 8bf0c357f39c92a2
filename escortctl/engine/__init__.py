"""The fixed-step simulation: plant, estimator, differentiator and controller wired together.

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
6. a frame for the log every ``log_every`` steps (through a callback: no I/O here);
7. the robots drive exact arcs under the held commands (:mod:`escortctl.method.unicycle`); the
   estimates advance (below); the differentiator takes its step.

The estimator advances in one of three ways (:mod:`escortctl.method.estimator`):

- ``exact``: ideal links and sensing: the exact solution of (5) over the step;
- ``solved``: ideal links, noisy target measurements: (5) solved for the derivative, Euler step;
- ``distributed``: links that lose or delay messages, or a part of the graph with no robot
  linked to the target: every robot evaluates its row of (5) with the values it last received,
  Euler step. This is what a real team runs; the solve is the ideal it approximates.

State arrays carry a leading batch axis B (1 for one run): poses ``(B, n, 3)``, estimates and
differentiator states ``(B, n, 2)``. Time is k * dt, never accumulated; all randomness comes
from one generator seeded by ``disturbances.seed``, so runs are reproducible bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from escortctl.method import controller, differentiator, graph, unicycle
from escortctl.method.estimator import Estimator, distributed_derivative
from escortctl.method.network import DirectedLinks, Network
from escortctl.problem import Problem

#: Target samples are computed this many steps at a time.
BLOCK = 4096


@dataclass(frozen=True)
class Frame:
    """What the log records at one instant (arrays keep the batch axis)."""

    step: int
    t: float
    pose: np.ndarray  # (B, n, 3), true
    v: np.ndarray  # (B, n), applied
    w: np.ndarray  # (B, n), applied
    estimate: np.ndarray  # (B, n, 2): q_it
    velocity_estimate: np.ndarray  # (B, n, 2): the target velocity the controller used
    target: np.ndarray  # (2,): q_t
    target_velocity: np.ndarray  # (2,)
    active: np.ndarray | None = None  # (n,): robots that have not failed
    saturated: np.ndarray | None = None  # (B, n): command clipped at this step
    delta: np.ndarray | None = None  # (m,): the spacings in force
    edge_active: np.ndarray | None = None  # (m,): edges not cut by a failure


@dataclass(frozen=True)
class Event:
    """Something that happened during a run, for the log's ``/escort/events`` and summary."""

    t: float
    level: str  # info | warning | error
    message: str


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
    peak_speed: np.ndarray  # (B, n): max |v_i| asked for by (23), over every step
    peak_turn_rate: np.ndarray  # (B, n): max |w_i| asked for by (28), over every step
    status: str = "completed"  # completed | failed (non-finite state) | interrupted (Ctrl-C)
    reason: str = ""
    saturated_steps: np.ndarray | None = None  # (B, n): steps with a clipped command
    events: list[Event] = field(default_factory=list)


class _BatchRandom:
    """Independent generators for the members of a batch, spawned from one seed, or one seed
    per member (a member with seed s then draws exactly what a run alone with seed s draws)."""

    def __init__(self, seed: int, batch: int, seeds: Sequence[int] | None = None) -> None:
        if seeds is not None:
            self.generators = [np.random.default_rng(np.random.SeedSequence(s).spawn(1)[0])
                               for s in seeds]
        else:
            self.generators = [np.random.default_rng(s)
                               for s in np.random.SeedSequence(seed).spawn(batch)]

    def normal(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.stack([g.standard_normal(shape) for g in self.generators])

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.stack([g.random(shape) for g in self.generators])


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


class _Topology:
    """The graph in force: edge weights and spacings after failures, and what follows."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.active = np.ones(problem.n, dtype=bool)
        self.weights = problem.edges.w.copy()
        self.links = problem.links.copy()
        self.delta = problem.delta.copy()
        self.rebuild()

    @property
    def edge_active(self) -> np.ndarray:
        return self.weights > 0

    def rebuild(self) -> None:
        p = self.problem
        edges = graph.EdgeList(p.n, p.edges.i, p.edges.j, self.weights)
        self.formation = controller.formation(edges, self.delta)
        self.directed = DirectedLinks.of(edges, self.delta)
        labels = graph.components(graph.EdgeList(
            p.n, p.edges.i[self.edge_active], p.edges.j[self.edge_active],
            self.weights[self.edge_active]))
        self.groups = [np.flatnonzero((labels == c) & self.active)
                       for c in np.unique(labels[self.active])]
        self.unlinked = [g for g in self.groups if not (self.links[g] > 0).any()]
        self.estimator = (None if self.unlinked else
                          Estimator.build(edges, self.links, p.estimator_gain, ~self.active))

    def fail(self, robot: int) -> list[str]:
        """Cut ``robot`` out; return what to report."""
        p = self.problem
        ids = p.ids
        self.active[robot] = False
        touching = (p.edges.i == robot) | (p.edges.j == robot)
        self.weights[touching] = 0.0
        self.links[robot] = 0.0
        notes = [f"robot {ids[robot]} failed: it stops, and its links are cut"]
        survivors = np.flatnonzero(self.active)
        if p.even_spacing:
            slots = np.zeros(p.n)
            slots[survivors] = graph.even_slots(survivors.size)
            self.delta = np.where(self.edge_active, slots[p.edges.i] - slots[p.edges.j],
                                  self.delta)
            if survivors.size > 1:
                notes.append(f"the {survivors.size} survivors re-space evenly, in their order "
                             f"around the circle ({360 / survivors.size:.4g} degrees apart)")
        self.rebuild()
        if len(self.groups) > 1:
            parts = " | ".join("{" + ", ".join(ids[k] for k in g) + "}" for g in self.groups)
            notes.append(f"warning: the graph of survivors is disconnected: {parts}")
        for g in self.unlinked:
            notes.append("warning: no robot of {" + ", ".join(ids[k] for k in g) + "} is linked "
                         "to the target; their estimates no longer converge")
        return notes


#: The engines :func:`simulate` can use: ``auto`` takes the compiled kernel when numba is
#: installed and the scenario is one it covers, else numpy (the reference).
ENGINES = ("auto", "numpy", "compiled")


class EngineUnavailableError(RuntimeError):
    """The compiled engine was asked for but cannot run this scenario here."""


def compiled_engine_gap(problem: Problem) -> str:
    """Why the compiled kernel cannot run ``problem`` ('' when it can)."""
    imp = problem.imperfections
    if imp.lossy_links:
        return "links that lose or delay messages need the numpy engine"
    if imp.target_noise:
        return "noisy target measurements need the numpy engine (a solve of (5) per step)"
    if imp.failures:
        topology = _Topology(problem)
        for robot, _ in imp.failures:
            topology.fail(robot)
            if topology.estimator is None:
                return ("after a failure part of the team has no link to the target; "
                        "that needs the numpy engine")
    try:
        import numba  # noqa: F401
    except ImportError:
        return "numba is not installed (pip install 'escortctl[fast]')"
    return ""


def choose_engine(problem: Problem, engine: str = "auto") -> str:
    """``numpy`` or ``compiled`` for ``engine`` (one of :data:`ENGINES`)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if engine == "numpy":
        return "numpy"
    gap = compiled_engine_gap(problem)
    if not gap:
        return "compiled"
    if engine == "compiled":
        raise EngineUnavailableError(f"the compiled engine cannot run this scenario: {gap}")
    return "numpy"


def simulate(problem: Problem, initial_pose: np.ndarray | None = None, *,
             on_frame: Callable[[Frame], None] | None = None,
             on_progress: Callable[[int], None] | None = None,
             on_event: Callable[[Event], None] | None = None,
             engine: str = "auto", seeds: Sequence[int] | None = None) -> Result:
    """Run ``problem`` from ``initial_pose`` ``(B, n, 3)`` (default: the scenario's, B = 1).

    ``on_frame`` receives every logged :class:`Frame`, ``on_event`` every :class:`Event`, and
    ``on_progress`` the number of steps done, about 200 times a run. A NaN or inf ends the run
    with status ``failed`` and a reason naming the robot, quantity and time; Ctrl-C ends it
    with status ``interrupted``. Either way the result covers the steps simulated so far.
    ``engine`` picks the numpy reference or the compiled kernel (:func:`choose_engine`); both
    give the same run up to rounding. ``seeds`` gives every batch member its own
    ``disturbances.seed`` (default: members spawned from the scenario's seed).
    """
    pose = np.array(initial_state(problem) if initial_pose is None else initial_pose, dtype=float)
    if pose.ndim != 3 or pose.shape[1:] != (problem.n, 3):
        raise ValueError(f"initial_pose must have shape (B, {problem.n}, 3), not {pose.shape}")
    if seeds is not None and len(seeds) != pose.shape[0]:
        raise ValueError(f"{len(seeds)} seeds for a batch of {pose.shape[0]}")
    if choose_engine(problem, engine) == "compiled":
        return _simulate_compiled(problem, pose, on_frame, on_progress, on_event, seeds)
    batch, n = pose.shape[:2]
    imp = problem.imperfections
    # One generator per batch member, so member b is the run it would be on its own.
    rng = _BatchRandom(imp.seed, batch, seeds)
    topology = _Topology(problem)
    gains = problem.gains
    estimate = np.broadcast_to(problem.initial_estimate, (batch, n, 2)).copy()
    estimate_rate = np.zeros_like(estimate)  # q_it-dot of the last step (distributed form)
    td_position = estimate.copy()
    td_rate = np.zeros_like(estimate)
    td_step = (differentiator.step_fhan if problem.differentiator_form == "fhan"
               else differentiator.step_sign)
    method = problem.velocity_method
    dt, steps = problem.dt, problem.steps
    samples = _TargetSamples(problem)
    peak_speed = np.zeros((batch, n))
    peak_turn = np.zeros((batch, n))
    saturated_steps = np.zeros((batch, n), dtype=np.int64)
    first_saturation = np.zeros(n, dtype=bool)
    report_every = max(1, steps // 200)
    failures = list(imp.failures)
    outcome = _Outcome(on_event)
    event = outcome.event
    bearing_rate_sent = np.zeros((batch, n))
    network = (Network(topology.directed, imp.delay_steps, imp.packet_loss, rng, {
        "estimate": estimate, "estimate_rate": estimate_rate,
        "bearing": controller.bearing(pose, estimate), "bearing_rate": bearing_rate_sent})
        if imp.lossy_links else None)

    def result(k: int, status: str = "completed", reason: str = "") -> Result:
        return Result(k, peak_speed, peak_turn, status, reason, saturated_steps,
                      outcome.events)

    k = 0
    # Non-finite values are detected and reported below, so numpy need not warn about them.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        try:
            for k in range(steps + 1):
                t = k * dt
                while failures and failures[0][1] <= k:
                    robot, _ = failures.pop(0)
                    for note in topology.fail(robot):
                        event(t, note)
                    if network is not None:
                        network.links = topology.directed
                active = topology.active
                target, target_velocity, target_acceleration, target_next = samples.at(k)

                measured_pose = pose
                if imp.position_noise or imp.heading_noise:
                    noise = rng.normal((n, 3)) * np.array(
                        [imp.position_noise, imp.position_noise, imp.heading_noise])
                    measured_pose = pose + noise
                measured_target = np.broadcast_to(target, (batch, n, 2))
                if imp.target_noise:
                    measured_target = target + imp.target_noise * rng.normal((n, 2))

                neighbours = received = None
                if network is not None:
                    held = network.exchange(k, {
                        "estimate": estimate, "estimate_rate": estimate_rate,
                        "bearing": controller.bearing(measured_pose, estimate),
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

                cmd = controller.commands(measured_pose, estimate, velocity, acceleration,
                                          topology.formation, gains, neighbours)
                _check_finite(problem, t, pose, estimate, cmd, active)
                v = np.where(active, cmd.v, 0.0)
                w = np.where(active, cmd.w, 0.0)
                np.maximum(peak_speed, np.abs(v), out=peak_speed)
                np.maximum(peak_turn, np.abs(w), out=peak_turn)
                saturated = None
                if np.isfinite(imp.v_max) or np.isfinite(imp.w_max):
                    saturated = (np.abs(v) > imp.v_max) | (np.abs(w) > imp.w_max)
                    v = np.clip(v, -imp.v_max, imp.v_max)
                    w = np.clip(w, -imp.w_max, imp.w_max)
                    saturated_steps += saturated
                    new = saturated.any(axis=0) & ~first_saturation
                    for i in np.flatnonzero(new):
                        event(t, _saturation_note(problem, i, cmd.v[0, i], cmd.w[0, i]))
                    first_saturation |= new
                if on_frame is not None and (k % problem.log_every == 0 or k == steps):
                    on_frame(Frame(k, t, pose, v, w, estimate, np.asarray(velocity), target,
                                   target_velocity, active.copy(), saturated,
                                   topology.delta.copy(), topology.edge_active.copy()))
                if on_progress is not None and (k % report_every == 0 or k == steps):
                    on_progress(k)
                if k == steps:
                    break
                pose = unicycle.step(pose, v, w, dt)
                if mode == "exact":
                    new_estimate = topology.estimator.advance(estimate, target, target_next, dt)
                else:
                    new_estimate = estimate + dt * rate_now
                frozen = ~active
                if frozen.any():
                    new_estimate[:, frozen] = estimate[:, frozen]
                if rate_now is not None:
                    estimate_rate = np.where(active[None, :, None], rate_now, 0.0)
                bearing_rate_sent = cmd.bearing_rate
                if method == "tracking-differentiator":
                    td_position, td_rate = td_next, td_rate_next
                estimate = new_estimate
        except NonFiniteError as exc:
            event(k * dt, f"warning: {exc}")
            return result(k, "failed", str(exc))
        except KeyboardInterrupt:
            return result(k, "interrupted", "interrupted by the user (SIGINT)")

    return result(steps)


class _Outcome:
    """Events and the end of a run, shared by both engines."""

    def __init__(self, on_event: Callable[[Event], None] | None) -> None:
        self.events: list[Event] = []
        self.on_event = on_event

    def event(self, t: float, message: str) -> None:
        level = "warning" if message.startswith("warning: ") else "info"
        item = Event(t, level, message.removeprefix("warning: "))
        self.events.append(item)
        if self.on_event is not None:
            self.on_event(item)


def _saturation_note(problem: Problem, robot: int, v: float, w: float) -> str:
    imp = problem.imperfections
    return (f"robot {problem.ids[robot]} saturates for the first time "
            f"(asked for v = {v:.3g} m/s, w = {w:.3g} rad/s; "
            f"limits {imp.v_max:g}, {imp.w_max:g})")


#: Teams of at least this many robots run the kernel's loops on every core.
PARALLEL_FROM = 512
#: The fewest steps the compiled engine runs between two returns to Python (unless a failure,
#: a block of target samples or the end comes first).
STRETCH = 500


def _simulate_compiled(problem: Problem, pose: np.ndarray,
                       on_frame: Callable[[Frame], None] | None,
                       on_progress: Callable[[int], None] | None,
                       on_event: Callable[[Event], None] | None,
                       seeds: Sequence[int] | None) -> Result:
    """:func:`simulate` with the loop over steps in :mod:`escortctl.engine.kernel`.

    Python runs the kernel a stretch of steps at a time: up to the next failure, progress
    report or block of target samples. Everything else happens between stretches, in the
    same order as in the numpy engine: failures before their step, saturation events before
    the frame of their step, frames in order.
    """
    from escortctl.engine import kernel

    batch, n = pose.shape[:2]
    imp = problem.imperfections
    rng = _BatchRandom(imp.seed, batch, seeds)
    topology = _Topology(problem)
    outcome = _Outcome(on_event)
    estimate = np.broadcast_to(problem.initial_estimate, (batch, n, 2)).copy()
    td_position = estimate.copy()
    td_rate = np.zeros_like(estimate)
    dt, steps, log_every = problem.dt, problem.steps, problem.log_every
    samples = _TargetSamples(problem)
    peak_speed = np.zeros((batch, n))
    peak_turn = np.zeros((batch, n))
    saturated_steps = np.zeros((batch, n), dtype=np.int64)
    first_saturation = np.full(n, -1, dtype=np.int64)
    saturation_v, saturation_w = np.zeros(n), np.zeros(n)
    limited = bool(np.isfinite(imp.v_max) or np.isfinite(imp.w_max))
    noisy_pose = bool(imp.position_noise or imp.heading_noise)
    noise_scale = np.array([imp.position_noise, imp.position_noise, imp.heading_noise])
    # Progress is reported between stretches; each call costs tens of microseconds, so a
    # stretch is at least STRETCH steps.
    report_every = max(STRETCH, steps // 200)
    failures = list(imp.failures)
    # As in Estimator.advance, so both engines use the very same number.
    decay = float(np.exp(-problem.estimator_gain * dt))
    method = kernel.METHODS[problem.velocity_method]
    h_kind = kernel.H_KINDS[problem.gains.h_kind]
    td_form = kernel.TD_FORMS[problem.differentiator_form]
    # The loops run in parallel over robots, so large teams use every core; a batch of small
    # teams runs on one (a sweep spreads batches over processes instead).
    chunk = kernel.chunk_parallel if n >= PARALLEL_FROM else kernel.chunk_serial

    def wiring() -> tuple[np.ndarray, ...]:
        shape = topology.formation
        d = shape.incidence
        return (shape.i.astype(np.int64), shape.j.astype(np.int64),
                shape.delta.astype(float), d.row_start.astype(np.int64),
                d.column.astype(np.int64), d.value.astype(float), topology.active.copy(),
                topology.estimator.ones_response.astype(float))

    wires = wiring()
    params = (steps, dt, float(problem.gains.radius), float(problem.gains.angular_velocity),
              float(problem.gains.k1), float(problem.gains.k2), float(problem.gains.k3), h_kind,
              float(problem.gains.h_gain), decay, float(problem.estimator_gain), method, td_form,
              float(problem.differentiator_speed), limited, float(imp.v_max), float(imp.w_max),
              log_every)
    totals = (peak_speed, peak_turn, saturated_steps, first_saturation, saturation_v,
              saturation_w)
    k = 0
    try:
        while k <= steps:
            if failures and failures[0][1] <= k:
                while failures and failures[0][1] <= k:
                    robot, _ = failures.pop(0)
                    for note in topology.fail(robot):
                        outcome.event(k * dt, note)
                wires = wiring()
            samples.at(k)
            next_report = -(-k // report_every) * report_every
            end = min(steps + 1, samples.start + BLOCK, max(next_report, k) + 1,
                      failures[0][1] if failures else steps + 1)
            frame_steps = [s for s in range(k, end) if s % log_every == 0 or s == steps]
            f = len(frame_steps)
            frames = (np.empty((f, batch, n, 3)), np.empty((f, batch, n)),
                      np.empty((f, batch, n)), np.empty((f, batch, n, 2)),
                      np.empty((f, batch, n, 2)), np.zeros((f, batch, n), dtype=bool))
            noise = np.zeros((0, batch, n, 3))
            if noisy_pose:
                noise = np.ascontiguousarray(
                    np.moveaxis(rng.normal((end - k, n, 3)), 1, 0) * noise_scale)
            before = first_saturation.copy()
            reached = chunk(
                k, end, (pose, estimate, td_position, td_rate, noise),
                (samples.position, samples.velocity, samples.acceleration, samples.start),
                wires, params, totals, frames)
            news = sorted((int(first_saturation[i]), i)
                          for i in np.flatnonzero((before < 0) & (first_saturation >= 0)))
            for index, s in enumerate(frame_steps):
                if s >= reached:
                    break
                while news and news[0][0] <= s:
                    _, i = news.pop(0)
                    outcome.event(s * dt, _saturation_note(problem, i, saturation_v[i],
                                                           saturation_w[i]))
                if on_frame is not None:
                    o = s - samples.start
                    on_frame(Frame(s, s * dt, frames[0][index], frames[1][index],
                                   frames[2][index], frames[3][index], frames[4][index],
                                   samples.position[o], samples.velocity[o],
                                   topology.active.copy(), frames[5][index] if limited else None,
                                   topology.delta.copy(), topology.edge_active.copy()))
            for s, i in news:
                if s < reached:
                    outcome.event(s * dt, _saturation_note(problem, i, saturation_v[i],
                                                           saturation_w[i]))
            if reached < end:
                measured = pose + noise[reached - k] if noisy_pose else pose
                _diagnose(problem, reached, measured, pose, estimate, td_position, td_rate,
                          samples, topology)
            k = end
            if on_progress is not None and ((k - 1) % report_every == 0 or k > steps):
                on_progress(k - 1)
    except NonFiniteError as exc:
        outcome.event(exc.t, f"warning: {exc}")
        return Result(round(exc.t / dt), peak_speed, peak_turn, "failed", str(exc),
                      saturated_steps, outcome.events)
    except KeyboardInterrupt:
        return Result(k, peak_speed, peak_turn, "interrupted",
                      "interrupted by the user (SIGINT)", saturated_steps, outcome.events)
    return Result(steps, peak_speed, peak_turn, "completed", "", saturated_steps,
                  outcome.events)


def _diagnose(problem: Problem, k: int, measured_pose: np.ndarray, pose: np.ndarray,
              estimate: np.ndarray, td_position: np.ndarray, td_rate: np.ndarray,
              samples: _TargetSamples, topology: _Topology) -> None:
    """Raise the :class:`NonFiniteError` the numpy engine would raise at step ``k``."""
    target, velocity, acceleration, _ = samples.at(k)
    if problem.velocity_method == "tracking-differentiator":
        step = (differentiator.step_fhan if problem.differentiator_form == "fhan"
                else differentiator.step_sign)
        _, _, estimate_acceleration = step(td_position, td_rate, estimate,
                                           problem.differentiator_speed, problem.dt)
        estimate_velocity = td_rate
    elif problem.velocity_method == "estimator":
        estimate_velocity, estimate_acceleration = topology.estimator.exact_rates(
            estimate, target, velocity, acceleration)
    else:
        estimate_velocity = np.broadcast_to(velocity, estimate.shape)
        estimate_acceleration = np.broadcast_to(acceleration, estimate.shape)
    gains = problem.gains
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cmd = controller.commands(measured_pose, estimate, estimate_velocity,
                                  estimate_acceleration, topology.formation, gains)
        _check_finite(problem, k * problem.dt, pose, estimate, cmd, topology.active)
    raise NonFiniteError("?", "state", k * problem.dt)


def _check_finite(problem: Problem, t: float, pose: np.ndarray, estimate: np.ndarray,
                  cmd: controller.Commands, active: np.ndarray) -> None:
    v, w = cmd.v[:, active], cmd.w[:, active]
    if np.isfinite(v).all() and np.isfinite(w).all() and np.isfinite(pose).all():
        return
    # Report the first cause: a bad pose or estimate, then the robot's own bearing rate (which
    # its neighbours' w inherit through e-dot), then the commands.
    for name, values in (("x", pose[..., 0]), ("y", pose[..., 1]), ("heading", pose[..., 2]),
                         ("target estimate", estimate[..., 0] + estimate[..., 1]),
                         ("linear velocity v", cmd.v), ("bearing rate phi-dot", cmd.bearing_rate),
                         ("angular velocity w", cmd.w)):
        bad = np.argwhere(~np.isfinite(values) & active)
        if bad.size:
            b, i = bad[0]
            hint = (" (the robot is exactly on its estimate of the target, r = 0)"
                    if cmd.radius[b, i] == 0 else "")
            raise NonFiniteError(problem.ids[i], name + hint, t, int(b))
    raise NonFiniteError("?", "state", t)
