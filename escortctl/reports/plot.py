"""The paper's figures from a log alone (headless, matplotlib's Agg backend).

Panels: ``trajectories`` (Figs. 4a-7a, :mod:`escortctl.reports.trajectories`), ``radius``
(4b-7b), ``angular-velocity`` (4c-7c), ``spacing`` (4d-7d), ``estimation`` (Fig. 3),
``inputs`` (v_i and w_i) and ``sheet`` (the four panels of Fig. 4 on one figure); a registered
criterion that names a panel of its own gets its error drawn per robot or edge
(:func:`criterion_errors`). Every measure is recomputed from the log's raw samples by
:mod:`escortctl.evaluation` (:meth:`escortctl.log.reader.Log.judged`); the scenario comes from
the log's attachment. Sizes, fonts, the style sheet, a time window and snapshot times are the
:class:`~escortctl.reports.figure.FigureOptions`.

Each panel draws one or more :class:`~escortctl.reports.figure.Run` objects on the same axes:
``plot`` draws one log (a colour per robot, a colour and line style per edge), ``compare`` two,
told apart by colour and line style (blue solid, orange dashed) with a legend entry each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.evaluation.criteria import CRITERIA
from escortctl.log.reader import JudgedLog, Log
from escortctl.method.angles import wrap
from escortctl.reports import comparison, figure
from escortctl.reports.figure import REFERENCE, RUN_STYLES, FigureOptions, Run
from escortctl.reports.trajectories import hidden_under, trajectories

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["FORMATS", "RUN_STYLES", "Run", "choose_panels", "compare", "draw", "hidden_under",
           "panels", "render", "render_overlay", "trajectories"]

FORMATS = ("png", "svg", "pdf")


def panels() -> tuple[str, ...]:
    """Every panel: the trajectories, one per registered criterion that names a panel (in
    registration order), the commands, and the sheet of Fig. 4."""
    return ("trajectories", *(c.panel for c in CRITERIA.values() if c.panel), "inputs",
            "sheet")


def choose_panels(asked: Sequence[str] | None, fmt: str) -> tuple[str, ...]:
    """The panels asked for (comma lists allowed; none: all); ValueError naming an unknown
    panel or format."""
    every = panels()
    # (a panel asked for twice is drawn once)
    chosen = tuple(dict.fromkeys(p for item in (asked or []) for p in item.split(",") if p)) \
        or every
    unknown = [p for p in chosen if p not in every]
    if unknown:
        raise ValueError(f"--panels {unknown[0]}: not a panel; choose from {', '.join(every)}")
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt}: not a figure format; choose from png, svg, pdf")
    return chosen


def _alone(ctx: JudgedLog, options: FigureOptions | None = None) -> list[Run]:
    return [Run(ctx, window=None if options is None else options.window)]


def _mark_settling(ax: Axes, runs: Sequence[Run], criterion: str) -> None:
    """Each run's settling time of ``criterion``: a vertical line inside the window (in the
    run's colour in an overlay), else a note of when it settled, in the upper left corner."""
    for slot, run in enumerate(runs):
        ctx, y = run.ctx, 0.97 - 0.08 * slot
        if _tolerance(ctx, criterion) is None:
            continue
        settle = ctx.judged.settling(criterion)
        color = "0.3" if run.hue is None else run.hue
        t = run.t
        if settle is not None and t[0] - 1e-9 <= settle <= t[-1] + 1e-9:
            ax.axvline(settle, color=color, linestyle=REFERENCE, linewidth=1.0)
            ax.text(settle, y, " " + run.tag(f"settled {settle:.2f} s"),
                    transform=ax.get_xaxis_transform(), ha="left", va="top",
                    fontsize="x-small", color=color)
            continue
        text = ("never settles" if settle is None else f"settled {settle:.2f} s "
                + ("(before the window)" if settle < t[0] else "(after the window)"))
        # (upper left: the legends sit to the right)
        ax.text(0.01, y, run.tag(text), transform=ax.transAxes, ha="left", va="top",
                color="tab:red" if settle is None else color, fontsize="x-small")


