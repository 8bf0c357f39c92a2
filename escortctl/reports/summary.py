"""The run summary printed by ``escortctl run``: one row per robot, then the verdicts."""

from __future__ import annotations

import math

import numpy as np
from rich.table import Table

from escortctl.evaluation.measures import CRITERIA, UNITS, Verdict, edge_names, twists
from escortctl.run import Report

_HEADINGS = {"radius": "|r-R| m", "angular_velocity": "|phi'-w_d| rad/s",
             "spacing": "spacing rad", "estimation": "|q_it-q_t| m"}


def _settled(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} s"


def _number(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.3g}"


#: Robots listed in the summary table; the verdict lines cover every robot.
MAX_ROWS = 20


def robot_table(report: Report) -> Table:
    """Per robot: each error at the end (and when it settled within the scenario's
    tolerance), then the peak commands over every step. Large teams list their first
    :data:`MAX_ROWS` robots."""
    problem = report.loaded.problem
    tolerances = problem.tolerances
    table = Table(title=f"{problem.name}: {report.status} at t = "
                  f"{report.steps * problem.dt:.4g} s; final error (settling time)",
                  title_justify="left")
    table.add_column("robot")
    for name in CRITERIA:
        table.add_column(_HEADINGS[name], justify="right")
    table.add_column("peak |v| m/s", justify="right")
    table.add_column("peak |w| rad/s", justify="right")
    limits = problem.imperfections
    clipped = (report.saturated_steps if np.isfinite(limits.v_max) or np.isfinite(limits.w_max)
               else None)
    if clipped is not None:
        table.add_column("clipped steps", justify="right")
    measures = report.measures
    by_subject = {(v.criterion, v.subject): v for v in report.verdicts}
    edges = edge_names(problem.ids, problem.edges.i, problem.edges.j)

    def cell(name: str, columns: list[int], subjects: list[str]) -> str:
        values = measures.of(name)
        if values.shape[0]:
            columns = [c for c in columns if measures.active(name)[-1, c]]
        if not columns or values.shape[0] == 0:
            return "-"
        text = _number(float(np.max(values[-1, columns])))
        if tolerances.get(name) is None:
            return text
        times = [by_subject[(name, s)].settling_time for s in subjects if (name, s) in by_subject]
        settled = "never" if None in times else _settled(max(times)) if times else "-"
        return f"{text} ({settled})"

    for k, rid in enumerate(problem.ids[:MAX_ROWS]):
        incident = np.flatnonzero((problem.edges.i == k) | (problem.edges.j == k)).tolist()
        failed = measures.robot_active.shape[0] and not measures.robot_active[-1, k]
        row = [f"{rid} (failed)" if failed else rid]
        for name in CRITERIA:
            if name == "spacing":
                row.append(cell(name, incident, [edges[e] for e in incident]))
            else:
                row.append(cell(name, [k], [rid]))
        row += [_number(report.peak_speed[k]), _number(report.peak_turn_rate[k])]
        if clipped is not None:
            row.append(str(int(clipped[k])))
        table.add_row(*row)
    if problem.n > MAX_ROWS:
        table.caption = f"{problem.n - MAX_ROWS:,} more robots not listed" + (
            "; the lines below judge every robot" if report.verdicts else "")
    return table


def event_lines(report: Report) -> list[str]:
    """The run's events (failures, first saturations, a disconnected graph, ...)."""
    return [f"event t = {e.t:.3f} s: {e.level}: {e.message}" for e in report.events]


def verdict_lines(report: Report) -> list[str]:
    """One line per criterion: worst value after `after` against the tolerance, PASS/FAIL."""
    after = report.loaded.problem.tolerances.after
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


def twist_lines(report: Report) -> list[str]:
    """One line per twisted cycle at the end of the run (:func:`escortctl.evaluation.twists`)."""
    problem = report.loaded.problem
    found = twists(report.measures, problem.ids, problem.edges.i, problem.edges.j)
    return [f"TWISTED  {t}" for t in found]
