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


def _form(text: str) -> tuple[bool, bool] | None:
    """Of an expression: whether it is a sum outside parentheses (``a - b``, not ``(a - b)``)
    and whether its value scales with pi (``pi/2``, not ``x*180/pi``); None when it does not
    parse (the expression's own check says what is wrong)."""
    import ast

    text = text.strip()
    try:
        tree = ast.parse(text, mode="eval").body
    except SyntaxError:
        return None
    wrapped = text.startswith("(") and _closes_at_end(text)
    summed = isinstance(tree, ast.BinOp) and isinstance(tree.op, ast.Add | ast.Sub)
    return summed and not wrapped, _pi_power(tree) > 0


def _ambiguous_unit(value: str, unit: str, written: str) -> str:
    """Why a unit after ``value`` may not mean what it seems ('' when it is clear). The suffix
    scales the whole expression, so ``pi - 30deg`` is (pi - 30) degrees, -0.469 rad, not pi
    less 30 degrees; a sum is clear only in parentheses, and pi (a half turn in rad) under a
    degree suffix is almost surely radians typed with a unit."""
    form = _form(value)
    if form is None:
        return ""
    bare_sum, with_pi = form
    text, per = value.strip(), "*deg"  # the constant deg = pi/180 (a rate so is in rad/s)
    if bare_sum and with_pi:
        return (f"'{written}': the {unit} suffix scales the whole sum, pi included; "
                f"give the degrees their own unit (pi - 30{per} is pi less 30 degrees)")
    if bare_sum:
        return (f"'{written}': the {unit} suffix scales the whole sum; write ({text}) "
                f"{unit} for that, or give each term its unit (90{per} + 45{per})")
    if with_pi:
        return (f"'{written}': pi is a half turn in rad, and the {unit} suffix scales it "
                f"as degrees; drop the suffix (pi/2 is in rad already), or write the degrees "
                f"(90{unit})")
    return ""


def in_radians(text: str) -> bool:
    """Whether ``text`` is an expression that scales with pi (``pi/2``): radians, plainly."""
    form = _form(text)
    return form is not None and form[1]


def suffixable(text: str) -> str:
    """``text`` ready for a unit suffix: a sum in parentheses, so the suffix scales all of
    it as it says (``(1 + 1)``); anything else as it is."""
    form = _form(text)
    return f"({text.strip()})" if form is not None and form[0] else text


def _pi_power(node: Any) -> float:
    """The power of pi that an expression's value scales with (pi/2: 1, 180/pi: -1), the
    largest over the terms of a sum; 0 inside a function's argument."""
    import ast

    if isinstance(node, ast.Name):
        return 1.0 if node.id == "pi" else 0.0
    if isinstance(node, ast.UnaryOp):
        return _pi_power(node.operand)
    if isinstance(node, ast.BinOp):
        left, right = _pi_power(node.left), _pi_power(node.right)
        if isinstance(node.op, ast.Mult):
            return left + right
        if isinstance(node.op, ast.Div):
            return left - right
        if isinstance(node.op, ast.Pow):
            exponent = node.right
            return left * float(exponent.value) if isinstance(exponent, ast.Constant) and \
                isinstance(exponent.value, int | float) else 0.0
        return max(left, right)
    return 0.0


def _closes_at_end(text: str) -> bool:
    """Whether the parenthesis that opens ``text`` is the one that closes it."""
    depth = 0
    for k, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if depth == 0:
            return k == len(text) - 1
    return False


def _to_quantity(kind: str, value: Any, info: ValidationInfo) -> Any:
    if isinstance(value, bool):
        raise PydanticCustomError("number", "expected a number or a constant expression, got "
                                  "{got}", {"got": str(value)})
    if not isinstance(value, str | int | float):
        return value  # let pydantic report the wrong type
    factor = 1.0
    if isinstance(value, str):
        written = value.strip()
        value, unit = split_unit(value, _params(info))
        if unit is not None:
            if unit not in UNITS[kind]:
                raise PydanticCustomError("number", "unit '{unit}' is not accepted here; "
                                          "{accepted}", {"unit": unit,
                                                         "accepted": _ACCEPTED[kind]})
            factor = UNITS[kind][unit]
            ambiguous = _ambiguous_unit(value, unit, written)
            if ambiguous:
                raise PydanticCustomError("number", ambiguous)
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
