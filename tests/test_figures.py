"""Figures for a paper (issue 16): a colour and line style per edge, the worst edges of a large
graph by name, time windows, snapshots, sizes, fonts and styles, text kept as text, and
animate's default output."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from escortctl import run as runner
from escortctl import scenario
from escortctl.log import reader
from escortctl.reports import figure, plot
from escortctl.reports.animation import default_output

from .commandline import cli
from .conftest import ROOT

EXAMPLES = ROOT / "scenarios" / "examples"
SHORT = ["simulation.duration=4", "criteria.after=3", "simulation.log_rate=25"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Short runs of 5 robots on a star (4 edges) and a complete graph (10 edges), and of 6 on
    a complete graph (15 edges)."""
    folder = tmp_path_factory.mktemp("figures")
    made = {}
    for name, path, extra in (
            ("star", EXAMPLES / "star-bodies.yaml", []),
            ("complete", EXAMPLES / "star-bodies.yaml", ["graph.topology=complete"]),
            ("big", EXAMPLES / "ring-6.yaml", ["graph.topology=complete"])):
        runner.run(scenario.load(path, [*SHORT, *extra]), folder / f"{name}.mcap")
        made[name] = reader.read(folder / f"{name}.mcap")
    return made


def _curves(ax) -> list:
    """The lines of the axes that are drawn against time (not the flat references)."""
    return [line for line in ax.lines if np.size(line.get_xdata()) > 2
            and np.ptp(np.nan_to_num(np.asarray(line.get_ydata(), float))) > 1e-6]


@pytest.mark.parametrize(("name", "edges"), [("star", 4), ("complete", 10)])
def test_every_edge_has_its_own_colour_and_line_style(logs, name, edges):
    fig = plot.draw("spacing", logs[name].judged())
    (ax,) = fig.axes
    curves = _curves(ax)
    assert len(curves) == edges
    colors = [to_rgb(line.get_color()) for line in curves]
    # The dash pattern as drawn (matplotlib reports every custom pattern as "--").
    dashes = [str(line._unscaled_dash_pattern) for line in curves]
    assert len(set(colors)) == edges  # every edge its own colour
    assert len(set(zip(colors, dashes, strict=True))) == edges
    assert len(set(dashes)) == min(edges, len(figure.EDGE_STYLES))  # and the styles vary
    # Each edge's delta_ij is dotted, in the edge's colour, at the wrapped spacing.
    log = logs[name]
    references = [line for line in ax.lines if line.get_linestyle() == ":"
                  and line not in curves]
    for e, color in enumerate(colors):
        wanted = float(np.angle(np.exp(1j * log.delta[e])))
        assert any(to_rgb(r.get_color()) == color
                   and np.allclose(r.get_ydata(), wanted, atol=1e-9) for r in references), e
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == [logs[name].judged().edge_label(e) for e in range(edges)]
    # The legend's entries carry the same colours as the lines.
    assert [to_rgb(h.get_color()) for h in ax.get_legend().legend_handles] == colors


def test_a_large_graph_names_its_worst_edges_and_bands_the_rest(logs):
    judged = logs["big"].judged()
    assert judged.log.delta.size == 15
    (ax,) = plot.draw("spacing", judged).axes
    legend = ax.get_legend()
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[0] == "the other 9 edges (min to max)"
    assert len(labels) == 1 + figure.WORST_EDGES and "by name, the rest grey" in \
        legend.get_title().get_text()
    named = _curves(ax)
    assert len(named) == figure.WORST_EDGES
    assert len({to_rgb(line.get_color()) for line in named}) == figure.WORST_EDGES
    assert len(ax.collections) == 1  # the band
    # The named edges are the worst after criteria.after, in order.
    error = np.abs(judged.judged.measures.edge_error)[judged.log.t >= 3.0].max(axis=0)
    worst = [judged.edge_label(e) for e in np.argsort(-error)[:figure.WORST_EDGES]]
    assert labels[1:] == worst


def test_a_large_team_has_one_legend_entry_for_its_robots(logs, monkeypatch):
    # Above figure.MAX_NAMED_ROBOTS robots a legend entry each covered the axes (1,000 robots:
    # a legend off the figure): one entry says how many lines there are. (The threshold is
    # lowered here to the 6-robot log, which is quicker to make.)
    monkeypatch.setattr(figure, "MAX_NAMED_ROBOTS", 5)
    judged = logs["big"].judged()
    for panel in ("radius", "trajectories", "estimation"):
        (ax,) = plot.draw(panel, judged).axes
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "6 robots, a line each" in labels and not any(
            label.startswith("r") and label[1:2].isdigit() for label in labels), (panel, labels)
    monkeypatch.setattr(figure, "MAX_NAMED_ROBOTS", 12)
    (ax,) = plot.draw("radius", judged).axes
    assert [t.get_text() for t in ax.get_legend().get_texts()][:6] == list(judged.log.ids)


