from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").rglob("*.yaml"))
PAPER = ROOT / "scenarios" / "paper"


@pytest.fixture
def case4_text() -> str:
    """The scenario example of the format's specification (issue #2), exactly as written."""
    return (ROOT / "tests" / "data" / "issue-example.yaml").read_text()
