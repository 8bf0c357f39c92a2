r"""When this team, from its own initial poses, meets (16) and (17), and whether it ends twisted.

Two stages (``escortctl analyze`` prints both, with what each assumed):

1. the transient, until the radius, the headings and the estimate have converged
   (:mod:`escortctl.evaluation.transient`: the law itself, stepped);
2. the reduced phase dynamics on the circle from the bearings there, about the true target
   (:mod:`escortctl.evaluation.phase`): at the hand-over the estimate is within 1 % of R of
   the target, so the bearings about it and about the estimates the robots circle differ by
   at most 0.01 rad, and the target is what the criteria measure around.

The spacing and angular-velocity errors of both stages form one series each, read off like the
criteria read a run. The winding numbers of the edge errors at the end of stage 2 around the
fundamental cycles say whether this start ends twisted; the robots of a twisted equilibrium
that sit on one point are named (:func:`escortctl.evaluation.measures.collocated`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from escortctl.evaluation import phase, transient
from escortctl.evaluation.measures import Twist, collocated, twisted
from escortctl.method import graph as graphs
from escortctl.problem import Problem

#: Tolerances the run is integrated to when the scenario checks no spacing or angular velocity
#: (the twist prediction still needs a run that has settled).
DEFAULT_TOLERANCE = 0.05

#: What stage 2 leaves out, in every report line that uses it.
ASSUMES = ("assumes r_i = R, s_i = 0 and q_it = q_t after the hand-over (xi_i of (33) = 0), "
           "ideal links and sensing")


@dataclass(frozen=True)
class Forecast:
    """The predicted run of one scenario's team from its initial poses."""

    spacing: float | None  # settling time (s); inf: never (twisted, or past the horizon)
    angular_velocity: float | None
    handover: float  # s
    transient: str  # how stage 1 was predicted
    method: str  # how stage 2 was
    complete: bool  # stage 2 ran until the bounds said the errors stay where they are
    windings: np.ndarray  # q of each fundamental cycle of the graph in force at the end
    twists: list[Twist]
    collocated: list[tuple[str, ...]]
    cycle_count: int
    final_spacing: float  # max |x_k| at the end (the twisted residual, 0 if untwisted)
    kind: str = ""  # the methods, in a few words
    balances: int = 0  # balances at +-pi crossed on the way (the run lingers there)
    seconds: dict[str, float] = field(default_factory=dict)  # transient, phase, total
    capped: bool = False  # the stepped transient reached its cap unsettled (a guess)

    @property
    def is_twisted(self) -> bool:
        return bool(np.any(self.windings != 0))

    def twist_line(self) -> str:
        """'ends twisted (winding +1 on cycle r1-...-r1)' or 'untwisted'."""
        if not self.twists:
            return "untwisted"
        return "ends twisted (" + "; ".join(f"winding {t.winding:+d} on cycle {t.cycle}"
                                            for t in self.twists[:5]) + (
            f"; {len(self.twists) - 5} more cycles" if len(self.twists) > 5 else "") + ")"


def _cuts_after(problem: Problem, handover: float) -> list[tuple[float, phase.Graph]]:
    """The graph in force after each failure later than the hand-over (those before it the
    transient applied)."""
    from escortctl.engine.common import Topology

    p = problem
    topology = Topology(p)
    out = []
    for robot, step in p.imperfections.failures:
        topology.cut(robot)
        when = step * p.dt
        if when > handover:
            out.append((when, phase.Graph(p.n, p.edges.i, p.edges.j, topology.weights.copy(),
                                          topology.delta.copy(), topology.active.copy(),
                                          p.gains.bearings == "continuous")))
    return out


