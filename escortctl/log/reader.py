"""Read an escortctl MCAP log back into arrays: the single source of truth of check and plot.

Only the raw fields of ``/escort/state`` are used (poses, commands, estimates, true target);
derived measures are recomputed by :mod:`escortctl.evaluation`, which :meth:`Log.judged` calls
exactly as ``escortctl run`` does. The scenario comes from the attachment, so a log alone is
enough. ``/escort/state`` is protobuf (every log since issue 17) or JSON (the logs before, and
``Recorder(encoding="json")``); both give the same :class:`Log`.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import struct
import zlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import orjson

from escortctl.log import format as logformat
from escortctl.scenario.errors import ScenarioError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from escortctl.evaluation.judged import Judged
    from escortctl.evaluation.samples import Samples
    from escortctl.scenario import LoadedScenario
    from escortctl.scenario.loader import Wording
    from escortctl.scenario.model import Scenario


class LogError(Exception):
    """A log that cannot be read; the message is one line naming the file."""


class EmptyLogError(LogError):
    """A well-formed log of a run that ended before its first sample."""

    def __init__(self, message: str, status: str, reason: str,
                 summary: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.reason = status, reason
        self.summary = summary or {}  # the escortctl.summary record: its events explain it


@dataclass(frozen=True)
class Log:
    """One run's log as arrays: F samples, n robots, m edges."""

    path: Path
    metadata: dict[str, str]
    summary: dict[str, str]
    scenario_source: bytes
    ids: tuple[str, ...]
    edge_i: np.ndarray  # (m,) robot indices
    edge_j: np.ndarray
    delta: np.ndarray  # (m,)
    t: np.ndarray  # (F,)
    pose: np.ndarray  # (F, n, 3)
    v: np.ndarray  # (F, n)
    w: np.ndarray  # (F, n)
    estimate: np.ndarray  # (F, n, 2)
    velocity_estimate: np.ndarray  # (F, n, 2)
    target: np.ndarray  # (F, 2)
    target_velocity: np.ndarray  # (F, 2)
    active: np.ndarray | None = None  # (F, n)
    saturated: np.ndarray | None = None  # (F, n)
    edge_delta: np.ndarray | None = None  # (F, m): spacings in force
    edge_active: np.ndarray | None = None  # (F, m)
    events: list[str] = field(default_factory=list)
    #: The separation of every step since the previous sample (``separation`` of
    #: ``/escort/state``): the smallest gap (m) and its pair; None in a log without it.
    min_gap: np.ndarray | None = None  # (F,)
    min_gap_pair: np.ndarray | None = None  # (F, 2) robot indices

    def samples(self, body_radius: np.ndarray | None = None) -> Samples:
        """The raw samples :mod:`escortctl.evaluation` measures (``body_radius`` (n,) m: the
        robots' discs, for their clearances)."""
        from escortctl.evaluation.samples import Samples

        return Samples(self.t, self.pose, self.estimate, self.target, self.active,
                       self.edge_delta, self.edge_active, self.min_gap, self.min_gap_pair,
                       body_radius, self.v, self.target_velocity)

    @property
    def separation(self) -> dict[str, Any]:
        """The run's separation as the engine measured it over every step (the
        ``escortctl.summary`` record): ``min_gap`` (m), ``pair`` (ids), ``time`` (s),
        ``contacts`` and each robot's ``closest_approach`` (m); {} in a log without it."""
        try:
            value = json.loads(self.summary.get("separation", "{}"))
        except json.JSONDecodeError:
            return {}
        return value if isinstance(value, dict) else {}

    @property
    def status(self) -> str:
        return self.metadata.get("status", "unknown")

    @property
    def overrides(self) -> list[str]:
        """The ``--set`` settings the run applied on top of the attached scenario file."""
        try:
            value = json.loads(self.metadata.get("overrides", "[]"))
        except json.JSONDecodeError:
            return []
        return [str(v) for v in value] if isinstance(value, list) else []

    def _closest(self) -> tuple[float, tuple[int, int], float] | None:
        """The summary record's closest pass: gap, pair (robot indices), time (None if it is
        not all there)."""
        found = self.separation
        gap, time, pair = found.get("min_gap"), found.get("time"), found.get("pair")
        if not (isinstance(gap, int | float) and isinstance(time, int | float)
                and isinstance(pair, list) and len(pair) == 2 and set(pair) <= set(self.ids)):
            return None
        index = {rid: k for k, rid in enumerate(self.ids)}
        return float(gap), (index[pair[0]], index[pair[1]]), float(time)

    def peaks(self, field: str = "peak_speed") -> np.ndarray | None:
        """Each robot's peak over every step (the ``escortctl.summary`` record's ``peaks``):
        ``peak_speed`` (the largest |v| asked for, m/s), ``peak_turn_rate`` (|w|, rad/s) or
        ``saturated_steps``; None in a log without them."""
        try:
            peaks = json.loads(self.summary.get("peaks", "{}"))
            values = np.array([peaks[rid][field] for rid in self.ids], dtype=float)
        except (ValueError, KeyError, TypeError):
            return None
        return values

    def loaded(self, extra: Sequence[str] = (), wording: Wording | None = None,
               ) -> LoadedScenario:
        """The run's scenario, compiled: the attachment with the run's overrides, then
        ``extra``. Raises :class:`LogError` when the log's own scenario does not load, and
        :class:`ScenarioError` (in ``wording``, the command line's by default) when ``extra``
        is what makes it invalid (``criteria.radus=1``)."""
        from escortctl.scenario import load_bytes
        from escortctl.scenario.loader import CLI_WORDING

        if not self.scenario_source:
            raise LogError(f"{self.path}: the log has no {logformat.SCENARIO_ATTACHMENT} "
                           "attachment")
        file = f"{self.path}:{logformat.SCENARIO_ATTACHMENT}"
        try:
            return load_bytes(self.scenario_source, file, [*self.overrides, *extra],
                              allow_assumption_violations=True,
                              wording=wording or CLI_WORDING)
        except ScenarioError as exc:
            if extra and self._loads(file):  # (then the extra settings are at fault)
                raise
            raise LogError(str(exc.issues[0])) from None

    def _loads(self, file: str) -> bool:
        from escortctl.scenario import load_bytes

        try:
            load_bytes(self.scenario_source, file, self.overrides,
                       allow_assumption_violations=True)
        except ScenarioError:
            return False
        return True

    def scenario(self, extra: Sequence[str] = ()) -> Scenario:
        """The run's scenario model (see :meth:`loaded`)."""
        return self.loaded(extra).scenario

    def judged(self, extra: Sequence[str] = (), wording: Wording | None = None) -> JudgedLog:
        """The log judged against its scenario (with ``extra`` settings, e.g. other
        ``criteria.*``; see :meth:`loaded`), on the team and graph it recorded."""
        from escortctl.evaluation.judged import Mission, judge
        from escortctl.evaluation.samples import EveryStep

        problem = self.loaded(extra, wording).problem
        mission = Mission(problem.name, self.ids, self.edge_i, self.edge_j, self.delta,
                          problem.gains.radius, problem.gains.angular_velocity,
                          problem.tolerances, problem.body_radius, problem.gains.bearings)
        steps = EveryStep.of(problem, self.peaks(), self.peaks("peak_turn_rate"),
                             self._closest())
        samples = dataclasses.replace(self.samples(problem.body_radius), **steps._asdict())
        return JudgedLog(self, judge(samples, mission))


