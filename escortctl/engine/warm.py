"""Compile the kernel in the background, so that a first run need not wait for it (issue 17).

On a machine where the compiled engine has never run, compiling it takes about 34 s idle
(its one-core variant, on this project's machine; about 48 s for the every-core one, which
teams of 512 robots or more run on, 26-28 s once the other is cached) and more on a busy one,
longer than many whole runs take on the numpy engine. So a single ``escortctl run`` with
``--engine auto`` whose numpy run is short (:func:`numpy_is_quicker`) runs on numpy (a team
of a few robots: on the kernel's code as plain Python, :mod:`~escortctl.engine.plain`,
:func:`plain_is_quicker`) and starts ``python -m escortctl.engine.warm [--every-core]``: a
detached process that compiles the variant that run needs into the cache, for the next runs.
A pid file per variant beside the cache (holding the warmer's pid) keeps a second run from
starting another, even one that starts at the same instant (:func:`start`).

When the one-core variant is compiled already (a user who ran small teams first, then a
large one), a large team's run takes it instead, while the every-core one builds here
(:func:`stand_in_is_quicker`): the same run to the bit, at the kernel's speed, not numpy's
(the 1,000-robot ring of ``bench/run.py``, 20 s: about 5 s instead of 26 s).

Runs that would take long on numpy (long runs of large teams, sweeps) compile in the
foreground: they win the compile time back.
"""

from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from escortctl.problem import Problem

#: Seconds per step and per robot-step of the numpy engine, for :func:`numpy_is_quicker`:
#: fitted to case 4 (3 robots, 106 us a step) and the 1,000-robot ring (1.2 ms a step) on
#: this project's 2-core machine (bench/numpy_engine.py, bench/RESULTS.md, 2026-12-16).
NUMPY_STEP = 1.0e-4
NUMPY_ROBOT_STEP = 1.1e-6
#: A run expected to take at most this long on numpy runs there while the kernel compiles:
#: about the compile time of the variant it needs (the one-core one 34 s idle, the
#: every-core one, for teams of PARALLEL_FROM robots or more, 48 s; 2026-12-17, each from an
#: empty cache), which such a run would otherwise wait for first.
QUICK = 40.0
QUICK_EVERY_CORE = 50.0
#: The every-core variant's compile once the one-core variant is cached (they share the
#: passes over the robots): 26-28 s idle, for :func:`stand_in_is_quicker`.
EVERY_CORE_AFTER_ONE_CORE = 28.0
#: Seconds per step and per robot-step of the kernel's variants, by name, for
#: :func:`stand_in_is_quicker`: measured on this project's 2-core machine (2026-12-17) on
#: case 4 (3 robots: 2.2 us a step on one core, 7.6 us on every core, whose threads meet
#: twice a step) and rings of 200-5,000 robots (175-260 ns a robot-step on one core,
#: 116-136 ns on two), rounded up.
KERNEL_STEP = {"one-core": 2.5e-6, "every-core": 8.0e-6}
KERNEL_ROBOT_STEP = {"one-core": 2.6e-7, "every-core": 1.4e-7}


#: Seconds per step and per robot-step of the kernel run as plain Python
#: (:mod:`~escortctl.engine.plain`), for :func:`plain_is_quicker` and what a run says: 104 us
#: a step for case 4 (3 robots), 179 for 5 robots with bodies, 210 for 6 on the AMD machine
#: of 2026-12-17, where the numpy engine took 180-220 us a step for case 4: halved, as that
#: machine's numpy steps are about twice :data:`NUMPY_STEP`, so that the estimates are of one
#: machine.
PLAIN_STEP = 2.0e-6
PLAIN_ROBOT_STEP = 1.8e-5
#: :func:`pace`'s loop on the machine that :data:`NUMPY_STEP` and :data:`PLAIN_STEP` are of:
#: on the AMD machine on 2026-12-18 the loop took 1.04-1.18 ms while a step of case 4 took
#: 110-113 us on the plain kernel and 192-202 us on numpy (ratios 0.095-0.100 and
#: 0.175-0.185 in three rounds each), 1.9 times what those constants give, 56 and 103 us.
REFERENCE_PACE = 5.7e-4


