"""Separation at every step (issue 13): the reference measure (method/separation.py), the
compiled engine's neighbour search (engine/proximity.py) against it, and both engines against
brute force over every step, on hand-made and random teams."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl.engine import bodies, cells, kernel, proximity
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
    """(B, n, n): every pair's gap, written out independently of the module (+inf at i = j)."""
    batch, n = points.shape[:2]
    out = np.full((batch, n, n), np.inf)
    for i in range(n):
        for j in range(n):
            if i != j:
                lo, hi = min(i, j), max(i, j)
                dx = points[:, hi, 0] - points[:, lo, 0]
                dy = points[:, hi, 1] - points[:, lo, 1]
                out[:, i, j] = np.sqrt(dx * dx + dy * dy) - (radii[lo] + radii[hi])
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


def search_check(seed: int, n: int, theta: float) -> None:
    """Build the compiled search on a random team, move every robot within its allowance,
    and check that each robot finds exactly its nearest gap whenever it is at most its
    threshold T_i (and nothing below T_i otherwise), as the kernel uses it."""
    rng = np.random.default_rng(seed)
    points, radii = team(rng, 1, n, ties=seed % 2 == 1)
    pose = np.concatenate([points, np.zeros((1, n, 1))], axis=2)
    truth = brute(points, radii).min(axis=2)
    closest = truth * rng.uniform(0.5, 1.5, (1, n))  # some robots will set new minima
    pair = np.array([[-1, -1]]) if seed % 3 == 0 else np.array([[0, 1]])
    speed = rng.uniform(0, 50, (1, n))
    search = proximity.allocate(1, n)
    proximity.build(0, 0, pose, radii, closest, pair, speed, 1e-3, theta, 0.3, -0.2, search)
    if theta > 0:  # later steps: every robot anywhere within its allowance
        direction = rng.normal(size=(n, 2))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        pose[0, :, :2] += (search.allowance[0] * rng.uniform(0, 1, n))[:, None] * direction
    gaps = brute(pose[..., :2], radii)[0]
    nearest = gaps.min(axis=1)
    level = search.limit[0]
    if pair[0, 0] >= 0:
        level = min(level, gaps[0, 1])
    assert level >= nearest.min()  # G(k) bounds the step's smallest gap
    threshold = np.maximum(np.minimum(closest[0], search.cutoff[0]), max(level, 0.0))
    near = np.full((1, n), np.inf)
    partner = np.full((1, n), -1)
    touching = np.zeros((1, n), dtype=np.int64)
    if theta == 0:
        proximity.probe(0, radii, closest, level, search, near, partner, touching)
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
    if theta > 0:
        np.testing.assert_array_equal(touching[0], above)
    else:  # a direct search may meet a robot twice: only "any" is used
        np.testing.assert_array_equal(touching[0] > 0, above > 0)


@pytest.mark.parametrize("theta", [0.0, 1.0, 8.0])
@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_search_finds_every_partner_within_the_threshold(seed, theta):
    search_check(seed, 40 + 37 * seed, theta)


def test_the_compiled_search_runs_without_numba():
    # The same checks with numba blocked: kernel, proximity and tally run as plain Python.
    script = ("import sys\nsys.modules['numba'] = None\n"
              "from tests.test_separation import search_check\n"
              "for theta in (0.0, 4.0):\n"
              "    search_check(4, 60, theta)\n    search_check(5, 45, theta)\n"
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


def every_step(text: str, overrides: list[str], name: str
               ) -> tuple[engine.Result, list[engine.Frame], scenario.LoadedScenario]:
    loaded = scenario.load_bytes(text.encode(), "x.yaml", [*overrides, "simulation.log_rate=1000"])
    frames: list[engine.Frame] = []
    return engine.simulate(loaded.problem, on_frame=frames.append, engine=name), frames, loaded


def frame_gaps(pose: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(B, n, n): every pair's gap at one frame, vectorised (the same numbers as
    :func:`brute`: the squares and the sum of radii commute), +inf at i = j."""
    d = pose[:, None, :, :2] - pose[:, :, None, :2]
    gaps = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) - (radii[:, None]
                                                                      + radii[None, :])
    gaps[:, np.arange(len(radii)), np.arange(len(radii))] = np.inf
    return gaps


def assert_every_step_is_measured(result: engine.Result, frames: list[engine.Frame],
                                  problem) -> None:
    """The result and the frames against brute force over every step (every step logged)."""
    radii = problem.body_radius
    batch, n = frames[0].pose.shape[:2]
    closest = np.full((batch, n), np.inf)
    minimum, first = np.full(batch, np.inf), np.zeros(batch)
    before = np.zeros((batch, n, n), dtype=bool)
    rows = []
    for k, f in enumerate(frames):
        gaps = frame_gaps(f.pose, radii)
        np.minimum(closest, gaps.min(axis=2), out=closest)
        step = gaps.min(axis=(1, 2))
        first = np.where(step < minimum, f.t, first)
        minimum = np.minimum(minimum, step)
        np.testing.assert_array_equal(f.min_gap, step)
        for b in range(batch):
            i, j = f.min_gap_pair[b]
            assert i < j and gaps[b, i, j] == step[b]
            assert (i, j) == min(zip(*np.nonzero(np.triu(gaps[b] == step[b], 1)), strict=True))
        # A pair enters contact when its gap is < 0 and was not at the step before.
        touching = gaps < 0
        rows += [(k, b, i, j, gaps[b, i, j]) for b, i, j in zip(*np.nonzero(
            np.triu(touching & ~before, 1)), strict=True)]
        before = touching
    np.testing.assert_array_equal(result.closest_approach, closest)
    np.testing.assert_array_equal(result.min_gap, minimum)
    np.testing.assert_array_equal(result.min_gap_time, first)
    np.testing.assert_array_equal(result.contacts, np.bincount(
        [row[1] for row in rows], minlength=batch))
    listed = [(e.t, e.message) for e in result.events if e.message.startswith("collision ")]
    assert listed == [(k * problem.dt, bodies.collision_note(
        problem.ids, radii, int(b), int(i), int(j), float(g)).removeprefix("warning: "))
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
    settled, later, _ = every_step(OVERTAKING, ["simulation.duration=12"], name)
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
