"""docs/python-api.md is a tutorial that runs: its Python blocks, in order, in one namespace,
from a folder that holds the repository's scenarios (issue 15)."""

from __future__ import annotations

import re

import pytest

from .conftest import ROOT

PAGE = ROOT / "docs" / "python-api.md"


def blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", PAGE.read_text(), flags=re.S | re.M)


def test_the_tutorial_has_code() -> None:
    assert len(blocks()) >= 8


@pytest.mark.slow  # about 3 s: two 12 s runs of case 4, the full 20 s one, six batched trials
def test_the_tutorial_runs(tmp_path, monkeypatch, capsys) -> None:
    pytest.importorskip("pandas")
    pytest.importorskip("matplotlib")
    for folder in ("scenarios", "sweeps"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    (tmp_path / "runs").mkdir()
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "tutorial"}
    for k, code in enumerate(blocks()):
        exec(compile(code, f"{PAGE.name} block {k + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "('r1', 'r2', 'r3')" in out
    assert "all 11 criteria met" in out
    assert (tmp_path / "case-4-trajectories.png").stat().st_size > 10_000
    assert (tmp_path / "runs" / "case-4-k1-3-edges.csv").read_text().startswith(
        "t_s,i,j,delta_rad,error_rad,active\n")
