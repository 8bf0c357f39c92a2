"""numba, when installed: ``njit`` and ``prange``, or plain-Python stand-ins without it.

The compiled engine's modules (:mod:`~escortctl.engine.kernel`,
:mod:`~escortctl.engine.proximity`, ...) decorate their functions with these, so without numba
they import and run as plain Python (the parity tests do), and the numpy engine needs no numba.

Every cached function is cached in the folder of :func:`escortctl.engine.digest.cache_directory`,
keyed on a digest of every file compiled into the engine (why: that module's docstring).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from escortctl.engine.digest import COMPILED_FILES, cache_directory, sources_digest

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
