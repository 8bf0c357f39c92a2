"""The tests' way of running commands (tests/commandline.py) against the real thing: every
command, on a success and on a failure, gives the same exit code, stdout and stderr in a
test's process (``cli``) as in a fresh ``python -m escortctl`` process (``process``). The
fresh processes also show that each command's own imports suffice (the tests' processes have
imported much more by the time they run one)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pytest

from escortctl import run as runner
from escortctl import scenario

from .commandline import cli, process
from .conftest import PAPER

SHORT = ["simulation.duration=2", "criteria.after=1"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """A folder with a 2 s case-4 log (a.mcap), a copy (b.mcap) and a bad scenario."""
    folder = tmp_path_factory.mktemp("commands")
    runner.run(scenario.load(PAPER / "case-4.yaml", SHORT), folder / "a.mcap")
    shutil.copy(folder / "a.mcap", folder / "b.mcap")
    (folder / "bad.yaml").write_text((PAPER / "case-4.yaml").read_text()
                                     .replace("k1: 5", "k1: -5"))
    return folder


CASE4 = str(PAPER / "case-4.yaml")
# Each command's output here is deterministic (no timings), so the two can be compared
# byte for byte. Each case runs in a folder of its own (outputs land beside the inputs).
COMMANDS = {
    "validate": ["validate", CASE4],
    "validate, bad": ["validate", "bad.yaml"],
    "analyze": ["analyze", CASE4],
    "show": ["show", CASE4, "--set", SHORT[0]],
    "check a log": ["check", "a.mcap", "--json"],
    "plot": ["plot", "a.mcap", "-o", "figures", "--panels", "radius"],
    "compare": ["compare", "a.mcap", "b.mcap", "-o", "out", "--panels", "radius"],
    "export": ["export", "a.mcap", "--what", "target", "-o", "-"],
    "schema": ["schema"],
}


@pytest.mark.parametrize("argv", COMMANDS.values(), ids=COMMANDS.keys())
def test_a_command_in_the_tests_process_is_the_command_in_a_process_of_its_own(
        logs, tmp_path, argv):
    runs = []
    for name, way in (("here", cli), ("process", process)):
        folder = tmp_path / name
        shutil.copytree(logs, folder)
        runs.append(way(*argv, cwd=folder))
    here, alone = runs
    assert alone.returncode == here.returncode, (alone.stderr, here.stderr)
    assert alone.stdout == here.stdout
    assert alone.stderr == here.stderr
    assert "Traceback" not in alone.stderr


def test_what_python_would_print_reaches_stderr(monkeypatch):
    from escortctl.reports import validation

    def warns_then_fails(*args, **kwargs):
        warnings.warn("a warning a process would print", RuntimeWarning, stacklevel=1)
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(validation, "validate", warns_then_fails)
    done = cli("validate", CASE4)
    assert done.returncode == 1
    assert "RuntimeWarning: a warning a process would print" in done.stderr
    assert done.stderr.rstrip().endswith("ZeroDivisionError: a bug")
    assert "Traceback (most recent call last):" in done.stderr


FAST_EXIT = """
import atexit, sys, threading, time
from pathlib import Path
from escortctl import process

def app():
    atexit.register(lambda: Path(sys.argv[1], "atexit").write_text("ran"))
    def late():
        time.sleep(0.2)
        Path(sys.argv[1], "thread").write_text("joined")
    threading.Thread(target=late).start()
    global pool  # kept, never shut down: its idle worker waits to be told to end
    from concurrent.futures import ThreadPoolExecutor
    pool = ThreadPoolExecutor(1)
    pool.submit(print, end="")
    sys.stdout.write("no newline, still buffered")
    sys.exit(sys.argv[2] if sys.argv[2] != "3" else 3)

