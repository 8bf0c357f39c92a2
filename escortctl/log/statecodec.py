"""``/escort/state`` in protobuf (``escortctl.State``, :mod:`escortctl.log.stateproto`),
encoded and decoded with numpy.

Why not protobuf's own message classes: a frame of 1,000 robots would be 1,000 ``Robot``
objects (and 1,000 edges) built and serialised one by one, milliseconds per frame. The
writer instead writes every field of every message, defaults included (a proto3 parser
accepts a field that holds its default), so that each message is a fixed layout: a header
(timestamp, t, target) of constant length, then per robot a record whose bytes are its tag,
its length and its id (the same in every frame, precomputed) followed by the same
fixed-width fields (``double`` = wire type 1, ``float`` and ``fixed32`` = 5, ``bool`` a
one-byte varint 0 or 1), then per edge the same, a cut edge's record lacking its last field
(``error``), then the optional ``separation``. A frame is then a handful of column
assignments into a structured array and one block copy per run of records of equal length
(ids ``r1`` ... ``r1000`` make four runs).

The decoder reads that same layout back, and checks it strictly: every tag, length and id
byte must be where the layout puts it, every bool 0 or 1, so that a message written any
other way (by another tool, or damaged) is a one-line :class:`LayoutError`, not garbage.
``tests/test_state_codec.py`` checks both against ``google.protobuf``'s own parser.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from escortctl.log import stateproto
from escortctl.log.stateproto import MESSAGES
from escortctl.log.wire import varint

_WIRE = {"double": 1, "float": 5, "fixed32": 5, "bool": 0, "string": 2}
_NUMPY = {"double": "<f8", "float": "<f4", "fixed32": "<u4", "bool": "u1"}
U1 = np.uint8


class LayoutError(ValueError):
    """A message that is not in the layout escortctl writes (one line: where and what)."""


def _field(message: str, name: str) -> stateproto.Field:
    return next(f for f in MESSAGES[message] if f.name == name)


@cache
def tag(message: str, name: str) -> bytes:
    """The key (field number and wire type) of ``message.name``, as it precedes its value."""
    f = _field(message, name)
    wire = 2 if f.kind in MESSAGES else _WIRE[f.kind]
    return varint(f.number << 3 | wire)


@dataclass(frozen=True)
class Fixed:
    """The fixed-width part of a message (every field but strings and repeated ones): the
    value fields by path (``x``, ``estimate.x``) at their byte offsets, and the constant
    bytes (tags, lengths of nested messages) of one record with the values zero."""

    dtype: np.dtype
    template: bytes
    #: 0xff at constant bytes, 0 at value bytes.
    constant: bytes
    kinds: dict[str, str]

    @property
    def size(self) -> int:
        return self.dtype.itemsize


def fixed(message: str, skip: Sequence[str] = ()) -> Fixed:
    """The :class:`Fixed` layout of ``message`` without the fields ``skip``."""
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    template = bytearray()
    constant = bytearray()
    kinds: dict[str, str] = {}

    def add(message: str, prefix: str, skip: Sequence[str]) -> None:
        for f in MESSAGES[message]:
            if f.name in skip:
                continue
            if f.label == "repeated" or f.kind == "string":
                raise ValueError(f"{message}.{f.name} has no fixed width")
            key = tag(message, f.name)
            if f.kind in MESSAGES:
                inner = fixed(f.kind)
                head = key + varint(inner.size)
                template.extend(head)
                constant.extend(b"\xff" * len(head))
                add(f.kind, f"{prefix}{f.name}.", ())
                continue
            template.extend(key)
            constant.extend(b"\xff" * len(key))
            names.append(prefix + f.name)
            formats.append(_NUMPY[f.kind])
            offsets.append(len(template))
            kinds[prefix + f.name] = f.kind
            width = np.dtype(_NUMPY[f.kind]).itemsize
            template.extend(bytes(width))
            constant.extend(bytes(width))

    add(message, "", skip)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                      "itemsize": len(template)})
    return Fixed(dtype, bytes(template), bytes(constant), kinds)


HEADER = fixed("State", skip=("robots", "edges", "separation"))
ROBOT = fixed("Robot", skip=("id",))
EDGE = fixed("Edge", skip=("i", "j"))
#: A cut edge's record ends before its error (the last field of an Edge).
CUT_EDGE = EDGE.dtype.fields["error"][1] - len(tag("Edge", "error"))
assert list(EDGE.dtype.names)[-1] == "error" and EDGE.size == CUT_EDGE + 5
ROBOTS_TAG = tag("State", "robots")
EDGES_TAG = tag("State", "edges")
SEPARATION_TAG = tag("State", "separation")
ROBOT_ID_TAG, EDGE_I_TAG, EDGE_J_TAG = tag("Robot", "id"), tag("Edge", "i"), tag("Edge", "j")


def _string(message: str, name: str, text: str) -> bytes:
    return tag(message, name) + _counted(text)


def _counted(text: str) -> bytes:
    """``text`` as a string field's value: its UTF-8 length, then its bytes."""
    data = text.encode()
    return varint(len(data)) + data


