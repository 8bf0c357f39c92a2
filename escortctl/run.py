"""Run a validated scenario: the engine, wired to the log writer and the judgement.

This is the glue between the blocks (engine -> log writer, engine -> evaluation); the engine
knows nothing of files and the writer nothing of control. It also holds the rules checked
before a run starts (:func:`prepare_log`), which ``escortctl run``, ``check`` and ``sweep``
share: where a run's log may go (never over its scenario: :mod:`escortctl.files`), how large
it may be, and how much work the run is (:func:`work`, bounded by ``--max-work``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from escortctl import files, interrupts
from escortctl.engine import Event, Frame, Result, choose_engine, plain, simulate
from escortctl.evaluation.judged import Judged, Mission, judge
from escortctl.evaluation.measures import Measures, Verdict
from escortctl.evaluation.samples import Collector, Samples, every_step
from escortctl.log.destination import estimated_size
from escortctl.log.writer import Recorder
from escortctl.problem import Problem
from escortctl.scenario import LoadedScenario

#: Where a run's log goes when no destination is given: runs/<scenario name>.mcap.
LOG_FOLDER = Path("runs")
#: Most work a run (or a sweep) may be without ``--max-work``, in robot-steps (:func:`work`):
#: about 17 minutes on the compiled engine (10 M robot-steps per second), an hour on numpy.
MAX_WORK = 1e10
#: A step costs at least what this many robots do (the per-step overhead of either engine):
#: 2e9 steps of 3 robots are hours of work, not 6e9 robot-steps' worth of seconds.
STEP_COST = 100
#: Robot-steps per second of the compiled engine, for the time in a refusal (bench/RESULTS.md).
WORK_RATE = 1e7


class RefusedError(Exception):
    """A run refused before it starts (its log's destination or size); the message is the one
    line to print."""


class OptionError(files.UsageError):
    """Options that do not fit together or a value that is not one (a usage error)."""


class SizeError(OptionError):
    """A log size limit that is not a size such as 500MB or 4GB (a usage error)."""


@dataclass(frozen=True)
class Separation:
    """How close two robots came over every step of the run (the engine's own measure)."""

    gap: float  # m, |q_i - q_j| - r_i - r_j at the closest
    pair: tuple[str, str]
    time: float  # s, the first step it was reached
    contacts: int  # times a pair came into contact (gap < 0)

    @classmethod
    def of(cls, result: Result, ids: Sequence[str]) -> Separation | None:
        """Batch member 0's, from the engine's result (None for a lone robot)."""
        if (result.min_gap is None or result.min_gap_pair is None or result.min_gap_time is None
                or not np.isfinite(result.min_gap[0])):
            return None
        i, j = result.min_gap_pair[0].tolist()
        contacts = 0 if result.contacts is None else int(result.contacts[0])
        return cls(float(result.min_gap[0]), (ids[i], ids[j]), float(result.min_gap_time[0]),
                   contacts)


@dataclass(frozen=True)
class Report:
    """What a run did: how it ended, its peaks and timing, and its judgement."""

    file: str  # the scenario file
    problem: Problem
    log_path: Path | None
    status: str  # completed | failed | interrupted
    reason: str
    steps: int
    wall_time: float
    peak_speed: np.ndarray  # (n,)
    peak_turn_rate: np.ndarray  # (n,)
    judged: Judged
    saturated_steps: np.ndarray | None = None  # (n,)
    events: list[Event] = field(default_factory=list)
    engine: str = "numpy"  # the engine that ran: numpy | compiled
    replaced: bool = False  # the log was written over an earlier file
    separation: Separation | None = None  # over every step; None for a lone robot
    compile_time: float = 0.0  # s of wall_time spent compiling the engine (a first run)
    #: The compiled engine's variant when it stood in for the one the team's size picks
    #: (:func:`_stand_in`), else None.
    stand_in: str | None = None
    #: (n,) m: each robot's closest approach to another over every step (the engine's; None
    #: when not measured).
    closest_approach: np.ndarray | None = None
    #: The compiled engine's kernel ran as plain Python, while it compiles in the background
    #: (a first run of a small team: :mod:`escortctl.engine.plain`).
    plain: bool = False

    @property
    def samples(self) -> Samples:
        return self.judged.samples

    @property
    def measures(self) -> Measures:
        return self.judged.measures

    @property
    def verdicts(self) -> list[Verdict]:
        return self.judged.verdicts

    @property
    def steps_per_second(self) -> float:
        """Steps per second of the simulation alone (not the engine's compilation)."""
        simulating = self.wall_time - self.compile_time
        return self.steps / simulating if simulating > 0 else float("inf")

    @property
    def passed(self) -> bool:
        return self.status == "completed" and self.judged.passed


def overrides_tag(overrides: Sequence[str]) -> str:
    """Eight hex digits naming a list of ``--set`` settings ("" for none): runs with different
    overrides get different default logs, and the same settings in another order the same
    one, when the order cannot matter (no path is another's, or inside it)."""
    if not overrides:
        return ""
    return hashlib.sha256("\n".join(canonical_settings(overrides)).encode()).hexdigest()[:8]


def canonical_settings(overrides: Sequence[str]) -> list[str]:
    """``--set`` settings as one list whatever the order they were given in, when the order
    cannot matter: each path as the loader reads it (``robots.00.x`` is ``robots.0.x``), and
    sorted unless a path is another's, or inside it (then the later one wins, as given)."""
    pairs = []
    for text in overrides:
        dotted, _, value = text.partition("=")
        parts = [str(int(p)) if p.strip().isdigit() else p.strip()
                 for p in dotted.strip().split(".")]
        pairs.append((".".join(parts), value.strip()))
    paths = [path + "." for path, _ in pairs]  # (a path is q's, or inside it: q startswith p)
    if not any(p.startswith(q) or q.startswith(p) for k, p in enumerate(paths)
               for q in paths[k + 1:]):
        pairs.sort()
    return [f"{path}={value}" for path, value in pairs]


def default_log_path(name: str, overrides: Sequence[str] = (), kind: str = "") -> Path:
    """runs/<name>.mcap, the log of scenario ``name`` when no destination is given; with
    ``--set`` overrides runs/<name>-<tag>.mcap (:func:`overrides_tag`). ``kind`` goes before
    the suffix (``check`` writes runs/<name>.check.mcap, never over a log of ``run``)."""
    tag = overrides_tag(overrides)
    return LOG_FOLDER / (name + (f"-{tag}" if tag else "") + (f".{kind}" if kind else "")
                         + ".mcap")


def work(problem: Problem, runs: int = 1, calls: int = 1) -> float:
    """The work of simulating ``problem`` ``runs`` times in ``calls`` engine calls (a sweep
    batches trials), in robot-steps: steps x (runs x robots + calls x :data:`STEP_COST`), the
    robots counting their edges (:attr:`~escortctl.problem.Problem.size`)."""
    return float(problem.steps) * (runs * problem.size + calls * STEP_COST)


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("hours", 3600.0), ("minutes", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def check_work(file: str, problem: Problem, limit: float, runs: int = 1, calls: int = 1,
               ) -> None:
    """Raise :class:`RefusedError` when :func:`work` is above ``limit`` (``--max-work``)."""
    amount = work(problem, runs, calls)
    if amount <= limit:
        return
    what = (f"{problem.steps:.3g} steps of {problem.n} robots" if runs == 1 else
            f"{runs} trials of {problem.steps:.3g} steps of {problem.n} robots")
    rate, where = WORK_RATE, "the compiled engine"
    raise RefusedError(
        f"{file}: {what} is about {amount:.2g} robot-steps of work (roughly "
        f"{_duration(amount / rate)} on {where}), more than --max-work "
        f"{limit:.3g}; use {'fewer trials, ' if runs > 1 else ''}a larger simulation.dt (now "
        f"{problem.dt:g} s) or a shorter simulation.duration (now {problem.duration:g} s), or "
        "raise --max-work")


def refuse_special(path: Path, advice: str = "give the path of a file to write") -> None:
    """Logs are replaced atomically by renaming; never rename over a device or a link."""
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise RefusedError(f"{path}: is not a regular file; {advice}")


def parse_size(text: str) -> int:
    """Bytes in ``text`` such as 500MB, 4GB or 1.5GiB; raise :class:`SizeError`."""
    match = re.fullmatch(r"\s*([0-9.]+)\s*([kKmMgGtT]?)(i?)[bB]?\s*", text)
    try:
        if not match:
            raise ValueError(text)
        number, unit, binary = match.groups()
        base = 1024 if binary else 1000
        return int(float(number) * base ** " kmgt".index(unit.lower() or " "))
    except (ValueError, OverflowError):
        raise SizeError(f"--max-log-size {text}: expected a size such as 500MB or 4GB") from None


def human(size: float) -> str:
    """A byte count with three significant digits and a decimal unit: 2.1 GB."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if size < 1000 or unit == "TB":
            return f"{size:.3g} {unit}"
        size /= 1000
    return f"{size:.3g} TB"


def prepare_log(loaded: LoadedScenario, output: Path | None, max_size: str = "2GB", *,
                log: bool = True, max_work: float = MAX_WORK) -> Path | None:
    """The destination of ``loaded``'s log (None with ``log=False``: ``--no-log``), checked
    before anything is simulated or written.

    ``output`` None means :func:`default_log_path` (with the scenario's overrides), whose
    folder is created. Raise :class:`RefusedError` for a run of more than ``max_work``
    (:func:`check_work`), a destination that is not a file in an existing folder, or a log
    that would exceed ``max_size`` or the free space; :class:`SizeError` when ``max_size`` is
    not a size, :class:`OptionError` for ``output`` with ``log=False`` and
    :class:`~escortctl.files.SameFileError` for a destination that is the scenario itself.
    """
    parse_size(max_size)
    if not log and output is not None:
        raise OptionError(f"-o {output} and --no-log: choose one (--no-log writes no log)")
    check_work(loaded.file, loaded.problem, max_work)
    if not log:
        return None
    destination = output if output is not None else default_log_path(loaded.problem.name,
                                                                      loaded.overrides)
    files.refuse_same_files([("the scenario", Path(loaded.file))],
                            [("-o" if output is not None else "the log", destination)])
    if output is None:
        try:
            destination.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RefusedError(f"{destination.parent}: cannot create the log directory: "
                               f"{exc.strerror or exc}") from None
    elif not destination.parent.is_dir():
        raise RefusedError(f"{destination}: {destination.parent} " + (
            "is not a directory" if destination.parent.exists() else
            "does not exist (create it first: only runs/, the default, is made)"))
    if destination.is_dir():
        raise RefusedError(f"{destination}: is a directory; give a file name such as run.mcap")
    refuse_special(destination)
    _check_log_size(loaded, destination, max_size)
    return destination


def _check_log_size(loaded: LoadedScenario, destination: Path, limit_text: str) -> None:
    """Refuse a run whose log would exceed the limit or the free space."""
    p = loaded.problem
    frames = p.steps // p.log_every + 1
    rate = 1.0 / (p.dt * p.log_every)
    size = estimated_size(p.n, frames, rate)
    limit = parse_size(limit_text)
    advice = (f"lower simulation.log_rate (now {rate:g} Hz) or shorten simulation.duration "
              f"(now {p.duration:g} s)")
    if size > limit:
        raise RefusedError(f"{loaded.file}: the log would hold {frames} frames of {p.n} robots, "
                           f"about {human(size)} ({p.steps} steps), more than --max-log-size "
                           f"{limit_text}; {advice}, or raise --max-log-size")
    free = shutil.disk_usage(destination.parent).free
    if size > free:
        raise RefusedError(f"{destination}: the log would need about {human(size)} but only "
                           f"{human(free)} is free; {advice}")


def _background_compiles() -> bool:
    """Whether runs may compile the kernel in a background process (not under
    ``ESCORTCTL_BACKGROUND_COMPILE=0``, which the test suite sets)."""
    return os.environ.get("ESCORTCTL_BACKGROUND_COMPILE", "1") != "0"


def _in_background(problem: Problem, folder: str, notice: Callable[[str], None]) -> bool:
    """Start compiling the kernel in the background for the next runs, when ``problem`` is
    quicker on numpy and background compiles are on; whether this run takes numpy."""
    from escortctl.engine import compiled, digest, warm

    if not warm.numpy_is_quicker(problem):
        return False
    if digest.cache_directory() is None:
        notice(f"the compiled engine cannot be kept on this machine (no cache folder can be "
               f"written: set ESCORTCTL_CACHE or NUMBA_CACHE_DIR): this run takes the numpy "
               f"engine ({_about(warm.numpy_seconds(problem))})")
        return True
    if _background_compiles() and warm.start(folder, compiled.every_core(problem.n)):
        notice(f"the compiled engine is not built on this machine yet: this run takes the numpy "
               f"engine ({_about(warm.numpy_seconds(problem))})"
               + _building(warm.compile_estimate(problem), folder))
        return True
    return False


def _about(seconds: float, interpreted: bool = True) -> str:
    """An estimate of a run's time, as a notice says it ("under a second", not "about 0 s").
    ``interpreted``: a run on numpy or the plain kernel, whose time follows this machine's
    speed now (:func:`escortctl.engine.warm.pace`); compiled code's does not."""
    from escortctl.engine import warm

    if interpreted:
        seconds *= warm.pace()
    return "under a second" if seconds < 0.5 else f"about {seconds:.0f} s"


def _first_run(problem: Problem, notice: Callable[[str], None], allow_plain: bool
               ) -> str | None:
    """"numpy" for a short run on a machine where the kernel's variant is surely not compiled
    yet (a first run after an install, or one while that compile goes on:
    :func:`escortctl.engine.compiled.not_compiled_yet`), with the kernel compiling in the
    background; "compiled" for a small team's, whose kernel then runs
    as plain Python in this process (:mod:`escortctl.engine.plain`, quicker than numpy for a
    few robots: :func:`escortctl.engine.warm.plain_is_quicker`), when ``allow_plain`` (a
    process of one run: a plain process cannot compile the kernel for a later one). Decided
    without importing numba, which this run does not need. None: decide as usual
    (:func:`while_compiling`)."""
    from escortctl.engine import compiled, digest, warm

    if not compiled.not_compiled_yet(problem):
        return None
    folder = str(digest.cache_directory())
    if (allow_plain and warm.plain_is_quicker(problem) and _background_compiles()
            and plain.ask() and not compiled.unavailable(problem)):
        building = warm.start(folder, compiled.every_core(problem.n))
        notice(f"the compiled engine is not built on this machine yet: this run takes its "
               f"kernel as plain Python ({_about(warm.plain_seconds(problem))}; the same "
               f"results to the bit)"
               + (_building(warm.compile_estimate(problem), folder) if building else ""))
        return "compiled"
    return "numpy" if _in_background(problem, folder, notice) else None


def _stand_in(problem: Problem, folder: str, notice: Callable[[str], None]) -> str | None:
    """The compiled variant that runs ``problem`` at once, while the every-core variant its
    large team needs builds in the background for the next runs: the one-core variant, when
    that is compiled here (:func:`escortctl.engine.compiled.stand_in`), background compiles
    are on and standing in is quicker than compiling first
    (:func:`escortctl.engine.warm.stand_in_is_quicker`); None otherwise."""
    from escortctl.engine import compiled, warm

    other = compiled.stand_in(problem)
    if (other is None or not _background_compiles()
            or not warm.stand_in_is_quicker(problem)
            or not warm.start(folder, every_core=True)):  # (what a stand-in stands in for)
        return None
    notice(f"the compiled engine's {compiled.variant_name(problem.n)} variant is not built on "
           f"this machine yet: this run takes its {other} variant "
           f"({_about(warm.kernel_seconds(problem, other), interpreted=False)}; the same "
           f"results to the bit)"
           + _building(warm.compile_estimate(problem, after_one_core=True), folder,
                       f"the {compiled.variant_name(problem.n)} one"))
    return other


def _building(seconds: float, folder: str, what: str = "it") -> str:
    """A notice's end: when the compile in the background makes the next runs quick."""
    return (f" while {what} builds in the background for the next runs (about {seconds:.0f} "
            f"s, into {folder})")


def while_compiling(problem: Problem, engine: str, notice: Callable[[str], None],
                     background: bool, allow_stand_in: bool) -> tuple[str, str | None]:
    """The engine for a run that chose the compiled one (``auto`` or by name), with the
    compiled variant when it is not the one the team's size picks (``allow_stand_in``:
    :func:`_stand_in`), and what to tell the user when the kernel is not compiled on this
    machine yet. ``background``: a short run under ``auto`` may take numpy while the kernel
    compiles."""
    from escortctl.engine import compiled

    if not compiled.needs_compiling(problem):
        return "compiled", None
    folder = compiled.cache_folder(problem)
    other = _stand_in(problem, folder, notice) if allow_stand_in else None
    if other is not None:
        return "compiled", other
    if background and engine == "auto" and _in_background(problem, folder, notice):
        return "numpy", None
    notice(_compiling(problem, folder))
    return "compiled", None


def _compiling(problem: Problem, folder: str) -> str:
    """What a run says before it compiles the kernel's variant for ``problem``."""
    from escortctl.engine import warm

    seconds = warm.compile_estimate(problem)
    if not folder:  # (no cache folder can be written: escortctl.engine.digest)
        return (f"compiling the engine for this run (about {seconds:.0f} s here): no cache "
                f"folder can be written here, so each process compiles it (set "
                f"ESCORTCTL_CACHE or NUMBA_CACHE_DIR)")
    return (f"compiling the engine for this machine, once (about {seconds:.0f} s at its pace "
            f"now); later runs load it from {folder}")


def compile_notice(problem: Problem, engine: str) -> str:
    """What to tell the user before work on ``engine`` that compiles the kernel's variant for
    ``problem`` first, as a run does (:func:`while_compiling`): for ``escortctl sweep`` and
    ``ec.sweep``, whose batches run in this process or local workers, and wait for the
    compile without it. "" when nothing is compiled (numpy chosen, or compiled here
    already); imports numba."""
    from escortctl.engine import EngineUnavailableError, compiled

    try:
        if choose_engine(problem, engine) != "compiled" or not compiled.needs_compiling(problem):
            return ""
    except EngineUnavailableError:
        return ""  # (the batches say why)
    return _compiling(problem, compiled.cache_folder(problem))


def run(loaded: LoadedScenario, log_path: Path | None, *,
        on_progress: Callable[[int], None] | None = None, engine: str = "auto",
        on_notice: Callable[[str], None] | None = None,
        compile_in_background: bool = False,
        on_frame: Callable[[Frame], None] | None = None,
        allow_stand_in: bool = False, allow_plain: bool = False) -> Report:
    """Simulate ``loaded``, write its log to ``log_path`` (if given) and judge it.

    ``on_frame`` also receives every logged frame (after the log and the judgement have
    theirs; the engine reuses the arrays, so copy what you keep: :mod:`escortctl.api.runs`).

    The engine is chosen once, here (:func:`escortctl.engine.choose_engine`, which raises
    :class:`~escortctl.engine.EngineUnavailableError` before any file is touched), and the
    report says which one ran. The log is written to a temporary file beside ``log_path`` and
    renamed into place when finished, so an existing log is never left half-overwritten. A
    Ctrl-C or a non-finite state ends the run early; the log is still finished, with that
    status. ``on_notice`` is told, before it starts, when the compiled engine must first be
    compiled on this machine (a first run takes that much longer, once). With
    ``compile_in_background`` and ``engine="auto"``, a run that is quicker on numpy than that
    compile runs there while the kernel compiles in a background process for the next runs
    (:mod:`escortctl.engine.warm`); with ``compile_in_background`` or ``allow_stand_in``
    (``auto`` or ``compiled``), a large team's run whose every-core variant of the kernel is
    not compiled yet takes the one-core variant when that is, the same run to the bit, while
    the every-core one compiles in the background (:func:`_stand_in`; the Python API and
    ``check``'s workers, which never take numpy for the compile's sake, pass
    ``allow_stand_in`` alone). With ``allow_plain`` too (a process that makes this one run),
    a small team's first run takes the kernel as plain Python rather than numpy
    (:mod:`escortctl.engine.plain`). ``ESCORTCTL_BACKGROUND_COMPILE=0`` turns these off: the
    variant the team's size picks, compiled first if need be.
    """
    problem = loaded.problem
    notice = on_notice or (lambda text: None)
    chosen = (_first_run(problem, notice, allow_plain)
              if engine == "auto" and compile_in_background else None)
    variant = None
    if chosen is None:
        chosen = choose_engine(problem, engine)
        if chosen == "compiled":
            chosen, variant = while_compiling(problem, engine, notice, compile_in_background,
                                               compile_in_background or allow_stand_in)
    collector = Collector(problem.n, problem.edges.count, body_radius=problem.body_radius)
    recorder = Recorder(log_path, loaded) if log_path is not None else None

    def each_frame(frame: Frame) -> None:
        collector.add(frame)
        if recorder is not None:
            recorder.write(frame)
        if on_frame is not None:
            on_frame(frame)

    replaced = log_path is not None and log_path.exists()
    start = time.perf_counter()
    try:
        result = simulate(
            problem, on_frame=each_frame, on_progress=on_progress,
            on_event=recorder.event if recorder is not None else None, engine=chosen,
            variant=variant)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    wall = time.perf_counter() - start
    if result.status == "interrupted" and interrupts.received_sigterm():
        result = dataclasses.replace(result, reason=interrupts.SIGTERM_REASON)
    judged = judge(collector.samples(0, every_step(result, 0, problem)), Mission.of(problem))
    if recorder is not None:
        recorder.finish(result, judged, chosen)
    return Report(loaded.file, problem, log_path, result.status, result.reason, result.steps,
                  wall, result.peak_speed[0], result.peak_turn_rate[0], judged,
                  None if result.saturated_steps is None else result.saturated_steps[0],
                  result.events, chosen, replaced, Separation.of(result, problem.ids),
                  result.compile_time, variant,
                  None if result.closest_approach is None else result.closest_approach[0],
                  chosen == "compiled" and plain.asked())
