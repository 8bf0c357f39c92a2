"""Compile a validated :class:`~escortctl.scenario.model.Scenario` into a numeric problem.

This is where the cross-field rules of the format are enforced, because this is where ids
become indices: robot ids unique, edges between known robots, no self-loops or duplicate
edges, a connected graph with at least one a_i0 > 0 (Assumption 1, so H is positive definite
by Lemma 1), a delta on every edge whose sums around every cycle vanish mod 2*pi, a finite
target trajectory, and step sizes that fit together. Problems are collected with their field
paths and raised together as one :class:`~escortctl.scenario.errors.ScenarioError`.

The result, a :class:`~escortctl.problem.Problem`, holds numpy arrays and callables only; the
engine never sees the scenario model.
"""

from __future__ import annotations

import math

import numpy as np

from escortctl.evaluation.criteria import CRITERIA
from escortctl.method import graph as graphs
from escortctl.method.controller import Gains
from escortctl.problem import Facts, Imperfections, Problem, Tolerances
from escortctl.scenario.errors import FieldPath, Issue, ScenarioError
from escortctl.scenario.model import Criteria, RandomRobots, Scenario
from escortctl.scenario.target import TARGET_KINDS, check_grid

#: Most graph edges a scenario may have (a complete graph of about 3,000 robots).
MAX_EDGES = 5_000_000


class _IssueCollector:
    def __init__(self) -> None:
        self.issues: list[Issue] = []

    def add(self, path: FieldPath, message: str) -> None:
        self.issues.append(Issue(tuple(path), message))

    def raise_if_any(self) -> None:
        if self.issues:
            raise ScenarioError(self.issues)


def _body_radii(scenario: Scenario, n: int) -> np.ndarray:
    """Each robot's body radius (m): its own, else the team's."""
    radius = np.full(n, scenario.team.radius)
    if not isinstance(scenario.robots, RandomRobots):
        for k, robot in enumerate(scenario.robots):
            if robot.radius is not None:
                radius[k] = robot.radius
    return radius


def _robots(scenario: Scenario) -> tuple[list[str], np.ndarray]:
    spec = scenario.robots
    if isinstance(spec, RandomRobots):
        rng = np.random.default_rng(spec.seed)
        xmin, xmax, ymin, ymax = spec.box
        pose = np.column_stack([
            rng.uniform(xmin, xmax, spec.count),
            rng.uniform(ymin, ymax, spec.count),
            rng.uniform(-np.pi, np.pi, spec.count),
        ])
        return [f"r{k + 1}" for k in range(spec.count)], pose
    ids = [r.id for r in spec]
    pose = np.array([[r.x, r.y, r.theta] for r in spec], dtype=float).reshape(-1, 3)
    return ids, pose


def _edges(scenario: Scenario, index: dict[str, int], out: _IssueCollector,
           ) -> graphs.EdgeList | None:
    n = len(index)
    spec = scenario.graph
    if spec.topology is not None:
        if spec.topology == "complete" and n * (n - 1) // 2 > MAX_EDGES:
            out.add(("graph", "topology"), f"a complete graph of {n} robots has "
                    f"{n * (n - 1) // 2} edges, more than {MAX_EDGES}; use a sparser graph")
            return None
        if spec.topology == "ring" and n < 3:
            out.add(("graph", "topology"), f"a ring needs at least 3 robots (there are {n}); "
                    "use path")
            return None
        return graphs.topology_edges(spec.topology, n, spec.weight)
    if spec.adjacency is not None:
        a = np.array(spec.adjacency, dtype=object)
        if a.ndim != 2 or a.shape != (n, n) or any(len(row) != n for row in spec.adjacency):
            out.add(("graph", "adjacency"), f"must be a {n} x {n} matrix (one row and column "
                    "per robot, in the order of robots)")
            return None
        a = np.array(spec.adjacency, dtype=float)
        for r, c in zip(*np.nonzero(a != a.T), strict=True):
            if r < c:
                out.add(("graph", "adjacency", int(r), int(c)),
                        f"the matrix must be symmetric: a[{r}][{c}] = {a[r, c]:g} but "
                        f"a[{c}][{r}] = {a[c, r]:g}")
        for r in np.flatnonzero(np.diag(a)):
            out.add(("graph", "adjacency", int(r), int(r)), "a robot cannot be its own "
                    "neighbour: the diagonal must be 0")
        i, j = np.nonzero(np.triu(a, k=1))
        return graphs.EdgeList(n, i.astype(np.int64), j.astype(np.int64), a[i, j])
    seen: dict[tuple[int, int], int] = {}
    ii, jj, ww = [], [], []
    assert spec.edges is not None
    for k, (a_id, b_id, weight) in enumerate(spec.edges):
        ok = True
        for pos, rid in ((0, a_id), (1, b_id)):
            if rid not in index:
                out.add(("graph", "edges", k, pos), f"unknown robot {rid!r}{_suggest(rid, index)}")
                ok = False
        if not ok:
            continue
        a, b = index[a_id], index[b_id]
        if a == b:
            out.add(("graph", "edges", k), f"self-loop on {a_id!r}: a robot cannot be its own "
                    "neighbour")
            continue
        key = (min(a, b), max(a, b))
        if key in seen:
            out.add(("graph", "edges", k), f"duplicate edge {a_id}-{b_id} (also graph.edges"
                    f"[{seen[key]}]); the graph is undirected, give each edge once")
            continue
        seen[key] = k
        ii.append(a)
        jj.append(b)
        ww.append(weight)
    return graphs.EdgeList(n, np.array(ii, dtype=np.int64), np.array(jj, dtype=np.int64),
                           np.array(ww, dtype=float))


