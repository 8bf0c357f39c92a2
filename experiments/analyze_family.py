"""Does `escortctl analyze` predict runs beyond the paper's three robots? `python
experiments/analyze_family.py [--seeds 3] [--starts 200] [--figure docs/img/analyze-family.png]`.

The family (:data:`FAMILY`): paths, rings, stars and complete graphs of 3 to 30 robots, h0
from 0.4 to 0.8, the three h kinds, w_d from -2.5 to 2.5 (clockwise included), robots at
random poses in a 20 m x 20 m box around the target's start, the estimate starting up to 4 m
off. For every case and seed it forecasts the spacing and angular-velocity settling times
(:func:`escortctl.evaluation.forecast.forecast`), simulates the scenario long enough for them
and measures the settling times the way `escortctl run` judges a run, and compares. It also
forecasts with the transient not stepped (bearings at t = 0 with the radial lag, what teams
too large to step get) to show what stepping it buys. Then, on random starts of ring-6 (and
a 12-robot ring), it compares the predicted twist with the run's (one batch each).

The Markdown tables and the figure go to runs/analyze-family/ (``--figure`` also copies the
figure, docs/analyze.md shows docs/img/analyze-family.png). ``tests/test_analysis.py`` runs
the first seed of the same family.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from escortctl import engine, scenario
from escortctl.evaluation.forecast import Forecast, forecast
from escortctl.evaluation.judged import Mission, judge
from escortctl.evaluation.samples import Collector

ROOT = Path(__file__).resolve().parent.parent
RING = ROOT / "scenarios" / "examples" / "ring-6.yaml"
TOLERANCE = 0.05  # rad and rad/s: the bundled scenarios' spacing and angular-velocity ones
DT = 0.005  # s: the family's step (the forecast steps the transient at the same)


@dataclass(frozen=True)
class Case:
    """One scenario of the family."""

    topology: str
    n: int
    angular_velocity: float  # w_d (rad/s), < 0: clockwise
    gain: float  # h0
    kind: str = "tanh"
    radius: float = 5.0  # R (m)

    @property
    def name(self) -> str:
        return (f"{self.topology}-{self.n} w_d={self.angular_velocity:g} "
                f"{self.kind} h0={self.gain:g}")


FAMILY = (
    Case("path", 3, 1.5, 0.8),
    Case("path", 8, -1.2, 0.4),
    Case("path", 12, 2.0, 0.6, "atan"),
    Case("path", 20, 1.0, 0.8, radius=6.0),  # issue 18's example
    Case("path", 30, -2.5, 0.8, "algebraic"),
    Case("ring", 3, -1.5, 0.8),
    Case("ring", 6, 2.0, 0.8),
    Case("ring", 10, 1.2, 0.5, "atan"),
    Case("ring", 20, -1.0, 0.6),
    Case("ring", 30, 2.5, 0.8),
    Case("star", 4, 1.5, 0.8),
    Case("star", 10, -2.0, 0.5, "algebraic"),
    Case("star", 30, 1.0, 0.4),
    Case("complete", 3, 2.5, 0.8),
    Case("complete", 5, -1.5, 0.6),
    Case("complete", 8, 1.0, 0.8, "atan"),
    Case("complete", 12, -2.0, 0.4),
    Case("complete", 30, 1.5, 0.8),
)


def document(case: Case, seed: int, duration: float = 20.0) -> dict:
    """The scenario of ``case``: random poses (``seed``) in a box around the target's start."""
    rng = np.random.default_rng([seed, case.n, len(case.topology)])
    robots = [{"id": f"r{k + 1}", "x": round(float(rng.uniform(-10, 10)), 3),
               "y": round(float(rng.uniform(-10, 10)), 3),
               "theta": round(float(rng.uniform(-math.pi, math.pi)), 3)} for k in range(case.n)]
    return {
        "name": f"{case.topology}-{case.n}",
        "robots": robots,
        "graph": {"topology": case.topology},
        "target": {"trajectory": {"x": "0.3*t", "y": "2*sin(0.1*t)"}, "links": {"r1": 1.0}},
        "mission": {"radius": case.radius, "angular_velocity": case.angular_velocity,
                    "spacing": "even"},
        "control": {"h": {"kind": case.kind, "gain": case.gain}},
        "estimation": {"initial": [round(float(rng.uniform(-4, 4)), 3),
                                   round(float(rng.uniform(-4, 4)), 3)]},
        "simulation": {"duration": duration, "dt": DT, "log_rate": 20},
        "criteria": {"after": duration - 1, "radius": 0.05, "angular_velocity": TOLERANCE,
                     "spacing": TOLERANCE},
    }


def load(case: Case, seed: int) -> tuple[scenario.LoadedScenario, Forecast]:
    """The scenario, run for long enough to see the forecast settling times, and the
    forecast."""
    first = scenario.load_bytes(yaml.safe_dump(document(case, seed)).encode())
    ahead = forecast(first.problem, TOLERANCE, TOLERANCE)
    times = [t for t in (ahead.spacing, ahead.angular_velocity) if t and math.isfinite(t)]
    duration = float(math.ceil(max([20.0, *(1.5 * t + 10 for t in times)])))
    loaded = scenario.load_bytes(yaml.safe_dump(document(case, seed, duration)).encode())
    return loaded, ahead


