"""A sweep's results: ``results.csv`` (written as trials finish), ``summary.md`` and plots.

``results.csv`` is the record: rows are appended and flushed to disk as batches finish, so an
interrupted sweep keeps every finished trial, and ``--resume`` reads them back; the summary and
the plots are computed from the file alone.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from escortctl.evaluation.criteria import CRITERIA
from escortctl.reports import Line
from escortctl.sweep.spec import Sweep, Variation, number, unresolved

RESULTS = "results.csv"
SUMMARY = "summary.md"
MANIFEST = "sweep.json"


def _text(value: Any) -> str:
    if value is True:
        return "true"
    if value is False:
        return "false"
    if value is None:
        return ""
    return str(value)


class ResultsFile:
    """results.csv: append rows durably, read them back, rewrite them sorted at the end."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)

    def read(self) -> list[dict[str, str]]:
        """The complete rows on disk (a last line cut off by a crash is dropped and the file
        repaired); raise ValueError if the header is not this sweep's."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            data = data[: data.rfind(b"\n") + 1]
            self._replace(data)
        reader = csv.DictReader(io.StringIO(data.decode()))
        if reader.fieldnames is not None and reader.fieldnames != self.columns:
            raise ValueError(f"{self.path}: its columns are not this sweep's")
        return [row for row in reader if row.get("trial", "").isdigit()]

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        with self.path.open("a", newline="") as handle:
            writer = csv.writer(handle)
            if new:
                writer.writerow(self.columns)
            for row in rows:
                writer.writerow([_text(row.get(c, "")) for c in self.columns])
            handle.flush()
            os.fsync(handle.fileno())

    def finish(self) -> list[dict[str, str]]:
        """Rewrite the file sorted by trial (atomically); return its rows."""
        rows = sorted(self.read(), key=lambda r: int(r["trial"]))
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(self.columns)
        writer.writerows([row.get(c, "") for c in self.columns] for row in rows)
        self._replace(buffer.getvalue().encode())
        return rows

    def _replace(self, data: bytes) -> None:
        temporary = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        with temporary.open("wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, self.path)


def wilson(successes: int, trials: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate (scipy's ``binomtest``)."""
    from scipy.stats import binomtest

    if trials == 0:
        return math.nan, math.nan
    interval = binomtest(successes, trials).proportion_ci(0.95, method="wilson")
    return float(interval.low), float(interval.high)


@dataclass
class Outcome:
    """What a sweep run did."""

    folder: Path
    trials: int  # in the sweep
    done_before: int  # rows found by --resume
    ran: int  # trials run now
    rows: list[dict[str, str]]
    plots: list[Path]
    interrupted: bool = False
    unresolved: int = 0  # trials that turned more than half a turn in a step (unresolved)
    seconds: float = 0.0  # the trials' wall time (any compile first included), not the plots'


def exit_code(outcome: Outcome) -> int:
    """``escortctl sweep``'s exit code: 130 interrupted, 1 when every draw was invalid (a typo
    in a ``vary`` path makes every trial invalid: nothing was measured), else 0."""
    if outcome.interrupted:
        return 130
    rows = outcome.rows
    return 1 if rows and all(r["status"] == "invalid" for r in rows) else 0


def summary_lines(outcome: Outcome) -> list[Line]:
    """What ``escortctl sweep`` prints: the success rate with its 95 % Wilson interval, what
    a resume did, where the results are, and (stderr) how to finish an interrupted sweep."""
    rows = outcome.rows
    ran = [r for r in rows if r["status"] != "invalid"]
    passed = sum(r["passed"] == "true" for r in ran)
    invalid = len(rows) - len(ran)
    lines = []
    if ran:
        low, high = wilson(passed, len(ran))
        lines.append(Line(f"success {passed} / {len(ran)} = {100 * passed / len(ran):.1f} % "
                          f"(95 % Wilson interval {100 * low:.1f} - {100 * high:.1f} %)"
                          + (f"; {invalid} invalid draws" if invalid else "")))
    elif rows:
        lines.append(Line(f"all {invalid} draws are invalid; first: {rows[0]['error']}"))
    if outcome.unresolved:
        lines.append(Line(f"warning: {outcome.unresolved} of {len(ran)} trials turned a robot "
                          "more than half a turn in one step, which the fixed step cannot "
                          f"resolve (see {outcome.folder / SUMMARY}); lower simulation.dt",
                          error=True))
    if outcome.done_before:
        lines.append(Line(f"resumed: {outcome.done_before} trials were done, {outcome.ran} run "
                          "now"))
    if outcome.ran and outcome.seconds > 0:
        lines.append(Line(f"{outcome.ran:,} trial{'s' * (outcome.ran != 1)} run in "
                          f"{outcome.seconds:.1f} s"))
    lines.append(Line(f"results: {outcome.folder / RESULTS}, {outcome.folder / SUMMARY}"
                      + (f", {len(outcome.plots)} plots" if outcome.plots else "")))
    if outcome.interrupted:
        lines.append(Line(f"interrupted: {len(rows)} of {outcome.trials} trials are in "
                          f"{outcome.folder / RESULTS}; run again with --resume to finish",
                          error=True))
    return lines


