"""Benchmarks of issue 6's targets: `python bench/run.py [--quick] [--skip-large] [--write]`.

Runs every target on this machine, prints a table, and with --write records it in
bench/RESULTS.md with the machine, date and commit. Also times a naive per-robot Python loop of
one step as the baseline, and profiles the engine step.
"""

from __future__ import annotations

import argparse
import compileall
import cProfile
import datetime as dt
import io
import math
import os
import platform
import pstats
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CASE4 = ROOT / "scenarios" / "paper" / "case-4.yaml"

RING = """name: ring-{n}
robots: {{count: {n}, seed: 1, box: [-50, 50, -50, 50]}}
graph: {{topology: ring}}
target:
  trajectory: {{x: 0.5*t, y: 0}}
  links: {{r1: 1.0}}
mission: {{radius: 40, angular_velocity: 0.5, spacing: even}}
control: {{h: {{kind: tanh, gain: 0.2}}}}
simulation: {{duration: {duration}, dt: 0.001, log_rate: {rate}}}
"""


def cpu_model() -> str:
    """The processor's name as Linux reports it (``model name`` in /proc/cpuinfo), with its
    clock when the name leaves it out; the platform's processor string elsewhere."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown processor"
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    fields = {key.strip(): value.strip() for key, value in fields.items()}
    name = fields.get("model name", platform.processor() or "unknown processor")
    clock = fields.get("cpu MHz")
    if clock and "GHz" not in name:
        name += f" at {float(clock) / 1000:.2f} GHz"
    return name


def median_time(command: list[str], repeats: int, cwd: Path) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, cwd=cwd, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def peak_memory_of(command: list[str], cwd: Path) -> tuple[float, float]:
    """(wall seconds, peak RSS in GiB) of a child process."""
    start = time.perf_counter()
    child = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    if status != 0:
        raise SystemExit(f"{' '.join(command)} failed: {child.stderr.read().decode()}")
    return time.perf_counter() - start, usage.ru_maxrss / 2**20


def stop_warmer(cache: Path) -> None:
    """Stop the background compile a first run started under ``cache`` (its pid is in the lock
    file, :func:`escortctl.engine.warm.lock_path`), and wait for it, so that it does not load
    the next measurement."""
    for lock in cache.rglob("warming*.pid"):
        try:
            pid = int(lock.read_text())
            os.killpg(pid, signal.SIGTERM)  # its own session (start_new_session)
        except (OSError, ValueError):
            continue
        for _ in range(200):
            try:
                os.kill(pid, 0)
            except OSError:
                break
            time.sleep(0.05)


def first_runs(command: list[str], cwd: Path, repeats: int,
               env: dict[str, str] | None = None) -> list[tuple[float, float]]:
    """(wall s, CPU s of the process) of ``command`` run as the first run after a fresh
    install, ``repeats`` times: empty derivative and kernel caches (``ESCORTCTL_CACHE``,
    ``NUMBA_CACHE_DIR``), background compiles on (the detached compile is stopped after each
    run; its CPU is not counted, its share of the cores is)."""
    runs = []
    for k in range(repeats):
        fresh = Path(tempfile.mkdtemp(prefix=f"escortctl-fresh-{k}-"))
        first = {**(env or os.environ), "ESCORTCTL_CACHE": str(fresh / "escortctl"),
                 "NUMBA_CACHE_DIR": str(fresh / "numba"), "ESCORTCTL_BACKGROUND_COMPILE": "1"}
        start = time.perf_counter()
        try:
            child = subprocess.Popen(command, cwd=cwd, env=first, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)
            _, status, usage = os.wait4(child.pid, 0)
            wall = time.perf_counter() - start
            if status != 0:
                raise SystemExit(f"{' '.join(command)} failed: {child.stderr.read().decode()}")
            runs.append((wall, usage.ru_utime + usage.ru_stime))
        finally:
            stop_warmer(fresh)
    return runs


def first_large_runs(command: list[str], small: list[str], cwd: Path,
                     repeats: int) -> list[float]:
    """Wall s of ``command`` (a large team) run first after ``small`` (case 4, compiled in
    the foreground) on a fresh install, ``repeats`` times: the kernel's one-core variant is
    built, the every-core one the team needs is not, so the one-core one stands in while
    the other builds in the background (stopped after each run)."""
    runs = []
    for k in range(repeats):
        fresh = Path(tempfile.mkdtemp(prefix=f"escortctl-large-{k}-"))
        first = {**os.environ, "ESCORTCTL_CACHE": str(fresh / "escortctl"),
                 "NUMBA_CACHE_DIR": str(fresh / "numba"), "ESCORTCTL_BACKGROUND_COMPILE": "0"}
        try:
            subprocess.run([*small, "--engine", "compiled"], cwd=cwd, env=first, check=True,
                           capture_output=True)
            first["ESCORTCTL_BACKGROUND_COMPILE"] = "1"
            start = time.perf_counter()
            done = subprocess.run(command, cwd=cwd, env=first, check=True, capture_output=True,
                                  text=True)
            runs.append(time.perf_counter() - start)
            if "variant standing in" not in done.stdout:
                raise SystemExit(f"{' '.join(command)}: the one-core variant did not stand "
                                 f"in:\n{done.stdout[-500:]}{done.stderr[-500:]}")
        finally:
            stop_warmer(fresh)
    return runs


def naive_step(pose, estimate, velocity, acceleration, neighbours, delta, gains):
    """One step of the control law, robot by robot in plain Python: the baseline."""
    R, w_d, k1, k2, k3, h0 = gains
    n = len(pose)
    phi = [math.atan2(pose[i][1] - estimate[i][1], pose[i][0] - estimate[i][0])
           for i in range(n)]
    out = []
    for i in range(n):
        x, y, th = pose[i]
        dx, dy = x - estimate[i][0], y - estimate[i][1]
        r = math.hypot(dx, dy)
        c, s_ = math.cos(phi[i]), math.sin(phi[i])
        ux, uy = velocity[i]
        psi, bphi = ux * c + uy * s_, uy * c - ux * s_
        e = 0.0
        for j, d in zip(neighbours[i], delta[i], strict=True):
            e += (phi[i] - phi[j] - d + math.pi) % (2 * math.pi) - math.pi
        h = h0 * math.tanh(e)
        a_ = -k1 * (r - R) + psi
        b_ = R * (w_d - h) + bphi
        v = math.hypot(a_, b_)
        beta = math.atan2(b_, a_)
        alpha = th - phi[i]
        sdev = (alpha - beta + math.pi) % (2 * math.pi) - math.pi
        g = (math.cos(alpha) * (1 - math.cos(sdev)) - math.sin(alpha) * math.sin(sdev)) / (
            sdev if sdev else 1.0)
        phi_rate = (v * math.sin(alpha) - bphi) / r
        out.append((v, phi_rate - k2 * sdev - k3 * v * g * (r - R)))
    return out


BREAKDOWN = """
import time
t0 = time.perf_counter()
import escortctl.cli
t1 = time.perf_counter()
from escortctl import engine
from escortctl import run as runner
from escortctl.log import writer as recorder
from escortctl import scenario
import foxglove, rich.console
t2 = time.perf_counter()
loaded = scenario.load({case4!r})
t3 = time.perf_counter()
import numba
t4 = time.perf_counter()
engine.simulate(scenario.load({case4!r}, ["simulation.duration=0.001",
                                           "criteria.after=0"]).problem)
