"""numba, when installed: ``njit`` and ``prange``, or plain-Python stand-ins without it.

The compiled engine's modules (:mod:`~escortctl.engine.kernel`,
:mod:`~escortctl.engine.proximity`, ...) decorate their functions with these, so without numba
they import and run as plain Python (the parity tests do), and the numpy engine needs no numba.

Every cached function is cached in the folder of :func:`escortctl.engine.digest.cache_directory`,
keyed on a digest of every file compiled into the engine (why: that module's docstring).

numba's disk cache is not safe for processes that compile into it at once (numba issues #4807
and #10128: segmentation faults). A function's index numbers its entries, so two processes
that each compile a new specialisation of one function both write its entry 1, and one index
then points at the other's machine code. Each cached function therefore compiles, and loads,
holding an exclusive ``flock`` on a lock file beside its index (:func:`hold`): a sweep's
workers on a fresh machine, a run beside the background compile, or the test suite's workers
take turns per function, and the later ones load what the first wrote.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from escortctl.engine import plain
from escortctl.engine.digest import COMPILED_FILES, cache_directory, sources_digest

#: The kernel runs as plain Python in this process (:mod:`~escortctl.engine.plain`): numba
#: is not imported, and the compiled engine is available all the same, uncompiled.
PLAIN = plain.asked()

#: numba's ``parallel`` option for the variants that spread robots over the cores: the
#: ``prange`` loops only. With ``parallel=True`` numba also turns every array expression
#: (``np.zeros``, ``.copy()``, ...) into a loop over the threads, each compiled as a function
#: of its own, for allocations made once a chunk. (A ``ParallelOptions``, not a dict: numba
#: pops the keys of a dict as it reads them, so a dict shared by several functions, or read
#: by a second compile, would mean ``parallel=True`` from then on.) None without numba.
PRANGE_ONLY: Any = None


@contextmanager
def _without_scipy_linalg() -> Iterator[None]:
    """Imports within which ``scipy.linalg`` cannot be imported, unless it already is.

    numba's ``numba.np.arraymath``, as it is imported (here, or on the first compile or cache
    load in a process), imports ``scipy.linalg.cython_blas`` once to decide whether its
    ``np.correlate`` and ``np.convolve`` may call BLAS (``_HAVE_BLAS``, kept for the
    process). That imports all of ``scipy.linalg``: 0.07-0.1 s of every run's start here, for
    a kernel that calls neither. Within this block numba finds no BLAS and keeps its own loop
    for those two; ``np.dot`` and numba's other linear algebra ask again when they are
    compiled (``ensure_blas``), and find it then, since the block restores the import. Should
    a later numba look elsewhere, nothing breaks: the start costs what it did. Only while
    this is the process's one thread: another thread importing ``scipy.linalg`` meanwhile
    would fail.
    """
    if "scipy.linalg" in sys.modules or threading.active_count() > 1:
        yield
        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  # (import raises ImportError)
    try:
        yield
    finally:
        if sys.modules.get("scipy.linalg", ...) is None:
            del sys.modules["scipy.linalg"]


#: The latest numba (major, minor) whose cache loads are known to need no refresh
#: (``_load_without_refresh``).
LIGHT_LOAD_UP_TO = (0, 68)


def loads_lightly() -> bool:
    """Whether this process's numba loads cached functions without its refresh (numba up to
    :data:`LIGHT_LOAD_UP_TO`; ``_load_without_refresh``)."""
    from escortctl.process import major_minor

    found = major_minor(sys.modules["numba"].__version__ if "numba" in sys.modules else "")
    return found is not None and found <= LIGHT_LOAD_UP_TO


#: Why the compiled engine cannot run here ("" when it can).
UNAVAILABLE = ""

try:
    if PLAIN:
        raise ImportError("")  # (the plain-Python stand-ins below)
    with _without_scipy_linalg():
        import numba
        import numba.np.arraymath  # (where numba asks for BLAS, as it loads)
    from numba import njit as _njit
    from numba import prange

    if numba.config.DISABLE_JIT:  # numba's functions stay Python: no kernel to compile
        UNAVAILABLE = "numba's compiler is off here (NUMBA_DISABLE_JIT is set)"
        raise ImportError(UNAVAILABLE)
    NUMBA = True
    try:  # (where numba 0.68 keeps the class; should a later one move it: parallel=True)
        from numba.core.cpu_options import ParallelOptions

        PRANGE_ONLY = ParallelOptions({
            "prange": True, "comprehension": False, "reduction": False,
            "inplace_binop": False, "setitem": False, "numpy": False, "stencil": False,
            "fusion": False})
    except ImportError:
        PRANGE_ONLY = True

    def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
        """numba's ``njit``; with ``cache=True``, cached in :func:`cache_directory`."""
        decorate = _njit(**options)
        if not options.get("cache"):
            return decorate

        def cached(function: Callable[..., Any]) -> Any:
            # numba fixes a function's cache folder when it is decorated, from its config.
            previous = numba.config.CACHE_DIR
            directory = cache_directory(previous)
            if directory is None:  # nowhere to keep it keyed on its sources: not cached
                return _njit(**{**options, "cache": False})(function)
            numba.config.CACHE_DIR = str(directory)
            try:
                dispatcher = decorate(function)
            finally:
                numba.config.CACHE_DIR = previous
            _compile_holding_lock(dispatcher)
            return dispatcher

        return cached

    def _compile_holding_lock(dispatcher: Any) -> None:
        """Make ``dispatcher`` compile (or load from the disk cache) holding its lock file.

        numba compiles through ``Dispatcher.compile``, from a call and from the type
        inference of a caller alike, so the instance's own ``compile`` replaces it. numba's
        compiler lock is taken first: compiles in one process are serial anyway, and a flock
        taken under it cannot wait on another thread of this process. Across processes the
        locks are taken along the call graph (a caller's, then its callees'), which has no
        cycles, so no two processes wait on each other."""
        from numba.core import sigutils
        from numba.core.compiler_lock import global_compiler_lock

        compile_now = dispatcher.compile

        def compile_holding_lock(sig: Any) -> Any:
            args, _ = sigutils.normalize_signature(sig)
            if tuple(args) in dispatcher.overloads:  # compiled in this process already
                return compile_now(sig)
            with global_compiler_lock, hold(lock_path(dispatcher)):
                return compile_now(sig)

        dispatcher.compile = compile_holding_lock
        _load_without_refresh(dispatcher)

    def _load_without_refresh(dispatcher: Any) -> None:
        """Make ``dispatcher`` load its disk-cache entries without numba's whole refresh.

        numba's ``Cache.load_overload`` first refreshes the target context, which imports
        every module numba lowers code with (typed containers, jitclass, random generators,
        polynomials, datetimes, ...: 0.25 s on the AMD machine, a quarter of case 4's whole
        process) and starts numba's runtime (NRT). A cached entry needs none of the imports:
        it is machine code, whose symbols numba registers elsewhere (its C helpers and math
        functions as the target context is made, the NRT's here, the threading layer's by
        the entry's own ``reload_init``), and whose environments import the modules they
        need as they are unpickled. So a load here starts the NRT only, and unpickles within
        :func:`_without_scipy_linalg`. A compile still gets everything: numba's compiler
        refreshes both contexts itself (``CompilerBase.__init__``), so a miss, or any other
        function compiled later in the process, is compiled as before
        (``tests/test_kernel.py::test_a_cached_kernel_loads_without_numbas_refresh``).
        Only for the numba versions whose ``load_overload`` is that refresh, then
        ``_load_overload`` under ``_guard_against_spurious_io_errors`` (as 0.68's is; escortctl
        asks for 0.60 or later): under a later numba, or without the private methods this
        uses, numba's own load stays, so that a step a later ``load_overload`` adds is not
        left out unseen.
        """
        if not loads_lightly():
            return
        cache = getattr(dispatcher, "_cache", None)
        load = getattr(cache, "_load_overload", None)
        guard = getattr(cache, "_guard_against_spurious_io_errors", None)
        if load is None or guard is None:
            return
        from numba.core.runtime import nrt

        def load_overload(sig: Any, target_context: Any) -> Any:
            nrt.rtsys.initialize(target_context)
            with guard(), _without_scipy_linalg():
                return load(sig, target_context)
            return None

        cache.load_overload = load_overload

