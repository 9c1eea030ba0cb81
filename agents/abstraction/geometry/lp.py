"""The one LP wrapper of the abstraction: min c.x s.t. A x <= b (optionally Aeq x = beq).

Back-ends: "daqp" (fast, default; DAQP's dual active-set solver with H = None solves the LP) and
"highs" (scipy.optimize.linprog with HiGHS, for cross-checks).  Measured on the shared 2-core
machine: a 6-variable, 30-row Chebyshev LP costs ~15 us with DAQP and ~1-2 ms with linprog.

Every call increments ``COUNTER["lps"]`` so callers (CellComplex.stats) can count LPs.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np

COUNTER = {"lps": 0}
BACKENDS = ("daqp", "highs")
_BIG = 1e30


@dataclass
class LPResult:
    x: np.ndarray | None
    fun: float
    status: str   # "optimal" | "infeasible" | "unbounded" | "error"


def linprog(c, A, b, Aeq=None, beq=None, bounds_abs: float = 1e9, backend: str = "daqp") -> LPResult:
    """Solve min c.x s.t. A x <= b, Aeq x = beq, |x_i| <= bounds_abs (keeps LPs bounded)."""
    c = np.asarray(c, dtype=float)
    A = np.asarray(A, dtype=float).reshape(-1, c.size)
    b = np.asarray(b, dtype=float).reshape(-1)
    COUNTER["lps"] += 1
    if backend == "daqp":
        n = c.size
        rows, up, lo = [A], [b], [np.full(b.size, -_BIG)]
        if Aeq is not None:
            Aeq = np.asarray(Aeq, dtype=float).reshape(-1, n)
            beq = np.asarray(beq, dtype=float).reshape(-1)
            rows.append(Aeq); up.append(beq); lo.append(beq)
        Af = np.vstack(rows)
        # simple bounds first (DAQP: leading entries of bupper/blower beyond A's rows are bounds)
        bu = np.concatenate([np.full(n, bounds_abs), *up])
        bl = np.concatenate([np.full(n, -bounds_abs), *lo])
        sense = np.zeros(bu.size, dtype=np.int32)
        if Aeq is not None:
            sense[n + A.shape[0]:] = 5
        x, fval, flag, _ = daqp.solve(None, c, Af, bu, bl, sense)
        if flag == 1 or flag == 2:
            return LPResult(np.asarray(x), float(fval), "optimal")
        if flag == -1:
            return LPResult(None, np.inf, "infeasible")
        if flag == -3:
            return LPResult(None, -np.inf, "unbounded")
        return _highs(c, A, b, Aeq, beq, bounds_abs)   # rare numerical trouble: ask the second back-end
    if backend == "highs":
        return _highs(c, A, b, Aeq, beq, bounds_abs)
    raise ValueError(f"unknown LP backend {backend!r}; expected one of {BACKENDS}")


def _highs(c, A, b, Aeq, beq, bounds_abs) -> LPResult:
    from scipy.optimize import linprog as _lp
    res = _lp(c, A_ub=A if A.size else None, b_ub=b if A.size else None, A_eq=Aeq, b_eq=beq,
              bounds=[(-bounds_abs, bounds_abs)] * c.size, method="highs")
    if res.status == 0:
        return LPResult(res.x, float(res.fun), "optimal")
    if res.status == 2:
        return LPResult(None, np.inf, "infeasible")
    if res.status == 3:
        return LPResult(None, -np.inf, "unbounded")
    return LPResult(None, np.nan, "error")


def chebyshev_ball(A, b, Aeq=None, beq=None, r_max: float = 1e6, backend: str = "daqp",
                   norms=None) -> tuple[np.ndarray | None, float]:
    """Largest ball {centre + r w : ||w|| <= 1} inside {A z <= b} (within Aeq z = beq if given).

    max r s.t. a_i z + ||a_i|| r <= b_i, 0 <= r <= r_max.  `norms` overrides ||a_i|| (used for the
    in-facet radius, where the projected row norms are needed).  Returns (centre, radius); radius
    is -inf when infeasible.  A radius <= tol means empty or not full-dimensional.
    """
    A = np.asarray(A, dtype=float)
    d = A.shape[1]
    nrm = np.linalg.norm(A, axis=1) if norms is None else np.asarray(norms, dtype=float)
    Ac = np.vstack([np.hstack([A.reshape(-1, d), nrm.reshape(-1, 1)]), np.r_[np.zeros(d), 1.0]])
    bc = np.r_[np.asarray(b, dtype=float).reshape(-1), r_max]   # r <= r_max; r < 0 means infeasible
    c = np.zeros(d + 1); c[-1] = -1.0
    Aeq_c = None
    if Aeq is not None:
        Aeq = np.asarray(Aeq, dtype=float).reshape(-1, d)
        Aeq_c = np.hstack([Aeq, np.zeros((Aeq.shape[0], 1))])
    res = linprog(c, Ac, bc, Aeq_c, beq, backend=backend)
    if res.status != "optimal":
        return None, -np.inf
    return res.x[:d], float(res.x[d])


def redundant_rows(A, b) -> np.ndarray:
    """DAQP's minrep: boolean mask of rows it finds (strongly) redundant.

    Fast filter only: it keeps duplicates, scaled copies and weakly redundant rows, and is
    meaningless when the set is empty (check emptiness first).
    """
    COUNTER["lps"] += 1
    return np.asarray(daqp.minrep(np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(b, dtype=float))).astype(bool)


_C_CACHE: dict[int, np.ndarray] = {}
_LO_CACHE: dict[int, np.ndarray] = {}


def chebyshev_form(A, b, r_max: float = 1e6, norms=None) -> tuple[np.ndarray, np.ndarray]:
    """Rows [a_i, ||a_i||] and r <= r_max, ready for :func:`chebyshev_ball_form` (hot paths);
    `norms` (precomputed ||a_i||) skips the norm computation."""
    A = np.asarray(A, dtype=float)
    d = A.shape[1]
    Ac = np.empty((A.shape[0] + 1, d + 1))
    Ac[:-1, :d] = A
    Ac[:-1, d] = np.linalg.norm(A, axis=1) if norms is None else norms
    Ac[-1, :d] = 0.0
    Ac[-1, d] = 1.0
    bc = np.empty(A.shape[0] + 1)
    bc[:-1] = b
    bc[-1] = r_max
    return Ac, bc


def chebyshev_ball_form(Ac: np.ndarray, bc: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Chebyshev ball of a set given in :func:`chebyshev_form` (DAQP, minimal overhead; bounded sets)."""
    COUNTER["lps"] += 1
    k, m = Ac.shape[1], Ac.shape[0]
    c = _C_CACHE.get(k)
    if c is None:
        c = _C_CACHE[k] = np.zeros(k)
        c[-1] = -1.0
    lo = _LO_CACHE.get(m)
    if lo is None:
        lo = _LO_CACHE[m] = np.full(m, -_BIG)
    x, _, flag, _ = daqp.solve(None, c, Ac, bc, lo)
    if flag == 1 or flag == 2:
        return np.asarray(x[:-1]), float(x[-1])
    if flag == -1:
        return None, -np.inf
    COUNTER["lps"] -= 1
    return chebyshev_ball(Ac[:-1, :-1], bc[:-1], r_max=bc[-1], backend="highs", norms=Ac[:-1, -1])