process.run_and_exit(app)
"""


@pytest.mark.parametrize("how, code, stderr", [("3", 3, ""), ("a message", 1, "a message\n")])
def test_the_fast_exit_keeps_what_the_interpreter_s_exit_does(tmp_path, how, code, stderr):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", FAST_EXIT, str(tmp_path), how],
                          capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (
        code, "no newline, still buffered", stderr)
    assert (tmp_path / "atexit").read_text() == "ran"
    assert (tmp_path / "thread").read_text() == "joined"


def test_a_command_piped_into_a_reader_that_stops_ends_quietly(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "case-4.mcap"
    runner.run(scenario.load(PAPER / "case-4.yaml", ["simulation.duration=4",
                                                      "criteria.after=2"]), log)  # 160 kB
    child = subprocess.Popen([sys.executable, "-m", "escortctl", "export", str(log), "--what",
                              "robots", "-o", "-"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE)
    assert child.stdout is not None and child.stderr is not None
    assert child.stdout.read(10) == b"t_s,robot,"  # as `| head -c 10`: more than a pipe holds
    child.stdout.close()
    child.wait(timeout=60)
    assert "Traceback" not in child.stderr.read().decode()


def test_a_stdout_that_cannot_encode_the_text_gets_escapes_not_a_traceback():
    import os
    import subprocess
    import sys

    import yaml

    done = subprocess.run(
        [sys.executable, "-m", "escortctl", "show", str(PAPER / "case-4.yaml"), "--set",
         "description=Fahrt \U0001f680 \u00fcber"], capture_output=True,
        env={**os.environ, "PYTHONIOENCODING": "ascii"})
    assert done.returncode == 0 and b"Traceback" not in done.stderr
    # YAML's own escapes, which read back as the very text (Python's would not)
    assert b'description: "Fahrt \\U0001F680 \\xFCber"\n' in done.stdout
    assert yaml.safe_load(done.stdout)["description"] == "Fahrt \U0001f680 \u00fcber"


def test_under_a_profiler_the_command_exits_as_python_does_and_the_profile_is_written(tmp_path):
    import pstats
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(tmp_path / "p.prof"),
                           "-m", "escortctl", "validate", "nothere.yaml"], capture_output=True,
                          text=True, cwd=tmp_path)
    assert "nothere.yaml: cannot read the file" in done.stderr  # (cProfile exits 0 whatever)
    assert pstats.Stats(str(tmp_path / "p.prof")).total_calls > 0


def test_a_command_with_its_output_closed_or_failing_says_so_and_exits_as_python_does():
    import os
    import subprocess
    import sys

    case = str(PAPER / "case-4.yaml")
    # Started with stdout closed: the command runs, and there is nothing to flush.
    closed = subprocess.run(["bash", "-c", f"{sys.executable} -m escortctl validate {case} >&-"],
                            capture_output=True, text=True)
    assert closed.returncode == 0 and "Traceback" not in closed.stderr, closed.stderr
    # An output the disk refuses, printed at once or at the exit's flush: one line, exit 1.
    for unbuffered in ("1", ""):
        full = subprocess.run(["bash", "-c", f"{sys.executable} -m escortctl schema > /dev/full"],
                              capture_output=True, text=True,
                              env={**os.environ, "PYTHONUNBUFFERED": unbuffered})
        assert (full.returncode, full.stderr) == (
            1, "escortctl: the output could not be written: No space left on device\n")
    small = subprocess.run(["bash", "-c", f"{sys.executable} -m escortctl --version"
                            " > /dev/full"], capture_output=True, text=True,
                           env={**os.environ, "PYTHONUNBUFFERED": ""})
    assert (small.returncode, small.stderr) == (  # (written at the exit's flush)
        1, "escortctl: the output could not be written: No space left on device\n")


def test_off_the_main_thread_the_fast_exit_is_an_ordinary_one():
    import subprocess
    import sys

    code = ("import sys, threading\nfrom escortctl import process\n"
            "def app():\n    sys.exit(3)\n"
            "thread = threading.Thread(target=process.run_and_exit, args=(app,))\n"
            "thread.start(); thread.join(30)\nprint('back', thread.is_alive())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "back False", done.stderr



def test_a_process_builds_only_the_command_it_runs(monkeypatch):
    # (The comparison above runs each command through the pruned app in its own process.)
    from escortctl.cli import app
    from escortctl.terminal import only_the_command

    everything = list(app.registered_commands)
    one = only_the_command(app, ["validate", CASE4])
    assert [command.name for command in one.registered_commands] == ["validate"]
    assert app.registered_commands == everything
    for args in ([], ["--help"], ["--version"], ["valdate", CASE4], ["-h", "validate"]):
        assert only_the_command(app, args) is app, args
    monkeypatch.setenv("_ESCORTCTL_COMPLETE", "bash_complete")
    assert only_the_command(app, ["validate"]) is app


PLUGINS = """import os, sys
from escortctl import process
process.no_pydantic_plugins()
from escortctl.scenario import model  # (its models build their validators)
print('importlib.metadata' in sys.modules, file=sys.stderr)
os.environ['PYDANTIC_DISABLE_PLUGINS'] = {later!r}
import pydantic
class Later(pydantic.BaseModel):
    x: int
