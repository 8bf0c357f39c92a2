"""The compiled engine's driver: :mod:`escortctl.engine.kernel` a stretch of steps at a time.

Python runs the kernel up to the next failure, progress report or block of target samples.
Everything else happens between stretches, in the same order as in the numpy engine: failures
before their step, saturation events before the frame of their step, frames in order. When the
kernel stops early on a non-finite state, :func:`_diagnose` evaluates that step with the numpy
blocks, so the reason names the same robot and quantity as the numpy engine would.

This module imports the kernel (and so numba) only when a run or a check needs it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from escortctl.engine import bodies, disturbances
from escortctl.engine.common import (
    BLOCK,
    Frame,
    NonFiniteError,
    Result,
    Run,
    TargetError,
    Topology,
    check_finite,
    differentiator_step,
)
from escortctl.engine.contract import (
    Frames,
    KernelParams,
    Network,
    State,
    TargetBlock,
    Totals,
    Wiring,
)
from escortctl.method import bearings, controller, estimator, hfunction
from escortctl.problem import Problem

#: Teams of at least this many robots run the kernel's loops on every core.
PARALLEL_FROM = 512
#: The kernel's two variants, by name: its loops on one core, and spread over every core.
ONE_CORE, EVERY_CORE = "one-core", "every-core"
VARIANTS = (ONE_CORE, EVERY_CORE)
#: The fewest steps the compiled engine runs between two returns to Python (unless a failure,
#: a block of target samples or the end comes first).
STRETCH = 500


def declines(problem: Problem) -> str:
    """Why the kernel does not cover ``problem`` ('' when it does), whatever is installed:
    the part of :func:`unavailable` that needs neither numba nor the kernel."""
    imp = problem.imperfections
    if (imp.target_noise and not imp.lossy_links
            and problem.n * int(np.count_nonzero(problem.links)) > disturbances.MOST_RESPONSES):
        return ("noisy target measurements by this many linked robots need the numpy engine "
                "(a solve of (5) per step)")
    if imp.failures:
        topology = Topology(problem)
        for robot, _ in imp.failures:
            topology.cut(robot)
            if topology.unlinked:
                return ("after a failure part of the team has no link to the target; "
                        "that needs the numpy engine")
    return ""


def unavailable(problem: Problem) -> str:
    """Why the kernel cannot run ``problem`` here ('' when it can): cheap, as
    :func:`escortctl.engine.simulate` asks it on every call with this engine."""
    gap = declines(problem)
    if gap:
        return gap
    from escortctl.engine import jit, kernel, plain, twins

    if not kernel.NUMBA and not jit.PLAIN:
        return jit.UNAVAILABLE
    if jit.PLAIN and not plain.suits(problem):
        # (a guard: only a process of one run asks for the plain kernel, for a small team)
        return ("its kernel runs as plain Python in this process (a first run, before it is "
                "compiled here), slower than the numpy engine for this team")
    if hfunction.REGISTRY[problem.gains.h_kind].code not in twins.H_CODES:
        return f"h kind {problem.gains.h_kind!r} has no compiled twin; it needs the numpy engine"
    return ""


def kernel_params(problem: Problem) -> KernelParams:
    """The kernel's :class:`~escortctl.engine.contract.KernelParams` of ``problem``."""
    from escortctl.engine import passes

    gains, imp = problem.gains, problem.imperfections
    return KernelParams(
        steps=problem.steps, dt=problem.dt, log_every=problem.log_every,
        radius=float(gains.radius), angular_velocity=float(gains.angular_velocity),
        k1=float(gains.k1), k2=float(gains.k2), k3=float(gains.k3),
        h_code=hfunction.REGISTRY[gains.h_kind].code, h_gain=float(gains.h_gain),
        estimator_gain=float(problem.estimator_gain),
        # As in Estimator.advance, so both engines use the very same number.
        decay=float(np.exp(-problem.estimator_gain * problem.dt)),
        velocity_method=passes.METHODS[problem.velocity_method],
        td_form=passes.TD_FORMS[problem.differentiator_form],
        td_speed=float(problem.differentiator_speed),
        limited=bool(np.isfinite(imp.v_max) or np.isfinite(imp.w_max)),
        v_max=float(imp.v_max), w_max=float(imp.w_max), lossy=imp.lossy_links,
        continuous=gains.bearings == "continuous")


