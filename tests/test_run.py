"""End-to-end: the paper's cases meet their criteria and the log round-trips."""

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from escortctl import run as runner
from escortctl import scenario
from escortctl.log import reader as logreader
from escortctl.log import stateproto

from .commandline import cli
from .conftest import PAPER, ROOT, StateDecoderFactory

VERIFIER = ROOT.parent / "shared" / "tools" / "mcap-verify" / "run"


@pytest.fixture(scope="module")
def case4(tmp_path_factory):
    path = tmp_path_factory.mktemp("case4") / "case-4.mcap"
    loaded = scenario.load(PAPER / "case-4.yaml")
    return loaded, runner.run(loaded, path), path


@pytest.mark.parametrize("name", ["estimation-1", "estimation-2", "case-1", "case-2", "case-3"])
def test_paper_cases_meet_their_criteria(name, tmp_path):
    report = runner.run(scenario.load(PAPER / f"{name}.yaml"), tmp_path / "log.mcap")
    assert report.status == "completed"
    failed = [v for v in report.verdicts if not v.passed]
    assert report.verdicts and not failed, failed


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "examples").glob("*.yaml")),
                         ids=lambda p: p.stem)
def test_examples_meet_their_criteria(path, tmp_path):
    # dt = 2 ms halves the cost; the criteria hold at either step.
    report = runner.run(scenario.load(path, ["simulation.dt=0.002"]), tmp_path / "log.mcap")
    failed = [v for v in report.verdicts if not v.passed]
    assert report.status == "completed" and report.verdicts and not failed, failed


def test_case4_settles_like_an_independent_implementation(case4):
    _, report, _ = case4
    assert report.passed
    settle = {}
    for v in report.verdicts:
        settle[v.criterion] = max(settle.get(v.criterion, 0.0), v.settling_time)
    # Reference: radius ~1.0 s, circular velocity ~5.5 s, spacing ~5.8 s, estimate ~1.2 s.
    assert settle["radius"] == pytest.approx(1.0, abs=0.25)
    assert settle["angular_velocity"] == pytest.approx(5.5, abs=0.4)
    assert settle["spacing"] == pytest.approx(5.8, abs=0.4)
    assert settle["estimation"] == pytest.approx(1.2, abs=0.1)
    # The paper's gains ask for about 30 m/s and over 200 rad/s in the first instants.
    assert 25 < report.peak_speed.max() < 35 and report.peak_turn_rate.max() > 200


def test_estimation_error_decays_at_exactly_the_gain(case4):
    _, report, _ = case4
    error = report.measures.of("estimation")
    t = report.samples.t
    rate = -np.log(error[25] / error[5]) / (t[25] - t[5])
    np.testing.assert_allclose(rate, 5.0, rtol=1e-9)


def test_log_round_trips_every_channel(case4):
    loaded, report, path = case4
    n = loaded.problem.n
    frames = loaded.problem.steps // loaded.problem.log_every + 1
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[StateDecoderFactory(), DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.statistics.channel_message_counts[c.id]
                  for c in summary.channels.values()}
        # /escort/events opens with one message, so that it is there in a run without events.
        assert topics == {"/escort/state": frames, "/tf": frames, "/scene": frames,
                          "/escort/events": 1}
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == {"/escort/state": "escortctl.State", "/tf": "foxglove.FrameTransforms",
                           "/scene": "foxglove.SceneUpdate", "/escort/events": "foxglove.Log"}
        state = next(c for c in summary.channels.values() if c.topic == "/escort/state")
        state_schema = summary.schemas[state.schema_id]
        # protobuf (issue 17): the FileDescriptorSet of the one declaration, stateproto.
        assert (state.message_encoding, state_schema.encoding) == ("protobuf", "protobuf")
        assert state_schema.data == stateproto.file_descriptor_set()
        for _, channel, message, decoded in reader.iter_decoded_messages():
            assert message.publish_time == message.log_time
            if channel.topic == "/escort/state":
                stamp = decoded["timestamp"]
                assert stamp["sec"] * 10**9 + stamp["nsec"] == message.log_time
                assert len(decoded["robots"]) == n and len(decoded["edges"]) == 2
                assert set(decoded["robots"][0]) == {
                    "id", "x", "y", "theta", "v", "w", "estimate", "velocity_estimate", "radius",
                    "phi", "phi_dot", "spacing_error", "active", "saturated"}
            elif channel.topic == "/tf":
                frames_ = [tf.child_frame_id for tf in decoded.transforms]
                assert frames_ == ["target_fixed", "target", "robot/r1", "robot/r2", "robot/r3"]
                for tf in decoded.transforms:
                    assert tf.timestamp.seconds * 10**9 + tf.timestamp.nanos == message.log_time
                    q = tf.rotation
                    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
            elif channel.topic == "/scene":
                ids = {e.id for e in decoded.entities}
                assert {"target", "circle", "robot/r1", "estimate/r3", "trail/r2"} <= ids
                circle = next(e for e in decoded.entities if e.id == "circle").lines[0]
                assert circle.type == 1 and len(circle.points) >= 64
                assert all(e.timestamp.seconds * 10**9 + e.timestamp.nanos == message.log_time
                           for e in decoded.entities)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["escortctl"]["status"] == "completed"
        assert metadata["escortctl"]["scenario"] == "paper-case-4"
        (attachment,) = list(reader.iter_attachments())
        assert attachment.data == (PAPER / "case-4.yaml").read_bytes()
    log = logreader.read(path)
    np.testing.assert_array_equal(log.t, report.samples.t)
    np.testing.assert_array_equal(log.pose, report.samples.pose)
    assert log.status == "completed" and log.ids == ("r1", "r2", "r3")