def _suggest(word: str, choices: dict[str, int] | list[str]) -> str:
    import difflib

    if len(choices) > 10_000:
        return ""
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def _deltas(scenario: Scenario, edges: graphs.EdgeList, index: dict[str, int], ids: list[str],
            out: _IssueCollector) -> np.ndarray:
    spacing = scenario.mission.spacing
    if spacing == "even":
        slots = graphs.even_slots(edges.n)
        return slots[edges.i] - slots[edges.j]
    edge_of = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(edges.i, edges.j, strict=True))}
    delta = np.full(edges.count, np.nan)
    given_at: dict[int, int] = {}
    for k, (a_id, b_id, value) in enumerate(spacing):
        unknown = [(p, r) for p, r in ((0, a_id), (1, b_id)) if r not in index]
        for p, rid in unknown:
            out.add(("mission", "spacing", k, p), f"unknown robot {rid!r}{_suggest(rid, index)}")
        if unknown:
            continue
        a, b = index[a_id], index[b_id]
        if (a, b) in edge_of:
            e, sign = edge_of[(a, b)], 1.0
        elif (b, a) in edge_of:
            e, sign = edge_of[(b, a)], -1.0  # delta_ji = -delta_ij
        else:
            out.add(("mission", "spacing", k), f"{a_id}-{b_id} is not an edge of the graph; "
                    "spacings are given on graph edges only")
            continue
        if e in given_at:
            out.add(("mission", "spacing", k), f"the spacing of edge {a_id}-{b_id} is given "
                    f"twice (also mission.spacing[{given_at[e]}])")
            continue
        given_at[e] = k
        delta[e] = sign * value
    for e in np.flatnonzero(np.isnan(delta)):
        a, b = ids[edges.i[e]], ids[edges.j[e]]
        out.add(("mission", "spacing"), f"edge {a}-{b} has no spacing; add [{a}, {b}, delta]")
    if out.issues:
        return delta
    cycle = graphs.inconsistent_cycle(edges, delta)
    if cycle is not None:
        nodes, residual = cycle
        names = " -> ".join(ids[v] for v in nodes)
        out.add(("mission", "spacing"), f"the spacings around the cycle {names} sum to "
                f"{residual:+.4g} rad (mod 2*pi), not 0, so no formation satisfies (17); fix "
                "one of them")
    return delta


