"""escortctl compare (issue 7): two logs overlaid on the plot panels, and their settling times
and worst errors side by side."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from escortctl.log import reader as logreader
from escortctl.reports import comparison, plot
from escortctl.reports.comparison import Row
from tests.conftest import PAPER, ROOT


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "escortctl", *args], capture_output=True,
                          text=True, cwd=cwd)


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

    data = json.loads(cli("compare", "a.mcap", "b.mcap", "-o", "out", "--json",
                          cwd=logs).stdout)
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


def test_different_teams_overlay_with_every_robot_in_the_legend(logs, tmp_path):
    ring = tmp_path / "ring.mcap"
    done = cli("run", str(ROOT / "scenarios" / "examples" / "ring-6.yaml"), "-o", str(ring),
               "--set", "simulation.duration=3", "--set", "criteria.after=2", "-q")
    assert ring.exists(), done.stderr
    logs_ = [logreader.read(logs / "a.mcap"), logreader.read(ring)]
    runs = [plot.Run(log.judged(), label, style)
            for log, label, style in zip(logs_, "AB", plot.RUN_STYLES, strict=True)]
    fig = plot.draw("radius", runs)
    labels = [text.get_text() for text in fig.axes[0].get_legend().get_texts()]
    assert [x for x in labels if x.startswith("r")][:6] == [f"r{k}" for k in range(1, 7)]
    assert labels[-2:] == ["A: a.mcap", "B: ring.mcap"]
    line_styles = {line.get_linestyle() for line in fig.axes[0].lines if
                   np.size(line.get_xdata()) > 2}
    assert {"-", "--"} <= line_styles
    table = {r.metric: r for r in comparison.rows(*(r.ctx for r in runs))}
    assert table["robots"].values == (3.0, 6.0)
    assert table["status"].change == "same"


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
                               (["--panels", "nope"], "unknown panel 'nope'", 2),
                               (["--format", "bmp"], "unknown format 'bmp'", 2)):
        done = cli("compare", str(logs / "a.mcap"), str(logs / "b.mcap"), "-o", str(occupied),
                   *args)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == code and len(lines) == 1 and reason in lines[0], done.stderr
    assert occupied.read_text() == "keep me"
