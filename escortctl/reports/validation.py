"""``escortctl validate``: what it prints about one scenario file.

An invalid file is its issues, one ``FILE:LINE:COL: field: message`` line each (stderr). A valid
one is its warnings (validation's, then those of :mod:`escortctl.evaluation.predict`), then
one line with the numbers validation found (stdout).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from escortctl.problem import counted
from escortctl.reports import Line


def validate(file: Path, settings: Sequence[str], allow_assumption_violations: bool = False,
             ) -> tuple[bool, list[Line]]:
    """Whether ``file`` (with ``settings``) is a valid scenario, and the lines to print."""
    from escortctl.evaluation.predict import analyze
    from escortctl.scenario import load
    from escortctl.scenario.errors import ScenarioError

    try:
        loaded = load(file, settings, allow_assumption_violations=allow_assumption_violations)
    except ScenarioError as exc:
        return False, [Line(str(issue), error=True) for issue in exc.issues]
    lines = [Line(str(warning), error=True) for warning in loaded.warnings]
    imp = loaded.problem.imperfections
    # The commands at t = 0 need the engine; they can only be a problem under actuator limits.
    limited = math.isfinite(imp.v_max) or math.isfinite(imp.w_max)
    # The forecast steps the transient, and lambda_2 is information only: analyze gives them
    # (validate stays fast, and imports no scipy for a large team).
    for f in analyze(loaded, commands=limited, use_forecast=False, connectivity=False):
        if f.verdict == "warning":
            value = "" if f.value is None else f" = {f.value:.4g}{f.unit}"
            note = f"; {f.note}" if f.note else ""
            lines.append(Line(f"{file}: warning: {f.topic}: {f.quantity}{value}{note} "
                              "(escortctl analyze for the rest)", error=True))
    p, facts = loaded.problem, loaded.facts
    lines.append(Line(f"{file}: valid ({counted(p.n, 'robot')}, "
                      f"{counted(p.edges.count, 'edge')}, smallest eigenvalue "
                      f"of H = {facts.smallest_eigenvalue:.4g}, peak target speed "
                      f"{facts.peak_target_speed:.4g} m/s)"))
    return True, lines