@functools.cache
def pace() -> float:
    """How many times longer than on the machine of :data:`NUMPY_STEP` and
    :data:`PLAIN_STEP` the numpy engine and the plain kernel take here and now (both are
    bound by the interpreter, not by arithmetic): the median of seven Python loops of 20,000
    float additions (8 ms in all on the AMD machine), against :data:`REFERENCE_PACE`. For what
    a run says it will take, on a host whose speed drifts, not for choosing an engine (both
    sides of those comparisons would scale alike). Once a process. (The best of five read
    the host's quickest instant: on the Intel Xeon of 2026-12-18, whose loop took 3.5-8.4 ms
    from one second to the next, first runs announced as 3 s took 7.7 s.)"""
    times = []
    for _ in range(7):
        start = time.perf_counter()
        total = 0.0
        for i in range(20_000):
            total += i * 0.5
        times.append(time.perf_counter() - start)
    return sorted(times)[3] / REFERENCE_PACE


def compile_seconds(problem: Problem) -> float:
    """About how long compiling the kernel's variant that runs ``problem`` takes, idle, on
    the machines of :data:`QUICK` (for choosing an engine: the runs it is weighed against
    scale with the machine alike)."""
    from escortctl.engine.compiled import every_core

    return QUICK_EVERY_CORE if every_core(problem.n) else QUICK


#: :func:`pace` at which compiles take about :data:`QUICK` and :data:`QUICK_EVERY_CORE`. The
#: compile follows the pace only roughly (part of it is LLVM's C++): the one-core variant took
#: 40-45 s on the AMD machine at a pace of about 1.9 (2026-12-18) and 94.5 s on an Intel
#: Xeon at 2.0 GHz at 2.95 (the same day; the every-core one 79.4 s more). 1.5 says 51 s
#: and 79 s for those, within about 20 % of both.
COMPILE_PACE = 1.5


def compile_estimate(problem: Problem, after_one_core: bool = False) -> float:
    """What a notice says the compile of ``problem``'s variant will take here
    (``after_one_core``: the every-core variant's, the one-core one cached,
    :data:`EVERY_CORE_AFTER_ONE_CORE`): at least the idle figure, longer on a machine whose
    :func:`pace` is slower than :data:`COMPILE_PACE` (numba's typing and lowering are
    Python; a notice of "about 40 s" took 95 s on the slow machine above)."""
    idle = EVERY_CORE_AFTER_ONE_CORE if after_one_core else compile_seconds(problem)
    return idle * max(1.0, pace() / COMPILE_PACE)


def numpy_seconds(problem: Problem) -> float:
    """About how long ``problem`` takes on the numpy engine."""
    return problem.steps * (NUMPY_STEP + NUMPY_ROBOT_STEP * problem.size)


def plain_seconds(problem: Problem) -> float:
    """About how long ``problem`` takes on the kernel run as plain Python."""
    return problem.steps * (PLAIN_STEP + PLAIN_ROBOT_STEP * problem.size)


def plain_is_quicker(problem: Problem) -> bool:
    """Whether running ``problem`` on the kernel as plain Python is quicker than on numpy
    (:func:`escortctl.engine.plain.suits`: small teams) and than compiling the kernel first."""
    from escortctl.engine import plain

    return plain.suits(problem) and plain_seconds(problem) < compile_seconds(problem)


def kernel_seconds(problem: Problem, variant: str) -> float:
    """About how long ``problem`` takes on the kernel's ``variant`` (once compiled)."""
    return problem.steps * (KERNEL_STEP[variant] + KERNEL_ROBOT_STEP[variant] * problem.size)


