"""What both drivers share: the run's data types, its set-up and its end.

:class:`Run` is built once per :func:`escortctl.engine.simulate` call, whichever engine then
steps it: the batch randomness, the initial estimates and differentiator states, the target
samples, the graph in force (:class:`Topology`), the failures still to come, the running peaks,
the events, and the :class:`Result` at the end. The numpy loop
(:mod:`~escortctl.engine.reference`) and the compiled driver
(:mod:`~escortctl.engine.compiled`) only step it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from escortctl.engine import bodies
from escortctl.method import controller, differentiator, graph, unicycle
from escortctl.method.estimator import Estimator
from escortctl.method.network import DirectedLinks
from escortctl.problem import Problem, counted

#: Target samples are computed this many steps at a time.
BLOCK = 4096
#: The most steps of a team of points measured at once by the numpy engine (Run.measure).
STRETCH = 64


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
    # The smallest gap |q_i - q_j| - r_i - r_j (m) over every step since the previous frame,
    # this one included, and its pair (i, j), i < j: a pass-by between frames still shows.
    min_gap: np.ndarray | None = None  # (B,): +inf for fewer than two robots
    min_gap_pair: np.ndarray | None = None  # (B, 2): -1 for fewer than two robots

    def copy(self, members: int = 1) -> Frame:
        """The first ``members`` batch members of this frame, copied: the engine reuses its
        arrays for the next frame."""
        def rows(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else np.array(values[:members])

        def whole(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else np.array(values)

        return replace(
            self, pose=rows(self.pose), v=rows(self.v), w=rows(self.w),
            estimate=rows(self.estimate), velocity_estimate=rows(self.velocity_estimate),
            target=whole(self.target), target_velocity=whole(self.target_velocity),
            active=whole(self.active), saturated=rows(self.saturated),
            delta=whole(self.delta), edge_active=whole(self.edge_active),
            min_gap=rows(self.min_gap), min_gap_pair=rows(self.min_gap_pair))


@dataclass(frozen=True)
class Event:
    """Something that happened during a run, for the log's ``/escort/events`` and summary."""

    t: float
    level: str  # info | warning | error
    message: str
    #: A collision's pair (robot indices, i < j) and the midpoint of their centres (m).
    pair: tuple[int, int] | None = None
    where: tuple[float, float] | None = None
    #: The batch member it happened to (a collision, a saturation, a non-finite state); None
    #: for what happens to every member alike (a robot's failure, the graph it cuts).
    member: int | None = None


class NonFiniteError(RuntimeError):
    """A NaN or inf appeared; names the robot, the quantity and the time."""

    def __init__(self, robot: str, quantity: str, t: float, batch: int = 0) -> None:
        where = f" (batch member {batch})" if batch else ""
        super().__init__(f"non-finite {quantity} of robot {robot} at t = {t:.6g} s{where}")
        self.robot, self.quantity, self.t, self.batch = robot, quantity, t, batch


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
    # Separation over every step (escortctl.method.separation; +inf, -1 and nan without a
    # pair): the smallest gap |q_i - q_j| - r_i - r_j (m), its pair (i, j), i < j, the first
    # time (s) it was reached, each robot's smallest nearest-neighbour gap (m), and how many
    # times a pair came into contact (gap < 0).
    min_gap: np.ndarray | None = None  # (B,)
    min_gap_pair: np.ndarray | None = None  # (B, 2)
    min_gap_time: np.ndarray | None = None  # (B,)
    closest_approach: np.ndarray | None = None  # (B, n)
    contacts: np.ndarray | None = None  # (B,)
    #: s spent compiling the engine before the first step (a first run on a machine), so that
    #: a steps/s figure can count the simulation alone.
    compile_time: float = 0.0


def initial_state(problem: Problem, batch: int = 1) -> np.ndarray:
    """The scenario's initial poses, repeated over a batch: ``(B, n, 3)``."""
    return np.repeat(problem.initial_pose[None], batch, axis=0)


