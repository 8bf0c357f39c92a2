"""The named contract between the compiled driver and the kernel.

:mod:`escortctl.engine.compiled` fills these from the :class:`~escortctl.problem.Problem` and
the run's state; :func:`escortctl.engine.kernel.chunk_serial` and ``chunk_parallel`` read them
by name. numba passes a ``NamedTuple`` as a plain tuple, so the names cost nothing in the loop.
This module needs no numba.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class KernelParams(NamedTuple):
    """The numbers of one run: ``Problem.gains``, the timing, the limits, the method codes."""

    steps: int  # the run's last step
    dt: float
    log_every: int  # a frame every log_every steps, and at the last
    radius: float  # R
    angular_velocity: float  # w_d
    k1: float
    k2: float
    k3: float
    h_code: int  # the h kind's code (hfunction.REGISTRY)
    h_gain: float  # h0
    estimator_gain: float  # Gamma = gain I2 in (5)
    decay: float  # exp(-gain dt), as in Estimator.advance
    velocity_method: int  # passes.METHODS
    td_form: int  # passes.TD_FORMS
    td_speed: float  # gamma in (8)
    limited: bool  # whether v_max or w_max is finite
    v_max: float
    w_max: float
    #: Measure the separation at every step (always, but for bench/run.py's cost of the
    #: measure: without it no gap, pair, closest approach or contact is measured).
    separation: bool = True
    #: Links that lose or delay messages: the robots use what they last received
    #: (:class:`Network`), and their estimates take Euler steps of (5) row by row.
    lossy: bool = False
    #: ``control.bearings: continuous``: (18) on lifted bearings less their slots
    #: (:mod:`escortctl.method.bearings`; :attr:`State.lifted`, :attr:`Wiring.bearing_slots`).
    continuous: bool = False


class State(NamedTuple):
    """The state, updated in place, and the pose noise and anchors of this stretch's steps."""

    pose: np.ndarray  # (B, n, 3)
    estimate: np.ndarray  # (B, n, 2): q_it
    td_position: np.ndarray  # (B, n, 2): the differentiator's x1
    td_rate: np.ndarray  # (B, n, 2): its x2
    noise: np.ndarray  # (steps of the stretch, B, n, 3), or (0, B, n, 3) without noise
    #: (steps of the stretch, B, n, 2): p_i = (H^-1 (a o m))_i, the anchor of each estimate
    #: given the noisy target measurements m of the step (disturbances.anchors); or (0, B, n, 2)
    #: with exact measurements, whose anchor c_i q_t the kernel makes itself.
    anchor: np.ndarray
    #: (3, B, n): with continuous bearings, the lifted bearing psi_i of step k in row k % 3
    #: (pass 1 of step k lifts row (k - 1) % 3 into it; a stretch goes on from the last row,
    #: and a step that is not finite leaves the row of the step before it, however the
    #: stretch ended: the kernel observes the next step in that step's pass 3, the plain
    #: kernel's rerun stops before it); (0, B, n) without.
    lifted: np.ndarray


class TargetBlock(NamedTuple):
    """q_t, its velocity and acceleration at steps ``start``, ``start + 1``, ... (``(K, 2)``)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    start: int


class Wiring(NamedTuple):
    """The graph in force: the formation's edges, its incidence D row by row, the estimator."""

    edge_i: np.ndarray  # (m,)
    edge_j: np.ndarray  # (m,)
    delta: np.ndarray  # (m,)
    row_start: np.ndarray  # (n + 1,): D's row i is entries row_start[i]:row_start[i + 1]
    row_edge: np.ndarray  # its edges
    row_weight: np.ndarray  # and their values (+-a_k)
    active: np.ndarray  # (n,): robots that have not failed
    ones_response: np.ndarray  # (n,): c = H^-1 a
    #: (B, n): with continuous bearings, the slots s_i (method.bearings.slots), with which
    #: pass 1 makes phi_i the offset psi_i - s_i that (18) and the messages use; (0, n) without
    bearing_slots: np.ndarray