loader = sys.modules['pydantic.plugin._loader']
print('importlib.metadata' in sys.modules, getattr(loader, '__file__', None) is not None,
      file=sys.stderr)
"""


@pytest.mark.parametrize(("user", "later", "version", "first", "then"), [
    (None, "__all__", "", "False", "False False"),  # every plugin off: the stand-in loader
    (None, "", "", "False", "True True"),  # let in later: pydantic's own loader from then on
    ("", "", "", "True", "True True"),  # the user's own setting: pydantic's loader throughout
    ("some_plugin", "some_plugin", "", "True", "True True"),
    (None, "__all__", "2.99.0", "True", "True True"),  # pydantics whose loader was not read
    (None, "__all__", "2.6.4", "True", "True True"),
])
def test_a_command_looks_for_pydantic_plugins_only_when_they_may_be_on(user, later, version,
                                                                      first, then):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
    if user is not None:
        env["PYDANTIC_DISABLE_PLUGINS"] = user
    code = PLUGINS.format(later=later)
    if version:
        code = f"import pydantic.version\npydantic.version.VERSION = {version!r}\n" + code
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-2:] == [first, then], done.stderr


def test_a_kept_stand_in_answers_with_pydantics_loader_once_plugins_are_let_in():
    import subprocess
    import sys

    code = """import os, sys
from escortctl import process
os.environ['PYDANTIC_DISABLE_PLUGINS'] = '__all__'
process.no_pydantic_plugins()
import pydantic
from pydantic.plugin._loader import get_plugins as kept
assert kept() == () and 'importlib.metadata' not in sys.modules
os.environ['PYDANTIC_DISABLE_PLUGINS'] = ''
kept()
real = sys.modules['pydantic.plugin._loader']
kept()
print(sys.modules['pydantic.plugin._loader'] is real, hasattr(real, '__file__'), file=sys.stderr)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "True True", done.stderr


GARBAGE = """import gc, os, sys
from escortctl import process
after = []  # the collections once the command has set the collector
gc.callbacks.append(lambda phase, info: after.append(phase) if phase == 'start' and
                    gc.get_threshold()[0] == process.COLLECT_AFTER else None)
end = os._exit
def report(code):
    print(len(after), gc.get_threshold()[0], file=sys.stderr)
    end(code)
os._exit = report
sys.argv = ['escortctl', *{argv!r}]
import runpy
runpy.run_module('escortctl', run_name='__main__')
"""


@pytest.mark.parametrize("argv", [["validate", CASE4], ["run", CASE4, "--no-log", "-q",
                                                       "--set", SHORT[0], "--set", SHORT[1]]])
def test_a_command_s_process_collects_garbage_only_after_many_new_objects(argv):
    import subprocess
    import sys

    from escortctl import process

    done = subprocess.run([sys.executable, "-c", GARBAGE.format(argv=argv)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-1] == f"0 {process.COLLECT_AFTER}", done.stderr


def test_the_python_api_leaves_the_collector_as_python_sets_it():
    import gc
    import subprocess
    import sys
    import tomllib

    code = ("import gc, sys\nimport escortctl, escortctl.__main__, escortctl.cli\n"
            "from escortctl import scenario\n"
            f"scenario.load({CASE4!r})\nprint(gc.get_threshold()[0], file=sys.stderr)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stderr.strip().splitlines()[-1] == str(gc.get_threshold()[0]), done.stderr
    # The console script is the same entry as ``python -m escortctl``.
    scripts = tomllib.loads((PAPER.parent.parent / "pyproject.toml").read_text())["project"]
    assert scripts["scripts"]["escortctl"] == "escortctl.__main__:main"
