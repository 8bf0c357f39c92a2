r"""Predictions before a run: the paper's assumptions with their margins, settling times, the
graph's cycles (the proof's blind spot) and the commands at t = 0.

Each :class:`Finding` carries its number, the formula it comes from and a verdict (``ok``,
``info`` or ``warning``). The settling times are first-order predictions from the rates the
proof exhibits, not bounds:

- estimation: (6) gives e-dot = -gain e, so ||q_it - q_t|| falls from e0 = ||q_t(0) - q_it(0)||
  to the tolerance in ln(e0 / tol) / gain;
- radius: with the heading aligned, (13) and (23) give r-dot = -k1 chi, so
  t_r = ln(chi0 / tol) / k1 with chi0 = max_i |r_i(0) - R| about the target, but not before
  the estimates (which the robots circle) are within the same tolerance:
  t_r = max(ln(chi0 / tol) / k1, ln(e0 / tol) / gain);
- spacing and angular velocity, from this team's own initial poses
  (:mod:`escortctl.evaluation.forecast`): the transient stepped with the law until the radius,
  headings and estimate have converged, then the reduced phase dynamics phi_i-dot =
  w_d - h(e_i) of (33) on the circle (:mod:`escortctl.evaluation.phase`), read off like the
  criteria read a run; on graphs with cycles the same run says whether this start ends
  twisted (its winding numbers) and which robots would then sit on one point.
  After a failure the graph in force changes at the failure's time.

Assumption 3 asks R (|w_d| - h0) > max ||q_t-dot||. The controller sees the *estimate*, which
moves at about gain * e0 while the estimator converges; when that exceeds the bound, the
transient lasts until gain e0 exp(-gain t) falls below the margin left by the target's own
speed: t = ln(gain e0 / (R (|w_d| - h0) - v_t)) / gain.

Graph cycles: with the edge errors wrapped (as escortctl's law wraps them,
docs/twisted-states.md), e_i = 0 for every robot does not imply phi_i - phi_j = delta_ij when
the graph has independent cycles (|E| - n + 1 > 0): "twisted" states, whose wrapped edge errors
around a cycle add up to a nonzero multiple of 2 pi, are equilibria too. (On continuous
bearings, as the paper reads (18), the errors around a cycle add up to 0 and e = 0 forces the
formation.) A spanning tree keeps the argument valid either way.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.method import graph, hfunction, unicycle
from escortctl.problem import Problem, counted
from escortctl.scenario import LoadedScenario

if TYPE_CHECKING:
    from escortctl.evaluation.forecast import Forecast

#: The estimation and radius predictions are first-order: the tests hold them within this
#: factor of the simulated ones (measured on the bundled scenarios: 0.6-2.5).
FACTOR = 3.0
#: The spacing and angular-velocity forecasts: within 25 % and a factor 2 (tests/test_analysis.py).
SPACING_ACCURACY = 0.25
#: A spanning tree is suggested edge by edge up to this size (a larger one would be a line of
#: megabytes: the edges to drop are named instead).
LISTED_EDGES = 50


@dataclass(frozen=True)
class Finding:
    """One line of the report."""

    topic: str
    quantity: str
    value: float | None
    unit: str
    formula: str
    verdict: str  # ok | info | warning
    note: str = ""
    method: str = ""  # a prediction's method, in a few words ("closed form", ...)
    assumptions: str = ""  # what the prediction assumes
    seconds: float | None = None  # how long computing it took

    def line(self) -> str:
        value = ("" if self.value is None else " = never" if self.value == math.inf
                 else f" = {self.value:.4g}{self.unit}")
        note = f"; {self.note}" if self.note else ""
        method = f"{self.method}: " if self.method else ""
        assumes = f"; {self.assumptions}" if self.assumptions else ""
        return (f"{self.verdict.upper():<7} {self.topic}: {self.quantity}{value}  "
                f"[{method}{self.formula}]{note}{assumes}")

    def as_dict(self) -> dict[str, Any]:
        """The finding for JSON: a value that is never reached is null with ``never: true``."""
        out = dataclasses.asdict(self)
        if self.value == math.inf:
            out["value"], out["never"] = None, True
        return out


@dataclass(frozen=True)
class Prediction:
    """Predicted settling times (s) per criterion, None where the quantity starts settled;
    the fields are criteria names, in the order each prediction builds on the ones before."""

    estimation: float | None
    radius: float | None
    spacing: float | None
    angular_velocity: float | None


#: lambda_2(L), the second smallest eigenvalue of the graph Laplacian (0 if disconnected).
algebraic_connectivity = graph.algebraic_connectivity


def spanning_tree(edges: graph.EdgeList) -> list[int]:
    """Indices of the edges of a breadth-first spanning tree (forest) of the graph."""
    return np.flatnonzero(graph.cycles(edges).tree).tolist()


def _ln_ratio(start: float, tolerance: float) -> float:
    return math.log(start / tolerance) if start > tolerance else 0.0


def predict(loaded: LoadedScenario, ahead: Forecast | None = None,
            use_forecast: bool = True) -> Prediction:
    """The settling times of the module docstring (``ahead``: the forecast, when made;
    ``use_forecast=False``: no spacing and angular velocity)."""
    p = loaded.problem
    tolerance = p.tolerances.get
    target0 = p.target.position(np.array([0.0]))[0]
    e0 = float(np.hypot(*(target0 - p.initial_estimate)))
    estimation = (_ln_ratio(e0, tolerance("estimation")) / p.estimator_gain
                  if tolerance("estimation") else None)
    offsets = p.initial_pose[:, :2] - target0
    chi0 = float(np.max(np.abs(np.hypot(offsets[:, 0], offsets[:, 1]) - p.gains.radius)))
    radius_tol = tolerance("radius") or 0.05
    # The robots circle their estimates: the radius about the target cannot settle before
    # the estimates are within its tolerance.
    radius = max(_ln_ratio(chi0, radius_tol) / p.gains.k1,
                 _ln_ratio(e0, radius_tol) / p.estimator_gain)
    spacing = angular = None
    if use_forecast and p.edges.count and (tolerance("spacing")
                                           or tolerance("angular_velocity")):
        ahead = ahead or forecast(loaded)
        spacing, angular = ahead.spacing, ahead.angular_velocity
    return Prediction(estimation, radius if tolerance("radius") else None, spacing, angular)


def forecast(loaded: LoadedScenario) -> Forecast:
    """The forecast of ``loaded``'s run against its spacing and angular-velocity tolerances."""
    from escortctl.evaluation.forecast import forecast as ahead

    p = loaded.problem
    return ahead(p, p.tolerances.get("spacing"), p.tolerances.get("angular_velocity"))


