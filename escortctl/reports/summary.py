"""The run summary printed by ``escortctl run``: one row per robot, then the verdicts."""

from __future__ import annotations

import math

import numpy as np
from rich.console import Console
from rich.table import Table

from escortctl.evaluation.criteria import CRITERIA
from escortctl.evaluation.judged import shown_twists
from escortctl.evaluation.measures import edge_names
from escortctl.reports import Line, quantity
from escortctl.run import Report


def _settled(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} s"


def _number(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.3g}"


#: Robots listed in the summary table; the verdict lines cover every robot.
MAX_ROWS = 20


def robot_table(report: Report, stacked: bool = False) -> Table:
    """Per robot: each error at the end (and when it settled within the scenario's
    tolerance), then the peak commands over every step. Large teams list their first
    :data:`MAX_ROWS` robots. ``stacked``: each settling time under its error, for a terminal
    too narrow for the table (80 columns)."""
    problem = report.problem
    tolerances = report.judged.mission.tolerances
    table = Table(title=f"{problem.name}: {report.status} at t = "
                  f"{report.steps * problem.dt:.4g} s; final error (settling time)",
                  title_justify="left", padding=(0, 0 if stacked else 1))
    table.add_column("robot")
    for criterion in CRITERIA.values():
        table.add_column(criterion.heading, justify="right")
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
        criterion = CRITERIA[name]
        if (criterion.bound == "at least" and criterion.partner is not None
                and report.closest_approach is not None):
            # A gap between two robots: the closest over every step is the engine's own
            # (exact), not the logged samples' (see evaluation.samples.clearance).
            closest = report.closest_approach[columns].min() if columns else np.inf
            return "-" if not np.isfinite(closest) else _number(float(closest))
        if name not in measures.errors:
            return "-"
        values = measures.of(name)
        if CRITERIA[name].bound == "at least":  # a clearance: the closest over the whole run
            closest = values[:, columns].min() if values.size and columns else np.inf
            return "-" if not np.isfinite(closest) else _number(float(closest))
        if values.shape[0]:
            columns = [c for c in columns if measures.active(name)[-1, c]]
        if not columns or values.shape[0] == 0:
            return "-"
        text = _number(float(np.max(values[-1, columns])))
        if tolerances.get(name) is None:
            return text
        times = [by_subject[(name, s)].settling_time for s in subjects if (name, s) in by_subject]
        settled = "never" if None in times else _settled(max(times)) if times else "-"
        return f"{text}{chr(10) if stacked else ' '}({settled})"

    for k, rid in enumerate(problem.ids[:MAX_ROWS]):
        incident = np.flatnonzero((problem.edges.i == k) | (problem.edges.j == k)).tolist()
        failed = measures.robot_active.shape[0] and not measures.robot_active[-1, k]
        row = [f"{rid} (failed)" if failed else rid]
        for name, criterion in CRITERIA.items():
            if criterion.subject == "edge":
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


def fitted_table(report: Report, console: Console) -> Table:
    """:func:`robot_table` as ``console`` has room for it: stacked where it is narrower than
    the table (an 80-column terminal, where rich cut the numbers short: "4.44e-...")."""
    table = robot_table(report)
    wide = console.options.update(width=1 << 20)  # (measure clamps to the options' width)
    if console.measure(table, options=wide).maximum <= console.width:
        return table
    return robot_table(report, stacked=True)


def event_lines(report: Report) -> list[str]:
    """The run's events (failures, first saturations, a disconnected graph, ...)."""
    return [f"event t = {e.t:.3f} s: {e.level}: {e.message}" for e in report.events]


def verdict_lines(report: Report) -> list[str]:
    """One line per criterion: worst value after `after` against the tolerance, PASS/FAIL."""
    after = report.judged.mission.tolerances.after
    lines = []
    for name, overall in report.judged.by_criterion.items():
        worst = overall.worst
        settled = _settled(overall.settling_time)
        verdict = "PASS" if overall.passed else "FAIL"
        if worst.at_least:
            pair = f"{worst.subject}-{worst.partner}" if worst.partner else worst.subject
            window = "over the whole run" if worst.whole_run else f"after {after:g} s"
            when = f"t = {worst.time:.3g} s"
            exact = report.separation
            if name == "separation" and exact is not None and exact.gap == worst.worst:
                pair, when = "-".join(exact.pair), f"t = {exact.time:.4g} s, every step"
            lines.append(f"{verdict}  {name}: closest {worst.worst:.3g} {CRITERIA[name].unit} "
                         f"({pair} at {when}) {window}, at least {worst.tolerance:g}")
            continue
        lines.append(f"{verdict}  {name}: worst {worst.worst:.3g} "
                     f"{CRITERIA[name].unit} ({worst.subject}) after {after:g} s, tolerance "
                     f"{quantity(worst.tolerance, CRITERIA[name].unit)}; settled {settled}")
    exact = report.separation
    if exact is not None and "separation" not in report.judged.by_criterion and (
            "separation" not in report.judged.unmeasured):
        contacts = f"; {exact.contacts} contacts" if exact.contacts else ""
        lines.append(f"-     separation: closest {exact.gap:.3g} m ({'-'.join(exact.pair)} at "
                     f"t = {exact.time:.4g} s, every step{contacts}); no floor set "
                     f"(criteria.separation)")
    lines += [f"-     {name}: not judged: {why}" for name, why in report.judged.not_judged.items()]
    # What fails the run beside the criteria's verdicts, as check says it.
    lines += [f"FAIL  {line}" for line in report.judged.problems()]
    return lines


def twist_lines(report: Report) -> list[str]:
    """One line per twisted cycle at the end of the run
    (:attr:`escortctl.evaluation.judged.Judged.twists`)."""
    return [f"TWISTED  {line}" for line in shown_twists([str(t) for t in report.judged.twists])]


def run_lines(report: Report) -> list[Line]:
    """What ``escortctl run`` prints below the table: events, verdicts, twisted cycles, how an
    unfinished run ended (stderr), the log and the timing."""
    lines = [Line(text) for text in event_lines(report) + verdict_lines(report)
             + twist_lines(report)]
    if report.reason:
        lines.append(Line(f"{report.file}: run {report.status}: {report.reason}", error=True))
    if report.log_path is None:
        lines.append(Line("log: none (--no-log)"))
    else:
        lines.append(Line(f"log: {report.log_path}"
                          + (" (replaced the earlier log there)" if report.replaced else "")))
    compiling = (f" ({report.compile_time:.1f} s of it compiling the engine, once)"
                 if report.compile_time >= 0.5 else "")
    rate = report.steps_per_second
    engine = (f"{report.engine} engine" if report.stand_in is None
              else f"{report.engine} engine, its {report.stand_in} variant standing in")
    if report.plain:
        engine += ", its kernel as plain Python (not compiled here yet)"
    # Not "wall time": the process's own start (imports) is not in it, and read as the
    # command's time it was a third of what `time escortctl run` said on a slow host.
    done = "simulated" if report.log_path is None else "simulated and logged"
    lines.append(Line(f"{done} in {report.wall_time:.2f} s{compiling}, {rate:,.0f} steps/s "
                      f"({rate * report.problem.n:,.0f} robot-steps/s, {engine})"))
    return lines
