"""The distributed target estimator, (4)-(7).

Each robot i keeps an estimate q_it of the target position q_t. With a_ij the graph weights,
a_i0 the target links and lambda_i = sum_j a_ij + a_i0, the neighbourhood error (4) is

    e_iq = sum_j a_ij (q_it - q_jt) + a_i0 (q_it - q_t),

and the estimation law (5) is

    lambda_i q_it-dot = -Gamma_i e_iq + sum_j a_ij q_jt-dot + a_i0 q_t-dot.

Why a linear solve equals (5). Moving the neighbours' derivatives to the left, row i reads
lambda_i q_it-dot - sum_j a_ij q_jt-dot = -Gamma_i e_iq + a_i0 q_t-dot. The left side is row i
of (L + diag(a)) applied to the stacked derivatives, since L has lambda_i - a_i0 on the diagonal
and -a_ij off it. Stacked over robots and both coordinates,

    (H kron I2) q-dot = -Gamma e + (a kron 1) q_t-dot,      H = L + diag(a)     (*)

and H is symmetric positive definite under Assumption 1 (Lemma 1), so (*) has exactly one
solution: the derivatives that satisfy every robot's (5) at once. Robots that used their
neighbours' derivatives from the previous step instead would solve (*) with a one-step-old
right side, an O(dt) bias; we factorise H once (Cholesky, or sparse LU for large teams) and
solve (*) every step it is needed.

The error dynamics follow: with e = (H kron I2)(q - 1 q_t) (7), (*) gives e-dot = -Gamma e (6),
hence q - 1 q_t = (H kron I2)^-1 e decays as exp(-gain t) for Gamma = gain I2. The engine
integrates (5) exactly over a step: with c = H^-1 a (= 1, since H 1 = L 1 + a = a; 0 for a
failed robot: :func:`ones_response`),

    q(t + dt) = exp(-gain dt) (q(t) - c q_t(t)) + c q_t(t + dt),

which is the solution of q-dot = -gain (q - c q_t) + c q_t-dot, i.e. of (*), for any target
motion: the estimation error decays at exactly rate ``gain``, with no discretisation error.
That same closed form gives q_it-dot and q_it-ddot without a solve when every robot measures
q_t exactly (:meth:`Estimator.exact_rates`): (*) is H (q-dot - c q_t-dot) = -gain H (q - c q_t)
because H c = a, and H is invertible.

Arrays: estimates ``(B, n, 2)`` (batch, robots, xy); target quantities ``(2,)`` or ``(B, 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from escortctl.method.graph import EdgeList, pinned_dense, pinned_matrix
from escortctl.method.network import DirectedLinks

if TYPE_CHECKING:
    import scipy.sparse as sp

#: Teams up to this size use a dense Cholesky factor; larger ones a sparse LU factor.
DENSE_LIMIT = 400


@dataclass(frozen=True)
class Estimator:
    """H = L + diag(a), c = H^-1 a, the gain Gamma = gain I2, and H's factorisation.

    Teams up to :data:`DENSE_LIMIT` robots keep H dense (numpy), larger ones sparse; either
    way c is :func:`ones_response`, with no solve, and H is factorised (Cholesky, or sparse LU
    for large teams) only when a step needs a solve of (*), i.e. with noisy target
    measurements.
    """

    matrix: np.ndarray | sp.csr_matrix  # H
    links: np.ndarray  # a, shape (n,)
    gain: float
    ones_response: np.ndarray  # c = H^-1 a, shape (n,)
    #: What is made once and kept: H's factorisation ("lu", "cholesky") and the decay
    #: exp(-gain dt) of :meth:`advance`, by ("decay", dt).
    _factor: dict[str | tuple[str, float], Any] = field(default_factory=dict, compare=False,
                                                        repr=False)

    @classmethod
    def build(cls, edges: EdgeList, links: np.ndarray, gain: float,
              inactive: np.ndarray | None = None) -> Estimator:
        """H and c. ``inactive`` robots (failed, their edges and link cut) get identity rows,
        so the system stays definite; the engine keeps their estimates frozen."""
        links = np.asarray(links, dtype=float)
        pinned = np.zeros(edges.n) if inactive is None else inactive.astype(float)
        if inactive is not None and inactive.any():  # what ones_response relies on
            touching = inactive[edges.i] | inactive[edges.j]
            if (links[inactive] != 0).any() or (edges.w[touching] != 0).any():
                raise ValueError("an inactive robot keeps a target link or an edge; cut them "
                                 "first (engine.common.Topology.cut)")
        c = ones_response(pinned > 0)
        if edges.n <= DENSE_LIMIT:
            return cls(pinned_dense(edges, links) + np.diag(pinned), links, float(gain), c)
        import scipy.sparse as sparse

        matrix = (pinned_matrix(edges, links) + sparse.diags(pinned)).tocsr()
        return cls(matrix, links, float(gain), c)

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        if not isinstance(self.matrix, np.ndarray):  # sparse: LU
            if "lu" not in self._factor:
                from scipy.sparse.linalg import splu

                self._factor["lu"] = splu(self.matrix.tocsc())
            return self._factor["lu"].solve(np.ascontiguousarray(rhs))
        factor = self._factor.get("cholesky")
        if factor is None:
            from scipy.linalg import cho_factor, get_lapack_funcs

            cholesky, lower = cho_factor(self.matrix, lower=True)
            (potrs,) = get_lapack_funcs(("potrs",), (cholesky,))
            factor = self._factor["cholesky"] = (cholesky, lower, potrs)
        # LAPACK's potrs, as scipy.linalg.cho_solve calls it (the same numbers), without
        # cho_solve's checks and batching wrapper: 1.4 us a call instead of 17 for 3 robots,
        # two calls a step.
        cholesky, lower, potrs = factor
        solution, info = potrs(cholesky, rhs, lower=lower)
        if info != 0:
            raise ValueError(f"potrs: illegal value in argument {-info}")
        return solution

    def solve_columns(self, columns: np.ndarray) -> np.ndarray:
        """H^-1 applied to the columns of ``columns``, ``(n, k)``."""
        return np.asarray(self._solve(np.ascontiguousarray(columns))).reshape(columns.shape)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """H^-1 applied to ``rhs`` of shape ``(B, n, 2)``."""
        batch, n, _ = rhs.shape  # (transpose: np.moveaxis's view, 0.4 us instead of 5.5)
        stacked = rhs.transpose(1, 0, 2).reshape(n, batch * 2)
        return self._solve(stacked).reshape(n, batch, 2).transpose(1, 0, 2)

    def neighbourhood_error(self, estimate: np.ndarray, target: np.ndarray) -> np.ndarray:
        """e_iq of (4): (H q)_i - a_i0 q_t, shape ``(B, n, 2)``."""
        return _apply(self.matrix, estimate) - self.links[None, :, None] * _rows(target)

    def derivative(self, estimate: np.ndarray, target: np.ndarray,
                   target_velocity: np.ndarray) -> np.ndarray:
        """q_it-dot of (5), by solving (*) (see the module docstring)."""
        rhs = (-self.gain * self.neighbourhood_error(estimate, target)
               + self.links[None, :, None] * _rows(target_velocity))
        return self.solve(rhs)

    def second_derivative(self, estimate: np.ndarray, target: np.ndarray,
                          target_velocity: np.ndarray, target_acceleration: np.ndarray,
                          ) -> np.ndarray:
        """q_it-ddot: the time derivative of (*), (H kron I2) q-ddot = -Gamma e-dot + a q_t-ddot.

        Robots linked to the target use its acceleration as they use its velocity in (5).
        """
        velocity = self.derivative(estimate, target, target_velocity)
        error_rate = (_apply(self.matrix, velocity)
                      - self.links[None, :, None] * _rows(target_velocity))
        rhs = (-self.gain * error_rate
               + self.links[None, :, None] * _rows(target_acceleration))
        return self.solve(rhs)

    def exact_rates(self, estimate: np.ndarray, target: np.ndarray,
                    target_velocity: np.ndarray, target_acceleration: np.ndarray,
                    ) -> tuple[np.ndarray, np.ndarray]:
        """q_it-dot and q_it-ddot of (5) with exact target measurements, in O(n):
        q-dot = -gain (q - c q_t) + c q_t-dot and q-ddot = -gain (q-dot - c q_t-dot) + c q_t-ddot
        (see the module docstring); equal to :meth:`derivative` and
        :meth:`second_derivative` up to rounding."""
        c = self.ones_response[None, :, None]
        velocity = -self.gain * (estimate - c * _rows(target)) + c * _rows(target_velocity)
        acceleration = (-self.gain * (velocity - c * _rows(target_velocity))
                        + c * _rows(target_acceleration))
        return velocity, acceleration

    def advance(self, estimate: np.ndarray, target_now: np.ndarray, target_next: np.ndarray,
                dt: float) -> np.ndarray:
        """The exact solution of (5) over one step (see the module docstring)."""
        c = self.ones_response[None, :, None]
        decay = self._factor.get(("decay", dt))  # the same number every step: made once
        if decay is None:
            decay = self._factor[("decay", dt)] = np.exp(-self.gain * dt)
        return decay * (estimate - c * _rows(target_now)) + c * _rows(target_next)


def ones_response(inactive: np.ndarray) -> np.ndarray:
    """c = H^-1 a of the module docstring, ``(n,)``, in closed form, given which robots are
    ``inactive`` (failed: their edges and target link cut, their rows of H the identity's).

    Each row of the Laplacian sums to 0, so row i of H 1 is a_i0 for a robot in force (its
    cut edges weigh 0) and 1 for a failed one, whose a_i0 is 0: c = 1 for the robots in
    force and 0 for the failed ones solves H c = a exactly, and is its only solution when H
    is invertible (every part of the team linked to the target: Lemma 1). A numerical solve
    would only add its rounding and, for large teams, a sparse LU of H that the compiled
    engine, which needs nothing else of H, does not use (0.1 s at 100,000 robots).
    """
    return np.where(inactive, 0.0, 1.0)


def _rows(target: np.ndarray) -> np.ndarray:
    """Target quantities ``(2,)``, ``(B, 2)`` or per robot ``(B, n, 2)`` as broadcastable
    ``(B or 1, 1 or n, 2)``."""
    target = np.asarray(target, dtype=float)
    return target if target.ndim == 3 else target.reshape(-1, 1, 2)


def distributed_derivative(links: DirectedLinks, target_links: np.ndarray, gain: float,
                           estimate: np.ndarray, received_estimate: np.ndarray,
                           received_rate: np.ndarray, target: np.ndarray,
                           target_velocity: np.ndarray) -> np.ndarray:
    """q_it-dot of (5) as a real team computes it over imperfect links.

    Each robot uses the estimates q_jt and derivatives q_jt-dot it last received from its
    neighbours (``(B, 2m, 2)``, per directed link) instead of their current values, so no
    system is solved: row i of (5) is evaluated on its own. ``target`` is each linked robot's
    measurement of q_t, ``(B, n, 2)``. A robot with lambda_i = 0 (no neighbour, no link) keeps
    its estimate.
    """
    degree = links.degree()
    lam = degree + target_links
    a = target_links[None, :, None]

    def into(values: np.ndarray) -> np.ndarray:
        # Both components in one call, as 2B rows: each sum takes the same terms in the
        # same order as a call per component would.
        batch, m, _ = values.shape
        rows = values.transpose(2, 0, 1).reshape(2 * batch, m)
        return links.sum_into_receivers(rows).reshape(2, batch, -1).transpose(1, 2, 0)

    error = (degree[None, :, None] * estimate - into(received_estimate)
             + a * (estimate - _rows(target)))
    rhs = -gain * error + into(received_rate) + a * _rows(target_velocity)
    with np.errstate(divide="ignore", invalid="ignore"):
        derivative = rhs / lam[None, :, None]
    derivative[:, lam == 0] = 0.0
    return derivative


def _apply(matrix: np.ndarray | sp.csr_matrix, values: np.ndarray) -> np.ndarray:
    batch, n, _ = values.shape
    stacked = values.transpose(1, 0, 2).reshape(n, batch * 2)
    return np.asarray(matrix @ stacked).reshape(n, batch, 2).transpose(1, 0, 2)
