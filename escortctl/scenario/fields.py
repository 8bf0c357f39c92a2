"""The building blocks of the scenario model: numbers that may be constant expressions,
expressions of time, robot ids and the strict base model.

They live apart from :mod:`escortctl.scenario.model` so that the registries of extension points
(target motions in :mod:`escortctl.scenario.target`) can declare their own sections with them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, WithJsonSchema
from pydantic_core import PydanticCustomError

from escortctl.scenario import expressions
from escortctl.scenario.errors import ExpressionError


def _params(info: ValidationInfo) -> dict[str, float]:
    return (info.context or {}).get("params", {})


def _expression_error(exc: ExpressionError) -> PydanticCustomError:
    return PydanticCustomError("expression", "{why}", {"why": str(exc), "column": exc.column or 0})


#: Unit suffixes accepted after a number, by the kind of quantity, with their factor to SI.
#: Lengths (m), durations (s) and rates (Hz) take none: they are plain numbers.
UNITS: dict[str, dict[str, float]] = {
    "angle": {"deg": math.pi / 180.0},  # -> rad
    "angular rate": {"deg/s": math.pi / 180.0},  # -> rad/s
    "number": {},
}
_ACCEPTED = {
    "angle": "write the angle in rad (pi/2) or in degrees (90deg)",
    "angular rate": "write the angular velocity in rad/s (1.5) or in degrees per second "
                    "(-86deg/s)",
    "number": "write a plain number (lengths in m, durations in s, rates in Hz); only angles "
              "take deg and angular velocities deg/s",
}
#: A number or constant expression followed by a unit: ``90deg``, ``-86 deg/s``, ``3m``,
#: ``2*speed deg`` (after a name, a space separates the unit).
_WITH_UNIT = re.compile(r"^(?P<value>.*[0-9.)]|.*\S(?=\s))\s*"
                        r"(?P<unit>[A-Za-z_]+(?:/[A-Za-z_]+)?)\s*$", re.DOTALL)


def split_unit(text: str, names: Mapping[str, float]) -> tuple[str, str | None]:
    """``text`` without a trailing unit suffix, and the suffix (None when there is none).

    A trailing name that the expression language knows (``2e``, ``3*speed``) is not a unit.
    """
    match = _WITH_UNIT.match(text)
    if match is None:
        return text, None
    unit = match.group("unit")
    known = any(unit in units for units in UNITS.values())
    if not known and (unit in expressions.CONSTANTS or unit in expressions.FUNCTIONS
                      or unit in names):
        return text, None
    return match.group("value"), unit


def _to_quantity(kind: str, value: Any, info: ValidationInfo) -> Any:
    if isinstance(value, bool):
        raise PydanticCustomError("number", "expected a number or a constant expression, got "
                                  "{got}", {"got": str(value)})
    if not isinstance(value, str | int | float):
        return value  # let pydantic report the wrong type
    factor = 1.0
    if isinstance(value, str):
        value, unit = split_unit(value, _params(info))
        if unit is not None:
            if unit not in UNITS[kind]:
                raise PydanticCustomError("number", "unit '{unit}' is not accepted here; "
                                          "{accepted}", {"unit": unit,
                                                         "accepted": _ACCEPTED[kind]})
            factor = UNITS[kind][unit]
    try:
        return expressions.constant(value, _params(info)) * factor
    except ExpressionError as exc:
        raise _expression_error(exc) from None


def to_number(value: Any, info: ValidationInfo) -> Any:
    """A plain number or constant expression (no unit suffix)."""
    return _to_quantity("number", value, info)


def to_angle(value: Any, info: ValidationInfo) -> Any:
    """An angle in rad, or in degrees with the suffix ``deg``."""
    return _to_quantity("angle", value, info)


def to_angular_rate(value: Any, info: ValidationInfo) -> Any:
    """An angular velocity in rad/s, or in degrees per second with the suffix ``deg/s``."""
    return _to_quantity("angular rate", value, info)


def _to_time_expression(value: Any, info: ValidationInfo) -> Any:
    if isinstance(value, int | float) and not isinstance(value, bool):
        try:
            return repr(expressions.number(value))
        except ExpressionError as exc:
            raise _expression_error(exc) from None
    if isinstance(value, str):
        try:
            return expressions.check_time_expression(value, _params(info))
        except ExpressionError as exc:
            raise _expression_error(exc) from None
    return value


def to_id(value: Any) -> Any:
    # Unquoted YAML ids such as 1 arrive as ints; ids are strings.
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    return value


NUMBER_SCHEMA = {
    "anyOf": [
        {"type": "number"},
        {"type": "string", "description": "constant expression, e.g. pi/2 or 2*speed"},
    ]
}
ANGLE_SCHEMA = {
    "anyOf": [
        {"type": "number", "description": "rad"},
        {"type": "string", "description": "constant expression in rad (pi/2, 2*pi/5) or "
                                          "degrees with the suffix deg (90deg, 72deg)"},
    ]
}
ANGULAR_RATE_SCHEMA = {
    "anyOf": [
        {"type": "number", "description": "rad/s"},
        {"type": "string", "description": "constant expression in rad/s or degrees per "
                                          "second with the suffix deg/s (-86deg/s)"},
    ]
}

#: A number, or a constant expression of ``pi``, ``e``, ``deg`` and the params.
Number = Annotated[float, BeforeValidator(to_number), WithJsonSchema(NUMBER_SCHEMA)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
#: An angle in rad; ``90deg`` is read as degrees.
Angle = Annotated[float, BeforeValidator(to_angle), WithJsonSchema(ANGLE_SCHEMA)]
#: An angular velocity in rad/s; ``-86deg/s`` is read as degrees per second.
AngularRate = Annotated[float, BeforeValidator(to_angular_rate),
                        WithJsonSchema(ANGULAR_RATE_SCHEMA)]
#: An expression of time ``t`` (s), kept as checked text.
TimeExpression = Annotated[
    str,
    BeforeValidator(_to_time_expression),
    WithJsonSchema({"anyOf": [{"type": "number"},
                              {"type": "string", "description": "expression of t, e.g. 2*t"}]}),
]
RobotId = Annotated[
    str,
    BeforeValidator(to_id),
    Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$"),
]


class Model(BaseModel):
    """Base of every scenario section: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)