def _wiring(topology: Topology, bearing_slots: np.ndarray) -> Wiring:
    """The kernel's :class:`~escortctl.engine.contract.Wiring` of the graph in force, with
    the continuous bearings' slots (``(0, n)`` for wrapped ones)."""
    shape = topology.formation
    d = shape.incidence
    return Wiring(shape.i.astype(np.int64), shape.j.astype(np.int64),
                  shape.delta.astype(float), d.row_start.astype(np.int64),
                  d.column.astype(np.int64), d.value.astype(float), topology.active.copy(),
                  estimator.ones_response(~topology.active),
                  np.ascontiguousarray(bearing_slots, dtype=float))


def every_core(n: int, chosen: str | None = None) -> bool:
    """Whether a team of n robots runs on the kernel's every-core variant (:func:`variant`):
    the ``chosen`` one of :data:`VARIANTS`, else by the team's size (from
    :data:`PARALLEL_FROM` robots); decided without importing the kernel."""
    if chosen is not None:
        return check_variant(chosen) == EVERY_CORE
    return n >= PARALLEL_FROM


def check_variant(chosen: str) -> str:
    """``chosen`` if it names one of :data:`VARIANTS`, else a ValueError saying which do."""
    if chosen not in VARIANTS:
        raise ValueError(f"unknown variant {chosen!r}; choose one of {', '.join(VARIANTS)}")
    return chosen


def variant(n: int, chosen: str | None = None) -> Any:
    """The kernel variant that runs a team of n robots: the ``chosen`` one, else by the
    team's size (:func:`every_core`; see :func:`drive`)."""
    from escortctl.engine import kernel

    return kernel.chunk_parallel if every_core(n, chosen) else kernel.chunk_serial


def variant_name(n: int, chosen: str | None = None) -> str:
    """The name, in :data:`VARIANTS`, of the variant :func:`variant` gives."""
    return EVERY_CORE if every_core(n, chosen) else ONE_CORE


def needs_compiling(problem: Problem, chosen: str | None = None) -> bool:
    """Whether running ``problem`` (on the ``chosen`` variant, else the one its team's size
    picks) compiles the kernel first (nothing in the cache yet: a first run on this machine,
    or after an upgrade), so that the user can be told why the first run takes long
    (:func:`cache_folder` says where it will be kept)."""
    from escortctl.engine import jit

    chunk = variant(problem.n, chosen)
    if jit.PLAIN or chunk.signatures:  # plain Python, or compiled in this process already
        return False

    index = jit.index_path(chunk)
    return not index or not Path(index).exists()


def stand_in(problem: Problem) -> str | None:
    """The variant that can run ``problem`` at once while the every-core one, which its team
    needs, is not compiled on this machine yet: the one-core variant, when that is (a user
    who ran small teams first, then a large one); None otherwise. Both variants give the
    same run to the bit (the same expressions in the same order; their reductions are
    minima, maxima and counts), so standing in changes how long the run takes, never its
    results or its log (``tests/test_kernel.py`` compares them).

    Not the other way round: the every-core variant's threads meet twice a step, and beside
    the compile of the one-core variant on the other core case 4 took 11.4 s on it (0.15 s
    idle; 2.1 s on numpy), as a thread that meets the other waits for the compile's time
    slice to end."""
    if not every_core(problem.n) or not needs_compiling(problem):
        return None
    return None if needs_compiling(problem, ONE_CORE) else ONE_CORE


#: The names of the kernel's two variants' cached functions (:mod:`escortctl.engine.kernel`):
#: numba names a function's index file ``kernel.<name>-<line>.py<version>.nbi``, and saves
#: it once the variant is compiled, after the functions it calls.
ENTRY_NAMES = {ONE_CORE: "chunk_serial", EVERY_CORE: "_chunk"}