def initial_commands(loaded: LoadedScenario) -> tuple[np.ndarray, np.ndarray]:
    """|v_i| (23) and |w_i| (28) at t = 0, as the engine computes them (its first step)."""
    from escortctl import engine

    problem = dataclasses.replace(loaded.problem, steps=0)
    result = engine.simulate(problem, engine="numpy")
    return result.peak_speed[0], result.peak_turn_rate[0]


@dataclass(frozen=True)
class Demand:
    """The commands the mission needs once the team is in formation on the circle."""

    speed: float  # peak |v| (m/s)
    speed_time: float  # when (s)
    turn_rate: float  # peak |w| (rad/s)
    turn_time: float


def steady_demand(problem: Problem, times: int = 2001, phases: int = 72) -> Demand:
    """Peak |v| and |w| of a robot riding the desired circle, over the run and every phase.

    In formation (15)-(17) hold, so e_i = 0, h(e_i) = 0 and phi_i-dot = w_d: robot i sits at
    q_t + R p with p = (cos phi, sin phi), phi = phi_0 + w_d t. Its velocity is
    u = q_t-dot + R w_d p', p' = (-sin phi, cos phi), and its heading turns at
    w = (u x u-dot) / |u|^2 with u-dot = q_t-ddot - R w_d^2 p. Every phase is taken, since the
    formation turns and any robot passes every phase:

    - |v| = |u| peaks over phi at |q_t-dot| + R |w_d| exactly (p' turns through every
      direction, so it lines up with w_d q_t-dot once a turn);
    - with v = q_t-dot, a = q_t-ddot and p' x p = -1, u x u-dot and |u|^2 are first
      harmonics of phi: u x u-dot = v x a + R^2 w_d^3 + R w_d (w_d v_y - a_x) cos phi
      - R w_d (w_d v_x + a_y) sin phi and |u|^2 = |v|^2 + R^2 w_d^2 + 2 R w_d (v_y cos phi
      - v_x sin phi), so |w| is taken on ``phases`` phases from a few products each
      (where |u| = 0 the heading is not defined and counts 0).
    """
    t = np.linspace(0.0, problem.duration, times)
    radius, w_d = problem.gains.radius, problem.gains.angular_velocity
    vx, vy = problem.target.velocity(t).T
    ax, ay = problem.target.acceleration(t).T
    speed = np.hypot(vx, vy) + radius * abs(w_d)
    phi = np.linspace(0.0, 2.0 * np.pi, phases, endpoint=False)
    c, s = np.cos(phi), np.sin(phi)
    rw = radius * w_d
    cross = ((vx * ay - vy * ax + rw * rw * w_d)[:, None]
             + np.outer(rw * (w_d * vy - ax), c) - np.outer(rw * (w_d * vx + ay), s))
    square = ((vx * vx + vy * vy + rw * rw)[:, None] + np.outer(2.0 * rw * vy, c)
              - np.outer(2.0 * rw * vx, s))
    with np.errstate(divide="ignore", invalid="ignore"):
        turn = np.abs(cross / square)
    turn = np.where(np.isfinite(turn), turn, 0.0)
    kv, kw = int(np.argmax(speed)), np.unravel_index(np.argmax(turn), turn.shape)
    return Demand(float(speed[kv]), float(t[kv]), float(turn[kw]), float(t[kw[0]]))


