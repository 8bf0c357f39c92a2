"""Verdicts a user can trust on their own team (issue 13): a single robot, a robot that
starts on its estimate."""

import json
import subprocess
import sys

import pytest

from escortctl import scenario
from escortctl.scenario.errors import ScenarioError

SOLO = """name: solo
robots:
  - {id: r1, x: -2, y: -6, theta: 0}
graph: {edges: []}
target:
  trajectory: {x: 0.3*t, y: 0}
  links: {r1: 1}
mission: {radius: 3, angular_velocity: 1.5}
simulation: {duration: 6}
criteria: {after: 4, radius: 0.05, angular_velocity: 0.05, spacing: 0.05, estimation: 0.01}
"""


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "escortctl", *args], capture_output=True,
                          text=True, cwd=cwd)


def test_a_single_robot_runs_and_is_judged_without_spacing(tmp_path):
    path = tmp_path / "solo.yaml"
    path.write_text(SOLO)
    log = tmp_path / "solo.mcap"
    done = cli("run", "-q", str(path), "-o", str(log))
    assert done.returncode == 0, done.stderr
    assert "PASS  radius" in done.stdout and "PASS  angular_velocity" in done.stdout
    assert "spacing: not judged: the team has no edges (a single robot has no spacing)" in (
        done.stdout)
    assert "Traceback" not in done.stderr and not list(tmp_path.glob(".*partial*"))
    checked = cli("check", str(log))
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "NOT JUDGED spacing" in checked.stdout and "all 3 criteria met" in checked.stdout
    report = json.loads(cli("check", "--json", str(log)).stdout)
    (target,) = report["targets"]
    assert target["not_judged"] == {
        "spacing": "the team has no edges (a single robot has no spacing)"}
    assert {c["criterion"] for c in target["criteria"]} == {"radius", "angular_velocity",
                                                             "estimation"}


@pytest.mark.parametrize("where", ["[0, 0]", "[1e-10, 0]"])
def test_a_robot_starting_on_its_estimate_is_refused_with_its_line(where):
    text = SOLO.replace("x: -2, y: -6", f"x: {where[1:-1].split(',')[0]}, y: 0")
    with pytest.raises(ScenarioError) as info:
        scenario.load_bytes(text.encode(), "solo.yaml")
    (issue,) = info.value.issues
    assert issue.line == 3 and issue.path == ("robots", 0)
    assert "starts on its initial estimate" in issue.message
    assert "set estimation.initial elsewhere" in issue.message
    # A millimetre off is fine: the bearing is defined.
    scenario.load_bytes(SOLO.replace("x: -2, y: -6", "x: 0.001, y: 0").encode(), "solo.yaml")