def not_compiled_yet(problem: Problem) -> bool:
    """Whether the kernel's variant for ``problem`` is surely not compiled on this machine
    for this version of escortctl, for a problem it covers: numba is installed, and the
    engine's cache folder (:func:`escortctl.engine.digest.cache_directory`) holds no index
    of that variant (:data:`ENTRY_NAMES`). True on a first run after an install or an
    upgrade, and on the runs made while the first compile goes on in the background, which
    saves the functions the variant calls first (for a team of :data:`PARALLEL_FROM` robots
    or more, neither variant's index: the one-core one stands in for the other). Until
    2026-12-18 any index in the folder counted, so a user's second and later runs in that
    minute took the numpy engine, 5.8-7.1 s of case 4 beside the compile on the AMD machine,
    instead of the plain kernel's 3.3-3.6 s.

    Found without importing numba (0.3 s, which a run that does not use the compiled kernel
    would pay for nothing). False means only "perhaps compiled": :func:`needs_compiling`
    then asks numba.
    """
    import importlib.util

    from escortctl.engine import digest

    if declines(problem) or hfunction.REGISTRY[problem.gains.h_kind].code is None:
        return False
    folder = digest.cache_directory()
    if folder is None or importlib.util.find_spec("numba") is None or jit_disabled():
        return False
    # A large team whose every-core variant is not compiled runs on the one-core one, when
    # that is (run._stand_in): then it is not "surely not compiled" either.
    names = {ENTRY_NAMES[variant_name(problem.n)], ENTRY_NAMES[ONE_CORE]}
    # (this copy of escortctl's own subfolder: another install's entries are not its own)
    own = folder / digest.numba_folder(os.path.dirname(__file__))
    return not any(any(own.glob(f"kernel.{entry}-*.nbi")) for entry in names)


def jit_disabled() -> bool:
    """Whether numba's compiler is off in this process's environment (``NUMBA_DISABLE_JIT``
    set to a non-zero integer, as numba reads it): then numba is treated as absent
    (:data:`escortctl.engine.jit.UNAVAILABLE`), and a first run does not stand the plain
    kernel in for a compile that cannot happen, nor start one in the background."""
    try:
        return int(os.environ.get("NUMBA_DISABLE_JIT", "0") or "0") != 0
    except ValueError:
        return False


def cache_folder(problem: Problem) -> str:
    """Where the compiled kernel is kept between runs."""
    cache = getattr(variant(problem.n), "_cache", None)
    return str(getattr(cache, "_cache_path", "") or "")