def _demand_findings(problem: Problem) -> list[Finding]:
    demand, imp = steady_demand(problem), problem.imperfections
    out = []
    for what, value, when, unit, limit, name, formula in (
            ("|v|", demand.speed, demand.speed_time, " m/s", imp.v_max, "actuators.v_max",
             "max over t and phi of |q_t-dot + R w_d (-sin phi, cos phi)|"),
            ("|w|", demand.turn_rate, demand.turn_time, " rad/s", imp.w_max, "actuators.w_max",
             "max over t and phi of |u x u-dot| / |u|^2 on the circle")):
        above = value > limit
        note = (f"at t = {when:.3g} s the mission needs {what} = {value:.3g}{unit}, more than "
                f"{name} = {limit:g}: in formation the robots cannot follow it; lower "
                f"mission.radius or |mission.angular_velocity|, or slow the target"
                if above else f"peak demand at t = {when:.3g} s"
                + ("" if math.isfinite(limit) else " (no actuator limits given)"))
        out.append(Finding("commands", f"{what} in formation on the circle", value, unit,
                           formula, "warning" if above else "info", note))
    return out


def analyze(loaded: LoadedScenario, commands: bool = True, use_forecast: bool = True,
            connectivity: bool = True) -> list[Finding]:
    """Every finding for ``loaded`` (see the module docstring); ``commands=False`` leaves out
    the commands at t = 0 (which need the engine), ``use_forecast=False`` the spacing,
    angular-velocity and twist predictions (which step the transient), and
    ``connectivity=False`` lambda_2 (information only; above
    :data:`~escortctl.method.graph.DENSE_CONNECTIVITY_UP_TO` robots it imports scipy's sparse
    solvers, 0.2 s, for a number ``validate`` does not print)."""
    p, facts = loaded.problem, loaded.facts
    out: list[Finding] = []
    out.append(Finding(
        "assumption 1", "smallest eigenvalue of H = L + diag(a)", facts.smallest_eigenvalue, "",
        "Lemma 1: H > 0 iff every part of the graph reaches a robot linked to the target",
        "ok" if facts.smallest_eigenvalue > 0 else "warning"))
    bound = p.gains.radius * (abs(p.gains.angular_velocity) - p.gains.h_gain)
    margin = bound - facts.peak_target_speed
    out.append(Finding(
        "assumption 3", "margin R (|w_d| - h0) - max ||q_t-dot||", margin, " m/s",
        f"{p.gains.radius:g} x ({abs(p.gains.angular_velocity):g} - {p.gains.h_gain:g}) - "
        f"{facts.peak_target_speed:.4g} (peak at t = {facts.peak_speed_time:.3g} s)",
        "ok" if margin > 0 else "warning"))
    target0 = p.target.position(np.array([0.0]))[0]
    e0 = float(np.hypot(*(target0 - p.initial_estimate)))
    estimate_speed = p.estimator_gain * e0
    velocity0 = p.target.velocity(np.array([0.0]))[0]
    own = float(np.hypot(*velocity0))
    # q_it-dot(0) of (5) solved (c = 1): the target's velocity plus gain x the offset, as
    # vectors (their norms' sum was a bound, 19.65 m/s for case 4's 17.06).
    speed0 = float(np.hypot(*(velocity0 + p.estimator_gain * (target0 - p.initial_estimate))))
    if speed0 > bound:
        room = bound - own
        lasts = (math.log(estimate_speed / room) / p.estimator_gain if room > 0
                 else math.inf)
        out.append(Finding(
            "assumption 3", "speed of the estimate at t = 0", speed0, " m/s",
            f"||q_t-dot(0) + gain (q_t(0) - q_it(0))|| of (5), gain = {p.estimator_gain:g}, "
            f"||q_t(0) - q_it(0)|| = {e0:.3g} m, ||q_t-dot(0)|| = {own:.3g} m/s", "warning",
            f"above the bound {bound:.3g} m/s for about {lasts:.3g} s, while the estimator "
            "converges; start estimation.initial nearer the target or lower estimation.gain "
            "to stay inside Assumption 3"))
    ahead = forecast(loaded) if use_forecast and p.edges.count else None
    if connectivity:
        lam2 = algebraic_connectivity(p.edges)
        slope = float(hfunction.derivative(p.gains.h_kind, p.gains.h_gain, np.array(0.0)))
        out.append(Finding("graph", "algebraic connectivity lambda_2(L)", lam2, "",
                           "second smallest eigenvalue of the Laplacian", "info",
                           f"the slowest spacing mode decays at h'(0) lambda_2 = "
                           f"{slope * lam2:.3g} /s"))
    out += _settling_findings(loaded, ahead, e0)
    out += _cycle_findings(p, ahead)
    out += _demand_findings(p)
    if not commands:
        return out
    speed, turn = initial_commands(loaded)
    worst_v, worst_w = int(np.argmax(speed)), int(np.argmax(turn))
    imp = p.imperfections
    v_verdict = "warning" if speed[worst_v] > imp.v_max else "info"
    # As applied (clipped), over one step: beyond half a turn the sampled loop aliases
    # (escortctl.engine.common.Run.unresolved_turns warns of it after a run).
    turned = float(unicycle.turn_per_step(turn[worst_w], imp.w_max, p.dt))
    w_note = "; ".join(([f"above actuators.w_max = {imp.w_max:g}"]
                        if turn[worst_w] > imp.w_max else [])
                       + ([f"{turned:.3g} rad in one step of {p.dt:g} s, more than half a turn, "
                           "which the fixed step cannot resolve; lower simulation.dt, or set "
                           f"actuators.w_max below pi / dt = {math.pi / p.dt:.3g} rad/s"]
                          if turned > unicycle.HALF_TURN else []))
    w_verdict = "warning" if w_note else "info"
    out.append(Finding("commands", f"|v| at t = 0 (robot {p.ids[worst_v]})",
                       float(speed[worst_v]), " m/s", "(23): sqrt(A_i^2 + B_i^2)", v_verdict,
                       f"above actuators.v_max = {imp.v_max:g}" if v_verdict == "warning"
                       else ""))
    out.append(Finding("commands", f"|w| at t = 0 (robot {p.ids[worst_w]})",
                       float(turn[worst_w]), " rad/s",
                       "(28): phi-dot + beta-dot - k2 s - k3 v g chi", w_verdict, w_note))
    return out


