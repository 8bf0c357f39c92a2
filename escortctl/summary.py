"""The run summary printed by ``escortctl run``: one row per robot, then the verdicts."""

from __future__ import annotations

import math

import numpy as np
from rich.table import Table

from escortctl.evaluation import CRITERIA, UNITS, Verdict
from escortctl.runner import Report

_HEADINGS = {"radius": "|r-R| m", "angular_velocity": "|phi'-w_d| rad/s",
             "spacing": "spacing rad", "estimation": "|q_it-q_t| m"}


def _settled(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} s"


def _number(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.3g}"


def robot_table(report: Report) -> Table:
    """Per robot: final errors, settling times within the scenario's tolerances, peaks."""
    problem = report.loaded.problem
    criteria = problem.criteria
    table = Table(title=f"{problem.name}: {report.status} at t = "
                  f"{report.steps * problem.dt:.4g} s", title_justify="left")
    table.add_column("robot")
    for name in CRITERIA:
        table.add_column(_HEADINGS[name], justify="right")
        if getattr(criteria, name) is not None:
            table.add_column("settled", justify="right")
    table.add_column("peak |v| m/s", justify="right")
    table.add_column("peak |w| rad/s", justify="right")
    measures = report.measures
    final = {name: measures.of(name)[-1] if measures.of(name).shape[0] else
             np.full(measures.of(name).shape[1], np.nan) for name in CRITERIA}
    by_subject = {(v.criterion, v.subject): v for v in report.verdicts}
    edges = [(problem.ids[i], problem.ids[j]) for i, j in zip(problem.edges.i, problem.edges.j,
                                                               strict=True)]
    for k, rid in enumerate(problem.ids):
        row = [rid]
        incident = [e for e, (a, b) in enumerate(edges) if rid in (a, b)]
        for name in CRITERIA:
            if name == "spacing":
                values = [final[name][e] for e in incident]
                row.append(_number(max(values)) if values else "-")
                if criteria.spacing is not None:
                    times = [by_subject[("spacing", f"{edges[e][0]}-{edges[e][1]}")].settling_time
                             for e in incident if ("spacing", f"{edges[e][0]}-{edges[e][1]}")
                             in by_subject]
                    row.append("-" if not times else "never" if None in times
                               else _settled(max(times)))
            else:
                row.append(_number(final[name][k]))
                if getattr(criteria, name) is not None:
                    verdict = by_subject.get((name, rid))
                    row.append(_settled(verdict.settling_time) if verdict else "-")
        row += [_number(report.peak_speed[k]), _number(report.peak_turn_rate[k])]
        table.add_row(*row)
    return table


def verdict_lines(report: Report) -> list[str]:
    """One line per criterion: worst value after `after` against the tolerance, PASS/FAIL."""
    after = report.loaded.problem.criteria.after
    lines = []
    for name in CRITERIA:
        group: list[Verdict] = [v for v in report.verdicts if v.criterion == name]
        if not group:
            continue
        worst = max(group, key=lambda v: v.worst)
        settle = [v.settling_time for v in group]
        settled = "never" if None in settle else f"{max(settle):.2f} s"
        status = "PASS" if all(v.passed for v in group) else "FAIL"
        lines.append(f"{status}  {name}: worst {worst.worst:.3g} {UNITS[name]} ({worst.subject}) "
                     f"after {after:g} s, tolerance {worst.tolerance:g}; settled {settled}")
    return lines
