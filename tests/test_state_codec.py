"""``/escort/state`` in protobuf (issue 17): the declaration is the JSON contract, the numpy
codec agrees with ``google.protobuf``'s own parser, a message in any other layout is a
one-line error, and a run written both ways reads back the same."""

from __future__ import annotations

import re

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import escortctl as ec
from escortctl import run as runner
from escortctl import scenario
from escortctl.log import format as logformat
from escortctl.log import reader as logreader
from escortctl.log import statecodec, stateproto

from .conftest import PAPER, ROOT

FD = descriptor_pb2.FieldDescriptorProto


def _pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(
            stateproto.file_descriptor_set()).file:
        pool.Add(file)
    return pool


STATE = message_factory.GetMessageClass(_pool().FindMessageTypeByName("escortctl.State"))


def test_the_protobuf_messages_have_every_field_of_the_json_schema_and_no_other():
    json_kinds = {FD.TYPE_DOUBLE: "number", FD.TYPE_FLOAT: "number", FD.TYPE_FIXED32: "integer",
                  FD.TYPE_BOOL: "boolean", FD.TYPE_STRING: "string", FD.TYPE_MESSAGE: "object"}

    def compare(descriptor, node, path):
        properties = node["properties"]
        assert sorted(f.name for f in descriptor.fields) == sorted(properties), path
        for f in descriptor.fields:
            prop = properties[f.name]
            where = f"{path}.{f.name}"
            repeated = f.is_repeated
            assert (prop["type"] == "array") == repeated, where
            item = prop["items"] if repeated else prop
            assert json_kinds[f.type] == item["type"], where
            # May be absent in JSON (not required) <=> proto3 `optional` (a synthetic oneof).
            assert (f.name not in node.get("required", [])) == (
                f.containing_oneof is not None), where
            if f.type == FD.TYPE_MESSAGE:
                compare(f.message_type, item, where)

    compare(STATE.DESCRIPTOR, logformat.state_schema(), "State")
    assert STATE.DESCRIPTOR.full_name == logformat.STATE_SCHEMA_NAME


def test_the_file_descriptor_set_is_protobufs_own_serialisation_of_the_declaration():
    # The same FileDescriptorSet built with descriptor_pb2, serialised deterministically.
    kinds = {"double": FD.TYPE_DOUBLE, "float": FD.TYPE_FLOAT, "fixed32": FD.TYPE_FIXED32,
             "bool": FD.TYPE_BOOL, "string": FD.TYPE_STRING}
    labels = {"": FD.LABEL_OPTIONAL, "optional": FD.LABEL_OPTIONAL,
              "repeated": FD.LABEL_REPEATED}
    descriptors = descriptor_pb2.FileDescriptorSet()
    file = descriptors.file.add(name=stateproto.PROTO_FILE, package=stateproto.PACKAGE,
                                syntax="proto3")
    for name, fields in stateproto.MESSAGES.items():
        message = file.message_type.add(name=name)
        for f in fields:
            field = message.field.add(name=f.name, number=f.number, label=labels[f.label],
                                      json_name=f.name)
            if f.kind in kinds:
                field.type = kinds[f.kind]
            else:
                field.type = FD.TYPE_MESSAGE
                field.type_name = f".{stateproto.full_name(f.kind)}"
            if f.label == "optional":
                field.proto3_optional = True
                field.oneof_index = len(message.oneof_decl)
                message.oneof_decl.add(name=f"_{f.name}")
    assert stateproto.file_descriptor_set() == descriptors.SerializeToString(deterministic=True)


def test_the_committed_proto_file_is_the_declaration():
    text = (ROOT / "schemas" / "state.proto").read_text()
    assert text == stateproto.proto_text(logformat.state_descriptions())
    # ... and says what the FileDescriptorSet says, field by field.
    declared = {}
    for message, body in re.findall(r"^message (\w+) \{\n(.*?)^\}", text, flags=re.M | re.S):
        for label, kind, name, number in re.findall(
                r"^  (repeated |optional )?(\w+) (\w+) = (\d+)", body, flags=re.M):
            declared[f"{message}.{name}"] = (label.strip(), kind, int(number))
    names = {FD.TYPE_DOUBLE: "double", FD.TYPE_FLOAT: "float", FD.TYPE_FIXED32: "fixed32",
             FD.TYPE_BOOL: "bool", FD.TYPE_STRING: "string"}
    found = {}
    for file in descriptor_pb2.FileDescriptorSet.FromString(
            stateproto.file_descriptor_set()).file:
        for m in file.message_type:
            for f in m.field:
                label = ("repeated" if f.label == FD.LABEL_REPEATED
                         else "optional" if f.proto3_optional else "")
                kind = names.get(f.type) or f.type_name.rsplit(".", 1)[-1]
                found[f"{m.name}.{f.name}"] = (label, kind, f.number)
    assert declared == found