def compile_scenario(scenario: Scenario) -> tuple[Problem, Facts]:
    """The numeric problem of a validated scenario, and the facts validation reports.

    Raises :class:`ScenarioError` (issues carry field paths, no lines) for cross-field errors.
    """
    out = _IssueCollector()
    ids, pose = _robots(scenario)
    index: dict[str, int] = {}
    for k, rid in enumerate(ids):
        if rid in index:
            out.add(("robots", k, "id"), f"duplicate robot id {rid!r} (also robots"
                    f"[{index[rid]}]); ids must be unique")
        else:
            index[rid] = k
    out.raise_if_any()
    n = len(ids)
    edges = _edges(scenario, index, out)

    links = np.zeros(n)
    for rid, weight in scenario.target.links.items():
        if rid not in index:
            out.add(("target", "links", rid), f"unknown robot {rid!r}{_suggest(rid, index)}")
        else:
            links[index[rid]] = weight
    out.raise_if_any()
    assert edges is not None

    labels = graphs.components(edges)
    if labels.max() > 0:
        groups = [[ids[v] for v in np.flatnonzero(labels == c)] for c in range(labels.max() + 1)]
        shown = " | ".join("{" + ", ".join(g[:5]) + (", ..." if len(g) > 5 else "") + "}"
                           for g in groups[:4])
        out.add(("graph",), f"the graph is not connected (Assumption 1): {len(groups)} parts "
                f"{shown}; add an edge such as [{groups[0][-1]}, {groups[1][0]}]")
    delta = _deltas(scenario, edges, index, ids, out)
    out.raise_if_any()

    sim = scenario.simulation
    if sim.dt > sim.duration:
        out.add(("simulation", "dt"), f"dt = {sim.dt:g} s is longer than the duration "
                f"{sim.duration:g} s")
    ratio_steps = sim.duration / sim.dt
    if not ratio_steps < 2e9:
        out.add(("simulation", "dt"), f"{ratio_steps:.3g} steps is too many (at most 2e9); use "
                "a larger dt or a shorter duration")
        out.raise_if_any()
    steps = round(ratio_steps)
    if sim.log_rate > 1.0 / sim.dt * (1 + 1e-9):
        out.add(("simulation", "log_rate"), f"{sim.log_rate:g} Hz is faster than the step rate "
                f"1/dt = {1 / sim.dt:g} Hz")
    ratio = 1.0 / (sim.dt * sim.log_rate)
    log_every = max(1, round(ratio))
    if sim.log_rate <= 1.0 / sim.dt * (1 + 1e-9) and abs(ratio - log_every) > 1e-6 * ratio:
        out.add(("simulation", "log_rate"), f"the step rate 1/dt = {1 / sim.dt:g} Hz must be a "
                f"whole multiple of log_rate (e.g. {_round_rates(1 / sim.dt, sim.log_rate)}) "
                "so the log holds exact steps")
    if sim.dt <= sim.duration and abs(steps * sim.dt - sim.duration) > 1e-9 * max(1.0,
                                                                                  sim.duration):
        out.add(("simulation", "duration"), f"the duration {sim.duration:g} s must be a whole "
                f"number of steps dt = {sim.dt:g} s")
    # The bearing must move less than pi between two logged samples, or phi-dot cannot be
    # recovered from the log (check unwraps it); a factor 2 keeps a margin.
    slowest = 2.0 * abs(scenario.mission.angular_velocity) / math.pi
    if not out.issues and sim.log_rate < slowest:  # else dt or log_rate is wrong already
        out.add(("simulation", "log_rate"), f"{sim.log_rate:g} Hz is too slow to follow robots "
                f"turning at w_d = {scenario.mission.angular_velocity:g} rad/s around the "
                f"target; log at {slowest:.3g} Hz or more")
    if scenario.criteria.after >= sim.duration:
        out.add(("criteria", "after"), f"after = {scenario.criteria.after:g} s leaves nothing to "
                f"check in a {sim.duration:g} s run; make it smaller than the duration")
    out.raise_if_any()

    key = next(key for key in TARGET_KINDS if getattr(scenario.target, key) is not None)
    kind, where = TARGET_KINDS[key], ("target", key)
    motion, problems = kind.build(getattr(scenario.target, key), scenario.params, sim.duration)
    for path, message in problems:
        out.add((*where, *path), message)
    if motion is None:
        out.raise_if_any()
    assert motion is not None
    times = check_grid(sim.duration, sim.dt)
    speed = np.zeros_like(times)
    # A problem the builder found (a pole of the trajectory) is the cause of what the samples
    # would show: reported once.
    for order, what in () if problems else ((0, "position"), (1, "velocity"),
                                            (2, "acceleration")):
        values = (motion.position, motion.velocity, motion.acceleration)[order](times)
        finite = np.isfinite(values)
        if not finite.all():
            k, c = np.argwhere(~finite)[0]
            axis = "xy"[c]
            out.add((*where, axis) if kind.per_axis else where,
                    f"the target's {what} ({axis}) is not finite at t = {times[k]:g} s "
                    "(the controller needs position, velocity and acceleration)")
            break
        if order == 1:
            speed = np.hypot(values[:, 0], values[:, 1])
    out.raise_if_any()

    imperfections = _imperfections(scenario, index, steps, out)
    _start_off_the_estimate(scenario, ids, pose, out)
    out.raise_if_any()
    vel = scenario.estimation.velocity
    bodies = _body_radii(scenario, len(ids))
    problem = Problem(
        name=scenario.name,
        ids=tuple(ids),
        initial_pose=pose,
        body_radius=bodies,
        edges=edges,
        links=links,
        delta=delta,
        gains=Gains(radius=scenario.mission.radius,
                    angular_velocity=scenario.mission.angular_velocity,
                    k1=scenario.control.k1, k2=scenario.control.k2, k3=scenario.control.k3,
                    h_kind=scenario.control.h.kind, h_gain=scenario.control.h.gain,
                    bearings=scenario.control.bearings),
        estimator_gain=scenario.estimation.gain,
        initial_estimate=np.array(scenario.estimation.initial, dtype=float),
        velocity_method=vel.method,
        differentiator_speed=vel.speed,
        differentiator_form=vel.form,
        duration=sim.duration,
        dt=sim.dt,
        steps=steps,
        log_every=log_every,
        target=motion,
        # (a lone robot has no other to touch)
        tolerances=tolerances(scenario.criteria, len(ids) > 1 and bool(bodies.any())),
        imperfections=imperfections,
        even_spacing=scenario.mission.spacing == "even",
    )
    peak = int(np.argmax(speed))
    h_matrix = (graphs.pinned_dense(edges, links) if edges.n <= graphs.DENSE_UP_TO
                else graphs.pinned_matrix(edges, links))
    try:
        smallest = graphs.smallest_eigenvalue(h_matrix)
    except (np.linalg.LinAlgError, ArithmeticError, ValueError):
        smallest = float("nan")
    # Below n * eps * |H| the eigenvalue is rounding noise: H is singular in floating point.
    noise = edges.n * np.finfo(float).eps * max(1.0, float(abs(h_matrix).max()))
    if not smallest > noise:
        out.add(("graph",), f"H = L + diag(a) is singular or too ill-conditioned to trust "
                f"(smallest eigenvalue {smallest:.3g}, rounding level {noise:.3g}): the weights "
                "and links differ by too many orders of magnitude; Lemma 1 needs H positive "
                "definite")
        out.raise_if_any()
    facts = Facts(
        smallest_eigenvalue=smallest,
        peak_target_speed=float(speed[peak]),
        peak_speed_time=float(times[peak]),
    )
    return problem, facts


