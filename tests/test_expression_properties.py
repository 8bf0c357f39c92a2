"""Property tests of escortctl.scenario.expressions (hypothesis).

(a) Arbitrary text never crashes the checker or the constant evaluator with anything but an
    ExpressionError, and never hangs.
(b) For random valid expressions of t, the exact first derivative matches a central finite
    difference of the value.
"""

from __future__ import annotations

import math

import numpy as np
import sympy  # noqa: F401  (imported up front so the first example does not pay for it)
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from escortctl.scenario import expressions, symbolic
from escortctl.scenario.errors import ExpressionError

# ----------------------------------------------------------------------------- (a) robustness

_CHARS = "0123456789+-*/()., etpisncoqrxa_[]'\"**"
_TOKENS = [
    *expressions.FUNCTIONS, "pi", "e", "t", "speed", "__import__", "lambda", "os", ".", ",",
    "(", ")", "**", "*", "/", "+", "-", "9", "0", "1e308", "0.5", "9**9", " ", "[", "]", "'",
    "if", "else", ":", "=", "==", "<", "not", "and", "%", "//", "@", "j", "_", "\n", "\\", "\x00",
]

texts = st.one_of(
    st.text(max_size=60),
    st.text(alphabet=_CHARS, max_size=60),
    st.lists(st.sampled_from(_TOKENS), max_size=25).map("".join),
    # Long inputs around the length, node and depth limits.
    st.integers(0, 1200).map(lambda n: "-" * n + "t"),
    st.integers(0, 600).map(lambda n: "t" + "+t" * n),
    st.integers(0, 80).map(lambda n: "sin(" * n + "t" + ")" * n),
    st.integers(0, 300).map(lambda n: "(" * n + "9**9" + ")" * n),
    st.integers(1, 12).map(lambda n: "**".join(["9"] * n)),
)

_ROBUST = settings(max_examples=300, deadline=1000,
                   suppress_health_check=[HealthCheck.too_slow])


@_ROBUST
@given(texts)
def test_constant_only_raises_expression_error(text: str) -> None:
    try:
        value = expressions.constant(text, {"speed": 0.4})
    except ExpressionError:
        return
    assert isinstance(value, float)
    assert math.isfinite(value)


@_ROBUST
@given(texts)
def test_check_only_raises_expression_error(text: str) -> None:
    try:
        checked = expressions.check(text, {}, allow_time=True)
    except ExpressionError:
        return
    assert isinstance(checked, expressions.Checked)
    assert checked.text == text.strip()


# ----------------------------------------------------------------------------- (b) derivatives

_numbers = st.one_of(
    st.integers(0, 9).map(str),
    st.floats(0.1, 3.0, allow_nan=False).map(lambda x: f"{x:.3g}"),
)
_leaves = st.one_of(st.just("t"), st.just("t"), _numbers)  # t twice as often as a number


def _tree(depth: int) -> st.SearchStrategy[str]:
    if depth == 0:
        return _leaves
    sub = _tree(depth - 1)
    unary = st.tuples(st.sampled_from(["sin", "cos", "exp", "tanh", "-"]), sub).map(
        lambda p: f"{p[0]}({p[1]})")
    binary = st.tuples(sub, st.sampled_from("+-*/"), sub).map(
        lambda p: f"({p[0]}){p[1]}({p[2]})")
    # Pick the node kind from a number so that leaves are rare and the trees are not trivial.
    return st.sampled_from([0, 1, 1, 1, 2, 2, 2, 2, 2, 2]).flatmap(
        lambda kind: (_leaves, unary, binary)[kind])


trees = _tree(4)
# Times on a 0.01 s grid in [0, 5], like simulation steps. (Arbitrary floats find t = 1e-120,
# where an exact derivative such as that of t/sin(t*exp(t)) cancels catastrophically in floats:
# a limit of floating point, not of the derivative.)
points = st.lists(st.integers(0, 500).map(lambda k: k / 100), min_size=3, max_size=3)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees, points)
def test_first_derivative_matches_finite_difference(text: str, ts: list[float]) -> None:
    try:
        d = symbolic.derivatives(text)
    except ExpressionError:
        reject()  # e.g. a constant sub-tree that divides by zero or overflows
    t = np.array(ts)
    value, first = d.value(t), d.first(t)

    def central(h: float) -> np.ndarray:
        with np.errstate(invalid="ignore"):  # inf - inf where the function blows up: masked
            return (d.value(t + h) - d.value(t - h)) / (2 * h)

    coarse, fine = central(2e-4), central(1e-4)
    # Huge or infinite quotients (a function that blows up nearby) overflow or give inf - inf
    # below; they are masked out by `moderate`, so numpy need not warn about them.
    with np.errstate(over="ignore", invalid="ignore"):
        # Richardson extrapolation: error O(h^4) instead of O(h^2).
        finite_difference = (4 * fine - coarse) / 3
        near = np.concatenate([d.value(t + s) for s in (-2e-4, -1e-4, 1e-4, 2e-4)])
        moderate = (
            np.isfinite(value) & np.isfinite(first) & np.isfinite(coarse) & np.isfinite(fine)
            & (np.abs(value) < 1e3) & (np.abs(first) < 1e3)
            & np.all(np.abs(near.reshape(4, -1)) < 1e3, axis=0)
            # Only where the difference quotient has converged (it does not depend on
            # `first`, so this cannot hide a wrong derivative): fast-varying functions such
            # as cos(exp(t*t)) have huge third derivatives that ruin any finite difference.
            & (np.abs(coarse - fine) <= 1e-5 * (1.0 + np.abs(fine)))
        )
        # Round-off of the difference quotient is about eps * |f| / h; allow for it.
        tolerance = 1e-4 * np.abs(first) + 1e-6 * (1.0 + np.abs(value))
        bad = moderate & ~(np.abs(finite_difference - first) <= tolerance)
    assert not bad.any(), (
        f"{text}: at t = {t[bad]}, derivative {first[bad]} but finite difference "
        f"{finite_difference[bad]}"
    )
