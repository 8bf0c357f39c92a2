"""Sweeps: the sweep file, trials batched on the engine's batch axis, executors, the results
folder (results.csv, summary.md, plots).

``escortctl.sweep`` is also the public function :func:`escortctl.api.sweeps.sweep` (``ec.sweep
("sweeps/x.yaml")``): once this package is imported, Python binds the name ``sweep`` of
``escortctl`` to it, so the package itself is callable and calls that function.
"""

from __future__ import annotations

import sys
import types
from typing import Any


class _Callable(types.ModuleType):
    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        from escortctl.api.sweeps import sweep

        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _Callable
