import json

import pytest

from escortctl import scenario
from escortctl.scenario.errors import ScenarioError
from escortctl.scenario.model import json_schema

from .commandline import cli
from .conftest import ROOT, SCENARIOS


def load_text(text: str, **kw):
    return scenario.load_bytes(text.encode(), "s.yaml", **kw)


def errors_of(text: str, **kw) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        load_text(text, **kw)
    return [str(i) for i in info.value.issues]


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_bundled_scenarios_validate(path):
    loaded = scenario.load(path)
    assert loaded.problem.n >= 3
    assert loaded.facts.smallest_eigenvalue > 0
    first = path.read_text().splitlines()[0]
    assert first == "# yaml-language-server: $schema=../../schemas/scenario.schema.json"


def test_issue_example_validates_exactly_as_written(case4_text):
    loaded = load_text(case4_text)
    p = loaded.problem
    assert p.ids == ("r1", "r2", "r3")
    assert p.initial_pose[2, 2] == pytest.approx(-3.14159265 / 2)
    assert list(p.delta) == pytest.approx([2.0943951, 2.0943951])
    assert p.steps == 20000 and p.log_every == 20
    assert loaded.facts.smallest_eigenvalue == pytest.approx(0.198062, abs=1e-6)


def test_committed_schema_equals_the_model():
    committed = json.loads((ROOT / "schemas" / "scenario.schema.json").read_text())
    assert committed == json_schema()


def test_schema_command_prints_the_schema():
    done = cli("schema")  # (and in a process of its own: tests/test_commandline.py)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == json_schema()


def test_unknown_key_suggests_the_right_one(case4_text):
    (line,) = errors_of(case4_text.replace("  radius: 3.0 ", "  raduis: 3.0"))[-1:]
    assert "mission.raduis: unknown key 'raduis'; did you mean 'radius'?" in line
    assert line.startswith("s.yaml:22:3:")


def test_all_errors_of_a_file_at_once(case4_text):
    text = case4_text.replace("k1: 5", "k1: -1").replace("dt: 0.001", "dt: zero")
    lines = errors_of(text)
    assert len(lines) == 2
    assert any("control.k1: must be > 0" in s for s in lines)
    assert any("simulation.dt: `zero`: unknown name" in s for s in lines)


def test_expression_error_points_at_the_piece(case4_text):
    (line,) = errors_of(case4_text.replace("x: 5*sin(speed*t", "x: 5*sinn(speed*t"))
    assert line.startswith("s.yaml:17:10: target.trajectory.x: `sinn(speed*t - pi/8)`")


def test_assumption_3_error_and_warning(case4_text):
    fast = case4_text.replace("x: 5*sin(speed*t - pi/8)", "x: 8*t")
    (line,) = errors_of(fast)
    assert "Assumption 3 (29) fails" in line and "peak speed 8.003 m/s" in line
    assert "= 5.1 m/s" in line
    assert "--allow-assumption-violations" in line
    loaded = load_text(fast, allow_assumption_violations=True)
    assert len(loaded.warnings) == 1 and loaded.warnings[0].warning


def test_overrides(case4_text):
    loaded = load_text(case4_text, overrides=["control.k1=4", "robots.0.x=1.5",
                                              "estimation.initial=[1, 2]"])
    assert loaded.scenario.control.k1 == 4
    assert loaded.problem.initial_pose[0, 0] == 1.5
    assert list(loaded.problem.initial_estimate) == [1.0, 2.0]
    (line,) = errors_of(case4_text, overrides=["control.k1=-4"])
    assert "control.k1: must be > 0" in line and "(set with --set)" in line
    # A check across fields reported at a line the override did not touch names the
    # override beside it: that line is fine as written.
    duration, rate = errors_of(case4_text, overrides=["simulation.dt=0.0007"])
    assert "s.yaml:37:13: simulation.duration:" in duration
    assert "s.yaml:39:13: simulation.log_rate:" in rate
    for line in (duration, rate):
        assert line.endswith(" (with simulation.dt set with --set)")
    # Only an override the message names, and never one of a different section.
    rate, duration = errors_of(case4_text, overrides=["simulation.dt=0.0007",
                                                      "simulation.log_rate=10", "description=x"])
    assert duration.endswith("dt = 0.0007 s (with simulation.dt set with --set)"), duration
    assert rate.endswith("exact steps (set with --set)"), rate
    (line,) = errors_of(case4_text, overrides=["contrl.k1=1"])
    assert "unknown key 'contrl'; did you mean 'control'?" in line
    # The section the override made is the override's, not the file's first line.
    assert line.endswith("(set with --set)") and ".yaml:" not in line.split(": ")[0], line
    (line,) = errors_of(case4_text, overrides=["control.kk=1"])
    assert "allowed keys here: bearings, h, k1, k2, k3" in line


