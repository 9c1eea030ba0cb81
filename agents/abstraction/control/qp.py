"""One small wrapper around the QP solvers used by the transition controller.

Problem form (dense, convex):

    minimise    0.5 v' H v + f' v
    subject to  A v <= b,   lb <= v <= ub.

Back-ends (``solver``, checked by :func:`check_solver`): ``"daqp"`` (dual active-set, fast for the
small condensed QPs of tube-MPC; the default, called directly) and every solver ``qpsolvers``
finds installed -- OSQP, ProxQP, Clarabel, PIQP, HiGHS here -- through ``qpsolvers.solve_problem``
(:func:`_solve_qpsolvers`: tight tolerances, the solver's own status mapped to the statuses below,
infeasibility decided as its docstring says).  ``benchmarks/control.py --solvers`` measures them
side by side.

:class:`DenseQP` holds a QP whose H and A are fixed while f, b, lb, ub change (the condensed
tube-MPC QP of one mode sequence, re-solved every control step): with DAQP it keeps one solver
workspace, so the factorisation of H and the constraint transform are done once (a one-shot
``daqp.solve`` spends ~90% of its time there), and hands DAQP the least-distance form it would
compute itself, by one triangular solve (its own transform runs in plain loops); each solve starts
from an empty active set, as a one-shot solve does (a warm start from the previous active set was
tried and rejected: DAQP 0.11 then reported "optimal" for an infeasible QP; and a re-solve from
the measured state, started from the previous step's working set shifted, ran 77 iterations
instead of 82 on parking's trajectory: its rollout enters other cells, and each active row the
guess misses costs several).

Every status check of the control code goes through :class:`QPResult.status`, one of
``"optimal"``, ``"infeasible"``, ``"unbounded"``, ``"max_iter"``, ``"inaccurate"``, ``"error"``.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

_INF = 1e30  # DAQP's infinity

_DAQP_STATUS = {1: "optimal", 2: "optimal", -1: "infeasible", -2: "error", -3: "unbounded",
                -4: "max_iter", -5: "error", -6: "error"}


@dataclass
class QPResult:
    """Outcome of one QP solve.  ``x`` is None unless ``status == "optimal"``."""

    status: str
    x: np.ndarray | None
    objective: float
    iterations: int
    solver: str
    solve_time: float              # wall-clock seconds of the wrapper call
    raw_status: object = None
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "optimal"


def _as_problem(H, f, A, b, lb, ub):
    H = np.ascontiguousarray(H, dtype=float)
    f = np.ascontiguousarray(f, dtype=float).ravel()
    nv = f.size
    if H.shape != (nv, nv):
        raise ValueError(f"H has shape {H.shape}, expected {(nv, nv)}")
    if A is None:
        A = np.zeros((0, nv))
        b = np.zeros(0)
    A = np.ascontiguousarray(A, dtype=float).reshape(-1, nv)
    b = np.ascontiguousarray(b, dtype=float).ravel()
    if b.size != A.shape[0]:
        raise ValueError(f"b has {b.size} entries for {A.shape[0]} rows of A")
    lb = np.full(nv, -np.inf) if lb is None else np.asarray(lb, dtype=float).ravel()
    ub = np.full(nv, np.inf) if ub is None else np.asarray(ub, dtype=float).ravel()
    if lb.size != nv or ub.size != nv:
        raise ValueError("lb/ub must have one entry per variable")
    return H, f, A, b, lb, ub


def _daqp_bounds(b, lb, ub):
    """DAQP's stacked bounds: simple bounds on v first, then the rows of A (upper only)."""
    bupper = np.concatenate([np.minimum(ub, _INF), np.minimum(b, _INF)])
    blower = np.concatenate([np.maximum(lb, -_INF), np.full(b.size, -_INF)])
    return bupper, blower


def _solve_daqp(H, f, A, b, lb, ub, x0):
    import daqp

    bupper, blower = _daqp_bounds(b, lb, ub)
    sense = np.zeros(bupper.size, dtype=np.int32)
    kw = {}
    if x0 is not None:
        kw["primal_start"] = np.asarray(x0, dtype=float)
    x, fval, flag, info = daqp.solve(H, f, A, bupper, blower, sense, **kw)
    status = _DAQP_STATUS.get(int(flag), "error")
    return status, (np.array(x) if status == "optimal" else None), float(fval), \
        int(info.get("iterations", -1)), int(flag)


def installed_solvers() -> tuple:
    """The QP solvers usable by name here: ``"daqp"`` (the direct path) and every solver that
    ``qpsolvers`` finds installed (``qpsolvers.available_solvers``; DAQP is never routed through
    it)."""
    global _INSTALLED
    if _INSTALLED is None:
        try:
            import qpsolvers
            others = sorted(set(qpsolvers.available_solvers) - {"daqp"})
        except ImportError:
            others = []
        _INSTALLED = ("daqp", *others)
    return _INSTALLED


_INSTALLED = None


def check_solver(solver: str) -> str:
    """``solver`` if it is installed (:func:`installed_solvers`), else a ValueError naming the
    installed ones.  ``"daqp"`` is checked without importing qpsolvers."""
    if solver == "daqp" or (isinstance(solver, str) and solver in installed_solvers()):
        return solver
    raise ValueError(f"unknown or uninstalled QP solver {solver!r}; installed: "
                     f"{', '.join(installed_solvers())}")


# Per-solver settings of the qpsolvers path, chosen on the recorded QPs of
# ``benchmarks/control.py --solvers`` so that the inputs agree with DAQP's (an active-set solver,
# exact up to rounding; HiGHS without regularisation agrees with it to 5e-11) within 1e-6 of the
# input range.  The swing-up's trajectory QP is flat: its objective changes by ~1e-16 relative
# for a 1e-5 change of the inputs, so the interior-point and proximal solvers stop on the duality
# gap at tolerances near rounding.  PIQP: eps 1e-9 / 1e-10 left 8e-4 there and 4e-6 on the
# transition QPs, 1e-12 / 1e-14 under 1e-7.  Clarabel also with a smaller static regularisation
# (1e-8 left 1e-5; gap tolerances of 1e-12 ended "almost solved").  HiGHS with its QP
# regularisation at 1e-12 (its default 1e-7 left 2e-7 on the transition QPs, 1e-5 on the
# swing-up).  OSQP is polished (exact once its active set is right; 1e-9 without polishing took up
# to 200000 iterations) and capped at 20000 iterations, reported "max_iter" past them: 11 of the
# transition QPs, whose soft-terminal slack weighs 1e5 (10 of them still at 200000).  ProxQP
# reports the cell-constrained swing-up QP primal infeasible with its preconditioner and 5
# transition QPs infeasible without it; it keeps it.
_SETTINGS = {
    "osqp": dict(eps_abs=1e-6, eps_rel=1e-6, polishing=True, polish_refine_iter=10,
                 max_iter=20000, eps_prim_inf=1e-9, eps_dual_inf=1e-9),
    "proxqp": dict(eps_abs=1e-9, eps_rel=0.0, check_duality_gap=True, eps_duality_gap_abs=1e-9,
                   eps_duality_gap_rel=0.0),
    "piqp": dict(eps_abs=1e-12, eps_rel=1e-14, check_duality_gap=True, eps_duality_gap_abs=1e-12,
                 eps_duality_gap_rel=1e-14),
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-14, tol_feas=1e-12, tol_ktratio=1e-10,
                     static_regularization_constant=1e-12),
    "highs": dict(qp_regularization_value=1e-12),
}

