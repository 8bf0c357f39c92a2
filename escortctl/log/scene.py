"""What Foxglove's 3D panel draws of a run: the frames on ``/tf`` (``foxglove.FrameTransforms``),
the entities on ``/scene`` (``foxglove.SceneUpdate``) and, for large teams, the point cloud on
``/robots`` (``foxglove.PointCloud``, a foxglove-sdk message).

The frame tree is ``world -> target_fixed -> {target, robot/<id>}``: ``target_fixed`` follows
the target without turning (a view on it keeps a moving target in the middle, north up),
``target`` turns with the target's heading, and each robot's frame hangs under
``target_fixed``, so that a viewer's frame-tree lines are one line from the origin to the
target and short spokes from the target to the robots, not a line from the origin to every
robot.

Each robot is an arrow with its id (placed below the robot, clear of the frame label
``robot/<id>`` a viewer draws at the robot's origin), its body's outline, its estimate of the
target and a trail; a failed robot is grey, its trail stops, its estimate is hidden and a
label gives the time it failed. Lines are scale invariant (pixels), so they read at any zoom.

``/tf`` and ``/scene`` are encoded here, in protobuf (:mod:`escortctl.log.wire`), not built
as the SDK's message objects: a frame of case 4 is 14 entities, about 60 objects, which took
55-65 us to build and 10-15 us to encode on the AMD machine, 0.07 s of case 4's 1,001
frames. Here what does not change from frame to frame (ids, colours, sizes, the circle's
and the outlines' points, a trail between its new points) is encoded once, and a frame
packs its poses into it. The bytes are the SDK's for the same message, field for field and
byte for byte (``tests/test_scene_encoding.py`` compares every message of several runs
with the SDK's encoding of the objects it built before).
"""

from __future__ import annotations

import math
import struct
from collections import deque
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from escortctl.log import format as logformat
from escortctl.log import palette
from escortctl.log.wire import double, message, string, timestamp, unsigned

if TYPE_CHECKING:
    from escortctl.engine import Event, Frame
    from escortctl.problem import Problem

#: Each robot's trail spans about this long, in at most TRAIL_POINTS points (one every few
#: frames at high log rates) and at least TRAIL_FEWEST (longer than TRAIL_SECONDS, then, at
#: log rates below 5 Hz). Its points are most of a frame's bytes and of its encoding time.
TRAIL_SECONDS, TRAIL_POINTS, TRAIL_FEWEST = 4.0, 100, 20


def trail_points(log_rate: float) -> tuple[int, int]:
    """A trail point every how many frames, and how many points a trail holds, at
    ``log_rate`` Hz: as many as span about :data:`TRAIL_SECONDS` of motion."""
    # (ceil: rounded down, the 100 points would span less than TRAIL_SECONDS)
    every = max(1, math.ceil(TRAIL_SECONDS * log_rate / TRAIL_POINTS - 1e-9))
    points = round(TRAIL_SECONDS * log_rate / every)
    return every, min(TRAIL_POINTS, max(TRAIL_FEWEST, points))
CIRCLE_POINTS = 72
#: Line widths in pixels (scale invariant): trails, the desired circle, body outlines, rings.
TRAIL_PX, CIRCLE_PX, BODY_PX, RING_PX = 2.0, 2.5, 1.5, 3.0
#: The robot's id is drawn this far below the robot, as a fraction of R.
LABEL_BELOW = 0.22
FAILED = (0.6, 0.6, 0.6)


#: LinePrimitive.type (foxglove's enum): a strip, and a loop (closed).
LINE_STRIP, LINE_LOOP = 0, 1

# Two doubles with their keys: a Vector3 or Point3 with x and y not 0 and z = 0, or a
# Quaternion about z with z and w not 0.
_TWO = struct.Struct("<BdBd")
_IDENTITY = double(4, 1.0)  # (Quaternion x = y = z = 0, w = 1)
# A Pose at (x, y, 0) with x and y not 0, turned about z (z and w not 0), or not turned:
# position (field 1, 18 bytes), orientation (field 2, 18 or 9 bytes), in one pack.
_POSE_TURNED = struct.Struct("<BBBdBdBBBdBd")
_POSE_UPRIGHT = struct.Struct("<BBBdBdBBBd")
_POSE_UPRIGHT_RAISED = struct.Struct("<BBBdBdBdBBBd")  # (and z not 0: a label)


def _xyz(x: float, y: float, z: float = 0.0) -> bytes:
    """The body of a ``Vector3`` or ``Point3``."""
    if x != 0.0 and y != 0.0 and z == 0.0:
        return _TWO.pack(0x09, x, 0x11, y)
    return double(1, x) + double(2, y) + double(3, z)