def test_params_can_use_earlier_params(case4_text):
    text = case4_text.replace("  speed: 0.4", "  base: 0.2\n  speed: 2*base")
    assert load_text(text).scenario.params["speed"] == pytest.approx(0.4)


def test_alternative_forms(case4_text):
    text = case4_text.replace(
        "  edges:\n    - [r1, r2]\n    - [r2, r3, 1.0]\n", "  topology: path\n")
    assert load_text(text).problem.edges.count == 2
    text = case4_text.replace(
        "  edges:\n    - [r1, r2]\n    - [r2, r3, 1.0]\n",
        "  adjacency: [[0, 1, 0], [1, 0, 2], [0, 2, 0]]\n")
    assert list(load_text(text).problem.edges.w) == [1.0, 2.0]
    text = case4_text.replace(
        "  trajectory:               # expressions of t (s), in m\n"
        "    x: 5*sin(speed*t - pi/8)\n    y: 3 - 0.7*tanh(-0.3*t)\n",
        "  waypoints: [[0, 0, 0], [10, 5, 1], [20, 0, 3]]\n")
    motion = load_text(text).problem.target
    assert motion.position(10.0).tolist() == pytest.approx([5, 1])


def test_random_robots_are_seeded(case4_text):
    text = case4_text.replace(
        "robots:                     # ids are unique strings; x, y in m, theta in rad\n"
        "  - {id: r1, x: -2, y: -6, theta: pi/2}\n  - {id: r2, x: -5, y: -2, theta: pi/2}\n"
        "  - {id: r3, x: -3, y: -8, theta: -pi/2}\n",
        "robots: {count: 5, seed: 3, box: [-10, 10, -5, 5]}\n")
    text = text.replace("  edges:\n    - [r1, r2]\n    - [r2, r3, 1.0]\n", "  topology: ring\n")
    a, b = load_text(text).problem, load_text(text).problem
    assert a.ids == ("r1", "r2", "r3", "r4", "r5")
    assert (a.initial_pose == b.initial_pose).all()
    assert (abs(a.initial_pose[:, 1]) <= 5).all()


def test_cli_exit_codes(tmp_path, case4_text):
    good = tmp_path / "good.yaml"
    good.write_text(case4_text)
    bad = tmp_path / "bad.yaml"
    bad.write_text(case4_text.replace("k1: 5", "k1: -5"))

    ok = cli("validate", str(good))
    assert ok.returncode == 0 and "valid (3 robots" in ok.stdout
    both = cli("validate", str(good), str(bad))
    assert both.returncode == 1 and "control.k1: must be > 0" in both.stderr
    assert "Traceback" not in both.stderr
    assert cli("validate").returncode == 2
    assert cli("validate", "--no-such-flag", str(good)).returncode == 2
    missing = cli("validate", str(tmp_path / "missing.yaml"))
    assert missing.returncode == 1 and "cannot read the file" in missing.stderr


def test_a_large_ring_with_one_link_is_valid(tmp_path):
    # lambda_min(H) ~ 1e-9 here: small but far above rounding, so the graph is fine.
    ring = tmp_path / "ring.yaml"
    ring.write_text(
        "name: big\nrobots: {count: 100000, seed: 1, box: [-50, 50, -50, 50]}\n"
        "graph: {topology: ring}\ntarget:\n  trajectory: {x: 0.5*t, y: 0}\n  links: {r1: 1}\n"
        "mission: {radius: 40, angular_velocity: 0.5}\ncontrol: {h: {gain: 0.2}}\n"
        "simulation: {duration: 0.01, dt: 0.001, log_rate: 100}\n")
    loaded = scenario.load(ring)
    assert 0 < loaded.facts.smallest_eigenvalue < 1e-8


BIG = "1" + "0" * 400


@pytest.mark.parametrize(("setting", "message"), [
    ("control.k1=&a [*a]", "--set control.k1=&a [*a]: this alias refers to a list or mapping "
                           "that contains it"),
    ("control.k1=" + "[" * 80 + "]" * 80, ": nested deeper than 64 levels"),
    (f"control.k1={BIG}", "control.k1: the number is out of range (401 digits"),
    (f"params.speed={BIG}", "params.speed: the number is out of range (401 digits"),
    (f"target.trajectory.x={BIG}", "target.trajectory.x: the number is out of range"),
    ("control.k1=: [", "--set control.k1=: [: the value is not valid YAML"),
])
def test_a_hostile_setting_is_one_line(case4_text, setting, message):
    (line,) = errors_of(case4_text, overrides=[setting])
    assert message in line and len(line) < 300, line
