"""The trajectories panel (the paper's Figs. 4a-7a) and its snapshots of the formation.

Robot paths inside the figure's window, the target's path, start markers (o), headings at the
window's end (arrows) and the desired circle around the target there; with snapshot times, the
formation at each (robots as oriented triangles, the graph's edges, the target and the desired
circle at that time, labelled with t), as control papers draw formations.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from escortctl.reports import figure
from escortctl.reports.figure import REFERENCE, Run, run_handles

if TYPE_CHECKING:
    from matplotlib.axes import Axes

_ANGLE = np.linspace(0, 2 * np.pi, 200)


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


def _scale(runs: Sequence[Run]) -> float:
    """The arrow length: 8 % of the drawn extent (at least 1 m's worth)."""
    drawn = np.concatenate([np.concatenate([r.ctx.log.pose[r.span, :, :2].reshape(-1, 2),
                                            r.ctx.log.target[r.span]]) for r in runs])
    return 0.08 * max(float(np.ptp(drawn, axis=0).max()), 1.0)


def _targets(ax: Axes, runs: Sequence[Run], same: bool) -> None:
    """The target's path (solid black; a run B's own dashed), its start (square) and its
    position at the window's end (star) with the desired circle around it (dotted)."""
    for slot, run in enumerate(runs):
        if slot and same:
            continue
        log, span = run.ctx.log, run.span
        tag = (lambda text: text) if same else run.tag
        path = log.target[span]
        ax.plot(path[:, 0], path[:, 1], color="k", linestyle="-" if same else run.linestyle,
                linewidth=1.0, label=tag("target $q_t$"))
        ax.plot(*path[0], marker="s", color="k", markersize=5, linestyle="none")
        ax.plot(*path[-1], marker="*", color="k", markersize=10, linestyle="none")
        radius = run.ctx.judged.mission.radius
        end = float(log.t[span][-1])
        ax.plot(path[-1, 0] + radius * np.cos(_ANGLE), path[-1, 1] + radius * np.sin(_ANGLE),
                color="k" if slot == 0 else "0.5", linestyle=REFERENCE, linewidth=1.4, zorder=5,
                label=tag(f"desired circle at t = {end:.3g} s, R = {radius:g} m"))


def _robots(ax: Axes, run: Run, arrow: float, labelled: set[str], alone: bool,
            faint: bool) -> None:
    """Each robot's path, start and heading at the end; ``faint`` (under snapshots) paths are
    lighter, so that the formations stand out."""
    log, span, style = run.ctx.log, run.span, run.linestyle
    pose = log.pose[span]
    under = hidden_under(pose[-1, :, :2], 0.25 * arrow)
    for k, rid in enumerate(log.ids):
        color = run.color(k)
        name = rid if k not in under else f"{rid} (ends on {log.ids[under[k]]})"
        name = figure.robot_label(k, name, len(log.ids)) or ""
        label = name if alone and name and name not in labelled else None
        labelled.add(name)
        ax.plot(pose[:, k, 0], pose[:, k, 1], color=color, linewidth=0.8 if faint else 1.1,
                linestyle=style, label=label, alpha=0.55 if faint else 1.0)
        ax.plot(pose[0, k, 0], pose[0, k, 1], marker="o", color=color, markersize=5,
                markerfacecolor="white", linestyle="none")
        x, y, th = pose[-1, k]
        if k in under:  # drawn beside the robot it sits on, with its name, so it shows
            shift = 0.35 * arrow * (1 + sum(1 for v in under.values() if v == under[k]
                                            and v < k))
            ax.plot([x, x + shift * np.cos(th + np.pi / 2)],
                    [y, y + shift * np.sin(th + np.pi / 2)], color=color, linewidth=0.8)
            x, y = x + shift * np.cos(th + np.pi / 2), y + shift * np.sin(th + np.pi / 2)
        if k in under or not alone:  # in an overlay robots share the run's colour: named
            # (on a light box, legible over the paths it ends on; a box, not an outline,
            # which would turn the name into a path in SVG and PDF)
            ax.annotate(rid, (x, y), color=color, fontsize="small", xytext=(3, 3),
                        textcoords="offset points", zorder=5,
                        bbox={"boxstyle": "round,pad=0.1", "facecolor": "white",
                              "edgecolor": "none", "alpha": 0.75})
        ax.annotate("", xy=(x + arrow * np.cos(th), y + arrow * np.sin(th)), xytext=(x, y),
                    arrowprops={"arrowstyle": "-|>", "color": color, "linewidth": 2.0,
                                "mutation_scale": 18, "linestyle": style})


def snapshot(ax: Axes, run: Run, time: float, first: bool, frame: bool = True,
             tagged: bool = False) -> None:
    """The formation of ``run`` at the sample nearest ``time``: each robot an oriented triangle
    in its colour (grey once failed) and, with ``frame``, the target (black dot) and the desired
    circle around it (dotted), labelled with t above the circle (``tagged``: and the run)."""
    log = run.ctx.log
    k = run.at(time)
    if frame:
        tx, ty = log.target[k]
        radius = run.ctx.judged.mission.radius
        ax.plot(tx + radius * np.cos(_ANGLE), ty + radius * np.sin(_ANGLE), color="0.35",
                linestyle=REFERENCE, linewidth=0.9, zorder=6)
        ax.plot([tx], [ty], marker="o", color="k", markersize=5, linestyle="none", zorder=7,
                label="target and desired circle at a snapshot" if first else None)
        when = f"t = {log.t[k]:.3g} s"
        ax.annotate(run.tag(when) if tagged else when,
                    (tx, ty + radius), xytext=(0, 3), textcoords="offset points", ha="center",
                    va="bottom", fontsize="small", zorder=9)
    active = log.active[k] if log.active is not None else np.ones(len(log.ids), bool)
    for r in range(len(log.ids)):
        x, y, th = log.pose[k, r]
        # marker (3, 0, a) is a triangle pointing up, rotated by a degrees.
        ax.plot([x], [y], marker=(3, 0, np.degrees(th) - 90.0), markersize=9,
                color=run.color(r) if active[r] else "0.6", markeredgecolor="k",
                markeredgewidth=0.6, linestyle="none", zorder=8)


def trajectories(ax: Axes, runs: Sequence[Run], snapshots: Sequence[float] = ()) -> None:
    """Robot paths, the target's path, start markers, headings at the end, the desired circle;
    and the formation at each of ``snapshots`` (s)."""
    arrow = _scale(runs)
    same = all(np.array_equal(r.ctx.log.target[r.span], runs[0].ctx.log.target[runs[0].span])
               and r.ctx.judged.mission.radius == runs[0].ctx.judged.mission.radius
               for r in runs)
    _targets(ax, runs, same)
    labelled: set[str] = set()
    for run in runs:
        _robots(ax, run, arrow, labelled, len(runs) == 1, bool(snapshots))
    for n, time in enumerate(snapshots):
        for slot, run in enumerate(runs):  # one target and circle when the runs share them
            snapshot(ax, run, time, n == 0 and slot == 0, frame=slot == 0 or not same,
                     tagged=not same)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    window = runs[0].window
    when = "" if window is None else f", {float(runs[0].t[0]):.3g} - {float(runs[0].t[-1]):.3g} s"
    ax.set_title(f"trajectories (o start, arrow: heading at the end{when})")
    handles, labels = ax.get_legend_handles_labels()
    more, names = run_handles(runs)
    named = len(runs[0].ctx.log.ids) <= figure.MAX_NAMED_ROBOTS
    ax.legend(handles + more, labels + names, fontsize="x-small", loc="best",
              ncols=2 if named and len(runs[0].ctx.log.ids) > 4 else 1)
