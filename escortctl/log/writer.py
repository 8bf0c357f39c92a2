"""Write a run to an MCAP log that Foxglove opens, and that ``check`` and ``plot`` read.

Channels (see :mod:`escortctl.log.format`):

- ``/escort/state``: protobuf, schema ``escortctl.State`` (``schemas/state.proto``, encoded
  with numpy by :mod:`escortctl.log.statecodec`; JSON on request, ``schemas/state.schema.json``,
  the same fields and names): the raw poses, commands, estimates and true target state, plus
  convenience fields;
- ``/tf``: ``foxglove.FrameTransforms``, world -> target_fixed -> {target, robot/<id>};
- ``/scene``: ``foxglove.SceneUpdate``: robots as arrows with labels, the target, the desired
  circle of radius R around it, each robot's estimate and a bounded trail per robot
  (:mod:`escortctl.log.scene` builds both);
- ``/escort/events``: ``foxglove.Log``, the run's events, opened by one message at t = 0 (so
  the channel is there when nothing else happens);
- for teams above :data:`~escortctl.log.format.LARGE_TEAM` robots, ``/robots`` instead
  (``foxglove.PointCloud``, one coloured point per robot with its index, packed with numpy),
  ``/tf`` holds the target's frames only and ``/scene`` the target and circle: per-robot
  objects would dominate the recorder's time per frame, and Foxglove would not draw 100,000
  labels anyway;
- a metadata record ``escortctl`` (versions, scenario name and sha256, dt, duration, seed,
  status) and ``escortctl.summary`` (peaks and verdicts), and the scenario file's exact bytes as
  the attachment ``scenario.yaml``.

The writer is foxglove-sdk (typed protobuf channels for the Foxglove schemas): faster than JSON
through the ``mcap`` package and smaller files (``bench/log_writers.py`` compares them).
Times: log_time = publish_time = simulated time in integer ns, and every message timestamp
equals it exactly (integer arithmetic, never float seconds).

The file is written to ``.<name>.partial-<pid>`` beside the destination and renamed into place
only when finished, so the destination always holds a complete log or its previous content.
"""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import json
import math
import os
import platform
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from escortctl import interrupts
from escortctl.log import format as logformat
from escortctl.log.destination import partial_path, remove_stale_partials
from escortctl.log.scene import Scene
from escortctl.method.controller import formation
from escortctl.problem import counted
from escortctl.version import __version__

if TYPE_CHECKING:
    from escortctl.engine import Event, Frame, Result
    from escortctl.evaluation.judged import Judged
    from escortctl.evaluation.measures import Geometry
    from escortctl.scenario import LoadedScenario

NS = 1_000_000_000
_dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


#: Frames encoded together (:meth:`Recorder.flush`), and at most this many robots x frames.
BLOCK_FRAMES = 256
BLOCK_ROBOT_FRAMES = 8_192  # (a block of 1,000 robots' messages, 1.2 MB, stays in the cache)

class LogWriteError(OSError):
    """The log could not be written (disk full, file too large, I/O error)."""


def time_ns(step: int, dt: float) -> int:
    """Simulated time of ``step`` in integer ns (rounded once from k * dt)."""
    return round(step * dt * NS)


