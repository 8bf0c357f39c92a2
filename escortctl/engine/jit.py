"""numba, when installed: ``njit`` and ``prange``, or plain-Python stand-ins without it.

The compiled engine's modules (:mod:`~escortctl.engine.kernel`,
:mod:`~escortctl.engine.proximity`, ...) decorate their functions with these, so without numba
they import and run as plain Python (the parity tests do), and the numpy engine needs no numba.

**Where the compiled code is cached, and why there.** numba keys a function's disk cache on the
text of the file that defines it, but the kernel's compiled code also freezes in the functions
it calls from other files (the separation search, the tallies) and constants read from
``method/`` (the h codes, the series threshold). An edit of one of those, or an upgrade of
escortctl that changes one of them and not ``kernel.py``, would then load stale machine code
(seen: a segmentation fault after a change of a structure's fields). So every cached function
of the engine is cached in a folder named after the digest of all of :data:`COMPILED_FILES`
and the escortctl version: :func:`cache_directory`, under escortctl's cache
(:func:`escortctl.files.cache_root`) or, when the user sets ``NUMBA_CACHE_DIR``, under theirs.
Any change of those files is a new folder, compiled afresh; old folders are only disk space.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from escortctl.files import cache_root
from escortctl.version import __version__

#: The files, relative to the package, whose code or constants numba compiles into the engine.
COMPILED_FILES = ("engine/kernel.py", "engine/proximity.py", "engine/probing.py",
                  "engine/cells.py",
                  "engine/tally.py", "engine/contract.py", "engine/jit.py",
                  "method/hfunction.py", "method/angles.py")


@cache
def sources_digest() -> str:
    """sha256 of :data:`COMPILED_FILES` as they are now, with the escortctl version."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(__version__.encode())
    for name in COMPILED_FILES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()


def cache_directory(user_cache: str = "") -> Path | None:
    """The folder of this engine's compiled code (see the module's docstring): under
    ``user_cache`` (numba's ``NUMBA_CACHE_DIR``) when given, else under escortctl's cache;
    None without either (numba then caches beside the sources)."""
    root = Path(user_cache) / "escortctl" if user_cache else cache_root()
    return None if root is None else root / "numba" / sources_digest()[:16]


try:
    import numba
    from numba import njit as _njit
    from numba import prange

    NUMBA = True

    def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
        """numba's ``njit``; with ``cache=True``, cached in :func:`cache_directory`."""
        decorate = _njit(**options)
        if not options.get("cache"):
            return decorate

        def cached(function: Callable[..., Any]) -> Any:
            # numba fixes a function's cache folder when it is decorated, from its config.
            previous = numba.config.CACHE_DIR
            directory = cache_directory(previous)
            if directory is not None:
                numba.config.CACHE_DIR = str(directory)
            try:
                return decorate(function)
            finally:
                numba.config.CACHE_DIR = previous

        return cached

except ImportError:  # the numpy engine and the parity tests need no numba
    NUMBA = False
    prange = range

    def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
        """Leave the function as plain Python."""
        return lambda function: function


__all__ = ["COMPILED_FILES", "NUMBA", "cache_directory", "njit", "prange", "sources_digest"]
