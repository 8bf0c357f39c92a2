"""``escortctl compare``: two runs side by side, from their logs alone.

The table starts with the scenario parameters that differ between the two runs (each log
carries its scenario file and its ``--set`` overrides; both are resolved and compared field by
field, :func:`differences`), or one row ``scenario: same``. Then one row per measure: how each
run ended, and per criterion of (15)-(17) and the
estimate the latest settling time over its robots or edges, the worst error after
``criteria.after`` (with the robot or edge it belongs to) and the verdict; then the peak
commands over every step (the log's summary record, not only the logged samples). Each run is
judged by the criteria of its own embedded scenario, so a run with looser tolerances is not
flattered silently: a row says when the tolerances differ.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from escortctl.evaluation.criteria import CRITERIA
from escortctl.log.reader import JudgedLog, Log

#: Changes smaller than this fraction of the first run's value are called neither better nor
#: worse (settling times move by a sample with the log rate, peaks by round-off).
RELATIVE = 0.01

Value = float | str | None  # a number, a word (PASS, completed), None: never settled
#: The value of a criterion a run does not judge (no tolerance, or no robot left to judge).
NOT_JUDGED = "-"


@dataclass(frozen=True)
class Row:
    """One measure of both runs; ``subjects`` names the robot or edge behind a worst value."""

    metric: str
    unit: str
    values: tuple[Value, Value]
    subjects: tuple[str, str] = ("", "")
    lower_is_better: bool | None = True  # None: neither run is better for it
    resolution: float = 0.0  # differences up to this (or 1 % of A's value) are not a change
    parameter: bool = False  # a scenario parameter that differs (or "scenario: same")

    def cell(self, k: int) -> str:
        value, subject = self.values[k], self.subjects[k]
        if value is None:
            return "never" if self.metric.endswith("settled") else NOT_JUDGED
        text = value if isinstance(value, str) else _number(value, self.unit == "")
        return f"{text} ({subject})" if subject else text

    @property
    def change(self) -> str:
        """B against A: the difference and its ratio for numbers, ``A -> B`` for words."""
        a, b = self.values
        if a == b:
            return "same" if a is not None else ""
        if isinstance(a, float) and isinstance(b, float):
            text = f"{b - a:+.3g}"
            if a != 0 and math.isfinite(a) and math.isfinite(b):
                ratio = b / a
                text += (f" ({100 * (ratio - 1):+.0f} %)" if abs(ratio - 1) < 10
                         else f" (x {ratio:.3g})")
        else:
            text = f"{self.cell(0)} -> {self.cell(1)}"
        if self.worse:
            return f"{text}, worse"
        return f"{text}, better" if self.better else text

    @property
    def worse(self) -> bool:
        """Whether B is worse than A on this row (a later settling, a larger error, a FAIL)."""
        return self._order(*self.values)

    @property
    def better(self) -> bool:
        """Whether B is better than A on this row."""
        return self._order(*self.values[::-1])

    def _order(self, a: Value, b: Value) -> bool:
        """Whether ``b`` is worse than ``a``."""
        if self.lower_is_better is None or a == b or NOT_JUDGED in (a, b):
            return False
        if isinstance(a, float) and isinstance(b, float):
            if not (math.isfinite(a) and math.isfinite(b)):
                return math.isfinite(a) and not math.isfinite(b)
            step = b - a if self.lower_is_better else a - b
            return step > max(self.resolution, RELATIVE * abs(a))
        if self.metric.endswith("settled"):
            return a is not None and b is None
        return a in ("PASS", "completed") and b is not None


def _number(value: float, count: bool = False) -> str:
    if not math.isfinite(value):
        return str(value)
    return f"{value:,.0f}" if count and value == int(value) else f"{value:.3g}"


def _criterion_rows(ctx: tuple[JudgedLog, JudgedLog], name: str) -> list[Row]:
    tolerances = tuple(c.judged.mission.tolerances.get(name) for c in ctx)
    if tolerances == (None, None):
        return []
    unit = CRITERIA[name].unit
    rows = []
    if tolerances[0] != tolerances[1]:
        rows.append(Row(f"{name} tolerance", unit, tolerances, lower_is_better=None))
    settled: list[Value] = []
    worst: list[Value] = []
    subjects, verdict = [], []
    for c, tolerance in zip(ctx, tolerances, strict=True):
        overall = c.judged.by_criterion.get(name)
        if tolerance is None or overall is None:
            settled.append(NOT_JUDGED)
            worst.append(NOT_JUDGED)
            subjects.append("")
            verdict.append(NOT_JUDGED)
            continue
        settled.append(overall.settling_time)
        worst.append(float(overall.worst.worst))
        w = overall.worst
        subjects.append(f"{w.subject}-{w.partner}" if w.partner else w.subject)
        verdict.append("PASS" if overall.passed else "FAIL")
    after = " / ".join(dict.fromkeys(f"{c.judged.mission.tolerances.after:g}"
                                     for c, v in zip(ctx, verdict, strict=True)
                                     if v != NOT_JUDGED))
    # A settling time is known to a log sample; a worst error to a small part of the tolerance.
    sample = max(float(np.diff(c.log.t[:2])[0]) if c.log.t.size > 1 else 0.0 for c in ctx)
    tolerance = min(t for t in tolerances if t is not None)
    criterion = CRITERIA[name]
    if criterion.bound == "at least":  # a clearance: the closest value, and larger is better
        window = "over the whole run" if criterion.whole_run else f"after {after} s"
        rows.append(Row(f"{name} closest {window}", unit, (worst[0], worst[1]),
                        (subjects[0], subjects[1]), lower_is_better=False,
                        resolution=RELATIVE * tolerance))
        rows.append(Row(f"{name} verdict", "", (verdict[0], verdict[1])))
        return rows
    rows.append(Row(f"{name} settled", "s", (settled[0], settled[1]), resolution=sample))
    rows.append(Row(f"{name} worst after {after} s", unit, (worst[0], worst[1]),
                    (subjects[0], subjects[1]), resolution=RELATIVE * tolerance))
    rows.append(Row(f"{name} verdict", "", (verdict[0], verdict[1])))
    return rows


def _peak(ctx: JudgedLog, field: str) -> tuple[float, str]:
    """The peak |v| or |w| over every step from the summary record (over the logged samples
    when the log has none), and the robot it belongs to."""
    log = ctx.log
    values = log.peaks(field)
    if values is None:
        values = np.abs(log.v if field == "peak_speed" else log.w).max(axis=0, initial=0.0)
    k = int(np.nanargmax(values)) if values.size and not np.isnan(values).all() else 0
    return (float(values[k]) if values.size else math.nan), (log.ids[k] if log.ids else "")


def _end(ctx: JudgedLog) -> float | None:
    return float(ctx.log.t[-1]) if ctx.log.t.size else None


#: A leaf of a scenario: a number, a word, a list of them, or absent (None).
Leaf = Any
#: At most this many differing parameters are rows of the table (JSON lists them all).
MAX_PARAMETERS = 25


def _leaves(value: Any, path: str, out: dict[str, Leaf]) -> None:
    """The scenario dump ``value`` as {dotted path: leaf}, paths as ``--set`` takes them
    (``control.h.gain``, ``robots.0.x``); a list of plain values is one leaf."""
    if isinstance(value, dict):
        for key, item in value.items():
            _leaves(item, f"{path}.{key}" if path else str(key), out)
    elif isinstance(value, list) and any(isinstance(v, dict | list) for v in value):
        for k, item in enumerate(value):
            _leaves(item, f"{path}.{k}", out)
    else:
        out[path] = value


def differences(a: Log, b: Log) -> list[tuple[str, Leaf, Leaf]]:
    """The scenario parameters of ``a`` and ``b`` that differ, as (dotted path, value in A,
    value in B), in the order of the scenario format; each log's scenario file with its
    ``--set`` overrides, resolved by the loader (defaults filled in, degrees in rad)."""
    found: list[dict[str, Leaf]] = []
    for log in (a, b):
        leaves: dict[str, Leaf] = {}
        _leaves(log.scenario().model_dump(mode="json"), "", leaves)
        found.append(leaves)
    paths = list(dict.fromkeys([*found[0], *found[1]]))
    return [(p, found[0].get(p), found[1].get(p)) for p in paths
            if found[0].get(p) != found[1].get(p)]


def leaf_text(value: Leaf) -> str:
    """A parameter's value in a cell: numbers as briefly as they print, text on one line and
    cut at 40 characters, ``absent`` for a field one scenario does not have."""
    if value is None:
        return "absent"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(leaf_text(v) for v in value) + "]"
    text = " ".join(str(value).split())
    return text if len(text) <= 40 else text[:37] + "..."


def parameter_rows(a: Log, b: Log) -> list[Row]:
    """The rows of the parameters that differ (``control.h.gain | 0.8 | 0.4 | 0.8 -> 0.4``),
    or the one row ``scenario | same``."""
    found = differences(a, b)
    if not found:
        return [Row("scenario", "", ("same", "same"), lower_is_better=None, parameter=True)]
    return [Row(path, "", (leaf_text(va), leaf_text(vb)), lower_is_better=None, parameter=True)
            for path, va, vb in found]


def shown(table: Sequence[Row]) -> list[Row]:
    """The rows a reader sees: at most :data:`MAX_PARAMETERS` parameters, then a row saying
    how many more differ (``--json`` lists every one)."""
    parameters = [r for r in table if r.parameter]
    if len(parameters) <= MAX_PARAMETERS:
        return list(table)
    more = Row(f"... {len(parameters) - MAX_PARAMETERS} more parameters differ (--json lists "
               "them)", "", (None, None), lower_is_better=None, parameter=True)
    return [*parameters[:MAX_PARAMETERS], more, *(r for r in table if not r.parameter)]


def rows(a: JudgedLog, b: JudgedLog) -> list[Row]:
    """The side-by-side table of runs ``a`` and ``b``: the parameters that differ, then how
    each run ended and a group of rows per registered criterion that either judges."""
    pair = (a, b)
    out = [*parameter_rows(a.log, b.log),
           Row("status", "", (a.log.status, b.log.status)),
           Row("robots", "", (float(len(a.log.ids)), float(len(b.log.ids))),
               lower_is_better=None),
           Row("simulated", "s", (_end(a), _end(b)), lower_is_better=None)]
    for name in CRITERIA:
        out += _criterion_rows(pair, name)
    for field, label, unit in (("peak_speed", "peak |v|", "m/s"),
                               ("peak_turn_rate", "peak |w|", "rad/s")):
        (va, sa), (vb, sb) = _peak(a, field), _peak(b, field)
        out.append(Row(label, unit, (va, vb), (sa, sb)))
    return out


def markdown(table: Sequence[Row], labels: Sequence[str]) -> str:
    """The table as GitHub Markdown; the change column is B against A."""
    head = f"| measure | {labels[0]} | {labels[1]} | change |\n|---|---|---|---|\n"
    def escape(text: str) -> str:
        return text.replace("|", "\\|")

    body = "".join(f"| {escape(r.metric)}{f' ({r.unit})' if r.unit else ''} | "
                   f"{escape(r.cell(0))} | {escape(r.cell(1))} | {escape(r.change)} |\n"
                   for r in shown(table))
    return head + body


def write_markdown(path: Path, table: Sequence[Row], labels: Sequence[str],
                   logs: Sequence[Path]) -> None:
    """``path``: a title, the two logs and :func:`markdown`'s table, replaced atomically."""
    temporary = path.with_name(f".{path.name}.partial")
    temporary.write_text(f"# {labels[0]} vs {labels[1]}\n\n{labels[0]}: {logs[0]}  \n"
                         f"{labels[1]}: {logs[1]}\n\n" + markdown(table, labels))
    temporary.replace(path)