# The solvers' own status names (OSQP's ``info.status``, Clarabel's ``SolverStatus``, PIQP's
# ``Status``, ProxQP's ``QPSolverOutput``), lower-cased, letters only, solver prefix dropped.
_NAMED_STATUS = {
    "solved": "optimal",
    "solvedinaccurate": "inaccurate", "almostsolved": "inaccurate",
    "primalinfeasible": "infeasible", "primalinfeasibleinaccurate": "infeasible",
    "almostprimalinfeasible": "infeasible", "solvedclosestprimalfeasible": "infeasible",
    "dualinfeasible": "unbounded", "dualinfeasibleinaccurate": "unbounded",
    "almostdualinfeasible": "unbounded",
    "maximumiterationsreached": "max_iter", "maxiterations": "max_iter", "maxiterreached": "max_iter",
    "maxtime": "max_iter", "runtimelimitreached": "max_iter", "timelimitreached": "max_iter",
}


def _own_status(solution):
    """(status, raw) from the solver's own status as qpsolvers keeps it in ``solution.extras``
    (``extras["status"]`` for Clarabel, ``extras["info"].status`` for OSQP, PIQP and ProxQP), or
    (None, None) where it keeps none (HiGHS)."""
    extras = getattr(solution, "extras", None) or {}
    raw = extras.get("status")
    if raw is None and "info" in extras:
        raw = getattr(extras["info"], "status", None)
    if raw is None:
        return None, None
    name = re.sub("[^a-z]", "", str(raw).rsplit(".", 1)[-1].lower())
    for prefix in ("piqp", "proxqp", "osqp"):
        name = name.removeprefix(prefix)
    return _NAMED_STATUS.get(name, "error"), str(raw)


def _violation(x, A, b, lb, ub, Aeq=None, beq=None):
    """Largest violation of ``A x <= b``, ``lb <= x <= ub`` (and ``Aeq x = beq``) at x."""
    v = max(0.0, float(np.max(lb - x, initial=0)), float(np.max(x - ub, initial=0)))
    if A.shape[0]:
        v = max(v, float(np.max(A @ x - b)))
    if Aeq is not None and Aeq.shape[0]:
        v = max(v, float(np.max(np.abs(Aeq @ x - beq))))
    return v


def _feas_tol(b, lb, ub, beq=None):
    """Primal feasibility tolerance: 1e-6 times the largest finite right-hand side (at least 1)."""
    scale = [1.0] + [float(np.max(np.abs(v[np.isfinite(v)]), initial=0))
                     for v in (b, lb, ub, beq) if v is not None]
    return 1e-6 * max(scale)