def stand_in_is_quicker(problem: Problem) -> bool:
    """Whether running ``problem`` (a team that needs the every-core variant) on the
    one-core variant, compiled already, is quicker than compiling the every-core one first
    and running on that."""
    return (kernel_seconds(problem, "one-core")
            <= EVERY_CORE_AFTER_ONE_CORE + kernel_seconds(problem, "every-core"))


def numpy_is_quicker(problem: Problem) -> bool:
    """Whether running ``problem`` on numpy is quicker than compiling the kernel's variant
    it needs first."""
    return numpy_seconds(problem) <= compile_seconds(problem)


#: The module a background compile runs (``python -m``), as its command line names it.
COMMAND = "escortctl.engine.warm"


def lock_path(cache_folder: str, every_core: bool = False) -> Path:
    """The lock file of a background compile of the one-core variant (with ``every_core``, of
    the every-core one): in the engine's digest folder
    (:func:`escortctl.engine.digest.cache_directory`), so that every run finds the same one
    whichever folder it names (numba's own, or the digest folder before numba is imported);
    beside ``cache_folder`` when there is no digest folder (where :func:`start` starts no
    compile: nothing would be cached)."""
    from escortctl.engine import digest

    folder = digest.cache_directory()
    return ((folder if folder is not None else Path(cache_folder).parent)
            / ("warming-every-core.pid" if every_core else "warming.pid"))


def warming(cache_folder: str, every_core: bool = False) -> bool:
    """Whether a background compile of the one-core variant (``every_core``: of the
    every-core one) into ``cache_folder`` is running now: its pid file names a live process
    that is a background compile (:func:`_runs_warmer`). Never on Windows (:func:`start`)."""
    if os.name == "nt":
        return False
    try:
        pid = int(lock_path(cache_folder, every_core).read_text())
        os.kill(pid, 0)
    except (OSError, ValueError):
        return False
    return _runs_warmer(pid)


def _runs_warmer(pid: int) -> bool:
    """Whether process ``pid`` is a background compile (its command line names this module),
    where the system says (Linux's ``/proc``; elsewhere, or unreadable: assumed so). A pid
    file can outlive its compile (a reboot, a compile killed outright) and the system give
    its number to another process; until 2026-12-18 such a file meant no compile ever
    started again, while every run said one was building."""
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes()
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (OSError, IndexError):
        return not Path("/proc/self/cmdline").exists()  # (gone meanwhile, or no /proc)
    if state == "Z":  # ended, not yet waited for by its parent (a notebook's, say)
        return False
    # Empty while the process is still exec'ing (start writes the pid file at once): can't
    # tell yet.
    return not command or COMMAND.encode() in command


def start(cache_folder: str, every_core: bool = False) -> bool:
    """Start the background compile of the one-core variant (``every_core``: of the
    every-core one), unless one runs already; False when it cannot start. Two runs that start
    at the same instant start one: each checks for a running one and starts its own holding
    a lock on the folder of the pid file (:func:`_claimed`)."""
    from escortctl.engine import digest

    if digest.cache_directory() is None or os.name == "nt":
        # Nowhere to cache it (a compile would be lost), or Windows, where os.kill(pid, 0),
        # this module's check for a running compile, would stop the process instead.
        return False
    if warming(cache_folder, every_core):
        return True
    try:
        lock = lock_path(cache_folder, every_core)
        lock.parent.mkdir(parents=True, exist_ok=True)
        with _claimed(lock.parent):
            if warming(cache_folder, every_core):  # another run's, started meanwhile
                return True
            child = subprocess.Popen(
                [sys.executable, "-m", COMMAND,
                 *(["--every-core"] if every_core else []), "--lock", str(lock)],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                # (from beside this very package: ``-m`` looks in the current folder first,
                # which may hold another copy of escortctl, a checkout, say)
                cwd=Path(__file__).parent.parent.parent, start_new_session=True)
            written = lock.with_name(f"{lock.name}.{os.getpid()}")
            try:
                written.write_text(str(child.pid))
                os.replace(written, lock)  # whole: a reader never sees half a pid
            finally:
                written.unlink(missing_ok=True)
    except OSError:
        return False
    return True


