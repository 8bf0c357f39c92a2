import importlib.util
import shutil
import subprocess
import sys

import pytest

from .conftest import ROOT

# The test extra installs ruff into the suite's own environment: run that one (found even when
# the environment is not activated, as `.venv/bin/pytest` runs it), else one on PATH.
if importlib.util.find_spec("ruff") is not None:
    RUFF = [sys.executable, "-m", "ruff"]
else:
    RUFF = [shutil.which("ruff") or "ruff"]


@pytest.mark.skipif(importlib.util.find_spec("ruff") is None and shutil.which("ruff") is None,
                    reason="ruff is installed by the test extra")
def test_ruff_clean():
    result = subprocess.run([*RUFF, "check", "--no-cache", "."], cwd=ROOT, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stdout + result.stderr
