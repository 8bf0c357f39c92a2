"""A small on-disk cache of JSON values, for work that is slow to redo (symbolic derivatives).

It lives in ``$ESCORTCTL_CACHE``, else ``$XDG_CACHE_HOME/escortctl``, else
``~/.cache/escortctl``. Every failure (an unwritable or full disk, a damaged entry) makes it a
miss: the cache can make escortctl faster, never wrong or broken.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


class Cache:
    """JSON values under keys made from JSON-able descriptions of the work."""

    def __init__(self, directory: Path | None) -> None:
        self.directory = directory

    @staticmethod
    def key(description: Any) -> str:
        return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()

    def get(self, key: str) -> Any | None:
        if self.directory is None:
            return None
        try:
            return json.loads((self.directory / f"{key}.json").read_text())
        except (OSError, ValueError):
            return None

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
    """The cache for ``kind`` (a sub-folder), or a cache that never hits if there is no home."""
    from escortctl.files import cache_root

    root = cache_root()
    return Cache(root / kind if root else None)
