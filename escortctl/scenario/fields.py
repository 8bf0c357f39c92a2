"""The building blocks of the scenario model: numbers that may be constant expressions,
expressions of time, robot ids and the strict base model.

They live apart from :mod:`escortctl.scenario.model` so that the registries of extension points
(target motions in :mod:`escortctl.scenario.target`) can declare their own sections with them.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, WithJsonSchema
from pydantic_core import PydanticCustomError

from escortctl.scenario import expressions
from escortctl.scenario.errors import ExpressionError


def _params(info: ValidationInfo) -> dict[str, float]:
    return (info.context or {}).get("params", {})


def _expression_error(exc: ExpressionError) -> PydanticCustomError:
    return PydanticCustomError("expression", "{why}", {"why": str(exc), "column": exc.column or 0})


def to_number(value: Any, info: ValidationInfo) -> Any:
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

#: A number, or a constant expression of ``pi``, ``e`` and the params.
Number = Annotated[float, BeforeValidator(to_number), WithJsonSchema(NUMBER_SCHEMA)]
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
    BeforeValidator(to_id),
    Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$"),
]


class Model(BaseModel):
    """Base of every scenario section: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)