def _yaw(yaw: float) -> bytes:
    """The body of the ``Quaternion`` of a turn by ``yaw`` about z."""
    z, w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    if z != 0.0 and w != 0.0:
        return _TWO.pack(0x19, z, 0x21, w)
    return double(3, z) + double(4, w)


def _pose(x: float, y: float, z: float = 0.0, yaw: float | None = None) -> bytes:
    """The body of a ``Pose``: at (x, y, z), turned by ``yaw`` (None: not turned)."""
    if x != 0.0 and y != 0.0 and z != 0.0 and yaw is None:
        return _POSE_UPRIGHT_RAISED.pack(0x0A, 27, 0x09, x, 0x11, y, 0x19, z, 0x12, 9, 0x21, 1.0)
    if x != 0.0 and y != 0.0 and z == 0.0:
        if yaw is None:
            return _POSE_UPRIGHT.pack(0x0A, 18, 0x09, x, 0x11, y, 0x12, 9, 0x21, 1.0)
        qz, qw = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
        if qz != 0.0 and qw != 0.0:
            return _POSE_TURNED.pack(0x0A, 18, 0x09, x, 0x11, y, 0x12, 18, 0x19, qz, 0x21, qw)
    return message(1, _xyz(x, y, z)) + message(2, _IDENTITY if yaw is None else _yaw(yaw))


def _color(rgb: tuple[float, float, float], alpha: float = 1.0) -> bytes:
    """The body of a ``Color``."""
    return double(1, rgb[0]) + double(2, rgb[1]) + double(3, rgb[2]) + double(4, alpha)


def _line(kind: int, pose: bytes, points: bytes, color: bytes, px: float) -> bytes:
    """The body of a scale-invariant ``LinePrimitive``; ``points`` are its ``points`` fields."""
    return (unsigned(1, kind) + message(2, pose) + double(3, px) + unsigned(4, True) + points
            + message(6, color))


def _points(points: list[tuple[float, float]]) -> bytes:
    """``LinePrimitive.points`` (field 5) of ``points`` at z = 0."""
    return b"".join([message(5, _xyz(x, y)) for x, y in points])


def _text_after_pose(text: str, color: bytes, size: float) -> bytes:
    """The fields of a billboard, scale-invariant ``TextPrimitive`` after its pose."""
    return (unsigned(2, True) + double(3, size) + unsigned(4, True) + message(5, color)
            + string(6, text))


_LOOP = unsigned(1, LINE_LOOP)  # (LinePrimitive.type)


class Looks(NamedTuple):
    """How a robot is drawn (alive, or failed): the fields after the pose of its arrow, its
    label, its body's outline (None for a point) and its estimate, in its ``color``."""

    color: bytes
    arrow: bytes
    label: bytes
    body: bytes | None
    estimate: bytes


