"""Math expressions in scenario files: parsed as data, never run as code.

An expression is parsed with :mod:`ast` and checked against a whitelist: numbers, the time
``t``, the constants ``pi`` and ``e``, the scenario's ``params``, the operators ``+ - * / **``
(and unary ``-``/``+``), and calls of the functions in :data:`FUNCTIONS`. Anything else is an
:class:`~escortctl.scenario.errors.ExpressionError` that quotes the offending piece and its column.

Constants are evaluated with Python floats (no sympy import on that path). Expressions of ``t``
are differentiated exactly and compiled for numpy by :mod:`escortctl.scenario.symbolic`.

Guards: the text is at most :data:`MAX_LENGTH` characters, the tree at most :data:`MAX_NODES`
nodes and :data:`MAX_DEPTH` levels deep; every constant sub-expression is folded with floats,
so a power tower such as ``9**9**9**9`` overflows at once into an error instead of growing an
exact integer for ever.
"""

from __future__ import annotations

import ast
import difflib
import math
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from escortctl.scenario.errors import ExpressionError

MAX_LENGTH = 1000
MAX_NODES = 400
MAX_DEPTH = 100

#: Allowed functions: name -> (number of arguments, float implementation).
FUNCTIONS: dict[str, tuple[int, Callable[..., float]]] = {
    "sin": (1, math.sin),
    "cos": (1, math.cos),
    "tan": (1, math.tan),
    "asin": (1, math.asin),
    "acos": (1, math.acos),
    "atan": (1, math.atan),
    "atan2": (2, math.atan2),
    "sinh": (1, math.sinh),
    "cosh": (1, math.cosh),
    "tanh": (1, math.tanh),
    "exp": (1, math.exp),
    "log": (1, math.log),
    "sqrt": (1, math.sqrt),
    "abs": (1, abs),
    "min": (2, min),
    "max": (2, max),
}
#: Named constants; ``deg`` is one degree in rad, so ``90*deg`` is pi/2.
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e, "deg": math.pi / 180.0}
TIME = "t"

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_UNARY = {ast.USub: "-", ast.UAdd: "+"}
_DESCRIBE = {
    ast.Attribute: "attribute access",
    ast.Subscript: "indexing",
    ast.Lambda: "a lambda",
    ast.ListComp: "a comprehension",
    ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension",
    ast.GeneratorExp: "a generator",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator",
    ast.IfExp: "a conditional",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Dict: "a mapping",
    ast.Set: "a set",
    ast.NamedExpr: "an assignment",
    ast.Starred: "unpacking",
    ast.JoinedStr: "a string",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
}


@dataclass(frozen=True)
class Checked:
    """An expression that passed the whitelist: its text, tree and whether it uses ``t``."""

    text: str
    tree: ast.expr
    uses_time: bool


def _piece(text: str, node: ast.AST) -> str:
    segment = ast.get_source_segment(text, node) or ""
    if len(segment) > 40:
        segment = segment[:37] + "..."
    return f"`{segment}`" if segment else "this expression"


def _fail(text: str, node: ast.AST, why: str) -> ExpressionError:
    column = getattr(node, "col_offset", None)
    return ExpressionError(f"{_piece(text, node)}: {why}", None if column is None else column + 1)


def check(text: str, names: Mapping[str, float] | None = None, *, allow_time: bool = True,
          ) -> Checked:
    """Parse ``text`` and check it against the whitelist.

    ``names`` are the scenario's params; ``allow_time`` says whether ``t`` may appear.
    """
    names = names or {}
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"the expression is {len(text)} characters long; at most "
                              f"{MAX_LENGTH} are allowed")
    if not text.strip():
        raise ExpressionError("the expression is empty")
    if "\n" in text.strip() or "\r" in text:
        raise ExpressionError("an expression must be on one line")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. SyntaxWarning for "5or 3"
            module = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        column = exc.offset if isinstance(exc.offset, int) else None
        raise ExpressionError(f"not a valid expression ({exc.msg})", column) from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError("the expression is too deeply nested or malformed") from None
    text = text.strip()
    _check_size(text, module.body)
    uses_time = False
    for node in ast.walk(module.body):
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY:
                allowed = ", ".join(_BINARY.values())
                raise _fail(text, node, f"the operator is not allowed; use {allowed}")
        elif isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                raise _fail(text, node, "only unary minus and plus are allowed")
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise _fail(text, node, "only numbers are allowed as literals")
        elif isinstance(node, ast.Name):
            if node.id == TIME:
                if not allow_time:
                    raise _fail(text, node, "`t` (time) is not allowed here; this value must "
                                "be a constant")
                uses_time = True
            elif node.id in FUNCTIONS:
                pass  # checked at the call; a bare function name is caught below
            elif node.id not in CONSTANTS and node.id not in names:
                known = [*CONSTANTS, *([TIME] if allow_time else []), *names]
                raise _fail(text, node, f"unknown name{_did_you_mean(node.id, known)}; "
                            f"allowed names are {', '.join(known)} (define others in params)")
        elif isinstance(node, ast.Call):
            _check_call(text, node)
        elif isinstance(node, ast.operator | ast.unaryop | ast.expr_context):
            pass
        else:
            what = _DESCRIBE.get(type(node), f"this construct ({type(node).__name__})")
            raise _fail(text, node, f"{what} is not allowed in an expression")
    for node in ast.walk(module.body):
        if (isinstance(node, ast.Name) and node.id in FUNCTIONS
                and not _is_callee(module.body, node)):
            raise _fail(text, node, "a function must be called, e.g. sin(t)")
    return Checked(text, module.body, uses_time)


