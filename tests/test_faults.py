"""The tool under real faults: signals to real processes, real full and read-only disks."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from escortctl.cli import app
from escortctl.log import reader as logreader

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
    and has grown after it appeared, so frames are being written (the engine's loop, whose
    Ctrl-C handling finishes the log, is running; imports and the kernel's compilation, which
    take long on a loaded machine, are over).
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
            elif size > first_size:
                return partial
        time.sleep(0.02)


def test_sigint_finishes_a_valid_log_marked_interrupted(tmp_path):
    destination = tmp_path / "run.mcap"
    process = start_run(destination)
    wait_until_stepping(destination, process)
    process.send_signal(signal.SIGINT)
    _out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    log = logreader.read(destination)
    assert log.status == "interrupted"
    assert 0 < log.t[-1] < 300.0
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
    done = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                           str(destination), "--set", "simulation.duration=11"],
                          capture_output=True, text=True)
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
    result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                             str(tiny_disk / "run.mcap")], capture_output=True, text=True)
    assert result.returncode == 1
    assert "is free; lower simulation.log_rate" in result.stderr
    assert list(tiny_disk.iterdir()) == []


def test_full_disk_during_the_run(tiny_disk):
    # Fill the disk so that the pre-check passes for a tiny run but the writes do not.
    filler = tiny_disk / "filler"
    with filler.open("wb") as f, contextlib.suppress(OSError):
        f.write(b"\0" * (250 * 1024))
    result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                             str(tiny_disk / "run.mcap"), "--set", "simulation.duration=1",
                             "--set", "criteria.after=0.5", "--set", "simulation.log_rate=1"],
                            capture_output=True, text=True)
    assert result.returncode == 1, result.stdout + result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler"]


def test_read_only_directory(tmp_path):
    where = tmp_path / "ro"
    if os.geteuid() != 0 or not mount_tmpfs(where, "size=64m,ro"):
        pytest.skip("mounting a tmpfs needs root and a kernel that allows it")
    try:
        result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                                 str(where / "run.mcap"), "--set", "simulation.duration=1",
                                 "--set", "criteria.after=0.5"], capture_output=True, text=True)
    finally:
        subprocess.run(["umount", str(where)], check=False)
    assert result.returncode == 1
    (line,) = result.stderr.strip().splitlines()
    assert "cannot write the log: Read-only file system" in line


def test_log_size_limit(tmp_path):
    result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                             str(tmp_path / "x.mcap"), "--max-log-size", "1MB"],
                            capture_output=True, text=True)
    assert result.returncode == 1
    assert "more than --max-log-size 1MB; lower simulation.log_rate (now 50 Hz)" in (
        result.stderr)
    assert not list(tmp_path.iterdir())


# slow: every bad corpus file through validate, run and check as real processes.
@pytest.mark.slow
def test_every_command_rejects_every_bad_file_in_one_line():
    runner = CliRunner()
    for path in BAD:
        for command, code in (("validate", 1), ("run", 1), ("check", 2)):
            result = runner.invoke(app, [command, str(path)])
            assert result.exit_code == code, (command, path.name, result.output)
            lines = [s for s in result.stderr.splitlines() if s.strip()]
            if command == "check":
                lines = [s for s in lines if s.startswith("ERROR ")]
            assert len(lines) == 1, (command, path.name, lines)
            assert result.exception is None or isinstance(result.exception, SystemExit)


def test_destinations_that_are_not_regular_files(tmp_path):
    target = tmp_path / "real.mcap"
    target.write_bytes(b"keep me")
    link = tmp_path / "link.mcap"
    link.symlink_to(target)
    for destination in (link, tmp_path):
        result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                                 str(destination)], capture_output=True, text=True)
        assert result.returncode == 1
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert link.is_symlink() and target.read_bytes() == b"keep me"


def test_animate_and_plot_on_an_unreadable_log(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    for command in (["animate", str(bad), "-o", str(tmp_path / "a.gif")],
                    ["plot", str(bad), "-o", str(tmp_path)]):
        result = subprocess.run([sys.executable, "-m", "escortctl", *command],
                                capture_output=True, text=True)
        assert result.returncode == 2, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_bad_sizes_are_usage_errors(tmp_path):
    for size in ("1.5.5GB", ".", "9" * 400 + "GB", "abc"):
        result = subprocess.run([sys.executable, "-m", "escortctl", "run", "-q", SCENARIO, "-o",
                                 str(tmp_path / "x.mcap"), "--max-log-size", size],
                                capture_output=True, text=True)
        assert result.returncode == 2, (size, result.stderr)
        assert "expected a size" in result.stderr and "Traceback" not in result.stderr


def test_sigint_stops_check_with_130(tmp_path):
    process = subprocess.Popen(
        [sys.executable, "-m", "escortctl", "check", SCENARIO, str(PAPER / "case-1.yaml"),
         "--set", "simulation.duration=300"],  # long enough to be interrupted
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_until_stepping(tmp_path / "runs" / "paper-case-4.mcap", process)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, out + err
    assert "interrupted" in err and "Traceback" not in err
    assert not (tmp_path / "runs" / "paper-case-1.mcap").exists()  # the rest did not run