def _tolerance(ctx: JudgedLog, criterion: str) -> float | None:
    return ctx.judged.mission.tolerances.get(criterion)


def _legend(ax: Axes, runs: Sequence[Run], loc: str = "upper right", ncols: int = 1,
            title: str | None = None) -> None:
    """The labelled lines, then in an overlay one entry per run in its colour and style."""
    handles, labels = ax.get_legend_handles_labels()
    more, names = figure.run_handles(runs)
    ax.legend(handles + more, labels + names, fontsize="x-small", loc=loc, ncols=ncols,
              title=title, title_fontsize="x-small")


def _reference(ax: Axes, runs: Sequence[Run], symbol: str,
               value_of: Callable[[JudgedLog], float | None],
               tolerance_of: Callable[[JudgedLog], float | None] | None = None) -> None:
    """A horizontal reference (R, w_d, a tolerance), dotted, with its tolerance band, once per
    distinct value among the runs."""
    seen: set[tuple[float | None, float | None]] = set()
    for run in runs:
        value = value_of(run.ctx)
        band = tolerance_of(run.ctx) if tolerance_of else None
        if value is None or (value, band) in seen:
            continue
        seen.add((value, band))
        ax.axhline(value, color="k", linestyle=REFERENCE, linewidth=1.2,
                   label=f"{symbol} = {value:g}")
        if band is not None:
            ax.axhspan(value - band, value + band, color="0.85", zorder=0, alpha=0.7,
                       label=f"{symbol} ± {band:g}")


def _robot_lines(ax: Axes, runs: Sequence[Run], values_of: Callable[[JudgedLog], np.ndarray],
                 ylabel: str) -> None:
    """One line per robot against t inside the window: named by robot alone, by run in an
    overlay (where a run's robots share its colour)."""
    for run in runs:
        # A failed robot is not judged after it fails, nor drawn (its distance to the target
        # passing over it would look like a robot leaving the formation).
        values = _cut(values_of(run.ctx), run.ctx.log.active)[run.span]
        n = len(run.ctx.log.ids)
        for k, rid in enumerate(run.ctx.log.ids):
            ax.plot(run.t, values[:, k], color=run.color(k), linewidth=1.0,
                    linestyle=run.linestyle,
                    label=figure.robot_label(k, rid, n) if len(runs) == 1 else None)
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


def angular_velocity(ax: Axes, runs: Sequence[Run]) -> None:
    """phi_i-dot against t with w_d (16)."""
    _robot_lines(ax, runs, lambda c: c.judged.measures.bearing_rate, r"$\dot\phi_i$ (rad/s)")
    _reference(ax, runs, "$w_d$", lambda c: c.judged.mission.angular_velocity,
               lambda c: _tolerance(c, "angular_velocity"))
    limits = [figure.robust_limits(r.ctx.judged.measures.bearing_rate[r.span],
                                   r.ctx.judged.mission.angular_velocity, figure.rate_margin(r),
                                   every=r.window is not None) for r in runs]
    ax.set_ylim(min(low for low, _ in limits), max(high for _, high in limits))
    _mark_settling(ax, runs, "angular_velocity")
    ax.set_title("circular velocity (16)")
    _legend(ax, runs)


def _cut(values: np.ndarray, active: np.ndarray | None) -> np.ndarray:
    """``values`` with the samples of cut edges (or failed robots) as NaN: not drawn."""
    return values if active is None else np.where(active, values, np.nan)


def _unjump(values: np.ndarray) -> np.ndarray:
    """Wrapped angles (F, m) with a NaN where they jump by more than pi between two samples,
    so that a wrap from pi to -pi is not drawn as a vertical line."""
    out = values.copy()
    out[1:][np.abs(np.diff(values, axis=0)) > np.pi] = np.nan
    return out


