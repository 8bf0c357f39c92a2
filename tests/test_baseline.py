"""Regression gates (issue 7): check --write-baseline, then --baseline catches a detuned gain."""

from __future__ import annotations

import json
import subprocess
import xml.etree.ElementTree as ET

import pytest

from .commandline import cli
from .conftest import PAPER

CASE4 = str(PAPER / "case-4.yaml")


def check(*args: str, cwd) -> subprocess.CompletedProcess:
    return cli("check", CASE4, *args, cwd=cwd)


# slow: five `escortctl check` commands, each a full 20 s case-4 run.
@pytest.mark.slow
def test_a_baseline_gate_catches_a_detuned_gain(tmp_path):
    done = check("--write-baseline", "base.json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    recorded = json.loads((tmp_path / "base.json").read_text())
    spacing = recorded["targets"]["paper-case-4"]["spacing r1-r2"]
    assert spacing["passed"] and 5 < spacing["settling_time"] < 6.5
    same = check("--baseline", "base.json", cwd=tmp_path)
    assert same.returncode == 0, same.stdout + same.stderr
    # h0 = 0.6 instead of 0.8: every criterion still passes, but the spacing settles ~30 % later.
    slow = check("--set", "control.h.gain=0.6", "--baseline", "base.json", "--junit", "r.xml",
                 cwd=tmp_path)
    assert slow.returncode == 1, slow.stdout
    assert "REGRESSION spacing r1-r2: settles at 7.48 s, 30 % later" in slow.stdout
    assert "PASS" in slow.stdout  # the criteria themselves pass
    cases = ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
    regressions = [c for c in cases if c.find("failure") is not None
                   and c.find("failure").get("type") == "regression"]
    assert {c.get("name") for c in regressions} >= {"baseline spacing r1-r2"}
    loose = check("--set", "control.h.gain=0.6", "--baseline", "base.json",
                  "--baseline-tolerance", "0.6", cwd=tmp_path)
    assert loose.returncode == 0, loose.stdout
    # A criterion that passed and now fails is a regression too (and a failure anyway).
    failing = check("--set", "criteria.spacing=0.0001", "--baseline", "base.json", cwd=tmp_path)
    assert failing.returncode == 1 and "passed in the baseline, fails now" in failing.stdout


def test_a_bad_baseline_file_is_a_usage_error(tmp_path):
    (tmp_path / "junk.json").write_text("{}")
    done = check("--baseline", "junk.json", cwd=tmp_path)
    assert done.returncode == 2 and "not an escortctl baseline" in done.stderr
    assert "Traceback" not in done.stderr
