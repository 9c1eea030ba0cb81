"""Minimax (discounted H-infinity) feedback gain for the error dynamics, paper section 5.2.

Error system (29):  x~+ = A x~ + B u~ + w.   Zero-sum game (35)-(38) with stage reward (37)
r = x~'Q x~ + u'R u - gamma^2 w'w and discount alpha in (0, 1].

**Sign convention (used project-wide).**  u* = -K_e x~ (eq. 45) and w* = -K_w x~ (eq. 46), with
K_e, K_w from (47)-(48).  The hybrid law (31)/(52) therefore reads

    u = u_bar - K_e (x - x_bar),

i.e. eq. (32) with the opposite sign.  The undiscounted error dynamics under the gain are
x~+ = (A - B K_e) x~ + w; ``GareSolution.rho_closed_loop`` is the spectral radius of A - B K_e.

Corrections to the paper (DESIGN.md, "Control"):
* policy evaluation of Alg. 2 keeps the discount:
  P = Q + K_e'R K_e - gamma^2 K_w'K_w + alpha (A - B K_e - K_w)' P (A - B K_e - K_w);
* the second line of (49) is  alpha P B u + (alpha P - gamma^2 I) w + alpha P A x~ = 0;
* policy improvement is the joint solve of (49): [K_e; K_w] = M(P)^{-1} alpha [B I]' P A with
  M(P) = diag(R, -gamma^2 I) + alpha [B I]' P [B I]  (the block matrix of (36)).

"direct" solves (36) as a DARE of the discounted system (sqrt(alpha) A, sqrt(alpha) [B, I]) with the
indefinite input weight diag(R, -gamma^2 I) (scipy.linalg.solve_discrete_are).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = ["GareSolution", "NoSaddlePointError", "RobustGain", "solve_gare",
           "gare_residual", "min_feasible_gamma", "robust_gain", "discounted_lqr"]


class NoSaddlePointError(ValueError):
    """The game (35)-(38) has no saddle point for these weights (Remark 2 fails or no GARE solution).

    Attributes: ``condition`` (which test failed: "(50)", "(51)", "stabilising", "no solution"),
    ``gamma`` (the requested level), ``min_feasible_gamma`` (bisection result, or None).
    """

    def __init__(self, message, condition, gamma, min_feasible_gamma=None):
        super().__init__(message)
        self.condition = condition
        self.gamma = gamma
        self.min_feasible_gamma = min_feasible_gamma


@dataclass
class GareSolution:
    """Solution of the GARE (36) and the saddle-point policies (45)-(48)."""

    P: np.ndarray
    K_e: np.ndarray            # u* = -K_e x~   (m x n)
    K_w: np.ndarray            # w* = -K_w x~   (n x n)
    iterations: int
    residual: float            # ||P - GARE(P)||_F / max(1, ||P||_F)
    cond_50: float             # min eig of I - alpha gamma^-2 P  (> 0 required)
    cond_51: float             # min eig of R + alpha B'PB       (> 0 required)
    rho_closed_loop: float     # spectral radius of A - B K_e (undiscounted)
    rho_game: float            # spectral radius of sqrt(alpha)(A - B K_e - K_w)
    converged: bool
    method: str
    gamma: float
    alpha: float


@dataclass
class RobustGain:
    """Gain chosen by :func:`robust_gain`: u~ = -K x~."""

    K: np.ndarray
    P: np.ndarray
    source: str                # "minimax" | "lqr" | "zero"
    gamma: float | None
    alpha: float
    rho: float                 # spectral radius of A - B K
    reason: str = ""
    cond_50: float | None = None   # margin of (50): min eig of I - alpha gamma^-2 P (minimax only)
    cond_51: float | None = None   # margin of (51): min eig of R + alpha B'PB (minimax only)

    def summary(self) -> dict:
        """The gain's report: source, rho(A - B K), gamma, alpha, the margins of (50)-(51) and why
        a fallback was taken (JSON-able)."""
        return {"source": self.source, "rho": float(self.rho), "gamma": self.gamma,
                "alpha": float(self.alpha), "cond_50": self.cond_50, "cond_51": self.cond_51,
                "reason": self.reason}


def _check_system(A, B, Q, R, gamma=None, alpha=None):
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    if R.ndim == 0:
        R = R.reshape(1, 1)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square, got shape {A.shape}")
    n = A.shape[0]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must have {n} rows (as A), got shape {B.shape}")
    m = B.shape[1]
    if Q.shape != (n, n):
        raise ValueError(f"Q must be {n}x{n}, got shape {Q.shape}")
    if R.shape != (m, m):
        raise ValueError(f"R must be {m}x{m}, got shape {R.shape}")
    for name, M in (("A", A), ("B", B), ("Q", Q), ("R", R)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(Q, Q.T, atol=1e-10 * max(1.0, np.abs(Q).max())):
        raise ValueError("Q must be symmetric")
    if not np.allclose(R, R.T, atol=1e-10 * max(1.0, np.abs(R).max())):
        raise ValueError("R must be symmetric")
    if np.linalg.eigvalsh(Q).min() < -1e-12 * max(1.0, np.abs(Q).max()):
        raise ValueError(f"Q must be positive semi-definite (min eig {np.linalg.eigvalsh(Q).min():.3g})")
    if np.linalg.eigvalsh(R).min() <= 0:
        raise ValueError(f"R must be positive definite (min eig {np.linalg.eigvalsh(R).min():.3g})")
    if gamma is not None and not (np.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma must be a positive number, got {gamma!r}")
    if alpha is not None and not (np.isfinite(alpha) and 0 < alpha <= 1):
        raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
    return A, B, Q, R


def _aug(B, R, gamma):
    """Augmented input [u, w]: B_a = [B I], R_a = diag(R, -gamma^2 I)."""
    n, m = B.shape
    Ba = np.hstack([B, np.eye(n)])
    Ra = np.zeros((m + n, m + n))
    Ra[:m, :m] = R
    Ra[m:, m:] = -gamma ** 2 * np.eye(n)
    return Ba, Ra


def _gains(A, Ba, Ra, P, alpha, m):
    """Joint solve of (49): [K_e; K_w] = (Ra + alpha Ba'PBa)^{-1} alpha Ba'PA   (eqs. 47-48)."""
    M = Ra + alpha * Ba.T @ P @ Ba
    L = np.linalg.solve(M, alpha * Ba.T @ P @ A)
    return L[:m], L[m:]


def gare_residual(A, B, Q, R, gamma, alpha, P) -> float:
    """Relative residual of the GARE (36): ||P - rhs(P)||_F / max(1, ||P||_F)."""
    A, B, Q, R = _check_system(A, B, Q, R, gamma, alpha)
    return _gare_residual(A, B, Q, R, gamma, alpha, P)


def _gare_residual(A, B, Q, R, gamma, alpha, P) -> float:
    Ba, Ra = _aug(B, R, gamma)
    M = Ra + alpha * Ba.T @ P @ Ba
    G = alpha * Ba.T @ P @ A
    rhs = Q + alpha * A.T @ P @ A - G.T @ np.linalg.solve(M, G)
    return float(np.linalg.norm(P - rhs) / max(1.0, np.linalg.norm(P)))


def _rho(M):
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def discounted_lqr(A, B, Q, R, alpha=1.0):
    """Discounted LQR: P = Q + alpha A'PA - alpha^2 A'PB(R + alpha B'PB)^{-1} B'PA; u = -K x."""
    A, B, Q, R = _check_system(A, B, Q, R, None, alpha)
    return _discounted_lqr(A, B, Q, R, alpha)


def _discounted_lqr(A, B, Q, R, alpha):
    s = np.sqrt(alpha)
    P = sla.solve_discrete_are(s * A, s * B, Q, R)
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + alpha * B.T @ P @ B, alpha * B.T @ P @ A)
    return K, P


def _direct(A, B, Q, R, gamma, alpha):
    Ba, Ra = _aug(B, R, gamma)
    s = np.sqrt(alpha)
    P = sla.solve_discrete_are(s * A, s * Ba, Q, Ra)
    return 0.5 * (P + P.T)


def _policy_iteration(A, B, Q, R, gamma, alpha, max_iter, tol, K0):
    n, m = B.shape
    Ba, Ra = _aug(B, R, gamma)
    if K0 is None:
        K_e, _ = _discounted_lqr(A, B, Q, R, alpha)
    else:
        K_e = np.asarray(K0, dtype=float).reshape(m, n)
    K_w = np.zeros((n, n))
    s = np.sqrt(alpha)
    P = None
    for it in range(1, max_iter + 1):
        Acl = A - B @ K_e - K_w
        if _rho(s * Acl) >= 1.0:
            return P, K_e, K_w, it, False, "policy evaluation: sqrt(alpha)(A - B K_e - K_w) not stable"
        # policy evaluation with the discount (corrected Alg. 2, step 1)
        Qcl = Q + K_e.T @ R @ K_e - gamma ** 2 * K_w.T @ K_w
        P = sla.solve_discrete_lyapunov((s * Acl).T, Qcl)
        P = 0.5 * (P + P.T)
        # policy improvement (joint solve of the corrected (49))
        K_e_new, K_w_new = _gains(A, Ba, Ra, P, alpha, m)
        step = max(np.abs(K_e_new - K_e).max(), np.abs(K_w_new - K_w).max())
        scale = max(1.0, np.abs(K_e_new).max(), np.abs(K_w_new).max())
        K_e, K_w = K_e_new, K_w_new
        if step <= tol * scale:
            # one more evaluation so that P matches the final gains
            Acl = A - B @ K_e - K_w
            if _rho(s * Acl) < 1.0:
                Qcl = Q + K_e.T @ R @ K_e - gamma ** 2 * K_w.T @ K_w
                P = sla.solve_discrete_lyapunov((s * Acl).T, Qcl)
                P = 0.5 * (P + P.T)
            return P, K_e, K_w, it, True, ""
    return P, K_e, K_w, max_iter, False, f"no convergence in {max_iter} iterations"


def _analyse(A, B, Q, R, gamma, alpha, P):
    n, m = B.shape
    Ba, Ra = _aug(B, R, gamma)
    K_e, K_w = _gains(A, Ba, Ra, P, alpha, m)
    c50 = float(np.linalg.eigvalsh(np.eye(n) - alpha / gamma ** 2 * P).min())
    c51 = float(np.linalg.eigvalsh(R + alpha * B.T @ P @ B).min())
    rho_g = _rho(np.sqrt(alpha) * (A - B @ K_e - K_w))
    return K_e, K_w, c50, c51, rho_g


def _feasible(A, B, Q, R, gamma, alpha, tol=1e-8):
    """True iff the GARE has a stabilising solution satisfying (50)-(51) and P >= 0."""
    try:
        P = _direct(A, B, Q, R, gamma, alpha)
    except (np.linalg.LinAlgError, ValueError):
        return False
    if not np.all(np.isfinite(P)):
        return False
    if np.linalg.eigvalsh(P).min() < -1e-9 * max(1.0, np.abs(P).max()):
        return False
    try:
        _, _, c50, c51, rho_g = _analyse(A, B, Q, R, gamma, alpha, P)
    except np.linalg.LinAlgError:
        return False
    if _gare_residual(A, B, Q, R, gamma, alpha, P) > 1e-6:
        return False
    return c50 > tol and c51 > tol and rho_g < 1.0


def min_feasible_gamma(A, B, Q, R, alpha, *, rtol=1e-4, gamma_max=1e8) -> float:
    """Smallest gamma (to relative ``rtol``) for which a saddle point exists, by bisection.

    Feasibility (stabilising GARE solution with (50), (51) and P >= 0) is monotone in gamma.
    Returns ``inf`` if even ``gamma_max`` is infeasible.
    """
    A, B, Q, R = _check_system(A, B, Q, R, None, alpha)
    hi = 1.0
    while not _feasible(A, B, Q, R, hi, alpha):
        hi *= 4.0
        if hi > gamma_max:
            return float("inf")
    lo = hi / 4.0 if hi > 1.0 else 0.0
    if lo == 0.0:
        lo = 1e-6
        if _feasible(A, B, Q, R, lo, alpha):
            return lo
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if _feasible(A, B, Q, R, mid, alpha):
            hi = mid
        else:
            lo = mid
    return hi


def solve_gare(A, B, Q, R, gamma, alpha, method="policy_iteration", max_iter=100, tol=1e-12,
               K0=None, check=True) -> GareSolution:
    """Solve the GARE (36) and return the saddle-point gains (47)-(48), u* = -K_e x~ (eq. 45).

    method: "policy_iteration" (Alg. 2 with the discount in the evaluation step; K0 = initial
    K_e, default the discounted LQR gain, K_w0 = 0) or "direct" (DARE on the augmented input).
    With ``check`` (default) a missing saddle point raises :class:`NoSaddlePointError` naming the
    failed condition and the smallest feasible gamma.
    """
    A, B, Q, R = _check_system(A, B, Q, R, gamma, alpha)
    if method not in ("policy_iteration", "direct"):
        raise ValueError(f"method must be 'policy_iteration' or 'direct', got {method!r}")
    return _solve_gare(A, B, Q, R, gamma, alpha, method, max_iter, tol, K0, check)


def _solve_gare(A, B, Q, R, gamma, alpha, method, max_iter=100, tol=1e-12, K0=None, check=True):
    """``solve_gare`` on checked arrays."""
    n, m = B.shape
    P, it, converged, why = None, 0, False, ""
    if method == "direct":
        try:
            P = _direct(A, B, Q, R, gamma, alpha)
            it, converged = 1, bool(np.all(np.isfinite(P)))
        except (np.linalg.LinAlgError, ValueError) as exc:
            why = f"scipy DARE failed: {exc}"
    else:
        try:
            P, _, _, it, converged, why = _policy_iteration(A, B, Q, R, gamma, alpha, max_iter,
                                                            tol, K0)
        except np.linalg.LinAlgError as exc:
            why = f"policy iteration failed: {exc}"

    def fail(condition, detail):
        g = min_feasible_gamma(A, B, Q, R, alpha) if check else None
        msg = (f"no saddle point for gamma={gamma:g}, alpha={alpha:g}: {condition} fails ({detail}); "
               f"smallest feasible gamma ~ {g:.6g}" if g is not None else
               f"no saddle point for gamma={gamma:g}, alpha={alpha:g}: {condition} fails ({detail})")
        raise NoSaddlePointError(msg, condition, gamma, g)

    if P is None or not np.all(np.isfinite(P)):
        if check:
            fail("no solution", why or "non-finite P")
        P = np.full((n, n), np.nan)
        return GareSolution(P, np.full((m, n), np.nan), np.full((n, n), np.nan), it, np.inf,
                            -np.inf, -np.inf, np.inf, np.inf, False, method, gamma, alpha)
    K_e, K_w, c50, c51, rho_g = _analyse(A, B, Q, R, gamma, alpha, P)
    res = _gare_residual(A, B, Q, R, gamma, alpha, P)
    sol = GareSolution(P, K_e, K_w, it, res, c50, c51, _rho(A - B @ K_e), rho_g,
                       bool(converged and res < 1e-6), method, gamma, alpha)
    if check:
        if c50 <= 0:
            fail("(50) I - alpha gamma^-2 P > 0", f"min eig {c50:.3g}")
        if c51 <= 0:
            fail("(51) R + alpha B'PB > 0", f"min eig {c51:.3g}")
        if rho_g >= 1.0 or not sol.converged:
            fail("stabilising", why or f"rho(sqrt(alpha)(A-BK_e-K_w)) = {rho_g:.4g}, residual {res:.2g}")
        if np.linalg.eigvalsh(P).min() < -1e-9 * max(1.0, np.abs(P).max()):
            fail("P >= 0", f"min eig {np.linalg.eigvalsh(P).min():.3g}")
    return sol


def robust_gain(A, B, Q, R, alpha, gamma=None, *, factor=1.5, max_tries=8) -> RobustGain:
    """Default error-feedback gain for one cell: u~ = -K x~  (two scipy DAREs when the first gamma
    works, ~1 ms each with one BLAS thread; multi-threaded OpenBLAS makes each 10-80 ms on a busy
    machine, so callers set OPENBLAS_NUM_THREADS=1 as evaluate.py does).

    gamma=None: start from gamma = factor x gamma_lb with the cheap lower bound
    gamma_lb = sqrt(alpha lambda_max(P_LQR,alpha)) (the game's P dominates the discounted LQR's,
    so (50) needs gamma^2 > alpha lambda_max(P)), and grow it by ``factor`` until a saddle point
    exists (so gamma <= factor x min feasible gamma x factor).  Uses the minimax gain (direct GARE)
    if it gives rho(A - B K_e) < 1; otherwise falls back to the undiscounted LQR gain (alpha = 1)
    and says why in ``reason``. When even the LQR's DARE has no stabilising solution (a cell
    whose (A, B) is not stabilisable, e.g. a car at zero speed cannot steer its heading), the gain
    is K = 0 (source "zero", P = Q): the tube then grows with A itself, which the tightening
    accounts for, and the controller never sees an exception.
    """
    A, B, Q, R = _check_system(A, B, Q, R, gamma, alpha)
    reason = ""
    tries = [gamma] if gamma is not None else None
    if tries is None:
        try:
            _, P_lqr = _discounted_lqr(A, B, Q, R, alpha)
        except np.linalg.LinAlgError as exc:
            return _zero_gain(A, B, Q, alpha, f"discounted LQR failed: {exc}")
        g_lb = np.sqrt(alpha * max(np.linalg.eigvalsh(P_lqr).max(), 1e-12))
        tries = [g_lb * factor ** (k + 1) for k in range(max_tries)]
    for g in tries:
        try:
            sol = _solve_gare(A, B, Q, R, g, alpha, "direct", check=False)
        except np.linalg.LinAlgError as exc:
            reason = f"minimax failed: {exc}"
            continue
        if not (sol.converged and sol.cond_50 > 0 and sol.cond_51 > 0 and sol.rho_game < 1):
            reason = f"no saddle point at gamma={g:.4g}"
            continue
        if sol.rho_closed_loop < 1:
            return RobustGain(sol.K_e, sol.P, "minimax", g, alpha, sol.rho_closed_loop,
                              cond_50=float(sol.cond_50), cond_51=float(sol.cond_51))
        reason = f"minimax gain at gamma={g:.4g} gives rho(A-BK_e)={sol.rho_closed_loop:.4g} >= 1"
        break
    try:
        K, P = _discounted_lqr(A, B, Q, R, 1.0)
    except np.linalg.LinAlgError as exc:
        return _zero_gain(A, B, Q, alpha, f"{reason}; LQR failed: {exc}" if reason else f"LQR failed: {exc}")
    return RobustGain(K, P, "lqr", None, 1.0, _rho(A - B @ K), reason)


def _zero_gain(A, B, Q, alpha, reason) -> RobustGain:
    """The last resort of :func:`robust_gain`: no error feedback (K = 0)."""
    return RobustGain(np.zeros((B.shape[1], A.shape[0])), Q.copy(), "zero", None, alpha, _rho(A), reason)
