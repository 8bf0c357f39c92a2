"""Separation at every step (issue 13): the reference measure (method/separation.py), the
compiled engine's neighbour search (engine/proximity.py) against it, and both engines against
brute force over every step, on hand-made and random teams."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl.engine import bodies, cells, compiled, kernel, probing, proximity, tally
from escortctl.engine.common import Run, initial_state
from escortctl.method import separation

from .conftest import PAPER, ROOT

needs_numba = pytest.mark.skipif(not kernel.NUMBA, reason="numba is not installed")
ENGINES = ["numpy", pytest.param("compiled", marks=needs_numba)]

#: Robot a must end 0.3 rad ahead of b, which starts 0.3 rad ahead of a: a overtakes b on the
#: circle R = 2, the two at the same bearing 0.35 mm apart at t = 0.461 s, between the frames
#: of a 10 Hz log; then they settle 2 R sin(0.15) = 0.5975 m apart.
OVERTAKING = """name: overtaking
robots:
  - {id: a, x: 2, y: 0, theta: pi/2}
  - {id: b, x: 2*cos(0.3), y: 2*sin(0.3), theta: pi/2 + 0.3}
graph: {edges: [[a, b]]}
target:
  trajectory: {x: 0, y: 0}
  links: {a: 1.0, b: 1.0}
mission: {radius: 2.0, angular_velocity: 1.0, spacing: [[a, b, 0.3]]}
estimation: {initial: [0, 0]}
simulation: {duration: 1, dt: 0.001, log_rate: 10}
"""


def brute(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(B, n, n): every pair's gap, written out independently of the module (+inf at i = j).
    (Broadcast: q_j - q_i is exactly -(q_i - q_j), and the sum of two radii commutes, so each
    pair's gap is the same number both ways round.)"""
    dx = points[:, None, :, 0] - points[:, :, None, 0]
    dy = points[:, None, :, 1] - points[:, :, None, 1]
    out = np.sqrt(dx * dx + dy * dy) - (radii[:, None] + radii[None, :])
    n = points.shape[1]
    out[:, np.arange(n), np.arange(n)] = np.inf
    return out


def team(rng: np.random.Generator, batch: int, n: int, ties: bool) -> tuple[np.ndarray, ...]:
    points = rng.uniform(-4, 4, (batch, n, 2))
    if ties:  # a coarse grid: equal gaps and robots on one point
        points = np.round(points)
    radii = rng.uniform(0, 0.3, n) * rng.integers(0, 2, n)  # some points, some bodies
    return points, radii


@pytest.mark.parametrize("n", [1, 2, 5, 64, 65, 300])
@pytest.mark.parametrize("ties", [False, True])
def test_the_reference_is_brute_force_at_every_size(n, ties):
    points, radii = team(np.random.default_rng(n), 2, n, ties)
    gaps = brute(points, radii)
    near = separation.nearest(points, radii)
    np.testing.assert_array_equal(near.gap, gaps.min(axis=2, initial=np.inf))
    if n >= 2:
        assert (np.take_along_axis(gaps, near.partner[..., None], 2)[..., 0] == near.gap).all()
        assert (near.partner == np.argmin(gaps, axis=2)).all()  # the lowest index at a tie
        flat = [min((gaps[b, i, j], i, j) for i in range(n) for j in range(i + 1, n))
                for b in range(2)]
        np.testing.assert_array_equal(near.min_gap, [g for g, _, _ in flat])
        np.testing.assert_array_equal(near.pair, [(i, j) for _, i, j in flat])
    else:
        assert (near.min_gap == np.inf).all() and (near.pair == -1).all()
    rows = [(b, i, j) for b in range(2) for i in range(n) for j in range(i + 1, n)
            if gaps[b, i, j] < 0]
    np.testing.assert_array_equal(separation.contacts(points, radii).reshape(-1, 3),
                                  np.array(rows, dtype=int).reshape(-1, 3))


def test_a_batch_measured_in_threads_is_measured_as_in_turn(monkeypatch):
    points, radii = team(np.random.default_rng(7), 5, 300, True)
    alone = separation.nearest(points, radii)  # (300 robots: in turn)
    monkeypatch.setattr(separation, "THREADED_FROM", 2)
    monkeypatch.setattr(separation, "THREADED_WORK", 2)
    monkeypatch.setattr(separation, "_cores", lambda: 2)
    threaded = separation.nearest(points, radii)
    gaps = brute(points, radii)
    np.testing.assert_array_equal(threaded.gap, gaps.min(axis=2))
    np.testing.assert_array_equal(threaded.gap, alone.gap)
    np.testing.assert_array_equal(threaded.partner, alone.partner)


