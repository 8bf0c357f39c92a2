#!/usr/bin/env python3
"""Compare two ways of writing escortctl's MCAP log, by measurement.

    python bench/log_writers.py                      # full comparison, prints a table
    python bench/log_writers.py --cases 3x100 --repeats 1 --no-verify   # quick smoke run

Options measured (both write the *same* log content; the script checks this):

  A  ``mcap`` (PyPI, 1.6.0): JSON for every channel, the official Foxglove JSON Schemas
     (npm ``@foxglove/schemas``) embedded for the foxglove.* channels, every required field
     filled, ``json.dumps(..., allow_nan=False)``, zstd chunks, ``enable_data_crcs=True``.
  B  ``foxglove-sdk`` (PyPI, 0.30.3): typed protobuf channels for /tf and /scene, a
     ``foxglove.Channel`` with an explicit ``foxglove.Schema`` (jsonschema) for /escort/state,
     metadata and attachment through the ``MCAPWriter`` that ``foxglove.open_mcap`` returns.
     B1 is the same with ``compression_threads=0`` (single-threaded zstd, like A).

Log layout for N robots and F frames (frame k at t = k/50 s, log_time = k * 20_000_000 ns,
publish_time = log_time, every ``timestamp`` = {sec, nsec} of log_time, integer arithmetic):

  /escort/state  json, schema ``escortctl.State`` (jsonschema, below)   one per frame
  /tf            foxglove.FrameTransforms: world->target, world->robot_k  one per frame
  /scene         foxglove.SceneUpdate: per robot an arrow+label entity, an estimate sphere and
                 a LINE_STRIP trail (last <= 100 points); the target sphere; the desired circle
                 (LINE_LOOP, 64 points, radius R, around the target)         one per frame
  metadata ``escortctl`` (string map) and one attachment ``scenario.yaml`` (application/yaml)

For each option and case: wall time to write (median of --repeats), CPU time, file size,
uncompressed payload, time split into building the Python objects / serialising / writing
(writer + compression + finish), whether ``mcap-verify`` passes with no errors and no warnings
(``--ts-tolerance-ns 0``), whether the ``mcap`` Python reader reads /escort/state back, and
(via Node, with the verifier's node_modules) whether A and B decode to identical messages.

Needs: the venv's ``mcap`` and ``foxglove-sdk==0.30.3``; Node >= 20 + npm (for the verifier and to
read the official JSON Schemas out of ``@foxglove/schemas``). Writes only under --out (default
/tmp/escortctl-bench). Standalone: does not import escortctl; the robot data is synthetic but has
escortctl's shape and full-precision floats.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import random
import subprocess
import sys
import tarfile
import time
from collections import deque
from pathlib import Path

NS = 1_000_000_000
LOG_RATE_HZ = 50
FRAME_NS = NS // LOG_RATE_HZ  # 20 ms, exact
R = 3.0  # desired circle radius (m)
TRAIL_MAX = 100
CIRCLE_POINTS = 64
FOXGLOVE_SCHEMAS_VERSION = "2.1.0"
VERIFIER = Path(os.environ.get("MCAP_VERIFY", "/work/shared/tools/mcap-verify/run"))
VERIFIER_NODE_MODULES = (
    Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mcap-verify" / "node_modules"
)

_dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode  # == json.dumps(...)

# --------------------------------------------------------------------------------------------
# The escortctl.State JSON Schema (Foxglove dialect: objects with properties, no $ref, no type
# lists).


def _num(desc: str) -> dict:
    return {"type": "number", "description": desc}


def _obj(props: dict, desc: str = "") -> dict:
    d = {"type": "object", "properties": props, "required": list(props)}
    if desc:
        d["description"] = desc
    return d


_XY = lambda desc: _obj({"x": _num("x (m)"), "y": _num("y (m)")}, desc)  # noqa: E731

STATE_SCHEMA = {
    "title": "escortctl.State",
    "description": "Simulation state of an escortctl run at one logged frame",
    **_obj(
        {
            "timestamp": _obj(
                {
                    "sec": {"type": "integer", "minimum": 0},
                    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
                },
                "Simulated time of this frame (equals the message log_time)",
            ),
            "t": _num("Simulated time (s)"),
            "target": _obj(
                {
                    "x": _num("x (m)"),
                    "y": _num("y (m)"),
                    "vx": _num("vx (m/s)"),
                    "vy": _num("vy (m/s)"),
                },
                "True target state",
            ),
            "robots": {
                "type": "array",
                "description": "One entry per robot",
                "items": _obj(
                    {
                        "id": {"type": "string", "description": "Robot id"},
                        "x": _num("x (m)"),
                        "y": _num("y (m)"),
                        "theta": _num("Heading (rad)"),
                        "v": _num("Linear speed (m/s)"),
                        "w": _num("Angular speed (rad/s)"),
                        "estimate": _XY("This robot's estimate of the target position"),
                        "velocity_estimate": _XY("This robot's estimate of the target velocity"),
                        "radius": _num("Distance to the target estimate (m)"),
                        "phi": _num("Phase angle around the target (rad)"),
                        "phi_dot": _num("Phase rate (rad/s)"),
                        "spacing_error": _num("Phase spacing error to the next neighbour (rad)"),
                    }
                ),
            },
            "edges": {
                "type": "array",
                "description": "Communication graph edges",
                "items": _obj(
                    {
                        "i": {"type": "string", "description": "Robot id"},
                        "j": {"type": "string", "description": "Robot id"},
                        "delta": _num("Desired phase spacing (rad)"),
                        "error": _num("Phase spacing error (rad)"),
                    }
                ),
            },
        }
    ),
}

# --------------------------------------------------------------------------------------------
# Synthetic simulation output (computed before timing; both writers consume the same data).


class Sim:
    def __init__(self, n: int, frames: int, seed: int = 1):
        rng = random.Random(seed)
        self.n, self.n_frames = n, frames
        self.ids = [f"r{i + 1}" for i in range(n)]
        delta = 2 * math.pi / n
        r0 = [R + rng.uniform(-2.0, 2.0) for _ in range(n)]
        perr = [rng.uniform(-0.5, 0.5) for _ in range(n)]
        eoff = [(rng.uniform(-3, 3), rng.uniform(-3, 3)) for _ in range(n)]
        pairs = [(i, (i + 1) % n) for i in range(n)] if n > 2 else [(0, 1)] if n == 2 else []
        omega = 0.8
        self.frames = []  # (t, target(x,y,vx,vy), robots[13-tuples], edges[4-tuples])
        for k in range(frames):
            t = k / LOG_RATE_HZ
            tx, ty = 5 * math.sin(0.4 * t - math.pi / 8), 3 - 0.7 * math.tanh(-0.3 * t)
            tvx, tvy = 2 * math.cos(0.4 * t - math.pi / 8), 0.21 / math.cosh(0.3 * t) ** 2
            dec, edec = math.exp(-0.5 * t), math.exp(-2.0 * t)
            robots = []
            for i in range(n):
                phi = i * delta + omega * t + perr[i] * dec
                phi_dot = omega - 0.5 * perr[i] * dec
                rad = R + (r0[i] - R) * dec
                c, s = math.cos(phi), math.sin(phi)
                vx = tvx - rad * s * phi_dot - 0.5 * (r0[i] - R) * dec * c
                vy = tvy + rad * c * phi_dot - 0.5 * (r0[i] - R) * dec * s
                ex, ey = tx + eoff[i][0] * edec, ty + eoff[i][1] * edec
                robots.append(
                    (
                        tx + rad * c,
                        ty + rad * s,
                        math.atan2(vy, vx),
                        math.hypot(vx, vy),
                        phi_dot + 0.01 * math.sin(3 * t + i),
                        ex,
                        ey,
                        tvx * (1 - edec),
                        tvy * (1 - edec),
                        rad,
                        math.remainder(phi, 2 * math.pi),
                        phi_dot,
                        (perr[(i + 1) % n] - perr[i]) * dec,
                    )
                )
            edges = [(self.ids[i], self.ids[j], delta, (perr[j] - perr[i]) * dec) for i, j in pairs]
            self.frames.append((t, (tx, ty, tvx, tvy), robots, edges))

    def metadata(self) -> dict[str, str]:
        return {
            "scenario": "bench-synthetic",
            "robots": str(self.n),
            "frames": str(self.n_frames),
            "log_rate_hz": str(LOG_RATE_HZ),
            "radius": repr(R),
            "time_base": "simulated time since start, ns",
        }

    def attachment_yaml(self) -> bytes:
        lines = ["name: bench-synthetic", "robots:"]
        lines += [f"  - {{id: {rid}, x: 0, y: 0, theta: 0}}" for rid in self.ids[:10]]
        lines += [
            "mission:",
            f"  radius: {R}",
            "simulation:",
            f"  duration: {self.n_frames / LOG_RATE_HZ}",
            f"  log_rate: {LOG_RATE_HZ}",
            "",
        ]
        return "\n".join(lines).encode()


def robot_colors(n: int) -> list[tuple[float, float, float]]:
    import colorsys

    return [colorsys.hsv_to_rgb((i / max(n, 1)) % 1.0, 0.8, 0.9) for i in range(n)]


def state_dict(fr, ids, ts: dict) -> dict:
    """escortctl.State as a plain dict (shared by A and B: the bytes are identical)."""
    t, (tx, ty, tvx, tvy), robots, edges = fr
    return {
        "timestamp": ts,
        "t": t,
        "target": {"x": tx, "y": ty, "vx": tvx, "vy": tvy},
        "robots": [
            {
                "id": rid,
                "x": x,
                "y": y,
                "theta": th,
                "v": v,
                "w": w,
                "estimate": {"x": ex, "y": ey},
                "velocity_estimate": {"x": vex, "y": vey},
                "radius": rad,
                "phi": phi,
                "phi_dot": pd,
                "spacing_error": se,
            }
            for rid, (x, y, th, v, w, ex, ey, vex, vey, rad, phi, pd, se) in zip(
                ids, robots, strict=True
            )
        ],
        "edges": [{"i": i, "j": j, "delta": d, "error": e} for i, j, d, e in edges],
    }


# Scene constants (both options use the same numbers)
ARROW = dict(shaft_length=0.35, shaft_diameter=0.06, head_length=0.15, head_diameter=0.15)
LABEL_Z, FONT_SIZE = 0.4, 14.0
TARGET_SIZE, ESTIMATE_SIZE = 0.3, 0.12
LINE_THICKNESS = 0.03
TARGET_RGB, CIRCLE_RGB = (0.9, 0.1, 0.1), (0.5, 0.5, 0.5)
CIRCLE_XY = [
    (R * math.cos(2 * math.pi * i / CIRCLE_POINTS), R * math.sin(2 * math.pi * i / CIRCLE_POINTS))
    for i in range(CIRCLE_POINTS)
]


# --------------------------------------------------------------------------------------------
# Option A: mcap + JSON


def _jq(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


J_IDQ = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
J_IDPOSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": J_IDQ}
J_ZERO_DUR = {"sec": 0, "nsec": 0}


def _jentity(ts, eid, **prims) -> dict:
    e = {
        "timestamp": ts,
        "frame_id": "world",
        "id": eid,
        "lifetime": J_ZERO_DUR,
        "frame_locked": False,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    e.update(prims)
    return e


def _jline(kind: int, pose, points, color) -> dict:
    return {
        "type": kind,
        "pose": pose,
        "thickness": LINE_THICKNESS,
        "scale_invariant": False,
        "points": points,
        "color": color,
        "colors": [],
        "indices": [],
    }


class JsonBuilder:
    """Builds /tf and /scene as dicts matching the official Foxglove JSON schemas."""

    def __init__(self, sim: Sim):
        self.ids = sim.ids
        self.colors = [{"r": r, "g": g, "b": b, "a": 1.0} for r, g, b in robot_colors(sim.n)]
        self.target_color = dict(zip("rgb", TARGET_RGB, strict=True), a=1.0)
        self.circle_color = dict(zip("rgb", CIRCLE_RGB, strict=True), a=1.0)
        self.circle_points = [{"x": x, "y": y, "z": 0.0} for x, y in CIRCLE_XY]
        self.trails = [deque(maxlen=TRAIL_MAX) for _ in sim.ids]
        self.child_frames = [f"robot_{rid}" for rid in sim.ids]

    def timestamp(self, t_ns: int) -> dict:
        return {"sec": t_ns // NS, "nsec": t_ns % NS}

    def tf(self, fr, ts) -> dict:
        _, (tx, ty, tvx, tvy), robots, _ = fr
        tfs = [
            {
                "timestamp": ts,
                "parent_frame_id": "world",
                "child_frame_id": "target",
                "translation": {"x": tx, "y": ty, "z": 0.0},
                "rotation": _jq(math.atan2(tvy, tvx)),
            }
        ]
        tfs += [
            {
                "timestamp": ts,
                "parent_frame_id": "world",
                "child_frame_id": cf,
                "translation": {"x": r[0], "y": r[1], "z": 0.0},
                "rotation": _jq(r[2]),
            }
            for cf, r in zip(self.child_frames, robots, strict=True)
        ]
        return {"transforms": tfs}

    def scene(self, fr, ts) -> dict:
        _, (tx, ty, _vx, _vy), robots, _ = fr
        tpos = {"x": tx, "y": ty, "z": 0.0}
        ents = [
            _jentity(
                ts,
                "target",
                spheres=[
                    {
                        "pose": {"position": tpos, "orientation": J_IDQ},
                        "size": {"x": TARGET_SIZE, "y": TARGET_SIZE, "z": TARGET_SIZE},
                        "color": self.target_color,
                    }
                ],
            ),
            _jentity(
                ts,
                "circle",
                lines=[
                    _jline(
                        1,
                        {"position": tpos, "orientation": J_IDQ},
                        self.circle_points,
                        self.circle_color,
                    )
                ],
            ),
        ]
        esize = {"x": ESTIMATE_SIZE, "y": ESTIMATE_SIZE, "z": ESTIMATE_SIZE}
        for rid, r, col, trail in zip(self.ids, robots, self.colors, self.trails, strict=True):
            x, y, th, ex, ey = r[0], r[1], r[2], r[5], r[6]
            trail.append({"x": x, "y": y, "z": 0.0})
            ents.append(
                _jentity(
                    ts,
                    f"robot/{rid}",
                    arrows=[
                        {
                            "pose": {
                                "position": {"x": x, "y": y, "z": 0.0},
                                "orientation": _jq(th),
                            },
                            **ARROW,
                            "color": col,
                        }
                    ],
                    texts=[
                        {
                            "pose": {
                                "position": {"x": x, "y": y, "z": LABEL_Z},
                                "orientation": J_IDQ,
                            },
                            "billboard": True,
                            "font_size": FONT_SIZE,
                            "scale_invariant": True,
                            "color": col,
                            "text": rid,
                        }
                    ],
                )
            )
            ents.append(
                _jentity(
                    ts,
                    f"estimate/{rid}",
                    spheres=[
                        {
                            "pose": {
                                "position": {"x": ex, "y": ey, "z": 0.0},
                                "orientation": J_IDQ,
                            },
                            "size": esize,
                            "color": col,
                        }
                    ],
                )
            )
            lines = [_jline(0, J_IDPOSE, list(trail), col)] if len(trail) >= 2 else []
            ents.append(_jentity(ts, f"trail/{rid}", lines=lines))
        return {"deletions": [], "entities": ents}


def write_a(path: Path, sim: Sim, fg_schemas: dict) -> dict:
    from mcap.writer import CompressionType, Writer

    pc = time.perf_counter
    t_build = t_ser = 0.0
    payload = 0
    b = JsonBuilder(sim)
    t_start = pc()
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start()
        sid_state = w.register_schema(
            "escortctl.State", "jsonschema", _dumps(STATE_SCHEMA).encode()
        )
        sid_tf = w.register_schema(
            "foxglove.FrameTransforms",
            "jsonschema",
            json.dumps(fg_schemas["FrameTransforms"]).encode(),
        )
        sid_scene = w.register_schema(
            "foxglove.SceneUpdate", "jsonschema", json.dumps(fg_schemas["SceneUpdate"]).encode()
        )
        ch_state = w.register_channel("/escort/state", "json", sid_state)
        ch_tf = w.register_channel("/tf", "json", sid_tf)
        ch_scene = w.register_channel("/scene", "json", sid_scene)
        w.add_metadata("escortctl", sim.metadata())
        w.add_attachment(
            create_time=0,
            log_time=0,
            name="scenario.yaml",
            media_type="application/yaml",
            data=sim.attachment_yaml(),
        )
        add = w.add_message
        ids = sim.ids
        for k, fr in enumerate(sim.frames):
            t0 = pc()
            t_ns = k * FRAME_NS
            ts = b.timestamp(t_ns)
            st, tf, sc = state_dict(fr, ids, ts), b.tf(fr, ts), b.scene(fr, ts)
            t1 = pc()
            d_st, d_tf, d_sc = _dumps(st).encode(), _dumps(tf).encode(), _dumps(sc).encode()
            t2 = pc()
            add(ch_state, log_time=t_ns, data=d_st, publish_time=t_ns, sequence=k + 1)
            add(ch_tf, log_time=t_ns, data=d_tf, publish_time=t_ns, sequence=k + 1)
            add(ch_scene, log_time=t_ns, data=d_sc, publish_time=t_ns, sequence=k + 1)
            t_build += t1 - t0
            t_ser += t2 - t1
            payload += len(d_st) + len(d_tf) + len(d_sc)
        w.finish()  # does not close f; the with block does
    total = pc() - t_start
    return {
        "total": total,
        "build": t_build,
        "serialise": t_ser,
        "write": total - t_build - t_ser,
        "payload": payload,
    }


# --------------------------------------------------------------------------------------------
# Option B: foxglove-sdk


class SdkBuilder:
    """Builds /tf and /scene as foxglove-sdk (protobuf) message objects."""

    def __init__(self, sim: Sim):
        from foxglove import messages as m

        self.m = m
        self.ids = sim.ids
        self.colors = [m.Color(r=r, g=g, b=b, a=1.0) for r, g, b in robot_colors(sim.n)]
        self.target_color = m.Color(r=TARGET_RGB[0], g=TARGET_RGB[1], b=TARGET_RGB[2], a=1.0)
        self.circle_color = m.Color(r=CIRCLE_RGB[0], g=CIRCLE_RGB[1], b=CIRCLE_RGB[2], a=1.0)
        self.circle_points = [m.Point3(x=x, y=y, z=0.0) for x, y in CIRCLE_XY]
        self.idq = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)  # NB: Quaternion() has w=0
        self.idpose = m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=self.idq)
        self.zero_dur = m.Duration(0, 0)
        self.tsize = m.Vector3(x=TARGET_SIZE, y=TARGET_SIZE, z=TARGET_SIZE)
        self.esize = m.Vector3(x=ESTIMATE_SIZE, y=ESTIMATE_SIZE, z=ESTIMATE_SIZE)
        self.trails = [deque(maxlen=TRAIL_MAX) for _ in sim.ids]
        self.child_frames = [f"robot_{rid}" for rid in sim.ids]

    def _q(self, yaw: float):
        return self.m.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def timestamp(self, t_ns: int):
        return self.m.Timestamp(t_ns // NS, t_ns % NS)  # never Timestamp.from_epoch_secs(float)

    def tf(self, fr, ts):
        m = self.m
        _, (tx, ty, tvx, tvy), robots, _ = fr
        ft, v3 = m.FrameTransform, m.Vector3
        tfs = [
            ft(
                timestamp=ts,
                parent_frame_id="world",
                child_frame_id="target",
                translation=v3(x=tx, y=ty, z=0.0),
                rotation=self._q(math.atan2(tvy, tvx)),
            )
        ]
        tfs += [
            ft(
                timestamp=ts,
                parent_frame_id="world",
                child_frame_id=cf,
                translation=v3(x=r[0], y=r[1], z=0.0),
                rotation=self._q(r[2]),
            )
            for cf, r in zip(self.child_frames, robots, strict=True)
        ]
        return m.FrameTransforms(transforms=tfs)

    def scene(self, fr, ts):
        m = self.m
        E, P, V3, P3 = m.SceneEntity, m.Pose, m.Vector3, m.Point3
        LINE_STRIP, LINE_LOOP = m.LinePrimitiveLineType.LineStrip, m.LinePrimitiveLineType.LineLoop
        _, (tx, ty, _vx, _vy), robots, _ = fr
        tpose = P(position=V3(x=tx, y=ty, z=0.0), orientation=self.idq)
        zd, idq = self.zero_dur, self.idq
        ents = [
            E(
                timestamp=ts,
                frame_id="world",
                id="target",
                lifetime=zd,
                frame_locked=False,
                spheres=[m.SpherePrimitive(pose=tpose, size=self.tsize, color=self.target_color)],
            ),
            E(
                timestamp=ts,
                frame_id="world",
                id="circle",
                lifetime=zd,
                frame_locked=False,
                lines=[
                    m.LinePrimitive(
                        type=LINE_LOOP,
                        pose=tpose,
                        thickness=LINE_THICKNESS,
                        scale_invariant=False,
                        points=self.circle_points,
                        color=self.circle_color,
                    )
                ],
            ),
        ]
        for rid, r, col, trail in zip(self.ids, robots, self.colors, self.trails, strict=True):
            x, y, th, ex, ey = r[0], r[1], r[2], r[5], r[6]
            trail.append(P3(x=x, y=y, z=0.0))
            ents.append(
                E(
                    timestamp=ts,
                    frame_id="world",
                    id=f"robot/{rid}",
                    lifetime=zd,
                    frame_locked=False,
                    arrows=[
                        m.ArrowPrimitive(
                            pose=P(position=V3(x=x, y=y, z=0.0), orientation=self._q(th)),
                            **ARROW,
                            color=col,
                        )
                    ],
                    texts=[
                        m.TextPrimitive(
                            pose=P(position=V3(x=x, y=y, z=LABEL_Z), orientation=idq),
                            billboard=True,
                            font_size=FONT_SIZE,
                            scale_invariant=True,
                            color=col,
                            text=rid,
                        )
                    ],
                )
            )
            ents.append(
                E(
                    timestamp=ts,
                    frame_id="world",
                    id=f"estimate/{rid}",
                    lifetime=zd,
                    frame_locked=False,
                    spheres=[
                        m.SpherePrimitive(
                            pose=P(position=V3(x=ex, y=ey, z=0.0), orientation=idq),
                            size=self.esize,
                            color=col,
                        )
                    ],
                )
            )
            lines = (
                [
                    m.LinePrimitive(
                        type=LINE_STRIP,
                        pose=self.idpose,
                        thickness=LINE_THICKNESS,
                        scale_invariant=False,
                        points=list(trail),
                        color=col,
                    )
                ]
                if len(trail) >= 2
                else []
            )
            ents.append(
                E(
                    timestamp=ts,
                    frame_id="world",
                    id=f"trail/{rid}",
                    lifetime=zd,
                    frame_locked=False,
                    lines=lines,
                )
            )
        return m.SceneUpdate(entities=ents)


def write_b(
    path: Path, sim: Sim, compression_threads: int | None = None, encode_only: bool = False
) -> dict:
    """encode_only=True: no file; time SdkBuilder + .encode() (protobuf serialisation alone)."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    pc = time.perf_counter
    t_build = t_ser = t_enc = 0.0
    payload = 0
    b = SdkBuilder(sim)
    ids = sim.ids
    if encode_only:
        for k, fr in enumerate(sim.frames):
            t0 = pc()
            t_ns = k * FRAME_NS
            ts = b.timestamp(t_ns)
            tf, sc = b.tf(fr, ts), b.scene(fr, ts)
            t1 = pc()
            payload += len(tf.encode()) + len(sc.encode())
            t_enc += pc() - t1
            t_build += t1 - t0
        return {"build": t_build, "encode": t_enc, "payload": payload}

    t_start = pc()
    ctx = foxglove.Context()  # own context: channels go to this file only, no global state
    opts = MCAPWriteOptions(
        compression=MCAPCompression.Zstd, compression_threads=compression_threads
    )
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx, writer_options=opts)
    try:
        ch_state = foxglove.Channel(
            "/escort/state",
            schema=foxglove.Schema(
                name="escortctl.State", encoding="jsonschema", data=_dumps(STATE_SCHEMA).encode()
            ),
            message_encoding="json",
            context=ctx,
        )
        ch_tf = FrameTransformsChannel("/tf", context=ctx)
        ch_scene = SceneUpdateChannel("/scene", context=ctx)
        writer.write_metadata("escortctl", sim.metadata())
        writer.attach(
            log_time=0,
            create_time=0,
            name="scenario.yaml",
            media_type="application/yaml",
            data=sim.attachment_yaml(),
        )
        for k, fr in enumerate(sim.frames):
            t0 = pc()
            t_ns = k * FRAME_NS
            ts = b.timestamp(t_ns)
            st = state_dict(fr, ids, {"sec": t_ns // NS, "nsec": t_ns % NS})
            tf, sc = b.tf(fr, ts), b.scene(fr, ts)
            t1 = pc()
            d_st = _dumps(st).encode()  # bytes: Channel.log(dict) would use json.dumps (NaN ok)
            t2 = pc()
            ch_state.log(d_st, log_time=t_ns)  # publish_time = log_time, sequence = 1, 2, ...
            ch_tf.log(tf, log_time=t_ns)
            ch_scene.log(sc, log_time=t_ns)
            t_build += t1 - t0
            t_ser += t2 - t1
            payload += len(d_st)
    finally:
        writer.close()  # writes the summary/index; `with foxglove.open_mcap(...)` does the same
    total = pc() - t_start
    for ch in (ch_state, ch_tf, ch_scene):
        ch.close()
    return {
        "total": total,
        "build": t_build,
        "serialise": t_ser,
        "write": total - t_build - t_ser,
        "payload": None,
    }


# --------------------------------------------------------------------------------------------
# Official Foxglove JSON Schemas from npm @foxglove/schemas (dist/jsonschema/index.js)


def find_foxglove_schemas_pkg(workdir: Path) -> Path:
    pkg = VERIFIER_NODE_MODULES / "@foxglove" / "schemas"
    if (pkg / "package.json").exists():
        return pkg
    pkg = workdir / "npm-foxglove-schemas" / "package"
    if not (pkg / "package.json").exists():
        dest = pkg.parent
        dest.mkdir(parents=True, exist_ok=True)
        out = subprocess.run(
            ["npm", "pack", f"@foxglove/schemas@{FOXGLOVE_SCHEMAS_VERSION}", "--silent"],
            cwd=dest,
            check=True,
            capture_output=True,
            text=True,
        )
        with tarfile.open(dest / out.stdout.strip().splitlines()[-1]) as tf:
            tf.extractall(dest, filter="data")
    return pkg


def load_foxglove_schemas(pkg: Path, names=("FrameTransforms", "SceneUpdate")) -> dict:
    js = (
        "const s=require(process.argv[1]);const o={};"
        "for(const n of process.argv.slice(2))o[n]=s[n];process.stdout.write(JSON.stringify(o))"
    )
    out = subprocess.run(
        ["node", "-e", js, str(pkg / "jsonschema.js"), *names],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    schemas = json.loads(out)
    for n in names:
        assert schemas[n]["title"] == f"foxglove.{n}", n
    return schemas


# --------------------------------------------------------------------------------------------
# Checks


def verify(path: Path) -> dict:
    p = subprocess.run(
        [str(VERIFIER), str(path), "--json", "--ts-tolerance-ns", "0"],
        capture_output=True,
        text=True,
    )
    try:
        rep = json.loads(p.stdout)
    except json.JSONDecodeError:
        return {"ok": False, "summary": f"rc={p.returncode} {p.stderr.strip()[:300]}"}
    errs, warns = rep.get("errorCount", -1), rep.get("warningCount", -1)
    maxdiff = max(
        (int(c.get("timestampMaxAbsDiffNs", "0")) for c in rep.get("channels", [])), default=0
    )
    checked = sum(c.get("timestampsChecked", 0) for c in rep.get("channels", []))
    msgs = [
        f"{x.get('code')}: {x.get('message')}"
        for x in rep.get("errors", []) + rep.get("warnings", [])
    ]
    for c in rep.get("channels", []):
        msgs += [
            f"{c['topic']} {x.get('code')}: {x.get('message')}"
            for x in c.get("problems", [])
            if x.get("severity") in ("error", "warning")
        ]
    ok = p.returncode == 0 and errs == 0 and warns == 0 and maxdiff == 0
    return {
        "ok": ok,
        "summary": f"rc={p.returncode} errors={errs} warnings={warns} "
        f"timestamps checked={checked} max|ts-log_time|={maxdiff} ns",
        "problems": msgs[:10],
        "validated": {c["topic"]: c.get("validatedAgainst") for c in rep.get("channels", [])},
    }


def python_read_back(path: Path, sim: Sim) -> dict:
    from mcap.reader import make_reader

    n, last = 0, None
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(topics=["/escort/state"]):
            d = json.loads(msg.data)
            assert schema.name == "escortctl.State" and channel.message_encoding == "json"
            assert msg.log_time == msg.publish_time == n * FRAME_NS
            assert d["timestamp"] == {"sec": msg.log_time // NS, "nsec": msg.log_time % NS}
            assert len(d["robots"]) == sim.n
            n, last = n + 1, d
        summ = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = [(a.name, a.media_type, len(a.data)) for a in reader.iter_attachments()]
    ok = (
        n == sim.n_frames
        and last["t"] == sim.frames[-1][0]
        and meta.get("escortctl") == sim.metadata()
        and atts
        and atts[0][1] == "application/yaml"
    )
    unc = sum(ci.uncompressed_size for ci in summ.chunk_indexes)
    return {
        "ok": ok,
        "states": n,
        "uncompressed": unc,
        "summary": f"{n} /escort/state msgs, metadata={'escortctl' in meta}, attachments={atts}",
    }


COMPARE_MJS = r"""
// Decode two MCAP files and check they carry the same messages (json vs protobuf).
import { createRequire } from "node:module";
import { open } from "node:fs/promises";
const require = createRequire(process.env.NODE_MODULES_DIR + "/");
const { McapIndexedReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const protobuf = require("protobufjs");
const desc = require("protobufjs/ext/descriptor");
const handlers = await loadDecompressHandlers();
const opts = { defaults: true, longs: Number, enums: Number, bytes: String, arrays: true };
function pbDecoder(schema) {
  const set = desc.FileDescriptorSet.decode(schema.data);
  for (const f of set.file) if (f.package === "google.protobuf")
    for (const m of f.messageType ?? []) for (const fl of m.field ?? []) {
      if (fl.name === "seconds") fl.name = "sec"; else if (fl.name === "nanos") fl.name = "nsec"; }
  const root = protobuf.Root.fromDescriptor(set); root.resolveAll();
  const type = root.lookupType(schema.name);
  const fill = (t, o) => { for (const fd of t.fieldsArray) { const rt = fd.resolvedType;
      if (!(rt instanceof protobuf.Type)) continue; const v = o[fd.name];
      if (fd.repeated) o[fd.name] = (v ?? []).map((x) => fill(rt, x));
      else if (v == null) o[fd.name] = fill(rt, rt.toObject(rt.create({}), opts)); else fill(rt, v); }
    return o; };
  return (b) => fill(type, type.toObject(type.decode(b), opts));
}
async function openReader(file) {
  const fh = await open(file, "r");
  const r = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(fh), decompressHandlers: handlers });
  const dec = new Map();
  for (const [id, ch] of r.channelsById) { const s = r.schemasById.get(ch.schemaId);
    dec.set(id, { topic: ch.topic, decode: ch.messageEncoding === "json"
      ? (b) => JSON.parse(Buffer.from(b).toString("utf8")) : pbDecoder(s) }); }
  return { r, dec, fh };
}
function diff(a, b, path) {
  if (typeof a === "number" && typeof b === "number") return a === b ? null : `${path}: ${a} != ${b}`;
  if (Array.isArray(a) || Array.isArray(b)) {
    if (!Array.isArray(a) || !Array.isArray(b) || a.length !== b.length) return `${path}: array length ${a?.length} != ${b?.length}`;
    for (let i = 0; i < a.length; i++) { const d = diff(a[i], b[i], `${path}[${i}]`); if (d) return d; }
    return null; }
  if (a && b && typeof a === "object" && typeof b === "object") {
    const ka = Object.keys(a).sort(), kb = Object.keys(b).sort();
    if (ka.join() !== kb.join()) return `${path}: keys {${ka}} != {${kb}}`;
    for (const k of ka) { const d = diff(a[k], b[k], `${path}.${k}`); if (d) return d; }
    return null; }
  return a === b ? null : `${path}: ${JSON.stringify(a)} != ${JSON.stringify(b)}`;
}
const [A, B] = await Promise.all(process.argv.slice(2, 4).map(openReader));
const ia = A.r.readMessages()[Symbol.asyncIterator](), ib = B.r.readMessages()[Symbol.asyncIterator]();
let n = 0, first = null; const counts = {};
for (;;) {
  const [x, y] = await Promise.all([ia.next(), ib.next()]);
  if (x.done || y.done) { if (x.done !== y.done) first ??= `message count differs after ${n}`; break; }
  const ma = x.value, mb = y.value, ca = A.dec.get(ma.channelId), cb = B.dec.get(mb.channelId);
  n++; counts[ca.topic] = (counts[ca.topic] ?? 0) + 1;
  if (first) continue;
  if (ca.topic !== cb.topic || ma.logTime !== mb.logTime || ma.publishTime !== mb.publishTime || ma.sequence !== mb.sequence)
    { first = `msg ${n}: header ${ca.topic}@${ma.logTime}/${ma.publishTime}#${ma.sequence} vs ${cb.topic}@${mb.logTime}/${mb.publishTime}#${mb.sequence}`; continue; }
  const d = diff(ca.decode(ma.data), cb.decode(mb.data), ca.topic);
  if (d) first = `msg ${n}: ${d}`;
}
const meta = async (R) => JSON.stringify((await (async () => { const o = []; for await (const m of R.r.readMetadata()) o.push([m.name, [...m.metadata.entries()].sort()]); return o; })()));
const atts = async (R) => { const o = []; for await (const a of R.r.readAttachments()) o.push([a.name, a.mediaType, a.logTime.toString(), a.createTime.toString(), Buffer.from(a.data).toString("base64")]); return JSON.stringify(o); };
if (!first && (await meta(A)) !== (await meta(B))) first = "metadata differs";
if (!first && (await atts(A)) !== (await atts(B))) first = "attachments differ";
await A.fh.close(); await B.fh.close();
console.log(JSON.stringify({ identical: !first, messages: n, counts, first }));
"""  # noqa: E501


def compare_files(a: Path, b: Path, workdir: Path) -> dict:
    if not (VERIFIER_NODE_MODULES / "@mcap" / "core").exists():
        return {"identical": None, "first": "verifier node_modules not installed"}
    script = workdir / "compare.mjs"
    script.write_text(COMPARE_MJS)
    p = subprocess.run(
        ["node", str(script), str(a), str(b)],
        capture_output=True,
        text=True,
        env={**os.environ, "NODE_MODULES_DIR": str(VERIFIER_NODE_MODULES)},
    )
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return {"identical": False, "first": f"compare failed: {p.stderr.strip()[-500:]}"}


# --------------------------------------------------------------------------------------------


def parse_case(s: str) -> tuple[int, int]:
    n, f = s.lower().split("x")
    return int(n), int(f)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="3x1000,1000x200", help="NxF list (robots x frames)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("/tmp/escortctl-bench"))
    ap.add_argument("--options", default="A,B,B1", help="subset of A,B,B1")
    ap.add_argument("--no-verify", action="store_true", help="skip mcap-verify and the A/B compare")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    options = [o.strip() for o in args.options.split(",") if o.strip()]

    from importlib.metadata import version

    import foxglove  # noqa: F401  (fail early if the SDK is missing)

    if not args.no_verify and not (VERIFIER_NODE_MODULES / "@mcap" / "core").exists():
        # first use: let the verifier install itself (npm ci into ~/.cache/mcap-verify)
        from mcap.writer import Writer

        probe = args.out / "probe.mcap"
        with open(probe, "wb") as f:
            w = Writer(f)
            w.start()
            w.finish()
        subprocess.run([str(VERIFIER), str(probe)], capture_output=True)
    pkg = find_foxglove_schemas_pkg(args.out)
    fg = load_foxglove_schemas(pkg)
    pkg_ver = json.loads((pkg / "package.json").read_text())["version"]
    print(
        f"python {sys.version.split()[0]}, mcap {version('mcap')}, foxglove-sdk "
        f"{version('foxglove-sdk')}, zstandard {version('zstandard')}, cpus {os.cpu_count()}"
    )
    print(
        f"Foxglove JSON schemas: @foxglove/schemas@{pkg_ver} {pkg / 'jsonschema.js'} -> "
        f"dist/jsonschema/index.js exports FrameTransforms, SceneUpdate"
    )

    rows, checks = [], []
    for case in args.cases.split(","):
        n, frames = parse_case(case)
        t0 = time.perf_counter()
        sim = Sim(n, frames)
        print(
            f"\n== N={n} robots, F={frames} frames (sim data {time.perf_counter() - t0:.2f} s, "
            f"not timed)",
            flush=True,
        )
        paths = {o: args.out / f"{o}_n{n}_f{frames}.mcap" for o in options}
        results = {o: [] for o in options}
        for rep in range(args.repeats):
            for o in options:  # interleaved so drift affects all options alike
                gc.collect()
                c0 = time.process_time()
                if o == "A":
                    r = write_a(paths[o], sim, fg)
                else:
                    r = write_b(paths[o], sim, compression_threads=0 if o == "B1" else None)
                r["cpu"] = time.process_time() - c0
                results[o].append(r)
                print(f"  rep {rep + 1} {o}: {r['total']:.3f} s", flush=True)
        enc = write_b(None, sim, encode_only=True) if any(o != "A" for o in options) else None
        for o in options:
            rs = results[o]
            med = sorted(rs, key=lambda r: r["total"])[len(rs) // 2]
            rb = python_read_back(paths[o], sim)
            row = {
                "case": f"{n}x{frames}",
                "opt": o,
                "total": med["total"],
                "all": [r["total"] for r in rs],
                "cpu": med["cpu"],
                "size": paths[o].stat().st_size,
                "unc": rb["uncompressed"],
                "build": med["build"],
                "ser": med["serialise"],
                "write": med["write"],
                "reader": rb["ok"],
                "reader_summary": rb["summary"],
            }
            if o != "A" and enc:
                row["pb_encode"] = enc["encode"]
                row["pb_build_only"] = enc["build"]
            if not args.no_verify:
                t1 = time.perf_counter()
                v = verify(paths[o])
                row["verify"], row["verify_s"] = v, time.perf_counter() - t1
            rows.append(row)
        if not args.no_verify and "A" in options and "B" in options:
            cmp = compare_files(paths["A"], paths["B"], args.out)
            checks.append((f"{n}x{frames}", cmp))
        del sim
        gc.collect()

    # ---- report
    print(
        f"\nWrite benchmark (median of {args.repeats}; times in s; build = Python objects, "
        "serialise = json.dumps, write = writer incl. protobuf encode (B) + zstd + finish/close)"
    )
    hdr = (
        f"{'case NxF':>9} {'opt':>3} {'wall':>8} {'cpu':>8} {'build':>8} {'serial.':>8} "
        f"{'write':>8} {'file MB':>8} {'raw MB':>8} {'verify':>7} {'reader':>6}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        v = r.get("verify")
        vs = "-" if v is None else ("PASS" if v["ok"] else "FAIL")
        print(
            f"{r['case']:>9} {r['opt']:>3} {r['total']:8.3f} {r['cpu']:8.3f} {r['build']:8.3f} "
            f"{r['ser']:8.3f} {r['write']:8.3f} {r['size'] / 1e6:8.2f} {r['unc'] / 1e6:8.1f} "
            f"{vs:>7} {'ok' if r['reader'] else 'FAIL':>6}"
        )
    print(
        "\nB/B1 protobuf cost alone (separate pass, no file): build SDK objects for /tf+/scene "
        "vs .encode() them"
    )
    for case in dict.fromkeys(r["case"] for r in rows):
        r = next((r for r in rows if r["case"] == case and "pb_encode" in r), None)
        if r:
            print(f"  {case:>9}: build {r['pb_build_only']:.3f} s, encode {r['pb_encode']:.3f} s")
    print("\nSpeed-up of B over A (wall):")
    for case in dict.fromkeys(r["case"] for r in rows):
        by = {r["opt"]: r for r in rows if r["case"] == case}
        if "A" in by:
            s = ", ".join(f"{o} {by['A']['total'] / by[o]['total']:.2f}x" for o in by if o != "A")
            print(
                f"  {case}: {s}   (all runs: "
                + "; ".join(f"{o} " + "/".join(f"{x:.2f}" for x in by[o]["all"]) for o in by)
                + ")"
            )
    if not args.no_verify:
        print("\nmcap-verify (--ts-tolerance-ns 0) and mcap Python reader:")
        for r in rows:
            v = r["verify"]
            print(
                f"  {r['case']:>9} {r['opt']:>3}: {'PASS' if v['ok'] else 'FAIL'} {v['summary']} "
                f"[{r['verify_s']:.0f} s]; reader: {r['reader_summary']}"
            )
            for p in v.get("problems", []):
                print(f"      {p}")
        print("\nSame content (A vs B decoded message by message, + metadata + attachment):")
        for case, c in checks:
            print(
                f"  {case}: identical={c.get('identical')} messages={c.get('messages')} "
                f"{c.get('counts', '')} {c.get('first') or ''}"
            )
    ok = all(r["reader"] and (args.no_verify or r["verify"]["ok"]) for r in rows) and all(
        c.get("identical") for _, c in checks
    )
    print(f"\nfiles in {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
