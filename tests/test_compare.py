"""escortctl compare (issue 7): two logs overlaid on the plot panels, and their settling times
and worst errors side by side."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from escortctl.log import reader as logreader
from escortctl.reports import comparison, figure, plot
from escortctl.reports.comparison import Row

from .commandline import cli
from .conftest import PAPER, ROOT


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Case 4 for 10 s as the paper tunes it (a.mcap), and with h0 detuned from 0.8 to 0.6
    (b.mcap): the spacing then settles about 30 % later."""
    folder = tmp_path_factory.mktemp("compare")
    common = ["--set", "simulation.duration=10", "--set", "criteria.after=9", "-q"]
    for name, extra in (("a", []), ("b", ["--set", "control.h.gain=0.6"])):
        done = cli("run", str(PAPER / "case-4.yaml"), "-o", str(folder / f"{name}.mcap"),
                   *common, *extra)
        assert done.returncode == 0, done.stderr
    return folder


def _logged_settling(path, criterion: str) -> float | None:
    """The latest settling time of ``criterion`` as the run itself recorded it in the log's
    summary record (computed when the run ended, not by compare)."""
    verdicts = json.loads(logreader.read(path).summary["verdicts"])
    times = [v["settling_time"] for v in verdicts if v["criterion"] == criterion]
    return None if None in times else max(times)


# slow: draws every panel of an overlay of two full runs.
@pytest.mark.slow
def test_compare_a_detuned_gain(logs):
    done = cli("compare", "a.mcap", "b.mcap", "-o", "out", "--label", "tuned", "--label",
               "detuned", cwd=logs)
    assert done.returncode == 0, done.stderr
    assert "tuned vs detuned" in done.stdout and "spacing settled (s)" in done.stdout
    written = [logs / line for line in done.stdout.splitlines() if line.startswith("out/")]
    assert [p.name for p in written] == ([f"tuned-vs-detuned-{p}.png" for p in plot.panels()]
                                         + ["tuned-vs-detuned.md"])
    assert all(p.stat().st_size > 10_000 for p in written[:-1])
    assert not list((logs / "out").glob(".*partial"))

    # (One panel: the table does not depend on the panels, drawn above.)
    data = json.loads(cli("compare", "a.mcap", "b.mcap", "-o", "out", "--json",
                          "--panels", "radius", cwd=logs).stdout)
    assert [r["label"] for r in data["runs"]] == ["a", "b"]
    rows = {r["measure"]: r for r in data["rows"]}
    for criterion in ("radius", "angular_velocity", "spacing", "estimation"):
        settled = rows[f"{criterion} settled"]["values"]
        assert settled == [_logged_settling(logs / "a.mcap", criterion),
                           _logged_settling(logs / "b.mcap", criterion)]
    spacing = rows["spacing settled"]
    assert spacing["values"][1] > 1.2 * spacing["values"][0] and spacing["b_worse"]
    assert not rows["estimation settled"]["b_worse"]  # the estimator does not use h
    assert rows["spacing verdict"]["values"] == ["PASS", "PASS"]
    worst = rows["spacing worst after 9 s"]
    assert worst["subjects"][0] in ("r1-r2", "r2-r3") and worst["values"][0] < 0.05
    peak = rows["peak |w|"]["values"][0]
    summary = json.loads(logreader.read(logs / "a.mcap").summary["peaks"])
    assert peak == max(p["peak_turn_rate"] for p in summary.values())

    table = (logs / "out" / "tuned-vs-detuned.md").read_text()
    assert "| spacing settled (s) |" in table and ", worse |" in table
    assert "| peak \\|w\\| (rad/s) |" in table  # a bar inside a cell must not split it


def test_a_log_against_itself_changes_nothing(logs):
    a = logreader.read(logs / "a.mcap").judged()
    table = comparison.rows(a, a)
    assert {r.change for r in table} == {"same"}
    assert not any(r.worse or r.better for r in table)
    assert (table[0].metric, table[0].values, table[0].parameter) == ("scenario",
                                                                      ("same", "same"), True)
    assert comparison.markdown(table, ["A", "B"]).splitlines()[2] == "| scenario | same | same " \
                                                                    "| same |"


