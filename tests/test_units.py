"""Angles in degrees (issue 13): ``90deg``, ``72deg`` spacings, ``-86deg/s``, the constant
``deg``; other unit suffixes refused in one line; bare angles that look like degrees warned."""

import math

import numpy as np
import pytest

from escortctl import engine, scenario
from escortctl.scenario.errors import ScenarioError

from .commandline import cli
from .conftest import ROOT

PATROL = (ROOT / "scenarios" / "examples" / "clockwise-patrol.yaml").read_text()
SHORT = ["simulation.duration=3", "criteria.after=2"]


def poses(text: str) -> np.ndarray:
    loaded = scenario.load_bytes(text.encode(), "patrol.yaml", SHORT)
    frames: list[np.ndarray] = []
    engine.simulate(loaded.problem, engine="numpy", on_frame=lambda f: frames.append(f.pose[0]))
    return np.array(frames)


def test_degree_forms_give_the_same_run_as_radian_forms():
    in_degrees = (PATROL.replace("theta: pi/2}", "theta: 90deg}")
                  .replace("theta: pi}", "theta: 180 deg}")
                  .replace("theta: -pi/2}", "theta: -90*deg}")
                  .replace("[a, b, pi/2]", "[a, b, 90deg]")
                  .replace("angular_velocity: -1.5 ", "angular_velocity: -1.5*180/pi deg/s "))
    assert in_degrees.count("deg") >= 5
    radians, degrees = poses(PATROL), poses(in_degrees)
    assert radians.shape == degrees.shape and radians.shape[0] > 100
    assert np.max(np.abs(radians - degrees)) < 1e-12


def test_deg_is_a_constant_and_pi_over_2_stays():
    text = PATROL.replace("theta: pi/2}", "theta: 90*deg}")
    loaded = scenario.load_bytes(text.encode(), "patrol.yaml", SHORT)
    assert loaded.problem.initial_pose[1, 2] == pytest.approx(math.pi / 2, abs=1e-15)


@pytest.mark.parametrize(("field", "value", "accepted"), [
    ("radius: 4.0", "4m", "write a plain number (lengths in m"),
    ("duration: 30", "30 s", "write a plain number"),
    ("theta: 0}", "0 rad}", "write the angle in rad (pi/2) or in degrees (90deg)"),
    ("angular_velocity: -1.5 ", "-86deg ", "in degrees per second (-86deg/s)"),
])
def test_other_unit_suffixes_are_refused_in_one_line(field, value, accepted):
    assert field in PATROL
    text = PATROL.replace(field, field.split(":")[0] + ": " + value, 1)
    with pytest.raises(ScenarioError) as info:
        scenario.load_bytes(text.encode(), "patrol.yaml")
    [issue] = info.value.issues
    assert "is not accepted here" in issue.message and accepted in issue.message
    assert issue.line is not None and "\n" not in str(issue)


@pytest.mark.parametrize(("value", "said"), [
    # The suffix scales the whole expression: pi - 30deg was (pi - 30) degrees, -0.469 rad.
    ("pi - 30deg", "the deg suffix scales the whole sum, pi included; give the degrees their "
                   "own unit (pi - 30*deg is pi less 30 degrees)"),
    ("2*pi/3 + 10deg", "scales the whole sum, pi included"),
    ("90 + 45deg", "write (90 + 45) deg for that, or give each term its unit"),
    ("pi/2 deg", "pi is a half turn in rad, and the deg suffix scales it as degrees"),
    ("(pi - 30) deg", "pi is a half turn in rad"),
])
def test_a_degree_suffix_that_may_not_mean_what_it_seems_is_refused(value, said):
    with pytest.raises(ScenarioError) as info:
        scenario.load_bytes(PATROL.encode(), "patrol.yaml", [f"robots.0.theta={value}"])
    [issue] = info.value.issues
    assert said in issue.message


@pytest.mark.parametrize(("value", "radians"), [
    ("(90 + 45) deg", 0.75 * math.pi), ("pi - 30*deg", 5 * math.pi / 6),
    ("-1.5*180/pi deg", -1.5), ("2*45 deg", math.pi / 2)])
def test_a_degree_suffix_on_a_clear_expression_is_taken(value, radians):
    loaded = scenario.load_bytes(PATROL.encode(), "patrol.yaml", [f"robots.0.theta={value}"])
    assert loaded.problem.initial_pose[0, 2] == pytest.approx(radians, abs=1e-12)