def robot_prefix(robot_id: str) -> bytes:
    """A robot record's constant start: its tag, its length and its id field."""
    return _robot_prefix(_counted(robot_id))


def _robot_prefix(counted_id: bytes) -> bytes:
    body = ROBOT_ID_TAG + counted_id
    return ROBOTS_TAG + varint(len(body) + ROBOT.size) + body


def _edge_prefix(counted_i: bytes, counted_j: bytes, active: bool) -> bytes:
    """An edge record's constant start; a cut edge's record is shorter (no error)."""
    body = EDGE_I_TAG + counted_i + EDGE_J_TAG + counted_j
    return EDGES_TAG + varint(len(body) + (EDGE.size if active else CUT_EDGE)) + body


def _edge_prefixes(counted: Mapping[str, bytes], edges: Sequence[tuple[str, str]],
                   active: np.ndarray) -> list[bytes]:
    """Every edge's prefix, the ids ``counted`` once (a team may have 100,000 robots)."""
    return [_edge_prefix(counted.get(i) or _counted(i), counted.get(j) or _counted(j), a)
            for (i, j), a in zip(edges, active.tolist(), strict=True)]


class Region:
    """The records of one repeated field, one after another: record k is ``prefixes[k]``
    then the first ``used[k]`` bytes of its fixed part. Records of equal prefix length and
    use that follow each other form a run, copied as one 2-D block."""

    def __init__(self, prefixes: Sequence[bytes], used: Sequence[int], layout: Fixed) -> None:
        count = len(prefixes)
        lengths = np.array([len(p) for p in prefixes], dtype=np.int64)
        used_ = np.asarray(used, dtype=np.int64).reshape(count)
        offsets = np.concatenate([[0], np.cumsum(lengths + used_)]).astype(np.int64)
        self.size = int(offsets[-1])
        key = lengths * (layout.size + 1) + used_
        cuts = (np.flatnonzero(np.diff(key)) + 1).tolist()
        bounds = list(zip([0, *cuts], [*cuts, count], strict=True)) if count else []
        self.runs = [(s, e, int(lengths[s]), int(used_[s]), int(offsets[s])) for s, e in bounds]
        fixed_part, constant = layout.template, layout.constant
        self.template = np.frombuffer(b"".join(fixed_part[:u].join(prefixes[s:e]) + fixed_part[:u]
                                               for s, e, _, u, _ in self.runs), dtype=U1)
        self.constant = np.frombuffer(b"".join((b"\xff" * p + constant[:u]) * (e - s)
                                               for s, e, p, u, _ in self.runs), dtype=U1)

    def write(self, out: np.ndarray, records: np.ndarray) -> None:
        """Copy the fixed parts ``records`` (frames, count, size) bytes into the regions
        ``out`` (frames, :attr:`size`), which hold :attr:`template` already."""
        frames = out.shape[0]
        for s, e, p, u, o in self.runs:
            out[:, o:o + (e - s) * (p + u)].reshape(frames, e - s, p + u)[:, :, p:] = (
                records[:, s:e, :u])

    def matches(self, region: np.ndarray) -> int:
        """-1 if every constant byte of ``region`` is the template's, else the first offset
        that is not."""
        return first_wrong(region, self.template, self.constant)

    def read(self, region: np.ndarray, records: np.ndarray) -> None:
        """The fixed parts of the records of ``region`` into ``records`` (count, size)."""
        for s, e, p, u, o in self.runs:
            records[s:e, :u] = region[o:o + (e - s) * (p + u)].reshape(e - s, p + u)[:, p:]


def first_wrong(region: np.ndarray, template: np.ndarray, constant: np.ndarray) -> int:
    """-1 if ``region`` has the length of ``template`` and its bytes where ``constant`` is
    0xff, else the first offset where it does not."""
    if len(region) != len(template):
        return min(len(region), len(template))
    wrong = (region & constant) != template
    return int(np.argmax(wrong)) if wrong.any() else -1