def _rate(rows: Sequence[dict[str, str]]) -> str:
    ran = [r for r in rows if r["status"] != "invalid"]
    k, n = sum(r["passed"] == "true" for r in ran), len(ran)
    if n == 0:
        return "- | - | -"
    low, high = wilson(k, n)
    return f"{k} / {n} | {100 * k / n:.1f} % | {100 * low:.1f} - {100 * high:.1f} %"


def winding_counts(rows: Sequence[dict[str, str]]) -> dict[int, int]:
    """Trials per winding number q of the column ``twist`` (completed runs on graphs with
    cycles), in order of q."""
    counts: dict[int, int] = {}
    for r in rows:
        if r["status"] == "completed" and r.get("twist", "") not in ("", None):
            counts[int(r["twist"])] = counts.get(int(r["twist"]), 0) + 1
    return dict(sorted(counts.items()))


def _twist_section(rows: Sequence[dict[str, str]], continuous: bool = False) -> list[str]:
    counts = winding_counts(rows)
    total = sum(counts.values())
    if not total:
        return []
    twisted = total - counts.get(0, 0)
    low, high = wilson(twisted, total)
    failed = [r for r in rows if r["status"] == "completed" and r.get("twist", "") != ""
              and r.get("spacing.passed") == "false"]
    explained = sum(int(r["twist"]) != 0 for r in failed)
    meaning = ("With control.bearings: continuous, q != 0 is no equilibrium: the law was "
               "still unwinding it when the run ended (docs/twisted-states.md)." if continuous
               else "q != 0 is an equilibrium of the wrapped law (18), which the paper's "
               "proof, on continuous bearings, does not reach, and from which the spacing "
               "cannot be met (docs/twisted-states.md).")
    lines = ["## Twisted states", "",
             "`twist` is the winding number q of the most twisted cycle of the graph at the "
             "end: the wrapped edge errors of (17) sum to 2 pi q around it. " + meaning, "",
             f"Twisted at the end: {twisted} / {total} = {100 * twisted / total:.1f} % "
             f"(95 % interval {100 * low:.1f} - {100 * high:.1f} %). Of the {len(failed)} "
             f"trials whose spacing failed, {explained} were twisted.", "",
             "| q | trials | share | 95 % interval |", "|---|---|---|---|"]
    for q, k in counts.items():
        low, high = wilson(k, total)
        lines.append(f"| {q:+d} | {k} | {100 * k / total:.1f} % | {100 * low:.1f} - "
                     f"{100 * high:.1f} % |")
    return [*lines, ""]


def _separation_section(ran: Sequence[dict[str, str]]) -> list[str]:
    """The smallest gap between two robots over every step of each trial (``min_separation``),
    and the trials in which a pair came into contact."""
    gaps = np.array([g for r in ran if (g := number(r.get("min_separation", ""))) is not None])
    if not gaps.size:
        return []
    collided = sum(int(r.get("contacts") or 0) > 0 for r in ran)
    return ["## Separation", "",
            f"The smallest gap between two robots' bodies over every step (m), over "
            f"{gaps.size} trials; {collided} of them had a collision (a gap below 0).", "",
            "| min | 5 % | 50 % | 95 % | max |", "|---|---|---|---|---|",
            "| " + " | ".join(f"{x:.3g}" for x in np.quantile(gaps, [0, 0.05, 0.5, 0.95, 1]))
            + " |", ""]