@dataclass(frozen=True)
class JudgedLog:
    """A log with its judgement: what ``check``, ``plot`` and ``compare`` report on."""

    log: Log
    judged: Judged

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.judged.mission.name

    def edge_label(self, e: int) -> str:
        ids = self.log.ids
        return f"{ids[self.log.edge_i[e]]}-{ids[self.log.edge_j[e]]}"


def read(path: str | Path) -> Log:
    """Read the log at ``path``; raise :class:`LogError` with a one-line reason if it is bad."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from escortctl import files

    path = Path(path)
    try:
        handle = files.open_regular(path)  # a FIFO with no writer would block for ever
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not a log") from None
    except files.NotRegularError as exc:
        raise LogError(f"{path}: {exc.strerror}") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with handle:
        if handle.read(8) != b"\x89MCAP0\r\n":
            raise LogError(f"{path}: not an MCAP file (bad magic bytes)")
        _check_data_crc(path, handle)
        handle.seek(0)
        try:
            reader = make_reader(handle, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise LogError(f"{path}: the log has no summary: it is truncated or its writer "
                               "never finished")
            metadata: dict[str, str] = {}
            extra: dict[str, str] = {}
            for record in reader.iter_metadata():
                if record.name == logformat.METADATA_NAME:
                    metadata = dict(record.metadata)
                elif record.name == logformat.SUMMARY_METADATA_NAME:
                    extra = dict(record.metadata)
            scenario = b""
            for attachment in reader.iter_attachments():
                if attachment.name == logformat.SCENARIO_ATTACHMENT:
                    scenario = bytes(attachment.data)
            topics = {c.topic for c in summary.channels.values()}
            if logformat.STATE_TOPIC not in topics:
                if metadata:
                    status = metadata.get("status", "?")
                    reason = metadata.get("reason") or "no reason given"
                    raise EmptyLogError(f"{path}: the log holds no samples (run {status}: "
                                        f"{reason})", status, reason, extra)
                raise LogError(f"{path}: no {logformat.STATE_TOPIC} channel: not an escortctl log")
            channel = next(c for c in summary.channels.values()
                           if c.topic == logformat.STATE_TOPIC)
            encoding = _state_encoding(path, channel, summary.schemas.get(channel.schema_id))
            messages = reader.iter_messages(topics=[logformat.STATE_TOPIC], log_time_order=True)
            states: list[Any] = ([m.data for _, _, m in messages] if encoding == "protobuf"
                                 else _decoded(messages))
            events = _events(extra)
        except LogError:
            raise
        except (McapError, ValueError, KeyError, EOFError, OSError, AssertionError) as exc:
            raise LogError(f"{path}: corrupt or unreadable MCAP log ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    if not states:
        raise LogError(f"{path}: the {logformat.STATE_TOPIC} channel has no messages")
    try:
        with _no_gc():
            if encoding == "protobuf":
                return _protobuf_arrays(path, metadata, extra, scenario, states, events)
            return _arrays(path, metadata, extra, scenario, states, events)
    except (KeyError, TypeError, ValueError, IndexError, struct.error) as exc:
        raise LogError(f"{path}: {logformat.STATE_TOPIC} messages do not match "
                       f"{logformat.STATE_SCHEMA_NAME} ({type(exc).__name__}: {exc})") from None


def _state_encoding(path: Path, channel: Any, schema: Any) -> str:
    """``json`` or ``protobuf``: how the log's ``/escort/state`` channel is encoded (a
    protobuf channel must carry escortctl's own schema)."""
    if channel.message_encoding == "json":
        return "json"
    if channel.message_encoding == "protobuf" and schema is not None and (
            schema.encoding == "protobuf" and schema.name == logformat.STATE_SCHEMA_NAME):
        return "protobuf"
    found = f"{schema.encoding} schema {schema.name!r}" if schema is not None else "no schema"
    raise LogError(f"{path}: {logformat.STATE_TOPIC} is {channel.message_encoding!r} with "
                   f"{found}: not an escortctl log")