def _settling_findings(loaded: LoadedScenario, ahead: Forecast | None,
                       e0: float) -> list[Finding]:
    """A line per predicted settling time, then a warning when one comes after
    ``criteria.after`` (the criteria would fail)."""
    # Only a forecast predicts spacing and angular velocity; without one (validate) its
    # module, and the transient and phase models it imports, are not needed.
    ASSUMES = ""
    if ahead is not None:
        from escortctl.evaluation.forecast import ASSUMES

    p = loaded.problem
    prediction = predict(loaded, ahead, use_forecast=ahead is not None)
    closed = "closed form"
    stage = "" if ahead is None else f"{ahead.transient}; then {ahead.method}"
    how = {"estimation": (closed, f"ln(e0 / tol) / gain, e0 = {e0:.3g} m (6)",
                          "assumes every robot linked or reached through the graph (H > 0)"),
           "radius": (closed, "max(ln(max |r_i(0) - R| / tol) / k1, ln(e0 / tol) / gain)",
                      "assumes the heading aligned (s_i = 0 in (25))"),
           "spacing": ("forecast", stage, ASSUMES),
           "angular_velocity": ("forecast", stage, ASSUMES)}
    out, latest = [], 0.0
    for name, value in dataclasses.asdict(prediction).items():  # in the order they build up
        tolerance = p.tolerances.get(name)
        if value is None or tolerance is None:
            continue
        method, formula, assumes = how[name]
        note, verdict = f"tolerance {tolerance:g}", "info"
        seconds = None
        if method == "forecast" and ahead is not None:
            method, seconds = ahead.kind, ahead.seconds.get("total")
            if ahead.capped:  # the phase dynamics started from robots still off the circle
                note += ("; a guess: the transient had not settled at its cap (robots still "
                         "off the circle, see the method)")
                verdict = "warning"
            if value == math.inf:
                note += ("; this start ends twisted (below)" if ahead.is_twisted else
                         "; not within the tolerance where the forecast stopped")
            elif ahead.balances:
                note += ("; passes a balance at +-pi on the way, where the run lingers for a "
                         "time the forecast cannot say")
        if math.isfinite(value):
            latest = max(latest, value)
        out.append(Finding("settling", f"predicted {name} settling time", value, " s",
                           formula, verdict, note, method, assumes, seconds))
    after = p.tolerances.after
    if latest > after:
        out.append(Finding(
            "settling", "criteria.after shorter than the slowest prediction", after, " s",
            f"predicted {latest:.3g} s", "warning",
            f"the criteria will likely fail; set criteria.after to about "
            f"{(1 + SPACING_ACCURACY) * latest:.3g} s and simulation.duration to at least "
            f"{max(p.duration, (1 + 2 * SPACING_ACCURACY) * latest):.3g} s"))
    elif latest and after < (1 + SPACING_ACCURACY) * latest:
        out.append(Finding(
            "settling", "criteria.after close to the slowest prediction", after, " s",
            f"predicted {latest:.3g} s", "info",
            f"within the forecasts' accuracy ({100 * SPACING_ACCURACY:.0f} %): about "
            f"{(1 + SPACING_ACCURACY) * latest:.3g} s leaves a margin"))
    return out


