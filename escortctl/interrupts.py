"""SIGTERM handled like SIGINT: what ``timeout``, CI cancellation and container stops send.

Python turns SIGINT into :class:`KeyboardInterrupt`, which the engines catch to finish the log
with status ``interrupted``, and which ``check`` and ``sweep`` turn into a clean stop. SIGTERM
would kill the process outright (exit -15, nothing saved). Inside
:func:`sigterm_as_interrupt` it raises :class:`Terminated`, a KeyboardInterrupt, so every path
that handles Ctrl-C handles it too; :func:`received_sigterm` then tells the command line to
exit with 143 (128 + 15) instead of 130, and the run's reason says SIGTERM.

The handler acts once: a second SIGTERM while the log is being finished is ignored (SIGKILL
still kills at once). It also passes the signal on to this process's worker processes
(``check -j``, ``sweep -j``), which a Ctrl-C at a terminal reaches through the process group
but a SIGTERM to the main process does not. A worker installs the handler too
(:func:`worker_init`, the pools' initializer) but acts on it only inside a task
(:func:`armed`): a busy worker finishes its run as interrupted, an idle one waits for the pool
to stop it, and neither dies with a traceback.

A signal that lands while numba's compiler is inside one of llvmlite's ctypes callbacks (its
object cache's, called from LLVM's C++ as each function is compiled or loaded from the disk
cache), or inside a finalizer (``__del__``: llvmlite's objects have them, and a compile frees
thousands), is handled once that has returned: an exception raised there is printed as
"Exception ignored ...", with a traceback, and dropped, so the run would go on as if no
signal had come. This holds for SIGINT (Ctrl-C) too, inside :func:`sigterm_as_interrupt` and
in a worker, where Python's own handler would raise there. The signal is handled a few
milliseconds later (:func:`_later`); should the block have ended by then, the handler after
it takes it (SIGTERM's default ends the process, as it would have).
"""

from __future__ import annotations

import _thread
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

#: The reason a run stopped by SIGTERM gives (the engine's says SIGINT).
SIGTERM_REASON = "stopped by SIGTERM"

_received: list[int] = []
_armed = [True]  # False in an idle worker process
#: The ctypes callbacks (llvmlite's, by file and function) inside which a signal handler must
#: not raise: ctypes would print the exception and drop it. Nor inside a finalizer.
_CALLBACKS = {("executionengine.py", "_raw_object_cache_notify"),
              ("executionengine.py", "_raw_object_cache_getbuffer")}
_FINALIZER = "__del__"


class Terminated(KeyboardInterrupt):
    """Raised by SIGTERM inside :func:`sigterm_as_interrupt`."""


def received_sigterm() -> bool:
    """Whether a SIGTERM arrived since :func:`sigterm_as_interrupt` was entered."""
    return bool(_received)


def in_a_callback(frame: FrameType | None) -> bool:
    """Whether ``frame`` runs inside one of the ctypes callbacks of :data:`_CALLBACKS` or a
    finalizer, where an exception would be printed and dropped."""
    while frame is not None:
        code = frame.f_code
        if (code.co_name == _FINALIZER
                or (os.path.basename(code.co_filename), code.co_name) in _CALLBACKS):
            return True
        frame = frame.f_back
    return False


def _later(signum: int, frame: FrameType | None) -> bool:
    """Inside a callback, have ``signum`` marked as arrived again a millisecond or so later
    (the other thread also waits for the GIL, up to Python's switch interval, 5 ms), and say
    so. The mark comes from another thread: marked from here, the handler would run again at
    once, inside this one, still in the callback. By then the callback has returned to LLVM,
    and the handler runs in the Python code after it, where its exception propagates; were it
    still in the callback, it would wait again."""
    if not in_a_callback(frame):
        return False
    threading.Thread(target=_mark_again, args=(signum,), daemon=True).start()
    return True


def _mark_again(signum: int) -> None:
    time.sleep(0.001)
    if callable(signal.getsignal(signum)):
        _thread.interrupt_main(signum)
    else:  # the block has ended, and its handler with it: the signal as the process gets it
        os.kill(os.getpid(), signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    if _later(signum, frame):
        return
    first = not _received
    _received.append(signum)
    if not first or not _armed[0]:
        return  # the first one is being handled (let the log be finished), or no task runs
    multiprocessing = sys.modules.get("multiprocessing")
    if multiprocessing is not None:
        for child in multiprocessing.active_children():
            child.terminate()  # SIGTERM: a forked worker raises Terminated in turn
    raise Terminated


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` inside the block (in the main thread; elsewhere, where
    signals cannot be handled, nothing changes). The previous handler comes back after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = signal.signal(signal.SIGTERM, _handler)
    # Ctrl-C as Python handles it, but never inside a callback; left alone if it is not
    # Python's handler (ignored, or the user's).
    own_sigint = signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if own_sigint:
        signal.signal(signal.SIGINT, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if own_sigint and signal.getsignal(signal.SIGINT) is _interrupt:
            signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def held() -> Iterator[None]:
    """SIGINT and SIGTERM that arrive inside the block are acted on as it ends, by the handlers
    in place before it: for writes that must not be cut in two (a frame's messages on its
    several channels). In the main thread; elsewhere, where signals cannot be handled, nothing
    changes, nor for a signal whose handler was not installed from Python. Should the block
    raise, that exception goes on and the signal's handler is not run (a write that failed is
    said as that). About 2 us (four :func:`signal.signal` calls)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    kinds = [kind for kind in (signal.SIGINT, signal.SIGTERM)
             if signal.getsignal(kind) is not None]
    previous = [signal.signal(kind, lambda signum, _frame: came.append(signum))
                for kind in kinds]

    def restore() -> None:
        for kind, handler in zip(kinds, previous, strict=True):
            signal.signal(kind, handler)

    try:
        yield
    except BaseException:
        restore()
        raise
    restore()
    for signum in came:
        handler = previous[kinds.index(signum)]
        if callable(handler):
            handler(signum, None)
        elif handler == signal.SIG_DFL:
            signal.raise_signal(signum)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    """SIGINT as :func:`signal.default_int_handler` handles it, outside callbacks."""
    if not _later(signum, frame):
        signal.default_int_handler(signum, frame)


def worker_init() -> None:
    """The initializer of a worker process: SIGTERM is handled as in the main process, but
    only inside :func:`armed` (a forked worker would otherwise inherit an armed handler);
    Ctrl-C, which reaches the workers through the process group, as Python handles it, but
    never inside a callback."""
    _received.clear()
    _armed[0] = False
    signal.signal(signal.SIGTERM, _handler)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupt)


@contextmanager
def armed() -> Iterator[None]:
    """A task of a worker: SIGTERM raises :class:`Terminated` inside it (at once when one came
    while the worker was idle). In the main process this changes nothing."""
    before = _armed[0]
    _armed[0] = True
    try:
        if _received and not before:
            raise Terminated
        yield
    finally:
        _armed[0] = before