t5 = time.perf_counter()
import pathlib
runner.run(loaded, pathlib.Path({log!r}))
t6 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
"""


def separation_cost(problem, variant: str, rounds: int) -> tuple[float, float]:
    """(M robot-steps/s with the separation measure, without it) of the compiled engine alone
    on ``problem``, on its ``variant``: the best of ``rounds`` runs of each, taking turns
    after a warm-up of each (the best is the run least disturbed by the shared machine).
    Without it, ``KernelParams.separation`` is off: the same run, unmeasured
    (``tests/test_kernel.py`` checks that nothing else changes)."""
    from escortctl import engine
    from escortctl.engine import compiled

    real = compiled.kernel_params
    bare = lambda p: real(p)._replace(separation=False)  # noqa: E731
    best = {True: 0.0, False: 0.0}
    work = problem.steps * problem.n
    try:
        for round_ in range(rounds + 1):  # (the first round warms both up: not counted)
            for measured in (True, False):
                compiled.kernel_params = real if measured else bare
                start = time.perf_counter()
                engine.simulate(problem, engine="compiled", variant=variant)
                if round_ > 0:
                    best[measured] = max(best[measured], work / (time.perf_counter() - start))
    finally:
        compiled.kernel_params = real
    return best[True] / 1e6, best[False] / 1e6


def log_rows(work: Path, log: Path, n: int, frames: int,
             repeats: int) -> list[tuple[str, str, str, str]]:
    """The log's rows of issue 17's section 3, on the ring's 20 s log (``log``, ``frames``
    logged frames of ``n`` robots): one ``/escort/state`` message's encoding and bytes per
    robot (protobuf, JSON beside it: ``bench/state_encoding.py``'s measure), the whole log's
    bytes per robot and logged frame, and ``ec.read_log`` of it."""
    from state_encoding import encoding_rows  # bench/state_encoding.py (bench/ is on the path)

    import escortctl as ec

    (ring := work / "ring-1000.yaml").write_text(RING.format(n=n, duration=20, rate=10))
    measured = {row[0]: row for row in encoding_rows(work, repeats)}
    proto, json = measured["protobuf"], measured["json"]
    whole = log.stat().st_size / (n * frames)
    reads = []
    for _ in range(repeats):
        start = time.perf_counter()
        ec.read_log(log)
        reads.append(time.perf_counter() - start)
    read = statistics.median(reads)
    ring.unlink()
    return [
        ("3e. `/escort/state` encoding of a 1,000-robot frame (protobuf; JSON, the encoding "
         "before issue 17, beside it)", f"{proto[1]:.3f} ms (JSON {json[1]:.2f} ms)",
         "<= 0.5 ms", verdict_of(proto[1] <= 0.5)),
        ("3b. `/escort/state` bytes per robot per message", f"{proto[3]:.1f} B (JSON "
         f"{json[3]:.1f} B)", "<= 150 B", verdict_of(proto[3] <= 150)),
        (f"3l. the whole log of row 3 per robot and logged frame ({frames} frames)",
         f"{whole:.1f} B ({log.stat().st_size / 1e6:.1f} MB)", "<= 60 B",
         verdict_of(whole <= 60)),
        (f"3r. `ec.read_log` of row 3's log ({n:,} robots x {frames} frames)", f"{read:.2f} s",
         "< 1 s", verdict_of(read < 1)),
    ]


def verdict_of(ok: bool) -> str:
    return "met" if ok else "NOT met"


def best_rate(function, work: float, repeats: int) -> float:
    """Median of ``work`` / seconds over ``repeats`` calls (after one warm-up call)."""
    function()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        rates.append(work / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--skip-large", action="store_true", help="skip n = 100,000")
    parser.add_argument("--write", action="store_true", help="record bench/RESULTS.md")
    args = parser.parse_args()
    repeats = 1 if args.quick else 5
    exe = [sys.executable, "-m", "escortctl"]
    rows: list[tuple[str, str, str, str]] = []
    work = Path(tempfile.mkdtemp(prefix="escortctl-bench-"))

    verdict = verdict_of
    # Python's bytecode of escortctl, as an install or a first import writes it: where
    # PYTHONDONTWRITEBYTECODE is set (this project's machine sets it), a module edited since
    # its .pyc was written is compiled again in every process (0.1-0.3 s of case 4's).
    compileall.compile_dir(ROOT / "escortctl", quiet=1)
    # Warm the caches (derivatives, compiled kernel) once, as a second run would find them:
    # with --engine compiled and no background compiles, which compiles the variant a run
    # needs in the foreground (auto would take numpy on a machine without the kernel, and a
    # large team the one-core variant, leaving the one they need compiling beside the
    # measurements).
    foreground = {**os.environ, "ESCORTCTL_BACKGROUND_COMPILE": "0"}
    subprocess.run([*exe, "run", "-q", str(CASE4), "-o", str(work / "c4.mcap"), "--engine",
                    "compiled"], cwd=work, env=foreground, check=True, capture_output=True)
    t = median_time([*exe, "run", "-q", str(CASE4), "-o", str(work / "c4.mcap")], repeats, work)
    rows.append(("1. run case 4 (20 s, dt 1e-3, log 50 Hz), whole process", f"{t:.2f} s",
                 "<= 1.0 s", verdict(t <= 1.0)))
    t_numpy = median_time([*exe, "run", "-q", str(CASE4), "-o", str(work / "c4n.mcap"),
                           "--engine", "numpy"], 1 if args.quick else 3, work)
    rows.append(("1'. the same with --engine numpy (the reference)", f"{t_numpy:.2f} s", "-",
                 "-"))

    def first_run_row(label: str, file: Path, log: str) -> tuple[str, str, str, str]:
        firsts = first_runs([*exe, "run", "-q", str(file), "-o", str(work / log)], work,
                            1 if args.quick else 3)
        t = statistics.median(w for w, _ in firsts)
        return (label, f"{t:.2f} s (CPU {statistics.median(c for _, c in firsts):.2f} s)",
                "<= 4 s", verdict(t <= 4))

    rows.append(first_run_row(
        "1''. the first run of case 4 after a fresh install (empty caches: the kernel as "
        "plain Python while it compiles in the background), whole process", CASE4, "c4f.mcap"))
    # A first run of a new kind of scenario: six robots, above the plain kernel's reach
    # (engine/plain.py), so the numpy engine runs it while the kernel compiles.
    rows.append(first_run_row(
        "1'''. the first run of ring-6 (6 robots, 30 s, dt 1e-3) after a fresh install (the "
        "numpy engine while the kernel compiles), whole process",
        ROOT / "scenarios" / "examples" / "ring-6.yaml", "r6f.mcap"))
    t = median_time([*exe, "--help"], 5, work)
    rows.append(("2a. escortctl --help", f"{t:.2f} s", "<= 0.3 s", verdict(t <= 0.3)))
    t = median_time([*exe, "validate", str(CASE4)], 5, work)
    rows.append(("2b. escortctl validate case-4.yaml", f"{t:.2f} s", "<= 0.3 s",
                 verdict(t <= 0.3)))

    from escortctl import engine, scenario
    from escortctl import run as runner

    # Issue 17's figure: a whole process over a 20 s simulation (20 M robot-steps), log 10 Hz.
    long_ring = work / "ring-1000-20s.yaml"
    long_ring.write_text(RING.format(n=1000, duration=20, rate=10))
    run_ring = [*exe, "run", "-q", str(long_ring), "-o", str(work / "ring20.mcap")]
    subprocess.run([*run_ring, "--engine", "compiled"], cwd=work, env=foreground, check=True,
                   capture_output=True)  # warm the caches (as above)
    t = median_time(run_ring, 1 if args.quick else 3, work)
    rate = 20_000 * 1000 / t
    rows.append(("3. ring n = 1,000, 20 s, dt 1e-3, log 10 Hz: `escortctl run`, whole process",
                 f"{rate / 1e6:.2f} M robot-steps/s ({t:.2f} s)", ">= 10 M",
                 verdict(rate >= 10e6)))
    rows += log_rows(work, work / "ring20.mcap", 1000, 201, repeats)
    firsts = first_large_runs(run_ring, [*exe, "run", "-q", str(CASE4), "-o",
                                         str(work / "c4s.mcap")], work, 1 if args.quick else 2)
    rows.append(("3+. the same, its first run after case 4 on a fresh install (the one-core "
                 "variant standing in while the every-core one builds)",
                 f"{statistics.median(firsts):.2f} s", "no wait for the compile", "-"))
    ring = work / "ring-1000.yaml"
    ring.write_text(RING.format(n=1000, duration=2, rate=10))
    loaded = scenario.load(ring)
    steps_work = loaded.problem.steps * 1000
    in_process = best_rate(lambda: runner.run(loaded, work / "ring.mcap"), steps_work, repeats)
    rows.append(("3*. ring n = 1,000, 2 s, log 10 Hz, in one process (`run.run`: no start-up)",
                 f"{in_process / 1e6:.2f} M robot-steps/s", "-", "-"))
    engine_rate = best_rate(lambda: engine.simulate(loaded.problem), steps_work, repeats)
    rows.append(("3'. the same, engine alone (no log)", f"{engine_rate / 1e6:.2f} M robot-steps/s",
                 "-", "-"))
    numpy_rate = best_rate(lambda: engine.simulate(loaded.problem, engine="numpy"), steps_work,
                           1 if args.quick else 2)
    rows.append(("3''. the same, numpy engine alone", f"{numpy_rate / 1e6:.2f} M robot-steps/s",
                 "-", "-"))
    # The separation measure's cost: the engine alone with and without it, 10 s of the ring.
    ten = work / "ring-1000-10s.yaml"
    ten.write_text(RING.format(n=1000, duration=10, rate=10))
    problem = scenario.load(ten).problem
    for variant, where in (("one-core", "one core"), ("every-core", "two threads")):
        with_it, without = separation_cost(problem, variant, 1 if args.quick else 3)
        cost = without / with_it - 1.0
        rows.append((f"3s. the separation measure's cost, ring n = 1,000, 10 s, engine alone, "
                     f"{where} ({with_it:.2f} M robot-steps/s with it, {without:.2f} M without)",
                     f"+{100 * cost:.0f} %", "<= 10 %", verdict(cost <= 0.10)))

    if not args.skip_large:
        big = work / "ring-100000.yaml"
        big.write_text(RING.format(n=100_000, duration=2, rate=5))
        wall, memory = peak_memory_of([*exe, "run", "-q", str(big), "-o", str(work / "big.mcap"),
                                       "--max-log-size", "100GB"], work)
        rows.append(("4. ring n = 100,000, 2 s, log 5 Hz, whole process", f"{wall:.1f} s, "
                     f"{memory:.2f} GiB", "<= 30 s, <= 8 GiB",
                     verdict(wall <= 30 and memory <= 8)))
        # Issue 14: a large team validates quickly (the Lemma-1 check and lambda_2 sparse), an
        # oversized one is refused at its line before any matrix is built.
        t = median_time([*exe, "validate", str(big)], repeats, work)
        rows.append(("4'. escortctl validate, ring n = 100,000", f"{t:.2f} s", "<= 2 s",
                     verdict(t <= 2)))
        huge = work / "ring-10000000.yaml"
        huge.write_text(RING.format(n=10_000_000, duration=2, rate=5))
        start = time.perf_counter()
        refused = subprocess.run([*exe, "validate", str(huge)], cwd=work, capture_output=True)
        t = time.perf_counter() - start
        rows.append(("4''. escortctl validate, ring n = 10,000,000 (refused: above 1,000,000)",
                     f"{t:.2f} s", "<= 1 s", verdict(t <= 1 and refused.returncode == 1)))

    sweep_file = ROOT / "sweeps" / "case-4-poses.yaml"
    out = work / "sweep"
    start = time.perf_counter()
    subprocess.run([*exe, "sweep", str(sweep_file), "-o", str(out), "-q", "-j", "2",
                    "--keep-logs", "none"], cwd=work, check=True, capture_output=True)
    wall = time.perf_counter() - start
    rows.append(("5. 1,000 trials of case 4 (random poses, 20 s each): `escortctl sweep "
                 "sweeps/case-4-poses.yaml -j 2`, whole process", f"{wall:.1f} s",
                 "<= 30 s", verdict(wall <= 30)))

    # The naive baseline against one vectorised step at n = 1,000.
    problem = loaded.problem
    n = problem.n
    neighbours = [[] for _ in range(n)]
    deltas = [[] for _ in range(n)]
    for i, j, d in zip(problem.edges.i, problem.edges.j, problem.delta, strict=True):
        neighbours[i].append(j)
        deltas[i].append(d)
        neighbours[j].append(i)
        deltas[j].append(-d)
    poses = problem.initial_pose.tolist()
    zeros = [[0.0, 0.0]] * n
    g = problem.gains
    gains = (g.radius, g.angular_velocity, g.k1, g.k2, g.k3, g.h_gain)
    start = time.perf_counter()
    for _ in range(5):
        naive_step(poses, zeros, zeros, zeros, neighbours, deltas, gains)
    naive = 5 * n / (time.perf_counter() - start)
    rows.append(("baseline: naive per-robot Python loop of the control law (n = 1,000)",
                 f"{naive / 1e6:.3f} M robot-steps/s", "-",
                 f"compiled engine {engine_rate / naive:.0f}x, numpy engine "
                 f"{numpy_rate / naive:.1f}x faster (both with estimator and TD)"))

    profiled = scenario.load(ring, ["simulation.duration=0.3"]).problem
    profile = cProfile.Profile()
    profile.enable()
    engine.simulate(profiled, engine="numpy")
    profile.disable()
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(12)
    lines = [line for line in text.getvalue().splitlines() if line.strip()]
    start_at = next(k for k, line in enumerate(lines) if "ncalls" in line)
    profile_text = "\n".join(lines[start_at:start_at + 13])

    parts = []
    for _ in range(3):
        start = time.perf_counter()
        inside = subprocess.run([sys.executable, "-c", BREAKDOWN.format(
            case4=str(CASE4), log=str(work / "b.mcap"))], capture_output=True, text=True,
            check=True).stdout.split()
        whole = time.perf_counter() - start
        parts.append([*inside, whole - sum(float(x) for x in inside)])
    seconds = [statistics.median(float(p[k]) for p in parts) for k in range(7)]
    names = ["import the command line (typer)",
             "import validation, runner, recorder (numpy, pydantic, foxglove, rich)",
             "validate case 4 (derivatives from the cache)", "import numba",
             "first kernel call: numba's runtime set-up and its cache load",
             "simulate 20,000 steps and write 1,001 frames",
             "the interpreter's start and its teardown at exit (which `escortctl` skips, "
             "escortctl.process.run_and_exit)"]
    breakdown = "\n".join(f"| {name} | {sec:.3f} s |" for name, sec in
                          zip(names, seconds, strict=True))

    width = max(len(r[0]) for r in rows)
    table = [f"| {'target':<{width}} | measured | target | verdict |",
             f"|{'-' * (width + 2)}|---|---|---|"]
    table += [f"| {a:<{width}} | {b} | {c} | {d} |" for a, b, c, d in rows]
    print("\n".join(table))
    print("\nwhere case 4's whole-process time goes (medians of 3, in one process):\n")
    print(breakdown)
    print("\nprofile of the numpy engine step (ring, n = 1,000, 300 steps), by own time:\n")
    print(profile_text)
    if args.write:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip()
        machine = (f"{cpu_model()} ({platform.machine()}), {os.cpu_count()} cores, Python "
                   f"{platform.python_version()}, numpy {np.__version__}")
        results = ROOT / "bench" / "RESULTS.md"
        # The other benchmarks' sections (each "## ..." after "Where the time goes") stay.
        old = results.read_text() if results.exists() else ""
        head_end = old.find("\n## ", old.find("## Where the time goes") + 1)
        kept = old[head_end:] if "## Where the time goes" in old and head_end >= 0 else ""
        results.write_text(
            f"# Benchmark results\n\n`python bench/run.py` on {machine}; "
            f"{dt.date.today().isoformat()}, commit {commit}. Medians of {repeats} runs "
            "(the machine's timings vary by 10-20 % from run to run).\n\n" + "\n".join(table)
            + "\n\n## Where the time goes\n\nCase 4 as a whole process, in stages (one "
            "process, medians of 3):\n\n| stage | time |\n|---|---|\n" + breakdown
            + "\n\nThe numpy engine's step at n = 1,000 (cProfile, 300 steps, by own time); "
            "the compiled kernel fuses all of it into one loop:\n\n```text\n" + profile_text
            + "\n```\n" + kept)
    return 0


if __name__ == "__main__":
    sys.exit(main())
