"""The tool under real faults: signals to real processes, real full and read-only disks."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from escortctl import run
from escortctl.log import reader as logreader

from .commandline import cli, process
from .conftest import PAPER, ROOT

SCENARIO = str(PAPER / "case-4.yaml")
BAD = sorted((ROOT / "tests" / "bad").glob("*.yaml"))


def start_run(destination: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        # long enough (300 s simulated) to be interrupted mid-run by either engine
        [sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o", str(destination),
         "--set", "simulation.duration=300", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # a child of a non-interactive shell may inherit an ignored SIGINT
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_until_stepping(destination: Path, process: subprocess.Popen) -> Path:
    """Wait until the run is in its stepping loop, and return its temporary file.

    The readiness signal is the process's own output, not a sleep: the temporary file exists
    and has grown by several frames after it appeared, so frames are being written (the
    engine's loop, whose Ctrl-C handling finishes the log, is running; imports and the kernel's
    compilation, which take long on a loaded machine, are over). One small write (the first
    frame, before the kernel is loaded) is not enough.
    """
    deadline = time.monotonic() + 120
    partial = destination.parent / f".{destination.name}.partial-{process.pid}"
    first_size = None
    while True:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the run never started stepping"
        if partial.exists():
            size = partial.stat().st_size
            if first_size is None:
                first_size = size
            elif size > first_size + 8192:
                return partial
        time.sleep(0.02)


#: The signals that stop a run cleanly, the exit code of each and the reason the log gives:
#: Ctrl-C, and SIGTERM (timeout, CI cancellation, container stops) handled the same way.
STOPS = [pytest.param(signal.SIGINT, 130, "SIGINT", id="SIGINT"),
         pytest.param(signal.SIGTERM, 143, "SIGTERM", id="SIGTERM")]


@pytest.mark.parametrize(("stop", "code", "name"), STOPS)
def test_a_stop_signal_finishes_a_valid_log_marked_interrupted(tmp_path, stop, code, name):
    destination = tmp_path / "run.mcap"
    process = start_run(destination)
    wait_until_stepping(destination, process)
    process.send_signal(stop)
    _out, err = process.communicate(timeout=60)
    assert process.returncode == code, err
    assert "interrupted" in err and name in err and "Traceback" not in err
    log = logreader.read(destination)
    assert log.status == "interrupted" and name in log.metadata["reason"]
    assert 0 < log.t[-1] < 300.0
    assert log.t[-1] <= int(log.metadata["steps"]) * 0.001  # the frames the steps made
    assert not list(tmp_path.glob(".*partial*"))


def test_sigkill_leaves_the_previous_log_and_a_recognisable_partial(tmp_path):
    destination = tmp_path / "run.mcap"
    previous = b"previous log contents"
    destination.write_bytes(previous)
    process = start_run(destination)
    partial = wait_until_stepping(destination, process)
    process.kill()
    process.communicate(timeout=60)
    assert destination.read_bytes() == previous
    assert partial.exists() and partial.name == f".run.mcap.partial-{process.pid}"
    # The next run to the same destination cleans it up.
    done = cli("run", "-q", SCENARIO, "-o", str(destination), "--set", "simulation.duration=11")
    assert done.returncode == 0, done.stderr
    assert not partial.exists()
    assert logreader.read(destination).status == "completed"


def test_file_size_limit_is_a_real_write_failure(tmp_path):
    destination = tmp_path / "run.mcap"
    destination.write_bytes(b"previous")
    command = (f"ulimit -f 200; exec {sys.executable} -m escortctl run -q {SCENARIO} "
               f"-o {destination}")
    result = subprocess.run(["bash", "-c", command], capture_output=True, text=True)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write the log: the disk is full" in lines[0], lines
    assert destination.read_bytes() == b"previous"
    assert not list(tmp_path.glob(".*partial*"))


def mount_tmpfs(where: Path, options: str) -> bool:
    where.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                            capture_output=True)
    return result.returncode == 0


@pytest.fixture
def tiny_disk(tmp_path):
    where = tmp_path / "tiny"
    if os.geteuid() != 0 or not mount_tmpfs(where, "size=256k"):
        pytest.skip("mounting a tmpfs needs root and a kernel that allows it")
    yield where
    subprocess.run(["umount", str(where)], check=False)


def test_full_disk_is_refused_before_the_run(tiny_disk):
    result = cli("run", "-q", SCENARIO, "-o", str(tiny_disk / "run.mcap"))
    assert result.returncode == 1
    assert "is free; lower simulation.log_rate" in result.stderr
    assert list(tiny_disk.iterdir()) == []


def test_full_disk_during_the_run(tiny_disk):
    # Fill the disk so that the pre-check passes for a tiny run but the writes do not.
    filler = tiny_disk / "filler"
    with filler.open("wb") as f, contextlib.suppress(OSError):
        f.write(b"\0" * (250 * 1024))
    result = cli("run", "-q", SCENARIO, "-o", str(tiny_disk / "run.mcap"),
                 "--set", "simulation.duration=1", "--set", "criteria.after=0.5",
                 "--set", "simulation.log_rate=1")
    assert result.returncode == 1, result.stdout + result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler"]


def test_a_disk_that_fills_while_plotting_says_which_images_are_written(tiny_disk, tmp_path):
    # 256 kB hold a few of the eight PNGs: the error names those written (each whole), which
    # used to go unsaid.
    log = tmp_path / "c4.mcap"
    assert cli("run", "-q", SCENARIO, "-o", str(log), "--set", "simulation.duration=2",
               "--set", "criteria.after=1").returncode == 0
    done = cli("plot", str(log), "-o", str(tiny_disk / "plots"))
    assert done.returncode == 1
    (line,) = done.stderr.strip().splitlines()
    written = sorted(p.name for p in (tiny_disk / "plots").glob("*.png"))
    assert "No space left on device" in line and written
    assert line.endswith(", ".join(sorted(written, key=line.index))) and all(
        name in line for name in written)


def test_read_only_directory(tmp_path):
    where = tmp_path / "ro"
    if os.geteuid() != 0 or not mount_tmpfs(where, "size=64m,ro"):
        pytest.skip("mounting a tmpfs needs root and a kernel that allows it")
    try:
        result = cli("run", "-q", SCENARIO, "-o", str(where / "run.mcap"),
                     "--set", "simulation.duration=1", "--set", "criteria.after=0.5")
    finally:
        subprocess.run(["umount", str(where)], check=False)
    assert result.returncode == 1
    (line,) = result.stderr.strip().splitlines()
    assert "cannot write the log: Read-only file system" in line


def test_log_size_limit(tmp_path):
    result = cli("run", "-q", SCENARIO, "-o", str(tmp_path / "x.mcap"), "--max-log-size", "1MB")
    assert result.returncode == 1
    assert "more than --max-log-size 1MB; lower simulation.log_rate (now 50 Hz)" in (
        result.stderr)
    assert not list(tmp_path.iterdir())


# slow: every bad corpus file through validate, run and check.
@pytest.mark.slow
def test_every_command_rejects_every_bad_file_in_one_line():
    for path in BAD:
        for command, code in (("validate", 1), ("run", 1), ("check", 2)):
            result = cli(command, str(path))
            assert result.returncode == code, (command, path.name, result.stdout + result.stderr)
            lines = [s for s in result.stderr.splitlines() if s.strip()]
            if command == "check":
                lines = [s for s in lines if s.startswith("ERROR ")]
            assert len(lines) == 1, (command, path.name, lines)
            assert "Traceback" not in result.stderr, (command, path.name)


def test_destinations_that_are_not_regular_files(tmp_path):
    target = tmp_path / "real.mcap"
    target.write_bytes(b"keep me")
    link = tmp_path / "link.mcap"
    link.symlink_to(target)
    for destination in (link, tmp_path):
        result = cli("run", "-q", SCENARIO, "-o", str(destination))
        assert result.returncode == 1
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert link.is_symlink() and target.read_bytes() == b"keep me"


def test_animate_and_plot_on_an_unreadable_log(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    for command in (["animate", str(bad), "-o", str(tmp_path / "a.gif")],
                    ["plot", str(bad), "-o", str(tmp_path)]):
        result = cli(*command)
        assert result.returncode == 2, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_bad_sizes_are_usage_errors(tmp_path):
    for size in ("1.5.5GB", ".", "9" * 400 + "GB", "abc"):
        result = cli("run", "-q", SCENARIO, "-o", str(tmp_path / "x.mcap"), "--max-log-size", size)
        assert result.returncode == 2, (size, result.stderr)
        assert "expected a size" in result.stderr and "Traceback" not in result.stderr


def test_sigint_stops_check_with_130(tmp_path):
    settings = ["simulation.duration=300"]  # long enough to be interrupted
    process = subprocess.Popen(
        [sys.executable, "-m", "escortctl", "check", SCENARIO, str(PAPER / "case-1.yaml"),
         "--set", settings[0]],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = tmp_path / run.default_log_path("paper-case-4", settings, "check")
    wait_until_stepping(log, process)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, out + err
    assert "interrupted" in err and "Traceback" not in err
    assert "SIGINT" in logreader.read(log).metadata["reason"]
    # The rest did not run.
    assert not (tmp_path / run.default_log_path("paper-case-1", settings, "check")).exists()


# slow: a real check process on two worker processes, and a real SIGTERM.
@pytest.mark.slow
def check_three_stepping(tmp_path: Path, *extra: str, **popen: Any
                         ) -> tuple[subprocess.Popen, list[Path]]:
    """``escortctl check`` of three scenarios on two workers (300 s each), once both workers
    are stepping: the process and the logs of the two that run."""
    settings = ["simulation.duration=300"]
    process = subprocess.Popen(
        [sys.executable, "-m", "escortctl", "check", SCENARIO, str(PAPER / "case-1.yaml"),
         str(PAPER / "case-2.yaml"), "-j", "2", "--set", settings[0], *extra],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)
    logs = [tmp_path / run.default_log_path(name, settings, "check")
            for name in ("paper-case-4", "paper-case-1")]
    deadline = time.monotonic() + 120
    while not all(any(p.stat().st_size > 10_000 for p in log.parent.glob(f".{log.name}.*"))
                  for log in logs):  # both workers are stepping
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the runs never started stepping"
        time.sleep(0.02)
    return process, logs


def test_sigterm_stops_check_and_its_workers_with_143(tmp_path):
    # SIGTERM reaches the main process only (as from timeout or CI): it passes it on to the
    # two worker processes, each of which finishes its log as interrupted; the third scenario,
    # not started yet, is not run (the pool used to run it after the others, in full).
    process, logs = check_three_stepping(tmp_path)
    process.send_signal(signal.SIGTERM)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 143, out + err
    assert "interrupted" in err and "Traceback" not in err
    for log in logs:
        read = logreader.read(log)
        assert read.status == "interrupted" and read.metadata["reason"] == "stopped by SIGTERM"
    assert not list(tmp_path.rglob("*paper-case-2*"))


def test_ctrl_c_stops_check_j_without_starting_the_scenarios_left(tmp_path):
    # Ctrl-C at a terminal reaches the whole process group: the two workers finish their
    # runs as interrupted, and the third scenario, not started yet, is not run (the pool ran
    # it after them, in full).
    process, logs = check_three_stepping(
        tmp_path, "--engine", "numpy", start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.killpg(process.pid, signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, out + err
    assert "interrupted" in err and "Traceback" not in err
    for log in logs:
        assert logreader.read(log).status == "interrupted"
    assert not list(tmp_path.rglob("*paper-case-2*"))


#: A signal to this process while numba is inside one of llvmlite's object-cache callbacks
#: (called from LLVM's C++ as a function is compiled, or loaded from the disk cache), for
#: the module of ``twice`` (a cached function in a file of its own), then Python
#: instructions in the callback after it: the handler runs there.
SIGNAL_IN_A_CALLBACK = """
import signal, sys
from numba.core import codegen
from escortctl import interrupts