def summary(sweep: Sweep, rows: Sequence[dict[str, str]], plots: Sequence[Path] = ()) -> str:
    """summary.md: success rates with 95 % Wilson intervals (overall and per grid cell),
    settling-time quantiles, peaks and the invalid or failed trials."""
    lines = [f"# Sweep {Path(sweep.file).name}", "",
             f"Base scenario `{sweep.base_file}`, {sweep.trials} trials, seed {sweep.seed}; "
             f"{len(rows)} trials in `results.csv`.", ""]
    varied = ", ".join(f"`{v.path}` {v.kind} {list(v.args)}" for v in sweep.variations)
    lines += [f"Varied: {varied or 'nothing'}.", ""]
    counts = {s: sum(r["status"] == s for r in rows) for s in ("completed", "failed", "invalid")}
    lines += [f"Runs completed: {counts['completed']}; failed (non-finite state): "
              f"{counts['failed']}; invalid draws: {counts['invalid']}.", "",
              "## Success rate", "",
              "A trial succeeds when its run completed, every criterion passed and nothing else "
              "failed it (robots on one point, a step too coarse for the turns, a criterion "
              "not verified); invalid draws are left out. Intervals are 95 % Wilson score "
              "intervals.", "",
              "| trials | passed / ran | rate | 95 % interval |", "|---|---|---|---|",
              f"| all | {_rate(rows)} |", ""]
    if sweep.grid:
        names = [v.path for v in sweep.grid]
        lines += ["### Per grid cell", "", "| " + " | ".join(names)
                  + " | passed / ran | rate | 95 % interval |",
                  "|" + "---|" * (len(names) + 3)]
        for cell in range(sweep.cells):
            members = [r for r in rows if r["cell"] == str(cell)]
            if not members:
                continue
            values = " | ".join(members[0].get(n, "") for n in names)
            lines.append(f"| {values} | {_rate(members)} |")
        lines.append("")
    lines += ["## Settling times", "",
              "Over the trials that ran; a criterion whose worst subject never settled counts "
              "as never.", "",
              "| criterion | passed | settled | never | min | 5 % | 50 % | 95 % | max |",
              "|---|---|---|---|---|---|---|---|---|"]
    ran = [r for r in rows if r["status"] != "invalid"]
    for c in CRITERIA:
        judged = [r for r in ran if r.get(f"{c}.passed")]
        if not judged:
            continue
        times = np.array([t for r in judged if (t := number(r[f"{c}.settling_time"]))
                          is not None])
        passed = sum(r[f"{c}.passed"] == "true" for r in judged)
        never = len(judged) - times.size
        q = (np.quantile(times, [0, 0.05, 0.5, 0.95, 1]) if times.size
             else [math.nan] * 5)
        lines.append(f"| {c} | {passed} / {len(judged)} | {times.size} | {never} | "
                     + " | ".join(f"{x:.3g} s" for x in q) + " |")
    lines.append("")
    lines += _twist_section(rows, sweep.base is not None
                            and sweep.base.gains.bearings == "continuous")
    peaks = [(r["peak_speed"], r["peak_turn_rate"]) for r in ran if r["peak_speed"]]
    if peaks:
        speeds = np.array([float(a) for a, _ in peaks])
        turns = np.array([float(b) for _, b in peaks])
        lines += ["## Peak commands", "", "| | 50 % | 95 % | max |", "|---|---|---|---|",
                  "| peak abs(v) (m/s) | " + " | ".join(
                      f"{x:.3g}" for x in np.quantile(speeds, [0.5, 0.95, 1])) + " |",
                  "| peak abs(w) (rad/s) | " + " | ".join(
                      f"{x:.3g}" for x in np.quantile(turns, [0.5, 0.95, 1])) + " |", ""]
        over = unresolved(sweep, ran)
        if over:
            lines += [f"**{over} of {len(ran)} trials turned a robot more than half a turn in "
                      "one step** (peak abs(w), clipped to actuators.w_max, times "
                      "simulation.dt, above pi): the fixed step cannot resolve that motion, so "
                      "those runs are the step's, not the robots'; lower simulation.dt "
                      "(docs/method.md, One step).", ""]
    lines += _separation_section(ran)
    bad = [r for r in rows if r["status"] in ("invalid", "failed")]
    if bad:
        lines += ["## Invalid draws and failed runs", ""]
        errors: dict[str, list[str]] = {}
        got: dict[str, list[str]] = {}
        for r in bad:
            # Draws that fail alike, each with its own values, are one line that lists them
            # (a trial's several values joined by /).
            values = re.findall(r"\(got ([^)]*)\)", r["error"])
            key = f"{r['status']}: " + re.sub(r"\(got [^)]*\)", "(got ...)", r["error"])
            errors.setdefault(key, []).append(r["trial"])
            if values:
                got.setdefault(key, []).append("/".join(values))
        for key, trials in sorted(errors.items(), key=lambda kv: -len(kv[1]))[:20]:
            values = got.get(key, [])
            drawn = (f"; got {', '.join(values[:5])}{', ...' if len(values) > 5 else ''}"
                     if values else "")
            shown = ", ".join(trials[:10]) + (" ..." if len(trials) > 10 else "")
            lines.append(f"- {len(trials)} x {key}{drawn} (trials {shown})")
        lines.append("")
    kept = [r for r in rows if r.get("log")]
    if kept:
        lines += [f"Logs of {len(kept)} trials are kept (column `log`): open them in Foxglove "
                  "or run `escortctl check` / `escortctl plot` on them.", ""]
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    return "\n".join(lines)