@dataclass(frozen=True)
class Row:
    """One case and seed: forecast against measured."""

    case: Case
    seed: int
    predicted: tuple[float | None, float | None]  # spacing, angular velocity (s; inf: never)
    measured: tuple[float, float]  # inf: never settled in the run
    unstepped: tuple[float | None, float | None]  # the forecast without a stepped transient
    worst: tuple[float, float]  # issue 7's worst case: t_r + ln(pi / tol) / (h'(0) lambda_2)
    twist: tuple[list[int], list[int]]  # predicted, measured windings
    balances: int
    seconds: float  # the forecast's

    @property
    def twist_agrees(self) -> bool:
        return self.twist[0] == self.twist[1]


def measured(loaded: scenario.LoadedScenario, pose: np.ndarray | None = None,
             ) -> list[tuple[float, float, list[int]]]:
    """Spacing and angular-velocity settling times (inf: never) and the windings of each run
    of a batch (``pose`` ``(B, n, 3)``; None: the scenario's one)."""
    p = loaded.problem
    batch = 1 if pose is None else pose.shape[0]
    collector = Collector(p.n, p.edges.count, batch)
    engine.simulate(p, pose, on_frame=collector.add)
    out = []
    for b in range(batch):
        judged = judge(collector.samples(b), Mission.of(p))
        spacing, angular = judged.settling("spacing"), judged.settling("angular_velocity")
        out.append((math.inf if spacing is None else spacing,
                    math.inf if angular is None else angular,
                    [int(q) for q in judged.windings]))
    return out


def compare(case: Case, seed: int = 1) -> Row:
    """Forecast, simulate and measure one case."""
    loaded, ahead = load(case, seed)
    spacing, angular, windings = measured(loaded)[0]
    plain = forecast(loaded.problem, TOLERANCE, TOLERANCE, stepped=False)
    return Row(case, seed, (ahead.spacing, ahead.angular_velocity), (spacing, angular),
               (plain.spacing, plain.angular_velocity), worst_case(loaded),
               ([int(q) for q in ahead.windings], windings), ahead.balances,
               ahead.seconds["total"])


def worst_case(loaded: scenario.LoadedScenario) -> tuple[float, float]:
    """What analyze predicted before issue 18: the worst initial error pi in the slowest mode,
    from the radius's settling time on."""
    from escortctl.evaluation.predict import algebraic_connectivity
    from escortctl.method import hfunction

    p = loaded.problem
    slope = float(hfunction.derivative(p.gains.h_kind, p.gains.h_gain, np.array(0.0)))
    rate = slope * algebraic_connectivity(p.edges)
    target0 = p.target.position(np.array([0.0]))[0]
    offset = p.initial_pose[:, :2] - target0
    chi0 = float(np.max(np.abs(np.hypot(offset[:, 0], offset[:, 1]) - p.gains.radius)))
    e0 = float(np.hypot(*(target0 - p.initial_estimate)))
    start = max(math.log(chi0 / 0.05) / p.gains.k1, math.log(max(e0, 0.05) / 0.05)
                / p.estimator_gain)
    return (start + math.log(math.pi / TOLERANCE) / rate,
            start + math.log(slope * math.pi / TOLERANCE) / rate)


def ring_starts(n: int, starts: int, seed: int = 3) -> tuple[int, int, int, int]:
    """ring-6's scenario with ``n`` robots from ``starts`` random poses in its 20 m box (one
    batch): (starts, twisted in the runs, agreeing forecasts, agreeing forecasts without the
    stepped transient)."""
    settings = [f"simulation.dt={DT}", "simulation.duration=25", "criteria.after=24",
                "simulation.log_rate=10"]
    if n != 6:
        settings += [f"robots={{count: {n}, seed: 1, box: [-2, 18, -10, 10]}}",
                     "target.links={r1: 1.0}"]
    loaded = scenario.load(RING, settings)
    p = loaded.problem
    rng = np.random.default_rng(seed)
    pose = np.stack([np.column_stack([rng.uniform(-2, 18, n), rng.uniform(-10, 10, n),
                                      rng.uniform(-math.pi, math.pi, n)])
                     for _ in range(starts)])
    runs = measured(loaded, pose)
    agree = plain = twisted = 0
    for b, (_, _, windings) in enumerate(runs):
        start = dataclasses.replace(p, initial_pose=pose[b])
        agree += [int(q) for q in forecast(start, TOLERANCE, TOLERANCE).windings] == windings
        plain += [int(q) for q in forecast(start, TOLERANCE, TOLERANCE,
                                           stepped=False).windings] == windings
        twisted += any(windings)
    return starts, twisted, agree, plain


def _time(value: float | None) -> str:
    if value is None:
        return "-"
    return "never" if value == math.inf else f"{value:.3g}"