name, where = sys.argv[1], sys.argv[2]

fired = []

def signalled(cls, ll_module, *rest):
    if "twice" in ll_module.name and not fired:  # once: the handler's call may load it again
        fired.append(True)
        signal.raise_signal(getattr(signal, name))
        sum(range(1000))
    return hook(cls, ll_module, *rest)

if where != "none":
    hook = getattr(codegen.CPUCodeLibrary, where).__func__
    setattr(codegen.CPUCodeLibrary, where, classmethod(signalled))
import doubling

with interrupts.sigterm_as_interrupt():
    try:
        doubling.twice(1.0)
        for _ in range(10**7):  # (up to a second or so of Python after the call)
            pass
        print("not interrupted")
    except KeyboardInterrupt as exc:
        print(type(exc).__name__, "after it:", doubling.twice(2.0))
"""


@pytest.mark.parametrize("name, raised", [("SIGTERM", "Terminated"),
                                          ("SIGINT", "KeyboardInterrupt")])
@pytest.mark.parametrize("where", ["_object_compiled_hook", "_object_getbuffer_hook"],
                         ids=["compiled", "loaded"])
def test_a_signal_inside_numbas_callback_is_raised_after_it(tmp_path, name, raised, where):
    # ctypes prints an exception raised inside a callback as "Exception ignored", with a
    # traceback, and drops it: a sweep's worker loading the kernel went on as if no SIGTERM
    # had come. The handler waits for the callback to return to LLVM, then raises (a few
    # milliseconds later: the child runs Python long after the call, to see it raised).
    pytest.importorskip("numba")
    (tmp_path / "doubling.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
                   "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}

    def child(where: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-c", SIGNAL_IN_A_CALLBACK, name, where],
                              capture_output=True, text=True, timeout=120, env=environment,
                              # a non-interactive shell's child may inherit an ignored SIGINT
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    if where == "_object_getbuffer_hook":  # cached first, so that the next process loads it
        assert child("none").stdout == "not interrupted\n"
    done = child(where)
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"{raised} after it: 4.0\n"
    assert done.stderr == ""


#: Ctrl-C while a finalizer runs (llvmlite's objects have them; a compile frees thousands), in
#: a command's block or in a worker of a pool.
SIGNAL_IN_A_FINALIZER = """
import contextlib, signal, sys
from escortctl import interrupts

