"""How often do ring graphs end in a twisted state? `python experiments/twisted_rings.py`.

For each ring size n it writes a scenario (ring-6 of scenarios/examples with n robots, two of
them sensing the target) and a sweep file of random initial poses in the same 20 m x 20 m box
under runs/twisted-rings/, runs ``escortctl sweep`` on it, and reads the column ``twist`` (the
winding number of the edge errors at the end) back from each results.csv. It then draws the
share of twisted endings against n, with 95 % Wilson intervals, split by |q|, and writes a
Markdown table; ``--figure`` also copies the figure (docs/twisted-states.md shows
docs/img/twisted-rings.png).

Everything comes from escortctl's own commands and files: rerun it and you get the same rows.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from escortctl.sweep import results as sweepreport
from escortctl.sweep import spec as sweeps

ROOT = Path(__file__).resolve().parent.parent
RING = ROOT / "scenarios" / "examples" / "ring-6.yaml"
BOX = [-2, 18, -10, 10]


def scenario(n: int, duration: float) -> dict:
    """ring-6 with ``n`` robots (r1 and the one opposite sense the target)."""
    base = yaml.safe_load(RING.read_text())
    base["name"] = f"ring-{n}"
    base.pop("description", None)
    base["robots"] = {"count": n, "seed": 1, "box": BOX}
    base["target"]["links"] = {"r1": 1.0, f"r{1 + n // 2}": 1.0}
    base["simulation"]["duration"] = duration
    base["criteria"]["after"] = duration - 10
    return base


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,4,5,6,8,10,12")
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--duration", type=float, default=40.0,
                        help="seconds simulated (the 12-robot ring's spacing settles in ~20 s)")
    parser.add_argument("-j", "--jobs", type=int, default=2)
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "runs" / "twisted-rings")
    parser.add_argument("--figure", type=Path, help="also copy the figure here")
    args = parser.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    results = {}
    for n in (int(x) for x in args.sizes.split(",")):
        scenario_file = args.output / f"ring-{n}.yaml"
        scenario_file.write_text(yaml.safe_dump(scenario(n, args.duration), sort_keys=False))
        sweep_file = args.output / f"ring-{n}-sweep.yaml"
        sweep_file.write_text(yaml.safe_dump({
            "base": scenario_file.name, "trials": args.trials, "seed": 1,
            "vary": {"robots": {"random_box": BOX}}}, sort_keys=False))
        folder = args.output / f"ring-{n}"
        print(f"ring-{n}: {args.trials} trials", flush=True)
        subprocess.run([sys.executable, "-m", "escortctl", "sweep", str(sweep_file), "-o",
                        str(folder), "-j", str(args.jobs), "-q", "--keep-logs", "none"]
                       + (["--resume"] if (folder / "results.csv").exists() else []),
                       check=True)
        loaded = sweeps.load(sweep_file)
        rows = sweepreport.ResultsFile(folder / sweepreport.RESULTS,
                                       sweeps.columns(loaded)).read()
        unsettled = sum(r["status"] == "completed" and r["twist"] == "0"
                        and r["spacing.passed"] == "false" for r in rows)
        results[n] = (sweepreport.winding_counts(rows), unsettled)
    table, figure = report(results, args.output)
    print(table)
    print(figure)
    if args.figure:
        shutil.copyfile(figure, args.figure)


def report(results: dict[int, tuple[dict[int, int], int]], folder: Path) -> tuple[str, Path]:
    """The Markdown table (also written to twisted-rings.md) and the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = ["| robots n | trials | twisted | share | 95 % interval | \\|q\\| = 1 | \\|q\\| >= 2 "
             "| untwisted but spacing unmet |", "|---|---|---|---|---|---|---|---|"]
    sizes, shares, lows, highs, ones = [], [], [], [], []
    for n, (counts, unsettled) in results.items():
        total = sum(counts.values())
        if total == 0:
            lines.append(f"| {n} | 0 | - | - | - | - | - | - |")
            continue
        twisted = total - counts.get(0, 0)
        one = counts.get(1, 0) + counts.get(-1, 0)
        low, high = sweepreport.wilson(twisted, total)
        lines.append(f"| {n} | {total} | {twisted} | {100 * twisted / total:.1f} % | "
                     f"{100 * low:.1f} - {100 * high:.1f} % | {one} | {twisted - one} | "
                     f"{unsettled} |")
        sizes.append(n)
        shares.append(100 * twisted / total)
        lows.append(100 * (twisted / total - low))
        highs.append(100 * (high - twisted / total))
        ones.append(100 * one / total)
    table = "\n".join(lines) + "\n"
    (folder / "twisted-rings.md").write_text(table)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.bar(sizes, ones, color="tab:orange", width=0.7, label="|q| = 1")
    ax.bar(sizes, [s - o for s, o in zip(shares, ones, strict=True)], bottom=ones,
           color="tab:red", width=0.7, label="|q| >= 2")
    ax.errorbar(sizes, shares, yerr=[lows, highs], fmt="none", ecolor="k", capsize=4,
                label="twisted, 95 % Wilson interval")
    ax.set_xticks(sizes)
    ax.set_xlabel("robots on the ring, n")
    ax.set_ylabel("trials ending twisted (%)")
    ax.set_ylim(0, 100)
    ax.set_title("ring graphs from random initial poses: twisted endings")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path = folder / "twisted-rings.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return table, path


if __name__ == "__main__":
    main()
