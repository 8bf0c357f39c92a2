"""What every figure of ``plot`` and ``compare`` shares: the options a researcher sets for a
paper (size, dpi, font size, a style sheet, a time window, snapshot times), the matplotlib
settings that keep SVG and PDF text as text, the styles of the runs of an overlay and of the
edges of a graph, and the :class:`Run` a panel draws.

Colours: in ``plot`` one colour per robot (:mod:`escortctl.log.palette`, as in the log's 3D
scene) and one colour and line style per edge (:func:`edge_styles`); in ``compare`` one colour
and line style per run (:data:`RUN_COLORS`, :data:`RUN_STYLES`). Reference values (R, w_d,
delta_ij, tolerances) are dotted in both, so a dashed line is always run B's.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.log import palette
from escortctl.log.reader import JudgedLog

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Line styles of the runs of an overlay, in order (A, B).
RUN_STYLES = ("-", "--")
#: Colours of the runs of an overlay, in order (tab10's blue and orange).
RUN_COLORS = (palette.TAB10[0], palette.TAB10[1])
#: Reference values (R, w_d, delta_ij, tolerances): dotted, never a run's style.
REFERENCE = ":"
#: Line styles of the edges, with :data:`escortctl.log.palette.TAB10`'s colours.
EDGE_STYLES: tuple[Any, ...] = ("-", (0, (5, 2)), (0, (6, 2, 1.5, 2)),
                               (0, (10, 2, 1.5, 2, 1.5, 2)))
#: Above this many edges the spacing panel names the worst :data:`WORST_EDGES` and draws the
#: others as one grey band.
MAX_EDGES = 10
WORST_EDGES = 6
#: Above this many robots the panels draw them without a legend entry each (a legend of
#: hundreds covers the axes and runs off the figure): one entry says how many lines there are.
MAX_NAMED_ROBOTS = 12


def robot_label(k: int, name: str, n: int) -> str | None:
    """The legend label of robot ``k`` of ``n``: its name, or above :data:`MAX_NAMED_ROBOTS`
    one label for all (on the first robot's line) and none for the others."""
    if n <= MAX_NAMED_ROBOTS:
        return name
    return f"{n} robots, a line each" if k == 0 else None
DPI = 120


def edge_styles(count: int) -> list[tuple[tuple[float, float, float], Any]]:
    """A (colour, line style) per edge, every pair different: the colours of tab10 in turn
    (all different up to 10 edges), the line styles of :data:`EDGE_STYLES` in turn."""
    return [(palette.TAB10[e % len(palette.TAB10)],
             EDGE_STYLES[(e + e // len(palette.TAB10)) % len(EDGE_STYLES)])
            for e in range(count)]


@dataclass(frozen=True)
class FigureOptions:
    """What a figure looks like: ``size`` (inches; None: each panel's own), ``dpi`` (of PNG),
    ``font_size`` (points; None: the style's), ``style`` (a matplotlib style sheet: a name or
    a file), ``window`` (t0, t1 in s: every panel is cut to it) and ``snapshots`` (times at
    which the trajectories panel draws the formation)."""

    size: tuple[float, float] | None = None
    dpi: float = DPI
    font_size: float | None = None
    style: str | None = None
    window: tuple[float, float] | None = None
    snapshots: tuple[float, ...] = field(default_factory=tuple)


class FigureError(ValueError):
    """A figure option that does not fit the log (a window or snapshot outside its times)."""


def _numbers(text: str, option: str, sep: str = ",") -> list[float]:
    try:
        values = [float(x) for x in text.split(sep)]
    except ValueError:
        raise ValueError(f"{option} {text}: expected numbers separated by {sep!r}") from None
    if not all(np.isfinite(values)):
        raise ValueError(f"{option} {text}: the numbers must be finite")
    return values


def parse_window(text: str) -> tuple[float, float]:
    """``T0:T1`` in s (``T0:`` to the end, ``:T1`` from the start); ValueError otherwise."""
    if text.count(":") != 1:
        raise ValueError(f"--window {text}: expected T0:T1 in s, e.g. 0:10")
    start, end = text.split(":")
    try:
        t0 = _numbers(start, "--window")[0] if start.strip() else 0.0
        t1 = _numbers(end, "--window")[0] if end.strip() else float("inf")
    except ValueError:  # (its own separator is ':', not the lists' ',')
        raise ValueError(f"--window {text}: expected T0:T1, times in s, e.g. 0:10") from None
    if not 0 <= t0 < t1:
        raise ValueError(f"--window {text}: needs 0 <= T0 < T1")
    return t0, t1


def parse_size(text: str) -> tuple[float, float]:
    """``W,H`` in inches; ValueError otherwise."""
    values = _numbers(text, "--size")
    if len(values) != 2 or min(values) <= 0 or max(values) > 100:
        raise ValueError(f"--size {text}: expected W,H in inches (each > 0 and <= 100), "
                         "e.g. 3.5,2.6")
    return values[0], values[1]


def parse_snapshots(text: str) -> tuple[float, ...]:
    """Times in s separated by commas, each >= 0; ValueError otherwise."""
    values = _numbers(text, "--snapshots")
    if min(values) < 0:
        raise ValueError(f"--snapshots {text}: times must be >= 0")
    return tuple(sorted(set(values)))


def _style_file_problem(path: str) -> str:
    """The first line matplotlib's reader complains of in a style file that sets nothing ('' for
    one that sets something, as matplotlib applies it): it logs them (several lines each) and
    goes on, so a file that is not a style sheet at all was taken in silence, with
    matplotlib's lines on stderr."""
    import logging

    import matplotlib

    said: list[logging.LogRecord] = []
    keep = logging.Handler()
    keep.emit = said.append  # type: ignore[method-assign]
    logger = logging.getLogger("matplotlib")
    logger.addHandler(keep)
    propagating, logger.propagate = logger.propagate, False
    try:
        params = matplotlib.rc_params_from_file(path, use_default_template=False)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return f"cannot read it as a style sheet ({exc})"
    finally:
        logger.removeHandler(keep)
        logger.propagate = propagating
    if not said or len(params):  # (a sheet with a key of a newer matplotlib still applies)
        return ""
    first = next(line for line in [*said[0].getMessage().splitlines(), "?"] if line.strip())
    return f"not a matplotlib style sheet: {first}"


def check_style(style: str) -> str:
    """``style`` when matplotlib knows it (a style name, or a file that exists); ValueError
    naming a few styles otherwise."""
    import matplotlib.style

    if style in matplotlib.style.available or style == "default":
        return style
    if Path(style).is_file():
        problem = _style_file_problem(style)
        if problem:
            raise ValueError(f"--style {style}: {problem}")
        return style
    shown = ", ".join(sorted(matplotlib.style.available)[:6])
    raise ValueError(f"--style {style}: not a matplotlib style or a file; styles: {shown}, ...")


def options(window: str | None = None, snapshots: str | None = None, size: str | None = None,
            dpi: float = DPI, font_size: float | None = None, style: str | None = None,
            ) -> FigureOptions:
    """The options from the command line's text; ValueError naming the option."""
    if not 10 <= dpi <= 1200:
        raise ValueError(f"--dpi {dpi:g}: choose between 10 and 1200")
    if font_size is not None and not 2 <= font_size <= 72:
        raise ValueError(f"--font-size {font_size:g}: choose between 2 and 72 points")
    return FigureOptions(size=None if size is None else parse_size(size), dpi=dpi,
                         font_size=font_size, style=None if style is None else check_style(style),
                         window=None if window is None else parse_window(window),
                         snapshots=() if snapshots is None else parse_snapshots(snapshots))


def check_times(options: FigureOptions, t: np.ndarray) -> None:
    """:class:`FigureError` when the window or a snapshot is outside the log's times ``t``."""
    end = float(t[-1])
    if options.window is not None and options.window[0] >= end:
        t0, t1 = options.window
        raise FigureError(f"--window {t0:g}:{'' if np.isinf(t1) else f'{t1:g}'}: the log ends "
                          f"at {end:g} s")
    low, high = (0.0, end) if options.window is None else (options.window[0],
                                                           min(options.window[1], end))
    for s in options.snapshots:
        if not low - 1e-9 <= s <= high + 1e-9:
            where = "the log" if options.window is None else "the window"
            raise FigureError(f"--snapshots {s:g}: outside {where} ({low:g} - {high:g} s)")


@contextmanager
def context(options: FigureOptions) -> Iterator[None]:
    """matplotlib's settings while a figure is made and saved: the style sheet, the font
    size, and text kept as text in SVG (``svg.fonttype: none``) and PDF (Type 42 fonts)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.style

    settings: dict[str, Any] = {"svg.fonttype": "none", "pdf.fonttype": 42, "ps.fonttype": 42}
    if options.font_size is not None:
        settings["font.size"] = options.font_size
    with matplotlib.style.context(options.style or {}), matplotlib.rc_context(settings):
        yield


def figure(size: tuple[float, float], rows: int = 1, cols: int = 1,
           options: FigureOptions | None = None) -> tuple[Figure, Any]:
    """A constrained-layout Figure (no pyplot state) of ``size``, or of ``options.size`` per
    panel (a grid of ``rows`` x ``cols`` panels is that many times it: at a column's width,
    ``--size 3.5,2.8``, the sheet's four panels are each that wide, not a quarter of it), and
    its axes as a 2-D array."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    chosen = size
    if options is not None and options.size is not None:
        chosen = (options.size[0] * cols, options.size[1] * rows)
    fig = Figure(figsize=chosen, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def fit_titles(fig: Figure) -> None:
    """Wrap each axes' title that is wider than its axes onto two lines where that fits it:
    at a journal's column width (``--size 3.5,2.6``) a panel's title ran off the figure."""
    import textwrap

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    renderer = canvas.get_renderer()
    # A title's width does not depend on the layout, the axes' do: laid out (a draw, 0.07 s)
    # only when a title comes near its axes' width before.
    if not any(ax.title.get_window_extent(renderer).width
               > 0.7 * ax.get_window_extent(renderer).width for ax in fig.axes):
        return
    fig.draw_without_rendering()
    for ax in fig.axes:
        title = ax.title
        text = title.get_text()
        box = ax.get_window_extent(renderer)
        centre = (box.x0 + box.x1) / 2  # a title is centred on its axes: room either side
        room = min(box.width * 1.1, 2 * min(centre, fig.bbox.width - centre) - 6)
        width = title.get_window_extent(renderer).width
        if not text or width <= room or "\n" in text:
            continue
        lines = textwrap.wrap(text, max(12, int(0.95 * len(text) * room / width)))
        if len(lines) <= 2:  # (more would leave a small axes no room: left as it is)
            title.set_text("\n".join(lines))


def save(fig: Figure, path: Path, fmt: str, dpi: float = DPI) -> Path:
    """Save ``fig`` to ``path`` atomically (a hidden temporary file renamed into place), its
    titles fitted to their axes (:func:`fit_titles`)."""
    fig.set_dpi(dpi)
    fit_titles(fig)
    temporary = path.with_name(f".{path.name}.partial")
    try:
        fig.savefig(temporary, dpi=dpi, format=fmt)
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


@dataclass(frozen=True)
class Run:
    """One judged log as a panel draws it: in an overlay its label, line style and colour;
    and the time window of the figure (every panel draws the samples inside it)."""

    ctx: JudgedLog
    label: str | None = None  # None: the only run of the figure
    linestyle: str = "-"
    hue: tuple[float, float, float] | None = None  # the run's colour, in an overlay
    window: tuple[float, float] | None = None

    def color(self, k: int) -> tuple[float, float, float]:
        """The colour of robot ``k``: the robot's own alone, the run's in an overlay."""
        return palette.robot_color(k) if self.hue is None else self.hue

    def tag(self, text: str) -> str:
        """``text`` prefixed with the run's label in an overlay."""
        return f"{self.label}: {text}" if self.label else text

    @property
    def span(self) -> slice:
        """The samples inside the window (all of them without one)."""
        if self.window is None:
            return slice(None)
        t = self.ctx.log.t
        start = int(np.searchsorted(t, self.window[0] - 1e-9))
        end = int(np.searchsorted(t, self.window[1] + 1e-9, side="right"))
        return slice(start, max(end, start + 1))

    @property
    def t(self) -> np.ndarray:
        """The sample times inside the window."""
        return self.ctx.log.t[self.span]

    def at(self, time: float) -> int:
        """The index of the sample nearest ``time``."""
        return int(np.argmin(np.abs(self.ctx.log.t - time)))


def overlay(judged: Sequence[JudgedLog], labels: Sequence[str],
            window: tuple[float, float] | None = None) -> list[Run]:
    """The runs of a comparison: each with its label, line style and colour."""
    return [Run(ctx, label, style, hue, window) for ctx, label, style, hue in
            zip(judged, labels, RUN_STYLES, RUN_COLORS, strict=True)]


def run_handles(runs: Sequence[Run]) -> tuple[list[Any], list[str]]:
    """One legend entry per run of an overlay: its colour and line style, its label and file."""
    from matplotlib.lines import Line2D

    if len(runs) < 2:
        return [], []
    return ([Line2D([], [], color=r.hue, linestyle=r.linestyle, linewidth=1.6) for r in runs],
            [r.tag(r.ctx.log.path.name) for r in runs])


def robust_limits(values: np.ndarray, centre: float, margin: float, every: bool = False,
                  ) -> tuple[float, float]:
    """Axis limits that take 96 % of ``values`` (a start's spikes left out; ``every``: all
    of them, for a window a reader chose) and reach at least ``margin`` either side of
    ``centre``."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return centre - margin, centre + margin
    low, high = (finite.min(), finite.max()) if every else np.percentile(finite, [2, 98])
    if every:  # (a little room, as matplotlib's own limits leave)
        low, high = low - 0.05 * (high - low), high + 0.05 * (high - low)
    return min(low, centre - margin), max(high, centre + margin)


def rate_margin(run: Run) -> float:
    """How far around w_d the angular-velocity panel reaches at least: 1.5 |w_d| over the
    whole run (the approach in context); inside a window, which a reader gives to zoom in,
    twice the tolerance band (or a tenth of |w_d| without one), so that a settled window is
    not a flat line."""
    w_d = abs(run.ctx.judged.mission.angular_velocity)
    if run.window is None:
        return 1.5 * w_d
    tolerance = run.ctx.judged.mission.tolerances.get("angular_velocity")
    return 2.0 * tolerance if tolerance else 0.1 * w_d
