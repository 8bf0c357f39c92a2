r"""The vector-field control law (18)-(28), vectorised over a batch of teams.

Notation (per robot i; arrays are ``(B, n)``):

- q~_i = q_i - q_it, the robot's offset from *its own estimate* of the target (9);
- r_i = |q~_i| (the paper's x~_i^r of (11)), phi_i = atan2(q~_iy, q~_ix), the robot's bearing
  around the target; alpha_i = theta_i - phi_i; chi_i = r_i - R (19);
- u_i, a_i: robot i's estimates of the target velocity and acceleration.

**Psi_i and Phi_i, (13)-(14).** Differentiating q~_i along (3),
q~_i-dot = v_i (cos theta_i, sin theta_i) - q_it-dot. Projecting on the radial unit vector
e_r = (cos phi_i, sin phi_i) and the tangential e_phi = (-sin phi_i, cos phi_i), and using
r-dot = q~-dot . e_r and r phi-dot = q~-dot . e_phi,

    r_i-dot        = v_i cos(alpha_i) - Psi_i,   Psi_i = u_x cos phi_i + u_y sin phi_i     (13)
    r_i phi_i-dot  = v_i sin(alpha_i) - Phi_i,   Phi_i = u_y cos phi_i - u_x sin phi_i     (14)

with u = q_it-dot, estimated by u_i. So Psi_i and Phi_i are the radial and tangential
components of the *target's estimated* velocity at the robot's bearing: the paper's
x_i-dot, y_i-dot in their definitions cannot be the robot's own velocity (then (13) would
read 0 = 0), and the left side of (14) is r_i phi_i-dot (the paper prints x~_i^r-dot phi_i-dot).

**Spacing, (18).** e_i = sum_j a_ij (phi_i - phi_j - delta_ij). Each edge term is wrapped into
[-pi, pi) *once* and added with opposite signs to its two robots (delta_ji = -delta_ij), so
sum_i e_i = 0 exactly (the proof uses it). Raw atan2 differences jump by 2 pi each lap. (The
paper's (18) on continuous bearings, lifted over time, needs no wrap; on a graph with cycles
only the wrapped reading has twisted equilibria: docs/twisted-states.md.)

**Commands, (21)-(24).** With A_i = -k1 chi_i + Psi_i and B_i = R (w_d - h(e_i)) + Phi_i,

    v_i = sqrt(A_i^2 + B_i^2)  (23),    beta_i = atan2(B_i, A_i)  (24, four-quadrant),

and s_i = wrap(alpha_i - beta_i). Then (13) becomes (25) with

    g_i = [cos(alpha_i)(1 - cos s_i) - sin(alpha_i) sin s_i] / s_i.

**How the angles are evaluated.** Every angle here enters through its sine and cosine, so
they are formed from products instead of from the angles: cos phi_i = q~_ix / r_i,
sin phi_i = q~_iy / r_i; cos alpha_i and sin alpha_i from cos theta_i, sin theta_i and
phi_i's by the difference formulas; cos beta_i = A_i / v_i, sin beta_i = B_i / v_i from (23);
and sin s_i, cos s_i by the difference formulas again, with s_i = atan2(sin s_i, cos s_i),
which is the wrapped difference itself. Then sin s / s, and (1 - cos s) / s written as
sin^2 s / ((1 + cos s) s) where cos s > 0 (no cancellation near s = 0), are 1 and 0 at
s = 0. This takes one sine-cosine pair and one atan2 where the angles themselves take three
sines, two cosines, two atan2 and a wrap; the compiled kernel evaluates the same expressions.

**Angular velocity, (28).** w_i = phi_i-dot + beta_i-dot - k2 s_i - k3 v_i g_i chi_i, where
phi_i-dot = (v_i sin alpha_i - Phi_i) / r_i from (14) with the commanded v_i, and beta_i-dot is
exact: beta_i-dot = (A_i B_i-dot - B_i A_i-dot) / v_i^2 with

    A_i-dot   = -k1 r_i-dot + Psi_i-dot,          r_i-dot = v_i cos alpha_i - Psi_i,
    B_i-dot   = -R h'(e_i) e_i-dot + Phi_i-dot,   e_i-dot = sum_j a_ij (phi_i-dot - phi_j-dot),
    Psi_i-dot = a . e_r + phi_i-dot Phi_i,        Phi_i-dot = a . e_phi - phi_i-dot Psi_i.

Every phi_j-dot depends only on robot j's own command v_j, so all v come first, then all
phi-dot, then e-dot and w: no algebraic loop. With these, s_i-dot = -k2 s_i - k3 v_i g_i chi_i
and dV1/dt = -(k1 k3 sum chi^2 + k2 sum s^2) along the closed loop (30)-(31), which the tests
check numerically.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from escortctl.method import hfunction, unicycle
from escortctl.method.angles import one_minus_cos_over, sin_over, wrap
from escortctl.method.graph import EdgeList, RowSums, incidence
from escortctl.method.network import DirectedLinks


@dataclass(frozen=True)
class Gains:
    """The mission and control parameters of (19)-(28)."""

    radius: float  # R
    angular_velocity: float  # w_d
    k1: float
    k2: float
    k3: float
    h_kind: str
    h_gain: float  # h0
    bearings: str = "wrapped"  # or "continuous": how (18) reads phi_i (method.bearings)


@dataclass(frozen=True)
class Formation:
    """Graph edges (i[k], j[k]) with spacings delta[k] and the signed incidence D (n x m)."""

    i: np.ndarray
    j: np.ndarray
    delta: np.ndarray
    incidence: RowSums  # D[i_k, k] = a_k, D[j_k, k] = -a_k

    @cached_property
    def ends(self) -> np.ndarray:
        """(2m,): i then j of every edge, so that both ends are taken in one call."""
        return np.concatenate([self.i, self.j])

    def differences(self, values: np.ndarray) -> np.ndarray:
        """values[i_k] - values[j_k] on every edge: ``(B, m)`` from ``(B, n)``."""
        ends = values.take(self.ends, axis=1)  # take: a third of the cost of values[:, ends]
        m = self.i.size
        return ends[:, :m] - ends[:, m:]

    def edge_sum(self, values: np.ndarray) -> np.ndarray:
        """sum over edges of a_k * values[k] into robot i_k, minus into j_k: ``(B, n)``."""
        return self.incidence.apply(values)


class Commands(NamedTuple):
    """The commands and the intermediate quantities of the law, each ``(B, n)``.

    A named tuple rather than a frozen dataclass: the numpy engine makes one every step, and
    a frozen dataclass's ``__init__`` (11 ``object.__setattr__`` calls) cost 1.5 µs of it.
    """

    v: np.ndarray
    w: np.ndarray
    radius: np.ndarray  # r_i, from the robot's own estimate
    bearing: np.ndarray  # phi_i
    bearing_rate: np.ndarray  # phi_i-dot
    radius_error: np.ndarray  # chi_i
    spacing_error: np.ndarray  # e_i of (18)
    heading_error: np.ndarray  # s_i
    g: np.ndarray  # g_i of (25)
    beta: np.ndarray  # beta_i
    beta_rate: np.ndarray  # beta_i-dot


@dataclass(frozen=True)
class Neighbours:
    """What each robot last received from its neighbours over imperfect links: for directed
    link d (sender -> receiver), the sender's bearing and bearing rate, ``(B, 2m)``."""

    links: DirectedLinks
    bearing: np.ndarray
    bearing_rate: np.ndarray