def drive(run: Run, on_frame: Callable[[Frame], None] | None,
          on_progress: Callable[[int], None] | None) -> Result:
    """Step ``run`` to its end with the kernel (see the module docstring)."""

    problem, topology, samples = run.problem, run.topology, run.samples
    pose, estimate = run.pose, run.estimate
    batch, n = pose.shape[:2]
    imp = problem.imperfections
    dt, steps, log_every = problem.dt, problem.steps, problem.log_every
    first_saturation = np.full((batch, n), -1, dtype=np.int64)
    saturation_v, saturation_w = np.zeros((batch, n)), np.zeros((batch, n))
    noisy_pose = bool(imp.position_noise or imp.heading_noise)
    noise_scale = np.array([imp.position_noise, imp.position_noise, imp.heading_noise])
    noisy_target, lossy = bool(imp.target_noise), imp.lossy_links
    # Noisy measurements with ideal links: the anchors of (5) solved (disturbances.response);
    # over lossy links each robot uses its own measurement, row by row (Network).
    anchored = noisy_target and not lossy
    linked, matrix = disturbances.response(topology) if anchored else (None, None)
    no_anchor = np.zeros((0, batch, n, 2))
    # control.bearings: continuous: the lifted bearings by step modulo 3 (contract.State),
    # step -1's those of the start, and their slots, as the numpy engine starts them.
    continuous = problem.gains.bearings == "continuous"
    slots, lifted = np.zeros((0, n)), np.zeros((0, batch, n))
    if continuous:
        lifted = np.zeros((3, batch, n))
        lifted[2] = controller.bearing(pose, estimate)
        slots = topology.slots(lifted[2])
    network = disturbances.network(run, ideal=not lossy, slots=slots if continuous else None)
    # Progress is reported between stretches, and each return to Python has a cost, so a
    # stretch is at least STRETCH steps.
    report_every = max(STRETCH, steps // 200)
    # The loops run in parallel over robots, so large teams use every core; a batch of small
    # teams runs on one (a sweep spreads batches over processes instead).
    chunk = variant(n, run.variant)
    from escortctl.engine import jit, kernel

    # The every-core variant's slices; None for the one-core variant, which numba prunes the
    # every-core code by (and asking numba starts its threading layer, 4 ms, which a one-core
    # run never uses).
    cores = np.int64(jit.threads()) if chunk is kernel.chunk_parallel else None
    settings = kernel_params(problem)
    wires = _wiring(topology, slots)
    totals = Totals(run.peak_speed, run.peak_turn, run.saturated_steps, first_saturation,
                           saturation_v, saturation_w)
    if not jit.PLAIN and not chunk.signatures:  # compile (or load) before the clock starts
        started = time.perf_counter()
        samples.at(0)
        try:  # (each cached function compiles or loads holding its lock: escortctl.engine.jit)
            chunk(0, 0, State(pose, estimate, run.td_position, run.td_rate,
                              np.zeros((0, batch, n, 3)), no_anchor, lifted),
                  TargetBlock(samples.position, samples.velocity, samples.acceleration,
                              samples.start),
                  wires, settings, totals, _frames(0, batch, n), run.bodies, network, cores)
        except KeyboardInterrupt:  # Ctrl-C while it compiles: a run of no steps, its log valid
            run.compile_time = time.perf_counter() - started
            return run.interrupted(0)
        run.compile_time = time.perf_counter() - started
    k = done = 0
    try:
        while k <= steps:
            if run.fail_due(k):
                if lossy:
                    network = disturbances.in_force(network, topology)
                if continuous:  # new slots from the bearings last lifted, as numpy's
                    fresh = topology.slots(lifted[(k - 1) % 3], slots)
                    if lossy:
                        disturbances.shift_bearings(network, fresh - slots)
                    slots = fresh
                wires = _wiring(topology, slots)
                if anchored:
                    linked, matrix = disturbances.response(topology)
            samples.at(k)
            next_report = -(-k // report_every) * report_every
            end = min(steps + 1, samples.start + BLOCK, max(next_report, k) + 1,
                      run.failures[0][1] if run.failures else steps + 1,
                      samples.stop if samples.stop is not None else steps + 1)
            end = disturbances.stretch_end(run, k, end)  # (its draws in memory at once)
            frame_steps = [s for s in range(k, end) if s % log_every == 0 or s == steps]
            f = len(frame_steps)
            frames = _frames(f, batch, n)
            noise, anchor = np.zeros((0, batch, n, 3)), no_anchor
            pose_draws, target_draws, uniform = disturbances.draws(run, k, end)
            if pose_draws is not None:
                noise = np.ascontiguousarray(pose_draws * noise_scale)
            if target_draws is not None:
                o = k - samples.start
                measured_target = disturbances.measurements(
                    samples.position[o:o + end - k], imp.target_noise, target_draws)
                if anchored:
                    anchor = disturbances.anchors(linked, matrix, measured_target)
                else:
                    network = network._replace(measured=measured_target)
            if uniform is not None:
                network = network._replace(delivered=uniform >= imp.packet_loss)
            before = first_saturation.copy()
            seen = int(run.bodies.entered_count[0])
            arguments = (State(pose, estimate, run.td_position, run.td_rate, noise, anchor,
                               lifted),
                         TargetBlock(samples.position, samples.velocity,
                                     samples.acceleration, samples.start),
                         wires, settings, totals, frames, run.bodies, network, cores)
            reached = (_plain_stretch(chunk, k, end, arguments) if jit.PLAIN
                       else chunk(k, end, *arguments))
            done = reached  # the state's step from here: a Ctrl-C below stops there
            # The stretch's events, in the numpy engine's order: by step, a step's first
            # saturations (by member, then robot) before its collisions (as the kernel found
            # them).
            news = sorted([(int(first_saturation.flat[f]), 0, f) for f in
                           np.flatnonzero((before < 0) & (first_saturation >= 0))] +
                          [(int(run.bodies.entered[e, 0]), 1, e) for e in
                           range(seen, min(int(run.bodies.entered_count[0]),
                                           bodies.LISTED_CONTACTS))])
            news = [item for item in news if item[0] < reached]
            for index, s in enumerate(frame_steps):
                if s >= reached:
                    break
                while news and news[0][0] <= s:
                    _report(run, *news.pop(0), saturation_v, saturation_w)
                if on_frame is not None:
                    o = s - samples.start
                    on_frame(Frame(s, s * dt, frames.pose[index], frames.v[index],
                                   frames.w[index], frames.estimate[index],
                                   frames.velocity[index], samples.position[o],
                                   samples.velocity[o], topology.active.copy(),
                                   frames.saturated[index] if settings.limited else None,
                                   topology.delta.copy(), topology.edge_active.copy(),
                                   frames.min_gap[index], frames.min_pair[index]))
            for item in news:
                _report(run, *item, saturation_v, saturation_w)
            if reached < end:
                measured = pose + noise[reached - k] if noisy_pose else pose
                anchors = anchor[reached - k] if anchored else None
                row = reached - k
                k = reached
                offsets = None  # psi_i - s_i of step k, lifted from step k - 1's row
                if continuous:
                    offsets = bearings.lift(lifted[(k - 1) % 3], controller.bearing(
                        measured, estimate)) - slots
                _diagnose(run, k, measured, anchors, network if lossy else None, row,
                          offsets=offsets)
            k = end
            if on_progress is not None and ((k - 1) % report_every == 0 or k > steps):
                on_progress(k - 1)
    except (NonFiniteError, TargetError) as exc:
        return run.failed(k, exc)
    except KeyboardInterrupt:
        return run.interrupted(done)
    return run.result(steps)


def _plain_stretch(chunk: Any, k: int, end: int, arguments: tuple) -> int:
    """The kernel's stretch of steps k to ``end`` as plain Python (:mod:`.plain`), ending
    where the compiled kernel would. Python raises where compiled code carries on with inf
    or NaN (``math.sin`` of an infinite turn, a float division by zero), and Ctrl-C may land
    mid-step; so what the stretch updates in place is copied first, and put back on either.
    Then the stretch runs again to just before the first step that raises (found by
    bisection: each try starts from the copies), and returns that step, as the compiled
    kernel returns the step whose state is not finite; the driver then diagnoses it
    (:func:`_diagnose`)."""
    state, _, _, _, totals, _, bodies, network, _ = arguments
    updated = (*state[:4], state.lifted, *totals, *bodies, *network[8:15])
    saved = [array.copy() for array in updated]

    def put_back() -> None:
        for kept, array in zip(saved, updated, strict=True):
            array[...] = kept

    try:
        with np.errstate(all="ignore"):  # (compiled code carries on with inf and NaN quietly)
            try:
                return chunk(k, end, *arguments)
            except (ArithmeticError, ValueError):
                pass
            good, bad = k, end  # chunk(k, good) runs; chunk(k, bad) raised
            while bad - good > 1:
                middle = (good + bad) // 2
                put_back()
                try:
                    chunk(k, middle, *arguments)
                    good = middle
                except (ArithmeticError, ValueError):
                    bad = middle
            put_back()
            return chunk(k, good, *arguments) if good > k else k
    except KeyboardInterrupt:  # (at any try: the state of step k, as the driver reports)
        put_back()
        raise


def _frames(f: int, batch: int, n: int) -> Frames:
    """Room for f frames of ``batch`` teams of n robots."""
    return Frames(np.empty((f, batch, n, 3)), np.empty((f, batch, n)), np.empty((f, batch, n)),
                  np.empty((f, batch, n, 2)), np.empty((f, batch, n, 2)),
                  np.zeros((f, batch, n), dtype=bool), np.empty((f, batch)),
                  np.empty((f, batch, 2), dtype=np.int64))


def _report(run: Run, step: int, kind: int, which: int, saturation_v: np.ndarray,
            saturation_w: np.ndarray) -> None:
    """Report a robot's first saturation in a member (kind 0; ``which`` indexes the flattened
    (member, robot) arrays) or a collision entry (kind 1) as an event."""
    if kind == 0:
        member, robot = divmod(which, saturation_v.shape[1])
        run.event(step * run.problem.dt,
                  run.saturation_note(robot, saturation_v.flat[which], saturation_w.flat[which]),
                  member=member)
    else:
        run.collision(which)


def _diagnose(run: Run, k: int, measured_pose: np.ndarray, anchor: np.ndarray | None,
              network: Network | None = None, row: int = 0,
              offsets: np.ndarray | None = None) -> None:
    """Raise the :class:`NonFiniteError` the numpy engine would raise at step ``k``
    (``anchor``: the step's p of :func:`disturbances.response`, with noisy target
    measurements; ``network``: over lossy links, what the robots held at the step, row
    ``row`` of its stretch's draws; ``offsets``: with continuous bearings, psi_i - s_i of
    the step)."""
    problem, topology = run.problem, run.topology
    estimate, td_position, td_rate = run.estimate, run.td_position, run.td_rate
    target, velocity, acceleration, _ = run.samples.at(k)
    neighbours = None
    if network is not None:  # what each robot received, as the numpy engine holds it
        directed, held = topology.directed, network.held
        age = (k - network.sent_step) * problem.dt
        neighbours = controller.Neighbours(directed, held[..., 4] + age * held[..., 5],
                                           held[..., 5])
    if network is not None and problem.velocity_method == "estimator":
        before = network.rate_before
        received = held[..., :2] + age[..., None] * before[:, directed.receiver]
        seen = (network.measured[row] if network.measured.shape[0]
                else np.broadcast_to(target, estimate.shape))
        estimate_velocity = estimator.distributed_derivative(
            directed, topology.links, problem.estimator_gain, estimate, received,
            held[..., 2:4], seen, velocity)
        estimate_acceleration = ((estimate_velocity - before) / problem.dt if k
                                 else 0 * estimate_velocity)
    elif problem.velocity_method == "tracking-differentiator":
        _, _, estimate_acceleration = differentiator_step(problem)(
            td_position, td_rate, estimate, problem.differentiator_speed, problem.dt)
        estimate_velocity = td_rate
    elif problem.velocity_method == "estimator" and anchor is not None:
        c, gain = topology.estimator.ones_response[None, :, None], problem.estimator_gain
        estimate_velocity = -gain * (estimate - anchor) + c * velocity
        estimate_acceleration = -gain * (estimate_velocity - c * velocity) + c * acceleration
    elif problem.velocity_method == "estimator":
        estimate_velocity, estimate_acceleration = topology.estimator.exact_rates(
            estimate, target, velocity, acceleration)
    else:
        estimate_velocity = np.broadcast_to(velocity, estimate.shape)
        estimate_acceleration = np.broadcast_to(acceleration, estimate.shape)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cmd = controller.commands(measured_pose, estimate, estimate_velocity,
                                  estimate_acceleration, topology.formation, problem.gains,
                                  neighbours, offsets=offsets)
        check_finite(problem, k * problem.dt, run.pose, estimate, cmd, topology.active)
    raise NonFiniteError("?", "state", k * problem.dt)
