"""The scenario model: what a scenario file may say, validated by pydantic.

This module checks structure, types and ranges of each field on its own. Checks that relate
fields to each other (ids that exist, a connected graph, consistent spacings, Assumption 3)
need the whole scenario and live in :mod:`escortctl.scenario.compile`.

Numbers may be written as constant expressions (``pi/2``, ``2*speed``); the scenario's
``params`` are passed in the validation context under ``"params"``. Trajectory components are
expressions of ``t`` and are kept as checked text; :mod:`escortctl.scenario.target` declares the
target's sections and compiles them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    WithJsonSchema,
    create_model,
    model_validator,
)
from pydantic_core import PydanticCustomError

from escortctl.evaluation.criteria import CRITERIA
from escortctl.method import hfunction
from escortctl.scenario.fields import (
    ANGLE_SCHEMA,
    NUMBER_SCHEMA,
    Angle,
    AngularRate,
    Model,
    NonNegative,
    Number,
    Positive,
    RobotId,
    to_angle,
    to_id,
    to_number,
)
from escortctl.scenario.target import TARGET_KINDS

#: A robot's body radius, m: at most a kilometre (a larger one is a typo, and sums of radii
#: near the largest float overflowed into gaps of -inf).
BodyRadius = Annotated[NonNegative, Field(le=1000.0)]


class Robot(Model):
    """A robot's id and initial pose q_i(0) = (x, y) in m and heading theta_i(0) in rad."""

    id: RobotId = Field(description="unique among the robots")
    x: Number = Field(description="m")
    y: Number = Field(description="m")
    theta: Angle = Field(0.0, description="initial heading")
    radius: BodyRadius | None = Field(
        None, description="m, the robot's body (a disc); default: team.radius")


#: The largest team: refused at its line before any matrix is built (validating a ring of a
#: million robots takes about 4 s and 0.8 GB; ten million took 45 s before this bound).
MAX_ROBOTS = 1_000_000


class RandomRobots(Model):
    """``count`` robots with ids r1..rN at uniformly random poses in ``box``, from ``seed``."""

    count: Annotated[int, Field(ge=1, le=MAX_ROBOTS, strict=True)] = Field(
        description="robots r1..rN, headings uniform in [-pi, pi)")
    seed: Annotated[int, Field(ge=0, strict=True)] = Field(
        0, description="seeds the positions and headings")
    box: Annotated[tuple[Number, Number, Number, Number], AfterValidator(_box_ordered)] = Field(
        description="[xmin, xmax, ymin, ymax] in m")