def _worst_edges(run: Run) -> list[int]:
    """The edges of ``run`` from the largest spacing error after ``criteria.after`` (over the
    whole run when none is after it) down."""
    ctx = run.ctx
    error = np.abs(_cut(ctx.judged.measures.edge_error, ctx.log.edge_active))
    late = ctx.log.t >= ctx.judged.mission.tolerances.after
    judged = error[late] if late.any() else error
    worst = np.nan_to_num(np.nanmax(np.where(np.isnan(judged), -1.0, judged), axis=0), nan=-1)
    return sorted(range(error.shape[1]), key=lambda e: (-worst[e], e))


def _pi_axis(ax: Axes, ylabel: str) -> None:
    ax.set_ylim(-np.pi - 0.2, np.pi + 0.2)
    ax.set_yticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi],
                  [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"])
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)


def spacing(ax: Axes, runs: Sequence[Run]) -> None:
    """wrap(phi_i - phi_j) per edge with delta_ij (17): each edge its own colour and line
    style, with its delta_ij dotted in the same colour. On graphs of more than
    :data:`~escortctl.reports.figure.MAX_EDGES` edges the errors wrap(phi_i - phi_j -
    delta_ij) instead: the worst few by name, the others as a grey band (min to max)."""
    edges = max(r.ctx.log.delta.size for r in runs)
    if edges > figure.MAX_EDGES:
        _many_edges(ax, runs)
        return
    styles = figure.edge_styles(edges)
    drawn: set[tuple[float, ...]] = set()
    for run in runs:
        ctx, log, span = run.ctx, run.ctx.log, run.span
        difference = _unjump(_cut(ctx.judged.measures.edge_difference, log.edge_active)[span])
        every = np.broadcast_to(log.delta, (log.t.size, log.delta.size))
        # (a cut edge's delta_ij is no longer drawn either)
        wanted = _cut(wrap(log.edge_delta if log.edge_delta is not None else every),
                      log.edge_active)
        for e in range(log.delta.size):
            color, style = styles[e] if run.hue is None else (run.hue, run.linestyle)
            ax.plot(run.t, difference[:, e], color=color, linewidth=1.1, linestyle=style,
                    label=ctx.edge_label(e) if len(runs) == 1 else None)
            reference = tuple(np.round(wanted[span, e], 9).tolist())
            if run.hue is None or reference not in drawn:  # alone: each edge's own delta
                drawn.add(reference)
                ax.plot(run.t, wanted[span, e], color=color if run.hue is None else "k",
                        linestyle=REFERENCE, linewidth=1.0)
    _pi_axis(ax, r"$\phi_i - \phi_j$ (rad, wrapped)")
    _mark_settling(ax, runs, "spacing")
    ax.set_title(r"inter-robot spacing (17), dotted: $\delta_{ij}$")
    _legend(ax, runs, loc="lower right", ncols=2 if edges > 5 else 1)


def _many_edges(ax: Axes, runs: Sequence[Run]) -> None:
    """The spacing errors of a large graph: the worst edges named, the rest as a band."""
    styles = figure.edge_styles(figure.WORST_EDGES)
    named = figure.WORST_EDGES if len(runs) == 1 else 1
    for run in runs:
        ctx, span = run.ctx, run.span
        error = _unjump(_cut(ctx.judged.measures.edge_error, ctx.log.edge_active)[span])
        order = _worst_edges(run)
        worst, rest = order[:named], order[named:]
        band = "0.6" if run.hue is None else run.hue
        with np.errstate(all="ignore"):
            low, high = np.nanmin(error[:, rest], axis=1), np.nanmax(error[:, rest], axis=1)
        ax.fill_between(run.t, low, high, color=band, alpha=0.35, linewidth=0,
                        label=run.tag(f"the other {len(rest)} edges (min to max)"))
        for rank, e in enumerate(worst):
            color, style = styles[rank] if run.hue is None else (run.hue, run.linestyle)
            ax.plot(run.t, error[:, e], color=color, linestyle=style, linewidth=1.1,
                    label=run.tag(ctx.edge_label(e)))
    ax.axhline(0.0, color="k", linestyle=REFERENCE, linewidth=1.0)
    _pi_axis(ax, r"$\mathrm{wrap}(\phi_i - \phi_j - \delta_{ij})$ (rad)")
    _mark_settling(ax, runs, "spacing")
    total = max(r.ctx.log.delta.size for r in runs)
    ax.set_title(f"spacing errors (17) of {total} edges")
    _legend(ax, runs, loc="upper right", title=f"worst {named} after "
            f"{runs[0].ctx.judged.mission.tolerances.after:g} s by name, the rest grey")