class Scene:
    """Builds each frame's ``/tf``, ``/scene`` and ``/robots`` messages for one run."""

    def __init__(self, messages: Any, problem: Problem, large: bool) -> None:
        """``messages``: foxglove-sdk's message classes (``foxglove.messages``), for the point
        cloud."""
        self.m = messages
        self.problem, self.large = problem, large
        self.ids = list(problem.ids)
        rgb = [palette.robot_color(k) for k in range(problem.n)]
        self.colors = [] if large else [_color(c) for c in rgb]
        self.grey = _color(FAILED)
        self.cloud_colors = np.round(255 * np.array([(*c, 1.0) for c in rgb])).astype(np.uint8)
        self.collision_color = _color(palette.COLLISION)
        angles = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)
        radius = problem.gains.radius
        size = 0.12 * radius
        # The target's sphere after its pose, and the circle's line after its pose.
        self.target_tail = message(2, _xyz(size, size, size)) + message(
            3, _color(palette.TARGET))
        circle = _points([(radius * math.cos(a), radius * math.sin(a)) for a in angles])
        self.circle_tail = (double(3, CIRCLE_PX) + unsigned(4, True) + circle
                            + message(6, _color(palette.CIRCLE)))
        self.estimate_size = message(2, _xyz(0.4 * size, 0.4 * size, 0.4 * size))
        self.origin = _pose(0.0, 0.0)
        self.trail_every, self.trail_points = trail_points(1.0 / (problem.dt * problem.log_every))
        # Each trail's points, as LinePrimitive.points fields.
        self.trails: list[deque[bytes]] = [deque(maxlen=self.trail_points)
                                           for _ in ([] if large else self.ids)]
        # Each trail's entity primitives as last built, with the colour it was built in (None:
        # to build).
        self.trail_lines: list[tuple[bytes, bytes] | None] = [None] * len(self.trails)
        self.frames = 0
        # The collision markers so far, (head, primitives): every /scene message resends them,
        # since after a seek Foxglove restores only the latest message of a topic.
        self.collisions: list[tuple[bytes, bytes]] = []
        self.body = problem.body_radius
        # Each body's outline's points, about the robot's centre (none for points).
        self.outlines = [_points([(r * math.cos(a), r * math.sin(a)) for a in angles])
                         if r > 0 else None for r in self.body.tolist()]
        # Robot index -> the time it fails (the scenario's step, exact).
        self.failed_at = {k: step * problem.dt for k, step in problem.imperfections.failures}
        head = self._head
        self.target_head, self.circle_head = head("target"), head("circle")
        self.robot_heads = [(head(f"robot/{rid}"), head(f"body/{rid}"), head(f"estimate/{rid}"),
                             head(f"trail/{rid}")) for rid in ([] if large else self.ids)]
        arrow = 0.15 * radius
        # An arrow's sizes (the fields between its pose and its colour); how each robot is
        # drawn, alive and failed, as it is first needed (_looks).
        self.arrow_after_pose = (double(2, arrow) + double(3, 0.25 * arrow)
                                 + double(4, 0.5 * arrow) + double(5, 0.5 * arrow))
        self.looks: dict[tuple[int, bool], Looks] = {}
        # /tf: each link's fields after its timestamp (parent and child frames).
        fixed = logformat.TARGET_FIXED_FRAME
        self.world_link = string(2, logformat.WORLD_FRAME) + string(3, fixed)
        self.target_link = string(2, fixed) + string(3, logformat.TARGET_FRAME)
        self.robot_links = [string(2, fixed) + string(3, logformat.robot_frame(rid))
                            for rid in ([] if large else self.ids)]

    @staticmethod
    def _head(entity_id: str) -> bytes:
        """An entity's fields after its timestamp: its frame, its id and its lifetime (0: for
        ever)."""
        return string(2, logformat.WORLD_FRAME) + string(3, entity_id) + message(4, b"")

    @staticmethod
    def stamp(seconds: int, nanos: int) -> bytes:
        """A frame's timestamp, as the field that begins each of its entities and links."""
        return message(1, timestamp(seconds, nanos))

    # ------------------------------------------------------------------------------ /tf

    def transforms(self, frame: Frame, pose: np.ndarray, stamp: bytes) -> bytes:
        """``/tf`` (a ``FrameTransforms``): ``world -> target_fixed`` (translation only),
        ``target_fixed -> target`` (the target's heading) and ``target_fixed -> robot/<id>``
        (the robot's offset from the target and its heading). ``stamp``: :meth:`stamp`."""
        tx, ty = frame.target.tolist()
        vx, vy = frame.target_velocity.tolist()
        heading = math.atan2(vy, vx) if (vx or vy) else 0.0
        links = [stamp + self.world_link + message(4, _xyz(tx, ty)) + message(5, _yaw(0.0)),
                 stamp + self.target_link + message(4, b"") + message(5, _yaw(heading))]
        if not self.large:
            links += [stamp + link + message(4, _xyz(x - tx, y - ty)) + message(5, _yaw(th))
                      for link, (x, y, th) in zip(self.robot_links, pose.tolist(), strict=True)]
        return b"".join([message(1, link) for link in links])

    # ------------------------------------------------------------------------------ /scene

    def _looks(self, k: int, alive: bool) -> Looks:
        """How robot ``k`` is drawn, alive or failed (grey, its label saying when)."""
        looks = self.looks.get((k, alive))
        if looks is None:
            rid = self.ids[k]
            color = self.colors[k] if alive else self.grey
            text = rid if alive else f"{rid} failed at t = {self.failed_at[k]:.2f} s"
            outline = self.outlines[k]
            looks = self.looks[k, alive] = Looks(
                color, self.arrow_after_pose + message(6, color),
                _text_after_pose(text, color, 14.0),
                None if outline is None else (double(3, BODY_PX) + unsigned(4, True) + outline
                                              + message(6, color)),
                self.estimate_size + message(3, color))
        return looks

    def update(self, frame: Frame, pose: np.ndarray, stamp: bytes) -> bytes:
        """The ``/scene`` message (a ``SceneUpdate``) of one frame: the target, the desired
        circle, the lasting collision markers and, below
        :data:`~escortctl.log.format.LARGE_TEAM` robots, each robot's arrow and label, body,
        estimate and trail. ``stamp``: :meth:`stamp`."""
        tx, ty = frame.target.tolist()
        at_target = _pose(tx, ty)
        entities = [
            stamp + self.target_head + message(9, message(1, at_target) + self.target_tail),
            stamp + self.circle_head + message(11, _LOOP + message(2, at_target)
                                               + self.circle_tail),
        ]
        entities += [stamp + head + primitives for head, primitives in self.collisions]
        self.frames += 1
        if not self.large:
            self._robots(frame, pose, stamp, entities)
        return b"".join([message(2, entity) for entity in entities])

    def _robots(self, frame: Frame, pose: np.ndarray, stamp: bytes,
                entities: list[bytes]) -> None:
        """Append each robot's entities (arrow and label, body, estimate, trail) to
        ``entities``."""
        add_trail_point = (self.frames - 1) % self.trail_every == 0
        below = LABEL_BELOW * self.problem.gains.radius
        estimates = frame.estimate[0].tolist()
        active = (frame.active if frame.active is not None
                  else np.ones(len(self.ids), bool)).tolist()
        for k, (x, y, th) in enumerate(pose.tolist()):
            alive = active[k]
            if not alive:
                self.failed_at.setdefault(k, frame.t)  # (a failure the scenario did not list)
            looks = self._looks(k, alive)
            color = looks.color
            robot_head, body_head, estimate_head, trail_head = self.robot_heads[k]
            trail = self.trails[k]
            if add_trail_point and alive:  # a failed robot's trail stops where it failed
                trail.append(message(5, _xyz(x, y)))
                self.trail_lines[k] = None
            entities.append(
                stamp + robot_head + message(7, message(1, _pose(x, y, yaw=th)) + looks.arrow)
                + message(13, message(1, _pose(x, y - below, 0.4)) + looks.label))
            if looks.body is not None:  # the body, so that a collision shows as discs touching
                entities.append(stamp + body_head + message(11, _LOOP + message(
                    2, _pose(x, y)) + looks.body))
            ex, ey = estimates[k]
            entities.append(stamp + estimate_head + (
                message(9, message(1, _pose(ex, ey)) + looks.estimate) if alive else b""))
            # A trail changes only when it gains a point (every trail_every frames) or greys:
            # its line is built then, and reused (its points are most of a frame's bytes).
            line = self.trail_lines[k]
            if line is None or line[0] is not color:
                line = self.trail_lines[k] = (color, message(11, _line(
                    LINE_STRIP, self.origin, b"".join(trail), color, TRAIL_PX))
                    if len(trail) >= 2 else b"")
            entities.append(stamp + trail_head + line[1])

    def collision(self, event: Event) -> None:
        """Add a lasting marker where a pair came into contact: a red ring around the midpoint
        of their centres, and the pair and time as its label."""
        assert event.pair is not None and event.where is not None
        i, j = event.pair
        x, y = event.where
        size = max(float(self.body[i] + self.body[j]), 0.02 * self.problem.gains.radius)
        ring = _points([(size * math.cos(a), size * math.sin(a))
                        for a in np.linspace(0.0, 2 * math.pi, 32, endpoint=False).tolist()])
        label = f"collision {self.ids[i]}-{self.ids[j]} t={event.t:.3f}s"
        self.collisions.append((self._head(f"collision/{len(self.collisions) + 1}"), (
            message(11, _line(LINE_LOOP, _pose(x, y), ring, self.collision_color, RING_PX))
            + message(13, message(1, _pose(x, y - size, 0.4))
                      + _text_after_pose(label, self.collision_color, 12.0)))))

    # ------------------------------------------------------------------------------ /robots

    def cloud(self, pose: np.ndarray, timestamp: Any) -> Any:
        """Every robot as one point of its colour: x, y, z float32, r, g, b, a uint8 and the
        robot's index (in ``/escort/state.robots``, scenario order) as a uint32, so that a
        point a viewer picks names its robot."""
        m = self.m
        n = pose.shape[0]
        packed = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                    ("rgba", "u1", (4,)), ("index", "<u4")])
        packed["x"], packed["y"] = pose[:, 0], pose[:, 1]
        packed["rgba"] = self.cloud_colors
        packed["index"] = np.arange(n, dtype=np.uint32)
        f32, u8 = m.PackedElementFieldNumericType.Float32, m.PackedElementFieldNumericType.Uint8
        u32 = m.PackedElementFieldNumericType.Uint32
        fields = [m.PackedElementField(name="x", offset=0, type=f32),
                  m.PackedElementField(name="y", offset=4, type=f32),
                  m.PackedElementField(name="z", offset=8, type=f32),
                  m.PackedElementField(name="red", offset=12, type=u8),
                  m.PackedElementField(name="green", offset=13, type=u8),
                  m.PackedElementField(name="blue", offset=14, type=u8),
                  m.PackedElementField(name="alpha", offset=15, type=u8),
                  m.PackedElementField(name="index", offset=16, type=u32)]
        origin = m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0),
                        orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
        return m.PointCloud(timestamp=timestamp, frame_id=logformat.WORLD_FRAME,
                            pose=origin, point_stride=20, fields=fields,
                            data=packed.tobytes())
