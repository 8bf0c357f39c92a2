"""Measures of the mission's objectives (15)-(17) and the estimate, verdicts and twisted states.

Everything is computed from raw samples (robot poses, estimates and the true target position at
log times), never from convenience fields, so ``run``'s summary and ``check`` on the log agree.
:func:`measure` computes the run's :class:`~escortctl.evaluation.criteria.Motion` around the
true target, then each registered criterion's error from it
(:data:`~escortctl.evaluation.criteria.CRITERIA`):

- radius error |r_i - R| with r_i = |q_i - q_t| (15);
- angular-velocity error |phi_i-dot - w_d| with phi_i the bearing of robot i around the true
  target and phi_i-dot its rate at each sample, q~ x q~-dot / r_i^2 with q~ = q_i - q_t and
  q~-dot = v_i (cos theta_i, sin theta_i) - q_t-dot (16): the robot's own rate at that
  instant, as the log's ``phi_dot`` and ``Run.bearing_rate`` give it, at any log rate (the
  bearings' central differences between samples averaged the commands' step-to-step ripple
  away, so that a run whose commands chatter passed at 50 Hz and failed at 1 kHz);
- spacing error |wrap(phi_i - phi_j - delta_ij)| on every edge (17);
- estimation error |q_it - q_t|;
- on graphs with cycles, the winding number of the edge errors around each fundamental cycle
  at the end (:func:`windings`): non-zero in a twisted state, from which (17) cannot be met.

A criterion passes when its measure stays within tolerance from ``after`` to the end; its
settling time is the first sample time after which it stays within tolerance for good.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Container, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from escortctl.evaluation.criteria import CRITERIA, Motion
from escortctl.evaluation.samples import Samples
from escortctl.method.angles import wrap

if TYPE_CHECKING:
    from escortctl.method.graph import Cycles, RowSums
    from escortctl.problem import Tolerances


@dataclass(frozen=True)
class Measures(Motion):
    """The run's :class:`Motion` and each criterion's error over time, ``(F, n)`` per robot or
    ``(F, m)`` per edge."""

    errors: Mapping[str, np.ndarray]

    def of(self, criterion: str) -> np.ndarray:
        return self.errors[criterion]

    def active(self, criterion: str) -> np.ndarray:
        """Which samples count for ``criterion``: those of robots (edges) still in the team."""
        return self.edge_active if CRITERIA[criterion].subject == "edge" else self.robot_active


def motion(samples: Samples, radius: float, angular_velocity: float, edge_i: np.ndarray,
           edge_j: np.ndarray, delta: np.ndarray) -> Motion:
    """The geometry of (15)-(17) around the true target at every sample."""
    offset = samples.pose[..., :2] - samples.target[:, None, :]
    r = np.hypot(offset[..., 0], offset[..., 1])
    phi = np.arctan2(offset[..., 1], offset[..., 0])
    if samples.v is not None and samples.target_velocity is not None:
        dx, dy = offset[..., 0], offset[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):  # (on the target: NaN, outside)
            phi_rate = bearing_rate(dx, dy, dx * dx + dy * dy, samples.v, samples.pose[..., 2],
                                    samples.target_velocity[:, None, 0],
                                    samples.target_velocity[:, None, 1])
    elif samples.t.size >= 2:  # (samples without velocities)
        phi_rate = np.gradient(np.unwrap(phi, axis=0), samples.t, axis=0)
    else:
        phi_rate = np.full_like(phi, np.nan)
    difference = phi[:, edge_i] - phi[:, edge_j]
    in_force = samples.delta if samples.delta is not None else delta
    edge_error = wrap(difference - in_force)
    robots = samples.active if samples.active is not None else np.ones(r.shape, bool)
    edges = (samples.edge_active if samples.edge_active is not None
             else np.ones(edge_error.shape, bool))
    return Motion(samples, radius, angular_velocity, r, phi, phi_rate, wrap(difference),
                  edge_error, robots, edges)


def measure(samples: Samples, radius: float, angular_velocity: float, edge_i: np.ndarray,
            edge_j: np.ndarray, delta: np.ndarray,
            judged: Container[str] | None = None) -> Measures:
    """The :class:`Motion` of the samples and the error of every registered criterion (of
    those measured on demand, only the ``judged`` ones; every one without ``judged``)."""
    moved = motion(samples, radius, angular_velocity, edge_i, edge_j, delta)
    errors = {name: criterion.measure(moved) for name, criterion in CRITERIA.items()
              if judged is None or not criterion.on_demand or name in judged}
    return Measures(*(getattr(moved, f.name) for f in fields(Motion)),
                    {name: values for name, values in errors.items() if values is not None})


@dataclass(frozen=True)
class Verdict:
    """One criterion for one robot or edge."""

    criterion: str
    subject: str  # robot id or "i-j"
    worst: float  # the measure's worst value over the judged window (max, or min "at least")
    final: float
    settling_time: float | None  # None: never settles
    tolerance: float
    at_least: bool = False  # the measure must stay >= the tolerance (a clearance)
    whole_run: bool = False  # judged from t = 0, not from criteria.after
    time: float | None = None  # when the worst value was reached
    partner: str = ""  # the other robot, for a measure between two robots

    @property
    def passed(self) -> bool:
        if self.at_least:
            return bool(self.worst >= self.tolerance)
        return bool(self.worst <= self.tolerance)

    def describe(self, unit: str, after: float) -> str:
        """The worst value against the tolerance, in words: what a failure message says."""
        settled = "never" if self.settling_time is None else f"{self.settling_time:.3g} s"
        if self.at_least:
            where = f" to {self.partner}" if self.partner else ""
            when = f" at t = {self.time:.3g} s" if self.time is not None else ""
            sign = "<" if not self.passed else ">="
            return (f"{self.criterion} {self.subject}{where} closest {self.worst:.3g} {sign} "
                    f"{self.tolerance:g} {unit}{when}"
                    + (" over the whole run" if self.whole_run else f" after {after:g} s"))
        return (f"{self.criterion} {self.subject} worst {self.worst:.3g} > {self.tolerance:g} "
                f"{unit} after {after:g} s (settled {settled})")


def settling_time(t: np.ndarray, values: np.ndarray, tolerance: float,
                  counted: np.ndarray | None = None) -> np.ndarray:
    """Per column of ``values`` ``(F, k)``: the first time after which it stays within
    ``tolerance`` for good, or NaN when the last sample is outside. Samples not ``counted``
    (a failed robot's) are ignored."""
    outside = ~(values <= tolerance)  # NaN counts as outside
    if counted is not None:
        outside &= counted
    any_out = outside.any(axis=0)
    last_out = values.shape[0] - 1 - np.argmax(outside[::-1], axis=0)
    result = np.where(any_out, t[np.minimum(last_out + 1, t.size - 1)], t[0])
    return np.where(any_out & (last_out == t.size - 1), np.nan, result)


def verdicts(measures: Measures, tolerances: Tolerances, robots: Sequence[str],
             edges: Sequence[str]) -> list[Verdict]:
    """The verdict of every criterion that has a tolerance, per robot or edge (in
    registration order), judged from ``tolerances.after`` to the end (from the start for a
    criterion judged over the whole run)."""
    t = measures.samples.t
    after = t >= tolerances.after - 1e-9
    if not after.any():
        after = np.zeros_like(after)
        after[-1] = True
    out: list[Verdict] = []
    for name, criterion in CRITERIA.items():
        tolerance = tolerances.get(name)
        if tolerance is None or name not in measures.errors:
            continue
        values = measures.of(name)
        subjects = edges if criterion.subject == "edge" else robots
        if values.shape[1] == 0:
            continue
        at_least = criterion.bound == "at least"
        window = np.ones_like(after) if criterion.whole_run else after
        counted = measures.active(name)
        # An error must stay <= the tolerance, a clearance >= it: judge -clearance <= -tol.
        signed = -values if at_least else values
        tail = np.where(counted[window], signed[window], -np.inf)
        tail = np.where(np.isnan(tail), np.inf, tail)
        worst_at = tail.argmax(axis=0)
        worst = tail.max(axis=0)
        settle = settling_time(t, signed, -tolerance if at_least else tolerance, counted)
        times = t[window][worst_at]
        partners = criterion.partner(measures) if criterion.partner is not None else None
        rows = np.flatnonzero(window)[worst_at]
        judged = counted[window].any(axis=0)  # (once: per subject it was O(frames x m^2))
        worst = -worst if at_least else worst
        named = ([""] * len(subjects) if partners is None else
                 [robots[int(partners[rows[k], k])] for k in range(len(subjects))])
        if partners is not None and criterion.whole_run:
            worst, times = worst.copy(), times.astype(float)
            _closest_pass(measures.samples, worst, times, named, robots)
        for k, subject in enumerate(subjects):
            if not judged[k]:
                continue  # the robot or edge left the team before `after`: not judged
            out.append(Verdict(name, subject, float(worst[k]), float(values[-1, k]),
                               None if np.isnan(settle[k]) else float(settle[k]), tolerance,
                               at_least, criterion.whole_run, float(times[k]), named[k]))
    return out


def _closest_pass(samples: Samples, closest: np.ndarray, times: np.ndarray,
                  partners: list[str], robots: Sequence[str]) -> None:
    """Give the two robots of the run's closest pass (the engine's, over every step:
    :attr:`Samples.closest_gap`) that pass as their closest, with its exact step time, where
    the samples hold it no closer (in place): the samples hold it at the end of its interval,
    and not at all when the run stopped before the next sample."""
    gap, pair, time = samples.closest_gap, samples.closest_pair, samples.closest_time
    if gap is None or pair is None or time is None or samples.t.size == 0:
        return
    # A failed robot is not judged after it fails (its stopped body still counts for the
    # other): the sample that closes the pass's interval says who was active then.
    row = min(int(np.searchsorted(samples.t, time - 1e-9)), samples.t.size - 1)
    active = np.ones(len(robots), bool) if samples.active is None else samples.active[row]
    for k, other in (pair, pair[::-1]):
        if active[k] and gap <= closest[k]:
            closest[k], times[k], partners[k] = gap, time, robots[other]


@dataclass(frozen=True)
class Geometry:
    """True geometry of one instant around the true target, for the log's convenience fields."""

    radius: np.ndarray  # (B, n): |q_i - q_t|
    bearing: np.ndarray  # (B, n): phi_i
    bearing_rate: np.ndarray  # (B, n): phi_i-dot = (q~ x q~-dot) / r^2
    spacing_error: np.ndarray | None  # (B, n): e_i of (18), true bearings (None: no incidence)
    edge_error: np.ndarray  # (B, m): wrap(phi_i - phi_j - delta_ij)


def spacing_errors(edge_error: np.ndarray, incidence: RowSums, edge_active: np.ndarray | None,
                   active: np.ndarray | None) -> np.ndarray:
    """e_i of (18) from the edge errors ``(B, m)``: over the edges in force (a cut edge's
    robots keep no spacing: it saws between -pi and pi); NaN for a robot that failed."""
    kept = edge_error if edge_active is None else np.where(edge_active, edge_error, 0.0)
    summed = incidence.apply(kept)
    return summed if active is None else np.where(active, summed, np.nan)


def geometry(pose: np.ndarray, v: np.ndarray, target: np.ndarray, target_velocity: np.ndarray,
             edge_i: np.ndarray, edge_j: np.ndarray, delta: np.ndarray,
             incidence: RowSums | None, edge_active: np.ndarray | None = None,
             active: np.ndarray | None = None) -> Geometry:
    """The :class:`Geometry` of poses ``(B, n, 3)`` with commands ``v`` ``(B, n)``.

    ``target`` and ``target_velocity`` are ``(2,)``, or ``(2, B, 1)`` for a target of its own
    per row (:class:`escortctl.api.runs.Run` passes a run's frames as the rows); without the
    graph's ``incidence`` the spacing errors e_i are not computed (None). ``edge_active``
    ``(B, m)`` and ``active`` ``(B, n)``: the edges and robots in force (:func:`spacing_errors`);
    a cut edge's error is NaN."""
    dx = pose[..., 0] - target[0]
    dy = pose[..., 1] - target[1]
    r2 = dx * dx + dy * dy
    phi = np.arctan2(dy, dx)
    edge_error = wrap(phi[:, edge_i] - phi[:, edge_j] - delta)
    spacing = (None if incidence is None
               else spacing_errors(edge_error, incidence, edge_active, active))
    if edge_active is not None:
        edge_error = np.where(edge_active, edge_error, np.nan)
    return Geometry(np.sqrt(r2), phi, bearing_rate(dx, dy, r2, v, pose[..., 2],
                                                   target_velocity[0], target_velocity[1]),
                    spacing, edge_error)


def bearing_rate(dx: np.ndarray, dy: np.ndarray, r2: np.ndarray, v: np.ndarray,
                 heading: np.ndarray, target_vx: np.ndarray | float,
                 target_vy: np.ndarray | float) -> np.ndarray:
    """phi_i-dot of (16) at an instant: q~ x q~-dot / r_i^2, with q~ = (dx, dy) = q_i - q_t,
    r2 = |q~|^2 and q~-dot = v_i (cos theta_i, sin theta_i) - q_t-dot."""
    vx = v * np.cos(heading) - target_vx
    vy = v * np.sin(heading) - target_vy
    return (dx * vy - dy * vx) / r2


@dataclass(frozen=True)
class Twist:
    """A fundamental cycle whose edge errors wind a whole number of turns at the end."""

    cycle: str  # its robots, "r1-r2-...-r6"
    winding: int  # q: the edge errors around it sum to 2 pi q
    edges: int  # its length L; in a uniform twist every edge is off by 2 pi q / L
    continuous: bool = False  # the law read (18) on continuous bearings: no equilibrium

    def __str__(self) -> str:
        each = 2 * math.pi * abs(self.winding) / self.edges
        turns = "turn" if abs(self.winding) == 1 else "turns"
        lead = (f"cycle {self.cycle} ({self.edges} robots): its edge errors sum to "
                f"{self.winding:+d} {turns} at the end, so they cannot all reach 0 (one stays "
                f">= {each:.3g} rad, {math.degrees(each):.0f} deg)")
        if self.continuous:
            return (f"{lead}: with control.bearings: continuous this is no equilibrium, the "
                    "law unwinds it, and the run ended before it had")
        return (f"{lead} although every e_i can be: a twisted equilibrium of the wrapped law "
                "(18), which the paper's proof, on continuous bearings, does not reach (a tree "
                "graph has none)")


def windings(moved: Motion, edge_i: np.ndarray, edge_j: np.ndarray, sample: int = -1,
             ) -> tuple[Cycles, np.ndarray]:
    """The fundamental cycles of the graph in force at one sample and the winding number q of
    each.

    Around a cycle the bearing differences phi_i - phi_j sum to exactly zero (see
    :class:`escortctl.method.graph.Cycles`) and the spacings delta_ij to 0 mod 2 pi
    (validation checks it), so the wrapped edge errors wrap(phi_i - phi_j - delta_ij) of (17)
    sum to 2 pi q for an integer q. q = 0 in the desired formation; q != 0 is a topological
    obstruction: the errors cannot all reach zero without one of them crossing +-pi, and at
    least one stays 2 pi |q| / L or more on a cycle of length L. With e_i of (18) a signed sum
    of h over the edges at robot i, a uniform twist (every error 2 pi q / L) makes every
    e_i = 0, so it is an equilibrium of (28) too.

    Cut edges and the edges of failed robots are left out before the cycles are found, so
    the cycles that survive a failure are still measured. The cycles index the edges in force
    (``Cycles.edge_i``); nodes keep their indices.
    """
    from escortctl.method.graph import EdgeList, cycles

    n = moved.distance.shape[1]
    if moved.edge_error.shape[0] == 0:
        empty = np.zeros(0, dtype=np.int64)
        return cycles(EdgeList(n, empty, empty, np.zeros(0))), np.zeros(0)
    robots = moved.robot_active[sample]
    kept = np.flatnonzero(moved.edge_active[sample] & robots[edge_i] & robots[edge_j])
    basis = cycles(EdgeList(n, edge_i[kept], edge_j[kept], np.ones(kept.size)))
    return basis, np.rint(basis.sums(moved.edge_error[sample, kept]) / (2 * math.pi))


#: Cycles longer than this are named by their first and last robots only.
NAMED_UP_TO = 12


def twists(moved: Motion, ids: Sequence[str], edge_i: np.ndarray,
           edge_j: np.ndarray) -> list[Twist]:
    """The twisted fundamental cycles at the last sample (none on a tree or in the desired
    formation)."""
    return twisted(*windings(moved, edge_i, edge_j), ids)


def twisted(basis: Cycles, q: np.ndarray, ids: Sequence[str], continuous: bool = False,
            ) -> list[Twist]:
    """The cycles of ``basis`` whose winding number ``q`` is not zero, named by their robots
    (``continuous``: of a run whose law read (18) on continuous bearings)."""
    out = []
    for k in np.flatnonzero(q != 0).tolist():
        nodes = basis.nodes_of(k)
        start = nodes.index(min(nodes))  # named from its first robot, same direction
        nodes = nodes[start:] + nodes[:start]
        names = [ids[v] for v in [*nodes, nodes[0]]]
        if len(nodes) > NAMED_UP_TO:
            names = [*names[:3], "...", *names[-2:]]
        out.append(Twist("-".join(names), int(q[k]), len(nodes), continuous))
    return out


#: Robots closer than this fraction of R are on one point (or of the chord between
#: neighbours of the team evenly spaced on the circle, for teams where that is smaller).
ONE_POINT_OF_RADIUS = 0.01
ONE_POINT_OF_SPACING = 0.1


def one_point(radius: float, n: int) -> float:
    """How close two robots' centres (beyond their bodies) are to count as on one point: 1 %
    of R, and at most a tenth of the chord 2 R sin(pi / n) between neighbours of n robots evenly
    spaced on the circle (2.5 cm for 1,000 robots on R = 40 m, where 1 % of R would call the
    desired formation itself one point)."""
    chord = 2.0 * radius * math.sin(math.pi / n) if n >= 2 else radius
    return min(ONE_POINT_OF_RADIUS * radius, ONE_POINT_OF_SPACING * chord)


#: The most pairs of nearby robots :func:`collocated` compares in numpy (robots in the same or
#: neighbouring cells of its grid): beyond it (a large team crowded on a few points) a k-d
#: tree finds them, whose import (scipy.spatial, with scipy.sparse) costs 0.3 s.
GRID_PAIRS = 2_000_000


def collocated(position: np.ndarray, radius: float, body: np.ndarray | None = None,
               active: np.ndarray | None = None) -> list[list[int]]:
    """Groups of robots on one point at one sample (``position`` is ``(n, 2)``): closer than
    :func:`one_point` (plus their bodies' radii summed, when they have bodies).

    Twisted states with q = -1 put a whole ring on one point, and others pairs and triples:
    the winding says the spacing cannot be met, this says what the robots physically did.

    A group is a robot and every other robot within that distance of it that no group formed
    before holds, so that a group never spans more than twice the distance: closeness chained
    from robot to robot would call a crowded ring of robots a few centimetres apart one point
    metres across. Robots found the groups in the order of their nearest neighbour's
    distance, closest first (ties in scenario order): robots that coincide found a group
    before a robot near its edge could take some of them and leave the others out. A robot
    with no other within the distance is in no group, and the robots a search finds join at
    once. Groups are listed by their first robot, each in scenario order.

    The neighbours within reach are found on a grid of cells as wide as the largest reach
    (a robot's are in its own cell or the 8 around it), in numpy, which needs no scipy
    (``scipy.spatial``'s import, with ``scipy.sparse``, took 0.3 s of a twisted 1,000-robot
    run's end); where that would compare more than :data:`GRID_PAIRS` pairs (many robots on
    few points), with a k-d tree (:func:`_collocated_by_tree`). The two give the same groups
    (``tests/test_judged.py`` compares them), but for nearest distances equal to the last bit
    that each computes in its own way (the grid ``np.hypot``, the tree its own square root).
    """
    n = position.shape[0]
    keep = np.ones(n, bool) if active is None else np.asarray(active, bool)
    index = np.flatnonzero(keep)
    if index.size < 2:
        return []
    base = one_point(radius, n)
    bodies = np.zeros(n) if body is None else np.asarray(body, float)
    largest = float(bodies[index].max())
    points = np.ascontiguousarray(position[index], dtype=float)
    reach = base + bodies[index] + largest  # a partner of robot k is within this
    within = _within_grid(points, float(reach.max()))
    if within is None:
        return _collocated_by_tree(points, index, reach, base, bodies)
    first, other = within  # every pair of robots that may be within reach, both ways round
    gap = np.hypot(points[other, 0] - points[first, 0], points[other, 1] - points[first, 1])
    nearest = np.full(index.size, np.inf)
    np.minimum.at(nearest, first, gap)
    by_robot = np.argsort(first, kind="stable")
    starts = np.searchsorted(first[by_robot], np.arange(index.size + 1))

    def partners(k: int) -> tuple[np.ndarray, np.ndarray]:
        mine = by_robot[starts[k]:starts[k + 1]]
        return other[mine], gap[mine]

    return _groups(nearest, reach, index, base, bodies, partners)


def _groups(nearest: np.ndarray, reach: np.ndarray, index: np.ndarray, base: float,
            bodies: np.ndarray, partners: Callable[[int], tuple[np.ndarray, np.ndarray]],
            ) -> list[list[int]]:
    """:func:`collocated`'s groups, founded in the order of each robot's ``nearest``
    neighbour's distance (those within their ``reach``), ``partners(k)`` giving the robots
    within reach of robot k (other than k) and their distances to it."""
    candidates = np.flatnonzero(nearest < reach)
    candidates = candidates[np.argsort(nearest[candidates], kind="stable")]
    grouped = np.zeros(index.size, bool)
    groups = []
    for k in candidates.tolist():
        if grouped[k]:
            continue
        near, distance = partners(k)
        near = near[~grouped[near] & (distance < base + bodies[index[k]] + bodies[index[near]])]
        if near.size:
            grouped[near] = grouped[k] = True
            groups.append(sorted(int(v) for v in index[[k, *near.tolist()]]))
    return sorted(groups)


def _within_grid(points: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Every pair (i, j), i != j, of ``points`` in the same or neighbouring cells of a grid of
    cells a little wider than ``reach`` (so that two points within ``reach`` are never two
    cells apart), as two index arrays; None when they would be more than
    :data:`GRID_PAIRS` (or the grid is degenerate)."""
    width = reach * (1.0 + 1e-6)
    if not (width > 0.0 and np.isfinite(points).all()):
        return None
    cell = np.floor(points / width)
    if np.abs(cell).max() >= 2.0**31:  # (cells as int64 keys: at most 2^31 a side)
        return None
    cell = cell.astype(np.int64)
    key = (cell[:, 0] << 32) + cell[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    firsts, others = [], []
    pairs = 0
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            wanted = key + (dx << 32) + dy
            lo = np.searchsorted(sorted_key, wanted, side="left")
            hi = np.searchsorted(sorted_key, wanted, side="right")
            count = hi - lo
            pairs += int(count.sum())
            if pairs > GRID_PAIRS:
                return None
            first = np.repeat(np.arange(points.shape[0]), count)
            offset = np.arange(first.size) - np.repeat(np.cumsum(count) - count, count)
            other = order[np.repeat(lo, count) + offset]
            firsts.append(first)
            others.append(other)
    first, other = np.concatenate(firsts), np.concatenate(others)
    apart = first != other
    return first[apart], other[apart]


def _collocated_by_tree(points: np.ndarray, index: np.ndarray, reach: np.ndarray, base: float,
                        bodies: np.ndarray) -> list[list[int]]:
    """:func:`collocated` with a k-d tree: each robot's nearest neighbour (O(n log n)), then
    one ball search per robot that founds a group, so that a whole team on one point costs one
    search."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    nearest, _ = tree.query(points, k=2)

    def partners(k: int) -> tuple[np.ndarray, np.ndarray]:
        near = np.asarray(tree.query_ball_point(points[k], reach[k]), dtype=np.int64)
        near = near[near != k]
        return near, np.hypot(*(points[near] - points[k]).T)

    return _groups(nearest[:, 1], reach, index, base, bodies, partners)


def edge_names(ids: Sequence[str], edge_i: np.ndarray, edge_j: np.ndarray) -> list[str]:
    """"i-j" for every edge, the subjects of the spacing criterion."""
    return [f"{ids[i]}-{ids[j]}" for i, j in zip(edge_i.tolist(), edge_j.tolist(), strict=True)]
