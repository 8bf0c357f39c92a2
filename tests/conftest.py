from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

# CI gets the same examples every run (a red CI must mean a change broke something); local
# runs draw new ones, which is how new bugs are found.
settings.register_profile("ci", derandomize=True)

# The derivative cache starts empty for every test session (and never touches the user's),
# but the compiled engine is kept across sessions (it takes a minute to compile, and its folder
# is keyed on its sources, so it cannot be stale): under NUMBA_CACHE_DIR, set before numba
# is imported, in the user's cache.
if "NUMBA_CACHE_DIR" not in os.environ:
    from escortctl.files import cache_root

    _root = cache_root()
    if _root is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(_root / "tests")
os.environ["ESCORTCTL_CACHE"] = tempfile.mkdtemp(prefix="escortctl-test-cache-")
# A first `escortctl run` on a machine without the compiled kernel runs on numpy while the
# kernel compiles in the background; tests that run the CLI expect the engine they ask for.
os.environ["ESCORTCTL_BACKGROUND_COMPILE"] = "0"
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").rglob("*.yaml"))
PAPER = ROOT / "scenarios" / "paper"


@pytest.fixture
def case4_text() -> str:
    """The scenario example of the format's specification (issue #2), exactly as written."""
    return (ROOT / "tests" / "data" / "issue-example.yaml").read_text()
