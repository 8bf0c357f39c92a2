"""What a Foxglove user sees (issue 16): a frame tree that reads, a non-rotating frame that
follows the target, labels clear of the frame labels, failed robots drawn as failed, cut
edges without an error, lines that read at any zoom, and the bundled layout."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from escortctl import run as runner
from escortctl import scenario
from escortctl.log import scene as logscene

from .conftest import PAPER, ROOT, StateDecoderFactory

VERIFIER = ROOT.parent / "shared" / "tools" / "mcap-verify" / "run"
LAYOUT = ROOT / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def failed(tmp_path_factory):
    """Case 4 for 1 s with r2 failing at 0.4 s: both edges are cut."""
    path = tmp_path_factory.mktemp("foxglove") / "failed.mcap"
    runner.run(scenario.load(PAPER / "case-4.yaml", [
        "simulation.duration=1", "criteria.after=0.5", "failures=[{robot: r2, at: 0.4}]"]), path)
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[StateDecoderFactory(), DecoderFactory()])
        messages = [(channel.topic, message.log_time / 1e9, decoded)
                    for _, channel, message, decoded in reader.iter_decoded_messages()]
    return path, messages


def _last(messages, topic):
    return [d for t, _, d in messages if t == topic][-1]


def test_the_frame_tree_hangs_the_robots_under_a_non_rotating_target_frame(failed):
    _, messages = failed
    state = _last(messages, "/escort/state")
    links = {tf.child_frame_id: tf for tf in _last(messages, "/tf").transforms}
    assert {c: tf.parent_frame_id for c, tf in links.items()} == {
        "target_fixed": "world", "target": "target_fixed", "robot/r1": "target_fixed",
        "robot/r2": "target_fixed", "robot/r3": "target_fixed"}
    fixed = links["target_fixed"]
    assert (fixed.translation.x, fixed.translation.y) == (state["target"]["x"],
                                                          state["target"]["y"])
    assert (fixed.rotation.z, fixed.rotation.w) == (0.0, 1.0)  # it never turns
    heading = math.atan2(state["target"]["vy"], state["target"]["vx"])
    assert links["target"].rotation.z == pytest.approx(math.sin(heading / 2))
    r1 = state["robots"][0]
    offset = links["robot/r1"].translation
    assert offset.x == pytest.approx(r1["x"] - state["target"]["x"])
    assert offset.y == pytest.approx(r1["y"] - state["target"]["y"])


def test_labels_sit_below_the_robot_and_lines_read_at_any_zoom(failed):
    _, messages = failed
    state = _last(messages, "/escort/state")
    entities = {e.id: e for e in _last(messages, "/scene").entities}
    r1 = state["robots"][0]
    (label,) = entities["robot/r1"].texts
    assert label.text == "r1" and label.pose.position.x == r1["x"]
    assert label.pose.position.y == pytest.approx(r1["y"] - logscene.LABEL_BELOW * 3.0)
    for name in ("circle", "trail/r1"):
        (line,) = entities[name].lines
        assert line.scale_invariant and line.thickness >= 2.0


def test_a_failed_robot_is_grey_with_its_time_its_trail_stops_and_its_estimate_goes(failed):
    _, messages = failed
    scenes = [(t, {e.id: e for e in d.entities}) for topic, t, d in messages if topic == "/scene"]
    after = [entities for t, entities in scenes if t >= 0.4 + 1e-9]
    last = after[-1]
    (arrow,) = last["robot/r2"].arrows
    assert (arrow.color.r, arrow.color.g, arrow.color.b) == pytest.approx(logscene.FAILED)
    assert last["robot/r2"].texts[0].text == "r2 failed at t = 0.40 s"
    assert not last["estimate/r2"].spheres and last["estimate/r1"].spheres
    trails = [len(entities["trail/r2"].lines[0].points) for entities in after]
    assert len(set(trails)) == 1  # no new points once it failed
    assert last["robot/r1"].texts[0].text == "r1"


@pytest.mark.parametrize(("rate", "every", "points"), [
    (50, 2, 100), (1000 / 27, 2, 74), (25, 1, 100), (10, 1, 40), (5, 1, 20), (2, 1, 20)])
def test_a_trail_spans_about_4_s_at_any_log_rate(rate, every, points):
    from foxglove import messages

    problem = scenario.load(PAPER / "case-4.yaml", [f"simulation.log_rate={rate}"]).problem
    scene = logscene.Scene(messages, problem, large=False)
    assert (scene.trail_every, scene.trail_points) == (every, points)
    assert scene.trails[0].maxlen == points
    seconds = every * points / rate  # 4 s, or longer where 20 points take longer
    assert seconds == pytest.approx(max(logscene.TRAIL_SECONDS, 20 / rate), rel=0.05)


def test_a_cut_edge_has_no_error_and_the_events_channel_is_always_there(failed, tmp_path):
    _, messages = failed
    states = [(t, d) for topic, t, d in messages if topic == "/escort/state"]
    before = next(d for t, d in states if t < 0.3)
    after = next(d for t, d in states if t > 0.5)
    assert all("error" in e and e["active"] for e in before["edges"])
    assert all("error" not in e and not e["active"] for e in after["edges"])
    topics = {topic for topic, _, _ in messages}
    assert "/escort/events" in topics
    # A run with no event at all still has the channel, opened by one message at t = 0.
    quiet = tmp_path / "quiet.mcap"
    runner.run(scenario.load(PAPER / "case-1.yaml", ["simulation.duration=0.2",
                                                      "criteria.after=0.1"]), quiet)
    with quiet.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[c.id]
              for c in summary.channels.values()}
    assert counts["/escort/events"] == 1


def test_the_bundled_layout_follows_the_target_without_turning():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "target_fixed" and three_d["followMode"] == "follow-pose"
    assert three_d["scene"]["transforms"]["showLabel"] is False
    assert three_d["topics"]["/scene"]["visible"] and three_d["topics"]["/robots"]["visible"]
    plots = [v for k, v in panels.items() if k.startswith("Plot!")]
    paths = [p["value"] for plot in plots for p in plot["paths"]]
    assert paths == ["/escort/state.robots[:]{active==true}.radius",
                     "/escort/state.robots[:]{active==true}.phi_dot",
                     "/escort/state.edges[:]{active==true}.error"]
    assert all(plot["foxglovePanelTitle"].endswith(")") for plot in plots)  # the unit
    assert any(v.get("topicToRender") == "/escort/events" for v in panels.values())
    assert any(v.get("topicPath") == "/escort/state" for v in panels.values())

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)


@pytest.mark.skipif(not VERIFIER.exists() or shutil.which("node") is None,
                    reason="the shared mcap-verify tool and Node.js are not on this machine")
def test_a_log_with_a_failure_passes_the_independent_verifier(failed):
    path, _ = failed
    result = subprocess.run([str(VERIFIER), str(path), "--strict"], capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "0 errors, 0 warnings" in result.stdout


def _messages(path):
    with open(path, "rb") as handle:
        return [(channel.topic, message.log_time, bytes(message.data)) for _, channel, message
                in make_reader(handle).iter_messages(log_time_order=False)]


@pytest.mark.parametrize("name, overrides", [
    # a failure mid-block cuts edges (the state's layout changes) and greys a robot
    ("robustness/dropout.yaml", ["simulation.duration=13", "criteria.after=12.5"]),
    # collisions mid-block: each event is written after the frames before it, and its marker
    # is in every later /scene message
    ("examples/star-bodies.yaml", ["team.radius=1.3", "simulation.duration=4",
                                   "criteria.after=3"]),
])
def test_frames_written_in_blocks_are_the_frames_written_one_by_one(monkeypatch, tmp_path,
                                                                     name, overrides):
    from escortctl.log import writer

    loaded = scenario.load(ROOT / "scenarios" / name, overrides)
    runner.run(loaded, tmp_path / "blocks.mcap")
    monkeypatch.setattr(writer, "BLOCK_FRAMES", 1)
    report = runner.run(loaded, tmp_path / "single.mcap")
    blocks, single = _messages(tmp_path / "blocks.mcap"), _messages(tmp_path / "single.mcap")
    topics = {topic for topic, _, _ in single}
    assert {"/escort/state", "/tf", "/scene", "/escort/events"} <= topics
    assert len(single) > 3 * 100 and blocks == single
    if "star" in name:
        assert any("contact" in e.message or "collision" in e.message for e in report.events)


@pytest.mark.parametrize("block", [1, 256])
def test_a_ctrl_c_while_frames_are_written_loses_none_the_engine_made(monkeypatch, tmp_path,
                                                                      block):
    from escortctl.log import writer

    monkeypatch.setattr(writer, "BLOCK_FRAMES", block)
    real, calls = logscene.Scene.update, []

    def update(self, *args):
        calls.append(1)
        if len(calls) == 300:
            raise KeyboardInterrupt
        return real(self, *args)

    monkeypatch.setattr(logscene.Scene, "update", update)
    kept, given = writer.Recorder.write, []  # the frames the engine gave the recorder

    def write(self, frame):
        given.append(frame.step)
        kept(self, frame)

    monkeypatch.setattr(writer.Recorder, "write", write)
    report = runner.run(scenario.load(PAPER / "case-4.yaml"), tmp_path / "stopped.mcap")
    assert report.status == "interrupted"
    states = [m for m in _messages(tmp_path / "stopped.mcap") if m[0] == "/escort/state"]
    assert len(states) == len(given) >= 300
