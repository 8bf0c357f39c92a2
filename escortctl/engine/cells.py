r"""The cell index of the compiled engine's separation measure (:mod:`~escortctl.engine.proximity`).

Cells in polar coordinates about the target, which the formation circles: bands of width h in
the distance rho from it, and in each band as many cells as it has robots, evenly over the
band's range of a pseudo-angle (:func:`pseudo_angle`: monotone in the bearing, and changing
no faster than it). :func:`index` sorts the robots by cell (a counting sort, O(n)), with
copies of their positions in that order, so a search reads memory in sequence.

**A query never misses a robot.** A disc of radius R about a point at distance rho_i from the
centre lies in the bands rho_i - R .. rho_i + R and, seen from the centre, within a bearing
of asin(R / rho_i) <= (pi / 2) R / rho_i of the point, so within that pseudo-angle too (the
disc contains the centre, or the bearing reaches pi, when R >= rho_i: then whole bands).
:func:`query` returns the cells of that region as a few runs [a, z) of the sorted robots: a
superset of the disc. A band and a cell are computed by the same monotone expressions for
the robots and for the bounds of a query, so rounding cannot put a robot outside its query;
the bearing bound carries a slack of :data:`SLACK`.

Cells follow the robots' density: a ring of 100,000 robots 2 mm apart and a scattered team
are both a few robots per cell, where a square grid over their bounding box would need
billions of cells. The bands are as wide as the searches' typical reach h, or, up to
:data:`WIDEST` h, :data:`WIDER` times the side of a square cell of one robot where that is
wider: a query then visits fewer bands. The width changes which cells a query visits, never
what it finds.
"""

from __future__ import annotations

import math

import numpy as np

from escortctl.engine.jit import njit

#: Runs of sorted robots a query returns (beyond, the last runs are merged: a superset).
RUNS = 8
#: Bands of the index are about this many times as wide as the side of a square cell that
#: holds one robot, when the bands of the queries' reach h would be narrower than that
#: (:func:`index`): a band a query visits costs it several times what a robot in it does,
#: so a query should cross about one. (The benchmark's 100,000-robot ring at t = 2 s: with
#: bands of h, cells of 1 by 7 mm, the direct search took 16.1 ms a step on two cores; with
#: bands 6 to 8 times as wide, 8.2-8.6 ms; about this rule's, 9.4: bench/RESULTS.md.)
WIDER = 3.0
#: ... and at most this many times h: the estimate takes a band's robots as spread evenly
#: over its bearings, and robots in a few clumps (a line, clusters) make it far too long.
WIDEST = 8.0
#: Relative and absolute slack against rounding in bounds and thresholds (m): far above the
#: few units in the last place of the expressions involved.
SLACK = 1e-12
PI = math.pi


@njit(cache=True, inline="always", error_model="numpy")
def pseudo_angle(dx: float, dy: float) -> float:
    """A pseudo-angle in [0, 4) of the direction (dx, dy), increasing with atan2(dy, dx) from
    0 at +x; its derivative by the bearing is 1 / (|cos| + |sin|)^2 <= 1."""
    s = abs(dx) + abs(dy)
    if s == 0.0:
        return 0.0
    if dy >= 0.0:
        return 1.0 - dx / s
    return 3.0 + dx / s


@njit(cache=True, inline="always", error_model="numpy")
def sector(p: float, low: float, scale: float, cells: int) -> int:
    """The cell of pseudo-angle p in a band of ``cells`` cells from ``low`` on, ``scale``
    cells per unit: monotone in p, and the same expression for the robots and the queries,
    so a query never misses a robot. (Clamped before the conversion: a float beyond int64
    converts to anything in compiled code, and a band of robots at one angle has a huge
    scale.)"""
    return int(max(0.0, min((p - low) * scale, cells - 1.0)))