def _phase1_infeasible(A, b, lb, ub, Aeq=None, beq=None) -> bool:
    """Whether the constraints admit no point: the phase-1 LP min 1's s.t. A v - s <= b, s >= 0,
    (Aeq v = beq), lb <= v <= ub (``scipy.optimize.linprog``, HiGHS) has a value above
    :func:`_feas_tol` or no solution."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    nv, nr = lb.size, A.shape[0]
    A_ub = sp.hstack([sp.csr_matrix(A), -sp.eye(nr)], format="csr") if nr else None
    A_eq = None if Aeq is None or not Aeq.shape[0] else \
        sp.hstack([sp.csr_matrix(Aeq), sp.csr_matrix((Aeq.shape[0], nr))], format="csr")
    bounds = np.column_stack([np.concatenate([lb, np.zeros(nr)]),
                              np.concatenate([ub, np.full(nr, np.inf)])])
    bounds = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
              for lo, hi in bounds]
    res = linprog(np.concatenate([np.zeros(nv), np.ones(nr)]), A_ub=A_ub, b_ub=b if nr else None,
                  A_eq=A_eq, b_eq=beq if A_eq is not None else None, bounds=bounds, method="highs")
    return res.status == 2 or (res.status == 0 and res.fun > _feas_tol(b, lb, ub, beq))


def _prefers_sparse(solver) -> bool:
    """Whether qpsolvers takes only sparse (CSC) matrices for ``solver`` (it then gets them; a
    solver with a dense back-end gets numpy arrays for the dense condensed QPs)."""
    import qpsolvers

    return solver not in qpsolvers.dense_solvers


def _is_sparse(*mats) -> bool:
    import scipy.sparse as sp

    return any(sp.issparse(M) for M in mats)


def _as_solver_matrix(M, sparse):
    import scipy.sparse as sp

    if sparse:
        return M if sp.issparse(M) else sp.csc_matrix(M)
    return M.toarray() if sp.issparse(M) else M


def _solve_qpsolvers(solver, H, f, A, b, lb, ub, x0, Aeq=None, beq=None, mats=None):
    """One solve through ``qpsolvers.solve_problem`` with ``_SETTINGS[solver]``.

    ``mats``: (P, G) already in the solver's format (:class:`DenseQP` converts H and A once).
    Rows of A with b = +inf are dropped.  The status is the solver's own (:func:`_own_status`),
    and a solution it calls optimal must meet the constraints to :func:`_feas_tol` (else
    "inaccurate").  Where qpsolvers keeps no status (HiGHS) and no solution was found, the
    phase-1 LP (:func:`_phase1_infeasible`) decides between "infeasible" and "error"; a found
    solution is checked as an optimal one is."""
    import warnings

    import qpsolvers

    P, G = mats if mats is not None else (
        _as_solver_matrix(H, _prefers_sparse(solver)), _as_solver_matrix(A, _prefers_sparse(solver)))
    keep = np.isfinite(b)
    if not keep.all():
        G, A, b = G[keep], A[keep], b[keep]
    finite_box = np.isfinite(lb).any() or np.isfinite(ub).any()
    problem = qpsolvers.Problem(P, f, G if b.size else None, b if b.size else None, Aeq, beq,
                                lb if finite_box else None, ub if finite_box else None)
    with warnings.catch_warnings():   # qpsolvers warns on every failed solve and ignored warm start
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(problem, solver=solver,
                                      initvals=None if x0 is None else np.asarray(x0, float),
                                      **_SETTINGS.get(solver, {}))
    status, raw = _own_status(sol)
    x = None if sol.x is None else np.asarray(sol.x, dtype=float)
    found = bool(sol.found) and x is not None and np.isfinite(x).all()
    if status is None:
        status = "optimal" if found else None
    if status == "optimal":
        if not found:
            status = "error"
        elif _violation(x, A, b, lb, ub, Aeq, beq) > _feas_tol(b, lb, ub, beq):
            status = "inaccurate"
    elif status is None:
        status = "infeasible" if _phase1_infeasible(A, b, lb, ub, Aeq, beq) else "error"
    iters = getattr(sol.extras.get("info"), "iter", -1) if isinstance(sol.extras, dict) else -1
    obj = float(0.5 * x @ (H @ x) + f @ x) if status == "optimal" else np.inf   # as DAQP's fval
    return status, (x if status == "optimal" else None), obj, int(iters if iters is not None else -1), \
        raw if raw is not None else bool(sol.found)


def solve_qp(H, f, A=None, b=None, lb=None, ub=None, *, solver: str = "daqp", x0=None,
             Aeq=None, beq=None, mats=None) -> QPResult:
    """Solve ``min 0.5 v'Hv + f'v  s.t.  A v <= b, lb <= v <= ub`` (and ``Aeq v = beq``, not on
    the DAQP path) and report a checked status.

    ``solver``: ``"daqp"`` (default, direct) or any of :func:`installed_solvers` (through
    ``qpsolvers``, see :func:`_solve_qpsolvers` for how its status is decided); an unknown or
    uninstalled name raises ValueError naming the installed ones.  H and A may be scipy sparse
    matrices on the qpsolvers path.  ``x0`` is a primal warm start (solvers that take none ignore
    it).  Never raises for solver failures: read ``QPResult.status``.
    """
    check_solver(solver)
    if solver == "daqp" and Aeq is not None:
        raise ValueError("the DAQP path takes inequality-form QPs only (no Aeq)")
    if solver != "daqp" and _is_sparse(H, A):
        import scipy.sparse as sp

        f = np.asarray(f, float).ravel()
        lb = np.full(f.size, -np.inf) if lb is None else np.asarray(lb, dtype=float).ravel()
        ub = np.full(f.size, np.inf) if ub is None else np.asarray(ub, dtype=float).ravel()
        H = sp.csc_matrix(H)
        A = sp.csc_matrix((0, f.size)) if A is None else sp.csc_matrix(A)
        b = np.zeros(0) if b is None else np.asarray(b, float).ravel()
    else:
        H, f, A, b, lb, ub = _as_problem(H, f, A, b, lb, ub)
    if np.any(lb > ub):
        return QPResult("infeasible", None, np.inf, 0, solver, 0.0, "lb>ub")
    t0 = time.perf_counter()
    try:
        if solver == "daqp":
            status, x, obj, it, raw = _solve_daqp(H, f, A, b, lb, ub, x0)
        else:
            status, x, obj, it, raw = _solve_qpsolvers(solver, H, f, A, b, lb, ub, x0, Aeq, beq,
                                                       mats)
    except Exception as exc:  # solver crashed: report, never propagate
        if solver == "daqp" and isinstance(exc, ValueError):
            raise
        return QPResult("error", None, np.inf, 0, solver, time.perf_counter() - t0, repr(exc))
    if x is not None and not np.all(np.isfinite(x)):
        status, x = "error", None
    return QPResult(status, x, obj if x is not None else np.inf, it, solver,
                    time.perf_counter() - t0, raw)


class DenseQP:
    """``min 0.5 v'Hv + f'v  s.t.  A v <= b, lb <= v <= ub`` with H and A fixed across solves.

    ``solve(f, b, lb, ub)`` returns a :class:`QPResult` like :func:`solve_qp` (same statuses, never
    raises for solver failures).  DAQP: the QP is handed to it in least-distance form, computed
    here once with LAPACK (:meth:`_least_distance`), and one workspace (``daqp.Model``) is set up
    at the first solve and updated with the new vectors afterwards, each solve cold-started (empty
    active set).  A primal warm start ``x0`` uses :func:`solve_qp`.  The qpsolvers back-ends (any
    other of :func:`installed_solvers`) use :func:`solve_qp` with H and A converted once to the
    solver's format (CSC for the sparse-only solvers).  Not thread-safe (one workspace); copies
    drop the workspace.

    **Least-distance form.**  With H = L L' (Cholesky) and g = L^{-1} f, the variables
    y = L' v + g turn the objective into 0.5 |y|^2 - 0.5 |g|^2 and the constraints into
    lb + L^{-T} g <= L^{-T} y <= ub + L^{-T} g (the bounds become rows) and
    A L^{-T} y <= b + A L^{-T} g; v = L^{-T} (y - g).  DAQP transforms every QP to this form
    itself (its setup: the inverse factor and its product with A, in plain loops; ~90% of a one-shot
    solve and half of a re-solved condensed QP of parking's 60-step trajectory); handed the
    least-distance form (H = I: its diagonal path, a copy), it runs the same iterations, and the
    product costs one triangular solve (BLAS ``trsm``; on parking's QPs 0.3 ms replayed, 0.6 ms in
    the control loop, against DAQP's 0.9-1.3 ms).  The
    multipliers are those of the original rows (bounds first), as DAQP's are.
    """

    def __init__(self, H, A, *, solver: str = "daqp"):
        check_solver(solver)
        self.H = np.ascontiguousarray(H, dtype=float)
        nv = self.H.shape[0]
        if self.H.shape != (nv, nv):
            raise ValueError(f"H must be square, got shape {self.H.shape}")
        self.A = np.ascontiguousarray(np.zeros((0, nv)) if A is None else A, dtype=float).reshape(-1, nv)
        self.solver = solver
        self._model = None
        self._ldp = None            # (L, [L^{-T}; A L^{-T}]) of the least-distance form
        self._sense = None
        self._oneshot = solver != "daqp"
        self._mats = None           # (H, A) in the qpsolvers back-end's format

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_model"] = state["_mats"] = state["_ldp"] = None
        return state

    def _least_distance(self):
        """(L, M) of the least-distance form (class docstring): L the Cholesky factor of H and
        M = [I; A] L^{-T}, by one triangular solve; None where H is not positive definite."""
        from scipy.linalg import blas

        try:
            L = np.linalg.cholesky(self.H)
        except np.linalg.LinAlgError:
            return None
        nv = self.H.shape[0]
        rows = np.vstack([np.eye(nv), self.A])
        # L X = rows' in place (rows' is rows in Fortran order), so M = X' is C-ordered and the
        # right-hand side is not copied (``scipy.linalg.solve_triangular`` copies it: 2-3x the
        # time replayed hot, about the same in the control loop, where the solve dominates)
        M = blas.dtrsm(1.0, L, rows.T, side=0, lower=1, overwrite_b=1).T
        if not np.isfinite(M).all():
            return None
        return L, M

    def solve(self, f, b, lb, ub, x0=None) -> QPResult:
        if self.solver != "daqp":
            if self._mats is None:
                sparse = _prefers_sparse(self.solver)
                self._mats = (_as_solver_matrix(self.H, sparse), _as_solver_matrix(self.A, sparse))
            return solve_qp(self.H, f, self.A, b, lb, ub, solver=self.solver, x0=x0, mats=self._mats)
        if self._oneshot or x0 is not None:
            return solve_qp(self.H, f, self.A, b, lb, ub, solver=self.solver, x0=x0)
        import daqp
        import scipy.linalg as sla

        f = np.ascontiguousarray(f, dtype=float)
        if (lb > ub).any():
            return QPResult("infeasible", None, np.inf, 0, "daqp", 0.0, "lb>ub")
        t0 = time.perf_counter()
        if self._ldp is None:
            self._ldp = self._least_distance()
            if self._ldp is None:   # H not positive definite: DAQP's own handling, one-shot
                self._oneshot = True
                return solve_qp(self.H, f, self.A, b, lb, ub, solver="daqp")
        L, M = self._ldp
        nv = lb.size
        g = sla.solve_triangular(L, f, lower=True, check_finite=False)
        shift = M @ g
        if self._model is None:     # the bounds' buffers; the rows' lower bounds stay -inf
            self._bupper, self._blower = np.empty(M.shape[0]), np.full(M.shape[0], -_INF)
        bupper, blower = self._bupper, self._blower
        bupper[:nv], bupper[nv:] = ub, b
        bupper += shift
        np.minimum(bupper, _INF, out=bupper)
        np.add(lb, shift[:nv], out=blower[:nv])
        np.maximum(blower[:nv], -_INF, out=blower[:nv])
        try:
            if self._model is None:
                self._sense = np.zeros(bupper.size, dtype=np.int32)
                model = daqp.Model()
                flag, _ = model.setup(np.eye(nv), np.zeros(nv), M, bupper, blower,
                                      self._sense.copy())
                if flag < 0:
                    self._oneshot = True
                    return solve_qp(self.H, f, self.A, b, lb, ub, solver="daqp")
                self._model = model
            # cold start (empty active set) every solve: DAQP 0.11's warm start from the previous
            # active set was measured to report "optimal" for an infeasible QP.  The first solve
            # goes through update too: a solve right after setup differs from one after update
            # in the last bits, and a result must not depend on whether the QP was cached
            self._model.update(bupper=bupper, blower=blower, sense=self._sense.copy())
            y, fval, flag, info = self._model.solve()
        except Exception as exc:  # solver crashed: report, never propagate
            self._model = None
            return QPResult("error", None, np.inf, 0, "daqp", time.perf_counter() - t0, repr(exc))
        status = _DAQP_STATUS.get(int(flag), "error")
        if status not in ("optimal", "infeasible"):   # e.g. cycling: DAQP on the QP as posed
            return solve_qp(self.H, f, self.A, b, lb, ub, solver="daqp")
        x = M[:nv] @ (np.asarray(y, dtype=float) - g) if status == "optimal" else None
        if x is not None and not np.isfinite(x).all():
            status, x = "error", None
        return QPResult(status, x, float(fval) - 0.5 * float(g @ g) if x is not None else np.inf,
                        int(info.get("iterations", -1)), "daqp", time.perf_counter() - t0, int(flag))