def test_a_window_limits_every_panel(logs):
    options = figure.options(window="1:2.4")
    judged = logs["star"].judged()
    for panel in ("radius", "spacing", "angular-velocity", "separation"):
        (ax,) = plot.draw(panel, judged, options).axes
        for line in ax.lines:
            x = np.asarray(line.get_xdata(), float)
            if x.size > 2:
                assert x.min() >= 1.0 - 1e-9 and x.max() <= 2.4 + 1e-9, panel
    (ax,) = plot.draw("trajectories", judged, options).axes
    log = logs["star"]
    inside = (log.t >= 1.0 - 1e-9) & (log.t <= 2.4 + 1e-9)
    r1 = next(line for line in ax.lines if line.get_label() == "r1")
    np.testing.assert_array_equal(r1.get_xdata(), log.pose[inside, 0, 0])
    assert "1 - 2.4 s" in ax.get_title()


def test_a_window_zooms_the_angular_velocity_and_notes_settling_left_of_the_legend(logs):
    judged = logs["star"].judged()
    mission = judged.judged.mission
    w_d, band = mission.angular_velocity, mission.tolerances.get("angular_velocity")
    whole = plot.draw("angular-velocity", judged, figure.options()).axes[0].get_ylim()
    (ax,) = plot.draw("angular-velocity", judged, figure.options(window="3.5:")).axes
    low, high = ax.get_ylim()
    # Over the run the panel reaches 1.5 |w_d| round w_d; in a late window about the band,
    # or the settled robots would be a flat line.
    assert whole[1] - whole[0] >= 3 * abs(w_d)
    assert low <= w_d - band and high >= w_d + band and high - low < 3 * abs(w_d)
    # and every robot's curve in the window stays inside it (no percentile cut there)
    rates = judged.judged.measures.bearing_rate[judged.log.t >= 3.5]
    assert low <= np.nanmin(rates) and np.nanmax(rates) <= high
    # A settling time outside the window is a note in the upper left: the legend is right.
    (ax,) = plot.draw("radius", judged, figure.options(window="3.5:")).axes
    (note,) = [t for t in ax.texts if "(before the window)" in t.get_text()]
    assert note.get_position()[0] < 0.5 and note.get_ha() == "left"


def test_snapshots_draw_the_formation_at_each_time(logs):
    options = figure.options(snapshots="0,2")
    (ax,) = plot.draw("trajectories", logs["star"].judged(), options).axes
    texts = [t.get_text() for t in ax.texts]
    assert "t = 0 s" in texts and "t = 2 s" in texts
    triangles = [line for line in ax.lines if isinstance(line.get_marker(), tuple)]
    assert len(triangles) == 2 * 5  # every robot at each snapshot, oriented
    k = int(np.argmin(np.abs(logs["star"].t - 2.0)))
    heading = np.degrees(logs["star"].pose[k, 0, 2]) - 90.0
    assert triangles[5].get_marker() == (3, 0, pytest.approx(heading))
    with pytest.raises(ValueError, match="--snapshots 9: outside the log"):
        plot.render(logs["star"], ROOT / "never", ["trajectories"], "png",
                    figure.options(snapshots="9"))


def test_size_dpi_font_and_text_kept_as_text(logs, tmp_path):
    options = figure.options(size="3.5,2.6", dpi=200, font_size=7, style="grayscale")
    (png,) = plot.render(logs["star"], tmp_path, ["radius"], "png", options)
    with Image.open(png) as image:
        assert image.size == (700, 520)
    (svg,) = plot.render(logs["star"], tmp_path, ["radius"], "svg", options)
    text = svg.read_text()
    assert "<text" in text and "distance to the target (15)" in text
    with figure.context(options):
        fig = plot.draw("radius", logs["star"].judged(), options)
        assert fig.get_size_inches().tolist() == [3.5, 2.6]
        assert fig.axes[0].xaxis.label.get_fontsize() == 7
        # The size is a panel's: the sheet (with separation, bodies: 3 x 2) is its grid of
        # them, not four panels squeezed into a column.
        sheet = plot.draw("sheet", logs["star"].judged(), options)
        assert sheet.get_size_inches().tolist() == pytest.approx([7.0, 7.8])
    (pdf,) = plot.render(logs["star"], tmp_path, ["radius"], "pdf", options)
    assert b"/FontFile2" in pdf.read_bytes()  # TrueType (Type 42) fonts: text stays text
    # An overlay names its robots on light boxes, still text (an outline made them paths).
    both = [logs["star"].judged(), logs["complete"].judged()]
    (svg,) = plot.render_overlay(both, ["a", "b"], tmp_path, "ab", ["trajectories"], "svg")
    assert svg.read_text().count(">r1</text>") == 2


@pytest.mark.parametrize(("given", "message"), [
    (dict(window="5"), "expected T0:T1"), (dict(window="3:1"), "needs 0 <= T0 < T1"),
    (dict(window="a:b"), "--window a:b: expected T0:T1, times in s"),
    (dict(size="3"), "expected W,H"), (dict(snapshots="a"), "expected numbers"),
    (dict(style="no-such-style"), "not a matplotlib style"), (dict(dpi=1), "--dpi 1")])
def test_bad_figure_options_name_the_option(given, message):
    with pytest.raises(ValueError, match=message):
        figure.options(**given)


