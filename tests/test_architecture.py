"""The package's shape: no import cycles (lazy and TYPE_CHECKING imports included), no module
over 500 lines, a command line of at most 400, and ``escortctl --help`` without the heavy
dependencies."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from escortctl import process

from .conftest import ROOT

PACKAGE = ROOT / "escortctl"
MODULES = {(".".join(p.relative_to(ROOT).with_suffix("").parts)).removesuffix(".__init__"): p
           for p in sorted(PACKAGE.rglob("*.py"))}


def imports(name: str, path: Path) -> set[str]:
    """The escortctl modules ``name`` imports anywhere in its file: at the top, inside
    functions and under ``if TYPE_CHECKING``. ``from a import b`` counts as ``a.b`` when that
    is a module, else as ``a``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from . import x, from ..a import b
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, *([base] if base else [])])
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base)
    return {m for m in found if m in MODULES and m != name}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of more than one module (Tarjan), as sorted lists."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_has_no_cycles():
    graph = {name: imports(name, path) for name, path in MODULES.items()}
    assert graph["escortctl.log.writer"] >= {"escortctl.evaluation.judged"}  # the graph is seen
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    lines = len(MODULES[name].read_text().splitlines())
    assert lines <= (400 if name == "escortctl.cli" else 500), f"{name}: {lines} lines"


def _imported(argv: list[str], modules: set[str]) -> list[str]:
    """Which of ``modules`` a new process that runs the command line ``argv`` imports."""
    code = (f"import sys; sys.argv = ['escortctl', *{argv!r}]\n"
            "from escortctl.cli import app\n"
            "try:\n    app()\nexcept SystemExit:\n    pass\n"
            f"print(sorted(set({sorted(modules)!r}) & set(sys.modules)), file=sys.stderr)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return done.stderr.strip().splitlines()[-1]


def test_help_does_not_import_the_heavy_dependencies():
    assert _imported(["--help"], {"numpy", "pydantic", "matplotlib", "scipy"}) == "[]"


@pytest.mark.parametrize("file", ["paper/case-4.yaml", "examples/star-bodies.yaml"])
def test_a_logged_run_does_not_import_protobuf_or_scipy_linalg(tmp_path, file):
    # Its log's protobuf (the state, its schema, /tf and /scene) is escortctl's own encoding;
    # a small team's bodies are checked for overlaps without a k-d tree (scipy.spatial).
    argv = ["run", str(ROOT / "scenarios" / file), "-q", "--set", "simulation.duration=0.2",
            "--set", "criteria.after=0.1", "-o", str(tmp_path / "run.mcap")]
    assert _imported(argv, {"google.protobuf", "scipy.linalg", "scipy.spatial"}) == "[]"
    assert (tmp_path / "run.mcap").stat().st_size > 0


def test_validating_a_large_team_imports_no_scipy(tmp_path):
    # lambda_2 of more than 300 robots is found with scipy's sparse solvers (0.2 s of import):
    # validate does not print it, so it does not compute it (0.6 -> 0.4 s for 1,000 robots).
    ring = tmp_path / "ring.yaml"
    ring.write_text("name: ring\nrobots: {count: 1000, seed: 1, box: [-50, 50, -50, 50]}\n"
                    "graph: {topology: ring}\ntarget: {trajectory: {x: 0.5*t, y: 0}, "
                    "links: {r1: 1.0}}\nmission: {radius: 40, angular_velocity: 0.5}\n"
                    "control: {h: {kind: tanh, gain: 0.2}}\n"
                    "simulation: {duration: 1, dt: 0.001}\n")
    assert _imported(["validate", str(ring)], {"scipy"}) == "[]"
    assert "valid (1000 robots" in subprocess.run(
        [sys.executable, "-m", "escortctl", "validate", str(ring)], capture_output=True,
        text=True, check=True).stdout


def test_a_check_of_logs_imports_no_engine(tmp_path):
    # It runs nothing: --engine's choices come from the registry, which names the engines'
    # modules without importing them, and no process pool is made for logs.
    from escortctl import run, scenario

    log = tmp_path / "a.mcap"
    run.run(scenario.load(ROOT / "scenarios" / "paper" / "case-4.yaml",
                          ["simulation.duration=0.2", "criteria.after=0.1"]), log)
    heavy = {"escortctl.engine.common", "escortctl.engine.compiled",
             "escortctl.engine.reference", "numba", "concurrent.futures.process"}
    assert _imported(["check", str(log)], heavy) == "[]"
    assert _imported(["check", "--engine", "numpy", str(log)], heavy) == "[]"


@pytest.mark.parametrize("chosen", ["", "3"])
def test_a_command_runs_with_one_blas_thread_unless_the_user_chose(chosen):
    # Set before numpy loads OpenBLAS, which reads it then (escortctl.process.one_blas_thread).
    code = ("import sys; sys.argv = ['escortctl', 'schema', '--help']\n"
            "from escortctl import process\n"
            "def spy():\n"
            "    print('numpy' in sys.modules, file=sys.stderr); real()\n"
            "real, process.one_blas_thread = process.one_blas_thread, spy\n"
            "from escortctl.cli import app\n"
            "try:\n    app()\nexcept SystemExit:\n    pass\n"
            "import os; print(os.environ.get('OPENBLAS_NUM_THREADS'), file=sys.stderr)\n")
    env = {k: v for k, v in os.environ.items() if k not in process.BLAS_THREADS}
    if chosen:
        env["OPENBLAS_NUM_THREADS"] = chosen
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env)
    assert done.stderr.strip().splitlines()[-2:] == ["False", chosen or "1"], done.stderr


def test_the_engine_option_lists_the_engine_registry():
    from escortctl import engine
    from escortctl.cli import Engine

    assert [member.value for member in Engine] == list(engine.ENGINES)
    assert len(Engine) == len(engine.ENGINES)


@pytest.mark.parametrize("chosen", [None, "", "logfire"])
def test_a_command_loads_no_pydantic_plugin_unless_the_user_chose(chosen):
    # pydantic would read every installed package's entry points to find its plugins.
    case4 = str(ROOT / "scenarios" / "paper" / "case-4.yaml")
    code = (f"import sys; sys.argv = ['escortctl', 'validate', {case4!r}]\n"
            "import atexit, os, importlib.metadata as metadata\n"
            "real = metadata.entry_points\n"
            "def spy(**selection):\n"
            "    print('looked for', selection.get('group'), file=sys.stderr)\n"
            "    return real(**selection)\n"
            "metadata.entry_points = spy\n"
            "atexit.register(lambda: print(repr(os.environ.get('PYDANTIC_DISABLE_PLUGINS')),"
            " file=sys.stderr))\n"
            "from escortctl.cli import script\n"
            "script()\n")
    env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
    if chosen is not None:
        env["PYDANTIC_DISABLE_PLUGINS"] = chosen
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 0 and lines[-1] == repr("__all__" if chosen is None else chosen)
    # "" turns none off, "logfire" that one only: pydantic then looks for the others.
    assert ("looked for pydantic" in lines) == (chosen is not None), done.stderr


def test_a_command_in_the_user_s_own_process_leaves_pydantic_s_plugins_alone(monkeypatch):
    from .commandline import cli

    monkeypatch.delenv("PYDANTIC_DISABLE_PLUGINS", raising=False)
    assert cli("validate", str(ROOT / "scenarios" / "paper" / "case-4.yaml")).returncode == 0
    assert "PYDANTIC_DISABLE_PLUGINS" not in os.environ