class Network(NamedTuple):
    """Links that lose or delay messages (:mod:`escortctl.method.network`), by directed link d
    (sender -> receiver): the links in force, what was sent and what each receiver holds,
    updated in place over the whole run, and this stretch's draws. Empty arrays (no link,
    ``delay`` 0) with ideal links."""

    sender: np.ndarray  # (2m,)
    weight: np.ndarray  # (2m,): a_ij in force (0 once cut)
    delta: np.ndarray  # (2m,): delta_{receiver, sender} in force
    into_start: np.ndarray  # (n + 1,): the links into robot i are into_link[into_start[i]:...]
    into_link: np.ndarray  # (2m,): by receiver, then d (as RowSums sums them)
    degree: np.ndarray  # (n,): sum of a_ij into i
    target_links: np.ndarray  # (n,): a_i0 in force
    delay: int  # steps
    #: (delay + 1, B, n, 6): what each robot sent, by step modulo delay + 1: its estimate,
    #: its estimate's rate of the last step, its bearing phi_i (with continuous bearings, its
    #: offset psi_i - s_i) and the last step's phi_i-dot.
    history: np.ndarray
    held: np.ndarray  # (B, 2m, 6): the last message each receiver got over d
    sent_step: np.ndarray  # (B, 2m): the step that message was sent
    last_rate: np.ndarray  # (B, n, 2): q_it-dot of the last step (0 for a failed robot)
    last_phi_rate: np.ndarray  # (B, n): phi_i-dot of the last step
    #: (B, n, 2): last_rate as this step found it (pass 3 overwrites last_rate robot by robot),
    #: for the driver's diagnosis of a step that is not finite
    rate_before: np.ndarray
    link_error: np.ndarray  # (B, n): e_i (18) from the bearings received, for pass 2
    delivered: np.ndarray  # (steps of the stretch, B, 2m): whether d delivers, or (0, B, 2m)
    #: (steps of the stretch, B, n, 2): each robot's noisy measurement of q_t; (0, B, n, 2)
    #: when they measure it exactly.
    measured: np.ndarray


class Totals(NamedTuple):
    """What the run accumulates, updated in place."""

    peak_speed: np.ndarray  # (B, n)
    peak_turn: np.ndarray  # (B, n)
    saturated_steps: np.ndarray  # (B, n)
    first_saturation: np.ndarray  # (B, n): the step of each robot's first clipped command in
    # each member, or -1
    saturation_v: np.ndarray  # (B, n): the v and w it asked for at that step
    saturation_w: np.ndarray


class Frames(NamedTuple):
    """The frames of the stretch's logged steps, in order, written by the kernel."""

    pose: np.ndarray  # (F, B, n, 3)
    v: np.ndarray  # (F, B, n)
    w: np.ndarray  # (F, B, n)
    estimate: np.ndarray  # (F, B, n, 2)
    velocity: np.ndarray  # (F, B, n, 2)
    saturated: np.ndarray  # (F, B, n)
    min_gap: np.ndarray  # (F, B): m, the smallest gap since the previous frame
    min_pair: np.ndarray  # (F, B, 2): its pair


class Bodies(NamedTuple):
    """The separation measure of every step (:mod:`escortctl.method.separation`): the robots'
    radii and what the run accumulates, updated in place by either engine."""

    radius: np.ndarray  # (n,): m, r_i
    closest: np.ndarray  # (B, n): m, each robot's smallest nearest-neighbour gap so far
    minimum: np.ndarray  # (B,): m, the smallest gap so far
    pair: np.ndarray  # (B, 2): its pair (i, j), i < j (-1: none yet)
    step: np.ndarray  # (B,): the first step it was reached (-1: none yet)
    window: np.ndarray  # (B,): m, the smallest gap since the last frame
    window_pair: np.ndarray  # (B, 2): its pair
    last_pair: np.ndarray  # (B, 2): the closest pair of the last step (-1: none yet)
    previous: np.ndarray  # (B, n, 2): the positions of the last step (to see pairs touch)
    contacts: np.ndarray  # (B,): how many times a pair came into contact
    entered: np.ndarray  # (E, 4): the first E of those: step, member, i, j (i < j)
    entered_gap: np.ndarray  # (E,): m, their gaps
    entered_where: np.ndarray  # (E, 2): m, the midpoints of their centres
    entered_count: np.ndarray  # (1,): all of them so far, over the batch
    tuning: np.ndarray  # (B, 4): the compiled engine's neighbour lists (proximity.retune)
