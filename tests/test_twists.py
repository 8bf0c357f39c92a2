"""Twisted states (issue 7): the cycle space of the graph, winding numbers of the edge errors,
and the runs that end in a twisted equilibrium of the wrapped law (docs/twisted-states.md)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from escortctl.evaluation import measures as evaluation
from escortctl.evaluation.samples import Samples
from escortctl.method import graph
from escortctl.sweep import spec as sweep
from tests.conftest import ROOT

from .commandline import cli

RING = ROOT / "scenarios" / "examples" / "ring-6.yaml"


@st.composite
def graphs(draw: st.DrawFn) -> graph.EdgeList:
    n = draw(st.integers(2, 9))
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=len(pairs)))
    flipped = draw(st.lists(st.booleans(), min_size=len(chosen), max_size=len(chosen)))
    i = np.array([b if f else a for (a, b), f in zip(chosen, flipped, strict=True)], dtype=int)
    j = np.array([a if f else b for (a, b), f in zip(chosen, flipped, strict=True)], dtype=int)
    return graph.EdgeList(n, i, j, np.ones(len(chosen)))


@given(graphs())
def test_fundamental_cycles_are_a_basis_of_the_cycle_space(edges):
    basis = graph.cycles(edges)
    components = len(set(graph.components(edges).tolist()))
    assert basis.count == edges.count - edges.n + components
    vectors = basis.sums(np.eye(edges.count)).T  # (cycles, m): c_e in {-1, 0, 1}
    incidence = np.zeros((edges.n, edges.count))
    incidence[edges.i, np.arange(edges.count)] = 1
    incidence[edges.j, np.arange(edges.count)] = -1
    assert set(np.unique(vectors)) <= {-1.0, 0.0, 1.0}
    np.testing.assert_array_equal(incidence @ vectors.T, 0)  # closed: B c = 0
    if basis.count:
        assert np.linalg.matrix_rank(vectors) == basis.count  # independent
    for k in range(basis.count):
        nodes, around = basis.nodes_of(k), basis.edges_of(k)
        assert len(nodes) == len(around) == len(set(nodes)) >= 3
        assert set(np.flatnonzero(vectors[k]).tolist()) == set(around.tolist())
        steps = {frozenset((a, b)) for a, b in zip(nodes, [*nodes[1:], nodes[0]], strict=True)}
        assert steps == {frozenset((int(edges.i[e]), int(edges.j[e]))) for e in around}
    assert np.flatnonzero(basis.tree).size == edges.n - components


def _measures(bearings: np.ndarray, edges: graph.EdgeList, delta: np.ndarray,
              edge_active: np.ndarray | None = None, active: np.ndarray | None = None,
              ) -> evaluation.Measures:
    """Measures of robots on the unit circle at ``bearings`` (one sample)."""
    pose = np.stack([np.cos(bearings), np.sin(bearings), np.zeros_like(bearings)], -1)[None]
    samples = Samples(np.zeros(1), pose, pose[..., :2], np.zeros((1, 2)),
                                 active=None if active is None else active[None],
                                 edge_active=None if edge_active is None else edge_active[None])
    return evaluation.measure(samples, 1.0, 1.0, edges.i, edges.j, delta)


def test_winding_numbers_of_twisted_and_untwisted_rings():
    n = 6
    ring = graph.topology_edges("ring", n)
    ids = tuple(f"r{k + 1}" for k in range(n))
    slots = graph.even_slots(n)
    delta = slots[ring.i] - slots[ring.j]
    rng = np.random.default_rng(3)
    for q in (-2, -1, 0, 1, 2):
        # Each edge off by 2 pi q / n, the whole team turned by a random angle, each robot
        # nudged: the winding number is the same.
        bearings = slots * (1 + q) + rng.uniform(-np.pi, np.pi) + rng.normal(0, 0.1, n)
        measures = _measures(bearings, ring, delta)
        assert evaluation.windings(measures, ring.i, ring.j)[1].tolist() == [q]
        found = evaluation.twists(measures, ids, ring.i, ring.j)
        assert [t.winding for t in found] == ([q] if q else [])
        if q:
            assert found[0].cycle == "r1-r2-r3-r4-r5-r6-r1" and f"{q:+d} turn" in str(found[0])
            assert f">= {2 * np.pi * abs(q) / n:.3g} rad" in str(found[0])
    cut = np.ones(n, dtype=bool)
    cut[2] = False
    measures = _measures(slots * 2, ring, delta, cut)
    assert evaluation.windings(measures, ring.i, ring.j)[1].size == 0  # not a cycle any more
    path = graph.topology_edges("path", n)
    assert sweep._twist(evaluation.windings(_measures(slots, path, delta[:-1]), path.i,
                                            path.j)[1]) == ""
    long_ring = graph.topology_edges("ring", 40)
    slots = graph.even_slots(40)
    (twist,) = evaluation.twists(_measures(slots * 2, long_ring, slots[long_ring.i]
                                           - slots[long_ring.j]),
                                 tuple(f"r{k + 1}" for k in range(40)), long_ring.i, long_ring.j)
    assert twist.cycle == "r1-r2-r3-...-r40-r1" and "(40 robots)" in str(twist)


def test_a_cycle_that_survives_a_failure_is_still_measured():
    # Four robots, every pair linked; r1 fails. Every fundamental cycle of the whole graph
    # runs through r1, but the triangle r2-r3-r4 that is left is twisted.
    complete = graph.topology_edges("complete", 4)
    slots = graph.even_slots(4)
    delta = slots[complete.i] - slots[complete.j]
    bearings = slots.copy()
    bearings[1:] = slots[1] + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3]) + (
        slots[1:] - slots[1])  # r2, r3, r4 spread a further 120 degrees apart
    alive = np.array([False, True, True, True])
    edges_on = alive[complete.i] & alive[complete.j]
    measures = _measures(bearings, complete, delta, edges_on, alive)
    basis, q = evaluation.windings(measures, complete.i, complete.j)
    assert basis.count == 1 and abs(q[0]) == 1
    (twist,) = evaluation.twists(measures, ("r1", "r2", "r3", "r4"), complete.i, complete.j)
    assert twist.cycle in ("r2-r3-r4-r2", "r2-r4-r3-r2")


def _twisted_start() -> list[str]:
    """Ring-6's robots on the circle around the target with every edge a further 60 degrees
    apart (winding +1: r1 and r4, r2 and r5, r3 and r6 share a bearing), slightly nudged."""
    out = []
    for k in range(6):
        phi = -2 * math.pi * 2 * k / 6 + 0.05 * (-1) ** k
        out += ["--set", f"robots.{k}.x={8 + 3 * math.cos(phi):.4f}",
                "--set", f"robots.{k}.y={3 * math.sin(phi):.4f}",
                "--set", f"robots.{k}.theta={phi + math.pi / 2:.4f}"]
    return [*out, "--set", "estimation.initial=[8, 0]", "--set", "simulation.dt=0.002"]


# slow: two real runs of a six-robot ring long enough for the twist to settle.
@pytest.mark.slow
def test_a_twisted_start_stays_twisted_on_the_ring_and_untwists_on_a_path(tmp_path):
    ring = tmp_path / "ring.mcap"
    done = cli("run", str(RING), *_twisted_start(), "--set", "simulation.duration=8",
                "--set", "criteria.after=6", "-o", str(ring), "-q")
    assert "FAIL  spacing" in done.stdout and "TWISTED  cycle r1-r2-r3-r4-r5-r6-r1" in done.stdout
    assert "+1 turn" in done.stdout
    checked = cli("check", str(ring), "--junit", str(tmp_path / "report.xml"))
    assert checked.returncode == 1 and "TWISTED cycle r1-r2-r3-r4-r5-r6-r1" in checked.stdout
    assert ("TWISTED robots on the same point at the end (they collided): r1 = r4; r2 = r5; "
            "r3 = r6") in checked.stdout
    assert "twisted: cycle r1-r2-r3-r4-r5-r6-r1" in (tmp_path / "report.xml").read_text()
    # Every edge ends 60 degrees off: the uniform twist, an equilibrium of (28).
    report = cli("check", str(ring), "--json")
    spacing = [c for c in json.loads(report.stdout)["targets"][0]["criteria"]
               if c["criterion"] == "spacing"]
    assert all(abs(c["final"] - math.pi / 3) < 0.01 for c in spacing)
    # The same start on a spanning tree of the ring (a path): nothing to twist around.
    path = tmp_path / "path.mcap"
    done = cli("run", str(RING), *_twisted_start(), "--set", "graph.topology=path",
                "--set", "simulation.duration=30", "--set", "criteria.after=25",
                "-o", str(path), "-q")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "PASS  spacing" in done.stdout and "TWISTED" not in done.stdout


# slow: a real sweep of ring runs.
@pytest.mark.slow
def test_a_sweep_on_the_ring_records_the_winding(tmp_path):
    (tmp_path / "ring.yaml").write_text(
        f"base: {RING}\ntrials: 12\nseed: 4\nvary:\n  robots: {{random_box: [-2, 18, -10, 10]}}\n"
        "  simulation.dt: {choice: [0.002]}\n  simulation.duration: {choice: [12]}\n"
        "  criteria.after: {choice: [10]}\n")
    done = cli("sweep", str(tmp_path / "ring.yaml"), "-o", str(tmp_path / "out"), "-q")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader((tmp_path / "out" / "results.csv").open()))
    assert len(rows) == 12 and all(r["twist"].lstrip("-").isdigit() for r in rows)
    # A non-zero winding forces some edge error to at least 2 pi |q| / 6 at the end, so the
    # spacing criterion must have failed.
    assert all(r["spacing.passed"] == "false" for r in rows if r["twist"] != "0")
    summary = (tmp_path / "out" / "summary.md").read_text()
    twisted = sum(r["twist"] != "0" for r in rows)
    assert f"Twisted at the end: {twisted} / 12" in summary
    assert (tmp_path / "out" / "twist.png").stat().st_size > 10_000


def test_a_report_names_ten_twisted_cycles_and_counts_the_rest():
    # A complete graph of a large team that has not converged has hundreds of thousands of
    # twisted cycles (1,000 robots after 2 s: 125,975 lines): the text reports name ten.
    from escortctl.evaluation.judged import SHOWN_TWISTS, shown_twists

    lines = [f"cycle {k}" for k in range(25)]
    shown = shown_twists(lines)
    assert shown[:SHOWN_TWISTS] == lines[:SHOWN_TWISTS] and len(shown) == SHOWN_TWISTS + 1
    assert shown[-1] == ("and 15 more twisted cycles (25 in all; `escortctl check --json` lists "
                         "them all)")
    assert shown_twists(lines[:10]) == lines[:10]
    assert shown_twists(lines, 3)[-1].startswith("and 22 more")