def _check_data_crc(path: Path, handle: BinaryIO) -> None:
    """Compare the summary with the footer's CRC and the data section with DataEnd's (the
    ``mcap`` reader checks neither when it reads through the index, so damage between chunks
    or in the index would go unseen)."""
    size = handle.seek(0, 2)
    if size < 8 + 29 + 8:
        raise LogError(f"{path}: the log is truncated ({size} bytes)")
    handle.seek(size - 8 - 29)
    footer = handle.read(29 + 8)
    if footer[-8:] != b"\x89MCAP0\r\n" or footer[0] != 0x02:
        raise LogError(f"{path}: the log is truncated or its writer never finished (no footer)")
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    if summary_start < 13 + 8 or summary_start > size:
        return
    # The footer's CRC covers the summary section and the footer up to the CRC itself (MCAP
    # spec): damage there (an index pointing at the wrong chunk, say) would otherwise read as
    # a valid log with wrong data.
    summary_crc = struct.unpack_from("<I", footer, 25)[0]
    if summary_crc:
        handle.seek(summary_start)
        if zlib.crc32(handle.read(size - 12 - summary_start)) != summary_crc:
            raise LogError(f"{path}: corrupt MCAP log (the summary's CRC does not match)")
    handle.seek(summary_start - 13)
    data_end = handle.read(13)
    if data_end[0] != 0x0F:
        raise LogError(f"{path}: corrupt MCAP log (no DataEnd record before the summary)")
    expected = struct.unpack_from("<I", data_end, 9)[0]
    if expected == 0:
        return  # not computed by the writer
    handle.seek(0)
    crc, remaining = 0, summary_start - 13
    while remaining:
        block = handle.read(min(remaining, 1 << 22))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        remaining -= len(block)
    if crc != expected:
        raise LogError(f"{path}: corrupt MCAP log (the data section's CRC does not match)")
    handle.seek(0)