def bearing(pose: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """phi_i: the bearing of each robot around its own estimate of the target, ``(B, n)``."""
    return np.arctan2(pose[..., 1] - estimate[..., 1], pose[..., 0] - estimate[..., 0])


def commands(pose: np.ndarray, estimate: np.ndarray, velocity: np.ndarray,
             acceleration: np.ndarray, formation: Formation, gains: Gains,
             neighbours: Neighbours | None = None,
             heading: np.ndarray | None = None,
             offsets: np.ndarray | None = None) -> Commands:
    """v_i (23) and w_i (28) for poses ``(B, n, 3)`` and target estimates ``(B, n, 2)``.

    ``velocity`` and ``acceleration`` are the robots' estimates of the target's velocity and
    acceleration, ``(B, n, 2)``. With ``neighbours``, e_i and e_i-dot use the neighbours'
    bearings and rates as last received over the links (each edge term is then wrapped at each
    end, and the e_i no longer sum to zero exactly); without, every robot sees its neighbours'
    current values. ``heading`` is :func:`~escortctl.method.unicycle.heading` of ``pose``
    when the caller has it (the numpy engine shares it with the robots' step).

    ``offsets``: with ``control.bearings: continuous``, each robot's lifted bearing less its
    slot, psi_i - s_i ``(B, n)`` (:mod:`escortctl.method.bearings`); e_i then sums their raw
    differences, and ``neighbours`` carry the senders' offsets in place of their bearings.

    Vectors are held component-major, ``(2, B, n)``, and rotated with
    :func:`~escortctl.method.angles.frame` and :func:`~escortctl.method.angles.rotate`: for
    small teams a step costs its number of numpy calls, not their arithmetic, and each
    formula for two components is then one call. Every element is the very number the
    written-out formulas give.
    """
    R, w_d = gains.radius, gains.angular_velocity
    offset = pose.transpose(2, 0, 1)[:2] - estimate.transpose(2, 0, 1)  # q~_i (9)
    dx, dy = offset
    r = np.sqrt(dx * dx + dy * dy)  # not hypot: faster, and no overflow at these scales
    phi = np.arctan2(dy, dx)
    # cos(phi) = dx / r without a round trip through atan2 (NaN at r = 0, where phi-dot is
    # undefined anyway and the run stops with that reason).
    cos_phi, sin_phi = offset / r
    ux, uy = velocity.transpose(2, 0, 1).copy()
    psi = ux * cos_phi + uy * sin_phi  # (13)
    big_phi = uy * cos_phi - ux * sin_phi  # (14)

    if offsets is not None:  # continuous bearings: the raw differences of (18)
        if neighbours is None:
            e = formation.edge_sum(formation.differences(offsets))
        else:
            e = neighbours.links.sum_into_receivers(
                offsets[:, neighbours.links.receiver] - neighbours.bearing)
    elif neighbours is None:
        e = formation.edge_sum(wrap(formation.differences(phi) - formation.delta))  # (18)
    else:
        links = neighbours.links
        e = links.sum_into_receivers(wrap(phi[:, links.receiver] - neighbours.bearing
                                          - links.delta))
    h = hfunction.value(gains.h_kind, gains.h_gain, e)
    chi = r - R  # (19)
    big_a = -gains.k1 * chi + psi
    big_b = R * (w_d - h) + big_phi
    v = np.sqrt(big_a * big_a + big_b * big_b)  # (23)
    beta = np.arctan2(big_b, big_a)  # (24)
    cos_theta, sin_theta = unicycle.heading(pose) if heading is None else heading
    cos_alpha = cos_theta * cos_phi + sin_theta * sin_phi  # alpha = theta - phi
    sin_alpha = sin_theta * cos_phi - cos_theta * sin_phi
    cos_beta, sin_beta = big_a / v, big_b / v
    sin_s = sin_alpha * cos_beta - cos_alpha * sin_beta  # s = alpha - beta
    cos_s = cos_alpha * cos_beta + sin_alpha * sin_beta
    s = np.arctan2(sin_s, cos_s)
    g = cos_alpha * one_minus_cos_over(s, sin_s, cos_s) - sin_alpha * sin_over(s, sin_s)  # (25)

    phi_rate = (v * sin_alpha - big_phi) / r  # (14)
    r_rate = v * cos_alpha - psi  # (13)
    if neighbours is None:
        e_rate = formation.edge_sum(formation.differences(phi_rate))
    else:
        e_rate = neighbours.links.sum_into_receivers(
            phi_rate[:, neighbours.links.receiver] - neighbours.bearing_rate)
    ax, ay = acceleration.transpose(2, 0, 1).copy()
    psi_rate = ax * cos_phi + ay * sin_phi + phi_rate * big_phi
    big_phi_rate = ay * cos_phi - ax * sin_phi - phi_rate * psi
    a_rate = -gains.k1 * r_rate + psi_rate
    b_rate = -R * hfunction.derivative(gains.h_kind, gains.h_gain, e) * e_rate + big_phi_rate
    beta_rate = (big_a * b_rate - big_b * a_rate) / (v * v)
    w = phi_rate + beta_rate - gains.k2 * s - gains.k3 * v * g * chi  # (28)
    return Commands(v, w, r, phi, phi_rate, chi, e, s, g, beta, beta_rate)


def lyapunov(commands_: Commands, gains: Gains) -> np.ndarray:
    """V1 of (30) per team: (k3 sum chi^2 + sum s^2) / 2, shape ``(B,)``."""
    return 0.5 * (gains.k3 * np.sum(commands_.radius_error**2, axis=-1)
                  + np.sum(commands_.heading_error**2, axis=-1))


def formation(edges: EdgeList, delta: np.ndarray) -> Formation:
    """The :class:`Formation` of a graph's edges and their spacings delta_ij."""
    return Formation(edges.i, edges.j, np.asarray(delta, dtype=float), incidence(edges))