@pytest.mark.parametrize("n", [2, 3, 9])
def test_a_stretch_of_steps_measures_as_its_steps_one_by_one(n):
    # The numpy engine measures a team of points a stretch at a time (bodies.measure_steps).
    # Rounded positions repeat gaps, so the first step at a minimum must be kept, as the
    # step-by-step strict comparisons keep it.
    rng = np.random.default_rng(n)
    radii = np.zeros(n)
    team = bodies.pairs(radii)
    one, many = bodies.allocate(radii, 3), bodies.allocate(radii, 3)
    k = 0
    for stretch in (1, 5, 2, 17):
        points = np.round(rng.uniform(-3, 3, (stretch, 3, n, 2)))
        for s in range(stretch):
            bodies.measure(one, k + s, points[s], team)
        bodies.measure_steps(many, k, points, team)
        k += stretch
        for name in ("closest", "minimum", "pair", "step", "window", "window_pair",
                     "last_pair"):
            np.testing.assert_array_equal(getattr(many, name), getattr(one, name), name)
        if stretch == 5:
            for totals in (one, many):
                bodies.take_window(totals)


def rotation(angle: float) -> np.ndarray:
    """The matrix of the rotation by ``angle``, to apply on the right of row vectors."""
    return np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])


def allocate(n: int) -> proximity.Search:
    """A :class:`~escortctl.engine.proximity.Search` for one team of n robots, allocated as
    the kernel allocates it (``defer`` given, not left to its default): the same types, so
    the compiled code the kernel caches is loaded, not compiled again for the tests (3 s)."""
    return proximity.allocate(1, n, False)


