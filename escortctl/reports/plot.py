"""The paper's figures from a log alone (headless, matplotlib's Agg backend).

Panels: ``trajectories`` (Figs. 4a-7a), ``radius`` (4b-7b), ``angular-velocity`` (4c-7c),
``spacing`` (4d-7d), ``estimation`` (Fig. 3), ``inputs`` (v_i and w_i) and ``sheet`` (the four
panels of Fig. 4 on one figure); a registered criterion that names a panel of its own gets
its error drawn per robot or edge (:func:`criterion_errors`). Every measure is recomputed from
the log's raw samples by :mod:`escortctl.evaluation` (:meth:`escortctl.log.reader.Log.judged`);
the scenario comes from the log's attachment.

Each panel draws one or more :class:`Run` objects on the same axes: ``plot`` draws one log,
``compare`` two, told apart by line style (solid, dashed) while a robot keeps its colour.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.evaluation.criteria import CRITERIA
from escortctl.log import palette
from escortctl.log.reader import JudgedLog, Log
from escortctl.method.angles import wrap
from escortctl.reports import comparison

if TYPE_CHECKING:
    from matplotlib.axes import Axes

FORMATS = ("png", "svg", "pdf")
#: Line styles of the runs of an overlay, in order.
RUN_STYLES = ("-", "--")


def panels() -> tuple[str, ...]:
    """Every panel: the trajectories, one per registered criterion that names a panel (in
    registration order), the commands, and the sheet of Fig. 4."""
    return ("trajectories", *(c.panel for c in CRITERIA.values() if c.panel), "inputs",
            "sheet")


def choose_panels(asked: Sequence[str] | None, fmt: str) -> tuple[str, ...]:
    """The panels asked for (comma lists allowed; none: all); ValueError naming an unknown
    panel or format."""
    every = panels()
    chosen = tuple(p for item in (asked or []) for p in item.split(",") if p) or every
    unknown = [p for p in chosen if p not in every]
    if unknown:
        raise ValueError(f"unknown panel {unknown[0]!r}; choose from {', '.join(every)}")
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose from png, svg, pdf")
    return chosen


@dataclass(frozen=True)
class Run:
    """One judged log as a panel draws it, and in an overlay its label and line style."""

    ctx: JudgedLog
    label: str | None = None  # None: the only run of the figure
    linestyle: str = "-"
    colors: dict[str, tuple[float, float, float]] | None = None  # by robot id, in an overlay

    def color(self, k: int) -> tuple[float, float, float]:
        """The colour of robot ``k`` of this run: the same robot id, the same colour in every
        run of an overlay."""
        if self.colors is None:
            return palette.robot_color(k)
        return self.colors[self.ctx.log.ids[k]]

    def tag(self, text: str) -> str:
        """``text`` prefixed with the run's label in an overlay."""
        return f"{self.label}: {text}" if self.label else text


def _alone(ctx: JudgedLog) -> list[Run]:
    return [Run(ctx)]


def _mark_settling(ax: Axes, runs: Sequence[Run], criterion: str) -> None:
    for slot, run in enumerate(runs):
        ctx, y = run.ctx, 0.97 - 0.07 * slot
        settle = ctx.judged.settling(criterion)
        if _tolerance(ctx, criterion) is None:
            continue
        if settle is None:
            ax.text(0.99, y, run.tag("never settles"), transform=ax.transAxes, ha="right",
                    va="top", color="tab:red", fontsize=8)
            continue
        ax.axvline(settle, color="0.3", linestyle=":" if run.label is None else run.linestyle,
                   linewidth=1.0)
        ax.text(settle, y, " " + run.tag(f"settled {settle:.2f} s"),
                transform=ax.get_xaxis_transform(), ha="left", va="top", fontsize=8,
                color="0.3")


def _tolerance(ctx: JudgedLog, criterion: str) -> float | None:
    return ctx.judged.mission.tolerances.get(criterion)


