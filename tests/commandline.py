"""Running escortctl's commands from the tests: in this process, or in a new one.

:func:`cli` runs a command in the test's own process through typer's ``CliRunner`` (the way
typer's documentation tests an app): the command's output, exit code and files are those of
``python -m escortctl``, but it costs only the command's own work. A new process pays about
0.6 s of imports and numba's set-up before its first line: run as processes, the suite's
110-odd commands took about 75 s of CPU, and take about 20 s in the tests' own processes
(2026-12-17, on this project's 2 cores). The click command that typer builds from the app is
built once per test process, not at every call as ``CliRunner.invoke`` would (42 ms a call on
the AMD machine, more than a bad file's whole validation). What a command sets for its process (the
environment, signal handlers) is undone after it. What Python would print on ``stderr`` is
there: the warnings it shows by default, an exception that escapes the command (with exit
code 1, so that a test asserting "no traceback" still catches one), a ``sys.exit`` message.
What only a process shows (output at exit, a hang at exit, ``-j``'s forked workers) needs
:func:`process`.

:func:`process` runs ``python -m escortctl`` in a new process, for what only a process shows:
signals, what a command imports, the real entry point, an environment of its own.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import subprocess
import sys
import traceback
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from unittest import mock


def cli(*args: str, cwd: Path | str | None = None) -> subprocess.CompletedProcess[str]:
    """``escortctl ARGS`` run in this process, from ``cwd`` if given."""
    from typer.testing import CliRunner

    from escortctl.cli import app

    argv = [str(arg) for arg in args]
    command = _command()
    command.resolved = None  # (as in a new process: no command parsed yet)
    with (_as_it_was(), warnings.catch_warnings(record=True) as caught,
          mock.patch("typer.testing._get_command", lambda _app: command),
          contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext()):
        warnings.simplefilter("default")  # (pytest's own filters would record them apart)
        result = CliRunner().invoke(app, argv, prog_name="python -m escortctl")
    stdout, stderr = result.stdout, result.stderr
    stderr += "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line)
                      for w in caught if not issubclass(w.category, _HIDDEN))
    if result.exc_info is not None:
        error = result.exc_info[1]
        if not isinstance(error, SystemExit):
            stderr += "".join(traceback.format_exception(*result.exc_info))
        elif error.code is not None and not isinstance(error.code, int):
            # Python prints such a code on stderr; the runner puts it on stdout.
            stdout = stdout.removesuffix(f"{error.code}\n")
            stderr += f"{error.code}\n"
    return subprocess.CompletedProcess(["escortctl", *argv], result.exit_code, stdout, stderr)


@functools.cache
def _command() -> Any:
    """The click command of escortctl's app, as ``python -m escortctl`` builds it."""
    from typer.main import get_command

    from escortctl.cli import app

    return get_command(app)


#: The warnings Python does not show by default (outside ``__main__``).
_HIDDEN = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


@contextlib.contextmanager
def _as_it_was() -> Iterator[None]:
    """Undo what a command sets for its process, for the next test in this one: the
    environment (``OPENBLAS_NUM_THREADS``, which subprocesses would inherit) and the
    handlers of SIGXFSZ and SIGTERM."""
    environment = dict(os.environ)
    handlers = {number: signal.getsignal(number) for number in _SIGNALS}
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(environment)
        for number, handler in handlers.items():
            if handler is not None:  # (None: set outside Python, and not by the command)
                signal.signal(number, handler)


_SIGNALS = [getattr(signal, name) for name in ("SIGXFSZ", "SIGTERM") if hasattr(signal, name)]


def process(*args: str, cwd: Path | str | None = None,
            **options: object) -> subprocess.CompletedProcess[str]:
    """``python -m escortctl ARGS`` in a new process (``options`` go to ``subprocess.run``)."""
    return subprocess.run([sys.executable, "-m", "escortctl", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, **options)


def python_output(code: str) -> str:
    """What ``python -c code`` prints in a new process, which must succeed."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout
