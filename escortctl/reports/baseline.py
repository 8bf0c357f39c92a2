"""Regression gates for CI: record the settling times of a ``check``, and compare a later
``check`` with them.

A baseline is JSON: per target (its scenario name), per criterion and subject, whether it passed
and its settling time. A later check regresses when a criterion that passed now fails, or when a
settling time is later than the baseline's by more than the tolerance (default 10 %), or it no
longer settles at all.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from escortctl.reports.check import TargetResult

VERSION = 1


def key(result: TargetResult) -> str:
    return result.scenario or result.target


def record(results: Sequence[TargetResult]) -> dict[str, Any]:
    """The baseline of ``results`` (unreadable targets are left out)."""
    targets: dict[str, Any] = {}
    for r in results:
        if r.outcome == "error":
            continue
        targets[key(r)] = {f"{v.criterion} {v.subject}": {"passed": v.passed,
                                                          "settling_time": v.settling_time}
                           for v in r.verdicts}
    return {"escortctl_baseline": VERSION, "targets": targets}


def dumps(results: Sequence[TargetResult]) -> str:
    """The baseline file of ``results`` (``--write-baseline``)."""
    return json.dumps(record(results), indent=2) + "\n"


def read(path: Path) -> dict[str, Any]:
    """A baseline file; ValueError with a one-line reason if it is not one."""
    from escortctl import files

    try:
        data = json.loads(files.read_regular(path, 64 * 1024 * 1024))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the baseline: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: cannot read the baseline ({exc})") from None
    if not isinstance(data, dict) or data.get("escortctl_baseline") != VERSION:
        raise ValueError(f"{path}: not an escortctl baseline (write one with --write-baseline)")
    return data


def regressions(result: TargetResult, baseline: dict[str, Any], tolerance: float) -> list[str]:
    """One line per regression of ``result`` against ``baseline``."""
    before = baseline["targets"].get(key(result))
    if before is None or result.outcome == "error":
        return []
    out = []
    for v in result.verdicts:
        name = f"{v.criterion} {v.subject}"
        old = before.get(name)
        if old is None:
            continue
        if old["passed"] and not v.passed:
            out.append(f"{name}: passed in the baseline, fails now")
            continue
        then, now = old["settling_time"], v.settling_time
        if then is None:
            continue
        if now is None:
            out.append(f"{name}: settled at {then:.3g} s in the baseline, never now")
        elif now > then * (1 + tolerance) + 1e-9:
            out.append(f"{name}: settles at {now:.3g} s, {100 * (now / then - 1):.0f} % later "
                       f"than the baseline's {then:.3g} s (tolerance {100 * tolerance:.0f} %)")
    return out


def apply(results: Sequence[TargetResult], baseline: dict[str, Any], tolerance: float,
          source: Path) -> list[TargetResult]:
    """``results`` gated by ``baseline`` (read from ``source``): each with its regressions, and
    a passing target that regressed turned into a failure that names the first one."""
    gated = []
    for result in results:
        found = regressions(result, baseline, tolerance)
        if found and result.outcome == "pass":
            result = dataclasses.replace(result, outcome="fail", message=(
                f"{len(found)} regressions against {source}: {found[0]}"))
        gated.append(dataclasses.replace(result, regressions=found))
    return gated
