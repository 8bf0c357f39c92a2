"""The animation target of issue 16: `python bench/animate.py [--repeats 3] [--git-ref REF]`.

Runs star-bodies (5 robots) for 30 s into a log, then times ``escortctl animate`` of it as a
whole process (wall time and peak resident memory of the child, from ``wait4``; the same as
``/usr/bin/time -v`` reports). The target: at most 10 s and 200 MB. With ``--git-ref`` it also
times that commit's ``escortctl`` (exported with ``git archive`` into a temporary folder), for
a before/after.
Figures go to bench/RESULTS.md by hand, with the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from common import child_cost, tree_at  # bench/: run as a script

ROOT = Path(__file__).resolve().parent.parent
STAR = ROOT / "scenarios" / "examples" / "star-bodies.yaml"


def measure(command: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float]:
    """(wall seconds, peak RSS in MB) of one run of ``command``."""
    wall, _, peak = child_cost(command, cwd, env)
    return wall, peak


def animate(source: Path, log: Path, folder: Path, repeats: int) -> tuple[float, float, int]:
    """Median wall time, largest peak RSS and the GIF's size, of the escortctl in ``source``."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    out = folder / f"{source.name}.gif"
    runs = [measure([sys.executable, "-m", "escortctl", "animate", str(log), "-o", str(out),
                     "-q"], folder, env) for _ in range(repeats)]
    return statistics.median(w for w, _ in runs), max(m for _, m in runs), out.stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--git-ref", help="also time this commit (e.g. the one before)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        log = folder / "star-30s.mcap"
        subprocess.run([sys.executable, "-m", "escortctl", "run", str(STAR), "-o", str(log),
                        "-q", "--set", "simulation.duration=30"], check=True,
                       capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        sources = [("this tree", ROOT)]
        if args.git_ref:
            before = tree_at(args.git_ref, folder)
            sources.append((args.git_ref, before))
        print(f"{platform.machine()}, {os.cpu_count()} cores, Python "
              f"{platform.python_version()}; star-bodies, 5 robots, 30 s at 50 Hz, --speed 2 "
              f"(301 frames); median of {args.repeats}")
        for name, source in sources:
            wall, rss, size = animate(source, log, folder, args.repeats)
            verdict = "met" if wall <= 10 and rss <= 200 else "NOT met"
            print(f"{name}: {wall:.1f} s, {rss:.0f} MB peak, GIF {size / 1e6:.1f} MB "
                  f"(target <= 10 s, <= 200 MB: {verdict})")


if __name__ == "__main__":
    main()
