"""The oracle of ``tests/test_scene_encoding.py``: ``/tf`` and ``/scene`` built as foxglove-sdk
message objects, as :mod:`escortctl.log.scene` built them before it encoded them itself (at
c92fa5a). Its messages' ``encode()`` must be the bytes escortctl writes."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from escortctl.log import format as logformat
from escortctl.log import palette
from escortctl.log.scene import (
    BODY_PX,
    CIRCLE_POINTS,
    CIRCLE_PX,
    FAILED,
    LABEL_BELOW,
    RING_PX,
    TRAIL_FEWEST,
    TRAIL_POINTS,
    TRAIL_PX,
    TRAIL_SECONDS,
)


class Scene:
    """Builds each frame's ``/tf`` and ``/scene`` messages for one run, as foxglove-sdk objects."""

    def __init__(self, messages: Any, problem: Any, large: bool) -> None:
        m = self.m = messages
        self.problem, self.large = problem, large
        self.ids = list(problem.ids)
        rgb = [palette.robot_color(k) for k in range(problem.n)]
        self.colors = [] if large else [self._color(c) for c in rgb]
        self.grey = self._color(FAILED)
        self.cloud_colors = np.round(255 * np.array([(*c, 1.0) for c in rgb])).astype(np.uint8)
        self.target_color = self._color(palette.TARGET)
        self.circle_color = self._color(palette.CIRCLE)
        self.collision_color = self._color(palette.COLLISION)
        angles = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)
        radius = problem.gains.radius
        self.circle = [m.Point3(x=radius * math.cos(a), y=radius * math.sin(a), z=0.0)
                       for a in angles]
        self.identity = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)  # Quaternion() has w = 0
        # Built once, not per frame (the SDK copies what a message holds).
        self.forever = m.Duration(0, 0)
        size = 0.12 * problem.gains.radius
        self.target_size = m.Vector3(x=size, y=size, z=size)
        self.estimate_size = m.Vector3(x=0.4 * size, y=0.4 * size, z=0.4 * size)
        self.origin = m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=self.identity)
        # A trail point every few frames, and as many as span about TRAIL_SECONDS of motion.
        log_rate = 1.0 / (problem.dt * problem.log_every)
        # (ceil: rounded down, the 100 points would span less than TRAIL_SECONDS)
        self.trail_every = max(1, math.ceil(TRAIL_SECONDS * log_rate / TRAIL_POINTS - 1e-9))
        points = round(TRAIL_SECONDS * log_rate / self.trail_every)
        self.trail_points = min(TRAIL_POINTS, max(TRAIL_FEWEST, points))
        self.trails: list[deque[Any]] = [deque(maxlen=self.trail_points)
                                         for _ in ([] if large else self.ids)]
        # Each trail's line as last built, with the colour it was built in (None: to build).
        self.trail_lines: list[tuple[Any, list[Any]] | None] = [None] * len(self.trails)
        self.frames = 0
        # The collision markers so far, (id, primitives): every /scene message resends them,
        # since after a seek Foxglove restores only the latest message of a topic.
        self.collisions: list[tuple[str, dict[str, Any]]] = []
        self.body = problem.body_radius
        # Each body's outline, about the robot's centre (none for points).
        self.outlines = [[m.Point3(x=r * math.cos(a), y=r * math.sin(a), z=0.0) for a in angles]
                         if r > 0 else None for r in self.body.tolist()]
        # Robot index -> the time it fails (the scenario's step, exact).
        self.failed_at = {k: step * problem.dt for k, step in problem.imperfections.failures}

    def _color(self, rgb: tuple[float, float, float], alpha: float = 1.0) -> Any:
        return self.m.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)

    def _yaw(self, yaw: float) -> Any:
        return self.m.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))

    def _pose(self, x: float, y: float, z: float = 0.0, yaw: float | None = None) -> Any:
        return self.m.Pose(position=self.m.Vector3(x=x, y=y, z=z),
                           orientation=self.identity if yaw is None else self._yaw(yaw))

    # ------------------------------------------------------------------------------ /tf

    def transforms(self, frame: Any, pose: np.ndarray, timestamp: Any) -> Any:
        """``world -> target_fixed`` (translation only), ``target_fixed -> target`` (the
        target's heading) and ``target_fixed -> robot/<id>`` (the robot's offset from the
        target and its heading)."""
        m = self.m
        tx, ty = frame.target.tolist()
        vx, vy = frame.target_velocity.tolist()
        heading = math.atan2(vy, vx) if (vx or vy) else 0.0

        def link(parent: str, child: str, x: float, y: float, yaw: float) -> Any:
            return m.FrameTransform(timestamp=timestamp, parent_frame_id=parent,
                                    child_frame_id=child, translation=m.Vector3(x=x, y=y, z=0.0),
                                    rotation=self._yaw(yaw))

        fixed = logformat.TARGET_FIXED_FRAME
        transforms = [link(logformat.WORLD_FRAME, fixed, tx, ty, 0.0),
                      link(fixed, logformat.TARGET_FRAME, 0.0, 0.0, heading)]
        robots = [] if self.large else zip(self.ids, pose.tolist(), strict=True)
        transforms += [link(fixed, logformat.robot_frame(rid), x - tx, y - ty, th)
                       for rid, (x, y, th) in robots]
        return m.FrameTransforms(transforms=transforms)

    # ------------------------------------------------------------------------------ /scene

    def _entity(self, timestamp: Any, entity_id: str, **primitives: Any) -> Any:
        return self.m.SceneEntity(timestamp=timestamp, frame_id=logformat.WORLD_FRAME,
                                  id=entity_id, lifetime=self.forever,
                                  frame_locked=False, **primitives)

    def _text(self, x: float, y: float, text: str, color: Any, size: float = 14.0) -> Any:
        return self.m.TextPrimitive(pose=self._pose(x, y, 0.4), billboard=True, font_size=size,
                                    scale_invariant=True, color=color, text=text)

    def _line(self, kind: Any, pose: Any, points: list[Any], color: Any, px: float) -> Any:
        return self.m.LinePrimitive(type=kind, pose=pose, thickness=px, scale_invariant=True,
                                    points=points, color=color)

    def update(self, frame: Any, pose: np.ndarray, timestamp: Any) -> Any:
        """The ``/scene`` message of one frame: the target, the desired circle, the lasting
        collision markers and, below :data:`~escortctl.log.format.LARGE_TEAM` robots, each
        robot's arrow and label, body, estimate and trail."""
        m = self.m
        tx, ty = frame.target.tolist()
        at_target = self._pose(tx, ty)
        loop, strip = m.LinePrimitiveLineType.LineLoop, m.LinePrimitiveLineType.LineStrip
        entities = [
            self._entity(timestamp, "target", spheres=[m.SpherePrimitive(
                pose=at_target, size=self.target_size, color=self.target_color)]),
            self._entity(timestamp, "circle", lines=[self._line(
                loop, at_target, self.circle, self.circle_color, CIRCLE_PX)]),
        ]
        entities += [self._entity(timestamp, name, **marker) for name, marker in self.collisions]
        self.frames += 1
        if self.large:
            return m.SceneUpdate(entities=entities)
        add_trail_point = (self.frames - 1) % self.trail_every == 0
        arrow = 0.15 * self.problem.gains.radius
        below = LABEL_BELOW * self.problem.gains.radius
        estimates = frame.estimate[0].tolist()
        active = (frame.active if frame.active is not None
                  else np.ones(len(self.ids), bool)).tolist()
        for k, (rid, (x, y, th)) in enumerate(zip(self.ids, pose.tolist(), strict=True)):
            alive = active[k]
            if not alive:
                self.failed_at.setdefault(k, frame.t)  # (a failure the scenario did not list)
            color = self.colors[k] if alive else self.grey
            trail = self.trails[k]
            if add_trail_point and alive:  # a failed robot's trail stops where it failed
                trail.append(m.Point3(x=x, y=y, z=0.0))
                self.trail_lines[k] = None
            label = rid if alive else f"{rid} failed at t = {self.failed_at[k]:.2f} s"
            entities.append(self._entity(
                timestamp, f"robot/{rid}",
                arrows=[m.ArrowPrimitive(pose=self._pose(x, y, yaw=th), shaft_length=arrow,
                                         shaft_diameter=0.25 * arrow, head_length=0.5 * arrow,
                                         head_diameter=0.5 * arrow, color=color)],
                texts=[self._text(x, y - below, label, color)]))
            outline = self.outlines[k]
            if outline is not None:  # the body, so that a collision shows as discs touching
                entities.append(self._entity(timestamp, f"body/{rid}", lines=[self._line(
                    loop, self._pose(x, y), outline, color, BODY_PX)]))
            ex, ey = estimates[k]
            entities.append(self._entity(
                timestamp, f"estimate/{rid}", spheres=[m.SpherePrimitive(
                    pose=self._pose(ex, ey), size=self.estimate_size, color=color)]
                if alive else []))
            # A trail changes only when it gains a point (every trail_every frames) or greys:
            # its line is built then, and reused (its points are most of a frame's objects).
            line = self.trail_lines[k]
            if line is None or line[0] is not color:
                line = self.trail_lines[k] = (color, [self._line(
                    strip, self.origin, list(trail), color, TRAIL_PX)] if len(trail) >= 2
                    else [])
            entities.append(self._entity(timestamp, f"trail/{rid}", lines=line[1]))
        return m.SceneUpdate(entities=entities)

    def collision(self, event: Any) -> None:
        """Add a lasting marker where a pair came into contact: a red ring around the midpoint
        of their centres, and the pair and time as its label."""
        m = self.m
        assert event.pair is not None and event.where is not None
        i, j = event.pair
        x, y = event.where
        size = max(float(self.body[i] + self.body[j]), 0.02 * self.problem.gains.radius)
        ring = [m.Point3(x=size * math.cos(a), y=size * math.sin(a), z=0.0)
                for a in np.linspace(0.0, 2 * math.pi, 32, endpoint=False).tolist()]
        self.collisions.append((f"collision/{len(self.collisions) + 1}", {
            "lines": [self._line(m.LinePrimitiveLineType.LineLoop, self._pose(x, y), ring,
                                 self.collision_color, RING_PX)],
            "texts": [self._text(x, y - size, f"collision {self.ids[i]}-{self.ids[j]} "
                                 f"t={event.t:.3f}s", self.collision_color, 12.0)]}))