@pytest.mark.skipif(not VERIFIER.exists() or shutil.which("node") is None,
                    reason="the shared mcap-verify tool and Node.js are not on this machine")
def test_log_passes_the_independent_verifier(case4):
    _, _, path = case4
    result = subprocess.run([str(VERIFIER), str(path), "--strict"], capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "0 errors, 0 warnings" in result.stdout


def test_same_scenario_same_log_bit_for_bit(tmp_path):
    loaded = scenario.load(PAPER / "case-1.yaml", ["simulation.duration=2", "criteria.after=1"])
    runner.run(loaded, tmp_path / "a.mcap")
    runner.run(loaded, tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_seeded_disturbances_are_reproducible(tmp_path):
    noise = ROOT / "scenarios" / "robustness" / "noise.yaml"
    short = ["simulation.duration=2", "criteria.after=1"]
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        loaded = scenario.load(noise, [*short, f"disturbances.seed={seed}"])
        runner.run(loaded, tmp_path / f"{name}.mcap")
    a, b, c = ((tmp_path / f"{x}.mcap").read_bytes() for x in "abc")
    assert a == b and a != c
    assert logreader.read(tmp_path / "a.mcap").metadata["seed"] == "3"


def test_nonfinite_state_stops_the_run_and_names_the_robot(tmp_path):
    # k1 = 1e300: the radius term of (23) overflows at the first step.
    loaded = scenario.load(PAPER / "case-4.yaml", ["control.k1=1e300"])
    report = runner.run(loaded, tmp_path / "nan.mcap")
    assert report.status == "failed"
    assert "robot r1" in report.reason and "t = 0 s" in report.reason
    assert "non-finite linear velocity v" in report.reason
    with pytest.raises(logreader.EmptyLogError, match=r"no samples \(run failed: non-finite"):
        logreader.read(tmp_path / "nan.mcap")


def test_run_command(tmp_path):
    scenario = tmp_path / "short.yaml"
    scenario.write_text((PAPER / "case-4.yaml").read_text()
                        .replace("duration: 20 ", "duration: 12 "))
    # The README's command as typed: the installed `escortctl` script, in a process.
    result = subprocess.run([str(Path(sys.executable).with_name("escortctl")), "run",
                             str(scenario)], capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "runs" / "paper-case-4.mcap").exists()
    assert "PASS  radius" in result.stdout and "steps/s" in result.stdout
    assert "log: runs/paper-case-4.mcap" in result.stdout
    assert not list(tmp_path.rglob(".*partial*"))
    bad = cli("run", str(scenario), "--set", "control.k1=-1", cwd=tmp_path)
    assert bad.returncode == 1 and "control.k1: must be > 0" in bad.stderr
    missing = cli("run", str(scenario), "-o", str(tmp_path / "nope" / "x.mcap"))
    assert missing.returncode == 1 and "nope does not exist (create it first" in missing.stderr
    assert "Traceback" not in bad.stderr + missing.stderr
    failed = cli("run", str(scenario), "--set", "control.k1=1e300",
                 "-o", str(tmp_path / "failed.mcap"))
    assert failed.returncode == 1 and "non-finite" in failed.stderr
    assert Path(tmp_path / "failed.mcap").exists()


RING = """name: ring-{n}
robots: {{count: {n}, seed: 1, box: [-50, 50, -50, 50]}}
graph: {{topology: ring}}
target: {{trajectory: {{x: 0.5*t, y: 0}}, links: {{r1: 1.0}}}}
mission: {{radius: 40, angular_velocity: 0.5, spacing: even}}
control: {{h: {{kind: tanh, gain: 0.2}}}}
simulation: {{duration: {duration}, dt: 0.001, log_rate: {rate}}}
"""


@pytest.mark.parametrize(("n", "rate", "duration"), [
    (3, 50, 5), (100, 50, 5), (12, 10, 6), (200, 10, 5), (1000, 10, 1), (3, 1, 60), (30, 2, 60)])
def test_the_log_size_estimate_is_above_the_log_and_within_about_twice_it(tmp_path, n, rate,
                                                                          duration):
    # The estimate --max-log-size and the free space are checked against: it refused case 4
    # with 1 MB (6.2 MB estimated, 0.76 MB written) and was below the log of 100 robots at
    # 50 Hz (1,400 B a robot and frame estimated, 1,565 written). Trails are full after 4 s.
    from escortctl.log.destination import estimated_size

    path = tmp_path / "ring.yaml"
    path.write_text(RING.format(n=n, rate=rate, duration=duration))
    loaded = scenario.load(path)
    runner.run(loaded, tmp_path / "ring.mcap")
    written = (tmp_path / "ring.mcap").stat().st_size
    frames = duration * rate + 1
    estimate = estimated_size(n, frames, rate)
    assert written <= estimate <= 2.5 * written, (written, estimate)
