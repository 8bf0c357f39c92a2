"""Where the compiled engine's machine code is cached, found without importing numba.

numba keys a function's disk cache on the text of the file that defines it, but the kernel's
compiled code also freezes in the functions it calls from other files (the separation search,
the tallies) and constants read from ``method/`` (the h codes, the series threshold). An edit
of one of those, or an upgrade of escortctl that changes one of them and not ``kernel.py``,
would then load stale machine code (seen: a segmentation fault after a change of a
structure's fields). So every cached function of the engine is cached in a folder named after
the digest of all of :data:`COMPILED_FILES`, the escortctl version and numba's
(:func:`cache_directory`), under escortctl's cache (:func:`escortctl.files.cache_root`) or,
when the user sets ``NUMBA_CACHE_DIR``, under theirs. Any change of those files, or an
upgrade of numba (whose cache would not load the entries of another version: a first run
would then compile for 40 s without a word), is a new folder, compiled afresh; old folders
are only disk space. Where that folder cannot be written (no home, a read-only or missing
cache), the system's temporary folder holds it; failing that, nothing is cached: numba would
otherwise cache beside the sources, keyed on each function's own file alone, and load stale
code after an edit of a file it calls.

This module needs no numba (:mod:`escortctl.engine.jit` applies it to numba's decorators), so
that a run can tell that the kernel is not compiled here yet without paying numba's import
(:func:`escortctl.engine.compiled.not_compiled_yet`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import stat
import threading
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
    """sha256 of :data:`COMPILED_FILES` as they are now, with the escortctl version and
    numba's (:func:`numba_stamp`)."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(__version__.encode())
    for name in COMPILED_FILES:
        digest.update((package / name).read_bytes())
    digest.update(numba_stamp())
    return digest.hexdigest()


def numba_stamp() -> bytes:
    """numba's version file (``numba/_version.py``, which names its version and revision),
    read without importing numba; b"" without numba."""
    spec = importlib.util.find_spec("numba")
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        try:
            return (Path(folder) / "_version.py").read_bytes()
        except OSError:
            continue
    return b""


def cache_directory(user_cache: str | None = None) -> Path | None:
    """The folder of this engine's compiled code (see the module's docstring): under
    ``user_cache`` (numba's ``NUMBA_CACHE_DIR``; by default read from the environment, as
    numba reads it) when given, else under escortctl's cache; in the system's temporary
    folder when that cannot be written; None when neither can (then nothing is cached)."""
    if user_cache is None:
        user_cache = os.environ.get("NUMBA_CACHE_DIR", "")
    root = Path(user_cache) / "escortctl" if user_cache else cache_root()
    name = sources_digest()[:16]
    if root is not None and _writable(str(root / "numba" / name)):
        return root / "numba" / name
    spare = _own_temporary_folder()
    return spare / "numba" / name if spare is not None and _writable(
        str(spare / "numba" / name)) else None


@cache
def _own_temporary_folder() -> Path | None:
    """``escortctl-<uid>`` in the system's temporary folder, made private to this user, or
    None: where it is not a real folder of this user's that only they may write in (another
    user could plant machine code there: numba unpickles its cache), where the system has no
    temporary folder but the current one, or where it cannot be made."""
    import tempfile  # (only here: 5-10 ms of imports)

    try:
        base = tempfile.gettempdir()
    except OSError:  # (no usable candidate at all)
        return None
    if os.path.abspath(base) == os.path.abspath(os.getcwd()):  # (its last resort)
        return None
    uid = os.getuid() if hasattr(os, "getuid") else None
    folder = Path(base) / f"escortctl-{uid if uid is not None else 'user'}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        found = os.lstat(folder)
    except OSError:
        return None
    if uid is not None and (not stat.S_ISDIR(found.st_mode) or found.st_uid != uid
                            or found.st_mode & 0o022):  # (others may not write in it)
        return None
    return folder


@cache
def _writable(folder: str) -> bool:
    """Whether ``folder`` exists or can be made, and files can be written in it (tried: a
    mode says nothing for root, nor on a read-only file system). Once a process per folder."""
    probe = Path(folder) / f".probe-{os.getpid()}-{threading.get_ident()}"
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
    except OSError:
        return False
    finally:
        with contextlib.suppress(OSError):
            probe.unlink(missing_ok=True)
    return True


def numba_folder(source_folder: str) -> str:
    """The subfolder in which numba keeps the cache of the functions of the files in
    ``source_folder`` (``numba.core.caching._CacheLocator.get_suitable_cache_subpath``):
    one per copy of escortctl on the machine, so that two installs sharing a cache (a second
    virtual environment, another CI workspace) do not read each other's entries."""
    path = os.path.abspath(source_folder)
    return "_".join([os.path.split(path)[-1], hashlib.sha1(path.encode()).hexdigest()])
