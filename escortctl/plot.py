"""The paper's figures from a log alone (headless, matplotlib's Agg backend).

Panels: ``trajectories`` (Figs. 4a-7a), ``radius`` (4b-7b), ``angular-velocity`` (4c-7c),
``spacing`` (4d-7d), ``estimation`` (Fig. 3), ``inputs`` (v_i and w_i) and ``sheet`` (the four
panels of Fig. 4 on one figure). Every measure is recomputed from the log's raw samples by
:mod:`escortctl.evaluation`; the scenario comes from the log's attachment.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl import evaluation, palette
from escortctl.angles import wrap
from escortctl.logreader import Log

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PANELS = ("trajectories", "radius", "angular-velocity", "spacing", "estimation", "inputs",
          "sheet")
FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class Context:
    """A log with what its panels need: the scenario's numbers and the recomputed measures."""

    log: Log
    name: str
    radius: float
    angular_velocity: float
    criteria: dict[str, float | None]
    after: float
    measures: evaluation.Measures
    verdicts: list[evaluation.Verdict]

    def color(self, k: int) -> tuple[float, float, float]:
        return palette.robot_color(k)

    def edge_label(self, e: int) -> str:
        ids = self.log.ids
        return f"{ids[self.log.edge_i[e]]}-{ids[self.log.edge_j[e]]}"

    def settling(self, criterion: str) -> float | None:
        """The latest settling time of a criterion over its robots or edges (None: never)."""
        times = [v.settling_time for v in self.verdicts if v.criterion == criterion]
        if not times:
            return None
        return None if None in times else max(t for t in times if t is not None)


def context(log: Log) -> Context:
    """Build the plotting context of ``log`` from its embedded scenario."""
    scenario = log.scenario()
    measures, verdicts = evaluation.assess(log.samples(), log.ids, log.edge_i, log.edge_j,
                                           log.delta, scenario.mission, scenario.criteria)
    return Context(log, scenario.name, scenario.mission.radius,
                   scenario.mission.angular_velocity,
                   scenario.criteria.model_dump(exclude={"after"}), scenario.criteria.after,
                   measures, verdicts)


def _mark_settling(ax: Axes, ctx: Context, criterion: str) -> None:
    settle = ctx.settling(criterion)
    if ctx.criteria.get(criterion) is None:
        return
    if settle is None:
        ax.text(0.99, 0.97, "never settles", transform=ax.transAxes, ha="right", va="top",
                color="tab:red", fontsize=8)
        return
    ax.axvline(settle, color="0.3", linestyle=":", linewidth=1.0)
    ax.text(settle, 0.97, f" settled {settle:.2f} s", transform=ax.get_xaxis_transform(),
            ha="left", va="top", fontsize=8, color="0.3")


def trajectories(ax: Axes, ctx: Context) -> None:
    """Robot paths, the target's path, start markers, final headings, the desired circle."""
    log = ctx.log
    ax.plot(log.target[:, 0], log.target[:, 1], color="k", linestyle="--", linewidth=1.2,
            label="target $q_t$")
    ax.plot(*log.target[0], marker="s", color="k", markersize=5, linestyle="none")
    final = log.target[-1]
    ax.plot(*final, marker="*", color="k", markersize=10, linestyle="none")
    angle = np.linspace(0, 2 * np.pi, 200)
    ax.plot(final[0] + ctx.radius * np.cos(angle), final[1] + ctx.radius * np.sin(angle),
            color="k", linestyle=":", linewidth=1.6, zorder=5,
            label=f"desired circle at the end, R = {ctx.radius:g} m")
    span = np.ptp(np.concatenate([log.pose[..., :2].reshape(-1, 2), log.target]), axis=0).max()
    arrow = 0.08 * max(span, 1.0)
    for k, rid in enumerate(log.ids):
        color = ctx.color(k)
        ax.plot(log.pose[:, k, 0], log.pose[:, k, 1], color=color, linewidth=1.1, label=rid)
        ax.plot(log.pose[0, k, 0], log.pose[0, k, 1], marker="o", color=color, markersize=5,
                markerfacecolor="white", linestyle="none")
        x, y, th = log.pose[-1, k]
        ax.annotate("", xy=(x + arrow * np.cos(th), y + arrow * np.sin(th)), xytext=(x, y),
                    arrowprops={"arrowstyle": "-|>", "color": color, "linewidth": 2.0,
                                   "mutation_scale": 18})
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("trajectories (o start, arrow: final heading)")
    ax.legend(fontsize=7, loc="best", ncols=2 if len(log.ids) > 4 else 1)


def _robot_lines(ax: Axes, ctx: Context, values: np.ndarray, ylabel: str) -> None:
    for k, rid in enumerate(ctx.log.ids):
        ax.plot(ctx.log.t, values[:, k], color=ctx.color(k), linewidth=1.0, label=rid)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)


def radius(ax: Axes, ctx: Context) -> None:
    """r_i against t with R and the tolerance band (15)."""
    _robot_lines(ax, ctx, ctx.measures.radius_value, r"$\tilde{x}_i^r = \|q_i - q_t\|$ (m)")
    ax.axhline(ctx.radius, color="k", linestyle="--", linewidth=1.0, label=f"R = {ctx.radius:g}")
    tol = ctx.criteria.get("radius")
    if tol is not None:
        ax.axhspan(ctx.radius - tol, ctx.radius + tol, color="0.85", zorder=0,
                   label=f"R ± {tol:g}")
    _mark_settling(ax, ctx, "radius")
    ax.set_title("distance to the target (15)")
    ax.legend(fontsize=7, loc="upper right")