def _cycle_findings(p: Problem, ahead: Forecast | None) -> list[Finding]:
    """The graph's independent cycles, and whether this start ends twisted."""
    cycles = p.edges.count - p.n + 1
    if cycles > 0 and p.gains.bearings == "continuous":
        return [Finding("graph", "independent cycles |E| - n + 1", float(cycles), "",
                        f"{p.edges.count} - {p.n} + 1", "ok",
                        "control.bearings: continuous: e_i = 0 for every robot implies every "
                        "spacing is met on a connected graph (no twisted equilibria); a start "
                        "the wrapped law would hold twisted is unwound, robots passing one "
                        "another on the circle")]
    if cycles <= 0:
        return [Finding("graph", "independent cycles |E| - n + 1", 0.0, "",
                        f"{p.edges.count} - {p.n} + 1", "ok",
                        "a tree: e_i = 0 for every robot implies every spacing is met")]
    tree = spanning_tree(p.edges)
    ids = p.ids

    def listed(edges: Sequence[int]) -> str:
        return ", ".join(f"[{ids[int(p.edges.i[k])]}, {ids[int(p.edges.j[k])]}"
                         + (f", {p.edges.w[k]:g}" if p.edges.w[k] != 1 else "") + "]"
                         for k in edges)

    # A large team's tree would make a line of megabytes: name the edges to drop instead.
    off = sorted(set(range(p.edges.count)) - set(tree))
    fix = (f"graph: {{edges: [{listed(tree)}]}}" if len(tree) <= LISTED_EDGES else
           f"drop {listed(off)}" if len(off) <= 5 else
           f"drop {len(off)} edges, e.g. graph: {{topology: path}}")
    out = [Finding(
        "graph", "independent cycles |E| - n + 1", float(cycles), "",
        f"{p.edges.count} - {p.n} + 1", "warning",
        "twisted equilibria exist (e_i = 0 for every robot while the spacings are wrong by "
        "a whole turn around a cycle) and the paper's convergence argument does not cover "
        f"them; a spanning tree keeps it valid: {fix}")]
    if ahead is None:
        return out
    from escortctl.evaluation.forecast import ASSUMES, DEFAULT_TOLERANCE
    from escortctl.evaluation.judged import named_groups

    notes = (["robots that would end on one point (a collision): "
              + named_groups(ahead.collocated)] if ahead.is_twisted and ahead.collocated else [])
    tolerance = p.tolerances.get("spacing") or DEFAULT_TOLERANCE
    fails = ahead.is_twisted and ahead.final_spacing > tolerance
    if fails and p.tolerances.get("spacing"):
        notes.append("the spacing criterion cannot pass")
    elif ahead.is_twisted:  # a long cycle: 2 pi q / L per edge can be within the tolerance
        notes.append(f"every edge ends within {ahead.final_spacing:.3g} rad of its spacing, "
                     f"within the tolerance {tolerance:g}")
    out.append(Finding(
        "graph", "this start: " + ahead.twist_line(), None, "",
        "winding numbers of the edge errors around the fundamental cycles at the end of the "
        "forecast run", "warning" if fails else "info" if ahead.is_twisted else "ok",
        "; ".join(notes), ahead.kind, ASSUMES, ahead.seconds.get("total")))
    return out


def report(file: str, loaded: LoadedScenario, as_json: bool = False) -> str:
    """What ``escortctl analyze`` prints about ``file``: a line on the team, then a line per
    finding, or all of it as JSON."""
    start = time.perf_counter()
    findings = analyze(loaded)
    if as_json:
        return json.dumps({"scenario": file, "seconds": time.perf_counter() - start,
                           "findings": [f.as_dict() for f in findings]}, indent=2)
    p = loaded.problem
    team = f"{counted(p.n, 'robot', True)}, {counted(p.edges.count, 'edge', True)}"
    return "\n".join([f"{file}: {team}",
                      *(f.line() for f in findings)])
