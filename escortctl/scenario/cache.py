"""A small on-disk cache of JSON values, for work that is slow to redo (symbolic derivatives).

It lives in ``$ESCORTCTL_CACHE``, else ``$XDG_CACHE_HOME/escortctl``, else
``~/.cache/escortctl``. Every failure (an unwritable or full disk, a damaged entry) makes it a
miss: the cache can make escortctl faster, never wrong or broken.

A kind of cache can also ship entries with the package (``escortctl/scenario/<kind>.json``),
read when the user's cache misses: the derivatives of the bundled scenarios' trajectories do
(:mod:`escortctl.scenario.shipped` writes them), so that the first run of one after an
install needs no sympy.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Any


class Cache:
    """JSON values under keys made from JSON-able descriptions of the work."""

    def __init__(self, directory: Path | None,
                 shipped: Mapping[str, Any] | None = None) -> None:
        self.directory = directory
        self.shipped = shipped or {}  # read-only entries, when the directory misses

    @staticmethod
    def key(description: Any) -> str:
        return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()

    def get(self, key: str) -> Any | None:
        if self.directory is not None:
            try:
                return json.loads((self.directory / f"{key}.json").read_text())
            except (OSError, ValueError):
                pass
        return self.shipped.get(key)

    def put(self, key: str, value: Any) -> None:
        if self.directory is None:
            return
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            target = self.directory / f"{key}.json"
            temporary = target.with_name(f".{target.name}.{os.getpid()}")
            temporary.write_text(json.dumps(value))
            os.replace(temporary, target)
        except OSError:
            pass


def default(kind: str) -> Cache:
    """The cache for ``kind`` (a sub-folder), with the entries the package ships for it (the
    only ones there are if there is no home)."""
    from escortctl.files import cache_root

    root = cache_root()
    return Cache(root / kind if root else None, shipped(kind))


def shipped_file(kind: str) -> Path:
    """Where the package keeps the entries it ships for ``kind``."""
    return Path(__file__).resolve().parent / f"{kind}.json"


@cache
def shipped(kind: str) -> Mapping[str, Any]:
    """The entries shipped for ``kind`` (none when the file is missing or damaged)."""
    try:
        entries = json.loads(shipped_file(kind).read_text())
    except (OSError, ValueError):
        return MappingProxyType({})
    return MappingProxyType(entries if isinstance(entries, dict) else {})