def _groups(v: Variation, rows: Sequence[dict[str, str]],
            ) -> tuple[list[Any], list[str], np.ndarray]:
    """The x position of each row for variation ``v``, the tick labels (categories) or [] for
    a numeric axis, and each row's bin: a grid, a choice or a few whole numbers are
    categories; random numbers are cut into up to 10 bins of equal counts."""
    values = [r.get(v.path, "") for r in rows]
    numbers = [number(x) for x in values]
    few = len(set(values)) <= 12 and v.kind == "integer"
    if v.kind in ("grid", "choice") or few or None in numbers:
        labels = sorted(set(values), key=lambda x: (number(x) is None, number(x) or 0, x))
        which = np.array([labels.index(x) for x in values], dtype=int)
        return list(range(len(labels))), labels, which
    x = np.array(numbers, dtype=float)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, min(11, len(x) + 1))))
    if edges.size < 2:
        edges = np.array([x.min() - 0.5, x.max() + 0.5])
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    return list(0.5 * (edges[:-1] + edges[1:])), [], which


def _parameter_plot(v: Variation, rows: Sequence[dict[str, str]], folder: Path) -> Path:
    """success-<path>.png: above, the success rate per value (per bin of random draws) with
    its 95 % Wilson interval and the refused draws (invalid scenarios) as grey crosses below
    0 %; below, each criterion's settling time per trial against the value, with the median
    per bin, and the trials that never settled as triangles along the top."""
    import matplotlib.pyplot as plt

    centres, labels, which = _groups(v, rows)
    values = np.array([number(r.get(v.path, "")) if not labels else 0.0 for r in rows],
                      dtype=float)
    x = np.array([centres[k] for k in which], dtype=float) if labels else values
    ran = np.array([r["status"] != "invalid" for r in rows])
    success = np.array([r["passed"] == "true" for r in rows])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    points = []
    for k, centre in enumerate(centres):
        members = ran & (which == k)
        if members.any():
            low, high = wilson(int(success[members].sum()), int(members.sum()))
            points.append((centre, 100 * success[members].mean(), 100 * low, 100 * high))
    if points:
        c, rate, low, high = (np.array(column) for column in zip(*points, strict=True))
        top.errorbar(c, rate, yerr=[rate - low, high - rate], fmt="o-", capsize=4,
                     color="tab:blue", label="success rate, 95 % Wilson interval")
    refused = ~ran
    if refused.any():
        jitter = 0.08 * (np.arange(refused.sum()) % 5 - 2) if labels else 0.0
        top.plot(x[refused] + jitter, np.full(refused.sum(), -8.0), marker="x",
                 linestyle="none", color="0.45",
                 label=f"refused draws (invalid scenario): {int(refused.sum())}")
    top.set_ylim(-14, 105)
    top.set_ylabel("success rate (%)")
    top.grid(alpha=0.3)
    top.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncols=2,
               frameon=False)
    fig.suptitle(f"{v.path}: {int(ran.sum())} trials ran"
                 + (f", {int(refused.sum())} refused" if refused.any() else "")
                 + ("" if labels else f", in {len(centres)} bins of equal counts"))
    _settling_against(bottom, rows, x, which, centres, ran, bool(labels))
    bottom.set_xlabel(v.path)
    if labels:
        bottom.set_xticks(centres, labels)
    return _save(fig, folder / success_name(v.path))