@njit(cache=True, inline="always")
def _gap(g: int) -> int:
    """The g-th gap of :func:`sort_few`: Ciura's 1, 4, 10, 23, 57, 132, 301, 701, then about
    x2.25 each."""
    if g < 8:
        return (1, 4, 10, 23, 57, 132, 301, 701)[g]
    return int(701.0 * 2.25 ** (g - 7))


@njit(cache=True, error_model="numpy")
def sort_few(values: np.ndarray) -> np.ndarray:
    """A sorted copy of ``values``, NaN last, as ``np.sort`` gives it (equal values, -0.0 and
    0.0 among them, in no promised order): a Shell sort, insertion sorts over :func:`_gap`'s,
    quick for the up to 127 entries of :func:`sample` and a robot's few contacts, and about
    n^(4/3) for a robot touching hundreds. (``np.sort`` and ``np.unique`` each cost the
    kernel's first compile about 2 s.)"""
    out = values.copy()
    top = 0
    while _gap(top + 1) < out.size:
        top += 1
    for g in range(top, -1, -1):  # down to gap 1: an insertion sort of what is almost sorted
        gap = _gap(g)
        for a in range(gap, out.size):
            item, z = out[a], a
            while z >= gap and (out[z - gap] > item
                                or (out[z - gap] != out[z - gap] and item == item)):
                out[z] = out[z - gap]
                z -= gap
            out[z] = item
    return out


