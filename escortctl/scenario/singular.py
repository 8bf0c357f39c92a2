"""Where an expression of ``t`` stops being finite: poles and domain edges, from its form.

Sampling a trajectory misses a pole that falls between two samples (``1/(t - 1.00012345)`` is
finite at every multiple of 1e-3), and a denominator that touches zero without changing sign
(``1/(1 + cos(t))`` at t = pi) is huge but finite at the samples around it. The compiled
expression trees (:mod:`escortctl.scenario.symbolic`) say where to look instead: each node that
can fail puts a condition on a sub-expression g(t),

- a negative integer power (a division): g != 0;
- a fractional power with a positive exponent (``sqrt``): g >= 0; with a negative one: g > 0;
- ``log``: g > 0; ``asin``, ``acos``: 1 - g^2 >= 0; ``tan``: cos(g) != 0;
- ``atan2(y, x)``: y does not change sign where x < 0 (its branch cut, where it jumps
  between pi and -pi), nor x where y = 0 (through the origin: atan2(0, x) is pi, then 0): a
  position that jumps is finite at every sample, and its exact velocity,
  (x y' - y x') / (x^2 + y^2), never sees the jump;

and each condition is checked over [0, duration] on a dense grid, then between its points: a
sign change of g is a zero, found by bisection; a local minimum of g (or |g|) is searched by
golden sections to see whether g reaches 0 (or goes below) between two points. Everything is
numpy on the compiled trees: no sympy, no solver that could run for ever.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from escortctl.scenario.symbolic import Tree, compile_tree

#: Points of the grid the conditions are evaluated on before refining between them.
GRID = 200_001
#: A sub-expression closer to 0 than this (relative to its size over the run) is 0.
TOUCH = 1e-12
#: The golden-section searches refined at most, the lowest local minima first.
CANDIDATES = 4096
#: What each kind of condition asks of g (``CUT``: of the pair (y, x) of an ``atan2``).
NONZERO, POSITIVE, NONNEGATIVE, CUT = "nonzero", "positive", "nonnegative", "cut"


@dataclass(frozen=True)
class Condition:
    """g(t) != 0, > 0 or >= 0, and why (the node that needs it)."""

    kind: str
    tree: Tree
    why: str


@dataclass(frozen=True)
class Failure:
    """The first time a condition fails, and which."""

    t: float
    condition: Condition
    state: str = "reaches 0"  # what g does at t: reaches 0, is negative, turns negative, ...
    exact: bool = True  # False: found as a flat minimum, to about 8 digits

    @property
    def rank(self) -> int:
        """Among failures at the same time, a domain edge comes last: sqrt(5 - t) is finite
        at t = 5 (only after it is it not), its velocity is not."""
        return int(self.state == "turns negative")

    @property
    def when(self) -> str:
        """The time, with the digits it has."""
        return f"{self.t:.9g}" if self.exact else f"{self.t:.7g}"

    def describe(self) -> str:
        """``5 - t`` reaches 0 there, under a fractional power"""
        return f"`{text(self.condition.tree)}` {self.state} there, {self.condition.why}"


def conditions(tree: Tree) -> Iterator[Condition]:
    """The conditions the nodes of ``tree`` put on their sub-expressions."""
    stack = [tree]
    while stack:
        node = stack.pop()
        kind = node[0]
        if kind == "pow":
            base, exponent = node[1], node[2]
            yield from _power(base, exponent)
        elif kind == "fn" and node[1] == "log":
            yield Condition(POSITIVE, node[2], "under log")
        elif kind == "fn" and node[1] in ("asin", "acos"):
            arg = node[2]
            yield Condition(NONNEGATIVE, ["add", ["num", 1.0], ["mul", ["num", -1.0], arg, arg]],
                            f"so the argument of {node[1]} leaves [-1, 1]")
        elif kind == "fn" and node[1] == "tan":
            yield Condition(NONZERO, ["fn", "cos", node[2]], "where tan has a pole")
        elif kind == "fn" and node[1] == "atan2":
            yield Condition(CUT, node, "where atan2 jumps")  # (why: _cut_crossing's)
        if kind in ("add", "mul", "pow"):
            stack.extend(node[1:])
        elif kind == "fn":
            stack.extend(node[2:])


def _power(base: Tree, exponent: Tree) -> Iterator[Condition]:
    if exponent[0] != "num":  # a variable exponent: base ** e = exp(e log base)
        if base[0] != "num" or float(base[1]) <= 0:
            yield Condition(NONNEGATIVE, base, "as the base of a power")
        return
    p = float(exponent[1])
    root = "under sqrt" if abs(p) == 0.5 else "under a fractional power"
    if p.is_integer():
        if p < 0:
            yield Condition(NONZERO, base, "in a denominator")
    elif p > 0:
        yield Condition(NONNEGATIVE, base, root)
    else:
        yield Condition(POSITIVE, base, f"{root}, in a denominator")


def first_failure(trees: Sequence[Tree], duration: float, grid: int = GRID,
                  ) -> tuple[int, Failure] | None:
    """The earliest failing condition of ``trees`` (each a tree, e.g. position, velocity,
    acceleration) over [0, duration]: (index of the tree, failure), or None."""
    times = np.linspace(0.0, duration, max(grid, 2))
    found: list[tuple[float, int, int, Failure]] = []
    seen: set[str] = set()
    for order, tree in enumerate(trees):
        for condition in conditions(tree):
            if condition.kind == CUT and order > 0:  # (a jump of a derivative is a kink)
                continue
            key = repr((condition.kind, condition.tree))
            if key in seen:  # the same sub-expression recurs in the derivatives
                continue
            seen.add(key)
            failure = _first_failure(condition, times, tree)
            if failure is not None:
                found.append((failure.t, failure.rank, order, failure))
    if not found:
        return None
    _, _, order, failure = min(found, key=lambda f: f[:3])
    return order, failure


def _first_failure(condition: Condition, times: np.ndarray, whole: Tree | None = None,
                   ) -> Failure | None:
    """The first time ``condition`` fails: at a point of the grid, at a sign change between
    two, or at a minimum between two that reaches the failure."""
    if condition.kind == CUT:
        return _cut_crossing(condition, times, whole)
    g = compile_tree(condition.tree)
    values = g(times)
    kind = condition.kind
    finite = np.isfinite(values)
    scale = float(np.max(np.abs(values[finite]))) if finite.any() else 1.0
    tol = TOUCH * max(scale, np.finfo(float).tiny)
    if kind == NONZERO:
        bad = ~finite | (values == 0)
    elif kind == POSITIVE:
        bad = ~finite | (values <= 0)
    else:
        bad = ~finite | (values < -tol)
    first = int(np.argmax(bad)) if bad.any() else times.size
    best = None
    if first < times.size:
        at = values[first]
        state = ("is not finite" if not np.isfinite(at) else "reaches 0" if at == 0
                 else "is negative")
        best = Failure(float(times[first]), condition, state)
    # A change of sign between two points before the first bad one: a zero inside.
    ahead = values[: first + 1] if first < times.size else values
    crossing = np.flatnonzero(np.sign(ahead[:-1]) * np.sign(ahead[1:]) < 0)
    if crossing.size:
        k = int(crossing[0])
        t0 = _bisect(g, float(times[k]), float(times[k + 1]))
        if best is None or t0 < best.t:
            best = Failure(t0, condition, "turns negative" if kind == NONNEGATIVE
                           else "reaches 0")
        first = k
    # A dip to 0 (or below) between two points, before anything found so far.
    dip = _dip(g, kind, times[: first + 1], values[: first + 1], tol)
    if dip is not None and (best is None or dip < best.t):
        best = Failure(dip, condition, "turns negative" if kind == NONNEGATIVE else "reaches 0",
                       exact=False)
    return best


def _cut_crossing(condition: Condition, times: np.ndarray, whole: Tree | None = None,
                  ) -> Failure | None:
    """The first time ``atan2(y, x)`` jumps: y changes sign (between two points, or at a
    point where it is 0) where x < 0. A y that only touches 0 there (y = (t - 3)**2) turns
    back without crossing the cut: no jump. Nor is it one where the ``whole`` expression the
    atan2 is in stays continuous (``sin(2*atan2(...))``, ``abs(atan2(...))``: a kink at
    most), which is evaluated either side of the crossing."""
    y, x = compile_tree(condition.tree[2]), compile_tree(condition.tree[3])
    outer = None if whole is None or whole is condition.tree else compile_tree(whole)

    def jumps(t0: float) -> bool:
        if outer is None:
            return True
        h = 1e-7 * max(1.0, abs(t0))
        before, after = outer(np.array([t0 - h, t0 + h]))
        return not abs(after - before) <= 1e-4 * max(1.0, abs(before), abs(after))
    ys, xs = y(times), x(times)
    tol = TOUCH * max(float(np.max(np.abs(ys[np.isfinite(ys)]), initial=0.0)),
                      np.finfo(float).tiny)
    found: list[Failure] = []
    # y crossing 0 where x < 0: across the cut.
    named_y, named_x = text(condition.tree[2]), text(condition.tree[3])
    for t0 in _sign_changes(y, times, ys):
        if float(x(np.array([t0]))[0]) < 0 and jumps(t0):
            why = f"as `{named_y}` changes sign while `{named_x}` is negative"
            found.append(Failure(t0, Condition(CUT, condition.tree, why),
                                 "jumps between pi and -pi"))
            break
    # x crossing 0 where y is 0: through the origin (atan2(0, x) is pi, then 0).
    for t0 in _sign_changes(x, times, xs):
        if abs(float(y(np.array([t0]))[0])) <= tol and jumps(t0):
            why = f"as `{named_x}` changes sign" + (
                "" if condition.tree[2][0] == "num" else f" where `{named_y}` is 0")
            found.append(Failure(t0, Condition(CUT, condition.tree, why),
                                 "jumps by pi through (0, 0)"))
            break
    return min(found, key=lambda f: f.t) if found else None


def _sign_changes(g: Callable[[np.ndarray], np.ndarray], times: np.ndarray,
                  values: np.ndarray) -> Iterator[float]:
    """The times where g changes sign, earliest first: between two points (bisected), or at
    a point where it is 0 between two of opposite signs (a g that only touches 0 is not)."""
    sign = np.sign(values)
    between = np.flatnonzero(sign[:-1] * sign[1:] < 0)
    at = np.flatnonzero((sign[1:-1] == 0) & (sign[:-2] * sign[2:] < 0)) + 1
    for a, b in sorted([(float(times[k]), float(times[k + 1])) for k in between]
                       + [(float(times[k]), float(times[k])) for k in at]):
        yield a if a == b else _bisect(g, a, b)


def _bisect(g: Callable[[np.ndarray], np.ndarray], a: float, b: float) -> float:
    """A zero of g in [a, b], where g changes sign."""
    ga = float(g(np.array([a]))[0])
    for _ in range(100):
        middle = 0.5 * (a + b)
        if middle in (a, b):
            break
        gm = float(g(np.array([middle]))[0])
        if gm == 0 or not np.isfinite(gm):
            return middle
        if np.sign(gm) == np.sign(ga):
            a, ga = middle, gm
        else:
            b = middle
    return 0.5 * (a + b)


def _dip(g: Callable[[np.ndarray], np.ndarray], kind: str, times: np.ndarray,
         values: np.ndarray, tol: float) -> float | None:
    """The earliest interior local minimum of g (of |g| for != 0) that, searched between its
    neighbours, reaches the failure: 0 (or below) for != 0 and > 0, below 0 for >= 0."""
    if times.size < 3:
        return None

    def objective(t: np.ndarray) -> np.ndarray:
        return np.abs(g(t)) if kind == NONZERO else g(t)

    v = np.abs(values) if kind == NONZERO else values
    interior = np.flatnonzero((v[1:-1] <= v[:-2]) & (v[1:-1] <= v[2:]) & np.isfinite(v[1:-1]))
    if interior.size == 0:
        return None
    k = interior + 1
    if k.size > CANDIDATES:
        k = np.sort(k[np.argsort(v[k], kind="stable")[:CANDIDATES]])
    t_min, v_min = _golden(objective, times[k - 1], times[k + 1])
    reached = v_min < -tol if kind == NONNEGATIVE else v_min <= tol
    hits = np.flatnonzero(reached)
    return float(t_min[hits[0]]) if hits.size else None


def _golden(f: Callable[[np.ndarray], np.ndarray], a: np.ndarray, b: np.ndarray,
            iterations: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """Golden-section minimisation of f on every bracket [a_k, b_k] at once: (argmin, min)."""
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = a.astype(float), b.astype(float)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        d_new = np.where(left, c, a + ratio * (b - a))
        c_new = np.where(left, b - ratio * (b - a), d)
        fd_new = np.where(left, fc, np.nan)
        fc_new = np.where(left, np.nan, fd)
        c, d = c_new, d_new
        todo_c, todo_d = np.isnan(fc_new), np.isnan(fd_new)
        fc = np.where(todo_c, f(c), fc_new)
        fd = np.where(todo_d, f(d), fd_new)
    t = np.where(fc < fd, c, d)
    return t, np.minimum(fc, fd)


def text(tree: Tree) -> str:
    """An expression tree written back as text, for messages (``5 - t``)."""
    kind = tree[0]
    if kind == "t":
        return "t"
    if kind == "num":
        short = repr(float(tree[1])).removesuffix(".0")
        return short if len(short) <= 12 else f"{float(tree[1]):.6g}"
    if kind == "fn":
        return f"{tree[1]}({', '.join(text(a) for a in tree[2:])})"
    if kind == "pow":
        base, exponent = tree[1], tree[2]
        if exponent == ["num", 0.5]:
            return f"sqrt({text(base)})"
        if exponent[0] == "num" and float(exponent[1]) == -1.0:
            return f"1/{_atom(base)}"
        return f"{_atom(base)}**{_atom(exponent)}"
    if kind == "mul":
        factors = tree[1:]
        if factors and factors[0][0] == "num" and float(factors[0][1]) < 0:
            c = -float(factors[0][1])
            rest = ([] if c == 1.0 else [["num", c]]) + list(factors[1:])
            return "-" + "*".join(_atom(f) for f in rest)
        return "*".join(_atom(f) for f in factors)
    terms = [text(term) for term in tree[1:]]
    # sympy puts numbers first (-5 + t): a positive one reads better first, a negative last.
    numbers = [x for x in terms if _is_number(x)]
    ordered = ([x for x in numbers if not x.startswith("-")]
               + [x for x in terms if not _is_number(x)]
               + [x for x in numbers if x.startswith("-")])
    out = ordered[0]
    for term in ordered[1:]:
        out += f" - {term[1:]}" if term.startswith("-") else f" + {term}"
    return out


def _is_number(text_: str) -> bool:
    try:
        float(text_)
    except ValueError:
        return False
    return True


def _atom(tree: Tree) -> str:
    out = text(tree)
    simple = tree[0] in ("t", "fn") or (tree[0] == "pow" and not out.startswith("1/")) or (
        tree[0] == "num" and float(tree[1]) >= 0)
    return out if simple else f"({out})"