#: A robot closer than this to its initial estimate has no bearing around it (m).
ON_THE_ESTIMATE = 1e-9


def _start_off_the_estimate(scenario: Scenario, ids: list[str], pose: np.ndarray,
                            out: _IssueCollector) -> None:
    """The bearing phi_i around the estimate q_it, and so (13)-(28), is undefined for a robot
    that starts on it: the first step would divide by r_i = 0."""
    start = np.array(scenario.estimation.initial, dtype=float)
    distance = np.hypot(*(pose[:, :2] - start).T)
    listed = not isinstance(scenario.robots, RandomRobots)
    for k in np.flatnonzero(distance < ON_THE_ESTIMATE)[:5]:
        x = pose[k, 0]
        out.add(("robots", int(k)) if listed else ("robots",),
                f"robot {ids[k]} starts on its initial estimate of the target "
                f"(estimation.initial = [{start[0]:g}, {start[1]:g}]), where its bearing is "
                f"undefined; move it (e.g. x: {x + 1:g}) or set estimation.initial elsewhere")


def _imperfections(scenario: Scenario, index: dict[str, int], steps: int, out: _IssueCollector,
                   ) -> Imperfections:
    dist, act, dt = scenario.disturbances, scenario.actuators, scenario.simulation.dt
    delay_steps = round(dist.delay / dt)
    if abs(delay_steps * dt - dist.delay) > 1e-9 * max(1.0, dist.delay):
        out.add(("disturbances", "delay"), f"the delay {dist.delay:g} s must be a whole number "
                f"of steps dt = {dt:g} s (e.g. {delay_steps * dt:g} s)")
    failures: list[tuple[int, int]] = []
    seen: set[str] = set()
    for k, failure in enumerate(scenario.failures):
        if failure.robot not in index:
            out.add(("failures", k, "robot"), f"unknown robot {failure.robot!r}"
                    f"{_suggest(failure.robot, index)}")
            continue
        if failure.robot in seen:
            out.add(("failures", k, "robot"), f"robot {failure.robot!r} already fails earlier "
                    "in the list")
            continue
        if failure.at > scenario.simulation.duration:
            out.add(("failures", k, "at"), f"{failure.at:g} s is after the end of the run "
                    f"({scenario.simulation.duration:g} s)")
            continue
        seen.add(failure.robot)
        failures.append((index[failure.robot], round(failure.at / dt)))
    if len(seen) >= len(index) and index:
        out.add(("failures",), "every robot fails; at least one must survive")
    return Imperfections(
        seed=dist.seed, position_noise=dist.position_noise, heading_noise=dist.heading_noise,
        target_noise=dist.target_noise, packet_loss=dist.packet_loss, delay_steps=delay_steps,
        v_max=act.v_max if act.v_max is not None else np.inf,
        w_max=act.w_max if act.w_max is not None else np.inf,
        failures=tuple(sorted(failures, key=lambda f: f[1])))