def search_check(seed: int, n: int, theta: float, spin: float = 0.0) -> None:
    """Build the compiled search on a random team, move every robot within its allowance,
    and check that each robot finds exactly its nearest gap whenever it is at most its
    threshold T_i (and nothing below T_i otherwise), as the kernel uses it. With ``spin``,
    the team turns at that rate about a moving target, give or take, so the lists take the
    target's frame: 40 steps later each robot is anywhere within its allowance of where the
    frame takes it."""
    rng = np.random.default_rng(seed)
    points, radii = team(rng, 1, n, ties=seed % 2 == 1)
    pose = np.concatenate([points, np.zeros((1, n, 1))], axis=2)
    truth = brute(points, radii).min(axis=2)
    totals = bodies.allocate(radii, 1)
    totals.closest[...] = truth * rng.uniform(0.5, 1.5, (1, n))  # some set new minima
    totals.last_pair[0] = (-1, -1) if seed % 3 == 0 else (0, 1)
    heading = rng.uniform(-np.pi, np.pi, n)
    velocity = rng.uniform(0, 50, n)[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
    centre, drift, dt, later = np.array([0.3, -0.2]), np.array([3.0, -1.0]), 1e-3, 40
    if spin:  # the frame's velocity field, and a little each robot's own
        relative = points[0] - centre
        velocity = drift + spin * relative @ rotation(np.pi / 2) + 0.01 * velocity
    search = allocate(n)
    proximity.build(0, 0, pose, radii, totals.closest, totals.last_pair, velocity[None], dt,
                    theta, (*centre, *(drift if spin else 0 * drift), spin), search)
    assert search.carried[0] == (spin != 0) and search.direct[0] == (theta == 0)
    if theta > 0:  # later steps: every robot anywhere within its allowance
        there = centre + drift * later * dt if spin else centre
        if spin:
            pose[0, :, :2] = there + (points[0] - centre) @ rotation(spin * later * dt)
        direction = rng.normal(size=(n, 2))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        pose[0, :, :2] += (search.allowance[0] * rng.uniform(0, 1, n))[:, None] * direction
        assert proximity.carry(0, later if spin else 1, *there, dt, search)
        assert outgrown(pose, search) == 0
        if proximity.due(0, pose, 0, totals, search):  # the pair (0, 1) is above U: rebuilt
            assert gaps_now(pose, radii, 0, 1) > search.limit[0]
            proximity.build(0, later, pose, radii, totals.closest, totals.last_pair,
                            velocity[None], dt, theta, (*there, *drift, spin), search)
    measure_and_check(pose, radii, totals, search)


def gaps_now(pose: np.ndarray, radii: np.ndarray, i: int, j: int) -> float:
    """The gap of robots i and j of member 0 (the expression of the kernel)."""
    return proximity._gap(*pose[0, i, :2], *pose[0, j, :2], radii[i] + radii[j])


def outgrown(pose: np.ndarray, search: proximity.Search) -> int:
    """How many robots of member 0 the lists' check finds beyond their allowances: the
    kernel's expression (its Python, given arrays: elementwise, the same operations, so the
    same numbers) over all the robots at once, as a call per robot took 6 us."""
    check = getattr(proximity.outgrown, "py_func", proximity.outgrown)
    reference = search.reference[0]
    return int(np.count_nonzero(check(pose[0, :, 0], pose[0, :, 1], *search.motion[0],
                                      reference[:, 0], reference[:, 1], search.allowance[0])))


def measure_and_check(pose: np.ndarray, radii: np.ndarray, totals, search) -> tuple[int, int]:
    """Measure member 0 at ``pose`` as the kernel does (a scan of each robot's list, or a
    direct search without lists, within T_i) and check it against brute force: each robot's
    nearest gap whenever it is at most T_i (and nothing below T_i otherwise), its partner and
    the contacts. Returns the step's closest pair (the one the kernel reports)."""
    n = pose.shape[1]
    gaps = brute(pose[..., :2], radii)[0]
    nearest = gaps.min(axis=1)
    level = np.zeros(1)
    tally.level(pose, radii, totals.last_pair, search.limit, level)
    assert level[0] >= nearest.min()  # G(k) bounds the step's smallest gap
    closest = totals.closest
    threshold = np.maximum(np.minimum(closest[0], search.cutoff[0]), max(level[0], 0.0))
    near = np.full((1, n), np.inf)
    partner = np.full((1, n), -1)
    touching = np.zeros((1, n), dtype=np.int64)
    if search.direct[0]:
        probing.probe(0, radii, closest, level[0], search, near, partner, touching)
    else:
        for i in range(n):
            near[0, i], partner[0, i], touching[0, i] = proximity.scan(
                0, i, pose, radii, threshold[i], search.listing, search.length, search.order,
                search.runs, search.run_count)
    due = nearest <= threshold
    np.testing.assert_array_equal(near[0, due], nearest[due])
    assert (near[0, ~due] > threshold[~due]).all()
    assert (gaps[np.arange(n)[due], partner[0, due]] == nearest[due]).all()
    assert (partner[0, due] == np.argmin(gaps[due], axis=1)).all()
    above = np.triu(gaps < 0, 1).sum(axis=1)
    if search.direct[0]:  # a direct search may meet a robot twice: only "any" is used
        np.testing.assert_array_equal(touching[0] > 0, above > 0)
    else:
        np.testing.assert_array_equal(touching[0], above)
    first = int(np.flatnonzero(near[0] == near[0].min())[0])  # as tally.fold finds it
    pair = min(first, int(partner[0, first])), max(first, int(partner[0, first]))
    assert pair == min(zip(*np.nonzero(np.triu(gaps == nearest.min(), 1)), strict=True))
    np.minimum(closest, near, out=closest)
    return pair


def follow(path, velocity, target, radii: np.ndarray, steps: int, spin: float,
           dt: float = 1e-3) -> int:
    """Run member 0's lists over ``steps`` steps as the kernel does, checking every step
    against brute force (:func:`measure_and_check`): the robots at ``path(k)`` (n, 2) with
    velocities ``velocity(k)`` (what the allowances are built from: a guess, right or wrong),
    the target at and moving at ``target(k)``, the lists' frame turning at ``spin``. Returns
    how many times the lists were built."""
    n = len(radii)
    totals = bodies.allocate(radii, 1)
    search = allocate(n)
    # rebuild is inlined into the kernel, so never compiled on its own: its Python body
    # calls the compiled relist and build, as the kernel's code does.
    rebuild = getattr(proximity.rebuild, "py_func", proximity.rebuild)
    near = np.full((1, n), np.inf)  # (folded by measure_and_check already)
    for k in range(steps):
        pose = np.concatenate([path(k), np.zeros((n, 1))], axis=1)[None]
        (cx, cy), (vx, vy) = target(k)
        frame, guess = (cx, cy, vx, vy, spin), velocity(k)[None]
        if k == 0:
            rebuild(0, 0, pose, near, guess, dt, frame, search, totals, True)
        else:
            out = 1
            if not search.direct[0] and proximity.carry(0, k, cx, cy, dt, search):
                out = outgrown(pose, search)
            if proximity.due(0, pose, out, totals, search):
                rebuild(0, k, pose, near, guess, dt, frame, search, totals, False)
        totals.last_pair[0] = measure_and_check(pose, radii, totals, search)
    return int(totals.tuning[0, 1])


#: The team of the rigid-frame tests: robots 0.26 m apart on a circle of 5 m about a target
#: moving at (2, 0.5) m/s, turning about it at 2 rad/s (10 m/s), each drifting a little.
RING_N, RING_R, RING_SPIN, TARGET_V = 120, 5.0, 2.0, np.array([2.0, 0.5])


def ring(k: int, spin: float = RING_SPIN, wobble: float = 0.002, dt: float = 1e-3
         ) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (n, 2) of the ring's robots at step k: angles 2 pi i / n +
    spin t + wobble sin(3 t + i), distances R + wobble sin(2 t + i / 2) from the target."""
    t, i = k * dt, np.arange(RING_N)
    phi = 2 * np.pi * i / RING_N + spin * t + wobble * np.sin(3 * t + i)
    rho = RING_R + wobble * np.sin(2 * t + i / 2)
    out, along = np.stack([np.cos(phi), np.sin(phi)], 1), np.stack([-np.sin(phi), np.cos(phi)], 1)
    phi_rate = spin + 3 * wobble * np.cos(3 * t + i)
    rho_rate = 2 * wobble * np.cos(2 * t + i / 2)
    velocity = (TARGET_V + rho_rate[:, None] * out + (rho * phi_rate)[:, None] * along)
    return target_of(k, dt)[0] + rho[:, None] * out, velocity


def target_of(k: int, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The rigid-frame tests' target at step k: its position and velocity."""
    return np.array([1.0, -1.0]) + TARGET_V * k * dt, TARGET_V


def test_the_lists_last_in_the_targets_frame():
    # The team moves at 10 m/s, but the gaps change by 2 cm/s at most: in the target's frame
    # the lists last (theta doubles, and they last about as many steps); in a frame that
    # does not turn (the identity, or the target's translation alone) far less. Exact at
    # every step either way.
    radii = np.full(RING_N, 0.1)
    turning = follow(lambda k: ring(k)[0], lambda k: ring(k)[1], target_of, radii, 1000,
                     RING_SPIN)
    fixed = follow(lambda k: ring(k)[0], lambda k: ring(k)[1], target_of, radii, 1000, 0.0)
    assert turning <= 12 and fixed >= 3 * turning  # (11 and 43: theta starts at 4)


def test_a_robot_leaving_the_formation_at_speed_is_measured_exactly():
    # Robot 120 crosses the ring at 30 m/s through the target, touching robots on its way
    # in and out (bodies 0.1 m); every step exact, whatever the lists' frame.
    def path(k: int) -> np.ndarray:
        crossing = target_of(k)[0] + np.array([-8.0 + 0.03 * k, 0.013])
        return np.vstack([ring(k)[0], crossing])

    def velocity(k: int) -> np.ndarray:
        return np.vstack([ring(k)[1], TARGET_V + np.array([30.0, 0.0])])

    radii = np.full(RING_N + 1, 0.1)
    assert min(brute(path(k)[None], radii)[0, RING_N].min() for k in range(0, 600, 5)) < 0
    follow(path, velocity, target_of, radii, 600, RING_SPIN)


@pytest.mark.parametrize("case", ["wrong turn", "transient"])
def test_a_wrong_frame_costs_rebuilds_never_exactness(case):
    # The allowances are built from velocities that say the team turns rigidly at 2 rad/s:
    # it turns at 3 ("wrong turn"), or it is still converging onto the circle from a
    # scatter ("transient"): the lists end early and often, and every step is still exact.
    assert wrong_frame(case, 300) >= 10


def wrong_frame(case: str, steps: int) -> int:
    """The lists' builds over ``steps`` steps of a case of the test above (checked)."""
    radii = np.full(RING_N, 0.05)
    scatter = np.random.default_rng(7).uniform(-8, 8, (RING_N, 2))

    def path(k: int) -> np.ndarray:
        if case == "wrong turn":
            return ring(k, spin=3.0)[0]
        settled = np.exp(-k / 150)
        return settled * (target_of(k)[0] + scatter) + (1 - settled) * ring(k)[0]

    return follow(path, lambda k: ring(k)[1], target_of, radii, steps, RING_SPIN)


@pytest.mark.parametrize("spin", [0.0, 2.0])
@pytest.mark.parametrize("theta", [0.0, 1.0, 8.0])
@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_search_finds_every_partner_within_the_threshold(seed, theta, spin):
    search_check(seed, 40 + 37 * seed, theta, spin)


@pytest.mark.parametrize("seed", range(3))
def test_a_direct_search_across_empty_bands_finds_every_partner(seed):
    # A dense annulus one or a few of the index's bands wide (cells.WIDER) and a few
    # robots far inside and outside it, some with wide thresholds: most bands
    # between them are empty, which the direct search skips (band_next). The robots are
    # numbered at random, as a random start leaves them. Exact against brute force,
    # contacts included.
    rng = np.random.default_rng(seed)
    dense, far = 600, 12
    phi = rng.uniform(0, 2 * np.pi, dense)
    rho = 1.2 + rng.uniform(-0.05, 0.05, dense)
    points = np.concatenate([np.stack([rho * np.cos(phi), rho * np.sin(phi)], 1),
                             rng.uniform(-30, 30, (far, 2))])
    points = points[rng.permutation(dense + far)][None]
    n = dense + far
    radii = np.zeros(n)
    radii[rng.choice(n, 60, replace=False)] = 0.01  # a few bodies in contact
    pose = np.concatenate([points, np.zeros((1, n, 1))], axis=2)
    gaps = brute(points, radii)
    totals = bodies.allocate(radii, 1)
    totals.closest[...] = gaps.min(axis=2) * rng.uniform(0.5, 3.0, (1, n))
    totals.last_pair[0] = np.unravel_index(np.argmin(gaps[0]), (n, n))
    search = allocate(n)
    proximity.build(0, 0, pose, radii, totals.closest, totals.last_pair, np.zeros((1, n, 2)),
                    1e-3, 0.0, (0.0, 0.0, 0.0, 0.0, 0.0), search)
    bands = search.bands[0]
    start, base = search.start[0], search.band_base[0]
    holding = start[base[:bands]] < start[base[1:bands + 1]]
    assert holding.sum() >= 4 and bands > 10 * holding.sum()  # mostly empty bands
    following = search.band_next[0]
    for j in range(bands):  # the first band from j on that holds a robot
        later = np.flatnonzero(holding[j:])
        assert following[j] == (j + later[0] if later.size else bands)
    assert (gaps[0] < 0).any()
    measure_and_check(pose, radii, totals, search)


@pytest.mark.parametrize("theta", [0.0, 4.0])
def test_robots_all_at_one_distance_from_the_target_are_measured(theta):
    # 24 robots at integer points of the circle of 1105 m about the target (so each one's
    # distance is exactly 1105): the index's bands are then 1e-300 wide, and a query's reach
    # in bands, beyond int64, converted to anything in compiled code: the first step's
    # search for a robot near each one never ended. Now clamped first.
    lattice = set()
    for x in range(-1105, 1106):
        y = math.isqrt(1105 ** 2 - x * x)
        if x * x + y * y == 1105 ** 2:
            lattice |= {(x, y), (x, -y)}
    points = np.array(sorted(lattice), dtype=float)
    points = points[::max(1, len(points) // 24)][:24]
    n = points.shape[0]
    assert n == 24 and (np.hypot(points[:, 0], points[:, 1]) == 1105.0).all()
    pose = np.concatenate([points, np.zeros((n, 1))], axis=1)[None]
    radii = np.zeros(n)
    totals = bodies.allocate(radii, 1)  # the run's first step: no closest pair yet
    search = allocate(n)
    proximity.build(0, 0, pose, radii, totals.closest, totals.last_pair, np.zeros((1, n, 2)),
                    1e-3, theta, (0.0, 0.0, 0.0, 0.0, 0.0), search)
    assert search.bands[0] == 1
    gaps = brute(points[None], radii)[0]
    totals.last_pair[0] = np.unravel_index(np.argmin(gaps), (n, n))
    measure_and_check(pose, radii, totals, search)


def test_the_compiled_search_runs_without_numba():
    # The same checks with numba blocked: kernel, proximity and tally run as plain Python.
    script = ("import sys\nsys.modules['numba'] = None\n"
              "from tests.test_separation import search_check, wrong_frame\n"
              "for theta in (0.0, 4.0):\n"
              "    search_check(4, 60, theta)\n    search_check(5, 45, theta, 2.0)\n"
              "assert wrong_frame('transient', 60) >= 5\n"
              "from escortctl.engine import jit\nprint(jit.NUMBA)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]


def test_the_gap_twin_is_the_reference_bit_for_bit():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 10.0 ** rng.uniform(-6, 3, (2, 500, 1)), (2, 500, 2))
    r = rng.uniform(0, 1, (500, 2))
    twin = getattr(proximity._gap, "py_func", proximity._gap)
    ours = [twin(*a[k], *b[k], r[k, 0] + r[k, 1]) for k in range(500)]
    np.testing.assert_array_equal(ours, separation.gap(a, b, r[:, 0] + r[:, 1]))
    swapped = [twin(*b[k], *a[k], r[k, 1] + r[k, 0]) for k in range(500)]
    np.testing.assert_array_equal(ours, swapped)  # whichever robot asks


def test_the_pseudo_angle_orders_bearings_and_changes_no_faster():
    angle = np.sort(np.random.default_rng(4).uniform(-np.pi, np.pi, 4000))
    twin = getattr(cells.pseudo_angle, "py_func", cells.pseudo_angle)
    p = np.array([twin(np.cos(t), np.sin(t)) for t in angle])
    shifted = np.where(angle < 0, angle + 2 * np.pi, angle)
    order = np.argsort(shifted)
    assert (np.diff(p[order]) >= 0).all() and p.min() >= 0 and p.max() < 4
    assert (np.abs(np.diff(p[order])) <= np.diff(shifted[order]) + 1e-12).all()


def indexed(points: np.ndarray, h: float) -> proximity.Search:
    """The cell index of ``points`` (n, 2) about the origin, for queries of reach h."""
    n = points.shape[0]
    search = allocate(n)
    search.rho[0] = np.hypot(points[:, 0], points[:, 1])
    search.angle[0] = [getattr(cells.pseudo_angle, "py_func", cells.pseudo_angle)(x, y)
                       for x, y in points]
    pose = np.concatenate([points, np.zeros((n, 1))], axis=1)[None]
    cells.index(0, n, h, pose, np.zeros(n), search)
    return search


def test_the_index_widens_bands_whose_cells_would_be_long_and_thin():
    # A ring of 20,000 robots 6 mm thick at R = 40 m (as the benchmark's 100,000 robots pack
    # while they form), searched within 3.5 mm: bands of that would make cells 3.5 by 21 mm,
    # a query crossing several bands for one robot in each. The bands are WIDER times the
    # side of a square cell of one robot instead, at most WIDEST times the reach (searched
    # within 1 mm), and a search wider than that keeps its reach.
    rng = np.random.default_rng(3)
    n = 20_000
    phi = rng.uniform(0, 2 * np.pi, n)
    rho = 40 + rng.uniform(-0.003, 0.003, n)
    ring_points = np.stack([rho * np.cos(phi), rho * np.sin(phi)], 1)
    square = np.sqrt(2 * np.pi * 40 * 0.006 / n)  # the side of a cell of one robot: 8.7 mm
    ring_index = indexed(ring_points, 3.5e-3)
    width = 1 / ring_index.frame[0, 3]
    assert 0.5 * cells.WIDER * square < width < 2 * cells.WIDER * square
    assert ring_index.bands[0] <= 2
    narrow = indexed(ring_points, 1e-3)
    assert 1 / narrow.frame[0, 3] == pytest.approx(cells.WIDEST * 1e-3, rel=1e-12)
    # A square of robots 0.7 m apart about the origin, searched within 5 m: bands of 5 m.
    grid = rng.uniform(-50, 50, (n, 2))
    disc_index = indexed(grid, 5.0)
    assert 1 / disc_index.frame[0, 3] == pytest.approx(5.0, rel=1e-12)
    # Either way each query still finds every robot within its reach.
    for search, points, reach in ((ring_index, ring_points, 2e-3),
                                  (narrow, ring_points, 2e-3), (disc_index, grid, 5.0)):
        runs = np.zeros((cells.RUNS, 2), np.int64)
        for i in rng.choice(points.shape[0], 50, replace=False):
            count = cells.query(search.rho[0, i], search.angle[0, i], reach, search.frame[0],
                                search.bands[0], search.band_base[0], search.band_low[0],
                                search.band_scale[0], search.start[0], runs)
            found = {int(search.order[0, q]) for a, z in runs[:count] for q in range(a, z)}
            near = np.flatnonzero(np.hypot(*(points - points[i]).T) <= reach)
            assert set(near.tolist()) <= found


def test_the_small_sort_sorts_as_numpy_does():
    # cells.sort_few stands in for np.sort (the allowances' median) and np.unique (a robot's
    # contacts): ties, infinities and NaN (last, as numpy puts it), as compiled; sizes past its
    # first gaps (a robot touching hundreds). Signed zeros compare equal: their order is free.
    rng = np.random.default_rng(5)
    edges = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, 1.0, np.nan, -2.5])
    for size in (0, 1, 2, 3, 5, 64, 65, 127, 700, 2000):
        values = rng.choice(np.concatenate([edges, rng.normal(size=8)]), size)
        np.testing.assert_array_equal(cells.sort_few(values), np.sort(values))
        integers = rng.integers(-3, 4, size)
        np.testing.assert_array_equal(cells.sort_few(integers), np.sort(integers))
    values = rng.normal(size=9)
    kept = values.copy()
    cells.sort_few(values)
    np.testing.assert_array_equal(values, kept)  # a copy: the caller's array untouched


def every_step(text: str, overrides: list[str], name: str
               ) -> tuple[engine.Result, list[engine.Frame], scenario.LoadedScenario]:
    loaded = scenario.load_bytes(text.encode(), "x.yaml", [*overrides, "simulation.log_rate=1000"])
    frames: list[engine.Frame] = []
    return engine.simulate(loaded.problem, on_frame=frames.append, engine=name), frames, loaded


def frame_gaps(pose: np.ndarray, radii: np.ndarray, out: np.ndarray, work: np.ndarray
               ) -> np.ndarray:
    """(B, n, n) into ``out``: every pair's gap at one frame, vectorised (the same numbers as
    :func:`brute`: the squares and the sum of radii commute), +inf at i = j. ``work`` is a
    second (B, n, n) array: the same two arrays for every frame, as fresh ones would spend
    three quarters of the time faulting their pages in (600 robots)."""
    x, y = pose[..., 0], pose[..., 1]
    np.subtract(x[:, None, :], x[:, :, None], out=out)
    np.subtract(y[:, None, :], y[:, :, None], out=work)
    np.multiply(out, out, out=out)
    np.multiply(work, work, out=work)
    np.add(out, work, out=out)
    np.sqrt(out, out=out)
    out -= radii[:, None] + radii[None, :]
    out[:, np.arange(len(radii)), np.arange(len(radii))] = np.inf
    return out


def upper_pairs(mask: np.ndarray) -> tuple[np.ndarray, ...]:
    """``np.nonzero(np.triu(mask, 1))`` without the triangle's copy: the pairs i < j where
    ``mask`` holds, in the same (row-major) order."""
    *index, i, j = np.nonzero(mask)
    above = i < j
    return (*(k[above] for k in index), i[above], j[above])


def assert_every_step_is_measured(result: engine.Result, frames: list[engine.Frame],
                                  problem) -> None:
    """The result and the frames against brute force over every step (every step logged)."""
    radii = problem.body_radius
    batch, n = frames[0].pose.shape[:2]
    closest = np.full((batch, n), np.inf)
    minimum, first = np.full(batch, np.inf), np.zeros(batch)
    before = np.zeros((batch, n, n), dtype=bool)
    rows = []
    gaps, work = np.empty((batch, n, n)), np.empty((batch, n, n))
    for k, f in enumerate(frames):
        frame_gaps(f.pose, radii, gaps, work)
        np.minimum(closest, gaps.min(axis=2), out=closest)
        step = gaps.min(axis=(1, 2))
        first = np.where(step < minimum, f.t, first)
        minimum = np.minimum(minimum, step)
        np.testing.assert_array_equal(f.min_gap, step)
        for b in range(batch):
            i, j = f.min_gap_pair[b]
            assert i < j and gaps[b, i, j] == step[b]
            # The least pair (i < j) of the smallest gap is the gaps' first smallest entry
            # in row-major order (they are symmetric, with +inf on the diagonal).
            assert (i, j) == divmod(int(np.argmin(gaps[b])), n)
        # A pair enters contact when its gap is < 0 and was not at the step before.
        touching = gaps < 0
        rows += [(k, b, i, j, gaps[b, i, j]) for b, i, j in zip(*upper_pairs(
            touching & ~before), strict=True)]
        before = touching
    np.testing.assert_array_equal(result.closest_approach, closest)
    np.testing.assert_array_equal(result.min_gap, minimum)
    np.testing.assert_array_equal(result.min_gap_time, first)
    np.testing.assert_array_equal(result.contacts, np.bincount(
        [row[1] for row in rows], minlength=batch))
    listed = [(e.t, e.member, e.pair, e.message) for e in result.events
              if e.message.startswith("collision ")]
    assert listed == [(k * problem.dt, int(b), (int(i), int(j)), bodies.collision_note(
        problem.ids, radii, int(i), int(j), float(g)).removeprefix("warning: "))
        for k, b, i, j, g in rows[:bodies.LISTED_CONTACTS]]
    more = [e for e in result.events if "not listed one by one" in e.message]
    assert len(more) == (len(rows) > bodies.LISTED_CONTACTS)


@pytest.mark.parametrize("name", ENGINES)
def test_a_pass_by_between_two_frames_is_caught(name):
    loaded = scenario.load_bytes(OVERTAKING.encode(), "overtaking.yaml")
    frames: list[engine.Frame] = []
    result = engine.simulate(loaded.problem, on_frame=frames.append, engine=name)
    assert [f.step for f in frames] == list(range(0, 1001, 100))  # 10 Hz
    assert tuple(result.min_gap_pair[0]) == (0, 1)
    assert 0.0003 < result.min_gap[0] < 0.0004 and result.min_gap_time[0] == pytest.approx(0.461)
    seen = [separation.all_pairs(f.pose[..., :2], loaded.problem.body_radius).min_gap[0]
            for f in frames]
    assert min(seen) > 0.03  # no frame shows it: the pass is between t = 0.4 and 0.5 s
    at = next(f for f in frames if f.t == pytest.approx(0.5))
    assert at.min_gap[0] == result.min_gap[0]  # the frame of the interval reports it
    full, every, _ = every_step(OVERTAKING, [], name)
    assert full.min_gap[0] == result.min_gap[0]
    assert_every_step_is_measured(full, every, loaded.problem)
    # Settled by 6 s (8e-5 m from the formation's spacing), logged at 10 Hz: the closest
    # approach is still the engine's own, at every step.
    longer = scenario.load_bytes(OVERTAKING.encode(), "overtaking.yaml",
                                 ["simulation.duration=6"])
    later: list[engine.Frame] = []
    settled = engine.simulate(longer.problem, on_frame=later.append, engine=name)
    assert settled.closest_approach[0] == pytest.approx([result.min_gap[0]] * 2)
    last = separation.all_pairs(later[-1].pose[..., :2], loaded.problem.body_radius)
    assert last.min_gap[0] == pytest.approx(4 * np.sin(0.15), abs=1e-3)  # 2 R sin(delta / 2)


@pytest.mark.parametrize("name", ENGINES)
def test_contacts_enter_leave_and_enter_again(name):
    # Radii summing to just below the settled distance, and heading noise (seeded): the pair
    # touches at once, separates, and touches again at t = 3.862 and 3.909 s.
    result, frames, loaded = every_step(OVERTAKING, [
        "simulation.duration=4", "team.radius=0.2986", "disturbances.heading_noise=0.2"], name)
    assert_every_step_is_measured(result, frames, loaded.problem)
    entries = [e for e in result.events if e.message.startswith("collision a-b: gap -")]
    assert result.contacts[0] == len(entries) >= 3
    assert entries[0].t == pytest.approx(0.001) and entries[1].t == pytest.approx(3.862)
    assert "(centres 0.596 m apart, radii 0.2986 + 0.2986)" in entries[0].message
    assert entries[0].level == "warning"


@pytest.mark.parametrize("name", ENGINES)
def test_case_4_robots_r2_and_r3_pass_21_cm_apart(name):
    loaded = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=2", "criteria.after=1"])
    result = engine.simulate(loaded.problem, engine=name)
    assert tuple(result.min_gap_pair[0]) == (1, 2)  # r2, r3
    assert 0.21 < result.min_gap[0] < 0.22 and result.min_gap_time[0] == pytest.approx(0.645)
    assert result.closest_approach[0, 1:] == pytest.approx([0.2139] * 2, abs=1e-4)
    with_bodies = scenario.load(PAPER / "case-4.yaml", ["simulation.duration=2",
                                                         "criteria.after=1", "team.radius=0.2"])
    result = engine.simulate(with_bodies.problem, engine=name)
    assert result.contacts[0] == 1 and result.min_gap[0] == pytest.approx(0.2139 - 0.4, abs=1e-4)
    (event,) = [e for e in result.events if e.message.startswith("collision")]
    # The event is the step of entry, as the bodies first overlap.
    assert event.message == ("collision r2-r3: gap -0.00356 m (centres 0.396 m apart, "
                             "radii 0.2 + 0.2)")
    assert event.t == pytest.approx(0.557)


RANDOM_TEAM = """name: random-{n}
robots: {{count: {n}, seed: 3, box: [-12, 12, -12, 12]}}
graph: {{topology: ring}}
target:
  trajectory: {{x: 0.5*t, y: 0}}
  links: {{r1: 1.0}}
mission: {{radius: 6, angular_velocity: 0.5, spacing: even}}
control: {{h: {{kind: tanh, gain: 0.2}}}}
simulation: {{duration: 0.3, dt: 0.001}}
"""


@pytest.mark.parametrize("name", ENGINES)
@pytest.mark.parametrize("n", [12, 150, 600])
def test_a_random_team_equals_brute_force_at_every_step(name, n):
    # 12: all pairs; 150: neighbour lists on one core; 600: on every core. The bodies make
    # pairs touch, part and touch again, more often than the events list.
    result, frames, loaded = every_step(RANDOM_TEAM.format(n=n), [f"team.radius={12 / n}"],
                                        name)
    assert_every_step_is_measured(result, frames, loaded.problem)
    assert result.contacts[0] > 0


@pytest.mark.parametrize("name", ENGINES)
def test_a_packed_team_searched_without_lists_equals_brute_force(name):
    # 600 robots in a square metre fly out to a circle of 6 m at up to 30 m/s: they pass each
    # other farther in a step than they are apart, so the compiled engine has no lists and
    # searches a fresh index at (nearly) every step, on every core (600 >= PARALLEL_FROM).
    text = RANDOM_TEAM.format(n=600).replace("[-12, 12, -12, 12]", "[-0.5, 0.5, -0.5, 0.5]")
    overrides = ["team.radius=0.002", "simulation.duration=0.05"]
    result, frames, loaded = every_step(text, overrides, name)
    assert_every_step_is_measured(result, frames, loaded.problem)
    assert result.contacts[0] > 0
    if name == "compiled":  # the index was built anew at nearly every step: no lists
        problem = loaded.problem
        run = Run(problem, np.array(initial_state(problem), dtype=float), None, None)
        compiled.drive(run, None, None)
        assert compiled.every_core(problem.n)
        assert run.bodies.tuning[0, 1] >= 0.9 * problem.steps
        assert run.bodies.tuning[0, 0] == 0.0  # theta 0: a fresh index, searched directly


@pytest.mark.parametrize("name", ENGINES)
def test_failed_robots_still_have_bodies(name):
    # dropout.yaml with r4 failing at t = 0.2 s: it stops where it is, and is still measured.
    path = ROOT / "scenarios" / "robustness" / "dropout.yaml"
    overrides = ["simulation.duration=0.5", "criteria.after=0.1", "failures.0.at=0.2",
                 "team.radius=0.3"]
    result, frames, loaded = every_step(path.read_text(), overrides, name)
    assert not frames[-1].active.all()
    stopped = ~frames[-1].active
    np.testing.assert_array_equal(frames[-1].pose[:, stopped], frames[250].pose[:, stopped])
    assert_every_step_is_measured(result, frames, loaded.problem)


LONE = """name: lone
robots: [{id: a, x: 2, y: 0, theta: pi/2}]
graph: {edges: []}
target:
  trajectory: {x: 0, y: 0}
  links: {a: 1.0}
mission: {radius: 2.0, angular_velocity: 1.0}
simulation: {duration: 0.1, dt: 0.001}
"""


@pytest.mark.parametrize("name", ENGINES)
def test_a_lone_robot_has_no_separation(name):
    loaded = scenario.load_bytes(LONE.encode(), "lone.yaml")
    frames: list[engine.Frame] = []
    result = engine.simulate(loaded.problem, on_frame=frames.append, engine=name)
    assert result.min_gap[0] == np.inf and (result.min_gap_pair == -1).all()
    assert np.isnan(result.min_gap_time[0]) and (result.closest_approach == np.inf).all()
    assert all(f.min_gap[0] == np.inf for f in frames)


def test_the_summary_gives_each_robots_closest_approach_over_every_step(tmp_path):
    # A 40-robot team forming its ring, logged at 5 Hz: between two frames most robots pass
    # closer to a neighbour than at any frame, and only the interval's closest pair is in the
    # samples' clearance. The summary's closest column is the engine's every-step value.
    from rich.console import Console

    from escortctl import run as runner
    from escortctl.reports import summary

    loaded = scenario.load_bytes(RANDOM_TEAM.format(n=40).encode(), "random-40.yaml", [
        "simulation.duration=2", "simulation.log_rate=5", "criteria.after=1"])
    report = runner.run(loaded, None)
    exact = report.closest_approach
    logged = report.samples.clearance.min(axis=0)
    assert (exact <= logged + 1e-12).all() and (exact < logged - 1e-3).sum() >= 10
    console = Console(record=True, width=400)
    console.print(summary.robot_table(report))
    text = console.export_text().splitlines()
    heading = next(line for line in text if "closest m" in line)
    heading = [c.strip() for c in heading.split("┃")[1:-1]]
    rows = [line.split("│")[1:-1] for line in text if line.startswith("│ r")]
    shown = [float(row[heading.index("closest m")]) for row in rows]
    assert shown == pytest.approx(exact[:len(shown)], rel=5e-3)
    # Without a floor the judge does not search every sample's nearest neighbours; with one
    # it does, and the verdicts use them.
    assert "separation" not in report.measures.errors
    floored = runner.run(scenario.load_bytes(RANDOM_TEAM.format(n=40).encode(), "r.yaml", [
        "simulation.duration=2", "simulation.log_rate=5", "criteria.after=1",
        "criteria.separation=0.01"]), None)
    assert "separation" in floored.measures.errors
    assert {v.subject for v in floored.verdicts if v.criterion == "separation"} == set(
        loaded.problem.ids)