def _records(layout: Fixed, frames: int, count: int) -> np.ndarray:
    """``(frames, count)`` records of ``layout`` with their constant bytes, as a structured
    array."""
    return np.frombuffer(bytearray(layout.template * (frames * count)),
                         dtype=layout.dtype).reshape(frames, count)


def _bytes(records: np.ndarray) -> np.ndarray:
    """Records ``(..., count)`` as their bytes, ``(..., count, size)``."""
    return records.view(U1).reshape(*records.shape, records.dtype.itemsize)


class StateEncoder:
    """Encodes the ``/escort/state`` messages of one run (its robot ids and edges), a block of
    frames at a time: each column is assigned once for the block and each run of records
    copied once, so a frame of a small team costs a few microseconds, not one numpy call per
    field (about 50 us for case 4's three robots, frame by frame)."""

    def __init__(self, ids: Sequence[str], edges: Sequence[tuple[str, str]]) -> None:
        self.ids, self.edge_ids = list(ids), list(edges)
        self.counted = {r: _counted(r) for r in self.ids}
        self.robots = Region([_robot_prefix(self.counted[r]) for r in self.ids],
                             [ROBOT.size] * len(ids), ROBOT)
        self.mask: bytes | None = None
        self._layout(np.ones(len(self.edge_ids), bool))

    def _layout(self, edge_active: np.ndarray) -> None:
        """The edges' region and the message template for this set of edges in force."""
        self.mask = edge_active.tobytes()
        self.edges = Region(_edge_prefixes(self.counted, self.edge_ids, edge_active),
                            np.where(edge_active, EDGE.size, CUT_EDGE).tolist(), EDGE)
        self.template = np.concatenate([np.frombuffer(HEADER.template, dtype=U1),
                                        self.robots.template, self.edges.template])
        self.buffers: dict[int, tuple[np.ndarray, ...]] = {}

    def _buffers(self, frames: int) -> tuple[np.ndarray, ...]:
        """The records and messages of a block of ``frames``, kept for the next block of that
        size: only their value bytes change, so each is built (constant bytes in place)
        once."""
        if frames not in self.buffers:
            if len(self.buffers) >= 2:  # a run's blocks have one size, and its last another
                self.buffers.clear()
            self.buffers[frames] = (_records(HEADER, frames, 1),
                                    _records(ROBOT, frames, len(self.ids)),
                                    _records(EDGE, frames, len(self.edge_ids)),
                                    np.tile(self.template, (frames, 1)))
        return self.buffers[frames]

    def encode(self, header: Mapping[str, float], robots: Mapping[str, np.ndarray],
               edges: Mapping[str, np.ndarray], edge_active: np.ndarray,
               separation: tuple[float, int, int] | None = None) -> bytes:
        """One message: :meth:`encode_block` of one frame (``header`` values, ``robots`` and
        ``edges`` columns of one frame)."""
        (out,) = self.encode_block(
            {name: np.asarray([value]) for name, value in header.items()},
            {name: np.asarray(column)[None] for name, column in robots.items()},
            {name: np.asarray(column)[None] for name, column in edges.items()},
            edge_active, [separation])
        return out

    def encode_block(self, header: Mapping[str, np.ndarray],
                     robots: Mapping[str, np.ndarray], edges: Mapping[str, np.ndarray],
                     edge_active: np.ndarray,
                     separations: Sequence[tuple[float, int, int] | None]) -> list[bytes]:
        """The messages of F frames with the same edges in force: ``header`` ``(F,)`` values
        by path (``timestamp.sec``, ``t``, ``target.x``, ...), ``robots`` ``(F, n)`` and
        ``edges`` ``(F, m)`` columns by path (every field of :data:`ROBOT`, :data:`EDGE`),
        the edges in force ``(m,)`` (a cut edge's record has no ``error``), and each frame's
        separation (gap, robot indices) or None."""
        edge_active = np.asarray(edge_active, dtype=bool)
        if edge_active.tobytes() != self.mask:
            self._layout(edge_active)
        frames = len(separations)
        heads, robot_records, edge_records, out = self._buffers(frames)
        for name, value in header.items():
            heads[name][:, 0] = value
        for name, column in robots.items():
            robot_records[name] = column
        for name, column in edges.items():
            edge_records[name] = column
        h, r = HEADER.size, self.robots.size
        out[:, :h] = _bytes(heads)[:, 0]
        self.robots.write(out[:, h:h + r], _bytes(robot_records))
        self.edges.write(out[:, h + r:], _bytes(edge_records))
        messages = []
        for k, separation in enumerate(separations):
            if separation is None:
                messages.append(out[k].tobytes())
                continue
            gap, i, j = separation
            body = (tag("Separation", "gap") + struct.pack("<d", gap)
                    + _string("Separation", "robots", self.ids[i])
                    + _string("Separation", "robots", self.ids[j]))
            messages.append(b"".join((out[k], SEPARATION_TAG, varint(len(body)), body)))
        return messages