def _first(labelled: set[str], name: str) -> str | None:
    """``name`` the first time a robot or edge is drawn on the axes, so that it is in the
    legend once even when both runs have it (and a robot only the second run has is there)."""
    if name in labelled:
        return None
    labelled.add(name)
    return name


def _legend(ax: Axes, runs: Sequence[Run], loc: str = "upper right", ncols: int = 1) -> None:
    """The labelled lines, then in an overlay one black line per run in its style."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    if len(runs) > 1:
        for run in runs:
            handles.append(Line2D([], [], color="k", linestyle=run.linestyle, linewidth=1.2))
            labels.append(run.tag(run.ctx.log.path.name))
    ax.legend(handles, labels, fontsize=7, loc=loc, ncols=ncols)


def _reference(ax: Axes, runs: Sequence[Run], symbol: str,
               value_of: Callable[[JudgedLog], float | None],
               tolerance_of: Callable[[JudgedLog], float | None] | None = None) -> None:
    """A horizontal reference (R, w_d, a tolerance) with its tolerance band, once per distinct
    value among the runs."""
    seen: set[tuple[float | None, float | None]] = set()
    for run in runs:
        value = value_of(run.ctx)
        band = tolerance_of(run.ctx) if tolerance_of else None
        if value is None or (value, band) in seen:
            continue
        seen.add((value, band))
        ax.axhline(value, color="k", linestyle="--", linewidth=1.0, label=f"{symbol} = {value:g}")
        if band is not None:
            ax.axhspan(value - band, value + band, color="0.85", zorder=0, alpha=0.7,
                       label=f"{symbol} ± {band:g}")


def trajectories(ax: Axes, runs: Sequence[Run]) -> None:
    """Robot paths, the target's path, start markers, final headings, the desired circle."""
    everything = np.concatenate([np.concatenate([r.ctx.log.pose[..., :2].reshape(-1, 2),
                                                 r.ctx.log.target]) for r in runs])
    arrow = 0.08 * max(float(np.ptp(everything, axis=0).max()), 1.0)
    angle = np.linspace(0, 2 * np.pi, 200)
    labelled: set[str] = set()
    same_target = all(np.array_equal(r.ctx.log.target, runs[0].ctx.log.target)
                      and r.ctx.judged.mission.radius == runs[0].ctx.judged.mission.radius
                      for r in runs)
    for slot, run in enumerate(runs):
        ctx, log, style = run.ctx, run.ctx.log, run.linestyle
        if slot == 0 or not same_target:  # one target and circle when the runs share them
            tag = (lambda text: text) if same_target else run.tag
            ax.plot(log.target[:, 0], log.target[:, 1], color="k",
                    linestyle="--" if same_target else style, linewidth=1.2,
                    label=tag("target $q_t$"))
            ax.plot(*log.target[0], marker="s", color="k", markersize=5, linestyle="none")
            final = log.target[-1]
            ax.plot(*final, marker="*", color="k", markersize=10, linestyle="none")
            circle = ctx.judged.mission.radius
            ax.plot(final[0] + circle * np.cos(angle), final[1] + circle * np.sin(angle),
                    color="k" if slot == 0 else "0.5", linestyle=":", linewidth=1.6, zorder=5,
                    label=tag(f"desired circle at the end, R = {circle:g} m"))
        under = hidden_under(log.pose[-1, :, :2], 0.25 * arrow)
        for k, rid in enumerate(log.ids):
            color = run.color(k)
            name = rid if k not in under else f"{rid} (ends on {log.ids[under[k]]})"
            ax.plot(log.pose[:, k, 0], log.pose[:, k, 1], color=color, linewidth=1.1,
                    linestyle=style, label=_first(labelled, name))
            ax.plot(log.pose[0, k, 0], log.pose[0, k, 1], marker="o", color=color,
                    markersize=5, markerfacecolor="white", linestyle="none")
            x, y, th = log.pose[-1, k]
            if k in under:  # drawn beside the robot it sits on, with its name, so it shows
                shift = 0.35 * arrow * (1 + sum(1 for v in under.values() if v == under[k]
                                                and v < k))
                ax.plot([x, x + shift * np.cos(th + np.pi / 2)],
                        [y, y + shift * np.sin(th + np.pi / 2)], color=color, linewidth=0.8)
                x, y = x + shift * np.cos(th + np.pi / 2), y + shift * np.sin(th + np.pi / 2)
                ax.annotate(rid, (x, y), color=color, fontsize=8, xytext=(3, 3),
                            textcoords="offset points")
            ax.annotate("", xy=(x + arrow * np.cos(th), y + arrow * np.sin(th)), xytext=(x, y),
                        arrowprops={"arrowstyle": "-|>", "color": color, "linewidth": 2.0,
                                    "mutation_scale": 18, "linestyle": style})
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("trajectories (o start, arrow: final heading)")
    _legend(ax, runs, loc="best", ncols=2 if len(runs[0].ctx.log.ids) > 4 else 1)