# ------------------------------------------------------------------------------ the codec


@st.composite
def teams(draw):
    """A team (ids of 1 to 150 characters: record lengths of one and two varint bytes),
    edges, and 1-3 frames with random values (NaN and inf too), flags, cuts and
    separations."""
    ids = draw(st.lists(st.text(st.characters(blacklist_categories=("Cs",)), min_size=1,
                                max_size=150), min_size=1, max_size=8, unique=True))
    n = len(ids)
    edges = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                          max_size=10))
    count = draw(st.integers(1, 3))
    numbers = st.floats(allow_nan=True, allow_infinity=True, width=64)
    frames = []
    for _ in range(count):
        def column(size, elements=numbers):
            return np.array(draw(st.lists(elements, min_size=size, max_size=size)))

        robots = {name: column(n) for name, kind in statecodec.ROBOT.kinds.items()
                  if kind != "bool"}
        robots["active"] = column(n, st.booleans()).astype(bool)
        robots["saturated"] = column(n, st.booleans()).astype(bool)
        active = column(len(edges), st.booleans()).astype(bool)
        edge = {"delta": column(len(edges)), "error": column(len(edges)), "active": active}
        header = {"timestamp.sec": draw(st.integers(0, 2**32 - 1)),
                  "timestamp.nsec": draw(st.integers(0, 999_999_999)), "t": draw(numbers),
                  "target.x": draw(numbers), "target.y": draw(numbers),
                  "target.vx": draw(numbers), "target.vy": draw(numbers)}
        separation = draw(st.none() | st.tuples(numbers, st.integers(0, n - 1),
                                                st.integers(0, n - 1)))
        frames.append((header, robots, edge, active, separation))
    return ids, [(ids[i], ids[j]) for i, j in edges], frames