def as_json(table: Sequence[Row], labels: Sequence[str], paths: Sequence[str]) -> str:
    """The table as JSON: the parameters that differ (path, both values as the table shows
    them), and per row both values (null: never settled or not a number, "-": not judged) and
    subjects."""
    def plain(value: Value) -> Value:
        return None if isinstance(value, float) and not math.isfinite(value) else value

    return json.dumps({
        "runs": [{"label": label, "log": path} for label, path in zip(labels, paths,
                                                                       strict=True)],
        "parameters": [{"path": r.metric, "values": list(r.values)} for r in table
                       if r.parameter and r.metric != "scenario"],
        "rows": [{"measure": r.metric, "unit": r.unit, "values": [plain(v) for v in r.values],
                  "subjects": list(r.subjects), "b_worse": r.worse} for r in table]},
        indent=2, allow_nan=False) + "\n"


def labels(log_a: Path, log_b: Path, given: Sequence[str] | None) -> list[str]:
    """The names of the two runs: ``given`` (two different ones), else the file names, or A
    and B when those are the same; ValueError for any other ``given``."""
    if given is not None:
        if len(given) != 2 or given[0] == given[1]:
            raise ValueError("give --label twice, with two different names (one per log)")
        return list(given)
    return [log_a.stem, log_b.stem] if log_a.stem != log_b.stem else ["A", "B"]


def rich_table(table: Sequence[Row], names: Sequence[str]) -> Any:
    """The table for a terminal (a rich Table; the change column red where B is worse)."""
    from rich.table import Table
    from rich.text import Text

    # Plain Text cells: labels and file names are the user's, not rich markup.
    view = Table(title=Text(f"{names[0]} vs {names[1]} (change: {names[1]} against "
                            f"{names[0]})"), title_justify="left")
    view.add_column("measure")
    view.add_column(Text(names[0]), justify="right")
    view.add_column(Text(names[1]), justify="right")
    view.add_column("change", justify="right")
    rows_ = shown(table)
    for k, row in enumerate(rows_):
        last = row.parameter and (k + 1 == len(rows_) or not rows_[k + 1].parameter)
        view.add_row(Text(f"{row.metric}{f' ({row.unit})' if row.unit else ''}"),
                     Text(row.cell(0)), Text(row.cell(1)),
                     Text(row.change, style="red" if row.worse else ""), end_section=last)
    return view
