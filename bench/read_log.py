"""Issue 15's target: ``escortctl.read_log`` of a 1,000-robot, 200-frame log in under 1 s.

    python bench/read_log.py [--repeats 5] [--write]

Writes the log once (a ring of 1,000 robots, 200 frames at 50 Hz, on the numpy engine) into a
temporary folder, then times, in this process, medians of ``--repeats`` runs:

- ``ec.read_log``: the file to a Run (the target), and the reader alone below it;
- the derived series (radius, bearing, bearing rate, edge errors: the first access);
- ``run.to_pandas()`` and the exports of the robots table (CSV, Parquet when pyarrow is
  installed), for scale.

With ``--write`` the table goes into bench/RESULTS.md, in its own section (replaced when there
is one), with the machine, the date, the commit and the load average (the machine is shared).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common import record_section  # noqa: E402

import escortctl as ec  # noqa: E402

RING = """name: ring-1000
robots: {count: 1000, seed: 1, box: [-50, 50, -50, 50]}
graph: {topology: ring}
target:
  trajectory: {x: 0.5*t, y: 0}
  links: {r1: 1.0}
mission: {radius: 40, angular_velocity: 0.5, spacing: even}
control: {h: {kind: tanh, gain: 0.2}}
simulation: {duration: 3.98, dt: 0.01, log_rate: 50}
"""
HEADING = "## Reading a log from Python (issue 15)"
NOTES = """Where the reader's time went on a JSON log (before issue 17; logs are protobuf since,
decoded with numpy: bench/state_encoding.py's section): decoding the 95 MB of JSON of the 200
`/escort/state` messages (orjson, about 0.35 s CPU), building the arrays (0.15 s), reading and
decompressing the MCAP chunks (0.15 s), the CRC of the data section (0.04 s). Before issue 15
the reader took 1.3 s CPU and 2.6 s wall on this log in a process that had loaded a scenario
(pydantic, sympy): the cyclic garbage collector walked the process's objects again and again
while millions of dicts were decoded; it is now off while decoding, and the arrays are one
`numpy.fromiter` stream instead of nested lists. Further down would need a binary copy of the
numbers in the log (not done: the log would grow by about half)."""


def timed(function: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds of ``function()``."""
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        function()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls), statistics.median(cpus)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--write", action="store_true", help="record bench/RESULTS.md")
    options = parser.parse_args()
    from escortctl.log import reader

    with tempfile.TemporaryDirectory(prefix="escortctl-bench-") as folder:
        work = Path(folder)
        (work / "ring.yaml").write_text(RING)
        log = work / "ring-1000.mcap"
        ec.simulate(ec.load_scenario(work / "ring.yaml"), log=log, engine="numpy")
        run = ec.read_log(log)
        assert run.pose.shape == (200, 1000, 3), run.pose.shape
        size = log.stat().st_size
        rows = []

        def row(what: str, function: Callable[[], object], target: str = "-") -> float:
            wall, cpu = timed(function, options.repeats)
            verdict = ("-" if target == "-" else "met" if wall < 1.0 else
                       "met in CPU time; NOT met in wall time (a loaded machine)" if cpu < 1.0
                       else "NOT met")
            rows.append((what, f"{wall:.2f} s (CPU {cpu:.2f} s)", target, verdict))
            return wall

        row("`ec.read_log`: a 1,000-robot, 200-frame log to a Run", lambda: ec.read_log(log),
            "< 1 s")
        row("... of which the reader (`escortctl.log.reader.read`)", lambda: reader.read(log))

        def derived() -> None:
            fresh = ec.read_log(log)
            _ = fresh.radius, fresh.bearing_rate, fresh.edge_error

        row("`ec.read_log` and its radius, bearing rate, edge errors", derived)
        try:
            import pandas  # noqa: F401

            row("`run.to_pandas()` (200,000 rows)", lambda: run.to_pandas())
        except ImportError:
            pass
        row("`ec.export` robots as CSV", lambda: ec.export(run, work / "r.csv"))
        try:
            import pyarrow  # noqa: F401

            row("`ec.export` robots as Parquet", lambda: ec.export(run, work / "r.parquet"))
        except ImportError:
            pass
    load = os.getloadavg()
    machine = (f"{platform.machine()}, {os.cpu_count()} cores, Python "
               f"{platform.python_version()}")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    lines = [HEADING, "",
             f"`python bench/read_log.py` on {machine}; {dt.date.today().isoformat()}, commit "
             f"{commit}; load average {load[0]:.1f} while it ran (the 2 cores are shared, so "
             f"the CPU time is the steadier figure). The log: {size / 1e6:.1f} MB, medians of "
             f"{options.repeats}.", "",
             "| what | measured | target | verdict |", "|---|---|---|---|",
             *(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows), "", NOTES, ""]
    text = "\n".join(lines)
    print(text)
    if options.write:
        record_section(HEADING, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