def _same(a, b) -> bool:
    """Equal numbers, NaN equal to NaN."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(teams())
def test_the_numpy_codec_agrees_with_google_protobuf(team):
    ids, edges, frames = team
    encoder = statecodec.StateEncoder(ids, edges)
    with np.errstate(over="ignore"):
        messages = [encoder.encode(*frame) for frame in frames]
    for data, (header, robots, edge, active, separation) in zip(messages, frames, strict=True):
        parsed = STATE.FromString(data)
        assert (parsed.timestamp.sec, parsed.timestamp.nsec) == (
            header["timestamp.sec"], header["timestamp.nsec"])
        assert _same([parsed.t, parsed.target.x, parsed.target.y, parsed.target.vx,
                      parsed.target.vy], [header[k] for k in ("t", "target.x", "target.y",
                                                               "target.vx", "target.vy")])
        assert [r.id for r in parsed.robots] == ids
        for name, kind in statecodec.ROBOT.kinds.items():
            got = [getattr(getattr(r, name.split(".")[0]), name.split(".")[1]) if "." in name
                   else getattr(r, name) for r in parsed.robots]
            with np.errstate(over="ignore"):
                want = robots[name].astype(np.float32) if kind == "float" else robots[name]
            assert _same(got, want), name
        assert [(e.i, e.j) for e in parsed.edges] == edges
        assert [e.active for e in parsed.edges] == active.tolist()
        assert [e.HasField("error") for e in parsed.edges] == active.tolist()
        assert _same([e.delta for e in parsed.edges], edge["delta"])
        with np.errstate(over="ignore"):
            assert _same([e.error for e, on in zip(parsed.edges, active, strict=True) if on],
                         edge["error"][active].astype(np.float32))
        assert parsed.HasField("separation") == (separation is not None)
        if separation is not None:
            gap, i, j = separation
            assert _same(parsed.separation.gap, gap)
            assert list(parsed.separation.robots) == [ids[i], ids[j]]
    # escortctl's decoder reads back what was encoded, frame by frame.
    decoder = statecodec.StateDecoder(messages[0])
    assert decoder.team.ids == ids and decoder.team.edges == edges
    columns = decoder.decode(messages)
    for k, (header, robots, edge, active, separation) in enumerate(frames):
        for name, value in header.items():
            assert _same(columns[name][k], value), name
        for name, kind in statecodec.ROBOT.kinds.items():
            with np.errstate(over="ignore"):
                want = robots[name].astype(np.float32) if kind == "float" else robots[name]
            assert _same(columns[name][k], want), name
        assert _same(columns["edge.delta"][k], edge["delta"])
        assert columns["edge_active"][k].tolist() == active.tolist()
        if separation is not None:
            assert _same(columns["min_gap"][k], separation[0])
            assert columns["min_gap_pair"][k].tolist() == list(separation[1:])
        elif "min_gap" in columns:
            assert columns["min_gap"][k] == np.inf and columns["min_gap_pair"][k].tolist() == [
                -1, -1]


def _frame(n: int, m: int) -> tuple:
    robots = {name: np.linspace(-1.0, 1.0, n) for name, kind in statecodec.ROBOT.kinds.items()
              if kind != "bool"}
    robots["active"], robots["saturated"] = np.ones(n, bool), np.zeros(n, bool)
    active = np.ones(m, bool)
    edges = {"delta": np.full(m, 0.5), "error": np.zeros(m), "active": active}
    header = {"timestamp.sec": 1, "timestamp.nsec": 5, "t": 1.0, "target.x": 0.0,
              "target.y": 0.0, "target.vx": 0.5, "target.vy": 0.0}
    return header, robots, edges, active, None


def _ring(n: int) -> tuple[list[str], list[tuple[str, str]]]:
    ids = [f"r{k + 1}" for k in range(n)]
    return ids, [(ids[k], ids[(k + 1) % n]) for k in range(n)]


def test_a_message_in_another_layout_is_a_one_line_error(tmp_path):
    ids, edges = _ring(3)
    good = statecodec.StateEncoder(ids, edges).encode(*_frame(3, 3))
    # protobuf's own serializer leaves out the fields that hold their defaults.
    sparse = STATE.FromString(good)
    sparse.robots[1].x = 0.0
    other = sparse.SerializeToString()
    assert STATE.FromString(other).robots[1].x == 0.0 and len(other) < len(good)
    damaged = bytearray(good)
    first = statecodec.HEADER.size + len(statecodec.robot_prefix("r1"))
    damaged[first + statecodec.ROBOT.dtype.fields["w"][1] - 1] ^= 0x40  # the tag of r1's w
    decoder = statecodec.StateDecoder(good)
    for wrong, where in ((other, "message 2"), (bytes(damaged), "message 2: byte")):
        with pytest.raises(statecodec.LayoutError, match=where) as error:
            decoder.decode([good, wrong])
        assert "\n" not in str(error.value) and "not the layout escortctl writes" in str(
            error.value)
    # A separation cut short after its gap's tag: a layout error, not struct's own.
    *_, end = statecodec.walk(good)
    cut = (good[:end] + statecodec.SEPARATION_TAG + bytes([3])
           + statecodec.tag("Separation", "gap") + b"\x00\x00")
    with pytest.raises(statecodec.LayoutError, match="cut short"):
        decoder.decode([good, cut])
    two = bytearray(good)
    two[first + statecodec.ROBOT.dtype.fields["active"][1]] = 2
    with pytest.raises(statecodec.LayoutError, match="active flag"):
        decoder.decode([bytes(two)])
    # Through the reader: the command line's one-line message.
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("escortctl.State", "protobuf",
                                        stateproto.file_descriptor_set())
        channel = writer.register_channel("/escort/state", "protobuf", schema)
        for k, data in enumerate((good, other)):
            writer.add_message(channel, k, data, k)
        writer.finish()
    with pytest.raises(logreader.LogError) as error:
        logreader.read(path)
    message = str(error.value)
    assert "\n" not in message and "do not match escortctl.State" in message, message
    assert "message 2" in message


def test_the_edges_in_force_may_change_from_one_message_to_the_next():
    ids, edges = _ring(5)
    encoder = statecodec.StateEncoder(ids, edges)
    masks = [np.ones(5, bool), np.array([1, 0, 0, 1, 1], bool), np.zeros(5, bool),
             np.array([1, 0, 0, 1, 1], bool)]
    messages = []
    for mask in masks:
        header, robots, edge, _, _ = _frame(5, 5)
        edge["active"] = mask
        messages.append(encoder.encode(header, robots, edge, mask, (0.25, 0, 4)))
    columns = statecodec.StateDecoder(messages[0]).decode(messages)
    assert columns["edge_active"].tolist() == [m.tolist() for m in masks]
    assert columns["min_gap_pair"].tolist() == [[0, 4]] * 4


# ------------------------------------------------------------------------------ both ways


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """Case 4 for 1 s with r2 failing at 0.4 s (both edges cut), written as JSON and as
    protobuf."""
    folder = tmp_path_factory.mktemp("both")
    loaded = scenario.load(PAPER / "case-4.yaml", [
        "simulation.duration=1", "criteria.after=0.5", "failures=[{robot: r2, at: 0.4}]"])
    paths = {}
    for encoding in logformat.STATE_ENCODINGS:
        paths[encoding] = folder / f"{encoding}.mcap"
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(logformat, "STATE_ENCODING", encoding)
            runner.run(loaded, paths[encoding])
    return paths


def test_a_run_written_both_ways_reads_back_the_same(both, tmp_path):
    from mcap.reader import make_reader

    for encoding, path in both.items():
        with path.open("rb") as handle:
            (channel,) = [c for c in make_reader(handle).get_summary().channels.values()
                          if c.topic == "/escort/state"]
        assert channel.message_encoding == encoding
    logs = {encoding: logreader.read(path) for encoding, path in both.items()}
    json_log, proto_log = logs["json"], logs["protobuf"]
    assert proto_log.edge_active is not None and not proto_log.edge_active[-1].any()
    assert proto_log.min_gap is not None
    for name in json_log.__dataclass_fields__:
        a, b = getattr(json_log, name), getattr(proto_log, name)
        if name == "path":
            continue
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
        else:
            assert a == b, name
    runs = {encoding: ec.read_log(path) for encoding, path in both.items()}
    for name in ("t", "pose", "v", "w", "estimate", "velocity_estimate", "target",
                 "target_velocity", "active", "saturated", "edge_index", "edge_delta",
                 "edge_active", "min_separation", "min_separation_pair", "radius", "bearing",
                 "bearing_rate", "edge_error", "spacing_error"):
        assert np.array_equal(getattr(runs["json"], name), getattr(runs["protobuf"], name),
                              equal_nan=True), name
    assert runs["json"].events == runs["protobuf"].events
    assert runs["json"].status == runs["protobuf"].status
    checked = {encoding: ec.check(path) for encoding, path in both.items()}
    assert checked["json"].verdicts == checked["protobuf"].verdicts
    assert checked["json"].passed == checked["protobuf"].passed
    for what in ("robots", "edges", "target"):
        texts = [ec.export(path, tmp_path / f"{encoding}-{what}.csv", what=what).read_text()
                 for encoding, path in both.items()]
        assert texts[0] == texts[1], what


def test_a_json_log_written_before_protobuf_still_reads(tmp_path):
    """tests/data/json-log-ca04db8.mcap: case 4 for 0.6 s, r2 failing at 0.3 s, written by
    commit ca04db8 (the last JSON-only writer) on the numpy engine."""
    import json

    from mcap.reader import make_reader

    path = ROOT / "tests" / "data" / "json-log-ca04db8.mcap"
    with path.open("rb") as handle:
        states = [json.loads(m.data) for _, c, m in make_reader(handle).iter_messages(
            topics=["/escort/state"]) if c.message_encoding == "json"]
    run = ec.read_log(path)
    assert len(states) == len(run.t) == 13 and run.robot_ids == ("r1", "r2", "r3")
    assert np.array_equal(run.x, [[r["x"] for r in s["robots"]] for s in states])
    assert np.array_equal(run.edge_active, [[e["active"] for e in s["edges"]] for s in states])
    assert not run.active[-1, 1] and ec.check(path).outcome in ("pass", "fail")
    assert ec.export(path, tmp_path / "robots.csv").read_text().count("\n") == 13 * 3 + 1
