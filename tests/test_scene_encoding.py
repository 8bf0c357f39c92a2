"""``/tf`` and ``/scene`` as escortctl encodes them (:mod:`escortctl.log.scene`) are byte for
byte what foxglove-sdk encodes for the messages escortctl built as SDK objects before
(``tests/scene_reference.py``): every message of runs with failures, bodies and collisions,
poses and estimates at exactly 0, long ids and a large team; and the SDK's own schemas."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from foxglove import messages as m
from mcap.reader import make_reader

from escortctl import run as runner
from escortctl import scenario
from escortctl.log import format as logformat
from escortctl.log import scene as logscene
from escortctl.log import wire, writer
from escortctl.log.writer import NS, time_ns

from . import scene_reference
from .conftest import PAPER, ROOT

STAR = ROOT / "scenarios" / "examples" / "star-bodies.yaml"
LONG_ID = "robot-" + "x" * 58  # (64 characters, the longest id: entity ids past 64 bytes)

CASES = {
    # r2 fails, and r3 at a time the scenario does not list (its label says the frame's)
    "failures": (PAPER / "case-4.yaml", ["simulation.duration=1", "criteria.after=0.5",
                                         "failures=[{robot: r2, at: 0.4}]"]),
    # bodies, contacts and their lasting markers
    "collisions": (STAR, ["simulation.duration=3", "criteria.after=1", "simulation.dt=0.002",
                          "team.radius=1.3"]),
    # poses, headings (all 0 in case 1) and estimates at exactly 0
    "zeros": (PAPER / "case-1.yaml", ["simulation.duration=0.3", "criteria.after=0.1",
                                      "robots.0.x=0", "robots.1.y=0"]),
    # above LARGE_TEAM: the target and the circle only (the robots are the point cloud)
    "large": (ROOT / "scenarios" / "examples" / "random-team.yaml",
              ["robots.count=250", "simulation.duration=0.2", "criteria.after=0"]),
}


def _compared(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, bytes, bytes]]:
    """Make every Scene also build its messages as SDK objects; the list fills with (what,
    escortctl's bytes, the SDK's) for every message a run writes."""
    pairs: list[tuple[str, bytes, bytes]] = []
    real = logscene.Scene.__init__, logscene.Scene.transforms, logscene.Scene.update
    real_collision = logscene.Scene.collision

    def init(self, messages, problem, large):
        real[0](self, messages, problem, large)
        self.reference = scene_reference.Scene(messages, problem, large)

    def timestamp(self, frame):
        t = time_ns(frame.step, self.problem.dt)
        return m.Timestamp(t // NS, t % NS)

    def transforms(self, frame, pose, stamp):
        ours = real[1](self, frame, pose, stamp)
        pairs.append(("/tf", ours, self.reference.transforms(
            frame, pose, timestamp(self, frame)).encode()))
        return ours

    def update(self, frame, pose, stamp):
        ours = real[2](self, frame, pose, stamp)
        pairs.append(("/scene", ours, self.reference.update(
            frame, pose, timestamp(self, frame)).encode()))
        return ours

    def collision(self, event):
        real_collision(self, event)
        self.reference.collision(event)

    monkeypatch.setattr(logscene.Scene, "__init__", init)
    monkeypatch.setattr(logscene.Scene, "transforms", transforms)
    monkeypatch.setattr(logscene.Scene, "update", update)
    monkeypatch.setattr(logscene.Scene, "collision", collision)
    return pairs


@pytest.mark.parametrize("case", list(CASES))
def test_tf_and_scene_are_the_sdks_bytes(monkeypatch, tmp_path, case):
    file, settings = CASES[case]
    loaded = scenario.load(file, settings)
    pairs = _compared(monkeypatch)
    report = runner.run(loaded, tmp_path / "run.mcap")
    frames = report.steps // loaded.problem.log_every + 1
    assert len(pairs) == 2 * frames
    wrong = [(what, k) for k, (what, ours, sdk) in enumerate(pairs) if ours != sdk]
    assert not wrong, f"{len(wrong)} of {len(pairs)} messages differ, the first {wrong[0]}"
    if case == "collisions":
        assert any("contact" in e.message or "collision" in e.message for e in report.events)
        assert b"collision/1" in pairs[-1][1]
    if case == "failures":
        assert b"r2 failed at t = 0.40 s" in pairs[-1][1]


def test_a_long_id_and_a_failure_the_scenario_does_not_list(monkeypatch, tmp_path):
    loaded = scenario.load(PAPER / "case-4.yaml", [
        "simulation.duration=0.2", "criteria.after=0.1", f"robots.0.id={LONG_ID}",
        f"graph.edges=[[{LONG_ID}, r2], [r2, r3]]", f"target.links={{{LONG_ID}: 1.0}}"])
    pairs = _compared(monkeypatch)
    real = writer.Recorder.write

    def write(self, frame):  # r3 inactive from t = 0.1 s on, in the frames the log gets
        if frame.t >= 0.1:
            frame = dataclasses.replace(frame, active=np.array([True, True, False]))
        real(self, frame)

    monkeypatch.setattr(writer.Recorder, "write", write)
    runner.run(loaded, tmp_path / "run.mcap")
    assert pairs and all(ours == sdk for _, ours, sdk in pairs)
    assert b"r3 failed at t = 0.10 s" in pairs[-1][1] and LONG_ID.encode() in pairs[-1][1]


def test_the_channels_carry_the_sdks_schemas(tmp_path):
    path = tmp_path / "run.mcap"
    runner.run(scenario.load(PAPER / "case-4.yaml", ["simulation.duration=0.1",
                                                      "criteria.after=0.05"]), path)
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, kind in ((logformat.TF_TOPIC, m.FrameTransforms),
                        (logformat.SCENE_TOPIC, m.SceneUpdate)):
        channel = channels[topic]
        schema = summary.schemas[channel.schema_id]
        sdk = kind.get_schema()
        assert channel.message_encoding == "protobuf"
        assert (schema.name, schema.encoding, schema.data) == (sdk.name, sdk.encoding, sdk.data)


@pytest.mark.parametrize("value", [0, 1, 127, 128, 300, 2**31, 2**62 + 5])
def test_the_wire_fields_are_googles(value):
    from google.protobuf import duration_pb2, struct_pb2

    assert wire.timestamp(value, 999_999_999 if value else 0) == duration_pb2.Duration(
        seconds=value, nanos=999_999_999 if value else 0).SerializeToString()
    number = value * 0.5 - 1.0
    assert wire.double(2, number) == (struct_pb2.Value(number_value=number).SerializeToString()
                                      if number else b"")
    text = "id-é" * (1 + value % 100)
    assert wire.string(3, text) == struct_pb2.Value(string_value=text).SerializeToString()
    inner = struct_pb2.ListValue(values=[struct_pb2.Value(bool_value=True)] * (value % 200))
    assert wire.message(6, inner.SerializeToString()) == struct_pb2.Value(
        list_value=inner).SerializeToString()
    with pytest.raises(ValueError, match="negative"):
        wire.varint(-1)
