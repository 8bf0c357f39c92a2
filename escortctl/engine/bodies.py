"""The separation a run accumulates, step by step: closest approaches, the smallest gap and its
pair, the gap of each frame's interval, and pairs coming into contact (issue 13).

Both engines measure every step (not only the logged ones) into the same
:class:`~escortctl.engine.contract.Bodies` arrays: the numpy engine through :func:`measure`,
with :mod:`escortctl.method.separation`; the compiled kernel with its twin
(:mod:`escortctl.engine.proximity`). A step counts once its state is known to be finite: a
run that fails at step k has measured steps 0 .. k - 1, like its peaks.

Failed robots (``imperfections.failures``) stop and drop out of the graph, but their bodies
stay where they stopped: they keep counting, and a robot can run into one.

A pair *enters* contact at step k when its gap is < 0 at k and was not at k - 1 (every pair
in contact at step 0 enters then); one that separates and touches again enters again. Each
entry is counted (:attr:`Bodies.contacts`), and the first :data:`LISTED_CONTACTS` of a run
become events; a run with more ends with one event saying how many more there were, so that
a pile-up cannot flood the log.
"""

from __future__ import annotations

import numpy as np

from escortctl.engine.contract import Bodies
from escortctl.method import separation

#: Contact entries per run reported as events, one by one (the rest are counted).
LISTED_CONTACTS = 50


def allocate(radius: np.ndarray, batch: int) -> Bodies:
    """Empty totals for ``batch`` teams of robots with these body radii (m)."""
    n = len(radius)
    return Bodies(np.ascontiguousarray(radius, dtype=float), np.full((batch, n), np.inf),
                  np.full(batch, np.inf), np.full((batch, 2), -1, np.int64),
                  np.full(batch, -1, np.int64), np.full(batch, np.inf),
                  np.full((batch, 2), -1, np.int64), np.full((batch, 2), -1, np.int64),
                  np.zeros((batch, n, 2)), np.zeros(batch, np.int64),
                  np.zeros((LISTED_CONTACTS, 4), np.int64), np.zeros(LISTED_CONTACTS),
                  np.zeros((LISTED_CONTACTS, 2)),
                  np.zeros(1, np.int64), np.array([[4.0, 0.0, 0.0, 0.0]] * batch))


def enter(bodies: Bodies, k: int, b: int, i: int, j: int, gap: float,
          where: np.ndarray) -> None:
    """Count pair (i, j) of member b coming into contact at step k (gap m, the midpoint of
    their centres ``where``), and keep the first."""
    bodies.contacts[b] += 1
    count = int(bodies.entered_count[0])
    if count < LISTED_CONTACTS:
        bodies.entered[count] = (k, b, i, j)
        bodies.entered_gap[count] = gap
        bodies.entered_where[count] = where
    bodies.entered_count[0] = count + 1


def pairs(radius: np.ndarray) -> separation.Pairs | None:
    """The team's pairs for :func:`measure`, built once per run; None for teams measured with
    a k-d tree instead (more than :data:`~escortctl.method.separation.ALL_PAIRS_UP_TO`)."""
    return separation.Pairs.of(radius) if len(radius) <= separation.ALL_PAIRS_UP_TO else None


def measure(bodies: Bodies, k: int, points: np.ndarray,
            team: separation.Pairs | None = None) -> None:
    """Fold step k, robots at ``points`` ``(B, n, 2)``, into ``bodies`` (the numpy engine);
    ``team`` is :func:`pairs` of the run, kept by the caller (small teams: built each call
    without it)."""
    n = points.shape[1]
    if n < 2:
        return
    radius = bodies.radius
    if team is None and n <= separation.ALL_PAIRS_UP_TO:
        team = separation.Pairs.of(radius)
    if team is not None:
        gaps = team.gaps(points)
        nearest_gap = team.nearest_gap(gaps)
        gap, pair = team.closest(gaps)
        bodies_of_size = team.bodies
    else:
        near = separation.nearest(points, radius)
        nearest_gap, gap, pair = near.gap, near.min_gap, near.pair
        bodies_of_size = bool(radius.max(initial=0.0) > 0.0)
    np.minimum(bodies.closest, nearest_gap, out=bodies.closest)
    _fold_smallest(bodies, gap, pair, k, pair)
    if bodies_of_size:
        touching = (team.contacts(gaps) if team is not None
                    else separation.contacts(points, radius))
        if len(touching):
            b, i, j = touching.T
            now = separation.gap(points[b, i], points[b, j], radius[i] + radius[j])
            before = separation.gap(bodies.previous[b, i], bodies.previous[b, j],
                                    radius[i] + radius[j])
            for row in np.flatnonzero((before >= 0) | (k == 0)):
                enter(bodies, k, int(b[row]), int(i[row]), int(j[row]), float(now[row]),
                      0.5 * (points[b[row], i[row]] + points[b[row], j[row]]))
        bodies.previous[...] = points


