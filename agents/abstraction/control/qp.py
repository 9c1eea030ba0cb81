"""One small wrapper around the QP solvers used by the transition controller.

Problem form (dense, convex):

    minimise    0.5 v' H v + f' v
    subject to  A v <= b,   lb <= v <= ub.

Back-ends: ``"daqp"`` (dual active-set, fast for the small condensed QPs of tube-MPC; the default)
and ``"osqp"`` (ADMM, tight tolerances + polish; used for cross-checks).

:class:`DenseQP` holds a QP whose H and A are fixed while f, b, lb, ub change (the condensed
tube-MPC QP of one mode sequence, re-solved every control step): with DAQP it keeps one solver
workspace, so the factorisation of H and the constraint transform are done once (a one-shot
``daqp.solve`` spends ~90% of its time there); each solve starts from an empty active set, as a
one-shot solve does (a warm start from the previous active set was tried and rejected: DAQP 0.11
then reported "optimal" for an infeasible QP).

Every status check of the control code goes through :class:`QPResult.status`, one of
``"optimal"``, ``"infeasible"``, ``"unbounded"``, ``"max_iter"``, ``"inaccurate"``, ``"error"``.
"""
from __future__ import annotations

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


def _solve_osqp(H, f, A, b, lb, ub, x0, eps):
    import osqp
    import scipy.sparse as sp

    nv = f.size
    fin = np.isfinite(lb) | np.isfinite(ub)
    rows = [sp.eye(nv, format="csc")[fin]] if fin.any() else []
    lo = [lb[fin]] if fin.any() else []
    hi = [ub[fin]] if fin.any() else []
    if A.shape[0]:
        rows.append(sp.csc_matrix(A))
        lo.append(np.full(b.size, -np.inf))
        hi.append(b)
    Acon = sp.vstack(rows, format="csc") if rows else sp.csc_matrix((0, nv))
    l = np.concatenate(lo) if lo else np.zeros(0)
    u = np.concatenate(hi) if hi else np.zeros(0)
    solver = osqp.OSQP()
    solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), f, Acon, l, u, verbose=False,
                 eps_abs=eps, eps_rel=eps, polishing=True, max_iter=200000,
                 eps_prim_inf=1e-9, eps_dual_inf=1e-9)
    if x0 is not None:
        solver.warm_start(x=np.asarray(x0, dtype=float))
    res = solver.solve(raise_error=False)
    val = int(res.info.status_val)
    status = {1: "optimal", 2: "inaccurate", 3: "infeasible", 4: "infeasible", 5: "unbounded",
              6: "unbounded", 7: "max_iter"}.get(val, "error")
    x = np.array(res.x) if status == "optimal" else None
    obj = float(res.info.obj_val) if status == "optimal" else np.inf
    return status, x, obj, int(res.info.iter), val


def solve_qp(H, f, A=None, b=None, lb=None, ub=None, *, solver: str = "daqp", x0=None,
             eps: float = 1e-9) -> QPResult:
    """Solve ``min 0.5 v'Hv + f'v  s.t.  A v <= b, lb <= v <= ub`` and report a checked status.

    ``solver``: ``"daqp"`` (default) or ``"osqp"`` (tolerance ``eps``, polished).  ``x0`` is a
    primal warm start.  Never raises for solver failures: read ``QPResult.status``.
    """
    H, f, A, b, lb, ub = _as_problem(H, f, A, b, lb, ub)
    if np.any(lb > ub):
        return QPResult("infeasible", None, np.inf, 0, solver, 0.0, "lb>ub")
    t0 = time.perf_counter()
    try:
        if solver == "daqp":
            status, x, obj, it, raw = _solve_daqp(H, f, A, b, lb, ub, x0)
        elif solver == "osqp":
            status, x, obj, it, raw = _solve_osqp(H, f, A, b, lb, ub, x0, eps)
        else:
            raise ValueError(f"unknown QP solver {solver!r} (use 'daqp' or 'osqp')")
    except ValueError:
        raise
    except Exception as exc:  # solver crashed: report, never propagate
        return QPResult("error", None, np.inf, 0, solver, time.perf_counter() - t0, repr(exc))
    if x is not None and not np.all(np.isfinite(x)):
        status, x = "error", None
    return QPResult(status, x, obj if x is not None else np.inf, it, solver,
                    time.perf_counter() - t0, raw)


