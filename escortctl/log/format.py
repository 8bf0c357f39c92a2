"""The log's channels, schemas and names: the contract between the recorder and its readers.

Other tools read ``/escort/state``; its field names are public and must not change.
"""

from __future__ import annotations

from typing import Any

STATE_TOPIC = "/escort/state"
STATE_SCHEMA_NAME = "escortctl.State"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
EVENTS_TOPIC = "/escort/events"
#: Teams larger than this are drawn as one point cloud (no per-robot frames, labels or trails):
#: Foxglove's 3D panel, and the recorder, would otherwise spend their time on 100,000s of
#: objects per frame.
ROBOTS_TOPIC = "/robots"
LARGE_TEAM = 200
METADATA_NAME = "escortctl"
SUMMARY_METADATA_NAME = "escortctl.summary"
SCENARIO_ATTACHMENT = "scenario.yaml"
WORLD_FRAME = "world"
TARGET_FRAME = "target"
#: Follows the target without turning: the parent of the target's and the robots' frames.
TARGET_FIXED_FRAME = "target_fixed"


#: The encodings of ``/escort/state``, the same fields and names: JSON (schema
#: ``schemas/state.schema.json``, every log before issue 17) and protobuf
#: (``schemas/state.proto``, :mod:`escortctl.log.stateproto`). The reader reads both.
STATE_ENCODINGS = ("json", "protobuf")
#: What the writer writes: protobuf, for every team. Measured (bench/state_encoding.py,
#: bench/RESULTS.md): as fast as JSON at 3 robots and 24x faster at 1,000 (0.085 ms a frame
#: instead of 2.1 ms), a third of the bytes (147 per robot instead of 475), and logs 24-35 %
#: smaller; one encoding for every new log is one thing for a raw-MCAP reader to handle.
STATE_ENCODING = "protobuf"


def state_descriptions() -> dict[str, dict[str, str]]:
    """The JSON schema's description of each protobuf field, by message and field (for the
    comments of ``schemas/state.proto``); a message used in several places (Vector2) has
    none, its uses differ in units."""
    from escortctl.log import stateproto

    uses: dict[str, int] = {}
    for fields in stateproto.MESSAGES.values():
        for f in fields:
            uses[f.kind] = uses.get(f.kind, 0) + 1
    found: dict[str, dict[str, str]] = {}

    def visit(message: str, node: dict[str, Any]) -> None:
        if uses.get(message, 1) > 1 or message in found:
            return
        found[message] = {}
        for f in stateproto.MESSAGES[message]:
            prop = node["properties"][f.name]
            found[message][f.name] = prop.get("description", "")
            if f.kind in stateproto.MESSAGES:
                visit(f.kind, prop["items"] if f.label == "repeated" else prop)

    visit(stateproto.ROOT_MESSAGE, state_schema())
    return found


def robot_frame(robot_id: str) -> str:
    return f"robot/{robot_id}"


def _number(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _object(properties: dict[str, Any], description: str) -> dict[str, Any]:
    return {"type": "object", "description": description, "properties": properties,
            "required": list(properties)}


def _xy(description: str, unit: str) -> dict[str, Any]:
    return _object({"x": _number(f"x ({unit})"), "y": _number(f"y ({unit})")}, description)


def state_schema() -> dict[str, Any]:
    """JSON Schema of ``/escort/state`` messages, in the dialect Foxglove reads (no $ref, no
    type lists); committed as ``schemas/state.schema.json``."""
    robot = _object({
        "id": {"type": "string", "description": "robot id"},
        "x": _number("position x (m)"),
        "y": _number("position y (m)"),
        "theta": _number("heading theta_i in [-pi, pi) (rad)"),
        "v": _number("commanded linear velocity v_i of (23) (m/s)"),
        "w": _number("commanded angular velocity w_i of (28) (rad/s)"),
        "estimate": _xy("the robot's estimate q_it of the target position", "m"),
        "velocity_estimate": _xy("the target velocity the robot's controller used", "m/s"),
        "radius": _number("distance |q_i - q_t| to the true target (m), r_i of (15)"),
        "phi": _number("bearing phi_i of the robot around the true target (rad)"),
        "phi_dot": _number("bearing rate phi_i-dot around the true target (rad/s), (16)"),
        "spacing_error": _number("e_i of (18) from the true bearings (rad)"),
        "active": {"type": "boolean", "description": "false once the robot has failed"},
        "saturated": {"type": "boolean",
                      "description": "a command was clipped to the actuator limits"},
    }, "one robot")
    edge = _object({
        "i": {"type": "string", "description": "first robot id"},
        "j": {"type": "string", "description": "second robot id"},
        "delta": _number("desired spacing delta_ij (rad)"),
        "error": _number("wrap(phi_i - phi_j - delta_ij) into [-pi, pi) (rad), (17); absent "
                         "once a failure has cut the edge"),
        "active": {"type": "boolean", "description": "false once a failure has cut the edge"},
    }, "one graph edge")
    edge["required"].remove("error")
    schema = _object({
        "timestamp": _object({
            "sec": {"type": "integer", "minimum": 0, "description": "seconds"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999,
                     "description": "nanoseconds"},
        }, "simulated time of this sample, equal to the message's log_time"),
        "t": _number("simulated time (s)"),
        "target": _object({"x": _number("x (m)"), "y": _number("y (m)"),
                           "vx": _number("velocity x (m/s)"), "vy": _number("velocity y (m/s)")},
                          "the true target state"),
        "robots": {"type": "array", "description": "every robot, in scenario order",
                   "items": robot},
        "edges": {"type": "array", "description": "every graph edge", "items": edge},
    }, "escortctl simulation state at one logged instant")
    # Optional (absent for a lone robot, and in logs written before it was measured).
    schema["properties"]["separation"] = _object({
        "gap": _number("the smallest gap |q_i - q_j| - r_i - r_j between two robots' bodies "
                       "over every engine step since the previous message, this one "
                       "included (m); negative: a collision"),
        "robots": {"type": "array", "items": {"type": "string"},
                   "description": "the pair at that gap, lower index first"},
    }, "how close the robots came since the previous message (issue 13)")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": STATE_SCHEMA_NAME, **schema}