class Held:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)
        sum(range(1000))

if sys.argv[1] == "worker":
    interrupts.worker_init()
    block = contextlib.nullcontext()
else:
    block = interrupts.sigterm_as_interrupt()
with block:
    try:
        held = Held()
        del held
        for _ in range(10**7):
            pass
        print("not interrupted")
    except KeyboardInterrupt as exc:
        print(type(exc).__name__)
"""


@pytest.mark.parametrize("where", ["command", "worker"])
def test_ctrl_c_inside_a_finalizer_is_raised_after_it(where):
    done = subprocess.run([sys.executable, "-c", SIGNAL_IN_A_FINALIZER, where],
                          capture_output=True, text=True, timeout=60,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert (done.returncode, done.stdout, done.stderr) == (0, "KeyboardInterrupt\n", "")


# ------------------------------------------------------------------ outputs over inputs


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A real, short log of case 4 (1 s simulated)."""
    from escortctl import scenario

    path = tmp_path_factory.mktemp("small") / "g.mcap"
    loaded = scenario.load(SCENARIO, ["simulation.duration=1", "criteria.after=0.5"])
    assert run.run(loaded, path, engine="numpy").status == "completed"
    return path


@pytest.fixture
def files_of_a_user(tmp_path, small_log, monkeypatch):
    """A folder with a scenario, two logs, a baseline, a report and a sweep file, as cwd."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.yaml").write_text(Path(SCENARIO).read_text())
    (tmp_path / "g.mcap").write_bytes(small_log.read_bytes())
    (tmp_path / "h.mcap").write_bytes(small_log.read_bytes())
    (tmp_path / "b.json").write_text('{"escortctl_baseline": 1, "targets": {}}\n')
    (tmp_path / "r.xml").write_text("<keep/>\n")
    (tmp_path / "sw.yaml").write_text("base: s.yaml\ntrials: 2\n")
    (tmp_path / "out").mkdir()
    (tmp_path / "runs").mkdir()
    return tmp_path


def alias(target: str, name: str, how: str) -> str:
    """``name`` made the same file as ``target``: ``target`` itself, a symlink or a hard link."""
    if how == "same":
        return target
    (Path(name).symlink_to if how == "symlink" else Path(name).hardlink_to)(Path(target).resolve())
    return name


#: Every command and output option that can be aimed at an input: (id, the input that must
#: survive, argv given a function that aliases that input, the ways it can be aliased).
SAME_FILES = [
    ("run -o", "s.yaml", lambda a: ["run", "-q", "s.yaml", "-o", a("s.yaml", "x.mcap")], 3),
    ("run, its default log", "s.yaml",
     lambda a: (a("s.yaml", "runs/paper-case-4.mcap"), ["run", "-q", "s.yaml"])[1], 2),
    ("check --junit", "g.mcap", lambda a: ["check", "g.mcap", "--junit", a("g.mcap", "j.xml")],
     3),
    ("check --write-baseline", "g.mcap",
     lambda a: ["check", "g.mcap", "--write-baseline", a("g.mcap", "w.json")], 3),
    ("check --baseline and --write-baseline", "b.json",
     lambda a: ["check", "g.mcap", "--baseline", "b.json", "--write-baseline",
                a("b.json", "w.json")], 3),
    ("check --junit and --write-baseline", "r.xml",
     lambda a: ["check", "g.mcap", "--junit", "r.xml", "--write-baseline",
                a("r.xml", "w.json")], 3),
    ("check, the log of a scenario", "s.yaml",
     lambda a: (a("s.yaml", "runs/paper-case-4.check.mcap"), ["check", "s.yaml"])[1], 2),
    ("check --junit over a scenario", "s.yaml",
     lambda a: ["check", "s.yaml", "--junit", a("s.yaml", "j.xml")], 3),
    ("plot -o, an image", "g.mcap",
     lambda a: (a("g.mcap", "out/g-radius.png"), ["plot", "g.mcap", "-o", "out", "--panels",
                                                  "radius"])[1], 2),
    ("plot -o, the folder", "g.mcap", lambda a: ["plot", "g.mcap", "-o", a("g.mcap", "p")], 1),
    ("compare -o, the table", "h.mcap",
     lambda a: (a("h.mcap", "out/g-vs-h.md"), ["compare", "g.mcap", "h.mcap", "-o", "out"])[1],
     2),
    ("animate -o", "g.mcap", lambda a: ["animate", "g.mcap", "-o", a("g.mcap", "a.gif")], 3),
    ("sweep -o, results.csv", "sw.yaml",
     lambda a: (a("sw.yaml", "out/results.csv"), ["sweep", "sw.yaml", "-o", "out"])[1], 2),
    ("sweep -o, the base scenario", "s.yaml",
     lambda a: (a("s.yaml", "out/summary.md"), ["sweep", "sw.yaml", "-o", "out"])[1], 2),
    ("sweep -o, a plot", "s.yaml",
     lambda a: (a("s.yaml", "out/settling-radius.png"), ["sweep", "sw.yaml", "-o", "out"])[1],
     2),
    ("sweep -o, the folder", "sw.yaml", lambda a: ["sweep", "sw.yaml", "-o", a("sw.yaml", "d")],
     1),
]
HOWS = ("hardlink", "symlink", "same")


@pytest.mark.parametrize(("case", "protected", "argv", "how"), [
    pytest.param(case, protected, argv, how, id=f"{case} ({how})")
    for case, protected, argv, ways in SAME_FILES for how in HOWS[:ways]])
def test_no_output_is_written_over_an_input(files_of_a_user, case, protected, argv, how):
    before = Path(protected).read_bytes()
    args = argv(lambda target, name: alias(target, name, how))
    result = cli(*args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, (case, result.stdout + result.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"escortctl {args[0]}: "), lines
    assert "is the same file as" in lines[0], lines
    assert Path(protected).read_bytes() == before
    assert not list(files_of_a_user.rglob(".*partial*"))


def test_two_outputs_of_a_command_are_two_files(files_of_a_user):
    result = cli("check", "g.mcap", "--junit", "n.xml", "--write-baseline", "n.xml")
    assert result.returncode == 2 and not Path("n.xml").exists()
    assert result.stderr.strip() == ("escortctl check: --write-baseline n.xml is the same file "
                                     "as --junit n.xml; give each output its own file")


# ------------------------------------------------------------------ inputs that never end


# slow: five real processes (a hang would show here as a timeout, not a stuck test run).
@pytest.mark.slow
def test_a_fifo_is_refused_before_it_is_opened(tmp_path):
    fifos = [tmp_path / name for name in ("s.yaml", "g.mcap", "b.json")]
    for fifo in fifos:
        os.mkfifo(fifo)  # no writer: opening one to read would block for ever
    commands = [(["validate", str(fifos[0])], 1, 1),
                (["check", str(fifos[1]), str(fifos[0])], 2, 2),
                (["check", SCENARIO, "--baseline", str(fifos[2])], 2, 1),
                (["plot", str(fifos[1]), "-o", str(tmp_path / "p")], 2, 1),
                (["sweep", str(fifos[0])], 1, 1)]
    for argv, code, count in commands:
        result = process(*argv, timeout=60)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert result.returncode == code, (argv, result.stderr)
        assert len(lines) == count and all("is a FIFO (named pipe), not a regular file" in line
                                           for line in lines), (argv, lines)
    assert not (tmp_path / "p").exists()


def channel_counts(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    counts = summary.statistics.channel_message_counts
    return {channel.topic: counts.get(key, 0) for key, channel in summary.channels.items()}


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler in this process for the test (a process started in the
    background by a non-interactive shell, as CI starts the suite, inherits SIGINT ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.usefixtures("python_sigint")
def test_a_signal_between_a_frames_messages_waits_for_the_frames_last(tmp_path, monkeypatch):
    # A Ctrl-C that lands after a frame's /tf message and before its /scene one: the frame is
    # finished on every channel, then the run stops as interrupted (it used to lose the
    # frame's /scene message, or the whole frame).
    from escortctl.log import writer

    made = writer.Recorder.__init__

    def init(self, *args, **kwargs):
        made(self, *args, **kwargs)
        tf, calls = self.tf, [0]

        class Signalling:
            def log(self, *args, **kwargs):
                tf.log(*args, **kwargs)
                calls[0] += 1
                if calls[0] == 40:
                    os.kill(os.getpid(), signal.SIGINT)

        self.tf = Signalling()

    monkeypatch.setattr(writer.Recorder, "__init__", init)
    path = tmp_path / "run.mcap"
    done = cli("run", "-q", SCENARIO, "-o", str(path), "--engine", "numpy")
    assert done.returncode == 130, done.stderr
    counts = channel_counts(path)
    assert counts["/escort/state"] == counts["/tf"] == counts["/scene"] >= 40, counts
    log = logreader.read(path)
    assert log.status == "interrupted"
    assert log.t[-1] <= int(log.metadata["steps"]) * 0.001
    from mcap.reader import make_reader

    with path.open("rb") as handle:  # the end said on /escort/events, where Foxglove shows it
        said = [message.data for _, _, message in
                make_reader(handle).iter_messages(topics=["/escort/events"])]
    end = f"the run was interrupted by the user (SIGINT) at t = {log.t[-1]:.6g} s"
    assert [m for m in said if b"interrupted" in m] and end.encode() in said[-1], said[-1]


@pytest.mark.usefixtures("python_sigint")
def test_held_signals_are_acted_on_as_the_block_ends():
    from escortctl import interrupts

    reached = []
    with pytest.raises(KeyboardInterrupt), interrupts.held():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        reached.append(True)
    assert reached == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with interrupts.held():  # nothing came: nothing happens
        pass
    # A block that raises: its exception goes on, the signal's handler is not run after it.
    with pytest.raises(OSError, match="disk full"), interrupts.held():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        raise OSError("disk full")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
