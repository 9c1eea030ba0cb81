"""Minimax GARE (eqs. 35-51, Alg. 2): residual, cross-checks, saddle point, bad input."""
import numpy as np
import pytest

from agents.abstraction.control.minimax import (NoSaddlePointError, gare_residual, min_feasible_gamma,
                                        robust_gain, solve_gare)


def random_system(seed, n=3, m=2):
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    L = rng.standard_normal((n, n))
    Q = L @ L.T + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.5, 2.0, m))
    return A, B, Q, R


def feasible_gamma(A, B, Q, R, alpha):
    return 2.0 * min_feasible_gamma(A, B, Q, R, alpha, rtol=1e-3)


def vehicle_cell(theta=0.3, v=0.8, dt=0.05):
    A = np.eye(3) + dt * np.array([[0, 0, -v * np.sin(theta)], [0, 0, v * np.cos(theta)], [0, 0, 0]])
    B = dt * np.array([[np.cos(theta), 0], [np.sin(theta), 0], [0, v]])
    return A, B


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("alpha", [0.6, 0.95, 1.0])
def test_pi_and_direct_agree_with_small_residual(seed, alpha):
    A, B, Q, R = random_system(seed)
    g = feasible_gamma(A, B, Q, R, alpha)
    pi = solve_gare(A, B, Q, R, g, alpha, method="policy_iteration")
    di = solve_gare(A, B, Q, R, g, alpha, method="direct")
    for s in (pi, di):
        assert s.converged
        assert s.residual < 1e-9
        assert gare_residual(A, B, Q, R, g, alpha, s.P) < 1e-9
        assert s.cond_50 > 0 and s.cond_51 > 0
    scale = np.abs(di.P).max()
    assert np.abs(pi.P - di.P).max() <= 1e-8 * scale
    assert np.abs(pi.K_e - di.K_e).max() <= 1e-8 * max(1, np.abs(di.K_e).max())
    assert np.abs(pi.K_w - di.K_w).max() <= 1e-8 * max(1, np.abs(di.K_w).max())


@pytest.mark.parametrize("seed", range(4))
def test_quantecon_robust_rule_agrees(seed):
    """QuantEcon RBLQ: min_u max_w sum beta^t (x'R_qe x + u'Q_qe u - beta theta w'w),
    x+ = A x + B u + C w, u = -F x, w = K x.  Map: R_qe = Q, Q_qe = R, C = I, beta = alpha,
    beta*theta = gamma^2, so F = K_e and K = -K_w."""
    qe = pytest.importorskip("quantecon")
    A, B, Q, R = random_system(seed)
    alpha = 0.9
    g = feasible_gamma(A, B, Q, R, alpha)
    s = solve_gare(A, B, Q, R, g, alpha)
    F, K, P = qe.RBLQ(R, Q, A, B, np.eye(3), alpha, g ** 2 / alpha).robust_rule()
    assert np.abs(P - s.P).max() <= 1e-7 * np.abs(P).max()
    assert np.abs(F - s.K_e).max() <= 1e-7 * max(1, np.abs(F).max())
    assert np.abs(-K - s.K_w).max() <= 1e-7 * max(1, np.abs(K).max())


def game_value(A, B, Q, R, gamma, alpha, K_u, K_w, x0):
    """V(x0) = sum alpha^k r(x_k, u_k, w_k) with u = -K_u x, w = -K_w x (a discounted Lyapunov sum)."""
    import scipy.linalg as sla
    Acl = A - B @ K_u - K_w
    Qcl = Q + K_u.T @ R @ K_u - gamma ** 2 * K_w.T @ K_w
    assert np.max(np.abs(np.linalg.eigvals(np.sqrt(alpha) * Acl))) < 1
    Pv = sla.solve_discrete_lyapunov(np.sqrt(alpha) * Acl.T, Qcl)
    return float(x0 @ Pv @ x0)


@pytest.mark.parametrize("seed", range(4))
def test_saddle_point_inequality_39(seed):
    A, B, Q, R = random_system(seed)
    alpha = 0.9
    g = feasible_gamma(A, B, Q, R, alpha)
    s = solve_gare(A, B, Q, R, g, alpha)
    rng = np.random.default_rng(100 + seed)
    x0 = rng.standard_normal(3)
    v_star = game_value(A, B, Q, R, g, alpha, s.K_e, s.K_w, x0)
    assert v_star == pytest.approx(float(x0 @ s.P @ x0), rel=1e-8)
    for _ in range(10):
        dKe = 0.05 * rng.standard_normal(s.K_e.shape)
        dKw = 0.05 * rng.standard_normal(s.K_w.shape)
        # V(u*, w) <= V(u*, w*) <= V(u, w*)
        assert game_value(A, B, Q, R, g, alpha, s.K_e, s.K_w + dKw, x0) <= v_star + 1e-9 * abs(v_star)
        assert game_value(A, B, Q, R, g, alpha, s.K_e + dKe, s.K_w, x0) >= v_star - 1e-9 * abs(v_star)


