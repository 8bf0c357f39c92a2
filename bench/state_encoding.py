"""Issue 17, section 3: the encoding of ``/escort/state``, JSON (before) against protobuf.

    python bench/state_encoding.py [--repeats 3] [--write]

On a 1,000-robot ring (``bench/run.py``'s, 20 s at dt 1 ms, logged at 10 Hz: 201 frames):

- the encoding of one ``/escort/state`` message (the frame the numpy engine reaches at
  0.2 s), and the recorder's whole ``write`` of a frame (every channel), best of
  ``--repeats`` (the machine is shared: the best is the steadiest figure; CPU time too);
- the bytes of a message per robot, and the whole log per robot and logged frame, with the
  compressed bytes of each channel (its messages recompressed alone, zstd level 1 as the
  writer and level 3, 1 MiB chunks: an estimate of where the bytes go);
- ``escortctl run`` of that ring as a whole process, with the log either way and without
  (best of ``--repeats``, wall and CPU of the child);
- case 4 the same (a small team: does protobuf cost anything there?).

The JSON runs are ``escortctl run`` with ``escortctl.log.format.STATE_ENCODING`` set to
``json`` in the process (the writer's other encoding, the one every log had before). With
``--write`` the tables go into bench/RESULTS.md, in their own section (replaced when there).
Writes only under a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from common import record_section  # noqa: E402
from run import CASE4, RING  # noqa: E402

HEADING = "## State encoding (issue 17), 2026-12-16"
NOTES = """What the figures said when this was first measured (2026-12-16, f5304fe: the whole log
82.2 B per robot and frame, the ring's process 3.90 s; the tables above are the latest run's;
compare the columns of one table rather than these with other sections' figures):

- **Encoding** a 1,000-robot `/escort/state` is 24x faster (numpy fills one structured array
  of fixed-width fields and copies it in one block per run of equal-length records; JSON built
  2,000 dicts and orjson printed 13,000 floats). The recorder's whole frame, every channel,
  went from 2.8 to 0.26 ms: the rest is the `/robots` point cloud, `/tf`, `/scene` and the
  SDK's writes. At 3 robots (case 4) both take about 35 us a frame: the process times are equal.
- **Bytes:** a robot's record is 117 B (9 doubles, 4 float32, 2 bools, its id, tags and
  lengths) and an edge's 30 B: 147 B per robot on a ring.
- **The whole log: NOT met** (82 B per robot per logged frame; target 60). Doubles hardly
  compress: zeroing each field in turn and recompressing the state gave x and y 17 B, theta 9,
  v and w 18, the estimates 5 (they agree across robots), the float32 convenience fields 18
  (phi_dot 5, spacing_error 5, edge error 4, phi 4, radius 1), tags and ids about 0; the
  point cloud adds 7. The raw state that must stay double (what `check` reads) comes to about
  49 B, 56 B with the point cloud: 60 B leaves about 4 B for every convenience field, so the
  target would need them dropped or coarsely quantised, which the contract (every field, every
  plot path) excludes. zstd level 3 instead of the writer's level 1 gives about 78 B (-5 %) for
  0.04 s more CPU on this run (level 9: 74 B, 0.5 s more): not taken.
