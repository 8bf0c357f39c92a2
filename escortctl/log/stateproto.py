"""The protobuf form of ``/escort/state``: one declaration, from which both the binary
FileDescriptorSet the log embeds and the committed ``schemas/state.proto`` are made.

The messages carry the JSON contract's fields under the same names and nesting
(:func:`escortctl.log.format.state_schema`), so that a Foxglove plot path such as
``/escort/state.robots[0].x`` means the same on either encoding; ``tests/test_state_codec.py``
checks that both trees agree. Field numbers are the wire format: never renumber or reuse one,
add new fields with new numbers (old logs must keep reading).

Types: the raw state (poses, commands, estimates, the target, the spacings in force) is
``double``, as in the JSON logs, because ``check`` recomputes every measure from it; the
convenience fields derived from it (``radius``, ``phi``, ``phi_dot``, ``spacing_error``, each
edge's ``error``) are ``float``: 4 bytes instead of 8, about 7 significant digits, and no
reader of escortctl uses them (they are for plots). Times are ``fixed32`` so that every
message's header has the same length.
"""

from __future__ import annotations

from dataclasses import dataclass

PACKAGE = "escortctl"
#: The file name inside the FileDescriptorSet (and of the committed copy under schemas/).
PROTO_FILE = "escortctl/state.proto"
ROOT_MESSAGE = "State"


@dataclass(frozen=True)
class Field:
    """One field of a message: ``kind`` is a scalar type (double, float, fixed32, bool,
    string) or the name of a message of :data:`MESSAGES`; ``label`` is ``""``, ``repeated``
    or ``optional`` (explicit presence: absent, not 0, when not written)."""

    name: str
    number: int
    kind: str
    label: str = ""


_F = Field
#: The messages, in the order of the .proto file, each field in the order of its number (the
#: order the writer puts them on the wire). The root is :data:`ROOT_MESSAGE`.
MESSAGES: dict[str, tuple[Field, ...]] = {
    "State": (
        _F("timestamp", 1, "Time"),
        _F("t", 2, "double"),
        _F("target", 3, "Target"),
        _F("robots", 4, "Robot", "repeated"),
        _F("edges", 5, "Edge", "repeated"),
        _F("separation", 6, "Separation", "optional"),
    ),
    "Time": (_F("sec", 1, "fixed32"), _F("nsec", 2, "fixed32")),
    "Target": (_F("x", 1, "double"), _F("y", 2, "double"), _F("vx", 3, "double"),
               _F("vy", 4, "double")),
    "Vector2": (_F("x", 1, "double"), _F("y", 2, "double")),
    "Robot": (
        _F("id", 1, "string"),
        _F("x", 2, "double"),
        _F("y", 3, "double"),
        _F("theta", 4, "double"),
        _F("v", 5, "double"),
        _F("w", 6, "double"),
        _F("estimate", 7, "Vector2"),
        _F("velocity_estimate", 8, "Vector2"),
        _F("radius", 9, "float"),
        _F("phi", 10, "float"),
        _F("phi_dot", 11, "float"),
        _F("spacing_error", 12, "float"),
        _F("active", 13, "bool"),
        _F("saturated", 14, "bool"),
    ),
    "Edge": (
        _F("i", 1, "string"),
        _F("j", 2, "string"),
        _F("delta", 3, "double"),
        _F("active", 4, "bool"),
        # Last: a cut edge's record is the same up to here, without it.
        _F("error", 5, "float", "optional"),
    ),
    "Separation": (_F("gap", 1, "double"), _F("robots", 2, "string", "repeated")),
}

SCALARS = ("double", "float", "fixed32", "bool", "string")


def full_name(message: str = ROOT_MESSAGE) -> str:
    """The fully qualified name (``escortctl.State``): the MCAP schema name Foxglove looks up
    in the FileDescriptorSet."""
    return f"{PACKAGE}.{message}"


#: descriptor.proto's FieldDescriptorProto.Type of each scalar kind (a message is 11).
_TYPES = {"double": 1, "float": 2, "fixed32": 7, "bool": 8, "string": 9}
_MESSAGE_TYPE = 11
#: FieldDescriptorProto.Label (proto3 ``optional`` is LABEL_OPTIONAL with proto3_optional).
_LABELS = {"": 1, "optional": 1, "repeated": 3}


def file_descriptor_set() -> bytes:
    """The binary ``google.protobuf.FileDescriptorSet`` of :data:`MESSAGES` (one file, no
    imports), as an MCAP ``protobuf`` schema holds it; deterministic bytes.

    Encoded here (:mod:`escortctl.log.wire`) rather than with ``google.protobuf``'s
    ``descriptor_pb2``, whose import cost every run 15 ms: the same bytes as its
    deterministic serialisation (``tests/test_state_codec.py`` builds it that way and
    compares). descriptor.proto is proto2, where a field that is set is written even when it
    holds 0 (``oneof_index`` 0); fields go in number order, as protobuf writes them."""
    from escortctl.log.wire import key, message, varint

    def text(number: int, value: str) -> bytes:
        return message(number, value.encode())

    def integer(number: int, value: int) -> bytes:
        return key(number, 0) + varint(value)

    messages = []
    for name, fields in MESSAGES.items():
        encoded, oneofs = [], []
        for f in fields:
            kind = _TYPES.get(f.kind, _MESSAGE_TYPE)
            field = [text(1, f.name), integer(3, f.number), integer(4, _LABELS[f.label]),
                     integer(5, kind)]
            if kind == _MESSAGE_TYPE:
                field.append(text(6, f".{full_name(f.kind)}"))
            if f.label == "optional":  # proto3 `optional`: a synthetic oneof of its own
                field.append(integer(9, len(oneofs)))
                oneofs.append(message(8, text(1, f"_{f.name}")))
            # json_name = the field's own name: protobuf's JSON mapping of a message then has
            # the JSON logs' keys (phi_dot, not phiDot).
            field.append(text(10, f.name))
            if f.label == "optional":
                field.append(integer(17, 1))
            encoded.append(message(2, b"".join(field)))
        messages.append(message(4, text(1, name) + b"".join(encoded) + b"".join(oneofs)))
    file = text(1, PROTO_FILE) + text(2, PACKAGE) + b"".join(messages) + text(12, "proto3")
    return message(1, file)


def proto_text(descriptions: dict[str, dict[str, str]] | None = None) -> str:
    """The .proto source of :data:`MESSAGES` (committed as ``schemas/state.proto``), with
    ``descriptions[message][field]`` as comments."""
    descriptions = descriptions or {}
    lines = ["// Generated from escortctl/log/stateproto.py: do not edit (a test compares).",
             "// The /escort/state messages of escortctl's protobuf logs; schema name "
             f"{full_name()}.", "", 'syntax = "proto3";', "", f"package {PACKAGE};", ""]
    for name, fields in MESSAGES.items():
        lines.append(f"message {name} {{")
        for f in fields:
            about = descriptions.get(name, {}).get(f.name)
            if about and f.kind == "float":
                about += "; float32: derived, for plots"
            if about:
                lines.append(f"  // {about}")
            label = f"{f.label} " if f.label else ""
            camel = f.name.split("_")[0] + "".join(p.title() for p in f.name.split("_")[1:])
            option = f' [json_name = "{f.name}"]' if camel != f.name else ""
            lines.append(f"  {label}{f.kind} {f.name} = {f.number}{option};")
        lines += ["}", ""]
    return "\n".join(lines)
