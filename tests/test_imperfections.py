"""Noise, lossy links, saturation and failures: the robustness scenarios and the events."""


import numpy as np
import pytest

from escortctl import run as runner
from escortctl import scenario
from escortctl.log import reader as logreader
from escortctl.method.network import DirectedLinks, Network

from .commandline import cli
from .conftest import PAPER, ROOT

ROBUSTNESS = ROOT / "scenarios" / "robustness"


def test_failure_that_disconnects_the_graph_is_reported_and_the_run_goes_on(tmp_path):
    # Path r1-r2-r3 with only r1 linked: when r2 fails, r3 is cut off from r1 and the target.
    loaded = scenario.load(PAPER / "case-4.yaml", [
        "failures=[{robot: r2, at: 5}]", "simulation.duration=8", "criteria.after=7"])
    report = runner.run(loaded, tmp_path / "cut.mcap")
    assert report.status == "completed"
    messages = [e.message for e in report.events]
    assert any("robot r2 failed" in m for m in messages)
    assert any("disconnected: {r1} | {r3}" in m for m in messages)
    assert any("no robot of {r3} is linked to the target" in m for m in messages)
    log = logreader.read(tmp_path / "cut.mcap")
    assert not log.active[-1, 1] and log.active[-1, 0] and log.active[-1, 2]
    assert not log.edge_active[-1].any()
    assert any("robot r2 failed" in e for e in log.events)
    stopped = log.pose[log.t > 5.1, 1]
    assert np.ptp(stopped[:, 0]) == 0 and np.ptp(stopped[:, 1]) == 0
    assert {v.subject for v in report.verdicts if v.criterion == "radius"} == {"r1", "r3"}


def test_saturation_is_clipped_counted_and_logged(tmp_path):
    loaded = scenario.load(ROBUSTNESS / "saturation.yaml", ["simulation.duration=2",
                                                              "criteria.after=1"])
    report = runner.run(loaded, tmp_path / "sat.mcap")
    log = logreader.read(tmp_path / "sat.mcap")
    assert np.abs(log.v).max() <= 12.0 + 1e-12 and np.abs(log.w).max() <= 10.0 + 1e-12
    assert (report.saturated_steps > 0).all()
    assert report.peak_speed.max() > 12.0  # the peaks are what the controller asked for
    assert log.saturated[0].any()
    assert sum("saturates for the first time" in e.message for e in report.events) == 3


def test_network_delivers_late_and_keeps_the_last_value_on_loss():
    from escortctl.method.graph import EdgeList

    links = DirectedLinks.of(EdgeList(2, np.array([0]), np.array([1]), np.ones(1)),
                             np.zeros(1))

    class Never:  # every message lost after the first delivery
        def __init__(self):
            self.calls = 0

        def uniform(self, shape):
            self.calls += 1
            return np.full((1, *shape), 1.0 if self.calls == 1 else 0.0)

    network = Network(links, delay_steps=2, loss=0.5, rng=Never(),
                      initial={"x": np.array([[10.0, 20.0]])})
    held = [network.exchange(k, {"x": np.array([[k, 100.0 + k]])})["x"].copy()
            for k in range(5)]
    # link 0 is robot 1 -> robot 0; delay 2: step 2 delivers step 0's value, then all is lost
    assert [h[0, 0] for h in held] == [20.0, 20.0, 100.0, 100.0, 100.0]
    assert network.age[0, 0] == 4


# target_noise: each step solves (5) for the whole batch at once (Estimator.solve).
@pytest.mark.parametrize("setting", ["disturbances.packet_loss=0.2",
                                     "disturbances.position_noise=0.01",
                                     "disturbances.target_noise=0.05"])
def test_batch_members_match_their_own_runs_with_randomness(setting):
    from escortctl import engine

    loaded = scenario.load(PAPER / "case-4.yaml", [setting, "simulation.duration=0.5",
                                                     "criteria.after=0.1"])
    problem = loaded.problem
    pose = np.repeat(problem.initial_pose[None], 2, axis=0)
    frames = []
    engine.simulate(problem, pose, on_frame=lambda f: frames.append(f.pose.copy()))
    alone = []
    engine.simulate(problem, on_frame=lambda f: alone.append(f.pose.copy()))
    np.testing.assert_array_equal(frames[-1][0], alone[-1][0])


def test_a_criterion_with_nothing_left_to_judge_fails(tmp_path):
    result = cli("check", str(PAPER / "case-4.yaml"), "--set", "simulation.duration=1",
                 "--set", "failures=[{robot: r2, at: 0.2}]",
                 "--set", "criteria={after: 0.5, spacing: 0.1}", cwd=tmp_path)
    assert result.returncode == 1
    assert "spacing: no robot or edge is left to judge after 0.5 s" in result.stdout