def test_the_table_starts_with_the_parameters_that_differ(logs):
    a, b = (logreader.read(logs / f"{name}.mcap") for name in "ab")
    # Both runs set simulation.duration and criteria.after; only b sets control.h.gain.
    assert comparison.differences(a, b) == [("control.h.gain", 0.8, 0.6)]
    first, second = comparison.rows(a.judged(), b.judged())[:2]
    assert (first.metric, first.cell(0), first.cell(1), first.change) == (
        "control.h.gain", "0.8", "0.6", "0.8 -> 0.6")
    assert not first.worse and second.metric == "status"
    data = json.loads(comparison.as_json([first, second], ["a", "b"], ["a.mcap", "b.mcap"]))
    assert data["parameters"] == [{"path": "control.h.gain", "values": ["0.8", "0.6"]}]
    # Lists of records are walked by index (as --set takes them), plain lists are one value.
    leaves: dict = {}
    comparison._leaves({"robots": [{"id": "r1", "x": 1.0}], "initial": [0, 0]}, "", leaves)
    assert leaves == {"robots.0.id": "r1", "robots.0.x": 1.0, "initial": [0, 0]}
    many = [comparison.Row(f"p{k}", "", ("1", "2"), lower_is_better=None, parameter=True)
            for k in range(30)]
    shown = comparison.shown(many)
    assert len(shown) == comparison.MAX_PARAMETERS + 1 and shown[-1].metric.startswith("... 5 more")


def test_rows_judge_changes():
    settled = Row("spacing settled", "s", (5.0, 6.5), resolution=0.02)
    assert settled.worse and settled.change == "+1.5 (+30 %), worse"
    assert not Row("spacing settled", "s", (5.0, 5.02), resolution=0.02).worse  # one sample
    assert Row("spacing settled", "s", (5.0, None)).worse
    assert Row("spacing settled", "s", (None, 5.0)).better
    assert Row("spacing settled", "s", (5.0, None)).cell(1) == "never"
    assert Row("spacing verdict", "", ("PASS", "FAIL")).change == "PASS -> FAIL, worse"
    assert not Row("spacing verdict", "", ("PASS", None)).worse  # not judged in B
    assert Row("status", "", ("completed", "diverged")).worse
    assert not Row("robots", "", (3.0, 6.0), lower_is_better=None).worse
    worst = Row("radius worst after 5 s", "m", (1e-14, 4e-14), ("r1", "r2"), resolution=5e-4)
    assert not worst.worse and worst.cell(1) == "4e-14 (r2)"  # round-off is not a change


def test_different_teams_overlay_told_apart_by_colour_and_legend(logs, tmp_path):
    ring = tmp_path / "ring.mcap"
    done = cli("run", str(ROOT / "scenarios" / "examples" / "ring-6.yaml"), "-o", str(ring),
               "--set", "simulation.duration=3", "--set", "criteria.after=2", "-q")
    assert ring.exists(), done.stderr
    logs_ = [logreader.read(logs / "a.mcap"), logreader.read(ring)]
    runs = figure.overlay([log.judged() for log in logs_], ["A", "B"])
    fig = plot.draw("radius", runs)
    ax = fig.axes[0]
    legend = ax.get_legend()
    labels = [text.get_text() for text in legend.get_texts()]
    assert labels[-2:] == ["A: a.mcap", "B: ring.mcap"]
    # Each run's entry has its colour and line style, and so has every line of the run.
    entries = legend.legend_handles[-2:]
    assert [to_rgb(h.get_color()) for h in entries] == list(figure.RUN_COLORS)
    assert [h.get_linestyle() for h in entries] == ["-", "--"]
    drawn = [line for line in ax.lines if np.size(line.get_xdata()) > 2]
    by_run = {(to_rgb(line.get_color()), line.get_linestyle()) for line in drawn}
    assert by_run == {(figure.RUN_COLORS[0], "-"), (figure.RUN_COLORS[1], "--")}
    assert len(drawn) == 3 + 6
    # The references (R) are dotted, never dashed like run B.
    flat = [line for line in ax.lines if np.size(line.get_xdata()) <= 2]
    assert flat and all(line.get_linestyle() == ":" for line in flat)
    table = {r.metric: r for r in comparison.rows(*(r.ctx for r in runs))}
    assert table["robots"].values == (3.0, 6.0)
    assert table["status"].change == "same"
    assert table["name"].values == ("paper-case-4", "ring-6")  # parameters that differ


def test_bad_input_is_one_line(logs, tmp_path):
    missing = cli("compare", str(logs / "a.mcap"), str(tmp_path / "nope.mcap"), "-o",
                  str(tmp_path / "out"))
    assert missing.returncode == 2 and missing.stderr.strip().endswith("nope.mcap: no such file")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    occupied = tmp_path / "file"
    occupied.write_text("keep me")
    # An output that cannot be written exits 1; a usage error (a bad option) exits 2.
    for args, reason, code in (([], "cannot write the comparison", 1),
                               (["--label", "x"], "give --label twice", 2),
                               (["--panels", "nope"], "--panels nope: not a panel", 2),
                               (["--format", "bmp"], "--format bmp: not a figure format", 2)):
        done = cli("compare", str(logs / "a.mcap"), str(logs / "b.mcap"), "-o", str(occupied),
                   *args)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == code and len(lines) == 1 and reason in lines[0], done.stderr
    assert occupied.read_text() == "keep me"
