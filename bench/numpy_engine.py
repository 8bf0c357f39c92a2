"""The numpy engine and the commands' start-up (issue 17): `python bench/numpy_engine.py`.

    python bench/numpy_engine.py [--repeats 5] [--git-ref REF] [--skip-first-run]

Times, for this tree and (with ``--git-ref``) that commit's ``escortctl``, exported with
``git archive`` into a temporary folder (for a before/after on the same machine and load):

- the numpy engine alone on case 4 (3 robots, 20,000 steps), in µs per step, and on the
  1,000-robot ring of ``bench/run.py`` (2 s, 2,000 steps), in robot-steps per second: each in
  a fresh process, ``engine.simulate`` timed inside it;
- as whole processes: ``escortctl run case-4 --engine numpy`` (derivatives cached), the warm
  path ``escortctl run case-4`` (the kernel compiled once into ``~/.cache/escortctl-bench``,
  unless ``NUMBA_CACHE_DIR`` says elsewhere), the *first run after a fresh install*
  (``escortctl run case-4`` with ``--engine auto``, an empty ``ESCORTCTL_CACHE`` and
  ``NUMBA_CACHE_DIR``, ``ESCORTCTL_BACKGROUND_COMPILE=1``: it runs on numpy while a detached
  process compiles the kernel, which is stopped after each run so that it does not load the
  next), ``escortctl validate case-4`` and ``escortctl --help``. The children write and use
  their bytecode (``PYTHONDONTWRITEBYTECODE`` unset), as an installed package has it.

Every figure is the best of ``--repeats`` runs, in wall time and in CPU time (user + system of
the process, from ``wait4``; ``time.process_time`` inside it): the 2 cores are shared, and
the best and the CPU time are the steadier figures. The load average is printed before and
after. Run by hand; the figures go into bench/RESULTS.md with the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from common import child_cost, tree_at
from run import RING as RUN_RING
from run import first_runs  # bench/run.py: the project's one place for the targets

ROOT = Path(__file__).resolve().parent.parent
CASE4 = ROOT / "scenarios" / "paper" / "case-4.yaml"
RING = RUN_RING.format(n=1000, duration=2, rate=10)
#: Run in a child: load a scenario, warm up on a short run, then time the numpy engine.
ENGINE = """
import sys, time
from escortctl import engine, scenario
loaded = scenario.load(sys.argv[1])
engine.simulate(scenario.load(sys.argv[1], ["simulation.duration=0.05",
                                            "criteria.after=0"]).problem, engine="numpy")
wall, cpu = time.perf_counter(), time.process_time()
engine.simulate(loaded.problem, engine="numpy")
print(time.perf_counter() - wall, time.process_time() - cpu, loaded.problem.steps,
      loaded.problem.n)
"""


def child(command: list[str], env: dict[str, str], cwd: Path) -> str:
    """The output of one run of ``command`` (which times itself)."""
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed: {done.stderr}")
    return done.stdout


def timed(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one run, the CPU time of this child alone (``wait4``)."""
    return child_cost(command, cwd, env)[:2]


def best(pairs: list[tuple[float, float]]) -> str:
    walls, cpus = [w for w, _ in pairs], [c for _, c in pairs]
    return f"{min(walls):.2f} s (CPU {min(cpus):.2f} s)"


def engine_alone(path: Path, label: str) -> tuple[str, Callable[[Tree], tuple[float, float]],
                                                   Callable[[list[tuple[float, float]]], str]]:
    """A row timing ``engine.simulate`` on the numpy engine inside a fresh process."""
    steps_n: list[tuple[int, int]] = []

    def once(tree: Tree) -> tuple[float, float]:
        wall, cpu, steps, n = child([sys.executable, "-c", ENGINE, str(path)], tree.env,
                                    tree.scratch).split()
        steps_n.append((int(steps), int(n)))
        return float(wall), float(cpu)

    def show(runs: list[tuple[float, float]]) -> str:
        (steps, n), wall, cpu = steps_n[0], min(w for w, _ in runs), min(c for _, c in runs)
        if n < 10:
            return (f"{1e6 * wall / steps:.0f} µs (CPU {1e6 * cpu / steps:.0f} µs); "
                    f"{wall:.2f} s")
        return f"{steps * n / wall / 1e6:.2f} M (CPU {steps * n / cpu / 1e6:.2f} M)"

    unit = "µs per step" if "case" in label else "robot-steps/s"
    return f"numpy engine alone, {label}: {unit}", once, show


