"""How fast is `escortctl analyze` on large teams (issue 18)? `python bench/analyze.py [--write]`.

Issue 18's targets: at most 1 s for 1,000 robots and 10 s for 100,000. For a path and a ring
of each size (scenarios/examples/random-team.yaml with ``robots.count`` and ``graph.topology``
set, spacing and angular-velocity tolerances 0.05) it times, medians of ``--repeats`` runs:

- the forecast (transient and phase dynamics), as ``analyze --json`` reports it;
- ``analyze()``, every finding (the forecast, the assumptions, the commands at t = 0);
- ``escortctl analyze`` as a whole process (Python, imports, validation included).

With ``--write`` the table is appended to bench/RESULTS.md with the machine, date and commit.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TEAM = ROOT / "scenarios" / "examples" / "random-team.yaml"
TARGETS = {1_000: 1.0, 100_000: 10.0}


def settings(n: int, topology: str) -> list[str]:
    return [f"robots.count={n}", f"graph.topology={topology}", "criteria.spacing=0.05",
            "criteria.angular_velocity=0.05"]


def in_process(n: int, topology: str, repeats: int) -> tuple[float, float, str]:
    """Median seconds of the forecast and of analyze(), and the forecast's methods."""
    from escortctl import scenario
    from escortctl.evaluation import predict

    loaded = scenario.load(TEAM, settings(n, topology))
    predict.analyze(loaded)  # imports and first calls out of the way
    ahead, whole = [], []
    kind = ""
    for _ in range(repeats):
        start = time.perf_counter()
        findings = predict.analyze(loaded)
        whole.append(time.perf_counter() - start)
        spacing = next(f for f in findings if f.quantity == "predicted spacing settling time")
        ahead.append(spacing.seconds)
        kind = spacing.method
    return statistics.median(ahead), statistics.median(whole), kind


def process(n: int, topology: str, repeats: int) -> float:
    """Median seconds of ``escortctl analyze --json`` as a whole process."""
    command = [sys.executable, "-m", "escortctl", "analyze", str(TEAM), "--json"]
    for setting in settings(n, topology):
        command += ["--set", setting]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
        times.append(time.perf_counter() - start)
        json.loads(done.stdout)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="append to bench/RESULTS.md")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    rows = ["| team | forecast | analyze() | whole process | target | verdict | methods |",
            "|---|---|---|---|---|---|---|"]
    for n, target in TARGETS.items():
        for topology in ("path", "ring"):
            ahead, whole, kind = in_process(n, topology, args.repeats)
            wall = process(n, topology, args.repeats)
            verdict = "met" if whole <= target else "NOT met"
            rows.append(f"| {topology}, n = {n:,} | {ahead:.2f} s | {whole:.2f} s | {wall:.2f} s "
                        f"| analyze() <= {target:g} s | {verdict} | {kind} |")
            print(rows[-1], flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    text = (f"\n## analyze on large teams (issue 18), {dt.date.today()}\n\n"
            f"`python bench/analyze.py` on {platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}; commit {commit}; load average {load:.1f} when it "
            f"started. Medians of {args.repeats} runs.\n\n" + "\n".join(rows) + "\n")
    print(text)
    if args.write:
        with (ROOT / "bench" / "RESULTS.md").open("a") as out:
            out.write(text)


if __name__ == "__main__":
    main()