#: Where the estimation panel's log scale draws an error of less (0 included).
ESTIMATION_FLOOR = 1e-16


def estimation(ax: Axes, runs: Sequence[Run]) -> None:
    """||q_it - q_t|| on a log scale (Fig. 3); an error below :data:`ESTIMATION_FLOOR` (0: an
    estimate exact from the start) is drawn at the floor, which is marked."""
    _robot_lines(ax, runs, lambda c: np.maximum(c.judged.measures.of("estimation"),
                                                ESTIMATION_FLOOR), r"$\|q_{it} - q_t\|$ (m)")
    ax.set_yscale("log")
    if any((r.ctx.judged.measures.of("estimation")[r.span] < ESTIMATION_FLOOR).any()
           for r in runs):
        ax.axhline(ESTIMATION_FLOOR, color="0.5", linestyle="--", linewidth=0.8,
                   label=f"below {ESTIMATION_FLOOR:g} m (0: exact) drawn here")
    _reference(ax, runs, "tolerance", lambda c: _tolerance(c, "estimation"))
    _mark_settling(ax, runs, "estimation")
    ax.set_title("estimation error")
    _legend(ax, runs)


def criterion_errors(ax: Axes, runs: Sequence[Run], criterion: str) -> None:
    """A criterion's error per robot or edge against t, with its tolerance and settling time:
    the panel of a registered criterion that has no drawing of its own."""
    unit = CRITERIA[criterion].unit
    edges = CRITERIA[criterion].subject == "edge"
    for run in runs:
        ctx = run.ctx
        values = ctx.judged.measures.of(criterion)[run.span]
        styles = figure.edge_styles(values.shape[1])
        for k in range(values.shape[1]):
            name = ctx.edge_label(k) if edges else ctx.log.ids[k]
            color, style = ((styles[k] if edges else (run.color(k), "-")) if run.hue is None
                            else (run.hue, run.linestyle))
            ax.plot(run.t, values[:, k], linewidth=1.0, linestyle=style, color=color,
                    label=name if len(runs) == 1 else None)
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
        span = run.span
        t, clearance, nearest = s.t[span], s.clearance[span], s.nearest[span]
        team = clearance.min(axis=1)
        ax.plot(t, team, color="k" if run.hue is None else run.hue, linestyle=run.linestyle,
                linewidth=1.2, label=run.tag("closest pair"))
        f = int(np.argmin(team))
        k = int(np.argmin(clearance[f]))
        ids = run.ctx.log.ids
        # The sample holds the minimum of the steps since the previous one: the log's record
        # gives the very step (0.645 s, where the sample says 0.66 s), when it is that one.
        record = run.ctx.log.separation or {}
        when, exact = f"{t[f]:.3g} s", ""
        if record.get("min_gap") == team[f] and record.get("time") is not None:
            when, exact = f"{record['time']:.4g} s", ", every step"
        ax.plot(t[f], team[f], marker="o", color="tab:red", linestyle="none")
        ax.annotate(run.tag(f"{ids[k]}-{ids[int(nearest[f, k])]}: {team[f]:.3g} m at "
                            f"t = {when}{exact}"), (t[f], team[f]), xytext=(6, 6),
                    textcoords="offset points", fontsize="small", color="tab:red")
    ax.axhline(0.0, color="tab:red", linestyle=REFERENCE, linewidth=1.0, label="contact (gap 0)")
    _reference(ax, runs, "floor D", lambda c: _tolerance(c, "separation"))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gap between bodies (m)")
    ax.set_title("separation: the closest pair of robots")
    _legend(ax, runs, loc="best")  # (the gap plateaus high on the right, where a legend sat)


