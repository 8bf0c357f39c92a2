"""The scenario model: what a scenario file may say, validated by pydantic.

This module checks structure, types and ranges of each field on its own. Checks that relate
fields to each other (ids that exist, a connected graph, consistent spacings, Assumption 3)
need the whole scenario and live in :mod:`escortctl.scenario.loader`.

Numbers may be written as constant expressions (``pi/2``, ``2*speed``); the scenario's
``params`` are passed in the validation context under ``"params"``. Trajectory components are
expressions of ``t`` and are kept as checked text; :mod:`escortctl.scenario.target` compiles them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import PydanticCustomError

from escortctl.method import hfunction
from escortctl.scenario import expressions
from escortctl.scenario.errors import ExpressionError


def _params(info: ValidationInfo) -> dict[str, float]:
    return (info.context or {}).get("params", {})


def _expression_error(exc: ExpressionError) -> PydanticCustomError:
    return PydanticCustomError("expression", "{why}", {"why": str(exc), "column": exc.column or 0})


def _to_number(value: Any, info: ValidationInfo) -> Any:
    if isinstance(value, bool):
        raise PydanticCustomError("number", "expected a number or a constant expression, got "
                                  "{got}", {"got": str(value)})
    if isinstance(value, str | int | float):
        try:
            return expressions.constant(value, _params(info))
        except ExpressionError as exc:
            raise _expression_error(exc) from None
    return value  # let pydantic report the wrong type


def _to_time_expression(value: Any, info: ValidationInfo) -> Any:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return repr(float(value))
    if isinstance(value, str):
        try:
            return expressions.check_time_expression(value, _params(info))
        except ExpressionError as exc:
            raise _expression_error(exc) from None
    return value


def _to_id(value: Any) -> Any:
    # Unquoted YAML ids such as 1 arrive as ints; ids are strings.
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    return value


_NUMBER_SCHEMA = {
    "anyOf": [
        {"type": "number"},
        {"type": "string", "description": "constant expression, e.g. pi/2 or 2*speed"},
    ]
}

#: A number, or a constant expression of ``pi``, ``e`` and the params.
Number = Annotated[float, BeforeValidator(_to_number), WithJsonSchema(_NUMBER_SCHEMA)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
#: An expression of time ``t`` (s), kept as checked text.
TimeExpression = Annotated[
    str,
    BeforeValidator(_to_time_expression),
    WithJsonSchema({"anyOf": [{"type": "number"},
                              {"type": "string", "description": "expression of t, e.g. 2*t"}]}),
]
RobotId = Annotated[
    str,
    BeforeValidator(_to_id),
    Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$"),
]


class Model(BaseModel):
    """Base of every scenario section: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Robot(Model):
    """A robot's id and initial pose q_i(0) = (x, y) in m and heading theta_i(0) in rad."""

    id: RobotId
    x: Number
    y: Number
    theta: Number = 0.0


class RandomRobots(Model):
    """``count`` robots with ids r1..rN at uniformly random poses in ``box``, from ``seed``."""

    count: Annotated[int, Field(ge=1, le=10_000_000, strict=True)]
    seed: Annotated[int, Field(ge=0, strict=True)] = 0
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
    if isinstance(value, list):
        return "robot list"
    if isinstance(value, dict):
        return "random robots"
    return None


#: Tags that pydantic puts into error locations; they are not keys of the file.
UNION_TAGS = {"robot list", "random robots", "even spacing", "spacing list"}

