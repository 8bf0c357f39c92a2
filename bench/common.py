"""What the benchmark scripts share: a child process's cost, and their sections of RESULTS.md.

Scripts in bench/ run as scripts (``python bench/<name>.py``), so bench/ is on the path and
they import this module as ``common``.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "RESULTS.md"


def child_cost(command: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one run of ``command``: the child's own CPU time and
    memory (``wait4``), not this process's. Exits with the child's stderr if it fails."""
    start = time.perf_counter()
    child = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if status != 0:
        error = child.stderr.read().decode() if child.stderr else ""
        raise SystemExit(f"{' '.join(command)} failed: {error}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def record_section(heading: str, text: str) -> None:
    """Put ``text`` (which starts with ``heading``) in RESULTS.md: in place of the section of
    that heading if there is one (up to the next ``## ``), else at the end."""
    old = RESULTS.read_text()
    if heading in old:
        head, _, rest = old.partition(heading)
        tail = rest[rest.find("\n## "):] if "\n## " in rest else ""
        old = head.rstrip() + "\n\n" + text + tail
    else:
        old = old.rstrip() + "\n\n" + text
    RESULTS.write_text(old.rstrip() + "\n")


def tree_at(ref: str, folder: Path) -> Path:
    """The ``escortctl`` package as it was at git ``ref``, extracted under ``folder/before``
    (put that folder first on PYTHONPATH to run the older code)."""
    before = folder / "before"
    before.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "escortctl"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(before)], input=archive, check=True)
    return before