def test_bare_angles_that_look_like_degrees_are_warned_with_the_fix():
    text = (PATROL.replace("theta: pi/2}", "theta: 90}")
            .replace("[a, b, pi/2]", "[a, b, 72]"))
    loaded = scenario.load_bytes(text.encode(), "patrol.yaml", SHORT)
    lines = [str(w) for w in loaded.warnings]
    assert any("robots[1].theta: 90 rad is more than a full turn" in line
               and "write 90deg" in line and line.startswith("patrol.yaml:8:") for line in lines)
    assert any("mission.spacing[0][2]" in line and "write 72deg" in line for line in lines)
    # Written in degrees, nothing is said.
    fixed = text.replace("theta: 90}", "theta: 90deg}").replace("[a, b, 72]", "[a, b, 72deg]")
    quiet = scenario.load_bytes(fixed.encode(), "patrol.yaml", SHORT)
    assert not [w for w in quiet.warnings if "deg" in w.message]


def test_tolerances_too_loose_to_fail_are_warned_as_degrees_typed_bare():
    loose = scenario.load_bytes(PATROL.encode(), "patrol.yaml",
                                ["criteria.spacing=3", "criteria.angular_velocity=5"])
    lines = [str(w) for w in loose.warnings]
    assert any("criteria.spacing: 3 rad (172 deg) passes edges that far off their spacing; "
               "if you meant degrees, write 3deg" in line for line in lines)
    assert any("criteria.angular_velocity: 5 rad/s is at least |w_d| = 1.5 rad/s" in line
               and "write 5deg/s" in line for line in lines)
    tight = scenario.load_bytes(PATROL.encode(), "patrol.yaml",
                                ["criteria.spacing=3deg", "criteria.angular_velocity=5deg/s"])
    assert not [w for w in tight.warnings if "criteria" in str(w)]


def test_a_rate_in_degrees_typed_bare_is_named_beside_the_error_it_causes():
    text = PATROL.replace("angular_velocity: -1.5 ", "angular_velocity: -86 ")
    with pytest.raises(ScenarioError) as info:
        scenario.load_bytes(text.encode(), "patrol.yaml")
    lines = [str(i) for i in info.value.issues]
    assert any("warning: mission.angular_velocity: -86 rad/s" in line and "write -86deg/s"
               in line for line in lines), lines


def test_validate_analyze_and_run_say_the_warning(tmp_path):

    path = tmp_path / "patrol.yaml"
    path.write_text(PATROL.replace("theta: pi/2}", "theta: 90}"))
    for command in (["validate"], ["analyze"], ["run", "-q", "-o", str(tmp_path / "p.mcap"),
                                                "--set", "simulation.duration=3",
                                                "--set", "criteria.after=2"]):
        done = cli(*command, str(path))
        assert done.returncode == 0, done.stderr
        assert "robots[1].theta: 90 rad is more than a full turn" in done.stderr, command


def test_a_tolerance_given_in_degrees_is_said_in_degrees_too():
    from escortctl.reports import quantity

    assert quantity(math.radians(3), "rad") == "0.0524 (3 deg)"
    assert quantity(math.radians(2.5), "rad/s") == "0.0436 (2.5 deg/s)"
    assert quantity(0.05, "rad") == "0.05" and quantity(0.05, "m") == "0.05"
    assert quantity(math.radians(3), "m") == f"{math.radians(3):g}"  # (not an angle)


def test_a_warnings_fix_is_one_the_suffix_rule_takes():
    # An expression with pi is plainly radians: no "if you meant degrees"; a sum is put in
    # parentheses, the only way a suffix takes it.
    said = {s: [str(w) for w in scenario.load_bytes(PATROL.encode(), "patrol.yaml", [s]).warnings
                if "criteria" in str(w)]
            for s in ("criteria.spacing=pi/2", "criteria.spacing=1 + 1")}
    assert said["criteria.spacing=pi/2"] == []
    (line,) = said["criteria.spacing=1 + 1"]
    assert "write (1 + 1)deg" in line
    fixed = scenario.load_bytes(PATROL.encode(), "patrol.yaml", ["criteria.spacing=(1 + 1)deg"])
    assert fixed.problem.tolerances.get("spacing") == pytest.approx(math.radians(2))
    # The refusal quotes what was written.
    with pytest.raises(ScenarioError, match="'pi - 30 deg': the deg suffix"):
        scenario.load_bytes(PATROL.encode(), "patrol.yaml", ["robots.0.theta=pi - 30 deg"])