class Tree:
    """One escortctl source tree, its environment and its scratch folder."""

    def __init__(self, source: Path, scratch: Path) -> None:
        self.scratch = scratch
        # Derivatives of case 4 cached by the warm-up below; the bytecode written (a user's
        # install has it: pip compiles it; without it every run compiles escortctl again).
        # The compiled kernel in a lasting folder (keyed on its sources: a tree compiles once).
        kernels = str(Path.home() / ".cache" / "escortctl-bench")
        self.env = {**os.environ, "PYTHONPATH": str(source), "ESCORTCTL_BACKGROUND_COMPILE": "0",
                    "ESCORTCTL_CACHE": str(scratch / "cache"),
                    "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", kernels)}
        self.env.pop("PYTHONDONTWRITEBYTECODE", None)
        for engine in ("numpy", "compiled"):  # exit 1: its criteria fail, so short
            subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", str(CASE4), "-o",
                            str(scratch / "c4.mcap"), "--engine", engine, "--set",
                            "simulation.duration=0.01"], env=self.env, capture_output=True,
                           cwd=scratch)


def rows_of(trees: list[Tree], repeats: int, first_run: bool, ring: Path) -> list[list[str]]:
    """Every row, each measurement taken in turn on every tree (so that a change of the
    machine's load falls on both)."""
    exe = [sys.executable, "-m", "escortctl"]

    def process(*args: str) -> Callable[[Tree], tuple[float, float]]:
        return lambda tree: timed([*exe, *args], tree.env, tree.scratch)

    def fresh(tree: Tree) -> tuple[float, float]:
        return first_runs([*exe, "run", "-q", str(CASE4), "-o", str(tree.scratch / "f.mcap")],
                          tree.scratch, 1, tree.env)[0]

    log = ["-o", "c4.mcap"]
    kinds = [engine_alone(CASE4, "case 4"), engine_alone(ring, "ring n = 1,000"),
             ("`escortctl run case-4 --engine numpy`, whole process",
              process("run", "-q", str(CASE4), *log, "--engine", "numpy"), best),
             ("`escortctl run case-4`, the warm path (the kernel compiled and cached), whole "
              "process", process("run", "-q", str(CASE4), *log), best)]
    if first_run:
        kinds.append(("the first `escortctl run case-4` after a fresh install (empty caches), "
                      "whole process", fresh, best))
    kinds += [("`escortctl validate case-4`", process("validate", str(CASE4)), best),
              ("`escortctl --help`", process("--help"), best)]
    rows = []
    for label, once, show in kinds:
        runs: list[list[tuple[float, float]]] = [[] for _ in trees]
        for _ in range(repeats):
            for k, tree in enumerate(trees):
                runs[k].append(once(tree))
        rows.append([label, *(show(r) for r in runs)])
        print(" | ".join(rows[-1]), file=sys.stderr)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--git-ref", help="also time this commit (e.g. the one before)")
    parser.add_argument("--skip-first-run", action="store_true",
                        help="leave out the fresh-install first run (it starts a compile)")
    args = parser.parse_args()
    print(f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"best of {args.repeats}; load average {os.getloadavg()[0]:.2f} at the start")
    with tempfile.TemporaryDirectory(prefix="escortctl-bench-") as scratch:
        folder = Path(scratch)
        sources = [("this tree", ROOT)]
        if args.git_ref:
            before = tree_at(args.git_ref, folder)
            sources.insert(0, (args.git_ref, before))
        trees = []
        for k, (_, source) in enumerate(sources):
            work = folder / f"work-{k}"
            work.mkdir()
            trees.append(Tree(source, work))
        ring = folder / "ring-1000.yaml"
        ring.write_text(RING)
        rows = rows_of(trees, args.repeats, not args.skip_first_run, ring)
        print("| what | " + " | ".join(name for name, _ in sources) + " |")
        print("|---|" + "---|" * len(sources))
        for row in rows:
            print("| " + " | ".join(row) + " |")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
