"""Figures from Python: what :meth:`Run.plot <escortctl.api.runs.Run.plot>` draws, the panels
of ``escortctl plot`` as matplotlib Figures, of a run in memory or read from a log.

``escortctl plot`` draws a log; a run in memory has no log, so its arrays are given to the same
drawing code as the log they would have been (:meth:`Run.as_log
<escortctl.api.runs.Run.as_log>`): the same figure either way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from escortctl.evaluation.judged import Judged
    from escortctl.log.reader import Log

__all__ = ["plot"]


def plot(log: Log, judged: Judged, panel: str = "sheet", *,
         size: tuple[float, float] | None = None, font_size: float | None = None,
         style: str | None = None, window: tuple[float, float] | None = None,
         snapshots: tuple[float, ...] = ()) -> Any:
    """One panel of ``escortctl plot`` of a run's ``log`` and its judgement, as a matplotlib
    Figure (see :meth:`Run.plot <escortctl.api.runs.Run.plot>`)."""
    from escortctl.log.reader import JudgedLog
    from escortctl.reports import figure
    from escortctl.reports import plot as plotting

    if panel not in plotting.panels():
        raise ValueError(f"panel {panel!r}: expected one of {', '.join(plotting.panels())}")
    if not log.t.size:
        raise ValueError("the run has no logged frames to draw")
    options = figure.FigureOptions(size=size, font_size=font_size, style=style, window=window,
                                   snapshots=tuple(snapshots))
    figure.check_times(options, log.t)
    with figure.context(options):
        return plotting.draw(panel, JudgedLog(log, judged), options)