def _peak_text(run: Run, values: np.ndarray, name: str, unit: str) -> str:
    peak = np.unravel_index(np.argmax(np.abs(values)), values.shape)
    return run.tag(f"peak |{name}| {abs(values[peak]):.3g} {unit} "
                   f"({run.ctx.log.ids[peak[1]]}, t = {run.t[peak[0]]:.2f} s)")


def inputs(axes: tuple[Axes, Axes], runs: Sequence[Run]) -> None:
    """v_i and w_i against t; the y-axis is cut above the first instants' peaks, which the
    titles give."""
    speed_ax, turn_ax = axes
    _robot_lines(speed_ax, runs, lambda c: c.log.v, "$v_i$ (m/s)")
    _robot_lines(turn_ax, runs, lambda c: c.log.w, "$w_i$ (rad/s)")
    for ax, field, name, unit in ((speed_ax, "v", "v", "m/s"), (turn_ax, "w", "w", "rad/s")):
        every = [getattr(r.ctx.log, field)[r.span] for r in runs]
        joined = np.concatenate([values.ravel() for values in every])
        low, high = np.percentile(joined, [1, 99])
        pad = 0.15 * max(high - low, 1.0)
        clipped = ""
        if np.abs(joined).max() > max(abs(low), abs(high)) + pad:
            ax.set_ylim(low - pad, high + pad)
            clipped = "; y-axis cut"
        peaks = [_peak_text(r, values, name, unit) for r, values in
                 zip(runs, every, strict=True)]
        if len(runs) == 1:
            ax.set_title(f"{name}_i: {peaks[0]}{clipped}; logged samples only",
                         fontsize="medium")
        else:
            ax.set_title(f"{name}_i (logged samples only{clipped})\n" + "\n".join(peaks),
                         fontsize="medium")
    _legend(speed_ax, runs)


#: The panels drawn by a function of their own; other criteria's panels by criterion_errors.
_DRAWN: dict[str, Callable[[Axes, Sequence[Run]], None]] = {
    "radius": radius, "angular-velocity": angular_velocity, "spacing": spacing,
    "estimation": estimation, "separation": separation}


def _with_separation(runs: Sequence[Run]) -> bool:
    """The sheet shows separation when a run has bodies or a separation criterion."""
    return any(r.ctx.judged.samples.clearance is not None and (
        _tolerance(r.ctx, "separation") is not None or r.ctx.judged.mission.bodies)
               for r in runs)


def draw(panel: str, runs: JudgedLog | Sequence[Run], options: FigureOptions | None = None,
         ) -> Any:
    """The matplotlib Figure of one panel, of one judged log or of several runs overlaid
    (call it inside :func:`escortctl.reports.figure.context` for the options' style)."""
    options = options or FigureOptions()
    runs = _alone(runs, options) if isinstance(runs, JudgedLog) else list(runs)
    snapshots = options.snapshots
    if panel == "sheet":
        bodies = _with_separation(runs)
        fig, axes = figure.figure((11, 11.5) if bodies else (11, 8.5), 3 if bodies else 2, 2,
                                options)
        trajectories(axes[0, 0], runs, snapshots)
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
        fig, axes = figure.figure((7, 6 if len(runs) == 1 else 7), 2, 1, options)
        inputs((axes[0, 0], axes[1, 0]), runs)
        return fig
    fig, axes = figure.figure((7, 6) if panel == "trajectories" else (7, 4), options=options)
    if panel == "trajectories":
        trajectories(axes[0, 0], runs, snapshots)
    elif panel in _DRAWN:
        _DRAWN[panel](axes[0, 0], runs)
    else:
        criterion = next(name for name, c in CRITERIA.items() if c.panel == panel)
        criterion_errors(axes[0, 0], runs, criterion)
    return fig


