"""Would lists repaired robot by robot last on the 100,000-robot ring? (issue 17), by hand:

    python bench/reanchoring.py [--robots 100000] [--duration 0.4] [--every 2]

The kernel's neighbour lists (``engine/proximity.py``) are rebuilt for the whole team as soon
as one robot has outgrown its allowance, so on the 100,000-robot ring they would not last a
step, and each step searches a new index instead. Lists could instead be repaired robot by
robot: the robot that outgrew its allowance takes a new anchor (its place now, in the
lists' frame) and a new allowance, gets a new list, and joins the lists of the robots near
its new anchor; the other lists stay. Whether that pays depends on two numbers this script
estimates on the benchmark's ring (``bench/run.py``'s, from its random start), without
changing the engine: for allowances of theta steps (D_i = theta dt |u_i|, |u_i| between the
team's median speed and 4 times it, as the kernel takes them), how many robots outgrow theirs
in a step, and how long a robot's list is (the robots j with
|rho_i - rho_j| - r_i - r_j <= C_i + D_i + D_j, C_i its closest approach so far).

The run is simulated with every step kept (``--robots``, ``--duration`` s); the second half
of it is measured, in the identity and in the target's frame. Its closest approaches are
taken over every ``--every``-th step (a little above the true ones: lists a little longer).
A repair is about one robot's build (``proximity.BUILD_COST``, 100 entries' worth), and a
step without lists about ``DIRECT_COST`` (40) per robot: the per-step cost of repaired lists
is the list's length plus BUILD_COST times the share of robots repaired.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from run import RING  # bench/run.py: run as a script, bench/ is on the path
from scipy.spatial import cKDTree

import escortctl as ec
from escortctl.engine import proximity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100_000)
    parser.add_argument("--duration", type=float, default=0.4)
    parser.add_argument("--every", type=int, default=2)
    args = parser.parse_args()
    n = args.robots
    path = Path(tempfile.mkdtemp()) / "ring.yaml"
    path.write_text(RING.format(n=n, duration=args.duration, rate=1000))
    start = time.perf_counter()
    run = ec.simulate(str(path), engine="compiled")
    print(f"simulated {n:,} robots for {args.duration} s with every step kept in "
          f"{time.perf_counter() - start:.1f} s", flush=True)
    pose, target, t = np.asarray(run.pose), np.asarray(run.target), np.asarray(run.t)
    radius = np.broadcast_to(np.asarray(run.body_radius, dtype=float), (n,))
    dt, spin = float(t[1] - t[0]), 0.5  # the ring's w_d
    first = len(t) // 2
    closest = np.full(n, np.inf)  # m_i, over the steps sampled up to the end
    for k in range(0, len(t) - 1, args.every):
        distance, _ = cKDTree(pose[k, :, :2]).query(pose[k, :, :2], k=2)
        closest = np.minimum(closest, distance[:, 1] - 2 * radius.max())
    closest = np.maximum(closest, 0.0)
    print(f"closest approaches: median {np.median(closest):.4f} m", flush=True)
    for carried in (False, True):
        def place(k: int, carried: bool = carried) -> np.ndarray:
            q = pose[k, :, :2]
            if not carried:
                return q
            turn = -spin * (k - first) * dt
            c, s = np.cos(turn), np.sin(turn)
            return (q - target[k, :2]) @ np.array([[c, -s], [s, c]]).T

        def speed(k: int, place=place) -> np.ndarray:
            step = place(k + 1) - place(k)
            return np.hypot(step[:, 0], step[:, 1]) / dt

        for theta in (1, 2, 4, 8, 16):
            anchor, moving = place(first).copy(), speed(first)
            typical = np.median(moving)
            allowance = theta * dt * np.clip(moving, typical, proximity.FAST * typical)
            repaired = []
            for k in range(first + 1, len(t) - 1):
                here = place(k)
                out = np.hypot(*(here - anchor).T) > allowance
                repaired.append(np.count_nonzero(out))
                if out.any():
                    moving = speed(k)
                    typical = np.median(moving)
                    anchor[out] = here[out]
                    allowance[out] = theta * dt * np.clip(moving[out], typical,
                                                          proximity.FAST * typical)
            tree, sampled, entries = cKDTree(anchor), range(0, n, max(1, n // 4000)), 0
            for i in sampled:
                found = np.array([j for j in tree.query_ball_point(
                    anchor[i], closest[i] + allowance[i] + allowance.max() + 2 * radius.max())
                    if j != i], dtype=np.int64)
                if found.size:
                    gap = np.hypot(*(anchor[found] - anchor[i]).T) - radius[i] - radius[found]
                    entries += np.count_nonzero(
                        gap <= closest[i] + allowance[i] + allowance[found])
            share = np.mean(repaired[2:]) / n
            length = entries / len(sampled)
            cost = length + proximity.BUILD_COST * share
            print(f"{'target' if carried else 'identity':8s} frame, theta {theta:2d}: "
                  f"{share * 100:5.1f} % of the robots repaired a step, lists of "
                  f"{length:6.1f}, cost {cost:6.1f} a robot and step (no lists: "
                  f"{proximity.DIRECT_COST:.0f}); median speed {typical:.1f} m/s", flush=True)


if __name__ == "__main__":
    main()