except ImportError:  # the numpy engine and the parity tests need no numba
    NUMBA = False
    UNAVAILABLE = "" if PLAIN else (
        UNAVAILABLE or "numba is not installed (pip install 'escortctl[fast]')")
    prange = range

    def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
        """Leave the function as plain Python."""
        return lambda function: function


def threads() -> int:
    """The threads numba's parallel loops run on here (``NUMBA_NUM_THREADS``, or
    ``numba.set_num_threads``; 1 without numba): the every-core variant's slices of a team.
    Asked in Python: ``numba.get_num_threads()`` in compiled code is a ctypes call, which
    makes the function uncacheable."""
    return numba.get_num_threads() if NUMBA else 1


def index_path(dispatcher: Any) -> str:
    """The index file of a cached numba function's disk cache (it exists once an entry is
    saved); "" when numba keeps no disk cache for it. (numba has no public API for it.)"""
    index = getattr(getattr(getattr(dispatcher, "_cache", None), "_cache_file", None),
                    "_index_path", None)
    return str(index) if index else ""


def lock_path(dispatcher: Any) -> str:
    """The lock file of a cached numba function: beside its index (``<index>.lock``); "" when
    numba keeps no disk cache for it."""
    index = index_path(dispatcher)
    return f"{index}.lock" if index else ""


#: The lock files this process holds: how many times over (:func:`hold` is re-entrant), and
#: the open file that holds the lock (None when it could not be locked).
_HELD: dict[str, list[Any]] = {}
_HELD_GUARD = threading.Lock()


@contextmanager
def hold(path: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the file ``path`` (created if missing) for the body;
    released with the process if it dies. Re-entrant within a process: a second ``flock``
    on a new descriptor of a file this process holds would wait for itself. A no-op where
    ``fcntl`` is missing (Windows), when ``path`` is "", or when the file cannot be opened or
    locked (a read-only cache, a file system without locks): the cache then works as numba's
    own does."""
    try:
        import fcntl
    except ImportError:
        fcntl = None
    if fcntl is None or not path:
        yield
        return
    with _HELD_GUARD:
        held = _HELD.get(path)
        if held is not None:
            held[0] += 1
    if held is None:
        handle = None
        try:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            handle = open(path, "a")  # noqa: SIM115 (held across the yield)
            fcntl.flock(handle, fcntl.LOCK_EX)
        except OSError:
            if handle is not None:
                handle.close()
            handle = None
        with _HELD_GUARD:
            held = _HELD.setdefault(path, [0, handle])
            held[0] += 1
    try:
        yield
    finally:
        with _HELD_GUARD:
            held[0] -= 1
            last = held[0] == 0
            if last:
                del _HELD[path]
        if last and held[1] is not None:
            held[1].close()  # (closing releases the lock)


__all__ = ["COMPILED_FILES", "NUMBA", "PRANGE_ONLY", "UNAVAILABLE", "cache_directory", "hold",
           "index_path", "lock_path", "njit", "prange", "sources_digest", "threads"]
