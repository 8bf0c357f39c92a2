"""What the direct search of the separation measure costs a step of 100,000 robots (issue 17),
by hand:

    PYTHONPATH=<worktree> python bench/probe.py [--log ring-100000.mcap] [--repeats 12]

Without lists (robots that pass each other farther in a step than they are apart), each step
of the compiled engine builds a cell index and searches it, robot by robot
(:mod:`escortctl.engine.probing`). This times that search alone, ``probe`` on one core and
``probe_parallel`` on every core, on the poses of a logged run of ``bench/run.py``'s
100,000-robot ring (2 s, log 5 Hz; made with ``escortctl run`` first when ``--log`` is not
given, about a minute), at several of its frames, with each robot's threshold its nearest gap
at that frame (the closest approach m_i can be no larger). Best of ``--repeats``, in ms a
step. Run it once with PYTHONPATH on this tree and once on another (``git worktree add
--detach /tmp/before <commit>``) to compare two versions: each uses its own index and search,
and the script checks the nearest gaps against a k-d tree (scipy). ``--save FILE.npz`` keeps
what both searches found (each robot's nearest gap, partner and contacts, at each frame), and
``--compare FILE.npz`` checks that this tree finds exactly the same, to the bit.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from run import RING  # bench/run.py: run as a script, bench/ is on the path
from scipy.spatial import cKDTree

import escortctl as ec
from escortctl.engine import probing, proximity


def logged_run(work: Path) -> Path:
    """The 100,000-robot ring of bench/run.py, 2 s, log 5 Hz, run by ``escortctl run``."""
    path = work / "ring-100000.yaml"
    path.write_text(RING.format(n=100_000, duration=2, rate=5))
    log = work / "ring-100000.mcap"
    print(f"writing {log} (about a minute)", flush=True)
    done = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", str(path), "-o",
                           str(log), "--max-log-size", "100GB"], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"escortctl run failed: {done.stderr.strip()}")
    return log


def time_search(pose: np.ndarray, target: np.ndarray, repeats: int
                ) -> tuple[float, float, dict[str, np.ndarray]]:
    """(ms on one core, ms on every core, what each found) of one direct search of ``pose``
    (1, n, 3)."""
    n = pose.shape[1]
    gap, partner_of = cKDTree(pose[0, :, :2]).query(pose[0, :, :2], k=2)
    closest = gap[None, :, 1].copy()
    first = int(np.argmin(gap[:, 1]))
    pair = np.array([[first, partner_of[first, 1]]])
    radius, level = np.zeros(n), float(gap[:, 1].min())
    search = proximity.allocate(1, n)
    proximity.build(0, 1, pose, radius, closest, pair, np.zeros((1, n, 2)), 1e-3, 0.0,
                    (float(target[0]), float(target[1]), 0.5, 0.0, 0.5), search)
    best, found = [], {}
    for name, probe in (("one", probing.probe), ("every", probing.probe_parallel)):
        near = np.full((1, n), np.inf)
        partner = np.full((1, n), -1)
        touching = np.zeros((1, n), np.int64)
        least, touched = probe(0, radius, closest, level, search, near, partner, touching)
        if not np.array_equal(near[0], gap[:, 1]):
            raise SystemExit("the search's nearest gaps differ from the k-d tree's")
        found.update({f"{name}_near": near[0].copy(), f"{name}_partner": partner[0].copy(),
                      f"{name}_touching": touching[0].copy(),
                      f"{name}_totals": np.array([least, touched])})
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            probe(0, radius, closest, level, search, near, partner, touching)
            times.append(time.perf_counter() - start)
        best.append(min(times) * 1e3)
    return best[0], best[1], found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, help="a log of the 100,000-robot ring")
    parser.add_argument("--repeats", type=int, default=12)
    parser.add_argument("--frames", type=int, nargs="+", default=[3, 5, 8, 10])
    parser.add_argument("--save", type=Path, help="keep what the searches found (.npz)")
    parser.add_argument("--compare", type=Path, help="check this tree finds what --save kept")
    args = parser.parse_args()
    log = args.log or logged_run(Path(tempfile.mkdtemp(prefix="escortctl-probe-")))
    print(f"escortctl from {Path(probing.__file__).resolve().parent.parent.parent}; load "
          f"{os.getloadavg()[0]:.2f}; {log}")
    run = ec.read_log(log)
    pose, target = np.asarray(run.pose), np.asarray(run.target)
    kept: dict[str, np.ndarray] = {}
    for frame in args.frames:
        one, every, found = time_search(pose[frame][None].astype(float), target[frame],
                                        args.repeats)
        print(f"t = {run.t[frame]:.1f} s: one core {one:.1f} ms, every core {every:.1f} ms")
        kept.update({f"frame{frame}_{key}": value for key, value in found.items()})
    if args.save:
        np.savez(args.save, **kept)
    if args.compare:
        before = np.load(args.compare)
        differ = sorted(key for key in kept if key not in before
                        or not np.array_equal(before[key], kept[key]))
        if differ:
            raise SystemExit(f"not the same as {args.compare}: {', '.join(differ)}")
        print(f"the same as {args.compare}, to the bit ({len(kept)} arrays)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
