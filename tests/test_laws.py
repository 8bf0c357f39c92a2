"""Unit tests of each law against hand-computed values and identities of the paper."""

import math

import numpy as np
import pytest

from escortctl.method import controller, differentiator, graph, unicycle
from escortctl.method.angles import one_minus_cos_over, sin_over, small_cos_sin, wrap
from escortctl.method.estimator import DENSE_LIMIT, Estimator, ones_response

GAINS = controller.Gains(radius=3.0, angular_velocity=2.5, k1=5.0, k2=5.0, k3=2.0,
                         h_kind="tanh", h_gain=0.8)


def test_wrap_across_plus_minus_pi():
    eps = 1e-9
    assert wrap(np.pi + eps) == pytest.approx(-np.pi + eps)
    assert wrap(-np.pi - eps) == pytest.approx(np.pi - eps)
    assert wrap(np.pi) == -np.pi
    assert wrap(7 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_sinc_forms_at_zero_and_away():
    s = np.array([0.0, 1e-12, 0.3, -2.0, 3.0])
    sin_s, cos_s = np.sin(s), np.cos(s)
    np.testing.assert_allclose(sin_over(s, sin_s)[2:], np.sin(s[2:]) / s[2:], rtol=1e-15)
    np.testing.assert_allclose(one_minus_cos_over(s, sin_s, cos_s)[2:],
                               (1 - np.cos(s[2:])) / s[2:], rtol=1e-14)
    assert sin_over(s, sin_s)[0] == 1.0 and one_minus_cos_over(s, sin_s, cos_s)[0] == 0.0
    # The naive 1 - cos(1e-12) is 0; the sin^2 / (1 + cos) form keeps s / 2.
    assert one_minus_cos_over(s, sin_s, cos_s)[1] == pytest.approx(5e-13, rel=1e-12)


def test_small_angle_series_match_cos_and_sin():
    x = np.array([0.0, 1e-8, -3e-4, 9.99e-4, 1e-3, 0.5, -3.0])
    cos_x, sin_x = small_cos_sin(x)
    np.testing.assert_allclose(cos_x, np.cos(x), rtol=2e-16, atol=0)
    np.testing.assert_allclose(sin_x, np.sin(x), rtol=3e-16, atol=0)


def test_wrap_stays_in_range_and_keeps_the_angle():
    x = np.random.default_rng(0).uniform(-60, 60, 200_000)
    w = wrap(np.concatenate([x, [np.pi, -np.pi, np.nextafter(np.pi, 0), 3 * np.pi]]))
    assert (w >= -np.pi).all() and (w < np.pi).all()
    np.testing.assert_allclose(np.cos(w[:x.size]), np.cos(x), atol=1e-13)
    np.testing.assert_allclose(np.sin(w[:x.size]), np.sin(x), atol=1e-13)


def test_unicycle_arc_is_exact():
    pose = np.array([[[1.0, 2.0, 0.3]]])
    v, w, dt = np.array([[2.0]]), np.array([[1.5]]), 0.4
    out = unicycle.step(pose, v, w, dt)[0, 0]
    radius = 2.0 / 1.5
    assert out[0] == pytest.approx(1 + radius * (math.sin(0.3 + 0.6) - math.sin(0.3)), abs=1e-14)
    assert out[1] == pytest.approx(2 - radius * (math.cos(0.3 + 0.6) - math.cos(0.3)), abs=1e-14)
    assert out[2] == pytest.approx(0.9)
    straight = unicycle.step(pose, v, np.zeros((1, 1)), dt)[0, 0]
    assert straight[:2] == pytest.approx([1 + 0.8 * math.cos(0.3), 2 + 0.8 * math.sin(0.3)])


def single_robot(pose, velocity=(0.0, 0.0), acceleration=(0.0, 0.0)):
    empty = graph.EdgeList(1, np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    return controller.commands(np.array([[pose]], dtype=float), np.zeros((1, 1, 2)),
                               np.array([[velocity]], dtype=float),
                               np.array([[acceleration]], dtype=float),
                               controller.formation(empty, np.zeros(0)), GAINS)


def test_commands_against_hand_computation():
    # Robot at (4, 0) heading north, estimate at the origin, target at rest:
    # r = 4, phi = 0, chi = 1, Psi = Phi = 0, e = 0 -> A = -5, B = R w_d = 7.5.
    cmd = single_robot([4.0, 0.0, math.pi / 2])
    v = math.hypot(-5.0, 7.5)
    beta = math.atan2(7.5, -5.0)
    s = math.pi / 2 - beta
    g = -math.sin(s) / s  # cos(alpha) = 0
    phi_rate = v / 4.0  # v sin(alpha) / r
    w = phi_rate + 0.0 - 5.0 * s - 2.0 * v * g * 1.0  # beta-dot = 0 here
    assert cmd.v[0, 0] == pytest.approx(v, rel=1e-14)
    assert cmd.beta[0, 0] == pytest.approx(beta, rel=1e-14)
    assert cmd.heading_error[0, 0] == pytest.approx(s, rel=1e-14)
    assert cmd.g[0, 0] == pytest.approx(g, rel=1e-14)
    assert cmd.beta_rate[0, 0] == pytest.approx(0.0, abs=1e-14)
    assert cmd.w[0, 0] == pytest.approx(w, rel=1e-14)


def test_psi_and_phi_are_target_velocity_components():
    # Robot due east of the estimate: radial is +x, tangential is +y.
    cmd_radial = single_robot([4.0, 0.0, 0.0], velocity=(1.0, 0.0))
    cmd_still = single_robot([4.0, 0.0, 0.0])
    # Psi = 1 enters A = -k1 chi + Psi: v^2 changes from 25 + 56.25 to 16 + 56.25
    assert cmd_still.v[0, 0] ** 2 == pytest.approx(25 + 56.25)
    assert cmd_radial.v[0, 0] ** 2 == pytest.approx(16 + 56.25)
    cmd_tangential = single_robot([4.0, 0.0, 0.0], velocity=(0.0, 1.0))
    assert cmd_tangential.v[0, 0] ** 2 == pytest.approx(25 + 8.5**2)


def test_g_is_smooth_at_zero():
    # Heading exactly along beta: s = 0, where g's limit is -sin(alpha); no NaN, no branch.
    alpha = math.atan2(7.5, -5.0)
    cmd = single_robot([4.0, 0.0, alpha])
    assert cmd.heading_error[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert np.isfinite(cmd.w).all()
    assert cmd.g[0, 0] == pytest.approx(-math.sin(alpha), rel=1e-12)
    near = single_robot([4.0, 0.0, alpha + 1e-7])
    assert near.g[0, 0] == pytest.approx(cmd.g[0, 0], abs=1e-6)


def three_robots_on_a_path():
    edges = graph.EdgeList(3, np.array([0, 1]), np.array([1, 2]), np.array([1.0, 2.0]))
    slots = graph.even_slots(3)
    return edges, controller.formation(edges, slots[edges.i] - slots[edges.j])


def test_spacing_errors_sum_to_zero_even_across_pi():
    _edges, formation = three_robots_on_a_path()
    rng = np.random.default_rng(0)
    pose = rng.uniform(-5, 5, (50, 3, 3))
    pose[0, :, :2] = [[-1, 1e-12], [-1, -1e-12], [1, 0]]  # bearings at +pi and -pi
    zeros = np.zeros((50, 3, 2))
    cmd = controller.commands(pose, zeros, zeros, zeros, formation, GAINS)
    np.testing.assert_allclose(cmd.spacing_error.sum(axis=1), 0.0, atol=1e-12)
    assert (np.abs(cmd.spacing_error) <= 3 * np.pi).all()


def target(t):
    return np.array([5 * np.sin(0.4 * t - np.pi / 8), 3 - 0.7 * np.tanh(-0.3 * t)])


def target_velocity(t):
    return np.array([2 * np.cos(0.4 * t - np.pi / 8), 0.21 / np.cosh(0.3 * t) ** 2])


def target_acceleration(t):
    return np.array([-0.8 * np.sin(0.4 * t - np.pi / 8),
                     -0.126 * np.tanh(0.3 * t) / np.cosh(0.3 * t) ** 2])


@pytest.mark.parametrize("seed", range(5))
def test_lyapunov_identity_along_the_closed_loop(seed):
    """dV1/dt of (30) along the closed loop equals -(k1 k3 sum chi^2 + k2 sum s^2) (31)."""
    _, formation = three_robots_on_a_path()
    rng = np.random.default_rng(seed)
    t0 = rng.uniform(0, 10)
    pose = np.concatenate([target(t0) + rng.uniform(-6, 6, (1, 3, 2)),
                           rng.uniform(-np.pi, np.pi, (1, 3, 1))], axis=-1)

    def state_commands(t, p):
        q = np.broadcast_to(target(t), (1, 3, 2))
        return controller.commands(p, q, np.broadcast_to(target_velocity(t), (1, 3, 2)),
                                   np.broadcast_to(target_acceleration(t), (1, 3, 2)),
                                   formation, GAINS)

    cmd = state_commands(t0, pose)
    predicted = -(GAINS.k1 * GAINS.k3 * np.sum(cmd.radius_error**2)
                  + GAINS.k2 * np.sum(cmd.heading_error**2))
    eps = 1e-5
    ahead = state_commands(t0 + eps, unicycle.step(pose, cmd.v, cmd.w, eps))
    behind = state_commands(t0 - eps, unicycle.step(pose, cmd.v, cmd.w, -eps))
    measured = (controller.lyapunov(ahead, GAINS) - controller.lyapunov(behind, GAINS)) / (2 * eps)
    assert measured[0] == pytest.approx(predicted, rel=1e-6, abs=1e-6)


def paper_estimator(kind="path"):
    edges = graph.topology_edges(kind, 5) if kind == "ring" else graph.EdgeList(
        3, np.array([0, 1]), np.array([1, 2]), np.array([1.0, 1.0]))
    links = np.zeros(edges.n)
    links[0] = 1.0
    return edges, links, Estimator.build(edges, links, 5.0)


@pytest.mark.parametrize("kind", ["path", "ring"])
def test_estimator_derivative_satisfies_equation_5_row_by_row(kind):
    edges, links, est = paper_estimator(kind)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(2, edges.n, 2))
    qt, vt = np.array([[1.0, -2.0], [0.5, 0.5]]), np.array([[0.3, 0.1], [-1.0, 2.0]])
    qdot = est.derivative(q, qt, vt)
    adjacency = -graph.laplacian(edges).toarray()
    np.fill_diagonal(adjacency, 0)
    for b in range(2):
        for i in range(edges.n):
            lam = adjacency[i].sum() + links[i]
            e_iq = sum(adjacency[i, j] * (q[b, i] - q[b, j]) for j in range(edges.n)) + links[
                i] * (q[b, i] - qt[b])
            right = (-5.0 * e_iq + sum(adjacency[i, j] * qdot[b, j] for j in range(edges.n))
                     + links[i] * vt[b])
            np.testing.assert_allclose(qdot[b, i], right / lam, atol=1e-12)


@pytest.mark.parametrize("kind", ["path", "ring"])
def test_estimator_step_is_the_exact_solution(kind):
    edges, _links, est = paper_estimator(kind)
    q = np.zeros((1, edges.n, 2))
    exact = q.copy()
    dt, substeps = 0.01, 20
    for k in range(100):
        t = k * dt
        exact = est.advance(exact, target(t), target(t + dt), dt)
        h = dt / substeps
        for s in range(substeps):  # RK4 on the solved derivative of (5)
            tau = t + s * h

            def f(tt, qq):
                return est.derivative(qq, target(tt), target_velocity(tt))

            k1 = f(tau, q)
            k2 = f(tau + h / 2, q + h / 2 * k1)
            k3 = f(tau + h / 2, q + h / 2 * k2)
            k4 = f(tau + h, q + h * k3)
            q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(exact, q, atol=1e-9)
    error = np.linalg.norm(exact - target(1.0), axis=-1)
    initial = np.linalg.norm(target(0.0))
    np.testing.assert_allclose(error, initial * np.exp(-5.0), rtol=1e-9)


@pytest.mark.parametrize("n", [7, DENSE_LIMIT + 50])  # dense H, then sparse
def test_the_closed_form_of_c_solves_h_c_equals_a(n):
    """c = H^-1 a is 1 for the robots in force and 0 for the failed ones (whose edges and
    link are cut, as engine.common.Topology.cut does), on weighted graphs with cycles."""
    rng = np.random.default_rng(n)
    ring = graph.topology_edges("ring", n)
    chords = rng.choice(n, size=(n // 3, 2))
    chords = chords[chords[:, 0] != chords[:, 1]]
    i = np.concatenate([ring.i, chords.min(axis=1)])
    j = np.concatenate([ring.j, chords.max(axis=1)])
    weights = rng.uniform(0.1, 3.0, i.size)
    links = np.where(rng.random(n) < 0.3, rng.uniform(0.2, 2.0, n), 0.0)
    links[0] = 1.0
    failed = rng.random(n) < 0.2
    failed[[2, 5]] = True  # some in every case
    weights[failed[i] | failed[j]] = 0.0
    links[failed] = 0.0
    edges = graph.EdgeList(n, i, j, weights)
    kept = weights > 0
    parts = graph.components(graph.EdgeList(n, i[kept], j[kept], weights[kept]))
    for part in np.unique(parts[~failed]):  # a link in every surviving part: H invertible
        links[np.flatnonzero((parts == part) & ~failed)[0]] = 1.0
    est = Estimator.build(edges, links, 5.0, failed)
    assert est.ones_response.tolist() == ones_response(failed).tolist()
    matrix = est.matrix if isinstance(est.matrix, np.ndarray) else est.matrix.toarray()
    np.testing.assert_allclose(np.linalg.solve(matrix, links), est.ones_response,
                               rtol=0, atol=1e-9)


def test_tracking_differentiator_on_a_sine():
    dt, speed = 1e-3, 100.0
    for step, velocity_tolerance in ((differentiator.step_fhan, 0.01),
                                     (differentiator.step_sign, 0.5)):
        x1 = x2 = np.zeros(1)
        worst = 0.0
        for k in range(6000):
            t = k * dt
            x1, x2_next, _ = step(x1, x2, np.array([np.sin(t)]), speed, dt)
            if t > 2:
                worst = max(worst, abs(x2[0] - np.cos(t)))
            x2 = x2_next
        assert worst < velocity_tolerance
        if step is differentiator.step_sign:
            assert worst > 0.05  # the literal form chatters: why fhan is the default


def test_an_estimator_refuses_a_failed_robot_that_keeps_its_edges_or_link():
    edges = graph.topology_edges("ring", 5)
    links = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    failed = np.array([False, False, True, False, False])
    with pytest.raises(ValueError, match="cut them first"):  # its two edges still weigh 1
        Estimator.build(edges, links, 5.0, failed)
    cut = graph.EdgeList(5, edges.i, edges.j, np.where(failed[edges.i] | failed[edges.j], 0.0,
                                                       edges.w))
    with pytest.raises(ValueError, match="cut them first"):  # its link
        Estimator.build(cut, np.array([1.0, 0.0, 1.0, 0.0, 0.0]), 5.0, failed)
    assert Estimator.build(cut, links, 5.0, failed).ones_response.tolist() == [1, 1, 0, 1, 1]
