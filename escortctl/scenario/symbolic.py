"""Expressions of ``t`` as exact time functions: sympy derivatives, compiled for numpy.

A checked expression (:mod:`escortctl.scenario.expressions`) is turned into a sympy tree *from
the checked AST*, never from the raw text, differentiated exactly, and compiled into numpy
closures by walking the sympy tree (no ``eval``, no ``lambdify``, no ``exec``). The trees are
JSON-able and cached on disk (:mod:`escortctl.scenario.cache`), so a second compilation of the
same expression needs no sympy import at all.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.scenario.cache import Cache
from escortctl.scenario.errors import ExpressionError
from escortctl.scenario.expressions import TIME, check, constant, evaluate_constant, uses_time

if TYPE_CHECKING:
    import sympy


def to_sympy(text: str | float | int, names: Mapping[str, float] | None = None) -> sympy.Expr:
    """The sympy expression in ``t`` of ``text``, built from the checked tree.

    Every constant sub-tree is folded to a float first, so sympy never sees an exact power
    tower to expand.
    """

    names = names or {}
    if isinstance(text, int | float) and not isinstance(text, bool):
        return _number(constant(text))
    checked = check(str(text), names, allow_time=True)
    t = time_symbol()

    def build(node: ast.AST) -> sympy.Expr:
        if not uses_time(node):
            return _number(evaluate_constant(checked, node, names))
        if isinstance(node, ast.Name):
            return t
        if isinstance(node, ast.UnaryOp):
            operand = build(node.operand)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.BinOp):
            left, right = build(node.left), build(node.right)
            op = type(node.op)
            if op is ast.Add:
                return left + right
            if op is ast.Sub:
                return left - right
            if op is ast.Mult:
                return left * right
            if op is ast.Div:
                return left / right
            return left**right
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        args = [build(arg) for arg in node.args]
        return _SYMPY_FUNCTIONS()[node.func.id](*args)

    return build(checked.tree)


def time_symbol() -> sympy.Symbol:
    import sympy

    return sympy.Symbol(TIME, real=True)


def _number(value: float) -> sympy.Expr:
    import sympy

    if value.is_integer() and abs(value) < 1e6:
        return sympy.Integer(int(value))
    return sympy.Float(value)


def _SYMPY_FUNCTIONS() -> dict[str, Callable[..., Any]]:
    import sympy

    return {
        "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "asin": sympy.asin,
        "acos": sympy.acos, "atan": sympy.atan, "atan2": sympy.atan2, "sinh": sympy.sinh,
        "cosh": sympy.cosh, "tanh": sympy.tanh, "exp": sympy.exp, "log": sympy.log,
        "sqrt": sympy.sqrt, "abs": sympy.Abs, "min": sympy.Min, "max": sympy.Max,
    }


TimeFunction = Callable[[np.ndarray], np.ndarray]


#: A compiled expression as JSON-able nested lists: ``["t"]``, ``["num", value]``,
#: ``["add", *terms]``, ``["mul", *factors]``, ``["pow", base, exponent]`` and
#: ``["fn", name, *arguments]``.
Tree = list

_NUMPY_UNARY: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp,
    "log": np.log, "abs": np.abs, "sign": np.sign,
    "heaviside": lambda x: np.heaviside(x, 0.5),  # value 1/2 at 0, as sympy's default
    "dirac": np.zeros_like,  # DiracDelta: zero almost everywhere
}


def to_tree(expr: sympy.Expr) -> Tree:
    """The :data:`Tree` of a sympy expression, covering what differentiation may introduce:
    ``sign`` (from ``abs``), ``Heaviside`` (from ``min``/``max``) and ``DiracDelta``."""
    import sympy

    names = {
        sympy.sin: "sin", sympy.cos: "cos", sympy.tan: "tan", sympy.asin: "asin",
        sympy.acos: "acos", sympy.atan: "atan", sympy.sinh: "sinh", sympy.cosh: "cosh",
        sympy.tanh: "tanh", sympy.exp: "exp", sympy.log: "log", sympy.Abs: "abs",
        sympy.sign: "sign", sympy.Heaviside: "heaviside", sympy.DiracDelta: "dirac",
        sympy.atan2: "atan2", sympy.Min: "min", sympy.Max: "max",
    }

    def walk(node: sympy.Basic) -> Tree:
        if node.is_Symbol:
            return ["t"]
        if node.is_Number or node.is_NumberSymbol:
            return ["num", float(node)]
        children = [walk(arg) for arg in node.args]
        if node.is_Add:
            return ["add", *children]
        if node.is_Mul:
            return ["mul", *children]
        if node.is_Pow:
            return ["pow", *children]
        if node.func in names:
            # Heaviside may carry its value at 0 as a second argument; 1/2 is used.
            return ["fn", names[node.func], *children[: 1 if node.func is sympy.Heaviside
                                                       else None]]
        if node.has(sympy.I):  # (-1)**t and the like: its derivative is I*pi*(-1)**t
            raise ExpressionError("the expression or its derivatives are not real (a negative "
                                  "number to a power of t, say); write it so that it stays "
                                  "real, e.g. cos(pi*t) for (-1)**t")
        raise ExpressionError(f"cannot evaluate `{node}` numerically ({node.func})")

    return walk(expr)


def compile_tree(tree: Tree) -> TimeFunction:
    """A vectorised numpy function ``f(t) -> array`` of a :data:`Tree`.

    The tree is walked once into nested closures; evaluating them performs only numpy
    operations (no sympy, no eval).
    """

    def build(node: Tree) -> Callable[[np.ndarray], np.ndarray]:
        kind = node[0]
        if kind == "t":
            return lambda t: t
        if kind == "num":
            value = float(node[1])
            return lambda t: np.full_like(t, value)
        if kind == "fn":
            name, args = node[1], [build(child) for child in node[2:]]
            if name == "atan2":
                y, x = args
                return lambda t: np.arctan2(y(t), x(t))
            if name in ("min", "max"):
                reduce = np.minimum.reduce if name == "min" else np.maximum.reduce
                return lambda t: reduce([a(t) for a in args])
            f, (a,) = _NUMPY_UNARY[name], args
            return lambda t: f(a(t))
        args = [build(child) for child in node[1:]]
        if kind == "pow":
            base, exponent = args
            return lambda t: np.power(base(t), exponent(t))
        if kind == "add":
            def add(t: np.ndarray) -> np.ndarray:
                total = args[0](t)
                for term in args[1:]:
                    total = total + term(t)
                return total
            return add
        if kind == "mul":
            def mul(t: np.ndarray) -> np.ndarray:
                total = args[0](t)
                for factor in args[1:]:
                    total = total * factor(t)
                return total
            return mul
        raise ExpressionError(f"unknown node {kind!r} in a compiled expression")

    inner = build(tree)

    def evaluate(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            return np.broadcast_to(inner(t), t.shape).astype(float, copy=False)

    return evaluate


@dataclass(frozen=True)
class Derivatives:
    """A function of time and its first two exact derivatives, compiled for numpy, with the
    trees they were compiled from (where they can fail: :mod:`escortctl.scenario.singular`)."""

    value: TimeFunction
    first: TimeFunction
    second: TimeFunction
    trees: tuple[Tree, ...] = ()


#: Bump when the tree format or the derivation changes, so old cache entries are not used.
CACHE_VERSION = 1


def derivatives(text: str | float | int, names: Mapping[str, float] | None = None,
                cache: Cache | None = None) -> Derivatives:
    """Compile ``text`` (an expression of ``t``) and its exact first and second derivatives.

    With a ``cache``, the three trees are kept on disk, so a second compilation of the same
    expression (same params) needs no sympy at all: the result is the same to the bit.
    """
    names = dict(names or {})
    key = Cache.key({"version": CACHE_VERSION, "text": str(text),
                     "params": {k: repr(float(v)) for k, v in sorted(names.items())}})
    trees = cache.get(key) if cache is not None else None
    if trees is not None:
        try:
            return Derivatives(*(compile_tree(tree) for tree in trees), tuple(trees))
        except (ExpressionError, KeyError, TypeError, ValueError, IndexError):
            pass  # a damaged entry: derive again
    import sympy

    expr = to_sympy(text, names)
    t = time_symbol()
    first = sympy.diff(expr, t)
    second = sympy.diff(first, t)
    trees = [to_tree(expr), to_tree(first), to_tree(second)]
    if cache is not None:
        cache.put(key, trees)
    return Derivatives(*(compile_tree(tree) for tree in trees), tuple(trees))