def _box_ordered(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    xmin, xmax, ymin, ymax = box
    if not (xmin < xmax and ymin < ymax):
        raise PydanticCustomError(
            "box", "box must be [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax")
    return box


def _nonzero_rate(value: float) -> float:
    if value == 0:
        raise PydanticCustomError(
            "mission", "angular_velocity (w_d) must be nonzero: the robots must orbit")
    return value


def _robots_kind(value: Any) -> str | None:
    # (A dict when validating, the model when serialising: to_dict, escortctl show.)
    if isinstance(value, list):
        return "robot list"
    if isinstance(value, dict | RandomRobots):
        return "random robots"
    return None


#: Tags that pydantic puts into error locations; they are not keys of the file.
UNION_TAGS = {"robot list", "random robots", "even spacing", "spacing list"}

Robots = Annotated[
    Annotated[list[Robot], Tag("robot list"), Field(min_length=1, max_length=MAX_ROBOTS)]
    | Annotated[RandomRobots, Tag("random robots")],
    Discriminator(
        _robots_kind,
        custom_error_type="robots",
        custom_error_message="robots must be a list of {id, x, y, theta} or a mapping "
        "{count, seed, box}",
    ),
]


def _edge(value: Any, info: ValidationInfo) -> Any:
    if not isinstance(value, list | tuple) or len(value) not in (2, 3):
        raise PydanticCustomError(
            "edge", "an edge is [i, j] or [i, j, weight], e.g. [r1, r2] or [r1, r2, 0.5]")
    i, j = (to_id(v) for v in value[:2])
    if not (isinstance(i, str) and isinstance(j, str)):
        raise PydanticCustomError("edge", "the first two items of an edge are robot ids")
    weight = to_number(value[2], info) if len(value) == 3 else 1.0
    if not isinstance(weight, float):
        raise PydanticCustomError("edge", "an edge's weight must be a number")
    if weight <= 0:
        raise PydanticCustomError("edge", "an edge's weight a_ij must be > 0 (got {w})",
                                  {"w": weight})
    return (i, j, weight)


def _spacing_edge(value: Any, info: ValidationInfo) -> Any:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise PydanticCustomError(
            "spacing", "a spacing is [i, j, delta_ij], e.g. [r1, r2, 2*pi/3]")
    i, j = (to_id(v) for v in value[:2])
    if not (isinstance(i, str) and isinstance(j, str)):
        raise PydanticCustomError("spacing", "the first two items of a spacing are robot ids")
    delta = to_angle(value[2], info)
    if not isinstance(delta, float):
        raise PydanticCustomError("spacing", "delta_ij must be a number (rad)")
    return (i, j, delta)


Edge = Annotated[
    tuple[str, str, float],
    BeforeValidator(_edge),
    WithJsonSchema({"type": "array", "minItems": 2, "maxItems": 3,
                    "prefixItems": [{"type": ["string", "integer"]},
                                    {"type": ["string", "integer"]}, NUMBER_SCHEMA],
                    "description": "[i, j] or [i, j, weight a_ij]"}),
]
SpacingEdge = Annotated[
    tuple[str, str, float],
    BeforeValidator(_spacing_edge),
    WithJsonSchema({"type": "array", "minItems": 3, "maxItems": 3,
                    "prefixItems": [{"type": ["string", "integer"]},
                                    {"type": ["string", "integer"]}, ANGLE_SCHEMA],
                    "description": "[i, j, delta_ij] (rad, or degrees as 72deg)"}),
]


def _spacing_kind(value: Any) -> str | None:
    if isinstance(value, str):
        return "even spacing"
    if isinstance(value, list):
        return "spacing list"
    return None


Spacing = Annotated[
    Annotated[Literal["even"], Tag("even spacing")]
    | Annotated[list[SpacingEdge], Tag("spacing list")],
    Discriminator(
        _spacing_kind,
        custom_error_type="spacing",
        custom_error_message="spacing must be 'even' or a list of [i, j, delta_ij]",
    ),
]


class Graph(Model):
    """The undirected robot graph G with symmetric weights a_ij (Assumption 1).

    Give exactly one of ``edges``, ``topology`` (over the robots in list order) or
    ``adjacency`` (an n x n matrix in list order).
    """

    edges: list[Edge] | None = Field(
        None, description="undirected edges, a_ij = a_ji = weight (default 1)")
    topology: Literal["path", "ring", "complete", "star"] | None = Field(
        None, description="edges over the robots in list order; star: the first robot is the "
                          "centre")
    adjacency: list[list[NonNegative]] | None = Field(
        None, description="the n x n matrix A in robot order: symmetric, zero diagonal")
    weight: Positive = Field(1.0, description="a_ij of every edge of a topology")

    @model_validator(mode="after")
    def _one_form(self) -> Graph:
        given = [k for k in ("edges", "topology", "adjacency") if getattr(self, k) is not None]
        if len(given) != 1:
            raise PydanticCustomError(
                "graph", "give exactly one of edges, topology or adjacency (got {got})",
                {"got": ", ".join(given) or "none"})
        if self.weight != 1.0 and self.topology is None:
            raise PydanticCustomError("graph", "weight applies only to a topology")
        return self


class _TargetBase(Model):
    """The target's motion and which robots sense it (a_i0 > 0)."""

    @model_validator(mode="after")
    def _one_motion(self) -> _TargetBase:
        given = [key for key in TARGET_KINDS if getattr(self, key) is not None]
        if len(given) != 1:
            raise PydanticCustomError("target", "give exactly one of {kinds}",
                                      {"kinds": " or ".join(TARGET_KINDS)})
        return self


#: One optional section per target-motion kind of :data:`~escortctl.scenario.target.TARGET_KINDS`
#: (exactly one must be given), then the links.
Target = create_model(
    "Target",
    __base__=_TargetBase,
    __doc__=_TargetBase.__doc__,
    __module__=__name__,
    **{key: (kind.section | None, Field(None, description=kind.description))
       for key, kind in TARGET_KINDS.items()},
    links=(Annotated[dict[RobotId, Positive], Field(min_length=1)],
           Field(description="a_i0 > 0 for every robot that receives the target's state")),
)


class Mission(Model):
    """Radius R (15), circular velocity w_d (16) and spacings delta_ij (17)."""

    radius: Positive = Field(description="R (m)")
    angular_velocity: Annotated[AngularRate, AfterValidator(_nonzero_rate)] = Field(
        description="w_d (rad/s, or deg/s as -86deg/s); > 0 is counter-clockwise")
    spacing: Spacing = Field(
        "even", description="'even', or [i, j, delta_ij] for every graph edge")


class HFunction(Model):
    """The spacing function h of (18)-(20), bounded by ``gain`` = h0 (Assumption 2)."""

    kind: Literal[hfunction.names()] = Field(  # type: ignore[valid-type]  # the h registry
        "tanh", description=hfunction.describe() + "; each bounded by h0, odd, increasing "
                            "(Assumption 2)")
    gain: Annotated[AngularRate, Field(gt=0)] = Field(
        0.8, description="h0, the bound of |h| (rad/s)")


class Control(Model):
    """Gains of the control law (19)-(28)."""

    k1: Positive = Field(5.0, description="k1 of (19): the radius error decays at this rate")
    k2: Positive = Field(5.0, description="k2 of (28): heading-error gain")
    k3: Positive = Field(2.0, description="k3 of (28): weight of the radius error")
    h: HFunction = HFunction()
    bearings: Literal["wrapped", "continuous"] = Field(
        "wrapped", description="how e_i of (18) reads the bearings: wrapped: each edge term "
        "wrapped into [-pi, pi) (the physical spacing error; graphs with cycles have twisted "
        "equilibria); continuous: each bearing lifted over time and the raw differences "
        "summed, as the paper's proof reads (18) (no twisted equilibria; "
        "docs/twisted-states.md)")


class Velocity(Model):
    """How each robot obtains the target velocity its controller uses."""

    method: Literal["tracking-differentiator", "estimator", "exact"] = Field(
        "tracking-differentiator", description="the target velocity the controller uses: the "
        "tracking differentiator (8) on q_it, q_it-dot from (5), or the true velocity (an "
        "oracle baseline)")
    speed: Positive = Field(100.0, description="gamma in (8)")
    form: Literal["fhan", "sign"] = Field(
        "fhan", description="fhan: Han's discrete tracking differentiator; sign: (8) literally")


class Estimation(Model):
    """The distributed estimator (4)-(5) and the velocity estimate."""

    gain: Positive = Field(5.0, description="Gamma_i = gain * I2 in (5); the estimate "
                                            "converges at this rate")
    initial: tuple[Number, Number] = Field((0.0, 0.0), description="q_it(0) of every robot (m)")
    velocity: Velocity = Velocity()


class Simulation(Model):
    """Fixed-step simulation settings."""

    duration: Positive = Field(20.0, description="s; a whole number of steps")
    dt: Positive = Field(0.001, description="s")
    log_rate: Positive = Field(50.0, description="Hz written to the log; 1/dt must be a whole "
                                                 "multiple of it")


_TOLERANCE_TYPES = {"number": Number, "angle": Angle, "angular rate": AngularRate}


def _below(largest: float, unit: str) -> Any:
    """A tolerance's check that it is below the largest value its measure can take
    (:attr:`~escortctl.evaluation.criteria.Criterion.largest`): one at or above it would pass
    every run."""

    def check(value: float) -> float:
        if value >= largest:
            raise PydanticCustomError(
                "number", "{value} {unit} could never fail: the measure is at most {largest} "
                "{unit}; write it in {unit} (0.05) or in degrees (3deg)",
                {"value": f"{value:g}", "unit": unit, "largest": f"{largest:.4g}"})
        return value

    return check

#: Tolerances that must hold from ``after`` to the end of the run: one optional field per
#: criterion of the registry (:data:`escortctl.evaluation.criteria.CRITERIA`).
Criteria = create_model(
    "Criteria",
    __base__=Model,
    __doc__="Tolerances that must hold from ``after`` to the end of the run; omit one to skip it.",
    __module__=__name__,
    after=(NonNegative, Field(0.0, description="s; every tolerance must hold from here to the "
                                               "end")),
    # (a floor may be 0, "no contact"; an error's tolerance must leave room above 0)
    **{name: (Annotated[_TOLERANCE_TYPES[c.quantity],
                        Field(ge=0) if c.bound == "at least" else Field(gt=0),
                        *([] if c.largest is None else [AfterValidator(_below(c.largest, c.unit))])]
              | None, Field(None, description=c.description or None))
       for name, c in CRITERIA.items()},
)


class Disturbances(Model):
    """Imperfect sensing and links; every draw comes from one generator seeded by ``seed``."""

    seed: Annotated[int, Field(ge=0, strict=True)] = Field(
        0, description="seeds the run's random generator (one per batch member); written into "
                       "the log")
    position_noise: NonNegative = Field(0.0, description="m, std of each robot's measurement "
                                        "of its own position")
    heading_noise: Annotated[Angle, Field(ge=0)] = Field(
        0.0, description="rad, std of each robot's heading measurement")
    target_noise: NonNegative = Field(0.0, description="m, std of the linked robots' "
                                      "measurement of the target")
    packet_loss: Annotated[Number, Field(ge=0, lt=1)] = Field(
        0.0, description="probability that a message on a link is lost in a step; the "
                         "receiver keeps the last value it got")
    delay: NonNegative = Field(0.0, description="s, latency on every link (whole steps)")


class Actuators(Model):
    """Actuator limits: commands are clipped to them, and the clipped steps are counted."""

    v_max: Positive | None = Field(None, description="m/s, bound on |v|")
    w_max: Annotated[AngularRate, Field(gt=0)] | None = Field(
        None, description="rad/s, bound on |w|")


class Failure(Model):
    """A robot that stops and drops out of the graph at time ``at``."""

    robot: RobotId
    at: NonNegative = Field(description="s")


class Team(Model):
    """What every robot of the team shares."""

    radius: BodyRadius = Field(
        0.0, description="m, the body radius of every robot that gives none of its own; two "
                         "robots collide when their centres are closer than the sum of their "
                         "radii (0: points, whose distance is still measured)")


class Scenario(Model):
    """A whole scenario file."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, title="escortctl scenario",
        json_schema_extra={"$schema": "https://json-schema.org/draft/2020-12/schema"},
    )

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.\-]+$")] = (
        Field(description="the scenario's name; the default log is runs/<name>.mcap"))
    description: str = Field("", description="free text")
    # (Factories written in Python: pydantic reads a factory's signature, and reading a
    # builtin's, dict's or list's, compiles tokenize's patterns, 3 ms of every command.)
    params: dict[str, float] = Field(
        default_factory=lambda: {}, description="named constants usable in every expression; each "
        "may use the ones before it; t, pi, e, deg and function names are reserved")
    robots: Robots
    team: Team = Team()
    graph: Graph
    target: Target
    mission: Mission
    control: Control = Control()
    estimation: Estimation = Estimation()
    simulation: Simulation = Simulation()
    criteria: Criteria = Criteria()
    disturbances: Disturbances = Disturbances()
    actuators: Actuators = Actuators()
    failures: list[Failure] = Field(default_factory=lambda: [])


def json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (what ``escortctl schema`` prints)."""
    return Scenario.model_json_schema(mode="validation")