def test_sign_convention_closed_loop():
    A, B, Q, R = random_system(3)
    g = feasible_gamma(A, B, Q, R, 1.0)
    s = solve_gare(A, B, Q, R, g, 1.0)
    rho = np.max(np.abs(np.linalg.eigvals(A - B @ s.K_e)))
    assert s.rho_closed_loop == pytest.approx(rho)
    assert rho < 1  # u = -K_e x stabilises (undiscounted game with alpha = 1)
    assert np.max(np.abs(np.linalg.eigvals(A + B @ s.K_e))) > rho  # the other sign is worse here


def test_paper_vehicle_values_raise_and_report_gamma():
    A, B = vehicle_cell()
    Q, R = np.diag([1000.0, 1200.0, 1500.0]), 5 * np.eye(2)
    with pytest.raises(NoSaddlePointError) as ei:
        solve_gare(A, B, Q, R, 5.0, 0.025)
    err = ei.value
    assert "(50)" in str(err)
    assert err.condition.startswith("(50)")
    g = err.min_feasible_gamma
    assert np.isfinite(g) and g > 5.0
    assert f"{g:.4g}"[:3] in str(err)
    ok = solve_gare(A, B, Q, R, g * 1.01, 0.025)
    assert ok.cond_50 > 0
    with pytest.raises(NoSaddlePointError):
        solve_gare(A, B, Q, R, g * 0.99, 0.025)


def test_robust_gain_picks_stabilising_gain():
    A, B = vehicle_cell()
    Q, R = np.diag([1000.0, 1200.0, 1500.0]), 5 * np.eye(2)
    for alpha in (0.025, 0.9):
        rg = robust_gain(A, B, Q, R, alpha)
        assert rg.source in ("minimax", "lqr")
        assert rg.rho == pytest.approx(np.max(np.abs(np.linalg.eigvals(A - B @ rg.K))))
        assert rg.rho < 1
        if rg.source == "minimax":
            assert rg.gamma > min_feasible_gamma(A, B, Q, R, alpha, rtol=1e-3)
            # the reported margins of (50)-(51) are those of the game at this gamma
            P = rg.P
            c50 = np.linalg.eigvalsh(np.eye(3) - alpha * P / rg.gamma ** 2).min()
            c51 = np.linalg.eigvalsh(R + alpha * B.T @ P @ B).min()
            assert rg.cond_50 == pytest.approx(c50, rel=1e-6) and rg.cond_50 > 0
            assert rg.cond_51 == pytest.approx(c51, rel=1e-6) and rg.cond_51 > 0
        summary = rg.summary()
        assert summary["source"] == rg.source and summary["rho"] == pytest.approx(rg.rho)


def test_robust_gain_falls_back_to_lqr():
    # an unstable mode that the strongly discounted game does not bother to stabilise
    A = np.array([[1.3, 0.0], [0.0, 1.2]])
    B = np.array([[0.01], [1.0]])
    rg = robust_gain(A, B, np.eye(2), np.eye(1), 0.2)
    assert rg.source == "lqr" and rg.rho < 1 and rg.reason
    assert rg.summary()["cond_50"] is None and "rho" in rg.summary()["reason"]


@pytest.mark.parametrize("bad", [
    dict(A=np.ones((2, 3))), dict(B=np.ones((3, 2))), dict(Q=np.eye(3)), dict(R=np.eye(3)),
    dict(A=np.array([[np.nan, 0], [0, 1.0]])), dict(Q=-np.eye(2)), dict(R=-np.eye(1)),
    dict(gamma=0.0), dict(gamma=-1.0), dict(alpha=0.0), dict(alpha=1.5), dict(alpha=np.nan),
])
def test_bad_input_raises_value_error(bad):
    kw = dict(A=np.eye(2), B=np.ones((2, 1)), Q=np.eye(2), R=np.eye(1), gamma=10.0, alpha=0.9)
    kw.update(bad)
    with pytest.raises(ValueError):
        solve_gare(**kw)


def test_robust_gain_of_an_unstabilisable_cell_is_zero_and_says_why():
    # the first state is unstable and no input reaches it: no DARE has a stabilising solution
    A = np.diag([1.5, 0.9])
    B = np.array([[0.0], [1.0]])
    g = robust_gain(A, B, np.eye(2), np.eye(1), alpha=0.9)
    assert g.source == "zero" and "failed" in g.reason
    np.testing.assert_array_equal(g.K, np.zeros((1, 2)))
    assert g.rho == pytest.approx(1.5)
