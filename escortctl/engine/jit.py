"""numba, when installed: ``njit`` and ``prange``, or plain-Python stand-ins without it.

The compiled engine's modules (:mod:`~escortctl.engine.kernel`,
:mod:`~escortctl.engine.proximity`) decorate their functions with these, so without numba they
import and run as plain Python (the parity tests do), and the numpy engine needs no numba.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

try:
    from numba import njit, prange

    NUMBA = True
except ImportError:  # the numpy engine and the parity tests need no numba
    NUMBA = False
    prange = range

    def njit(**options: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Leave the function as plain Python."""
        return lambda function: function


#: The files, relative to the package, whose code or constants numba compiles into the kernel
#: although it keys the kernel's cache on kernel.py alone (their digest is
#: ``kernel.FROZEN_SOURCES``).
FROZEN_FILES = ("engine/proximity.py", "engine/cells.py", "engine/tally.py", "engine/jit.py",
                "method/hfunction.py", "method/angles.py")


def frozen_sources_digest() -> str:
    """The digest ``kernel.FROZEN_SOURCES`` must hold for the files as they are now."""
    import hashlib
    from pathlib import Path

    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for name in FROZEN_FILES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()


__all__ = ["FROZEN_FILES", "NUMBA", "frozen_sources_digest", "njit", "prange"]