def _events(summary: dict[str, str]) -> list[str]:
    """The run's events, as 't = ... s: level: message' lines (from the summary record, which
    holds the same events as the /escort/events channel)."""
    try:
        items = json.loads(summary.get("events", "[]"))
        return [f"t = {e['t']:.3f} s: {e['level']}: {e['message']}" for e in items]
    except (json.JSONDecodeError, KeyError, TypeError):
        return []


@contextmanager
def _no_gc() -> Iterator[None]:
    """The cyclic garbage collector off: decoding a large log makes millions of dicts and
    floats, and each collection would walk them all again (2x the decoding time at 1,000
    robots)."""
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


def _decoded(messages: Iterable[tuple[Any, Any, Any]]) -> list[dict]:
    """The JSON of every message, in order."""
    with _no_gc():
        return [orjson.loads(message.data) for _, _, message in messages]


#: The numbers of a robot in a state message, in the order of the Log's arrays.
_ROBOT_FIELDS = 11


def _robot_numbers(states: list[dict]) -> Iterator[float]:
    """Every robot's x, y, theta, v, w, estimate, velocity estimate, active and saturated, one
    message after another (one stream for :func:`numpy.fromiter`: no nested lists)."""
    for s in states:
        for r in s["robots"]:
            estimate, velocity = r["estimate"], r["velocity_estimate"]
            yield r["x"]
            yield r["y"]
            yield r["theta"]
            yield r["v"]
            yield r["w"]
            yield estimate["x"]
            yield estimate["y"]
            yield velocity["x"]
            yield velocity["y"]
            yield r.get("active", True)
            yield r.get("saturated", False)