@contextlib.contextmanager
def _claimed(folder: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``folder`` itself for the body (a few milliseconds: a check,
    a fork, a write), which leaves no file behind. Where there is no ``fcntl``, the folder
    cannot be locked, or another starter has held it for 5 s, no lock: at worst two warmers of
    one variant, which numba's cache locks (:func:`escortctl.engine.jit.hold`) keep from harm.
    (Not ``jit.hold`` itself: importing :mod:`~escortctl.engine.jit` imports numba, which a
    first run decides without, and it waits without end and leaves a lock file.)"""
    try:
        import fcntl

        handle = os.open(folder, os.O_RDONLY)
    except (ImportError, OSError):
        yield
        return
    try:
        deadline = time.monotonic() + 5.0  # a starter stopped inside (^Z) holds no one for long
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.01)
            except OSError:  # a folder that cannot be locked (some network file systems)
                break
        yield
    finally:
        os.close(handle)  # (and with it the lock; the warmer does not inherit it)


def main(argv: list[str] | None = None) -> None:
    """Compile (or load) the one-core kernel variant by running a tiny team; with
    ``--every-core``, the every-core variant instead (a team of :data:`PARALLEL_FROM
    <escortctl.engine.compiled.PARALLEL_FROM>`); ``--lock PATH``: the lock file to remove as
    it ends (:func:`start` passes the one it wrote; without it, :func:`lock_path`'s).

    A short run starts the warmer of the variant it needs (:func:`start`). The test suite
    starts one of each as it begins, so that the two compile on the two cores while its
    first tests wait for them; the every-core one takes its variant's lock before anything
    else, so that a test that needs that variant waits for it rather than compiling it a
    second time. (The functions both variants call are cached: the second process to need
    one loads it.)"""
    from escortctl import engine, interrupts
    from escortctl.engine import compiled, jit

    args = sys.argv[1:] if argv is None else argv
    every_core = "--every-core" in args
    # The lock file the run that started this one wrote (--lock), wherever it put it.
    lock = (Path(args[args.index("--lock") + 1]) if "--lock" in args[:-1]
            else lock_path("", every_core))
    try:
        # SIGTERM (a run's end, pkill, the suite's end) as a KeyboardInterrupt, so that the
        # pid file goes below even then.
        with interrupts.sigterm_as_interrupt(), contextlib.ExitStack() as held:
            if every_core:
                from escortctl.engine import kernel

                held.enter_context(jit.hold(jit.lock_path(kernel.chunk_parallel)))
            n = compiled.PARALLEL_FROM if every_core else 5
            engine.simulate(_ring(n).problem, engine="compiled")
    finally:
        # Gone with this process: a pid the system later gives another process must not
        # read as a compile still running (runs would keep taking numpy for nothing).
        done(os.getpid(), lock)


def _ring(n: int) -> Any:
    """A ring of n robots for two steps: the smallest run that needs the kernel."""
    from escortctl import scenario

    ring = ("name: warm\nrobots: {count: " + str(n) + ", seed: 1, box: [-50, 50, -50, 50]}\n"
            "graph: {topology: ring}\ntarget:\n  trajectory: {x: 0, y: 0}\n"
            "  links: {r1: 1.0}\n"
            "mission: {radius: 40, angular_velocity: 0.5, spacing: even}\n"
            "control: {h: {kind: tanh, gain: 0.2}}\n"
            "simulation: {duration: 0.002, dt: 0.001}\n")
    return scenario.load_bytes(ring.encode(), "warm.yaml")


def done(pid: int, path: Path) -> None:
    """Remove the background compile's lock file ``path`` if it names ``pid``."""
    try:
        if int(path.read_text()) == pid:
            path.unlink()
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:  # stopped (its pid file is gone): the code a shell would give
        from escortctl import interrupts

        sys.exit(143 if interrupts.received_sigterm() else 130)