def _did_you_mean(word: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean `{close[0]}`?)" if close else ""


def _is_callee(root: ast.AST, name: ast.Name) -> bool:
    return any(isinstance(n, ast.Call) and n.func is name for n in ast.walk(root))


def _check_call(text: str, node: ast.Call) -> None:
    if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
        callee = node.func.id if isinstance(node.func, ast.Name) else None
        allowed = ", ".join(FUNCTIONS)
        what = (f"`{callee}` is not an allowed function{_did_you_mean(callee, FUNCTIONS)}"
                if callee else "only named functions can be called")
        raise _fail(text, node, f"{what}; allowed: {allowed}")
    if node.keywords:
        raise _fail(text, node, "keyword arguments are not allowed")
    arity = FUNCTIONS[node.func.id][0]
    if len(node.args) != arity:
        raise _fail(text, node, f"{node.func.id}() takes {arity} argument{'s' * (arity > 1)}, "
                    f"got {len(node.args)}")


def _check_size(text: str, root: ast.AST) -> None:
    # Iterative so that the checks themselves cannot overflow the stack.
    stack = [(root, 1)]
    count = 0
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise ExpressionError(f"the expression has more than {MAX_NODES} parts; simplify it")
        if depth > MAX_DEPTH:
            raise _fail(text, node, f"nested more than {MAX_DEPTH} levels deep; simplify it")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))


# ----------------------------------------------------------------------------- constants


def _real(text: str, node: ast.AST, value: Any) -> float:
    if isinstance(value, complex):
        raise _fail(text, node, "is not a real number")
    try:
        value = float(value)
    except OverflowError:
        raise _fail(text, node, "is too large") from None
    if not math.isfinite(value):
        raise _fail(text, node, "is not finite")
    return value


def evaluate_constant(checked: Checked, node: ast.AST, names: Mapping[str, float]) -> float:
    text = checked.text
    if isinstance(node, ast.Constant):
        return _real(text, node, node.value)
    if isinstance(node, ast.Name):
        return float(CONSTANTS[node.id] if node.id in CONSTANTS else names[node.id])
    if isinstance(node, ast.UnaryOp):
        operand = evaluate_constant(checked, node.operand, names)
        return -operand if isinstance(node.op, ast.USub) else operand
    try:
        if isinstance(node, ast.BinOp):
            left = evaluate_constant(checked, node.left, names)
            right = evaluate_constant(checked, node.right, names)
            op = type(node.op)
            if op is ast.Add:
                value: Any = left + right
            elif op is ast.Sub:
                value = left - right
            elif op is ast.Mult:
                value = left * right
            elif op is ast.Div:
                value = left / right
            else:
                value = left**right
            return _real(text, node, value)
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        args = [evaluate_constant(checked, arg, names) for arg in node.args]
        return _real(text, node, FUNCTIONS[node.func.id][1](*args))
    except ExpressionError:
        raise
    except ZeroDivisionError:
        raise _fail(text, node, "divides by zero") from None
    except OverflowError:
        raise _fail(text, node, "is too large") from None
    except ValueError:
        raise _fail(text, node, "is outside the function's domain") from None


def number(value: int | float) -> float:
    """A YAML number as a float: an integer too large for a float (hundreds of digits) is out
    of range, like 1e400, instead of an OverflowError."""
    try:
        result = float(value)
    except OverflowError:
        raise ExpressionError(f"the number is out of range ({len(str(abs(value)))} digits; a "
                              "number must be below about 1.8e308)") from None
    if not math.isfinite(result):
        raise ExpressionError("the number is not finite")
    return result


def constant(text: str | float | int, names: Mapping[str, float] | None = None) -> float:
    """Value of a constant expression such as ``pi/2`` or ``2*speed``."""
    if isinstance(text, bool):
        raise ExpressionError("expected a number, got a boolean")
    if isinstance(text, int | float):
        return number(text)
    names = names or {}
    checked = check(text, names, allow_time=False)
    return evaluate_constant(checked, checked.tree, names)


def check_time_expression(text: str, names: Mapping[str, float] | None = None) -> str:
    """Check an expression of ``t`` and evaluate its constant parts (so ``t + 1/0`` fails
    here, with the scenario's other errors, rather than when it is compiled); return its text.
    """
    names = names or {}
    checked = check(text, names, allow_time=True)
    stack: list[ast.AST] = [checked.tree]
    while stack:
        node = stack.pop()
        if uses_time(node):
            stack.extend(n for n in ast.iter_child_nodes(node) if isinstance(n, ast.expr))
        elif not (isinstance(node, ast.Name) and node.id in FUNCTIONS):
            evaluate_constant(checked, node, names)
    return checked.text


def names_in(text: Any) -> list[str]:
    """The names an expression uses, in order of first use ([] for a number, or for text that
    is not an expression: :func:`check` reports that)."""
    if not isinstance(text, str) or len(text) > MAX_LENGTH:
        return []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        return []
    found = [n.id for n in ast.walk(tree) if isinstance(n, ast.Name)]
    return list(dict.fromkeys(found))


def uses_time(node: ast.AST) -> bool:
    """Whether a checked sub-tree depends on the time ``t``."""
    return any(isinstance(n, ast.Name) and n.id == TIME for n in ast.walk(node))