def chebyshev_ball_eq(A, b, norms, a_eq, b_eq, r_max: float = 1e6) -> tuple[np.ndarray | None, float]:
    """Chebyshev ball inside the hyperplane a_eq z = b_eq: max r s.t. A z + norms r <= b
    (norms: the rows' norms projected onto the hyperplane).  DAQP directly (hot path)."""
    COUNTER["lps"] += 1
    A = np.asarray(A, dtype=float)
    m, d = A.shape
    Ac = np.empty((m + 2, d + 1))
    Ac[:m, :d] = A
    Ac[:m, d] = norms
    Ac[m, :d] = 0.0
    Ac[m, d] = 1.0
    Ac[m + 1, :d] = a_eq
    Ac[m + 1, d] = 0.0
    bu = np.empty(m + 2); bu[:m] = b; bu[m] = r_max; bu[m + 1] = b_eq
    bl = np.full(m + 2, -_BIG); bl[m + 1] = b_eq
    sense = np.zeros(m + 2, dtype=np.int32); sense[m + 1] = 5
    c = np.zeros(d + 1); c[d] = -1.0
    x, _, flag, _ = daqp.solve(None, c, Ac, bu, bl, sense)
    if flag == 1 or flag == 2:
        return np.asarray(x[:d]), float(x[d])
    if flag == -1:
        return None, -np.inf
    COUNTER["lps"] -= 1
    return chebyshev_ball(A, b, Aeq=np.asarray(a_eq, float)[None, :], beq=[b_eq], r_max=r_max,
                          backend="highs", norms=norms)