def _robust_limits(values: np.ndarray, centre: float, margin: float) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return centre - margin, centre + margin
    low, high = np.percentile(finite, [2, 98])
    return min(low, centre - margin), max(high, centre + margin)


def angular_velocity(ax: Axes, ctx: Context) -> None:
    """phi_i-dot against t with w_d (16)."""
    w_d = ctx.angular_velocity
    _robot_lines(ax, ctx, ctx.measures.bearing_rate, r"$\dot\phi_i$ (rad/s)")
    ax.axhline(w_d, color="k", linestyle="--", linewidth=1.0, label=f"$w_d$ = {w_d:g}")
    tol = ctx.criteria.get("angular_velocity")
    if tol is not None:
        ax.axhspan(w_d - tol, w_d + tol, color="0.85", zorder=0, label=f"$w_d$ ± {tol:g}")
    ax.set_ylim(*_robust_limits(ctx.measures.bearing_rate, w_d, 1.5 * abs(w_d)))
    _mark_settling(ax, ctx, "angular_velocity")
    ax.set_title("circular velocity (16)")
    ax.legend(fontsize=7, loc="upper right")


def spacing(ax: Axes, ctx: Context) -> None:
    """wrap(phi_i - phi_j) per edge with delta_ij (17)."""
    log = ctx.log
    for e in range(log.delta.size):
        color = ctx.color(int(log.edge_i[e]))
        ax.plot(log.t, ctx.measures.edge_difference[:, e], color=color, linewidth=1.0,
                label=ctx.edge_label(e))
        ax.axhline(float(wrap(log.delta[e])), color=color, linestyle="--", linewidth=0.9)
    ax.set_ylim(-np.pi - 0.2, np.pi + 0.2)
    ax.set_yticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi],
                  [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"])
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\phi_i - \phi_j$ (rad, wrapped)")
    _mark_settling(ax, ctx, "spacing")
    ax.set_title(r"inter-robot spacing (17), dashed: $\delta_{ij}$")
    ax.legend(fontsize=7, loc="lower right")


def estimation(ax: Axes, ctx: Context) -> None:
    """||q_it - q_t|| on a log scale (Fig. 3)."""
    error = np.maximum(ctx.measures.estimation, 1e-16)
    _robot_lines(ax, ctx, error, r"$\|q_{it} - q_t\|$ (m)")
    ax.set_yscale("log")
    tol = ctx.criteria.get("estimation")
    if tol is not None:
        ax.axhline(tol, color="k", linestyle="--", linewidth=1.0, label=f"tolerance {tol:g}")
    _mark_settling(ax, ctx, "estimation")
    ax.set_title("estimation error")
    ax.legend(fontsize=7, loc="upper right")


def inputs(axes: tuple[Axes, Axes], ctx: Context) -> None:
    """v_i and w_i against t; the first instants' peaks are clipped and given in the titles."""
    speed_ax, turn_ax = axes
    _robot_lines(speed_ax, ctx, ctx.log.v, "$v_i$ (m/s)")
    _robot_lines(turn_ax, ctx, ctx.log.w, "$w_i$ (rad/s)")
    for ax, values, name, unit in ((speed_ax, ctx.log.v, "v", "m/s"),
                                   (turn_ax, ctx.log.w, "w", "rad/s")):
        peak = np.unravel_index(np.argmax(np.abs(values)), values.shape)
        low, high = np.percentile(values, [1, 99])
        pad = 0.15 * max(high - low, 1.0)
        if np.abs(values).max() > max(abs(low), abs(high)) + pad:
            ax.set_ylim(low - pad, high + pad)
            clipped = ", clipped"
        else:
            clipped = ""
        ax.set_title(f"{name}_i: peak |{name}| {abs(values[peak]):.3g} {unit} "
                     f"({ctx.log.ids[peak[1]]}, t = {ctx.log.t[peak[0]]:.2f} s{clipped}); "
                     "logged samples only", fontsize=9)
    speed_ax.legend(fontsize=7, loc="upper right")


def _figure(size: tuple[float, float], rows: int = 1, cols: int = 1) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def draw(panel: str, ctx: Context) -> Any:
    """The matplotlib Figure of one panel."""
    if panel == "sheet":
        fig, axes = _figure((11, 8.5), 2, 2)
        trajectories(axes[0, 0], ctx)
        radius(axes[0, 1], ctx)
        angular_velocity(axes[1, 0], ctx)
        spacing(axes[1, 1], ctx)
        fig.suptitle(f"{ctx.name}: {ctx.log.status}")
        return fig
    if panel == "inputs":
        fig, axes = _figure((7, 6), 2, 1)
        inputs((axes[0, 0], axes[1, 0]), ctx)
        return fig
    fig, axes = _figure((7, 6) if panel == "trajectories" else (7, 4))
    {"trajectories": trajectories, "radius": radius, "angular-velocity": angular_velocity,
     "spacing": spacing, "estimation": estimation}[panel](axes[0, 0], ctx)
    return fig


def render(log: Log, directory: Path, panels: tuple[str, ...] = PANELS, fmt: str = "png",
           ) -> list[Path]:
    """Write each panel of ``log`` to ``directory/<log name>-<panel>.<fmt>``."""
    ctx = context(log)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for panel in panels:
        path = directory / f"{log.path.stem}-{panel}.{fmt}"
        fig = draw(panel, ctx)
        temporary = path.with_name(f".{path.name}.partial")
        fig.savefig(temporary, dpi=120, format=fmt)
        temporary.replace(path)
        written.append(path)
    return written