def _settling_against(ax: Any, rows: Sequence[dict[str, str]], x: np.ndarray,
                      which: np.ndarray, centres: Sequence[Any], ran: np.ndarray,
                      categories: bool) -> None:
    """Each criterion's settling time per trial against the varied value (below the success
    rate), with the median per group; never settled: triangles along the top."""
    highest = 0.0
    never_at: list[tuple[str, np.ndarray]] = []
    for n, c in enumerate(CRITERIA):
        column = [r.get(f"{c}.settling_time", "") for r in rows]
        times = np.array([number(t) if t not in ("", "never") else np.nan for t in column])
        never = ran & np.array([t == "never" for t in column])
        if not (ran & np.isfinite(times)).any() and not never.any():
            continue
        color = f"C{n}"
        shift = (n - 1.5) * 0.06 if categories else 0.0
        keep = ran & np.isfinite(times)
        ax.plot(x[keep] + shift, times[keep], marker=".", linestyle="none", alpha=0.35,
                color=color, markersize=4)
        medians = [(centre + shift, float(np.median(times[keep & (which == k)])))
                   for k, centre in enumerate(centres) if (keep & (which == k)).any()]
        if medians:
            ax.plot(*zip(*medians, strict=True), marker="o", color=color, linewidth=1.2,
                    label=f"{c} (median)")
        highest = max(highest, float(np.nanmax(times[keep])) if keep.any() else 0.0)
        if never.any():
            never_at.append((color, x[never] + shift))
    for color, where in never_at:
        ax.plot(where, np.full(where.size, 1.08 * highest + 0.1), marker="^", linestyle="none",
                color=color, markersize=5)
    if never_at:
        ax.plot([], [], marker="^", linestyle="none", color="0.3", label="never settled")
    ax.set_ylabel("settling time (s)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper right", ncols=2)


def plot(sweep: Sweep, rows: Sequence[dict[str, str]], folder: Path) -> list[Path]:
    """success-<path>.png per varied value (success rate with Wilson intervals, binned for
    random draws, the refused draws, and the settling times against it), twist.png (trials
    per winding number, on graphs with cycles) and settling-<criterion>.png (histograms);
    return the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ran = [r for r in rows if r["status"] != "invalid"]
    written: list[Path] = []
    for v in sweep.variations:
        if v.kind != "random_box" and rows:
            written.append(_parameter_plot(v, rows, folder))
    counts = winding_counts(rows)
    if counts:
        total = sum(counts.values())
        bounds = [wilson(k, total) for k in counts.values()]
        shares = np.array([100 * k / total for k in counts.values()])
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.bar([f"{q:+d}" if q else "0 (untwisted)" for q in counts], shares,
               yerr=[shares - [100 * lo for lo, _ in bounds],
                     [100 * hi for _, hi in bounds] - shares],
               capsize=4, color=["tab:green" if q == 0 else "tab:red" for q in counts])
        ax.set_xlabel("winding number q of the edge errors at the end")
        ax.set_ylabel("trials (%), 95 % Wilson interval")
        ax.set_title(f"twisted states: {total - counts.get(0, 0)} of {total} trials")
        ax.grid(alpha=0.3, axis="y")
        written.append(_save(fig, folder / "twist.png"))
    for c in CRITERIA:
        times = [t for r in ran if (t := number(r.get(f"{c}.settling_time", ""))) is not None]
        if not times:
            continue
        never = sum(r.get(f"{c}.settling_time") == "never" for r in ran)
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(times, bins=min(40, max(5, len(times) // 10)), color="tab:blue")
        ax.set_xlabel(f"{c} settling time (s): the latest of its subjects")
        ax.set_ylabel("trials")
        ax.set_title(f"{c}: {len(times)} settled, {never} never")
        ax.grid(alpha=0.3)
        written.append(_save(fig, folder / f"settling-{c}.png"))
    return written


def success_name(path: str) -> str:
    """The success plot of a varied path: ``success-control-k1.png``."""
    return f"success-{path.replace('.', '-')}.png"


def plot_names(sweep: Sweep) -> list[str]:
    """Every plot a sweep may write, by name (for the outputs checked before it runs)."""
    return ([success_name(v.path) for v in sweep.variations] + ["twist.png"]
            + [f"settling-{c}.png" for c in CRITERIA])


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
