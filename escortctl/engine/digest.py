"""Where the compiled engine's machine code is cached, found without importing numba.

numba keys a function's disk cache on the text of the file that defines it, but the kernel's
compiled code also freezes in the functions it calls from other files (the separation search,
the tallies) and constants read from ``method/`` (the h codes, the series threshold). An edit
of one of those, or an upgrade of escortctl that changes one of them and not ``kernel.py``,
would then load stale machine code (seen: a segmentation fault after a change of a
structure's fields). So every cached function of the engine is cached in a folder named after
the digest of all of :data:`COMPILED_FILES` and the escortctl version
(:func:`cache_directory`), under escortctl's cache (:func:`escortctl.files.cache_root`) or,
when the user sets ``NUMBA_CACHE_DIR``, under theirs. Any change of those files is a new
folder, compiled afresh; old folders are only disk space.

This module needs no numba (:mod:`escortctl.engine.jit` applies it to numba's decorators), so
that a run can tell that the kernel is not compiled here yet without paying numba's import
(:func:`escortctl.engine.compiled.not_compiled_yet`).
"""

from __future__ import annotations

import hashlib
import os
from functools import cache
from pathlib import Path

from escortctl.files import cache_root
from escortctl.version import __version__

#: The files, relative to the package, whose code or constants numba compiles into the engine.
COMPILED_FILES = ("engine/kernel.py", "engine/passes.py", "engine/twins.py",
                  "engine/proximity.py", "engine/listing.py", "engine/probing.py",
                  "engine/cells.py", "engine/tally.py", "engine/contract.py", "engine/jit.py",
                  "method/hfunction.py", "method/angles.py")


@cache
def sources_digest() -> str:
    """sha256 of :data:`COMPILED_FILES` as they are now, with the escortctl version."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(__version__.encode())
    for name in COMPILED_FILES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()


def cache_directory(user_cache: str | None = None) -> Path | None:
    """The folder of this engine's compiled code (see the module's docstring): under
    ``user_cache`` (numba's ``NUMBA_CACHE_DIR``; by default read from the environment, as
    numba reads it) when given, else under escortctl's cache; None without either (numba then
    caches beside the sources)."""
    if user_cache is None:
        user_cache = os.environ.get("NUMBA_CACHE_DIR", "")
    root = Path(user_cache) / "escortctl" if user_cache else cache_root()
    return None if root is None else root / "numba" / sources_digest()[:16]