def _write(panels_: Sequence[tuple[str, str]], runs: Sequence[Run], directory: Path, fmt: str,
           options: FigureOptions) -> list[Path]:
    """Draw each (file stem, panel) of ``runs`` and save it as ``directory/<stem>.<fmt>``,
    atomically, in the options' style."""
    for run in runs:
        figure.check_times(options, run.ctx.log.t)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with figure.context(options):
        try:
            for stem, panel in panels_:
                written.append(figure.save(draw(panel, runs, options),
                                           directory / f"{stem}.{fmt}", fmt, options.dpi))
        except OSError as exc:  # (a full disk halfway: say which images are there, whole)
            if written:
                exc.strerror = (f"{exc.strerror or exc}; the {len(written)} before it are "
                                f"written: {', '.join(p.name for p in written)}")
            raise
    return written


def render(log: Log, directory: Path, chosen: Sequence[str] | None = None, fmt: str = "png",
           options: FigureOptions | None = None) -> list[Path]:
    """Write each panel of ``log`` (``chosen``, default all) to
    ``directory/<log name>-<panel>.<fmt>``; ValueError for a window or snapshot outside the
    log."""
    options = options or FigureOptions()
    return _write([(f"{log.path.stem}-{p}", p) for p in chosen or panels()],
                  _alone(log.judged(), options), directory, fmt, options)


def render_paths(log: Path, directory: Path, chosen: Sequence[str] | None = None,
                 fmt: str = "png") -> list[tuple[str, Path]]:
    """What :func:`render` writes, named for a same-file check: the directory and its images."""
    return [("-o", directory), *(("an image", directory / f"{log.stem}-{p}.{fmt}")
                                 for p in chosen or panels())]


def render_overlay(judged: Sequence[JudgedLog], labels: Sequence[str], directory: Path,
                   stem: str, chosen: Sequence[str] | None = None, fmt: str = "png",
                   options: FigureOptions | None = None) -> list[Path]:
    """Write each panel (``chosen``, default all) with every run of ``judged`` overlaid
    (blue solid, orange dashed) to ``directory/<stem>-<panel>.<fmt>``."""
    options = options or FigureOptions()
    runs = figure.overlay(judged, labels, options.window)
    return _write([(f"{stem}-{p}", p) for p in chosen or panels()], runs, directory, fmt,
                  options)


def compare_paths(names: Sequence[str], directory: Path, chosen: Sequence[str] | None = None,
                  fmt: str = "png") -> list[tuple[str, Path]]:
    """What :func:`compare` writes, named for a same-file check."""
    stem = f"{names[0]}-vs-{names[1]}".replace("/", "_")
    return [("-o", directory), ("the table", directory / f"{stem}.md"),
            *(("an image", directory / f"{stem}-{p}.{fmt}") for p in chosen or panels())]


def compare(logs: Sequence[Path], names: Sequence[str], directory: Path,
            chosen: Sequence[str] | None = None, fmt: str = "png",
            options: FigureOptions | None = None,
            ) -> tuple[list[comparison.Row], list[Path]]:
    """What ``escortctl compare`` writes: both logs judged and overlaid on the panels, and the
    side-by-side table (:mod:`escortctl.reports.comparison`: the parameters that differ first),
    as ``<A>-vs-<B>-<panel>.<fmt>`` and ``<A>-vs-<B>.md`` in ``directory``. Returns the table
    and the files written; raises :class:`escortctl.log.reader.LogError`, OSError, or
    ValueError for a window or snapshot outside a log."""
    from escortctl.log import reader

    stem = f"{names[0]}-vs-{names[1]}".replace("/", "_")
    judged = [reader.read(path).judged() for path in logs]
    table = comparison.rows(*judged)
    written = render_overlay(judged, names, directory, stem, chosen, fmt, options)
    summary = directory / f"{stem}.md"
    comparison.write_markdown(summary, table, names, logs)
    return table, [*written, summary]