def measure_steps(bodies: Bodies, first: int, points: np.ndarray,
                  team: separation.Pairs) -> None:
    """Fold steps ``first``, ``first + 1``, ... with robots at ``points`` ``(K, B, n, 2)`` into
    ``bodies``, for a team of points (no body radius, so no contact between the steps to
    report): what K calls of :func:`measure` do, in one pass over all K steps (the numpy
    engine's step costs its number of numpy calls, so measuring a stretch at once saves most
    of the measure's cost).

    Each minimum over the stretch is taken at its first step, as the step-by-step strict
    comparisons keep the first: the same gaps, pairs and steps.
    """
    steps, batch, n = points.shape[:3]
    gaps = team.gaps(points.reshape(steps * batch, n, 2))
    np.minimum(bodies.closest, team.nearest_gap(gaps).reshape(steps, batch, n).min(axis=0),
               out=bodies.closest)
    gap, pair = team.closest(gaps)
    gap, pair = gap.reshape(steps, batch), pair.reshape(steps, batch, 2)
    at = gap.argmin(axis=0)  # (B,): the first step of each member's smallest gap
    members = np.arange(batch)
    gap, last, pair = gap[at, members], pair[-1], pair[at, members]
    _fold_smallest(bodies, gap, pair, first + at, last)


def take_window(bodies: Bodies) -> tuple[np.ndarray, np.ndarray]:
    """The smallest gap since the last frame and its pair, ``(B,)`` and ``(B, 2)``; the next
    frame's interval starts empty."""
    gap, pair = bodies.window.copy(), bodies.window_pair.copy()
    bodies.window[...] = np.inf
    bodies.window_pair[...] = -1
    return gap, pair


def collision_note(ids: tuple[str, ...], radius: np.ndarray, i: int, j: int, gap: float) -> str:
    """The event of pair (i, j) coming into contact with this gap (its batch member is the
    event's own field, :attr:`~escortctl.engine.common.Event.member`)."""
    return (f"warning: collision {ids[i]}-{ids[j]}: gap {gap:.3g} m (centres "
            f"{gap + radius[i] + radius[j]:.3g} m apart, radii {radius[i]:g} + "
            f"{radius[j]:g})")


def unlisted_note(bodies: Bodies) -> str:
    """The closing event of a run with more contact entries than were listed ('' if none)."""
    more = int(bodies.entered_count[0]) - LISTED_CONTACTS
    if more <= 0:
        return ""
    return (f"warning: {more} more collisions after the first {LISTED_CONTACTS} are not "
            f"listed one by one ({more + LISTED_CONTACTS} in all)")


def _fold_smallest(bodies: Bodies, gap: np.ndarray, pair: np.ndarray, step: np.ndarray | int,
                   last: np.ndarray) -> None:
    """Fold each member's smallest gap (B,), its pair (B, 2) and its step into the frame's
    window and the run's minimum, where smaller (ties keep the earlier step); ``last`` is the
    closest pair of the latest step. (copyto with where= is the masked assignment a[m] = b[m],
    without the temporaries.)"""
    closer = gap < bodies.window
    np.copyto(bodies.window, gap, where=closer)
    np.copyto(bodies.window_pair, pair, where=closer[:, None])
    closer = gap < bodies.minimum
    np.copyto(bodies.minimum, gap, where=closer)
    np.copyto(bodies.pair, pair, where=closer[:, None])
    np.copyto(bodies.step, step, where=closer)
    bodies.last_pair[...] = last