def _ratio(predicted: float | None, actual: float) -> str:
    if predicted is None or not math.isfinite(actual) or not math.isfinite(predicted):
        return "-"
    return f"{predicted / actual:.2f}"


def table(rows: list[Row]) -> str:
    """The Markdown table of the family."""
    lines = ["| case | seed | spacing predicted / measured (s) | ratio | angular velocity "
             "predicted / measured (s) | ratio | ratios without the stepped transient | "
             "ratios of issue 7's worst case | twist predicted / run | forecast time |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        (ps, pw), (ms, mw), (us, uw), (ws, ww) = r.predicted, r.measured, r.unstepped, r.worst
        note = " (balance at pi crossed)" if r.balances else ""
        lines.append(
            f"| {r.case.name}{note} | {r.seed} | {_time(ps)} / {_time(ms)} | {_ratio(ps, ms)} | "
            f"{_time(pw)} / {_time(mw)} | {_ratio(pw, mw)} | {_ratio(us, ms)}, "
            f"{_ratio(uw, mw)} | {_ratio(ws, ms)}, {_ratio(ww, mw)} | "
            f"{_winding(r.twist[0])} / {_winding(r.twist[1])} | "
            f"{r.seconds:.2f} s |")
    return "\n".join(lines) + "\n"


def _winding(q: list[int]) -> str:
    if not q:
        return "tree"
    twisted = [x for x in q if x]
    if not twisted:
        return "untwisted"
    return ("q = " + ",".join(f"{x:+d}" for x in twisted) if len(twisted) <= 3
            else f"{len(twisted)} of {len(q)} cycles twisted")


def figure(rows: list[Row], path: Path) -> None:
    """Predicted against measured settling times, log-log, with the tests' bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2))
    for ax, k, title, band in ((axes[0], 0, "spacing (17)", 1.25),
                               (axes[1], 1, "angular velocity (16)", 2.0)):
        for topology, marker in (("path", "o"), ("ring", "s"), ("star", "^"),
                                 ("complete", "D")):
            chosen = [r for r in rows if r.case.topology == topology
                      and r.predicted[k] is not None and math.isfinite(r.measured[k])
                      and math.isfinite(r.predicted[k])]
            ax.scatter([r.measured[k] for r in chosen], [r.predicted[k] for r in chosen],
                       marker=marker, label=topology, alpha=0.8)
            plain = [r for r in chosen if r.unstepped[k] is not None
                     and math.isfinite(r.unstepped[k])]
            ax.scatter([r.measured[k] for r in plain], [r.unstepped[k] for r in plain],
                       marker=marker, facecolors="none", edgecolors="grey", alpha=0.6)
        line = np.geomspace(1, 1000, 10)
        ax.plot(line, line, "k-", lw=0.8)
        ax.fill_between(line, line / band, line * band, color="green", alpha=0.12,
                        label=f"within {'25 %' if band < 2 else 'a factor 2'}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(1, 1000)
        ax.set_ylim(1, 1000)
        ax.set_xlabel("measured settling time (s)")
        ax.set_ylabel("predicted (s); grey: transient not stepped")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="random starts per case")
    parser.add_argument("--starts", type=int, default=200, help="random ring starts")
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "runs" / "analyze-family")
    parser.add_argument("--figure", type=Path, help="also copy the figure here")
    args = parser.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in FAMILY:
        for seed in range(1, args.seeds + 1):
            started = time.perf_counter()
            rows.append(compare(case, seed))
            print(f"{case.name} seed {seed}: {time.perf_counter() - started:.1f} s", flush=True)
    text = table(rows)
    spacing = [r.predicted[0] / r.measured[0] for r in rows if r.predicted[0]
               and math.isfinite(r.predicted[0]) and math.isfinite(r.measured[0])]
    angular = [r.predicted[1] / r.measured[1] for r in rows if r.predicted[1]
               and math.isfinite(r.predicted[1]) and math.isfinite(r.measured[1])]
    text += (f"\nSpacing ratios {min(spacing):.2f}-{max(spacing):.2f} over {len(spacing)} runs "
             f"({sum(abs(x - 1) <= 0.25 for x in spacing)} within 25 %); angular velocity "
             f"{min(angular):.2f}-{max(angular):.2f} over {len(angular)} "
             f"({sum(0.5 <= x <= 2 for x in angular)} within a factor 2); twist agrees in "
             f"{sum(r.twist_agrees for r in rows)} of {len(rows)}.\n\n")
    text += ("| ring | random starts | twisted in the run | forecast agrees | without the "
             "stepped transient |\n|---|---|---|---|---|\n")
    for n in (6, 12):
        starts, twisted, agree, plain = ring_starts(n, args.starts)
        text += (f"| {n} robots | {starts} | {twisted} | {agree} ({100 * agree / starts:.0f} %)"
                 f" | {plain} ({100 * plain / starts:.0f} %) |\n")
    (args.output / "analyze-family.md").write_text(text)
    print(text)
    path = args.output / "analyze-family.png"
    figure(rows, path)
    print(path)
    if args.figure:
        shutil.copyfile(path, args.figure)


if __name__ == "__main__":
    main()
