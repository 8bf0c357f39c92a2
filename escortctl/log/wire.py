"""The protobuf wire format, for the messages escortctl encodes itself.

A message is its fields in turn, each a key (field number and wire type) and a value: a
varint (wire type 0: ints, enums, bools), 8 little-endian bytes (1: ``double``), a length and
that many bytes (2: strings, nested messages, repeated messages one by one) or 4 bytes (5:
``float``, ``fixed32``). proto3 leaves out a scalar that holds its default (0, false, "") and
a parser takes it as the default; writing it anyway is also valid (``statecodec`` does, for a
fixed layout). The functions here leave defaults out and write fields in number order, as
the foxglove SDK (prost) does, so that what :mod:`escortctl.log.scene` writes is byte for
byte what the SDK writes for the same message (``tests/test_scene_encoding.py``).
"""

from __future__ import annotations

import struct

_ONE_BYTE = [bytes((value,)) for value in range(0x80)]
_DOUBLE = struct.Struct("<d")


def varint(value: int) -> bytes:
    """``value`` (>= 0) as a protobuf base-128 varint."""
    if value < 0x80:  # (most calls)
        if value < 0:  # (escortctl writes none: times, lengths and field numbers)
            raise ValueError(f"a varint of {value}: escortctl writes no negative numbers")
        return _ONE_BYTE[value]
    if value < 0x4000:  # (a trail's entity, a frame's message)
        return bytes((value & 0x7F | 0x80, value >> 7))
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def key(number: int, wire_type: int) -> bytes:
    """The key that precedes field ``number``'s value."""
    return varint(number << 3 | wire_type)


_LENGTH_KEYS = [varint(number << 3 | 2) for number in range(16)]


def message(number: int, body: bytes) -> bytes:
    """Field ``number`` holding a nested message (or bytes) ``body``: written even when empty,
    since a nested message that is set differs from one that is not."""
    size = len(body)
    head = _LENGTH_KEYS[number] if number < 16 else key(number, 2)
    return head + (_ONE_BYTE[size] if size < 0x80 else varint(size)) + body


def string(number: int, text: str) -> bytes:
    """A ``string`` field; nothing for ""."""
    return message(number, text.encode()) if text else b""


_FIXED64_KEYS = [varint(number << 3 | 1) for number in range(16)]


def double(number: int, value: float) -> bytes:
    """A ``double`` field; nothing for 0.0 (and -0.0, which equals it)."""
    if value == 0.0:
        return b""
    return (_FIXED64_KEYS[number] if number < 16 else key(number, 1)) + _DOUBLE.pack(value)


def unsigned(number: int, value: int) -> bytes:
    """A varint field (an unsigned or non-negative int, an enum, a bool); nothing for 0."""
    return key(number, 0) + varint(int(value)) if value else b""


def timestamp(seconds: int, nanos: int) -> bytes:
    """The body of a ``google.protobuf.Timestamp`` (or ``Duration``)."""
    return unsigned(1, seconds) + unsigned(2, nanos)