# ------------------------------------------------------------------------------ decoding


def _read_varint(data: bytes, pos: int, end: int) -> tuple[int, int]:
    if pos < end and data[pos] < 0x80:  # (most: lengths of ids and records)
        return data[pos], pos + 1
    value = shift = 0
    while pos < end and shift < 64:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
    raise LayoutError(f"byte {pos}: a varint runs past its message")


def _expect(data: bytes, pos: int, end: int, key: bytes, what: str) -> int:
    if data[pos:pos + len(key)] != key:
        found = data[pos:pos + len(key)].hex() or "the end"
        raise LayoutError(f"byte {pos}: expected {what} (0x{key.hex()}), found {found}")
    return pos + len(key)


def _string_at(data: bytes, pos: int, end: int, key: bytes, what: str) -> tuple[str, int]:
    pos = _expect(data, pos, end, key, what)
    length, pos = _read_varint(data, pos, end)
    if pos + length > end:
        raise LayoutError(f"byte {pos}: {what} runs past its record")
    try:
        return data[pos:pos + length].decode(), pos + length
    except UnicodeDecodeError:
        raise LayoutError(f"byte {pos}: {what} is not UTF-8") from None


def _records_at(data: bytes, pos: int, key: bytes) -> Iterator[tuple[int, int]]:
    """(start, end) of the body of each record of the repeated field ``key`` from ``pos``."""
    while data[pos:pos + len(key)] == key:
        length, start = _read_varint(data, pos + len(key), len(data))
        if start + length > len(data):
            raise LayoutError(f"byte {pos}: a record runs past the message")
        yield start, start + length
        pos = start + length


@dataclass
class Team:
    """What the first message says of every message: the robots' ids and the edges."""

    ids: list[str]
    edges: list[tuple[str, str]]


def walk(data: bytes) -> tuple[Team, np.ndarray, int]:
    """The team, the edges in force and where the separation starts, of one message (a
    record-by-record walk: once per log, and again where the edges in force change)."""
    pos = HEADER.size
    ids, edges, active = [], [], []
    for start, end in _records_at(data, pos, ROBOTS_TAG):
        robot_id, at = _string_at(data, start, end, ROBOT_ID_TAG, "a robot id")
        if end - at != ROBOT.size:
            raise LayoutError(f"byte {start}: robot {robot_id!r} has {end - at} bytes of "
                              f"fields, not {ROBOT.size}")
        ids.append(robot_id)
        pos = end
    for start, end in _records_at(data, pos, EDGES_TAG):
        i, at = _string_at(data, start, end, EDGE_I_TAG, "an edge's first id")
        j, at = _string_at(data, at, end, EDGE_J_TAG, "an edge's second id")
        if end - at not in (EDGE.size, CUT_EDGE):
            raise LayoutError(f"byte {start}: edge {i}-{j} has {end - at} bytes of fields, "
                              f"not {EDGE.size} (or {CUT_EDGE} once cut)")
        edges.append((i, j))
        active.append(end - at == EDGE.size)
        pos = end
    return Team(ids, edges), np.array(active, dtype=bool), pos


class StateDecoder:
    """Decodes every ``/escort/state`` message of one protobuf log into arrays."""

    def __init__(self, first: bytes) -> None:
        try:
            self.team, active, _ = walk(first)
        except LayoutError as exc:
            raise LayoutError(f"message 1: {exc} (not the layout escortctl writes)") from None
        n, m = len(self.team.ids), len(self.team.edges)
        self.counted = {r: _counted(r) for r in self.team.ids}
        self.robots = Region([_robot_prefix(self.counted[r]) for r in self.team.ids],
                             [ROBOT.size] * n, ROBOT)
        self.index = {r: k for k, r in enumerate(self.team.ids)}
        self.regions: dict[bytes, Region] = {}
        self.active = active
        self.n, self.m = n, m
        self.header_template = np.frombuffer(HEADER.template, dtype=U1)
        self.header_constant = np.frombuffer(HEADER.constant, dtype=U1)

    def region(self, active: np.ndarray) -> Region:
        key = active.tobytes()
        if key not in self.regions:
            self.regions[key] = Region(
                _edge_prefixes(self.counted, self.team.edges, active),
                np.where(active, EDGE.size, CUT_EDGE).tolist(), EDGE)
        return self.regions[key]

    def decode(self, messages: Sequence[bytes]) -> dict[str, np.ndarray]:
        """Every field of ``messages`` by path (``x``, ``estimate.x``, ``edge.delta``,
        ``target.x``, ...): (F, n) per robot, (F, m) per edge (``edge.error`` 0 where cut),
        (F,) per message; plus ``edge_active`` and, when any message has one, the separation
        (``min_gap`` (F,), +inf where absent; ``min_gap_pair`` (F, 2), -1 where absent)."""
        frames, n, m = len(messages), self.n, self.m
        header = np.empty(frames, dtype=HEADER.dtype)
        robots = np.empty((frames, n), dtype=ROBOT.dtype)
        edges = _records(EDGE, frames, m)
        edge_active = np.empty((frames, m), dtype=bool)
        gap = np.full(frames, np.inf)
        pair = np.full((frames, 2), -1, dtype=np.int64)
        found_gap = False
        active = self.active
        edges_region = self.region(active)
        h, r = HEADER.size, self.robots.size
        for k, data in enumerate(messages):
            try:
                if len(data) < h + r:
                    raise LayoutError(f"{len(data)} bytes, shorter than its header and robots "
                                      f"({h + r})")
                array = np.frombuffer(data, dtype=U1)
                self._check(first_wrong(array[:h], self.header_template,
                                        self.header_constant), "the header")
                header[k] = np.frombuffer(data, dtype=HEADER.dtype, count=1)[0]
                self._check(self.robots.matches(array[h:h + r]), "the robots", h)
                self.robots.read(array[h:h + r], _bytes(robots[k]))
                if not self._fits(edges_region, array, h + r):
                    _, active, _ = walk(data)
                    edges_region = self.region(active)
                end = h + r + edges_region.size
                self._check(edges_region.matches(array[h + r:end]), "the edges", h + r)
                edges_region.read(array[h + r:end], _bytes(edges[k]))
                edge_active[k] = active
                if end < len(data):
                    gap[k], pair[k] = self._separation(data, end)
                    found_gap = True
            except LayoutError as exc:
                raise LayoutError(f"message {k + 1}: {exc} (not the layout escortctl "
                                  "writes)") from None
        flags = {"active": robots["active"], "saturated": robots["saturated"],
                 "edge.active": edges["active"]}
        for name, values in flags.items():
            if (values > 1).any():
                raise LayoutError(f"a {name} flag is neither 0 nor 1 (not the layout escortctl "
                                  "writes)")
        if not np.array_equal(edges["active"] != 0, edge_active):
            raise LayoutError("an edge's active flag disagrees with its error's presence")
        columns = {name: header[name] for name in HEADER.dtype.names}
        columns.update({name: robots[name] for name in ROBOT.dtype.names})
        columns.update({f"edge.{name}": edges[name] for name in EDGE.dtype.names})
        columns["edge_active"] = edge_active
        if found_gap:
            columns["min_gap"], columns["min_gap_pair"] = gap, pair
        return columns

    @staticmethod
    def _check(offset: int, what: str, base: int = 0) -> None:
        if offset >= 0:
            raise LayoutError(f"byte {base + offset}: {what} differ from the layout")

    @staticmethod
    def _fits(region: Region, array: np.ndarray, start: int) -> bool:
        return region.matches(array[start:start + region.size]) < 0

    def _separation(self, data: bytes, pos: int) -> tuple[float, tuple[int, int]]:
        pos = _expect(data, pos, len(data), SEPARATION_TAG, "the separation")
        length, start = _read_varint(data, pos, len(data))
        end = start + length
        if end != len(data):
            raise LayoutError(f"byte {pos}: the separation does not end the message")
        at = _expect(data, start, end, tag("Separation", "gap"), "the separation's gap")
        if at + 8 > end:
            raise LayoutError(f"byte {at}: the separation's gap is cut short")
        (value,) = struct.unpack_from("<d", data, at)
        at += 8
        first, at = _string_at(data, at, end, tag("Separation", "robots"), "a robot id")
        second, at = _string_at(data, at, end, tag("Separation", "robots"), "a robot id")
        if at != end or first not in self.index or second not in self.index:
            raise LayoutError(f"byte {start}: the separation is not a gap and two robot ids")
        return value, (self.index[first], self.index[second])