@njit(cache=True, error_model="numpy")
def sample(values: np.ndarray, fraction: float) -> float:
    """The ``fraction`` quantile of 64 to 127 evenly spaced entries of ``values`` (all of
    them when there are fewer)."""
    # (A contiguous copy: a strided view would be a third specialisation of sort_few to
    # compile, about 1 s.)
    picked = sort_few(np.ascontiguousarray(values[::max(1, values.size // 64)]))
    return picked[min(picked.size - 1, int(fraction * picked.size))]


@njit(cache=True, inline="always", error_model="numpy")
def band(r: float, rho_min: float, per_band: float, bands: int) -> int:
    """The band of a robot at distance r from the centre (bands of 1 / ``per_band`` from
    ``rho_min`` on): one expression wherever a robot is banded, so that they all agree."""
    return min(int((r - rho_min) * per_band), bands - 1)


@njit(cache=True, inline="always", error_model="numpy")
def _bands(n: int, h: float, rho: np.ndarray, angle: np.ndarray, rho_min: float,
           span: float, every: int, base: np.ndarray, low: np.ndarray,
           scale: np.ndarray) -> int:
    """Sort every ``every``-th robot into bands of width h: each band's count into
    ``base[j + 1]``, its smallest pseudo-angle into ``low`` and its largest into ``scale``;
    return how many bands."""
    per_band = 1.0 / h
    bands = min(int(span * per_band) + 1, n + 1)
    base[:bands + 2] = 0
    low[:bands] = np.inf
    scale[:bands] = -np.inf  # the largest pseudo-angle, until it becomes the scale
    for i in range(0, n, every):
        j = band(rho[i], rho_min, per_band, bands)
        base[j + 1] += 1
        low[j] = min(low[j], angle[i])
        scale[j] = max(scale[j], angle[i])
    return bands


@njit(cache=True, error_model="numpy")
def _cell_length(n: int, h: float, rho: np.ndarray, angle: np.ndarray, rho_min: float,
                 span: float, base: np.ndarray, low: np.ndarray, scale: np.ndarray) -> float:
    """About the median, over the robots, of the length of a cell of the robot's band, for
    bands of width h with as many cells as robots: the band's arc over its pseudo-angles (a
    quarter turn per unit, on average) at its middle, over its count. From every
    ``n // 4096``-th robot (counted as that many), so that it costs a small part of a pass
    over the robots; ``base``, ``low`` and ``scale`` are scratch."""
    every = max(1, n // 4096)
    bands = _bands(n, h, rho, angle, rho_min, span, every, base, low, scale)
    lengths = np.empty(min(127, (n + every - 1) // every))
    step = max(1, ((n + every - 1) // every) // lengths.size) * every
    for t in range(lengths.size):
        j = band(rho[t * step], rho_min, 1.0 / h, bands)
        arc = (rho_min + (j + 0.5) * h) * (scale[j] - low[j]) * (0.5 * PI)
        lengths[t] = arc / (base[j + 1] * every)
    return sort_few(lengths)[lengths.size // 2]


@njit(cache=True, error_model="numpy")
def index(b: int, n: int, h: float, pose: np.ndarray, extra: np.ndarray,
          search: tuple) -> None:
    """Sort member b's robots into cells by their ``rho`` and ``angle`` (a counting sort), in
    bands of h, the queries' typical reach, or of :data:`WIDER` times the side of a square
    cell of one robot where that is wider (at most :data:`WIDEST` h), with copies of their
    positions and ``extra`` in that order, and for each band the first band from it on that
    holds a robot (``band_next``): :func:`sort` of the index's arrays."""
    sort(b, n, h, pose, extra, rows(search))


@njit(cache=True, inline="always")
def rows(search: tuple) -> tuple:
    """The arrays of a :class:`~escortctl.engine.proximity.Search` that :func:`sort` fills, as
    a plain tuple (numba's parallel loops cannot take the named one: see
    :mod:`escortctl.engine.passes`)."""
    return (search.rho, search.angle, search.cell, search.band_base, search.band_low,
            search.band_scale, search.start, search.order, search.sorted, search.band_next,
            search.frame, search.bands)


@njit(cache=True, error_model="numpy")
def sort(b: int, n: int, h: float, pose: np.ndarray, extra: np.ndarray, arrays: tuple) -> None:
    """:func:`index`, of the arrays :func:`rows` gives."""
    (all_rho, all_angle, cell, all_base, all_low, all_scale, all_start, all_order, all_sorted,
     all_next, frame, all_bands) = arrays
    rho, angle = all_rho[b], all_angle[b]
    base, low, scale = all_base[b], all_low[b], all_scale[b]
    start, order, ordered = all_start[b], all_order[b], all_sorted[b]
    rho_min = rho.min()
    span = rho.max() - rho_min
    h = max(h, span / n, 1e-300)  # at most n + 1 bands
    if span > 1.5 * h:  # several bands: cells longer than about h / WIDER^2 call for wider
        # ones; at most WIDEST h, as the cells' length is overestimated where robots clump
        side = math.sqrt(h * _cell_length(n, h, rho, angle, rho_min, span, base, low, scale))
        h = max(h, min(WIDER * side, WIDEST * h))
    bands = _bands(n, h, rho, angle, rho_min, span, 1, base, low, scale)
    per_band = 1.0 / h
    total = 0
    for j in range(bands):  # counts to offsets: as many cells as robots
        cells = max(1, base[j + 1])
        base[j] = total
        total += cells
        scale[j] = cells / (scale[j] - low[j]) if scale[j] > low[j] else 0.0
        low[j] = min(low[j], 4.0)  # an empty band: sector 0, not int(nan) (-inf times 0)
    base[bands] = total
    start[:total + 1] = 0
    for i in range(n):
        j = band(rho[i], rho_min, per_band, bands)
        c = base[j] + sector(angle[i], low[j], scale[j], base[j + 1] - base[j])
        cell[i] = c
        start[c + 1] += 1
    for c in range(total):
        start[c + 1] += start[c]
    for i in range(n):
        s = start[cell[i]]
        start[cell[i]] = s + 1
        order[s] = i
        ordered[s, 0], ordered[s, 1], ordered[s, 2] = pose[b, i, 0], pose[b, i, 1], extra[i]
    for c in range(total, 0, -1):
        start[c] = start[c - 1]
    start[0] = 0
    following = all_next[b]  # so that a wide search skips the empty bands at once
    following[bands] = bands
    for j in range(bands - 1, -1, -1):
        following[j] = j if start[base[j]] < start[base[j + 1]] else following[j + 1]
    frame[b, 2] = rho_min
    frame[b, 3] = per_band
    all_bands[b] = bands


@njit(cache=True, inline="always")
def _add(runs: np.ndarray, count: int, a: int, z: int) -> int:
    """Append the run [a, z) (ascending) to ``runs``, merging it into the last when they touch
    or when all :data:`RUNS` are taken (their hull: a superset)."""
    if z <= a:
        return count
    if count > 0 and (a <= runs[count - 1, 1] or count == RUNS):
        runs[count - 1, 1] = max(runs[count - 1, 1], z)
        return count
    runs[count, 0] = a
    runs[count, 1] = z
    return count + 1


@njit(cache=True, inline="always", error_model="numpy")
def span(rho_i: float, p: float, reach: float, geometry: np.ndarray,
          bands: int) -> tuple[int, int, bool, float, float, float, float]:
    """The bands a disc of radius ``reach`` about the point at (``rho_i``, ``p``) crosses,
    whether it covers them whole, and its bearing interval in at most two pieces
    [u0, v0], [u1, v1] of [0, 4), ascending (the second empty when v1 < u1)."""
    rho_min, per_band = geometry[2], geometry[3]
    # Clamped before the conversion, as in sector: robots all at one distance from the
    # centre leave bands of 1e-300 (no query of theirs spans several), and a reach times
    # 1e300 is beyond int64. (A first band past the last: that band, a superset.)
    top = bands - 1.0
    first = int(min((rho_i - reach - rho_min) * per_band, top)) if rho_i - reach > rho_min else 0
    last = int(min((rho_i + reach - rho_min) * per_band, top))
    whole = reach >= rho_i
    w = 4.0
    if not whole:
        w = 0.5 * PI * reach / rho_i * (1.0 + SLACK) + SLACK  # >= asin(reach / rho_i)
        whole = w >= 2.0
    u0, v0, u1, v1 = p - w, p + w, 1.0, 0.0
    if u0 < 0.0:
        u0, v0, u1, v1 = 0.0, p + w, p - w + 4.0, 4.0
    elif v0 >= 4.0:
        u0, v0, u1, v1 = 0.0, p + w - 4.0, p - w, 4.0
    return first, last, whole, u0, v0, u1, v1


@njit(cache=True, inline="always", error_model="numpy")
def query(rho_i: float, p: float, reach: float, geometry: np.ndarray, bands: int,
           base: np.ndarray, low: np.ndarray, scale: np.ndarray, start: np.ndarray,
           runs: np.ndarray) -> int:
    """Write into ``runs`` the cells of one member's index (``geometry`` its ``frame`` row,
    ``base`` .. ``start`` its rows) that may hold a robot within ``reach`` of the point at
    distance ``rho_i`` and pseudo-angle ``p`` from the centre; return how many runs."""
    first, last, whole, u0, v0, u1, v1 = span(rho_i, p, reach, geometry, bands)
    count = 0
    for j in range(first, last + 1):
        cells = base[j + 1] - base[j]
        if whole:
            count = _add(runs, count, start[base[j]], start[base[j] + cells])
            continue
        for u, v in ((u0, v0), (u1, v1)):
            if v >= u:
                s0 = sector(u, low[j], scale[j], cells)
                s1 = sector(v, low[j], scale[j], cells)
                count = _add(runs, count, start[base[j] + s0], start[base[j] + s1 + 1])
    return count


@njit(cache=True, error_model="numpy")
def query_once(rho_i: float, p: float, reach: float, geometry: np.ndarray, bands: int,
               base: np.ndarray, low: np.ndarray, scale: np.ndarray, start: np.ndarray,
               runs: np.ndarray) -> int:
    """:func:`query` as a call, for its rare callers (a run's first step, a contact): inlined
    into each, it cost the first compile about 2 s more for no speed that counts."""
    return query(rho_i, p, reach, geometry, bands, base, low, scale, start, runs)
