"""The command's process: its set-up (one BLAS thread, SIGXFSZ ignored, no pydantic
plugins, fewer garbage collections) and its end (:func:`run_and_exit`, without the
interpreter's teardown).

What the console script and ``python -m escortctl`` do around the command line
(:mod:`escortctl.cli`), which a test's ``CliRunner`` or a notebook calling the commands in a
process of its own does not need (the set-up of the first two is also done by the app's
callback, harmlessly, in such a process).
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable
from typing import Any, NoReturn

#: What OpenBLAS (numpy's BLAS) reads for its number of threads, in its order.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def major_minor(version: str) -> tuple[int, int] | None:
    """(major, minor) of a version string such as ``"2.14.4"``; None when it does not begin
    with two numbers (for the checks of the versions whose private parts escortctl uses)."""
    parts = version.split(".")[:2]
    if len(parts) != 2 or not all(part.isdigit() for part in parts):
        return None
    return int(parts[0]), int(parts[1])


def one_blas_thread() -> None:
    """One BLAS thread, unless the user chose a number: set before numpy is first imported
    (the commands import it), since OpenBLAS reads it when it loads.

    Starting its thread pool cost every command 50 ms of its start-up on this project's
    2-core machine (of validate's 0.3 s), and while another process kept a core busy its
    threads made the dense eigenvalue problem of validating a ring of 300, 1,000 or 2,000
    robots take 0.87, 2.7 and 4.7 s instead of 0.004, 0.08 and 0.63 s with one thread; with
    the cores free, two threads took 0.05 and 0.39 s at 1,000 and 2,000. Most of escortctl's
    numerics are elementwise or small, and the compiled engine has threads of its own
    (numba's), which this leaves alone; ``OPENBLAS_NUM_THREADS=2`` gives the two back.
    """
    if not any(os.environ.get(name) for name in BLAS_THREADS):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


def tolerant_streams() -> None:
    """Let stdout say what its encoding cannot encode as escapes (``\\xfc``), as Python's own
    stderr does, rather than end the command in a traceback: a scenario's description in
    ``escortctl show`` or a file's name in a report, on a terminal or pipe whose encoding is
    ASCII or Latin-1 (``PYTHONIOENCODING=ascii``, an old ``LANG``). UTF-8 ones are left as
    they are (they encode everything)."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None and getattr(stream, "errors", None) == "strict":
            with contextlib.suppress(ValueError, OSError):  # (a stream swapped for another)
                reconfigure(errors="backslashreplace")


def run_and_exit(app: Callable[[], Any]) -> NoReturn:
    """Run the command line ``app`` as the process (the console script, ``python -m
    escortctl``), then end the process without the interpreter's teardown.

    The teardown frees every object of the process one by one, numba's and LLVM's many
    among them: 0.1-0.2 s after ``escortctl run`` of case 4 on this project's 2-core
    machine (a sixth of the whole process), for nothing a command still needs. What the
    teardown would do that matters is done first, as the interpreter does it: the threads
    that are not daemons are joined, the ``atexit`` functions run (temporary folders, process
    pools, logging), and stdout and stderr are flushed. Every file a command writes is closed
    before it returns (a log is renamed into place only when finished). Not for a test's
    ``CliRunner``, which calls ``app`` itself, nor under a profiler, a tracer or a debugger
    (``python -m cProfile``, coverage, pdb), which report after the program returns, nor off
    the main thread (then ``app`` is not the program).
    (``threading._shutdown`` is private, but it is the very function the interpreter calls
    there; should it go, the threads are joined.)
    """
    import atexit
    import threading

    tolerant_streams()
    if (sys.getprofile() is not None or sys.gettrace() is not None
            or threading.current_thread() is not threading.main_thread()):
        app()  # a profiler, coverage or a debugger (they report after), or not the program
        sys.exit(0)
    said = False  # that the output could not be written
    try:
        app()
        code: Any = 0
    except SystemExit as exc:
        code = exc.code
    except OSError as exc:  # what a command prints, to a full disk (its files say their own)
        if exc.errno not in _CANNOT_WRITE:
            raise
        said = _cannot_write(exc)
        code = 1
    if code is not None and not isinstance(code, int):  # sys.exit("text"), as Python does
        print(code, file=sys.stderr)
        code = 1
    # The interpreter's own first step of its exit: the threading module's exit functions
    # (an executor's, which tell its idle workers to end), then every non-daemon thread joined.
    shutdown = getattr(threading, "_shutdown", None)
    if shutdown is not None:
        shutdown()
    else:  # (a Python without it)
        for thread in threading.enumerate():
            if thread is not threading.main_thread() and not thread.daemon:
                thread.join()
    atexit._run_exitfuncs()
    os._exit(_flushed(code or 0, said))


#: The errors of a write that the disk refused.
_CANNOT_WRITE = frozenset((errno.ENOSPC, errno.EFBIG, errno.EIO, errno.EDQUOT))


def _cannot_write(exc: OSError) -> bool:
    """Say on stderr, in one line, that the output could not be written."""
    with contextlib.suppress(Exception):
        print(f"escortctl: the output could not be written: {exc.strerror}", file=sys.stderr,
              flush=True)
    return True


def _flushed(code: int, said: bool) -> int:
    """Flush stdout and stderr as the interpreter does at its exit: a reader that stopped
    reading (``| head``) ends the output quietly; any other failure (a full disk, a file past
    ``ulimit -f``) is said on stderr in one line, exit 1 unless the command had already
    failed (Python would print a traceback and exit 120), as when a command's own print
    fails; not said again if ``said``."""
    for stream in (sys.stdout, sys.stderr):
        if stream is None:  # (started with that stream closed)
            continue
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):  # (ValueError: closed already)
            pass
        except OSError as exc:
            if stream is sys.stdout and not said:
                said = _cannot_write(exc)
            code = code or 1
    return code


#: After how many new objects (tracked by the garbage collector, less those freed) a
#: command's process collects cyclic garbage: :func:`fewer_collections` (Python's is 700).
COLLECT_AFTER = 300_000


def fewer_collections() -> None:
    """Collect cyclic garbage after :data:`COLLECT_AFTER` new objects instead of Python's 700,
    in a command's process (``python -m escortctl``, the console script): set before the
    command line's imports.

    A command builds its state once (modules, classes, numba's types, the scenario) and keeps
    it to its end, and the collector's young generations scanned it again and again as it
    grew: 85-240 collections, none of them finding much, 20-25 ms of ``validate``, 60-100 ms of
    ``run`` of case 4 and about 100 ms of ``check`` of it on the AMD machine of
    ``docs/performance.md``, 80-180 ms of ``plot`` and ``animate``. With 300,000, none of those
    commands collects at all, and their peak memory is the same to 0.5 MB (``run`` of the
    1,000-robot ring: 227 MB either way, 15 MB more for ``plot``); garbage in cycles (a closed
    matplotlib figure's) is still collected, after 300,000 new objects. Not for the Python
    API: a notebook's process is the user's.
    """
    import gc

    if gc.isenabled():
        _, middle, oldest = gc.get_threshold()
        gc.set_threshold(COLLECT_AFTER, middle, oldest)


#: The pydantic versions (major, minor) whose ``pydantic.plugin._loader`` was read for
#: :class:`_NoPluginLoader`: its ``get_plugins`` returns no plugins when
#: ``PYDANTIC_DISABLE_PLUGINS`` is ``__all__``, ``1`` or ``true``, read at each call, and it is
#: the only function of it that pydantic imports. Any other pydantic imports its own loader
#: (earlier ones did not all read the variable so, and 2.6 not at all).
PLUGIN_LOADERS_READ = frozenset({(2, 14)})

#: The values of ``PYDANTIC_DISABLE_PLUGINS`` that turn every plugin off (pydantic's own list).
ALL_PLUGINS_OFF = ("__all__", "1", "true")


def no_pydantic_plugins() -> None:
    """No pydantic plugins in a command's process (the console script's, ``python -m
    escortctl``'s), unless the user's environment says otherwise (``PYDANTIC_DISABLE_PLUGINS``
    set, even to ""): set before the scenario model builds its validators, where pydantic
    looks for plugins.

    pydantic finds its plugins by reading the entry points of every installed package
    (``importlib.metadata``): 20-30 ms of every command on this project's machine with its 70
    packages, more in a larger environment, for instrumentation of escortctl's own
    validation that no command wants. typer does the same while it builds its own parameter
    validators. The Python API, and a command run in a process of the user's (typer's
    ``CliRunner``), leave pydantic as the user set it up.

    With every plugin off, the module that would look for them is not imported either
    (:class:`_NoPluginLoader`): importing it imports ``importlib.metadata``, 16-18 ms of every
    command on the AMD machine of ``docs/performance.md``, which nothing else a command does
    imports.
    """
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    if os.environ["PYDANTIC_DISABLE_PLUGINS"] in ALL_PLUGINS_OFF and not any(
            isinstance(finder, _NoPluginLoader) for finder in sys.meta_path):
        sys.meta_path.insert(0, _NoPluginLoader())


class _NoPluginLoader:
    """An import hook (a meta path finder) that stands in for ``pydantic.plugin._loader``
    while ``PYDANTIC_DISABLE_PLUGINS`` turns every plugin off: a module whose ``get_plugins``
    returns no plugins, as pydantic's own does then, without its import of
    ``importlib.metadata``. Should the variable be changed to let plugins in, its first call
    imports pydantic's loader and answers with it (pydantic imports ``get_plugins`` at each
    call, so the later ones reach pydantic's directly). Only for the pydantic versions
    read (:data:`PLUGIN_LOADERS_READ`); otherwise, or once pydantic's loader is imported,
    the import is pydantic's own.
    """

    NAME = "pydantic.plugin._loader"

    def __init__(self) -> None:
        self.given_back = False

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != self.NAME or self.given_back:
            return None
        version = getattr(sys.modules.get("pydantic.version"), "VERSION", "")
        read = major_minor(version) in PLUGIN_LOADERS_READ

        if not read or os.environ.get("PYDANTIC_DISABLE_PLUGINS") not in ALL_PLUGINS_OFF:
            return None
        import importlib.machinery

        return importlib.machinery.ModuleSpec(name, self)

    def create_module(self, spec: Any) -> None:
        return None  # (the default module)

    def exec_module(self, module: Any) -> None:
        def get_plugins() -> Any:
            import importlib

            if self.given_back:  # (a caller that kept this function: pydantic's loader)
                return importlib.import_module(self.NAME).get_plugins()
            if os.environ.get("PYDANTIC_DISABLE_PLUGINS") in ALL_PLUGINS_OFF:
                return ()
            self.given_back = True  # (from now on the import is pydantic's)
            sys.modules.pop(self.NAME, None)
            return importlib.import_module(self.NAME).get_plugins()

        module.get_plugins = get_plugins


def ignore_file_size_signal() -> None:
    """Past ``ulimit -f`` the kernel sends SIGXFSZ, which kills the process mid-write; ignored,
    the write fails with EFBIG instead and is reported like a full disk."""
    import signal

    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