class Recorder:
    """Writes one run's log; call :meth:`write` per frame, then :meth:`finish` or :meth:`abort`."""

    def __init__(self, destination: Path, loaded: LoadedScenario,
                 encoding: str | None = None) -> None:
        """``encoding`` of ``/escort/state``: ``protobuf`` (what every run writes,
        :data:`~escortctl.log.format.STATE_ENCODING`) or ``json`` (the logs before it, the
        same fields: kept for tools that want text, and to test that both read the same)."""
        import foxglove
        from foxglove import messages as m
        from foxglove.channels import LogChannel
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        # The SDK would print every failed write to stderr; failures are reported once, by
        # finish(). Only the first call in a process has an effect.
        foxglove.set_log_level("CRITICAL")
        self.m = m
        self.destination = Path(destination)
        self.removed_partials = remove_stale_partials(self.destination)
        self.temporary = partial_path(self.destination)
        self.loaded = loaded
        problem = loaded.problem
        self.problem = problem
        self.ids = list(problem.ids)
        self.context = foxglove.Context()
        self.writer = foxglove.open_mcap(
            str(self.temporary), allow_overwrite=True, context=self.context,
            # zstd level 1 in this thread: on large teams its files came out smaller than the
            # default level's, and no compression threads compete with the kernel's.
            writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_level=1,
                                           compression_threads=0))
        self.edge_ids = [(self.ids[i], self.ids[j]) for i, j in
                         zip(problem.edges.i, problem.edges.j, strict=True)]
        self.encoding = encoding or logformat.STATE_ENCODING
        try:
            self.state = self._state_channel(foxglove)
            # /tf and /scene in the SDK's schemas, their messages encoded by Scene.
            self.tf = self._protobuf_channel(foxglove, logformat.TF_TOPIC, m.FrameTransforms)
            self.events = LogChannel(logformat.EVENTS_TOPIC, context=self.context)
            self.scene = self._protobuf_channel(foxglove, logformat.SCENE_TOPIC, m.SceneUpdate)
            self.large = problem.n > logformat.LARGE_TEAM
            if self.large:
                from foxglove.channels import PointCloudChannel

                self.cloud = PointCloudChannel(logformat.ROBOTS_TOPIC, context=self.context)
            self.writer.attach(log_time=0, create_time=0, name=logformat.SCENARIO_ATTACHMENT,
                               media_type="application/yaml", data=loaded.source)
            # The events channel is written with its first message: one at the start, so that
            # a layout's Log panel finds the topic in a run without events.
            self.events.log(m.Log(timestamp=m.Timestamp(0, 0), level=m.LogLevel.Info,
                                  message=f"escortctl {__version__}: {problem.name}, "
                                          f"{counted(problem.n, 'robot')}, "
                                          f"{problem.duration:g} s",
                                  name="escortctl", file="", line=0), log_time=0)
        except BaseException:
            self.abort()
            raise
        self.delta = problem.delta
        self.shape = formation(problem.edges, problem.delta)
        self.scene_of = Scene(m, problem, self.large)
        self.frames = 0
        self.pending: list[Frame] = []  # kept by write(), written by flush()
        self.block = max(1, min(BLOCK_FRAMES, BLOCK_ROBOT_FRAMES // max(problem.n, 1)))
        self.closed = False

    def _protobuf_channel(self, foxglove: Any, topic: str, kind: Any) -> Any:
        """A channel of the foxglove-sdk message class ``kind``, in its schema (the SDK's
        own), taking messages as encoded bytes."""
        sdk = kind.get_schema()
        schema = foxglove.Schema(name=sdk.name, encoding=sdk.encoding, data=sdk.data)
        return foxglove.Channel(topic, message_encoding="protobuf", context=self.context,
                                schema=schema)

    def _state_channel(self, foxglove: Any) -> Any:
        """The ``/escort/state`` channel in :attr:`encoding`."""
        if self.encoding == "json":
            schema = foxglove.Schema(name=logformat.STATE_SCHEMA_NAME, encoding="jsonschema",
                                     data=json.dumps(logformat.state_schema()).encode())
        elif self.encoding == "protobuf":
            from escortctl.log import statecodec, stateproto

            self.encoder = statecodec.StateEncoder(self.ids, self.edge_ids)
            schema = foxglove.Schema(name=stateproto.full_name(), encoding="protobuf",
                                     data=stateproto.file_descriptor_set())
        else:
            raise ValueError(f"unknown /escort/state encoding {self.encoding!r}")
        return foxglove.Channel(logformat.STATE_TOPIC, message_encoding=self.encoding,
                                context=self.context, schema=schema)

    # ------------------------------------------------------------------------------ per frame

    def write(self, frame: Frame) -> None:
        """Record one frame (batch member 0). Frames are kept (copied: the engine reuses its
        arrays) and encoded a block at a time (:meth:`flush`): their geometry in one numpy
        call, their ``/escort/state`` messages in one :meth:`StateEncoder.encode_block
        <escortctl.log.statecodec.StateEncoder.encode_block>`."""
        self.pending.append(frame.copy())
        if len(self.pending) >= self.block:
            self.flush()

    def flush(self) -> None:
        """Write the frames kept so far, in order (before an event, and at the end).

        Should a Ctrl-C (or SIGTERM, raised as one) land here, the frames not yet written stay
        kept: the run ends interrupted, and :meth:`finish` writes them, so that the log holds
        every frame the engine produced, as when each frame was written as it came."""
        frames, self.pending = self.pending, []
        if not frames:
            return
        # Thousands of short-lived objects per frame would trigger the cyclic garbage
        # collector, which then walks every object of the process (pydantic, sympy, ...).
        collecting = gc.isenabled()
        gc.disable()
        written = [0]
        try:
            self._write_block(frames, written)
        except BaseException:
            self.pending = frames[written[0]:] + self.pending
            raise
        finally:
            if collecting:
                gc.enable()

    def _write_block(self, frames: list[Frame], written: list[int]) -> None:
        """Write ``frames``, counting in ``written[0]`` those written."""
        g = self._geometry(frames)
        t_ns = [time_ns(frame.step, self.problem.dt) for frame in frames]
        if self.encoding == "protobuf":
            states = self._states_protobuf(frames, g, t_ns)
        else:
            # orjson: much faster than json, and the same numbers (shortest round-trip repr);
            # every float is finite by construction.
            states = [orjson.dumps(self._state(frame, _rows(g, k), {"sec": t // NS,
                                                                   "nsec": t % NS}))
                      for k, (frame, t) in enumerate(zip(frames, t_ns, strict=True))]
        for frame, t, state in zip(frames, t_ns, states, strict=True):
            pose = frame.pose[0]
            stamp = self.scene_of.stamp(t // NS, t % NS)
            transforms = self.scene_of.transforms(frame, pose, stamp)
            update = self.scene_of.update(frame, pose, stamp)
            cloud = (self.scene_of.cloud(pose, self.m.Timestamp(t // NS, t % NS))
                     if self.large else None)
            # A frame is on every channel or on none: a Ctrl-C between two of its messages
            # waits for the last (interrupts.held).
            with interrupts.held():
                self.state.log(state, log_time=t)
                self.tf.log(transforms, log_time=t)
                self.scene.log(update, log_time=t)
                if cloud is not None:
                    self.cloud.log(cloud, log_time=t)
                self.frames += 1
                written[0] += 1

    def _geometry(self, frames: list[Frame]) -> Geometry:
        """The convenience fields of every frame: the frames are the rows of one
        :func:`~escortctl.evaluation.measures.geometry` (the same numbers as frame by
        frame: every operation is elementwise, and the spacing sums run edge by edge)."""
        from escortctl.evaluation.measures import geometry

        shape = self.shape
        pose = np.stack([frame.pose[0] for frame in frames])
        v = np.stack([frame.v[0] for frame in frames])
        target = np.stack([frame.target for frame in frames]).T[:, :, None]
        velocity = np.stack([frame.target_velocity for frame in frames]).T[:, :, None]
        delta = np.stack([shape.delta if frame.delta is None else frame.delta
                          for frame in frames])
        edge_active = (None if frames[0].edge_active is None
                       else np.stack([frame.edge_active for frame in frames]))
        active = (None if frames[0].active is None
                  else np.stack([frame.active for frame in frames]))
        return geometry(pose, v, target, velocity, shape.i, shape.j, delta, shape.incidence,
                        edge_active, active)

    def _state(self, frame: Frame, g: Geometry, stamp: dict[str, int]) -> dict[str, Any]:
        pose = frame.pose[0]
        columns = [pose[:, 0], pose[:, 1], pose[:, 2], frame.v[0], frame.w[0],
                   frame.estimate[0, :, 0], frame.estimate[0, :, 1],
                   frame.velocity_estimate[0, :, 0], frame.velocity_estimate[0, :, 1],
                   g.radius[0], g.bearing[0], g.bearing_rate[0], g.spacing_error[0]]
        # Convenience fields are 0 where undefined (a robot exactly on the target).
        n, m = len(self.ids), len(self.edge_ids)
        active = (frame.active if frame.active is not None else np.ones(n, bool)).tolist()
        saturated = (frame.saturated[0] if frame.saturated is not None
                     else np.zeros(n, bool)).tolist()
        rows = zip(self.ids, *np.nan_to_num(np.stack(columns), nan=0.0).tolist(), active,
                   saturated, strict=True)
        robots = [{"id": rid, "x": x, "y": y, "theta": th, "v": v, "w": w,
                   "estimate": {"x": ex, "y": ey}, "velocity_estimate": {"x": ux, "y": uy},
                   "radius": r, "phi": phi, "phi_dot": rate, "spacing_error": e,
                   "active": on, "saturated": sat}
                  for rid, x, y, th, v, w, ex, ey, ux, uy, r, phi, rate, e, on, sat in rows]
        delta = (frame.delta if frame.delta is not None else self.delta).tolist()
        edge_on = (frame.edge_active if frame.edge_active is not None
                   else np.ones(m, bool)).tolist()
        # A cut edge's error means nothing (its robots no longer keep a spacing): absent.
        edges = [{"i": i, "j": j, "delta": d, "error": err, "active": on} if on else
                 {"i": i, "j": j, "delta": d, "active": on}
                 for (i, j), d, err, on in zip(self.edge_ids, delta,
                                               np.nan_to_num(g.edge_error[0], nan=0.0).tolist(),
                                               edge_on, strict=True)]
        target = frame.target.tolist()
        velocity = frame.target_velocity.tolist()
        state = {"timestamp": stamp, "t": frame.step * self.problem.dt,
                 "target": {"x": target[0], "y": target[1], "vx": velocity[0],
                            "vy": velocity[1]},
                 "robots": robots, "edges": edges}
        separation = self._separation(frame, n)
        if separation is not None:
            gap, i, j = separation
            state["separation"] = {"gap": gap, "robots": [self.ids[i], self.ids[j]]}
        return state

    def _states_protobuf(self, frames: list[Frame], g: Geometry, t_ns: list[int]
                         ) -> list[bytes]:
        """The protobuf messages of :meth:`_state` for ``frames`` (whose geometry is ``g``):
        the same numbers (non-finite values as the JSON has them), the convenience fields as
        float32; one :meth:`~escortctl.log.statecodec.StateEncoder.encode_block` per run of
        frames with the same edges in force."""
        n, m = len(self.ids), len(self.edge_ids)
        every = np.ones(m, bool)
        masks = [every if f.edge_active is None else np.asarray(f.edge_active, bool)
                 for f in frames]
        out: list[bytes] = []
        start = 0
        while start < len(frames):
            stop = start + 1
            while stop < len(frames) and np.array_equal(masks[stop], masks[start]):
                stop += 1
            out += self._encode_frames(frames[start:stop], _rows(g, start, stop),
                                       t_ns[start:stop], masks[start], n)
            start = stop
        return out

    def _encode_frames(self, frames: list[Frame], g: Geometry, t_ns: list[int],
                       edge_on: np.ndarray, n: int) -> list[bytes]:
        pose = np.stack([f.pose[0] for f in frames])
        estimate = np.stack([f.estimate[0] for f in frames])
        velocity = np.stack([f.velocity_estimate[0] for f in frames])
        robots = {"x": pose[..., 0], "y": pose[..., 1], "theta": pose[..., 2],
                  "v": np.stack([f.v[0] for f in frames]),
                  "w": np.stack([f.w[0] for f in frames]),
                  "estimate.x": estimate[..., 0], "estimate.y": estimate[..., 1],
                  "velocity_estimate.x": velocity[..., 0],
                  "velocity_estimate.y": velocity[..., 1],
                  "radius": g.radius, "phi": g.bearing, "phi_dot": g.bearing_rate,
                  "spacing_error": g.spacing_error}
        robots = {name: _finite(value) for name, value in robots.items()}
        robots["active"] = np.stack([np.ones(n, bool) if f.active is None else f.active
                                     for f in frames])
        robots["saturated"] = np.stack([np.zeros(n, bool) if f.saturated is None
                                        else f.saturated[0] for f in frames])
        edges = {"delta": _finite(np.stack([self.delta if f.delta is None else f.delta
                                             for f in frames])),
                 "error": _finite(g.edge_error),
                 "active": np.broadcast_to(edge_on, g.edge_error.shape)}
        target = np.stack([f.target for f in frames])
        target_velocity = np.stack([f.target_velocity for f in frames])
        stamps = np.array(t_ns, dtype=np.int64)
        header = {"timestamp.sec": stamps // NS, "timestamp.nsec": stamps % NS,
                  "t": np.array([f.step for f in frames]) * self.problem.dt,
                  "target.x": target[:, 0], "target.y": target[:, 1],
                  "target.vx": target_velocity[:, 0], "target.vy": target_velocity[:, 1]}
        with np.errstate(over="ignore"):  # a huge convenience value is inf as a float32
            return self.encoder.encode_block(header, robots, edges, edge_on,
                                             [self._separation(f, n) for f in frames])

    @staticmethod
    def _separation(frame: Frame, n: int) -> tuple[float, int, int] | None:
        """A frame's ``separation`` (gap, robot indices), or None when it has none."""
        if frame.min_gap is None or frame.min_gap_pair is None or n < 2:
            return None
        i, j = frame.min_gap_pair[0].tolist()
        if i < 0 or not math.isfinite(frame.min_gap[0]):
            return None
        return float(frame.min_gap[0]), i, j

    def event(self, event: Event) -> None:
        """Record an :class:`~escortctl.engine.Event` on ``/escort/events`` (foxglove.Log)."""
        self.flush()  # the frames before it first, and a collision marks the frames after it
        m = self.m
        t_ns = round(event.t * NS)
        level = {"info": m.LogLevel.Info, "warning": m.LogLevel.Warning,
                 "error": m.LogLevel.Error}[event.level]
        self.events.log(m.Log(timestamp=m.Timestamp(t_ns // NS, t_ns % NS), level=level,
                              message=event.message, name="escortctl", file="", line=0),
                        log_time=t_ns)
        if event.pair is not None and event.where is not None:
            self.scene_of.collision(event)

    # ------------------------------------------------------------------------------ the end

    def metadata(self, result: Result, engine: str) -> dict[str, str]:
        """The ``escortctl`` metadata record (strings only, deterministic: no wall times)."""
        problem = self.problem
        robots = self.loaded.scenario.robots
        robots_seed = str(robots.seed) if hasattr(robots, "seed") else ""
        return {
            "version": __version__,
            "scenario": problem.name,
            "scenario_file": Path(self.loaded.file).name,
            "scenario_sha256": hashlib.sha256(self.loaded.source).hexdigest(),
            "dt": repr(problem.dt),
            "duration": repr(problem.duration),
            "log_rate": repr(1.0 / (problem.dt * problem.log_every)),
            "seed": str(self.loaded.scenario.disturbances.seed),
            "robots_seed": robots_seed,
            "overrides": _dumps(list(self.loaded.overrides)),
            "robots": str(problem.n),
            "steps": str(result.steps),
            "status": result.status,
            "engine": engine,
            "reason": result.reason,
            "python": platform.python_version(),
            "numpy": np.__version__,
        }

    def summary(self, result: Result, judged: Judged) -> dict[str, str]:
        """The ``escortctl.summary`` record: peaks per robot (batch member 0), the verdicts and
        the events, as JSON text."""
        clipped = (result.saturated_steps[0].tolist() if result.saturated_steps is not None
                   else [0] * len(self.ids))
        peaks = {rid: {"peak_speed": _finite(s), "peak_turn_rate": _finite(w),
                       "saturated_steps": c} for rid, s, w, c in
                 zip(self.ids, result.peak_speed[0].tolist(), result.peak_turn_rate[0].tolist(),
                     clipped, strict=True)}
        verdicts = [{"criterion": v.criterion, "subject": v.subject, "worst": _finite(v.worst),
                     "settling_time": v.settling_time, "tolerance": v.tolerance,
                     "passed": v.passed} for v in judged.verdicts]
        events = [{"t": e.t, "level": e.level, "message": e.message}
                  | ({} if e.pair is None else {"pair": list(e.pair)})
                  | ({} if e.where is None else {"where": list(e.where)})
                  for e in result.events]
        record = {"peaks": orjson.dumps(peaks).decode(), "verdicts": _dumps(verdicts),
                  "events": _dumps(events)}
        if result.min_gap is not None and result.min_gap_pair is not None and len(self.ids) > 1:
            i, j = result.min_gap_pair[0].tolist()
            closest = result.closest_approach[0] if result.closest_approach is not None else []
            record["separation"] = _dumps({
                "min_gap": _finite(float(result.min_gap[0])),
                "pair": [self.ids[i], self.ids[j]] if i >= 0 else None,
                "time": _finite(float(result.min_gap_time[0]))
                if result.min_gap_time is not None else None,
                "contacts": int(result.contacts[0]) if result.contacts is not None else 0,
                "closest_approach": {rid: _finite(c) for rid, c in
                                     zip(self.ids, np.asarray(closest).tolist(), strict=False)}})
        return record

    def finish(self, result: Result, judged: Judged, engine: str) -> None:
        """Write the metadata of the engine's ``result`` (run by ``engine``) and ``judged``,
        close the file and move it into place.

        Raises :class:`LogWriteError` if any write failed (the SDK reports failed writes only
        here); the temporary file is then deleted and the destination left as it was.
        """
        try:
            self.flush()
            if result.status == "interrupted":  # said where a viewer shows it, at its time
                from escortctl.engine import Event

                t = result.steps * self.problem.dt
                end = Event(t, "warning", f"the run was {result.reason} at t = {t:.6g} s")
                self.event(end)
                result = dataclasses.replace(result, events=[*result.events, end])
            self.writer.write_metadata(logformat.METADATA_NAME, self.metadata(result, engine))
            self.writer.write_metadata(logformat.SUMMARY_METADATA_NAME,
                                       self.summary(result, judged))
            self._close()
            os.replace(self.temporary, self.destination)
        except RuntimeError as exc:  # foxglove.FoxgloveError
            self.abort()
            detail = str(exc).removeprefix("FoxgloveError: ").splitlines()[0]
            raise LogWriteError(f"the disk is full, the file is too large or the disk failed "
                                f"({detail})") from None
        except BaseException:
            self.abort()
            raise

    def _close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()

    def abort(self) -> None:
        """Close and delete the temporary file; the destination is left as it was."""
        self.pending = []
        try:
            self._close()
        except RuntimeError:
            pass  # the write that failed is being reported already
        finally:
            self.temporary.unlink(missing_ok=True)


def _rows(g: Geometry, start: int, stop: int | None = None) -> Geometry:
    """Rows ``start:stop`` (one row if ``stop`` is None) of a block's geometry."""
    rows = slice(start, start + 1 if stop is None else stop)
    return dataclasses.replace(
        g, radius=g.radius[rows], bearing=g.bearing[rows], bearing_rate=g.bearing_rate[rows],
        spacing_error=None if g.spacing_error is None else g.spacing_error[rows],
        edge_error=g.edge_error[rows])


def _finite(value: Any) -> Any:
    """A float as the summary's JSON has it (None if not finite); an array as the state's
    JSON has it (NaN 0, +-inf the largest floats, as :func:`numpy.nan_to_num` makes them)."""
    if isinstance(value, np.ndarray):
        return value if np.isfinite(value).all() else np.nan_to_num(value, nan=0.0)
    return value if math.isfinite(value) else None