def forecast(problem: Problem, spacing_tolerance: float | None,
             angular_tolerance: float | None, stepped: bool | None = None) -> Forecast:
    """Predict the run of ``problem``: the transient, then the phase dynamics (P) of
    :mod:`escortctl.evaluation.phase` for (16) and (17).

    Parameters
    ----------
    problem
        The compiled scenario; its initial poses are the start forecast.
    spacing_tolerance, angular_tolerance
        The criteria's tolerances of (17) (rad) and (16) (rad/s); None: not reported (the
        run is integrated to :data:`DEFAULT_TOLERANCE` instead).
    stepped
        Step the transient (True) or take the radial lag (False); None leaves it to
        :func:`escortctl.evaluation.transient.affordable`.

    Returns
    -------
    Forecast
        Settling times (inf: never), the windings at the end, the methods and the seconds.
    """
    p, g = problem, problem.gains
    start = time.perf_counter()
    if stepped is None:
        stepped = transient.affordable(p)
    first = transient.simulate(p) if stepped else transient.radial_lag(p)
    stage1 = time.perf_counter()
    shape = phase.Shape.of(g.h_kind, g.h_gain)
    graph = phase.Graph(p.n, p.edges.i, p.edges.j, first.weights, first.delta, first.active,
                        g.bearings == "continuous")
    # The transient applied the failures up to the hand-over; not stepped, it applied none.
    cuts = _cuts_after(p, first.handover if first.t.size else -1.0)
    final = cuts[-1][1] if cuts else graph
    edges = final.in_force()
    unchanged = final.on.all() and not cuts and np.array_equal(first.weights, p.edges.w)
    lam2 = graphs.algebraic_connectivity(p.edges if unchanged else edges)
    tolerance = (spacing_tolerance or DEFAULT_TOLERANCE, angular_tolerance or DEFAULT_TOLERANCE)
    psi = first.bearing - g.angular_velocity * first.handover
    run = phase.integrate(psi, first.handover, graph, shape, tolerance, cuts, lam2)
    stage2 = time.perf_counter()
    t = np.concatenate([first.t, run.t])
    basis = run.graph.cycles()
    x = run.x[run.graph.on]
    q = np.rint(basis.sums(x) / (2 * math.pi)).astype(int) if basis.count else np.zeros(0, int)
    groups: list[tuple[str, ...]] = []
    if q.any():
        position = g.radius * np.stack([np.cos(run.psi), np.sin(run.psi)], axis=-1)
        groups = [tuple(p.ids[v] for v in group) for group in
                  collocated(position, g.radius, p.body_radius, run.graph.active)]

    def read(series: np.ndarray, tol: float | None) -> float | None:
        if tol is None:
            return None
        return settling(t, series, tol)

    spacing = (read(np.concatenate([first.spacing, run.spacing]), spacing_tolerance)
               if p.edges.count else None)
    angular = read(np.concatenate([first.angular, run.angular]), angular_tolerance)
    tail = ("modal" if "modes" in run.method else "implicit Euler"
            if "implicit" in run.method else "")
    kind = ("stepped law" if first.t.size else "radial lag") + " + phase ODE (" + " + ".join(
        part for part in ("RK4" if "RK4" in run.method else "", tail) if part) + ")"
    return Forecast(spacing, angular, first.handover, first.method, run.method, run.complete,
                    q, twisted(basis, q, p.ids), groups, basis.count,
                    float(np.abs(run.graph.measured(x)).max(initial=0.0)), kind, run.balances,
                    {"transient": stage1 - start, "phase": stage2 - stage1,
                     "total": time.perf_counter() - start},
                    capped=bool(first.t.size) and not first.settled)


def settling(t: np.ndarray, error: np.ndarray, tolerance: float) -> float:
    """The first time after which ``error`` stays within ``tolerance`` for good.

    Parameters
    ----------
    t, error
        (K,) sample times and the largest error over the robots or edges there.
    tolerance
        The criterion's.

    Returns
    -------
    float
        As :func:`escortctl.evaluation.measures.settling_time` reads it, refined between the
        last sample above and the next by exponential interpolation; inf when the last
        sample is above.
    """
    from escortctl.evaluation.measures import settling_time

    found = float(settling_time(t, error[:, None], tolerance)[0])
    if math.isnan(found):
        return math.inf
    k = int(np.searchsorted(t, found))
    if k == 0:
        return float(t[0])
    before, after = error[k - 1], error[k]
    if before > tolerance > after > 0:
        share = math.log(before / tolerance) / math.log(before / after)
        return float(t[k - 1] + share * (t[k] - t[k - 1]))
    return found