def hidden_under(final: np.ndarray, reach: float) -> dict[int, int]:
    """Robots whose final marker would hide under an earlier robot's: robot -> that robot.

    ``final`` is ``(n, 2)``; robots closer than ``reach`` at the end (a twisted state puts
    several on one point) would draw one arrow, and the legend would list robots not seen.
    """
    under: dict[int, int] = {}
    for k in range(1, final.shape[0]):
        near = np.flatnonzero(np.hypot(*(final[:k] - final[k]).T) < reach)
        near = [j for j in near.tolist() if j not in under]
        if near:
            under[k] = near[0]
    return under


def _robot_lines(ax: Axes, runs: Sequence[Run], values_of: Callable[[JudgedLog], np.ndarray],
                 ylabel: str) -> None:
    labelled: set[str] = set()
    for run in runs:
        values = values_of(run.ctx)
        for k, rid in enumerate(run.ctx.log.ids):
            ax.plot(run.ctx.log.t, values[:, k], color=run.color(k), linewidth=1.0,
                    linestyle=run.linestyle, label=_first(labelled, rid))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)


def radius(ax: Axes, runs: Sequence[Run]) -> None:
    """r_i against t with R and the tolerance band (15)."""
    _robot_lines(ax, runs, lambda c: c.judged.measures.distance,
                 r"$\tilde{x}_i^r = \|q_i - q_t\|$ (m)")
    _reference(ax, runs, "R", lambda c: c.judged.mission.radius,
               lambda c: _tolerance(c, "radius"))
    _mark_settling(ax, runs, "radius")
    ax.set_title("distance to the target (15)")
    _legend(ax, runs)


def _robust_limits(values: np.ndarray, centre: float, margin: float) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return centre - margin, centre + margin
    low, high = np.percentile(finite, [2, 98])
    return min(low, centre - margin), max(high, centre + margin)


def angular_velocity(ax: Axes, runs: Sequence[Run]) -> None:
    """phi_i-dot against t with w_d (16)."""
    _robot_lines(ax, runs, lambda c: c.judged.measures.bearing_rate, r"$\dot\phi_i$ (rad/s)")
    _reference(ax, runs, "$w_d$", lambda c: c.judged.mission.angular_velocity,
               lambda c: _tolerance(c, "angular_velocity"))
    limits = [_robust_limits(r.ctx.judged.measures.bearing_rate,
                             r.ctx.judged.mission.angular_velocity,
                             1.5 * abs(r.ctx.judged.mission.angular_velocity)) for r in runs]
    ax.set_ylim(min(low for low, _ in limits), max(high for _, high in limits))
    _mark_settling(ax, runs, "angular_velocity")
    ax.set_title("circular velocity (16)")
    _legend(ax, runs)