class BatchRandom:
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
        if len(self.generators) == 1:  # (a run alone: np.stack's checks cost more than it)
            return self.generators[0].standard_normal(shape)[None]
        return np.stack([g.standard_normal(shape) for g in self.generators])

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        if len(self.generators) == 1:
            return self.generators[0].random(shape)[None]
        return np.stack([g.random(shape) for g in self.generators])


class TargetSamples:
    """The target's position, velocity and acceleration at steps, computed a block at a time:
    ``position[k - start]`` is q_t at step k, for ``start <= k <= start + BLOCK``."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.start = -(2 * BLOCK)
        self.position = self.velocity = self.acceleration = np.zeros((0, 2))
        #: The first step that cannot be taken (it would use a bad sample), and why.
        self.stop: int | None = None
        self.why = ""

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """q_t, its velocity and acceleration at step k, and q_t at step k + 1; raise
        :class:`TargetError` at the first step that would use a bad sample."""
        if not (self.start <= k < self.start + BLOCK):
            self.start = k
            t = (k + np.arange(BLOCK + 1)) * self.problem.dt
            motion = self.problem.target
            self.position = motion.position(t)
            self.velocity = motion.velocity(t)
            self.acceleration = motion.acceleration(t)
            self._inspect()
        if self.stop is not None and k >= self.stop:
            raise TargetError(self.why, (self.stop + 1) * self.problem.dt)
        o = k - self.start
        return self.position[o], self.velocity[o], self.acceleration[o], self.position[o + 1]


    def _inspect(self) -> None:
        """Find the block's first bad sample: not finite, or a jump.

        Validation finds poles and domain edges from the trajectory's form; this is the
        engine's own guard. A jump is a step whose displacement opposes the velocity at both
        of its ends: a smooth motion cannot do that (where its velocity turns, one end agrees),
        but crossing a pole such as 1/(t - c) between two samples does.
        """
        bad = ~(np.isfinite(self.position).all(axis=1) & np.isfinite(self.velocity).all(axis=1)
                & np.isfinite(self.acceleration).all(axis=1))
        with np.errstate(invalid="ignore"):  # (inf - inf: a bad sample, found above)
            step = np.diff(self.position, axis=0)
            against = ((np.einsum("ij,ij->i", step, self.velocity[:-1]) < 0)
                       & (np.einsum("ij,ij->i", step, self.velocity[1:]) < 0))
        jumps = np.flatnonzero(against & ~bad[:-1] & ~bad[1:]) + 1
        first_bad = int(np.argmax(bad)) if bad.any() else None
        first_jump = int(jumps[0]) if jumps.size else None
        found = min((o for o in (first_bad, first_jump) if o is not None), default=None)
        if found is None or (self.stop is not None and self.stop <= self.start + found - 1):
            return
        # Step start + found - 1 would use sample ``found`` as its next target position.
        self.stop = self.start + found - 1
        if found == first_bad:
            self.why = "the target's position, velocity or acceleration is not finite"
        else:
            a, b = self.position[found - 1], self.position[found]
            self.why = (f"the target jumps from ({a[0]:.4g}, {a[1]:.4g}) to ({b[0]:.4g}, "
                        f"{b[1]:.4g}) m in one step, against its own velocity: a pole or "
                        "a discontinuity of its trajectory")


class TargetError(RuntimeError):
    """The target's motion cannot be followed at time ``t``: the run fails there."""

    def __init__(self, why: str, t: float) -> None:
        super().__init__(f"{why}, at t = {t:.6g} s")
        self.t = t