def assumption_issues(problem: Problem, facts: Facts) -> list[Issue]:
    """Violations of Assumption 3 (29) and of h0 < |w_d|, with the numbers and a fix."""
    issues = []
    gains = problem.gains
    w_d, h0, radius = abs(gains.angular_velocity), gains.h_gain, gains.radius
    if h0 >= w_d:
        issues.append(Issue(("control", "h", "gain"), f"h0 = {h0:g} must be smaller than "
                            f"|w_d| = {w_d:g} rad/s (Assumption 3), or v_i can vanish; use "
                            f"gain < {w_d:g}"))
        return issues
    margin = radius * (w_d - h0)
    peak = facts.peak_target_speed
    if margin <= peak:
        fixes = [f"raise radius above {peak / (w_d - h0):.4g} m",
                 f"|angular_velocity| above {peak / radius + h0:.4g} rad/s"]
        if w_d - peak / radius > 0:
            fixes.append(f"lower control.h.gain below {w_d - peak / radius:.4g}")
        issues.append(Issue(
            ("mission",),
            f"Assumption 3 (29) fails: R(|w_d| - h0) = {radius:g} * ({w_d:g} - {h0:g}) = "
            f"{margin:.4g} m/s must exceed the target's peak speed {peak:.4g} m/s (at t = "
            f"{facts.peak_speed_time:.4g} s); " + ", ".join(fixes[:-1]) + " or " + fixes[-1],
        ))
    return issues


def tolerances(criteria: Criteria, bodies: bool = False) -> Tolerances:
    """The criteria of a scenario as plain numbers: the tolerances given, and ``after``.

    With ``bodies`` (robots of a team, one with a radius), a floor not given is 0, "no
    contact": bodies that overlap collided, and a run in which real robots would have
    collided never passes (a floor given, ``criteria.separation: 0.5``, is that floor)."""
    bounds = {name: value for name, value in criteria.model_dump(exclude={"after"}).items()
              if value is not None}
    if bodies:
        for name, criterion in CRITERIA.items():
            if criterion.bound == "at least":
                bounds.setdefault(name, 0.0)
    return Tolerances(criteria.after, bounds)


def _round_rates(step_rate: float, asked: float) -> str:
    """The log rates nearest ``asked`` below and above it that divide ``step_rate`` and are
    round (at most two decimals: 25 or 40 Hz for 30 at 1 kHz, not 30.303)."""
    below = above = None
    for k in range(1, 100_001):  # rates step_rate / k, falling
        rate = step_rate / k
        if abs(rate * 100 - round(rate * 100)) > 1e-6:
            continue
        if rate <= asked:
            below = rate
            break
        above = rate
    shown = [f"{r:g}" for r in (below, above) if r is not None]
    if not shown:  # (no round one: the nearest)
        shown = [f"{step_rate / max(1, round(step_rate / asked)):g}"]
    return " or ".join(shown) + " Hz"