Robots = Annotated[
    Annotated[list[Robot], Tag("robot list"), Field(min_length=1)]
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
    i, j = (_to_id(v) for v in value[:2])
    if not (isinstance(i, str) and isinstance(j, str)):
        raise PydanticCustomError("edge", "the first two items of an edge are robot ids")
    weight = _to_number(value[2], info) if len(value) == 3 else 1.0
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
    i, j = (_to_id(v) for v in value[:2])
    if not (isinstance(i, str) and isinstance(j, str)):
        raise PydanticCustomError("spacing", "the first two items of a spacing are robot ids")
    delta = _to_number(value[2], info)
    if not isinstance(delta, float):
        raise PydanticCustomError("spacing", "delta_ij must be a number (rad)")
    return (i, j, delta)


Edge = Annotated[
    tuple[str, str, float],
    BeforeValidator(_edge),
    WithJsonSchema({"type": "array", "minItems": 2, "maxItems": 3,
                    "prefixItems": [{"type": ["string", "integer"]},
                                    {"type": ["string", "integer"]}, _NUMBER_SCHEMA],
                    "description": "[i, j] or [i, j, weight a_ij]"}),
]
SpacingEdge = Annotated[
    tuple[str, str, float],
    BeforeValidator(_spacing_edge),
    WithJsonSchema({"type": "array", "minItems": 3, "maxItems": 3,
                    "prefixItems": [{"type": ["string", "integer"]},
                                    {"type": ["string", "integer"]}, _NUMBER_SCHEMA],
                    "description": "[i, j, delta_ij] (rad)"}),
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

    edges: list[Edge] | None = None
    topology: Literal["path", "ring", "complete", "star"] | None = None
    adjacency: list[list[NonNegative]] | None = None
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


class Trajectory(Model):
    """The target's position q_t(t) = (x(t), y(t)) in m, as expressions of t in s."""

    x: TimeExpression
    y: TimeExpression


Waypoint = Annotated[tuple[Number, Number, Number], Field(description="[t, x, y]")]


class Target(Model):
    """The target's motion and which robots sense it (a_i0 > 0)."""

    trajectory: Trajectory | None = None
    waypoints: Annotated[list[Waypoint], Field(min_length=2)] | None = Field(
        None, description="[[t, x, y], ...]: a C2 cubic spline through timed points")
    links: Annotated[dict[RobotId, Positive], Field(min_length=1)] = Field(
        description="a_i0 > 0 for every robot that receives the target's state")

    @model_validator(mode="after")
    def _one_motion(self) -> Target:
        if (self.trajectory is None) == (self.waypoints is None):
            raise PydanticCustomError("target", "give exactly one of trajectory or waypoints")
        return self


class Mission(Model):
    """Radius R (15), circular velocity w_d (16) and spacings delta_ij (17)."""

    radius: Positive = Field(description="R (m)")
    angular_velocity: Annotated[Number, AfterValidator(_nonzero_rate)] = Field(
        description="w_d (rad/s); > 0 is counter-clockwise")
    spacing: Spacing = Field(
        "even", description="'even', or [i, j, delta_ij] for every graph edge")


class HFunction(Model):
    """The spacing function h of (18)-(20), bounded by ``gain`` = h0 (Assumption 2)."""

    kind: Literal[hfunction.names()] = "tanh"  # type: ignore[valid-type]  # the h registry
    gain: Positive = Field(0.8, description="h0, the bound of |h|")


class Control(Model):
    """Gains of the control law (19)-(28)."""

    k1: Positive = 5.0
    k2: Positive = 5.0
    k3: Positive = 2.0
    h: HFunction = HFunction()


class Velocity(Model):
    """How each robot obtains the target velocity its controller uses."""

    method: Literal["tracking-differentiator", "estimator", "exact"] = "tracking-differentiator"
    speed: Positive = Field(100.0, description="gamma in (8)")
    form: Literal["fhan", "sign"] = Field(
        "fhan", description="fhan: Han's discrete tracking differentiator; sign: (8) literally")


class Estimation(Model):
    """The distributed estimator (4)-(5) and the velocity estimate."""

    gain: Positive = Field(5.0, description="Gamma_i = gain * I2 in (5)")
    initial: tuple[Number, Number] = Field((0.0, 0.0), description="q_it(0) of every robot (m)")
    velocity: Velocity = Velocity()


class Simulation(Model):
    """Fixed-step simulation settings."""

    duration: Positive = Field(20.0, description="s")
    dt: Positive = Field(0.001, description="s")
    log_rate: Positive = Field(50.0, description="Hz written to the log")


class Criteria(Model):
    """Tolerances that must hold from ``after`` to the end of the run; omit one to skip it."""

    after: NonNegative = 0.0
    radius: Positive | None = Field(None, description="m, |r_i - R| (15)")
    angular_velocity: Positive | None = Field(None, description="rad/s, |phi_i-dot - w_d| (16)")
    spacing: Positive | None = Field(None, description="rad, |wrap(phi_i - phi_j - delta_ij)| (17)")
    estimation: Positive | None = Field(None, description="m, ||q_it - q_t||")


class Disturbances(Model):
    """Imperfect sensing and links; every draw comes from one generator seeded by ``seed``."""

    seed: Annotated[int, Field(ge=0, strict=True)] = 0
    position_noise: NonNegative = Field(0.0, description="m, std of each robot's measurement "
                                        "of its own position")
    heading_noise: NonNegative = Field(0.0, description="rad, std of each robot's heading "
                                       "measurement")
    target_noise: NonNegative = Field(0.0, description="m, std of the linked robots' "
                                      "measurement of the target")
    packet_loss: Annotated[Number, Field(ge=0, lt=1)] = Field(
        0.0, description="probability that a message on a link is lost in a step")
    delay: NonNegative = Field(0.0, description="s, latency on every link (whole steps)")


class Actuators(Model):
    """Actuator limits: commands are clipped to them, and the clipped steps are counted."""

    v_max: Positive | None = Field(None, description="m/s, bound on |v|")
    w_max: Positive | None = Field(None, description="rad/s, bound on |w|")


class Failure(Model):
    """A robot that stops and drops out of the graph at time ``at``."""

    robot: RobotId
    at: NonNegative = Field(description="s")


class Scenario(Model):
    """A whole scenario file."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, title="escortctl scenario",
        json_schema_extra={"$schema": "https://json-schema.org/draft/2020-12/schema"},
    )

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.\-]+$")]
    description: str = ""
    params: dict[str, float] = Field(
        default_factory=dict, description="named constants usable in every expression")
    robots: Robots
    graph: Graph
    target: Target
    mission: Mission
    control: Control = Control()
    estimation: Estimation = Estimation()
    simulation: Simulation = Simulation()
    criteria: Criteria = Criteria()
    disturbances: Disturbances = Disturbances()
    actuators: Actuators = Actuators()
    failures: list[Failure] = Field(default_factory=list)


def json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (what ``escortctl schema`` prints)."""
    return Scenario.model_json_schema(mode="validation")
