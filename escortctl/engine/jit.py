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


__all__ = ["NUMBA", "njit", "prange"]