def test_figure_options_on_the_command_line(logs, tmp_path):
    done = cli("plot", str(logs["star"].path), "-o", str(tmp_path), "--panels", "radius",
               "--size", "4,3", "--dpi", "50", "--window", ":2")
    assert done.returncode == 0, done.stderr
    with Image.open(tmp_path / "star-radius.png") as image:
        assert image.size == (200, 150)
    bad = cli("plot", str(logs["star"].path), "-o", str(tmp_path), "--window", "9:")
    assert bad.returncode == 2 and bad.stderr.strip() == (
        "escortctl plot: --window 9:: the log ends at 4 s")
    bad = cli("compare", str(logs["star"].path), str(logs["big"].path), "--style", "nope")
    assert bad.returncode == 2 and bad.stderr.startswith(
        "escortctl compare: --style nope: not a matplotlib style")


def test_animate_writes_runs_log_name_gif_and_makes_the_folder(logs, tmp_path):
    assert default_output(logs["star"].path).as_posix() == "runs/star.gif"
    short = tmp_path / "short.mcap"
    runner.run(scenario.load(EXAMPLES / "star-bodies.yaml",
                             ["simulation.duration=1", "criteria.after=0.5"]), short)
    done = cli("animate", str(short), "-q", "--speed", "5", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "runs/short.gif (5 frames)"
    with Image.open(tmp_path / "runs" / "short.gif") as gif:
        assert gif.n_frames == 5 and gif.size == (512, 480)
    assert short.exists()


def test_a_failed_robot_and_its_cut_edges_are_not_drawn_after_the_failure(tmp_path):
    # r4 fails at 12 s: its distance to the target (passing over the stopped robot) and the
    # dotted delta_ij of its cut edge r3-r4 used to go on to the end.
    path = tmp_path / "dropout.mcap"
    runner.run(scenario.load(ROOT / "scenarios" / "robustness" / "dropout.yaml",
                             ["simulation.duration=13", "criteria.after=12.5",
                              "simulation.log_rate=10"]), path)
    judged = reader.read(path).judged()
    late = judged.log.t > 12.05
    (ax,) = plot.draw("radius", judged).axes
    (r4,) = [line for line in ax.lines if line.get_label() == "r4"]
    assert np.isnan(np.asarray(r4.get_ydata(), float)[late]).all()
    (ax,) = plot.draw("spacing", judged).axes
    cut = judged.edge_label(2)
    assert cut == "r3-r4"
    (curve,) = [line for line in ax.lines if line.get_label() == cut]
    dotted = [line for line in ax.lines if line.get_linestyle() == ":"
              and line.get_color() == curve.get_color()]
    assert dotted and all(np.isnan(np.asarray(d.get_ydata(), float)[late]).all()
                          for d in dotted)


def test_a_panel_asked_for_twice_is_drawn_once():
    assert plot.choose_panels(["radius", "radius,spacing"], "png") == ("radius", "spacing")


def test_a_style_file_that_is_not_a_style_sheet_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "bad.mplstyle"
    bad.write_text("import os\nfoo.bar: 3\n")
    with pytest.raises(ValueError, match=r"--style .*bad.mplstyle: not a matplotlib style "
                                         r"sheet: .*line 1"):
        figure.check_style(str(bad))
    good = tmp_path / "good.mplstyle"
    good.write_text("lines.linewidth: 2\n")
    assert figure.check_style(str(good)) == str(good)
    newer = tmp_path / "newer.mplstyle"  # a key of a newer matplotlib: the rest still applies
    newer.write_text("lines.linewidth: 2\nfigure.foo: 1\nlines.linewidth: 3\n")
    assert figure.check_style(str(newer)) == str(newer)


def test_at_a_columns_width_a_panels_title_is_wrapped_to_fit(logs, tmp_path):
    # --size 3.5,2.6 (a journal's column): the trajectories title ran off the figure.
    options = figure.FigureOptions(size=(3.5, 2.6), font_size=8)
    with figure.context(options):
        (path,) = plot.render(logs["star"], tmp_path, ["trajectories"], "png", options)
        fig = plot.draw("trajectories", logs["star"].judged(), options)
        figure.fit_titles(fig)
    (ax,) = fig.axes
    renderer = fig.canvas.get_renderer()
    title = ax.title.get_window_extent(renderer)
    assert "\n" in ax.title.get_text()
    assert title.x0 >= 0 and title.x1 <= fig.bbox.width
    assert path.exists()
    fig = plot.draw("trajectories", logs["star"].judged())  # the default size: as it was
    figure.fit_titles(fig)
    assert "\n" not in fig.axes[0].title.get_text()


def test_the_separation_panel_gives_the_closest_approachs_very_step(logs):
    # A sample holds the minimum over the steps since the one before: the time named is the
    # log's record of the very step, as the run summary gives it.
    judged = logs["star"].judged()
    record = judged.log.separation
    (ax,) = plot.draw("separation", judged).axes
    (note,) = ax.texts
    assert note.get_text().endswith(f"at t = {record['time']:.4g} s, every step")