class Topology:
    """The graph in force: edge weights, target links and spacings after failures, and what
    follows from them, each built when first asked for after a change (so a check that only
    needs the groups, such as the compiled engine's, never builds an estimator)."""

    _DERIVED = ("in_force", "groups", "unlinked", "formation", "directed", "estimator")

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.active = np.ones(problem.n, dtype=bool)
        self.weights = problem.edges.w.copy()
        self.links = problem.links.copy()
        self.delta = problem.delta.copy()

    @property
    def edge_active(self) -> np.ndarray:
        return self.weights > 0

    @property
    def _edges(self) -> graph.EdgeList:
        p = self.problem
        return graph.EdgeList(p.n, p.edges.i, p.edges.j, self.weights)

    @cached_property
    def in_force(self) -> graph.EdgeList:
        """The edges not cut, alone."""
        p, on = self.problem, self.edge_active
        return graph.EdgeList(p.n, p.edges.i[on], p.edges.j[on], self.weights[on])

    @cached_property
    def groups(self) -> list[np.ndarray]:
        """The connected parts of the surviving team, each as its robots' indices."""
        labels = graph.components(self.in_force)
        return [np.flatnonzero((labels == c) & self.active)
                for c in np.unique(labels[self.active])]

    @cached_property
    def unlinked(self) -> list[np.ndarray]:
        """The parts with no robot linked to the target."""
        return [g for g in self.groups if not (self.links[g] > 0).any()]

    @cached_property
    def formation(self) -> controller.Formation:
        return controller.formation(self._edges, self.delta)

    @cached_property
    def directed(self) -> DirectedLinks:
        return DirectedLinks.of(self._edges, self.delta)

    @cached_property
    def estimator(self) -> Estimator | None:
        """The estimator (5) of the graph in force; None when a part has no link to the target
        (then H is singular and every robot runs its row of (5) instead)."""
        if self.unlinked:
            return None
        return Estimator.build(self._edges, self.links, self.problem.estimator_gain,
                               ~self.active)

    def slots(self, lifted: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        """The slots of lifted bearings ``(B, n)`` on the edges in force, the roots keeping
        their ``previous`` ones (:func:`escortctl.method.bearings.slots`;
        ``control.bearings: continuous``)."""
        from escortctl.method import bearings

        return bearings.slots(lifted, self.in_force, self.delta[self.edge_active], previous)

    def cut(self, robot: int) -> None:
        """Cut ``robot`` out: it stops, its edges and its target link are cut, and with
        ``spacing: even`` the survivors re-space evenly in their list order."""
        p = self.problem
        self.active[robot] = False
        self.weights[(p.edges.i == robot) | (p.edges.j == robot)] = 0.0
        self.links[robot] = 0.0
        if p.even_spacing:
            survivors = np.flatnonzero(self.active)
            slots = np.zeros(p.n)
            slots[survivors] = graph.even_slots(survivors.size)
            self.delta = np.where(self.edge_active, slots[p.edges.i] - slots[p.edges.j],
                                  self.delta)
        for name in self._DERIVED:
            self.__dict__.pop(name, None)

    def fail(self, robot: int) -> list[str]:
        """:meth:`cut` ``robot`` out; return what to report."""
        ids = self.problem.ids
        self.cut(robot)
        notes = [f"robot {ids[robot]} failed: it stops, and its links are cut"]
        survivors = int(self.active.sum())
        if self.problem.even_spacing and survivors > 1:
            notes.append(f"the {survivors} survivors re-space evenly, in their order "
                         f"around the circle ({360 / survivors:.4g} degrees apart)")
        if len(self.groups) > 1:
            parts = " | ".join("{" + ", ".join(ids[k] for k in g) + "}" for g in self.groups)
            notes.append(f"warning: the graph of survivors is disconnected: {parts}")
        for g in self.unlinked:
            notes.append("warning: no robot of {" + ", ".join(ids[k] for k in g) + "} is linked "
                         "to the target; their estimates no longer converge")
        return notes


def differentiator_step(problem: Problem) -> Callable[..., tuple[np.ndarray, ...]]:
    """The tracking differentiator's step of the scenario's form (fhan or sign)."""
    return (differentiator.step_fhan if problem.differentiator_form == "fhan"
            else differentiator.step_sign)


class Run:
    """The state one :func:`~escortctl.engine.simulate` call starts from, its events, and its
    result: set up once here, stepped by either driver."""

    def __init__(self, problem: Problem, pose: np.ndarray,
                 on_event: Callable[[Event], None] | None,
                 seeds: Sequence[int] | None, variant: str | None = None) -> None:
        batch, n = pose.shape[:2]
        self.problem = problem
        self.variant = variant  # the compiled engine's (None: by the team's size)
        self.pose = pose
        # One generator per batch member, so member b is the run it would be on its own.
        self.rng = BatchRandom(problem.imperfections.seed, batch, seeds)
        self.topology = Topology(problem)
        self.samples = TargetSamples(problem)
        self.estimate = np.broadcast_to(problem.initial_estimate, (batch, n, 2)).copy()
        self.td_position = self.estimate.copy()
        self.td_rate = np.zeros_like(self.estimate)
        self.failures = list(problem.imperfections.failures)  # (robot, step), still to come
        self.peak_speed = np.zeros((batch, n))
        self.peak_turn = np.zeros((batch, n))
        self.saturated_steps = np.zeros((batch, n), dtype=np.int64)
        self.bodies = bodies.allocate(problem.body_radius, batch)
        self.pairs = bodies.pairs(problem.body_radius)  # the numpy engine's, once per run
        # A team of points is measured a stretch of steps at a time (bodies.measure_steps):
        # their positions wait here until the next frame, the end, or a full stretch.
        self.waiting = (np.empty((max(1, min(STRETCH, 2**16 // (batch * n))), batch, n, 2))
                        if n >= 2 and self.pairs is not None and not self.pairs.bodies
                        else None)
        self.waiting_from = self.waited = 0
        self.compile_time = 0.0
        self.events: list[Event] = []
        self.on_event = on_event

    def event(self, t: float, message: str, pair: tuple[int, int] | None = None,
              where: tuple[float, float] | None = None, member: int | None = None) -> None:
        """Record ``message`` (a warning when it starts with ``warning: ``) at time t, of batch
        member ``member`` (None: of every member)."""
        level = "warning" if message.startswith("warning: ") else "info"
        item = Event(t, level, message.removeprefix("warning: "), pair, where, member)
        self.events.append(item)
        if self.on_event is not None:
            self.on_event(item)

    def fail_due(self, k: int) -> bool:
        """Apply the failures due at step k (before its commands) and report them; whether
        there were any."""
        due = False
        while self.failures and self.failures[0][1] <= k:
            robot, _ = self.failures.pop(0)
            for note in self.topology.fail(robot):
                self.event(k * self.problem.dt, note)
            due = True
        return due

    def saturation_note(self, robot: int, v: float, w: float) -> str:
        """The event of a robot's first clipped command in a member (v, w as asked for)."""
        imp = self.problem.imperfections
        return (f"robot {self.problem.ids[robot]} saturates for the first time "
                f"(asked for v = {v:.3g} m/s, w = {w:.3g} rad/s; "
                f"limits {imp.v_max:g}, {imp.w_max:g})")

    def measure(self, k: int, pose: np.ndarray) -> None:
        """Measure the separation of step k (the numpy engine) and report new contacts; a
        team of points, which has none, only later (:meth:`window`, :meth:`result`)."""
        if self.waiting is not None:
            if self.waited == 0:
                self.waiting_from = k
            self.waiting[self.waited] = pose[..., :2]
            self.waited += 1
            if self.waited == len(self.waiting):
                self.measure_waiting()
            return
        seen = int(self.bodies.entered_count[0])
        bodies.measure(self.bodies, k, pose[..., :2], self.pairs)
        for entry in range(seen, min(int(self.bodies.entered_count[0]), bodies.LISTED_CONTACTS)):
            self.collision(entry)

    def measure_waiting(self) -> None:
        """Measure the steps whose positions wait (see :meth:`measure`)."""
        if self.waited and self.pairs is not None:
            bodies.measure_steps(self.bodies, self.waiting_from, self.waiting[:self.waited],
                                 self.pairs)
        self.waited = 0

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """The smallest gap since the last frame and its pair (:func:`bodies.take_window`),
        every step measured."""
        self.measure_waiting()
        return bodies.take_window(self.bodies)

    def collision(self, entry: int) -> None:
        """Report contact entry number ``entry`` of :attr:`bodies` as an event."""
        k, b, i, j = (int(x) for x in self.bodies.entered[entry])
        x, y = (float(c) for c in self.bodies.entered_where[entry])
        self.event(k * self.problem.dt, bodies.collision_note(
            self.problem.ids, self.bodies.radius, i, j, float(self.bodies.entered_gap[entry])),
            (i, j), (x, y), b)

    def result(self, steps: int, status: str = "completed", reason: str = "") -> Result:
        self.measure_waiting()
        totals = self.bodies
        unlisted = bodies.unlisted_note(totals)
        if unlisted:
            self.event(steps * self.problem.dt, unlisted)
        if status != "failed":  # (a state that is not finite has said more already)
            self.unresolved_turns(steps)
        time = np.where(totals.step >= 0, totals.step * self.problem.dt, np.nan)
        return Result(steps, self.peak_speed, self.peak_turn, status, reason,
                      self.saturated_steps, self.events, totals.minimum.copy(),
                      totals.pair.copy(), time, totals.closest.copy(), totals.contacts.copy(),
                      self.compile_time)

    def unresolved_turns(self, steps: int) -> None:
        """A warning, per member, when a robot turned more than half a turn in one step, as
        applied (its largest |w| asked for, clipped to ``actuators.w_max``, times dt): the
        exact arc of (3) is then exact for the command held over the step, but the sampled
        loop aliases (a whole turn a step looks like none, and the law, which sees the
        heading only between steps, can hold a robot so), so the run's motion there is the
        step's, not the robot's."""
        dt, w_max, ids = self.problem.dt, self.problem.imperfections.w_max, self.problem.ids
        turned = unicycle.turn_per_step(self.peak_turn, w_max, dt)
        beyond = turned > unicycle.HALF_TURN
        for b in np.flatnonzero(beyond.any(axis=1)):
            worst, over = int(np.argmax(turned[b])), int(np.count_nonzero(beyond[b]))
            others = f" (and {counted(over - 1, 'more robot')})" if over > 1 else ""
            self.event(steps * dt, f"warning: robot {ids[worst]}{others} turned up to "
                       f"{turned[b, worst]:.3g} rad in one step of {dt:g} s over the run (|w| = "
                       f"{turned[b, worst] / dt:.3g} rad/s): more than half a turn a step, "
                       "which the fixed step cannot resolve, so its motion is the step's, not "
                       f"the robot's; lower simulation.dt, or set actuators.w_max below pi / "
                       f"dt = {math.pi / dt:.3g} rad/s", member=int(b))

    def failed(self, k: int, error: NonFiniteError | TargetError) -> Result:
        """The run stopped at step k on a non-finite state."""
        self.event(k * self.problem.dt, f"warning: {error}",
                   member=error.batch if isinstance(error, NonFiniteError) else None)
        return self.result(k, "failed", str(error))

    def interrupted(self, k: int) -> Result:
        """The run stopped at step k on Ctrl-C."""
        return self.result(k, "interrupted", "interrupted by the user (SIGINT)")


def check_finite(problem: Problem, t: float, pose: np.ndarray, estimate: np.ndarray,
                 cmd: controller.Commands, active: np.ndarray) -> None:
    """Raise :class:`NonFiniteError` for the first non-finite pose, estimate or command of an
    active robot at time t."""
    v, w = cmd.v, cmd.w
    if np.count_nonzero(active) < active.size:  # (count_nonzero: far cheaper than all())
        v, w = v[:, active], w[:, active]
    if (np.count_nonzero(np.isfinite(v)) == v.size and np.count_nonzero(np.isfinite(w)) == w.size
            and np.count_nonzero(np.isfinite(pose)) == pose.size):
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
