"""The check criteria, each declared once: the registry every report reads.

A :class:`Criterion` names what it measures and how to show it: its unit, the heading of its
column in ``escortctl run``'s table, whether it judges each robot or each edge, the function
that measures it from the run's :class:`Motion`, and the plot panel that draws it. The run
summary's columns and verdict lines, ``check``'s text, JSON and JUnit reports, a sweep's
``results.csv`` columns and ``summary.md``, ``compare``'s rows and the plot panels all iterate
:data:`CRITERIA`, in registration order (``analyze`` predicts the paper's four, by name).

The four criteria of the paper are registered below: the radius error (15), the angular-velocity
error (16), the spacing error (17) and the estimation error. To add one, register it (here the
heading's angle to the circle's tangent, for w_d > 0)::

    import numpy as np
    from escortctl.evaluation import criteria
    from escortctl.method.angles import wrap

    criteria.register(criteria.Criterion(
        "heading_error", "rad", "heading rad", "robot",
        lambda m: np.abs(wrap(m.samples.pose[..., 2] - m.bearing - np.pi / 2)),
        tolerance=0.3))

Give it ``panel="heading"`` for a plot panel of its own (its error per robot or edge, the
tolerance and the settling time, drawn by :func:`escortctl.reports.plot.criterion_errors`).

Its tolerance: a scenario gives tolerances in its ``criteria:`` section, whose pydantic model
(:class:`escortctl.scenario.model.Criteria`) has one optional field per criterion registered
when the model is built (at its first import; ``description`` and ``quantity`` give the field's
text and units). A criterion registered later is not a field there and takes its tolerance
from ``tolerance=`` here (None: not checked unless the scenario gives one). :func:`tolerances`
merges the two; a scenario's value wins.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Literal

import numpy as np

from escortctl.problem import Tolerances

if TYPE_CHECKING:
    from escortctl.evaluation.samples import Samples


@dataclass(frozen=True)
class Motion:
    """What the criteria measure: the run's geometry around the true target at every sample.

    Arrays are ``(F, n)`` per robot or ``(F, m)`` per edge; ``desired_*`` are R and w_d.
    """

    samples: Samples
    desired_radius: float  # R
    desired_angular_velocity: float  # w_d
    distance: np.ndarray  # r_i = |q_i - q_t|, (F, n)
    bearing: np.ndarray  # phi_i, (F, n)
    bearing_rate: np.ndarray  # phi_i-dot, (F, n)
    edge_difference: np.ndarray  # wrap(phi_i - phi_j), (F, m)
    edge_error: np.ndarray  # wrap(phi_i - phi_j - delta_ij), signed, (F, m)
    robot_active: np.ndarray  # (F, n): robots still in the team
    edge_active: np.ndarray  # (F, m): edges still in force


Subject = Literal["robot", "edge"]
#: The kind of the tolerance's value, for the units a scenario may write it in.
Quantity = Literal["number", "angle", "angular rate"]
Bound = Literal["at most", "at least"]


@dataclass(frozen=True)
class Criterion:
    """One check criterion: a non-negative error per robot or edge and sample."""

    name: str  # as in the scenario's criteria: and in every report
    unit: str
    heading: str  # its column in the run summary's table
    subject: Subject  # judged per robot or per edge ("i-j")
    measure: Callable[[Motion], np.ndarray | None]  # (F, n) or (F, m); None: not measured
    panel: str | None = None  # the plot panel that draws it (None: none)
    tolerance: float | None = None  # when the scenario gives none (None: not checked)
    description: str = ""  # its tolerance field in a scenario's criteria: (the schema's text)
    quantity: Quantity = "number"  # how a scenario may write the tolerance (deg for angles)
    #: "at most": the measure must stay <= the tolerance (an error); "at least": >= it (a
    #: clearance, such as the gap between robots).
    bound: Bound = "at most"
    #: Judged over the whole run (a collision in the transient is a collision), not only from
    #: ``criteria.after`` on.
    whole_run: bool = False
    #: For a measure between two robots: the other robot of each value, ``(F, n)`` indices.
    partner: Callable[[Motion], np.ndarray] | None = None
    #: Measured only when it is judged (its tolerance set): a measure that costs far more than
    #: the others (a nearest-neighbour search of every sample) and that nothing else needs.
    on_demand: bool = False
    #: The largest value the measure can take (a wrapped angle's pi), if it is bounded: a
    #: tolerance of "at most" this much could never fail, so a scenario's is refused (a
    #: tolerance in degrees typed as rad, spacing: 5, would pass every run).
    largest: float | None = None


_REGISTRY: dict[str, Criterion] = {}
#: Every registered criterion by name, in registration order (read-only; see :func:`register`).
CRITERIA: Mapping[str, Criterion] = MappingProxyType(_REGISTRY)


def register(criterion: Criterion) -> Criterion:
    """Add ``criterion`` to :data:`CRITERIA`; a name can be registered once."""
    if criterion.name in _REGISTRY:
        raise ValueError(f"a criterion named {criterion.name!r} is registered already")
    if criterion.subject not in ("robot", "edge"):
        raise ValueError(f"criterion {criterion.name!r}: subject must be 'robot' or 'edge'")
    _REGISTRY[criterion.name] = criterion
    return criterion


def unregister(name: str) -> None:
    """Remove a criterion added with :func:`register` (tests that add a toy one use it)."""
    del _REGISTRY[name]


def tolerances(given: Tolerances) -> Tolerances:
    """The tolerances a run is judged by: the scenario's, then each registered criterion's own
    ``tolerance`` where the scenario gives none."""
    bounds = dict(given.bounds)
    for name, criterion in _REGISTRY.items():
        if bounds.get(name) is None and criterion.tolerance is not None:
            bounds[name] = criterion.tolerance
    return Tolerances(given.after, bounds)


def _estimation_error(m: Motion) -> np.ndarray:
    s = m.samples
    return np.linalg.norm(s.estimate - s.target[:, None, :], axis=-1)


register(Criterion("radius", "m", "|r-R| m", "robot",
                   lambda m: np.abs(m.distance - m.desired_radius), panel="radius",
                   description="m, |r_i - R| (15)"))
register(Criterion("angular_velocity", "rad/s", "|phi'-w_d| rad/s", "robot",
                   lambda m: np.abs(m.bearing_rate - m.desired_angular_velocity),
                   panel="angular-velocity", description="rad/s, |phi_i-dot - w_d| (16)",
                   quantity="angular rate"))
register(Criterion("spacing", "rad", "spacing rad", "edge", lambda m: np.abs(m.edge_error),
                   panel="spacing", description="rad, |wrap(phi_i - phi_j - delta_ij)| (17), "
                                                "below pi",
                   quantity="angle", largest=math.pi))
register(Criterion("estimation", "m", "|q_it-q_t| m", "robot", _estimation_error,
                   panel="estimation", description="m, ||q_it - q_t||"))
register(Criterion("separation", "m", "closest m", "robot", lambda m: m.samples.clearance,
                   panel="separation", bound="at least", whole_run=True, on_demand=True,
                   partner=lambda m: m.samples.nearest,
                   description="m, the smallest gap between two robots' bodies (centre "
                               "distance minus both radii; the centre distance for points) "
                               "over the whole run, every step: a floor, not an error; 0 "
                               "(no contact) when robots have bodies and none is given"))
