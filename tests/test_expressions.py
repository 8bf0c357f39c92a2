import math
import os

import numpy as np
import pytest

from escortctl.scenario import expressions, symbolic
from escortctl.scenario.errors import ExpressionError

from .conftest import ROOT


@pytest.mark.parametrize(
    ("text", "value"),
    [("pi/2", math.pi / 2), ("2*speed", 0.8), ("-e**2", -math.e**2), ("atan2(1, 1)", math.pi / 4),
     ("max(1, 2) + min(3, -1) + abs(-2)", 3.0), ("sqrt(16) - 2**-1", 3.5), (3, 3.0)],
)
def test_constants(text, value):
    assert expressions.constant(text, {"speed": 0.4}) == pytest.approx(value)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("__import__('os')", "`__import__` is not an allowed function"),
        ("().__class__", "attribute access is not allowed"),
        ("(lambda: 1)()", "only named functions can be called"),
        ("[x for x in y]", "a comprehension is not allowed"),
        ("foo + 1", "`foo`: unknown name"),
        ("9**9**9**9", "is too large"),
        ("'a'", "only numbers are allowed"),
        ("1/0", "divides by zero"),
        ("log(-1)", "outside the function's domain"),
        ("(-8)**(1/3)", "is not a real number"),
        ("sin(1, 2)", "sin() takes 1 argument, got 2"),
        ("sin", "a function must be called"),
        ("t + 1", "`t` (time) is not allowed here"),
        ("1 +", "not a valid expression"),
        ("x" * 2000, "at most 1000"),
        ("-" * 500 + "1", "nested more than"),
        ("(" * 300 + "1" + ")" * 300, "not a valid expression"),
        ("1 < 2", "a comparison is not allowed"),
        ("1 // 2", "the operator is not allowed"),
        ("", "empty"),
        ("1e999", "not finite"),
    ],
)
def test_rejected(text, fragment):
    with pytest.raises(ExpressionError, match=None) as info:
        expressions.constant(text, {})
    assert fragment in str(info.value)


def test_error_names_the_column():
    with pytest.raises(ExpressionError) as info:
        expressions.check("2*t + bogus", {}, allow_time=True)
    assert info.value.column == 7


def test_derivatives_are_exact():
    d = symbolic.derivatives("5*sin(speed*t - pi/8)", {"speed": 0.4})
    t = np.linspace(0, 20, 101)
    np.testing.assert_allclose(d.value(t), 5 * np.sin(0.4 * t - np.pi / 8), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.first(t), 2 * np.cos(0.4 * t - np.pi / 8), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.second(t), -0.8 * np.sin(0.4 * t - np.pi / 8), atol=1e-12)


def test_derivative_of_abs_min_max():
    d = symbolic.derivatives("abs(t - 1) + max(t, 2) + min(t, 0.5)")
    t = np.array([0.0, 0.25, 1.5, 3.0])
    np.testing.assert_allclose(d.first(t), [-1 + 0 + 1, -1 + 0 + 1, 1 + 0 + 0, 1 + 1 + 0])
    np.testing.assert_allclose(d.second(t), 0.0)


def test_constant_trajectory_has_zero_derivatives():
    d = symbolic.derivatives(3)
    t = np.linspace(0, 1, 5)
    np.testing.assert_array_equal(d.value(t), 3.0)
    np.testing.assert_array_equal(d.first(t), 0.0)


def test_no_eval_or_exec_anywhere_in_the_package():
    import ast
    from pathlib import Path

    import escortctl

    forbidden = {"eval", "exec", "lambdify", "sympify", "parse_expr", "compile"}
    for source in Path(escortctl.__file__).parent.rglob("*.py"):
        tree = ast.parse(source.read_text())
        for node in ast.walk(tree):
            name = getattr(node, "id", None) or getattr(node, "attr", None)
            if isinstance(node, ast.Attribute) and name == "compile":
                continue  # re.compile
            if isinstance(node, ast.Name | ast.Attribute) and name in forbidden:
                raise AssertionError(f"{source.name}:{node.lineno} uses {name}")


def test_cached_derivatives_are_identical_and_need_no_sympy(tmp_path):
    from escortctl.scenario.cache import Cache

    cache = Cache(tmp_path)
    t = np.linspace(0, 20, 2001)
    text, params = "5*sin(speed*t - pi/8) + abs(t - 3) + max(t, 2)", {"speed": 0.4}
    fresh = symbolic.derivatives(text, params, cache)
    assert len(list(tmp_path.iterdir())) == 1
    cached = symbolic.derivatives(text, params, cache)
    for a, b in zip((fresh.value, fresh.first, fresh.second),
                    (cached.value, cached.first, cached.second), strict=True):
        np.testing.assert_array_equal(a(t), b(t))
    # Another value of a param is another entry, not a stale hit.
    other = symbolic.derivatives(text, {"speed": 0.5}, cache)
    assert not np.array_equal(other.first(t), fresh.first(t))
    # A damaged entry is derived again; an unusable cache directory is no error.
    for entry in tmp_path.iterdir():
        entry.write_text('["garbage"')
    again = symbolic.derivatives(text, params, cache)
    np.testing.assert_array_equal(again.first(t), fresh.first(t))
    blocked = tmp_path / "file"
    blocked.write_text("")
    symbolic.derivatives(text, params, Cache(blocked / "sub"))


def test_the_bundled_scenarios_derivatives_ship_with_the_package(tmp_path):
    # A first run of a bundled scenario after an install needs no sympy (0.3-0.5 s).
    import subprocess
    import sys

    from escortctl.scenario import shipped

    assert shipped.missing() == {}, "run python -m escortctl.scenario.shipped"
    code = ("import sys; from escortctl import scenario;"
            f" scenario.load({str(ROOT / 'scenarios' / 'paper' / 'case-4.yaml')!r});"
            " print('sympy' in sys.modules)")
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env={**os.environ, "ESCORTCTL_CACHE": str(tmp_path)})
    assert fresh.stdout.strip() == "False", fresh.stderr


def test_a_cache_hit_imports_no_sympy(tmp_path):
    import subprocess
    import sys

    code = ("import sys; from escortctl.scenario import symbolic;"
            " from escortctl.scenario.cache import Cache;"
            f" symbolic.derivatives('2*t + sin(t)', {{}}, Cache(__import__('pathlib')"
            f".Path({str(tmp_path)!r}))); print('sympy' in sys.modules)")
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert first.stdout.strip() == "True" and second.stdout.strip() == "False", (
        first.stderr + second.stderr)
