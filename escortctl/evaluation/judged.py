"""One judged run: samples -> measures -> verdicts -> twists, built in this one place.

``escortctl run`` (:mod:`escortctl.run`), a sweep's batches, and ``check``, ``plot`` and
``compare`` on a log (:meth:`escortctl.log.reader.Log.judged`) all call :func:`judge`, so a
run is judged the same way wherever it is judged. It takes numbers only: the
:class:`Mission` (the team, its graph and spacings, R and w_d of (15)-(17), the tolerances),
never the scenario model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from escortctl.evaluation import criteria
from escortctl.evaluation.measures import (
    Measures,
    Twist,
    Verdict,
    collocated,
    edge_names,
    measure,
    twisted,
    verdicts,
    windings,
)
from escortctl.evaluation.samples import Samples
from escortctl.method.unicycle import HALF_TURN
from escortctl.problem import Problem, Tolerances


@dataclass(frozen=True)
class Mission:
    """What a run is judged against: its team and graph, the circle and the tolerances."""

    name: str  # the scenario's
    ids: tuple[str, ...]
    edge_i: np.ndarray  # (m,) robot indices
    edge_j: np.ndarray
    delta: np.ndarray  # (m,): delta_ij of (17)
    radius: float  # R of (15)
    angular_velocity: float  # w_d of (16)
    tolerances: Tolerances
    body_radius: np.ndarray | None = None  # (n,) m; None or zeros: points
    bearings: str = "wrapped"  # control.bearings: how the law read (18)

    @classmethod
    def of(cls, problem: Problem) -> Mission:
        """The mission of a compiled scenario."""
        return cls(problem.name, problem.ids, problem.edges.i, problem.edges.j, problem.delta,
                   problem.gains.radius, problem.gains.angular_velocity, problem.tolerances,
                   problem.body_radius, problem.gains.bearings)

    @property
    def bodies(self) -> bool:
        """Whether the robots have bodies (a radius > 0)."""
        return self.body_radius is not None and bool(np.any(self.body_radius > 0))


@dataclass(frozen=True)
class CriterionVerdict:
    """One criterion over all the robots or edges it judges."""

    criterion: str
    passed: bool  # by every subject
    settling_time: float | None  # the latest of its subjects' (None: one never settles)
    worst: Verdict  # the subject with the largest error after ``after``


@dataclass(frozen=True)
class Judged:
    """A run's judgement: its measures, a verdict per criterion and subject, and the twisted
    cycles at the end. ``mission.tolerances`` are the ones judged by (the registry's defaults
    included)."""

    mission: Mission
    samples: Samples
    measures: Measures
    verdicts: list[Verdict]
    by_criterion: dict[str, CriterionVerdict]  # the criteria judged, in registration order
    not_judged: dict[str, str]  # criteria with a tolerance that cannot apply: the reason
    unmeasured: dict[str, str]  # criteria with a tolerance and no measure: they fail
    windings: np.ndarray  # q of each fundamental cycle in force at the end (empty: a tree)
    twists: list[Twist]  # the cycles with q != 0
    collocated: list[tuple[str, ...]]  # in a twisted state: robots that ended on one point

    @property
    def passed(self) -> bool:
        """Every criterion met, and nothing else that fails a run (:meth:`problems`)."""
        return not self.problems() and all(v.passed for v in self.verdicts)

    def problems(self) -> list[str]:
        """What fails the run beside its verdicts, a line each: :meth:`criterion_problems`,
        then :meth:`physical_problems`."""
        return self.criterion_problems() + self.physical_problems()

    def criterion_problems(self) -> list[str]:
        """A criterion with a tolerance and no verdict that is not said not to apply: one with
        no robot or edge left to judge after ``after`` (all failed before it), and those
        that cannot be verified (:attr:`unmeasured`, named together by reason). A run with
        no samples has only its status to say."""
        after = self.mission.tolerances.after
        left, unverified = [], {}
        for criterion in criteria.CRITERIA:
            if self.mission.tolerances.get(criterion) is None or (
                    criterion in self.by_criterion or criterion in self.not_judged):
                continue
            if criterion in self.unmeasured:
                unverified.setdefault(self.unmeasured[criterion], []).append(criterion)
            elif self.samples.t.size:
                left.append(f"{criterion}: no robot or edge is left to judge after {after:g} s")
        return left + [f"{', '.join(names)}: {why}" for why, names in unverified.items()]

    def physical_problems(self) -> list[str]:
        """What real robots could not have done, a line each: robots on one point at the end
        (a twisted state's: they collided, though points have no body to measure it by),
        and a motion the step did not resolve (:meth:`unresolved`)."""
        return collocated_lines(self.collocated) + self.unresolved()

    def unresolved(self) -> list[str]:
        """Why the run's motion is the fixed step's, not the robots' (a robot turned more than
        half a turn in one step: the law sees the heading only between steps, so its
        criteria, met or not, are of an aliased motion; method.md#one-step): a line, or
        none."""
        turn = self.samples.step_turn
        if turn is None or not turn > HALF_TURN:
            return []
        return [f"step too coarse: a robot turned up to {turn:.3g} rad in one step, more "
                "than half a turn, "
                "which the fixed step cannot resolve, so the motion judged is the step's, not "
                "the robots': lower simulation.dt, or set actuators.w_max below pi / dt"]

    def settling(self, criterion: str) -> float | None:
        """The latest settling time of ``criterion`` over its robots or edges (None: never, or
        not judged)."""
        overall = self.by_criterion.get(criterion)
        return None if overall is None else overall.settling_time


#: How many groups of robots on one point the line names, and how many robots of a group: a
#: large team can end with hundreds (all of them are in ``check --json``'s ``collocated``).
SHOWN_GROUPS, SHOWN_MEMBERS = 10, 8
#: How many twisted cycles a report names, one line each: a complete graph of a large team that
#: has not converged yet has hundreds of thousands (all are in ``check --json``'s ``twists``).
SHOWN_TWISTS = 10


def shown_twists(lines: Sequence[str], shown: int = SHOWN_TWISTS) -> list[str]:
    """The lines of the first ``shown`` twisted cycles, then one that counts the rest."""
    rest = len(lines) - shown
    if rest <= 0:
        return list(lines)
    return [*lines[:shown], f"and {rest} more twisted cycles ({len(lines)} in all; "
                            "`escortctl check --json` lists them all)"]


def collocated_lines(groups: Sequence[Sequence[str]]) -> list[str]:
    """The line that names the robots a twisted state put on one point (none: no line)."""
    if not groups:
        return []
    return ["robots on the same point at the end (they collided): " + named_groups(groups)]


def named_groups(groups: Sequence[Sequence[str]]) -> str:
    """``r1 = r4; r2 = r5``: groups of robots on one point; past :data:`SHOWN_GROUPS` groups,
    or :data:`SHOWN_MEMBERS` robots in a group, it counts the rest."""

    def named(group: Sequence[str]) -> str:
        if len(group) <= SHOWN_MEMBERS:
            return " = ".join(group)
        return " = ".join(group[:SHOWN_MEMBERS]) + f" = ... ({len(group)} robots)"

    text = "; ".join(named(group) for group in groups[:SHOWN_GROUPS])
    rest = groups[SHOWN_GROUPS:]
    if rest:
        more = "1 more group" if len(rest) == 1 else f"{len(rest)} more groups"
        text += (f"; and {more} ({sum(len(g) for g in rest)} robots; "
                 "`escortctl check --json` lists them all)")
    return text


def _unresolved_floors(found: Sequence[Verdict], tolerances: Tolerances,
                       travel: float | None) -> dict[str, str]:
    """The floors (the separation) that the steps cannot promise: the closest gap is above the
    floor by less than a robot moved in one step (:attr:`Samples.step_travel`), so a pass
    between two steps may have come below it. A gap below the floor at a step fails as is."""
    out = {}
    for name, c in criteria.CRITERIA.items():
        floor = tolerances.get(name)
        group = [v.worst for v in found if v.criterion == name]
        if c.bound != "at least" or floor is None or travel is None or not group:
            continue
        closest = min(group)
        if floor <= closest < floor + travel:
            out[name] = (f"closest {closest:.3g} m at a step, {closest - floor:.3g} m above the "
                         f"floor, but a robot moved up to {travel:.3g} m in one step, so a pass "
                         "between two steps may have come below it: lower simulation.dt, or "
                         "limit actuators.v_max, to verify it")
    return out


def judge(samples: Samples, mission: Mission) -> Judged:
    """Measure ``samples`` against ``mission``, judge every criterion that has a tolerance
    (:func:`escortctl.evaluation.criteria.tolerances`) and find the twisted cycles. A criterion
    measured on demand (the separation: a nearest-neighbour search of every sample) is
    measured only when it has a tolerance; ``samples.clearance`` gives it otherwise."""
    tolerances = criteria.tolerances(mission.tolerances)
    mission = dataclasses.replace(mission, tolerances=tolerances)
    judged = {name for name in criteria.CRITERIA if tolerances.get(name) is not None}
    measures = measure(samples, mission.radius, mission.angular_velocity, mission.edge_i,
                       mission.edge_j, mission.delta, judged)
    found = [] if samples.t.size == 0 else verdicts(
        measures, tolerances, mission.ids, edge_names(mission.ids, mission.edge_i, mission.edge_j))
    by_criterion = {}
    for name in criteria.CRITERIA:
        group = [v for v in found if v.criterion == name]
        if group:
            times = [v.settling_time for v in group]
            latest = None if None in times else max(t for t in times if t is not None)
            worst = (min(group, key=lambda v: v.worst) if group[0].at_least
                     else max(group, key=lambda v: v.worst))
            by_criterion[name] = CriterionVerdict(name, all(v.passed for v in group), latest,
                                                  worst)
    # A team without edges (a single robot, or robots on their own) has no spacing: that is
    # said, not failed. Edges or robots all lost to failures stay a failure (check says so).
    not_judged = {name: f"the team has no {c.subject}s" + (" (a single robot has no spacing)"
                                                        if len(mission.ids) == 1 else "")
                  for name, c in criteria.CRITERIA.items()
                  if tolerances.get(name) is not None and c.subject == "edge"
                  and mission.edge_i.size == 0}
    # A tolerance given but not measured cannot be promised: that is a failure, not a pass.
    unmeasured = {name: "not measured in this run or log, so it cannot be verified"
                  for name in criteria.CRITERIA
                  if tolerances.get(name) is not None and name not in measures.errors
                  and samples.t.size}
    not_judged.update({name: "a single robot has no other robot" for name, c
                       in criteria.CRITERIA.items() if tolerances.get(name) is not None
                       and c.partner is not None and len(mission.ids) < 2})
    unmeasured.update(_unresolved_floors(found, tolerances, samples.step_travel))
    # A run that ended before criteria.after (interrupted, failed) never reached the window
    # its criteria hold over: verdicts on its last sample would read as passes.
    end = float(samples.t[-1]) if samples.t.size else None
    if end is not None and end < tolerances.after - 1e-9:
        unmeasured.update({
            name: f"the run's samples end at t = {end:.4g} s, before criteria.after "
                  f"({tolerances.after:g} s), so it cannot be verified"
            for name, c in criteria.CRITERIA.items()
            if tolerances.get(name) is not None and not c.whole_run and name not in unmeasured})
    # What cannot apply or was not verified has no verdict (a lone robot's separation, say).
    dropped = not_judged.keys() | unmeasured.keys()
    found = [v for v in found if v.criterion not in dropped]
    by_criterion = {name: c for name, c in by_criterion.items() if name not in dropped}
    basis, q = windings(measures, mission.edge_i, mission.edge_j)
    groups = [] if samples.t.size == 0 or not q.any() else collocated(
        samples.pose[-1, :, :2], mission.radius, mission.body_radius,
        None if samples.active is None else samples.active[-1])
    return Judged(mission, samples, measures, found, by_criterion, not_judged, unmeasured, q,
                  twisted(basis, q, mission.ids, mission.bearings == "continuous"),
                  [tuple(mission.ids[v] for v in group) for group in groups])
