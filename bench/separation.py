"""What the separation measure costs the compiled engine (issues 13 and 17), by hand:

    PYTHONPATH=<worktree> python bench/separation.py [--repeats 3] [--large]
        [--robots N] [--variant one-core|every-core]

Times the compiled engine alone (``engine.simulate``, no log) on the ring of ``bench/run.py``
at n = 1,000 for 10 s and 2 s of simulated time, best of ``--repeats`` after a warm-up run,
in M robot-steps/s. Run it once with PYTHONPATH on this tree and once on a tree from before
the separation measure (``git worktree add --detach /tmp/nosep 8424cba``): the ratio is the
measure's overhead. Best of, not median: the machine is shared, and the fastest run is the
one least disturbed by others. ``--large`` also runs ``escortctl run`` on the 100,000-robot
ring (2 s, log 5 Hz) under ``/usr/bin/time -v`` and prints its wall time and peak memory.
The engine is driven directly (``compiled.drive`` on a ``Run``), as ``engine.simulate`` does,
so that the lists' builds (``Bodies.tuning[:, 1]``, where the kernel counts them) can be
printed too. ``--robots`` sets the ring's size and ``--variant`` the kernel's variant
whatever the size (the one-core one on 1,000 robots, say, to compare the two on one thread
with ``NUMBA_NUM_THREADS=1``).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from run import RING  # bench/run.py: run as a script, bench/ is on the path

from escortctl import engine, scenario
from escortctl.engine import compiled
from escortctl.engine.common import Run, initial_state


def best_rate(problem, repeats: int) -> tuple[float, float, float]:
    """(best M robot-steps/s of ``repeats`` runs after a warm-up, by the wall clock and by
    the process's CPU time, and the list builds per 10,000 steps of the last run, or nan when
    the engine does not count them). The CPU time is the steadier on a shared machine with
    NUMBA_NUM_THREADS=1 (with more threads it also counts their waits)."""
    work = (problem.steps + 1) * problem.n
    best, best_cpu = 0.0, 0.0
    rebuilds = float("nan")
    for attempt in range(repeats + 1):  # the first: the warm-up
        run = Run(problem, np.array(initial_state(problem), dtype=float), None, None)
        start, cpu = time.perf_counter(), time.process_time()
        compiled.drive(run, None, None)
        if attempt:
            best = max(best, work / (time.perf_counter() - start))
            best_cpu = max(best_cpu, work / (time.process_time() - cpu))
        bodies = getattr(run, "bodies", None)  # absent before the separation measure
        if bodies is not None and bodies.tuning.shape[1] > 1:
            rebuilds = float(bodies.tuning[0, 1]) * 1e4 / (problem.steps + 1)
    return best / 1e6, best_cpu / 1e6, rebuilds


def large(work: Path) -> tuple[float, float]:
    """(wall s, peak GiB) of ``escortctl run`` on the 100,000-robot ring, 2 s, log 5 Hz."""
    path = work / "ring-100000.yaml"
    path.write_text(RING.format(n=100_000, duration=2, rate=5))
    done = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-m", "escortctl", "run",
                           "-q", str(path), "-o", str(work / "big.mcap"), "--max-log-size",
                           "100GB"], cwd=work, capture_output=True, text=True, check=True)
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", done.stderr)
    hours, minutes, seconds = (float(g) if g else 0.0 for g in wall.groups())
    peak = float(re.search(r"Maximum resident set size \(kbytes\): (\d+)",
                           done.stderr).group(1))
    return 3600 * hours + 60 * minutes + seconds, peak / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--durations", type=float, nargs="+", default=[10.0, 2.0])
    parser.add_argument("--robots", type=int, default=1000, help="the ring's size")
    parser.add_argument("--variant", choices=["auto", "one-core", "every-core"],
                        default="auto", help="the kernel's variant, whatever the size "
                        "(auto: by compiled.PARALLEL_FROM)")
    parser.add_argument("--large", action="store_true", help="also n = 100,000 (escortctl run)")
    args = parser.parse_args()
    print(f"escortctl from {Path(engine.__file__).resolve().parent.parent}; load "
          f"{os.getloadavg()[0]:.2f}; NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")
    if args.variant != "auto":  # (the tests' way: compiled.PARALLEL_FROM moved)
        compiled.PARALLEL_FROM = 10**9 if args.variant == "one-core" else 1
    work = Path(tempfile.mkdtemp(prefix="escortctl-sep-"))
    for duration in args.durations:
        path = work / f"ring-{duration:g}.yaml"
        path.write_text(RING.format(n=args.robots, duration=duration, rate=10))
        problem = scenario.load(path).problem
        rate, cpu, rebuilds = best_rate(problem, args.repeats)
        print(f"ring n = {args.robots:,}, {duration:g} s, {args.variant}: {rate:.2f} M "
              f"robot-steps/s ({cpu:.2f} by CPU time); list builds per 10,000 steps: "
              f"{rebuilds:.0f}")
    if args.large:
        wall, peak = large(work)
        print(f"ring n = 100,000, 2 s, escortctl run: {wall:.1f} s, {peak:.2f} GiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