def _arrays(path: Path, metadata: dict[str, str], extra: dict[str, str], scenario: bytes,
            states: list[dict], events: list[str]) -> Log:
    first = states[0]
    ids = tuple(r["id"] for r in first["robots"])
    index = {rid: k for k, rid in enumerate(ids)}
    edges = first["edges"]
    frames, n = len(states), len(ids)
    if any(len(s["robots"]) != n for s in states):
        raise ValueError("the messages hold different numbers of robots")
    robots = np.fromiter(_robot_numbers(states), dtype=float,
                         count=frames * n * _ROBOT_FIELDS).reshape(frames, n, _ROBOT_FIELDS)
    target = np.array([(s["target"]["x"], s["target"]["y"], s["target"]["vx"],
                        s["target"]["vy"]) for s in states], dtype=float)
    active = robots[..., 9] != 0
    saturated = robots[..., 10] != 0
    m = len(edges)
    edge_delta = np.array([[e["delta"] for e in s["edges"]] for s in states],
                          dtype=float).reshape(len(states), m)
    edge_active = np.array([[e.get("active", True) for e in s["edges"]] for s in states],
                           dtype=bool).reshape(len(states), m)
    min_gap, min_gap_pair = _separation(states, index)
    return Log(
        min_gap=min_gap, min_gap_pair=min_gap_pair, path=path, metadata=metadata,
        summary=extra, scenario_source=scenario, ids=ids,
        active=active, saturated=saturated, edge_delta=edge_delta, edge_active=edge_active,
        events=events,
        edge_i=np.array([index[e["i"]] for e in edges], dtype=np.int64),
        edge_j=np.array([index[e["j"]] for e in edges], dtype=np.int64),
        delta=np.array([e["delta"] for e in edges], dtype=float),
        t=np.array([s["t"] for s in states], dtype=float),
        pose=robots[..., 0:3], v=robots[..., 3], w=robots[..., 4], estimate=robots[..., 5:7],
        velocity_estimate=robots[..., 7:9], target=target[:, :2], target_velocity=target[:, 2:],
    )


def _protobuf_arrays(path: Path, metadata: dict[str, str], extra: dict[str, str],
                     scenario: bytes, states: list[bytes], events: list[str]) -> Log:
    """:func:`_arrays` of a protobuf log (:mod:`escortctl.log.statecodec`)."""
    from escortctl.log.statecodec import StateDecoder

    decoder = StateDecoder(states[0])
    c = decoder.decode(states)
    ids = tuple(decoder.team.ids)
    index = {rid: k for k, rid in enumerate(ids)}
    frames, n, m = len(states), len(ids), len(decoder.team.edges)

    def xy(name: str) -> np.ndarray:
        return np.stack([c[f"{name}.x"], c[f"{name}.y"]], axis=-1).reshape(frames, n, 2)

    return Log(
        path=path, metadata=metadata, summary=extra, scenario_source=scenario, ids=ids,
        edge_i=np.array([index[i] for i, _ in decoder.team.edges], dtype=np.int64),
        edge_j=np.array([index[j] for _, j in decoder.team.edges], dtype=np.int64),
        delta=c["edge.delta"][0].copy(), t=c["t"].astype(float),
        pose=np.stack([c["x"], c["y"], c["theta"]], axis=-1).reshape(frames, n, 3),
        v=c["v"].astype(float), w=c["w"].astype(float), estimate=xy("estimate"),
        velocity_estimate=xy("velocity_estimate"),
        target=np.column_stack([c["target.x"], c["target.y"]]).reshape(frames, 2),
        target_velocity=np.column_stack([c["target.vx"], c["target.vy"]]).reshape(frames, 2),
        active=c["active"] != 0, saturated=c["saturated"] != 0,
        edge_delta=c["edge.delta"].astype(float).reshape(frames, m),
        edge_active=c["edge_active"].reshape(frames, m), events=events,
        min_gap=c.get("min_gap"), min_gap_pair=c.get("min_gap_pair"))


def _separation(states: list[dict], index: dict[str, int]) -> tuple[np.ndarray | None,
                                                                    np.ndarray | None]:
    """The messages' ``separation`` as arrays; (None, None) when no message has one (a log
    written before it was measured, or a lone robot)."""
    found = [s.get("separation") for s in states]
    if all(item is None for item in found):
        return None, None
    gap = np.array([np.inf if item is None else float(item["gap"]) for item in found])
    pair = np.array([(-1, -1) if item is None else tuple(index[r] for r in item["robots"])
                     for item in found], dtype=np.int64).reshape(len(states), 2)
    return gap, pair