class DenseQP:
    """``min 0.5 v'Hv + f'v  s.t.  A v <= b, lb <= v <= ub`` with H and A fixed across solves.

    ``solve(f, b, lb, ub)`` returns a :class:`QPResult` like :func:`solve_qp` (same statuses, never
    raises for solver failures).  DAQP: one workspace (``daqp.Model``) set up at the first solve and
    updated with the new vectors afterwards, each solve cold-started (empty active set).  A primal warm start ``x0`` or the ``"osqp"`` back-end use
    :func:`solve_qp`.  Not thread-safe (one workspace); copies drop the workspace.
    """

    def __init__(self, H, A, *, solver: str = "daqp"):
        if solver not in ("daqp", "osqp"):
            raise ValueError(f"unknown QP solver {solver!r} (use 'daqp' or 'osqp')")
        self.H = np.ascontiguousarray(H, dtype=float)
        nv = self.H.shape[0]
        if self.H.shape != (nv, nv):
            raise ValueError(f"H must be square, got shape {self.H.shape}")
        self.A = np.ascontiguousarray(np.zeros((0, nv)) if A is None else A, dtype=float).reshape(-1, nv)
        self.solver = solver
        self._model = None
        self._sense = None
        self._oneshot = solver != "daqp"

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_model"] = None
        return state

    def solve(self, f, b, lb, ub, x0=None) -> QPResult:
        if self._oneshot or x0 is not None:
            return solve_qp(self.H, f, self.A, b, lb, ub, solver=self.solver, x0=x0)
        import daqp

        f = np.ascontiguousarray(f, dtype=float)
        if (lb > ub).any():
            return QPResult("infeasible", None, np.inf, 0, "daqp", 0.0, "lb>ub")
        t0 = time.perf_counter()
        if self._model is None:
            bupper, blower = _daqp_bounds(b, lb, ub)
        else:  # the workspace's bound vectors, refilled in place (row lower bounds stay -inf)
            nv = lb.size
            bupper, blower = self._bupper, self._blower
            np.minimum(ub, _INF, out=bupper[:nv])
            np.minimum(b, _INF, out=bupper[nv:])
            np.maximum(lb, -_INF, out=blower[:nv])
        try:
            if self._model is None:
                self._sense = np.zeros(bupper.size, dtype=np.int32)
                self._bupper, self._blower = bupper, blower
                model = daqp.Model()
                flag, _ = model.setup(self.H, f, self.A, bupper, blower, self._sense.copy())
                if flag < 0:  # e.g. H not positive definite: one-shot solves from now on
                    self._oneshot = True
                    return solve_qp(self.H, f, self.A, b, lb, ub, solver="daqp")
                self._model = model
            else:
                # cold start (empty active set) every solve: DAQP 0.11's warm start from the
                # previous active set was measured to report "optimal" for an infeasible QP
                self._model.update(f=f, bupper=bupper, blower=blower, sense=self._sense.copy())
            x, fval, flag, info = self._model.solve()
        except Exception as exc:  # solver crashed: report, never propagate
            self._model = None
            return QPResult("error", None, np.inf, 0, "daqp", time.perf_counter() - t0, repr(exc))
        status = _DAQP_STATUS.get(int(flag), "error")
        x = np.array(x, dtype=float) if status == "optimal" else None
        if x is not None and not np.isfinite(x).all():
            status, x = "error", None
        return QPResult(status, x, float(fval) if x is not None else np.inf,
                        int(info.get("iterations", -1)), "daqp", time.perf_counter() - t0, int(flag))
