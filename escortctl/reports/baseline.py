"""Regression gates for CI: record the settling times of a ``check``, and compare a later
``check`` with them.

A baseline is JSON: per target (its scenario name), per criterion and subject, whether it passed
and its settling time. A later check regresses when a criterion that passed now fails, or when a
settling time is later than the baseline's by more than the tolerance (default 10 %), or it no
longer settles at all; and when the baseline does not know the target (a new or renamed
scenario) or judged a criterion that is no longer judged, so that a gate never waves through
what it cannot compare.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from escortctl.reports.check import TargetResult

VERSION = 1


def key(result: TargetResult) -> str:
    return result.scenario or result.target


def record(results: Sequence[TargetResult]) -> dict[str, Any]:
    """The baseline of ``results`` (unreadable targets are left out); ValueError when two
    targets share a name (one would be gated against the other's times)."""
    targets: dict[str, Any] = {}
    for r in results:
        if r.outcome == "error":
            continue
        if key(r) in targets:
            raise ValueError(f"two targets are named {key(r)!r} (a baseline keys them by "
                             f"scenario name): rename one, or write their baselines apart")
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
    targets = data.get("targets")
    if not isinstance(targets, dict):
        raise ValueError(f"{path}: targets: expected a mapping of scenario names")
    for target, criteria in targets.items():
        if not isinstance(criteria, dict):
            raise ValueError(f"{path}: targets.{target}: expected a mapping of criteria")
        for name, entry in criteria.items():
            where = f"{path}: targets.{target}.{name}"
            if (not isinstance(entry, dict) or not isinstance(entry.get("passed"), bool)
                    or "settling_time" not in entry):
                raise ValueError(f"{where}: expected {{passed: true or false, settling_time: "
                                 f"s or null}}")
            time = entry.get("settling_time")
            if time is not None and (isinstance(time, bool) or not isinstance(time, int | float)
                                     or not math.isfinite(time) or time < 0):
                raise ValueError(f"{where}.settling_time: expected a number of seconds >= 0 "
                                 f"or null, got {json.dumps(time)}")
    return data


def regressions(result: TargetResult, baseline: dict[str, Any], tolerance: float) -> list[str]:
    """One line per regression of ``result`` against ``baseline``."""
    if result.outcome == "error":
        return []
    before = baseline["targets"].get(key(result))
    if before is None:  # a gate that does not know a target must not wave it through
        return [f"{key(result)}: not in the baseline (a new or renamed scenario: write the "
                f"baseline again with --write-baseline)"]
    out = []
    judged = {f"{v.criterion} {v.subject}" for v in result.verdicts}
    # (a criterion said not to apply now, a lone robot's separation, is not one removed)
    out += [f"{name}: judged in the baseline, not now (a criterion or subject removed)"
            for name in before
            if name not in judged and name.split(" ", 1)[0] not in result.not_judged]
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
            later = f"{100 * (now / then - 1):.0f} % later" if then > 0 else "later"
            out.append(f"{name}: settles at {now:.3g} s, {later} than the baseline's "
                       f"{then:.3g} s (tolerance {100 * tolerance:.0f} %)")
    return out


def apply(results: Sequence[TargetResult], baseline: dict[str, Any], tolerance: float,
          source: Path) -> list[TargetResult]:
    """``results`` gated by ``baseline`` (read from ``source``): each with its regressions, and
    a passing target that regressed turned into a failure that names the first one."""
    gated = []
    for result in results:
        found = regressions(result, baseline, tolerance)
        if found and result.outcome == "pass":
            many = "regression" if len(found) == 1 else "regressions"
            result = dataclasses.replace(result, outcome="fail", message=(
                f"{result.target}: {len(found)} {many} against {source}: {found[0]}"))
        gated.append(dataclasses.replace(result, regressions=found))
    return gated
