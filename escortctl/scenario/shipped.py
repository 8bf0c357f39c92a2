"""The derivatives the package ships: the bundled scenarios' trajectories, derived once.

A first run of a scenario derives its trajectory symbolically (sympy: 0.3-0.5 s, most of it
importing sympy) and caches the trees (:mod:`escortctl.scenario.cache`); on a fresh install
the cache is empty, so the very first ``escortctl run scenarios/paper/case-4.yaml`` paid it.
``escortctl/scenario/derivatives.json`` holds the cache entries of every scenario under
``scenarios/``, as sympy derived them, so those need no sympy at all; a scenario of one's own
is derived on its first run as before. The entries are the cache's own, under its own keys,
so a hit gives the very trees a derivation gives (the same numbers, to the bit).

    python -m escortctl.scenario.shipped           rewrite derivatives.json from scenarios/
    python -m escortctl.scenario.shipped --check   exit 1 when a bundled scenario is missing

``tests/test_expressions.py`` fails when an entry is missing (a changed or new trajectory).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from escortctl.scenario import cache

#: The bundled scenarios (a checkout's, beside the package).
SCENARIOS = Path(__file__).resolve().parent.parent.parent / "scenarios"
KIND = "derivatives"


@contextmanager
def _empty_cache() -> Iterator[Path]:
    """An empty user cache for the time of the block (``ESCORTCTL_CACHE``)."""
    previous = os.environ.get("ESCORTCTL_CACHE")
    with tempfile.TemporaryDirectory(prefix="escortctl-shipped-") as folder:
        os.environ["ESCORTCTL_CACHE"] = folder
        try:
            yield Path(folder) / KIND
        finally:
            if previous is None:
                del os.environ["ESCORTCTL_CACHE"]
            else:
                os.environ["ESCORTCTL_CACHE"] = previous


def _entries_written(folder: Path) -> dict[str, Any]:
    return {path.stem: json.loads(path.read_text()) for path in sorted(folder.glob("*.json"))}


def missing() -> dict[str, Any]:
    """The entries the bundled scenarios need that the package does not ship: what loading
    each with an empty user cache has to derive (so writes there)."""
    from escortctl import scenario

    with _empty_cache() as folder:
        for path in sorted(SCENARIOS.rglob("*.yaml")):
            scenario.load(path)
        return _entries_written(folder)


@contextmanager
def _nothing_shipped() -> Iterator[None]:
    """The package's entries out of sight for the time of the block (a derivation afresh)."""
    shipped = cache.shipped
    cache.shipped = lambda kind: {}  # type: ignore[assignment]
    try:
        yield
    finally:
        cache.shipped = shipped  # type: ignore[assignment]


def derive() -> dict[str, Any]:
    """Every entry the bundled scenarios need, derived afresh (sympy), ignoring those shipped."""
    from escortctl import scenario

    with _nothing_shipped(), _empty_cache() as folder:
        for path in sorted(SCENARIOS.rglob("*.yaml")):
            scenario.load(path)
        return _entries_written(folder)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 when a bundled scenario's entry is missing")
    args = parser.parse_args(argv)
    target = cache.shipped_file(KIND)
    if args.check:
        absent = missing()
        for key in absent:
            print(f"{target.name}: no entry {key}; run python -m escortctl.scenario.shipped")
        return 1 if absent else 0
    entries = derive()
    target.write_text("{\n" + ",\n".join(f"{json.dumps(key)}: {json.dumps(value)}"
                                         for key, value in sorted(entries.items())) + "\n}\n")
    print(f"{target}: {len(entries)} entries")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