- **The whole process** of the ring (20 M robot-steps): 3.9 s with the log instead of 4.3 s,
  and the log now costs 0.25 s over `--no-log` instead of 0.67 s; the rest is the engine
  (issue 17's 10 M robot-steps/s is the engine's part of the issue, not this one's). Case 4 is
  unchanged, its log 24 % smaller.
- **Reading** (not in the table): `python bench/read_log.py --repeats 5` (issue 15's
  1,000-robot, 200-frame log, now protobuf) gave `ec.read_log` 0.09 s (CPU 0.09 s) instead of
  the 1.22 s (CPU 0.80 s) recorded there for JSON: the fixed layout decodes with a few numpy
  copies per message."""
#: escortctl run with the state in JSON: the writer's other encoding, chosen in the process.
JSON_RUN = ("import sys; from escortctl.log import format as f; f.STATE_ENCODING = 'json'; "
            "from escortctl.cli import app; sys.argv = ['escortctl', *sys.argv[1:]]; app()")


def best(function: Callable[[], object], repeats: int, inner: int = 1) -> tuple[float, float]:
    """The best wall and CPU seconds of ``inner`` calls of ``function``, over ``repeats``."""
    function()
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(inner):
            function()
        walls.append((time.perf_counter() - wall) / inner)
        cpus.append((time.process_time() - cpu) / inner)
    return min(walls), min(cpus)


def processes(commands: dict[str, list[str]], repeats: int) -> dict[str, tuple[float, float]]:
    """The best wall and CPU (user + system of the child) seconds of each command; the
    commands take turns, so that a neighbour's load falls on all of them alike."""
    walls: dict[str, list[float]] = defaultdict(list)
    cpus: dict[str, list[float]] = defaultdict(list)
    for _ in range(repeats):
        for name, command in commands.items():
            start = time.perf_counter()
            child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            _, status, usage = os.wait4(child.pid, 0)
            walls[name].append(time.perf_counter() - start)
            if status != 0:
                raise SystemExit(f"{' '.join(command)} failed: {child.stderr.read().decode()}")
            cpus[name].append(usage.ru_utime + usage.ru_stime)
    return {name: (min(walls[name]), min(cpus[name])) for name in commands}


def channels(log: Path) -> dict[str, tuple[int, int, int, int]]:
    """Per topic: messages, raw bytes, and the bytes of its messages recompressed alone (zstd
    levels 1 and 3, 1 MiB chunks)."""
    import zstandard
    from mcap.reader import make_reader

    streams: dict[str, list[bytes]] = defaultdict(list)
    with log.open("rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            streams[channel.topic].append(message.data)
    found = {}
    for topic, messages in streams.items():
        blob = b"".join(messages)
        sizes = []
        for level in (1, 3):
            compressor = zstandard.ZstdCompressor(level=level)
            sizes.append(sum(len(compressor.compress(blob[k:k + (1 << 20)]))
                             for k in range(0, len(blob), 1 << 20)))
        found[topic] = (len(messages), len(blob), *sizes)
    return found


def encoding_rows(work: Path, repeats: int) -> list[tuple[str, float, float, float, int,
                                                          float, float]]:
    """The per-message figures of the 1,000-robot frame, JSON and protobuf."""
    import orjson

    from escortctl import engine, scenario
    from escortctl.evaluation.measures import geometry
    from escortctl.log.writer import NS, Recorder
    from escortctl.method.graph import incidence

    loaded = scenario.load(work / "ring-1000.yaml", ["simulation.duration=0.2",
                                                       "criteria.after=0.1"])
    problem = loaded.problem
    frames = []
    engine.simulate(problem, on_frame=frames.append, engine="numpy")
    frame = frames[-1]
    g = geometry(frame.pose, frame.v, frame.target, frame.target_velocity, problem.edges.i,
                 problem.edges.j, problem.delta, incidence(problem.edges))
    t_ns = round(frame.step * problem.dt * NS)
    rows = []
    for encoding in ("json", "protobuf"):
        recorder = Recorder(work / f"frame-{encoding}.mcap", loaded, encoding=encoding)
        try:
            if encoding == "json":
                def encode(r=recorder) -> bytes:
                    return orjson.dumps(r._state(frame, g, {"sec": t_ns // NS,
                                                            "nsec": t_ns % NS}))
            else:
                # As the recorder encodes them: a block of frames at a time (a block of
                # recorder.block identical frames, per frame).
                block = recorder.block
                kept = [frame.copy()] * block
                g_block = recorder._geometry(kept)

                def encode(r=recorder, kept=kept, g_block=g_block, block=block) -> bytes:
                    return r._states_protobuf(kept, g_block, [t_ns] * block)[0]
            size = len(encode())
            wall, cpu = best(encode, repeats, 50)
            if encoding == "protobuf":
                wall, cpu = wall / block, cpu / block
            def write(r=recorder) -> None:  # a block of frames, as a run writes them
                for _ in range(r.block):
                    r.write(frame)
                r.flush()

            write_wall, write_cpu = best(write, repeats, 20)
            write_wall, write_cpu = write_wall / recorder.block, write_cpu / recorder.block
        finally:
            recorder.abort()
        rows.append((encoding, wall * 1e3, cpu * 1e3, size / problem.n, size,
                     write_wall * 1e3, write_cpu * 1e3))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="record bench/RESULTS.md")
    options = parser.parse_args()
    load_before = os.getloadavg()
    exe = [sys.executable, "-m", "escortctl"]
    json_exe = [sys.executable, "-c", JSON_RUN]
    with tempfile.TemporaryDirectory(prefix="escortctl-bench-") as folder:
        work = Path(folder)
        ring = work / "ring-1000.yaml"
        ring.write_text(RING.format(n=1000, duration=20, rate=10))
        per_message = encoding_rows(work, options.repeats)
        # Warm the compiled kernel's cache (and the derivatives') once, each variant of the
        # kernel in its own process (one-core for case 4, threaded for the ring).
        for scenario_file in (CASE4, ring):
            subprocess.run([*exe, "run", "-q", str(scenario_file), "--no-log"], check=True,
                           capture_output=True)
        logs = {encoding: work / f"ring-{encoding}.mcap" for encoding in ("json", "protobuf")}
        commands = {}
        for encoding, command in (("json", json_exe), ("protobuf", exe)):
            commands[encoding] = [*command, "run", "-q", str(ring), "-o", str(logs[encoding])]
            commands[f"case 4, {encoding}"] = [*command, "run", "-q", str(CASE4), "-o",
                                               str(work / f"c4-{encoding}.mcap")]
        commands["no log"] = [*exe, "run", "-q", str(ring), "--no-log"]
        runs = processes(commands, options.repeats)
        sizes = {e: path.stat().st_size for e, path in logs.items()}
        breakdown = {e: channels(path) for e, path in logs.items()}
        case4_sizes = {e: (work / f"c4-{e}.mcap").stat().st_size for e in logs}
    robot_frames = 1000 * 201
    load_after = os.getloadavg()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    machine = (f"{platform.machine()}, {os.cpu_count()} cores, Python "
               f"{platform.python_version()}")
    state = {e: breakdown[e]["/escort/state"] for e in logs}
    json_row, proto_row = per_message

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    lines = [
        HEADING, "",
        f"`python bench/state_encoding.py --repeats {options.repeats}` on {machine}; commit "
        f"{commit}; load average {load_before[0]:.1f} at the start, {load_after[0]:.1f} at "
        "the end (the machine is shared: every figure is the best of the repeats, with its "
        "CPU time). The team: "
        "the 1,000-robot ring of `bench/run.py`, 20 s at dt = 1 ms, logged at 10 Hz (201 "
        "frames).", "",
        "| /escort/state | encode a 1,000-robot frame | bytes per robot per message | the "
        "recorder's whole frame (every channel) |", "|---|---|---|---|",
        *(f"| {e} | {w:.3f} ms (CPU {c:.3f}) | {b:.1f} B ({size:,} B) | {ww:.2f} ms (CPU "
          f"{wc:.2f}) |" for e, w, c, b, size, ww, wc in per_message), "",
        "| target | JSON (before) | protobuf | verdict |", "|---|---|---|---|",
        f"| encoding <= 0.5 ms per 1,000-robot frame | {json_row[1]:.3f} ms | "
        f"{proto_row[1]:.3f} ms | {verdict(proto_row[1] <= 0.5)} |",
        f"| /escort/state <= 150 B per robot per message | {json_row[3]:.1f} B | "
        f"{proto_row[3]:.1f} B | {verdict(proto_row[3] <= 150)} |",
        f"| whole log <= 60 B per robot per logged frame | {sizes['json'] / robot_frames:.1f} B "
        f"({sizes['json'] / 1e6:.1f} MB) | {sizes['protobuf'] / robot_frames:.1f} B "
        f"({sizes['protobuf'] / 1e6:.1f} MB) | "
        f"{verdict(sizes['protobuf'] / robot_frames <= 60)} |",
        f"| `escortctl run` of the ring with its log, whole process | "
        f"{runs['json'][0]:.2f} s (CPU {runs['json'][1]:.2f} s) | {runs['protobuf'][0]:.2f} s "
        f"(CPU {runs['protobuf'][1]:.2f} s) | - |",
        f"| ... the same with `--no-log` | {runs['no log'][0]:.2f} s (CPU "
        f"{runs['no log'][1]:.2f} s) | | - |",
        f"| `escortctl run` case 4 (3 robots, 1,001 frames), whole process | "
        f"{runs['case 4, json'][0]:.2f} s (CPU {runs['case 4, json'][1]:.2f} s), "
        f"{case4_sizes['json'] / 1e3:.0f} kB | {runs['case 4, protobuf'][0]:.2f} s (CPU "
        f"{runs['case 4, protobuf'][1]:.2f} s), {case4_sizes['protobuf'] / 1e3:.0f} kB | - |",
        "", "Where the bytes of the ring's log go (each channel's messages recompressed alone, "
        "per robot and logged frame):", "",
        "| channel | JSON raw | JSON zstd 1 | protobuf raw | protobuf zstd 1 | protobuf "
        "zstd 3 |", "|---|---|---|---|---|---|",
        *(f"| `{topic}` | {breakdown['json'][topic][1] / robot_frames:.1f} | "
          f"{breakdown['json'][topic][2] / robot_frames:.1f} | "
          f"{values[1] / robot_frames:.1f} | {values[2] / robot_frames:.1f} | "
          f"{values[3] / robot_frames:.1f} |"
          for topic, values in breakdown["protobuf"].items()),
        "", f"(`/escort/state`: {state['protobuf'][1]:,} B raw in protobuf against "
        f"{state['json'][1]:,} B of JSON.)", "", NOTES, ""]
    text = "\n".join(lines)
    print(text)
    if options.write:
        record_section(HEADING, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