def spacing(ax: Axes, runs: Sequence[Run]) -> None:
    """wrap(phi_i - phi_j) per edge with delta_ij (17)."""
    drawn: set[tuple[int, float]] = set()
    labelled: set[str] = set()
    for run in runs:
        ctx, log = run.ctx, run.ctx.log
        for e in range(log.delta.size):
            color = run.color(int(log.edge_i[e]))
            ax.plot(log.t, ctx.judged.measures.edge_difference[:, e], color=color, linewidth=1.0,
                    linestyle=run.linestyle, label=_first(labelled, ctx.edge_label(e)))
            wanted = float(wrap(log.delta[e]))
            if (int(log.edge_i[e]), wanted) not in drawn:
                drawn.add((int(log.edge_i[e]), wanted))
                ax.axhline(wanted, color=color, linestyle="--" if run.label is None else ":",
                           linewidth=0.9)
    ax.set_ylim(-np.pi - 0.2, np.pi + 0.2)
    ax.set_yticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi],
                  [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"])
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\phi_i - \phi_j$ (rad, wrapped)")
    _mark_settling(ax, runs, "spacing")
    reference = "dashed" if len(runs) == 1 else "dotted"
    ax.set_title(rf"inter-robot spacing (17), {reference}: $\delta_{{ij}}$")
    _legend(ax, runs, loc="lower right")


def estimation(ax: Axes, runs: Sequence[Run]) -> None:
    """||q_it - q_t|| on a log scale (Fig. 3)."""
    _robot_lines(ax, runs, lambda c: np.maximum(c.judged.measures.of("estimation"), 1e-16),
                 r"$\|q_{it} - q_t\|$ (m)")
    ax.set_yscale("log")
    _reference(ax, runs, "tolerance", lambda c: _tolerance(c, "estimation"))
    _mark_settling(ax, runs, "estimation")
    ax.set_title("estimation error")
    _legend(ax, runs)


def criterion_errors(ax: Axes, runs: Sequence[Run], criterion: str) -> None:
    """A criterion's error per robot or edge against t, with its tolerance and settling time:
    the panel of a registered criterion that has no drawing of its own."""
    unit = CRITERIA[criterion].unit
    labelled: set[str] = set()
    for run in runs:
        ctx = run.ctx
        values = ctx.judged.measures.of(criterion)
        edges = CRITERIA[criterion].subject == "edge"
        for k in range(values.shape[1]):
            name = ctx.edge_label(k) if edges else ctx.log.ids[k]
            ax.plot(ctx.log.t, values[:, k], linewidth=1.0, linestyle=run.linestyle,
                    color=run.color(int(ctx.log.edge_i[k]) if edges else k),
                    label=_first(labelled, name))
    _reference(ax, runs, "tolerance", lambda c: _tolerance(c, criterion))
    _mark_settling(ax, runs, criterion)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{criterion} ({unit})")
    ax.set_title(f"{criterion} error")
    _legend(ax, runs)


def separation(ax: Axes, runs: Sequence[Run]) -> None:
    """The smallest gap between any two robots against t (each point: the minimum over every
    step since the previous sample), the worst pair named, contact (0) and the floor D."""
    for run in runs:
        s = run.ctx.judged.samples
        if s.clearance is None or s.clearance.shape[1] < 2:
            continue
        team = s.clearance.min(axis=1)
        ax.plot(s.t, team, color="k" if len(runs) == 1 else "0.3", linestyle=run.linestyle,
                linewidth=1.2, label=run.tag("closest pair"))
        f = int(np.argmin(team))
        k = int(np.argmin(s.clearance[f]))
        ids = run.ctx.log.ids
        ax.plot(s.t[f], team[f], marker="o", color="tab:red", linestyle="none")
        ax.annotate(run.tag(f"{ids[k]}-{ids[int(s.nearest[f, k])]}: {team[f]:.3g} m at "
                            f"t = {s.t[f]:.3g} s"), (s.t[f], team[f]), xytext=(6, 6),
                    textcoords="offset points", fontsize=8, color="tab:red")
    ax.axhline(0.0, color="tab:red", linestyle="--", linewidth=1.0, label="contact (gap 0)")
    _reference(ax, runs, "floor D", lambda c: _tolerance(c, "separation"))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gap between bodies (m)")
    ax.set_title("separation: the closest pair of robots")
    _legend(ax, runs)


def _peak_text(run: Run, values: np.ndarray, name: str, unit: str) -> str:
    peak = np.unravel_index(np.argmax(np.abs(values)), values.shape)
    log = run.ctx.log
    return run.tag(f"peak |{name}| {abs(values[peak]):.3g} {unit} "
                   f"({log.ids[peak[1]]}, t = {log.t[peak[0]]:.2f} s)")


def inputs(axes: tuple[Axes, Axes], runs: Sequence[Run]) -> None:
    """v_i and w_i against t; the first instants' peaks are clipped and given in the titles."""
    speed_ax, turn_ax = axes
    _robot_lines(speed_ax, runs, lambda c: c.log.v, "$v_i$ (m/s)")
    _robot_lines(turn_ax, runs, lambda c: c.log.w, "$w_i$ (rad/s)")
    for ax, field, name, unit in ((speed_ax, "v", "v", "m/s"), (turn_ax, "w", "w", "rad/s")):
        every = [getattr(r.ctx.log, field) for r in runs]
        joined = np.concatenate([values.ravel() for values in every])
        low, high = np.percentile(joined, [1, 99])
        pad = 0.15 * max(high - low, 1.0)
        clipped = ""
        if np.abs(joined).max() > max(abs(low), abs(high)) + pad:
            ax.set_ylim(low - pad, high + pad)
            clipped = ", clipped"
        peaks = [_peak_text(r, values, name, unit) for r, values in
                 zip(runs, every, strict=True)]
        if len(runs) == 1:
            ax.set_title(f"{name}_i: {peaks[0]}{clipped}; logged samples only", fontsize=9)
        else:
            ax.set_title(f"{name}_i (logged samples only{clipped})\n" + "\n".join(peaks),
                         fontsize=9)
    _legend(speed_ax, runs)


def _figure(size: tuple[float, float], rows: int = 1, cols: int = 1) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


#: The panels drawn by a function of their own; other criteria's panels by criterion_errors.
_DRAWN: dict[str, Callable[[Axes, Sequence[Run]], None]] = {
    "trajectories": trajectories, "radius": radius, "angular-velocity": angular_velocity,
    "spacing": spacing, "estimation": estimation, "separation": separation}


def _with_separation(runs: Sequence[Run]) -> bool:
    """The sheet shows separation when a run has bodies or a separation criterion."""
    return any(r.ctx.judged.samples.clearance is not None and (
        _tolerance(r.ctx, "separation") is not None or r.ctx.judged.mission.bodies)
               for r in runs)


def draw(panel: str, runs: JudgedLog | Sequence[Run]) -> Any:
    """The matplotlib Figure of one panel, of one judged log or of several runs overlaid."""
    runs = _alone(runs) if isinstance(runs, JudgedLog) else list(runs)
    if panel == "sheet":
        bodies = _with_separation(runs)
        fig, axes = _figure((11, 11.5) if bodies else (11, 8.5), 3 if bodies else 2, 2)
        trajectories(axes[0, 0], runs)
        radius(axes[0, 1], runs)
        angular_velocity(axes[1, 0], runs)
        spacing(axes[1, 1], runs)
        if bodies:
            axes[2, 1].remove()
            separation(axes[2, 0], runs)
        fig.suptitle(" vs ".join(r.tag(f"{r.ctx.name} ({r.ctx.log.status})") for r in runs)
                     if len(runs) > 1 else f"{runs[0].ctx.name}: {runs[0].ctx.log.status}")
        return fig
    if panel == "inputs":
        fig, axes = _figure((7, 6 if len(runs) == 1 else 7), 2, 1)
        inputs((axes[0, 0], axes[1, 0]), runs)
        return fig
    fig, axes = _figure((7, 6) if panel == "trajectories" else (7, 4))
    if panel in _DRAWN:
        _DRAWN[panel](axes[0, 0], runs)
    else:
        criterion = next(name for name, c in CRITERIA.items() if c.panel == panel)
        criterion_errors(axes[0, 0], runs, criterion)
    return fig


def _write(figures: Sequence[tuple[str, Callable[[], Any]]], directory: Path, fmt: str,
           ) -> list[Path]:
    """Save each (file stem, figure maker) as ``directory/<stem>.<fmt>``, atomically."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, make in figures:
        path = directory / f"{stem}.{fmt}"
        temporary = path.with_name(f".{path.name}.partial")
        make().savefig(temporary, dpi=120, format=fmt)
        temporary.replace(path)
        written.append(path)
    return written


def render(log: Log, directory: Path, chosen: Sequence[str] | None = None, fmt: str = "png",
           ) -> list[Path]:
    """Write each panel of ``log`` (``chosen``, default all) to
    ``directory/<log name>-<panel>.<fmt>``."""
    runs = _alone(log.judged())
    return _write([(f"{log.path.stem}-{p}", lambda p=p: draw(p, runs))
                   for p in chosen or panels()], directory, fmt)


def render_paths(log: Path, directory: Path, chosen: Sequence[str] | None = None,
                 fmt: str = "png") -> list[tuple[str, Path]]:
    """What :func:`render` writes, named for a same-file check: the directory and its images."""
    return [("-o", directory), *(("an image", directory / f"{log.stem}-{p}.{fmt}")
                                 for p in chosen or panels())]


def render_overlay(judged: Sequence[JudgedLog], labels: Sequence[str], directory: Path,
                   stem: str, chosen: Sequence[str] | None = None, fmt: str = "png",
                   ) -> list[Path]:
    """Write each panel (``chosen``, default all) with every run of ``judged`` overlaid
    (solid, dashed) to ``directory/<stem>-<panel>.<fmt>``."""
    ids = list(dict.fromkeys(rid for ctx in judged for rid in ctx.log.ids))
    colors = {rid: palette.robot_color(k) for k, rid in enumerate(ids)}
    runs = [Run(ctx, label, style, colors)
            for ctx, label, style in zip(judged, labels, RUN_STYLES, strict=True)]
    return _write([(f"{stem}-{p}", lambda p=p: draw(p, runs)) for p in chosen or panels()],
                  directory, fmt)


def compare_paths(names: Sequence[str], directory: Path, chosen: Sequence[str] | None = None,
                  fmt: str = "png") -> list[tuple[str, Path]]:
    """What :func:`compare` writes, named for a same-file check."""
    stem = f"{names[0]}-vs-{names[1]}".replace("/", "_")
    return [("-o", directory), ("the table", directory / f"{stem}.md"),
            *(("an image", directory / f"{stem}-{p}.{fmt}") for p in chosen or panels())]


def compare(logs: Sequence[Path], names: Sequence[str], directory: Path,
            chosen: Sequence[str] | None = None, fmt: str = "png",
            ) -> tuple[list[comparison.Row], list[Path]]:
    """What ``escortctl compare`` writes: both logs judged and overlaid on the panels, and the
    side-by-side table (:mod:`escortctl.reports.comparison`), as ``<A>-vs-<B>-<panel>.<fmt>``
    and ``<A>-vs-<B>.md`` in ``directory``. Returns the table and the files written; raises
    :class:`escortctl.log.reader.LogError` or OSError."""
    from escortctl.log import reader

    stem = f"{names[0]}-vs-{names[1]}".replace("/", "_")
    judged = [reader.read(path).judged() for path in logs]
    table = comparison.rows(*judged)
    written = render_overlay(judged, names, directory, stem, chosen, fmt)
    summary = directory / f"{stem}.md"
    comparison.write_markdown(summary, table, names, logs)
    return table, [*written, summary]
