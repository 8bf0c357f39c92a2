"""The corpus of bad scenarios in tests/bad/: each file has exactly one problem.

Every file starts with ``# expect: LINE: SUBSTRING``: validation must report exactly one issue,
at line LINE (``-`` for an issue without a line), whose text contains SUBSTRING.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

from escortctl.scenario import load
from escortctl.scenario.errors import ScenarioError

from .commandline import process

ROOT = Path(__file__).resolve().parent.parent
BAD = Path(__file__).resolve().parent / "bad"
CORPUS = sorted(BAD.glob("*.yaml"))
_EXPECT = re.compile(r"^# expect: (-|\d+): (.+?)\s*$")


def _expectation(path: Path) -> tuple[int | None, str]:
    # The first line is ASCII even in the non-UTF-8 file, so read bytes and decode one line.
    first = path.read_bytes().split(b"\n", 1)[0].decode("utf-8")
    match = _EXPECT.match(first)
    assert match, f"{path.name}: first line must be '# expect: LINE: SUBSTRING', got {first!r}"
    line, substring = match.groups()
    return (None if line == "-" else int(line)), substring


def test_corpus_is_large_enough() -> None:
    assert len(CORPUS) >= 30
    names = [p.name for p in CORPUS]
    assert all(re.match(r"^\d{2,3}-[a-z0-9-]+\.yaml$", n) for n in names), names


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_bad_file_gives_one_precise_issue(path: Path) -> None:
    line, substring = _expectation(path)
    file = str(path)
    with warnings.catch_warnings(record=True) as caught_warnings:
        warnings.simplefilter("always")
        with pytest.raises(ScenarioError) as caught:
            load(file)
    # A warning would reach the user's stderr as an extra, unformatted line.
    assert not caught_warnings, [str(w.message) for w in caught_warnings]
    issues = caught.value.issues
    shown = "\n".join(str(i) for i in issues)
    assert len(issues) == 1, f"expected exactly one issue, got {len(issues)}:\n{shown}"
    (issue,) = issues
    text = str(issue)
    assert text.startswith(file), text
    assert substring in text, f"{substring!r} not in {text!r}"
    assert issue.line == line, f"expected line {line}, got {issue.line}: {text}"
    assert "\n" not in text, text


def test_cli_reports_every_bad_file() -> None:
    files = [str(p.relative_to(ROOT)) for p in CORPUS]
    result = process("validate", *files, cwd=ROOT, timeout=600)
    assert result.returncode == 1, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-4000:]
    lines = result.stderr.splitlines()
    assert lines[-1] == f"{len(files)} of {len(files)} files are invalid", lines[-3:]
    problems = lines[:-1]
    for file in files:
        mine = [ln for ln in problems if ln.startswith(file + ":")]
        assert len(mine) == 1, f"{file}: expected one stderr line, got {len(mine)}: {mine}"
    assert len(problems) == len(files), "\n".join(problems)
    assert result.stdout == "", result.stdout
