"""Control benchmark: GARE solve times, hybrid-controller per-step latency, QP iterations.

``controller``: the one-cell transition (3 states, 2 inputs) at horizons 10, 20, 40 (DAQP) and 20
(OSQP); ``sequence``: the mode-sequence iteration over four cells (horizon 20).

``--solvers [a,b,...]`` compares the QP solvers (``qp.installed_solvers()``, default all) side
by side instead: on the transition benchmark at horizons 10/20/40, the closed-loop step latency
with each solver, and every QP of DAQP's closed loop replayed with each solver (per-QP latency,
max |du| of the inputs against DAQP's relative to the input range, the largest relative objective
gap, the QPs whose status differs from DAQP's, and a ``verdict``: "agrees" where max |du| <= 1e-6
and no status differs, else "DISAGREES: ..." with what differs); on the swing-up's long
trajectory QP (``--agent-dir`` or learnt at ``--preset``), the QPs of one trajectory optimisation
replayed the same way, in the condensed (dense) form the controller solves and, for the solvers
with a sparse back-end, in the lifted (sparse) form of ``lifted_qp``.

python benchmarks/control.py --json      (timings depend on the (shared) machine)
python benchmarks/control.py --solvers [--steps 300] [--agent-dir DIR | --preset quick] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from types import SimpleNamespace

# Small matrices everywhere: multi-threaded OpenBLAS only adds overhead, and on a busy machine a
# lot of it (a scipy DARE took ~80 ms instead of ~1 ms). One thread, as evaluate.py; before numpy.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from agents.abstraction.control import qp as qpmod  # noqa: E402
from agents.abstraction.control.controller import HybridController  # noqa: E402
from agents.abstraction.control.minimax import robust_gain, solve_gare  # noqa: E402
from agents.abstraction.control.tube_mpc import TubeMPC, terminal_from_mode  # noqa: E402


def vehicle_cell(theta=0.3, v=0.8, dt=0.05):
    A = np.eye(3) + dt * np.array([[0, 0, -v * np.sin(theta)], [0, 0, v * np.cos(theta)], [0, 0, 0]])
    B = dt * np.array([[np.cos(theta), 0], [np.sin(theta), 0], [0, v]])
    c = dt * np.array([v * np.cos(theta), v * np.sin(theta), 0.0]) * 0.1
    return A, B, c


def joint_box(lo, hi):
    d = len(lo)
    return np.vstack([np.eye(d), -np.eye(d)]), np.concatenate([hi, -np.asarray(lo)])


def bench_gare(reps):
    A, B, _ = vehicle_cell()
    Q, R = np.diag([1000.0, 1200.0, 1500.0]), 5 * np.eye(2)
    out = {}
    for method in ("policy_iteration", "direct"):
        ts, its = [], []
        for _ in range(reps):
            t = time.perf_counter()
            s = solve_gare(A, B, Q, R, 10.0, 0.025, method=method)
            ts.append(time.perf_counter() - t)
            its.append(s.iterations)
        out[method] = {"median_ms": 1e3 * float(np.median(ts)), "iterations": int(np.median(its)),
                       "residual": s.residual}
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        rg = robust_gain(A, B, Q, R, 0.025)
        ts.append(time.perf_counter() - t)
    out["robust_gain"] = {"median_ms": 1e3 * float(np.median(ts)), "source": rg.source,
                          "gamma": rg.gamma, "rho": rg.rho}
    return out


def bench_controller(N, steps, solver, seed=0):
    A, B, c = vehicle_cell()
    H1, h1 = joint_box([-0.5, -0.5, -0.6, -1, -1], [0.0, 0.5, 0.6, 1, 1])
    H2, h2 = joint_box([0.0, -0.5, -0.6, -1, -1], [0.5, 0.5, 0.6, 1, 1])
    m1 = SimpleNamespace(A=A, B=B, c=c, H=H1, h=h1, key="cur")
    m2 = SimpleNamespace(A=A, B=B, c=c, H=H2, h=h2, key="next")
    K = robust_gain(A, B, np.diag([1000.0, 1200.0, 1500.0]), 5 * np.eye(2), 0.025).K
    eps = np.full(3, 1e-3)
    mpc = TubeMPC(np.diag([10.0, 10.0, 1.0]), 0.1 * np.eye(2), horizon=N, x_low=[-2.5, -2.5, -1.57],
                  x_high=[2.5, 2.5, 1.57], u_low=[-1, -1], u_high=[1, 1], w_bound=eps, gain=K,
                  solver=solver)
    rng = np.random.default_rng(seed)
    lat, cpu, its, qps, statuses, transitions = [], [], [], [], {}, 0
    ctrl = HybridController(mpc)
    x = None
    while len(lat) < steps:
        if x is None:
            x = rng.uniform([-0.45, -0.3, -0.3], [-0.3, 0.3, 0.3])
            ctrl.reset()
            ctrl.set_transition(mode=m1, terminal=terminal_from_mode(m2), x_ref=[0.25, 0.0, 0.0])
            k = 0
        t, tc = time.perf_counter(), time.thread_time()
        u, info = ctrl.step(x)
        lat.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - tc)
        its.append(info.qp_iterations)
        qps.append(info.solution.qp_solves if info.solution is not None else 0)
        statuses[info.status] = statuses.get(info.status, 0) + 1
        x = A @ x + B @ u + c + rng.uniform(-eps, eps)
        k += 1
        if info.terminal_reached or k > 4 * N:
            transitions += info.terminal_reached
            x = None
    lat, cpu = np.array(lat) * 1e3, np.array(cpu) * 1e3
    # wall-clock figures include preemption on the shared machine; the thread CPU time does not
    return {"horizon": N, "solver": solver, "steps": len(lat), "median_ms": float(np.median(lat)),
            "p99_ms": float(np.percentile(lat, 99)), "median_cpu_ms": float(np.median(cpu)),
            "p99_cpu_ms": float(np.percentile(cpu, 99)), "mean_qp_iterations": float(np.mean(its)),
            "mean_qps_per_step": float(np.mean(qps)), "statuses": statuses,
            "transitions_completed": int(transitions)}


def bench_sequence(N, steps, seed=0):
    """Mode-sequence iteration (the agent's path, ``set_transition(locate=...)``): four cells side
    by side along x1, each with its own affine map; from the left cell to a reference in the right
    one, a new start after reaching it."""
    edges = np.linspace(-1.0, 1.0, 5)
    cells = []
    for j in range(4):
        A, B, c = vehicle_cell(theta=0.2 + 0.1 * j, v=0.8 - 0.05 * j)
        H, h = joint_box([edges[j], -0.5, -0.6, -1, -1], [edges[j + 1], 0.5, 0.6, 1, 1])
        cells.append(SimpleNamespace(A=A, B=B, c=c, H=H, h=h, key=f"cell{j}"))

    def locate(z):
        for md in cells:
            if np.all(md.H @ z <= md.h + 1e-9):
                return md
        return None

    A0, B0, _ = vehicle_cell()
    K = robust_gain(A0, B0, np.diag([1000.0, 1200.0, 1500.0]), 5 * np.eye(2), 0.025).K
    eps = np.full(3, 1e-3)
    mpc = TubeMPC(np.diag([10.0, 10.0, 1.0]), 0.1 * np.eye(2), horizon=N, x_low=[-1, -0.5, -0.6],
                  x_high=[1, 0.5, 0.6], u_low=[-1, -1], u_high=[1, 1], w_bound=eps, gain=K)
    ctrl = HybridController(mpc)
    rng = np.random.default_rng(seed)
    x_ref = np.array([0.8, 0.0, 0.0])
    lat, cpu, qps, short, statuses, x = [], [], [], [], {}, None
    while len(lat) < steps:
        if x is None:
            x = rng.uniform([-0.95, -0.2, -0.2], [-0.7, 0.2, 0.2])
            ctrl.reset()
            ctrl.set_transition(locate=locate, x_ref=x_ref)
            k = 0
        t, tc = time.perf_counter(), time.thread_time()
        u, info = ctrl.step(x)
        lat.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - tc)
        sol = info.solution
        qps.append(sol.qp_solves if sol is not None else 0)
        short.append(bool(sol is not None and sol.info.get("shortcut")))
        statuses[info.status] = statuses.get(info.status, 0) + 1
        md = locate(np.concatenate([x, u]))
        x = None if md is None else md.A @ x + md.B @ u + md.c + rng.uniform(-eps, eps)
        k += 1
        if x is None or np.linalg.norm(x - x_ref) < 0.05 or k > 80:
            x = None
    lat, cpu = np.array(lat) * 1e3, np.array(cpu) * 1e3
    return {"horizon": N, "steps": len(lat), "median_ms": float(np.median(lat)),
            "p99_ms": float(np.percentile(lat, 99)), "median_cpu_ms": float(np.median(cpu)),
            "p99_cpu_ms": float(np.percentile(cpu, 99)), "mean_qps_per_step": float(np.mean(qps)),
            "shortcut_rate": float(np.mean(short)), "statuses": statuses}


class QPRecorder:
    """Context manager recording every QP the tube-MPC solves (``TubeMPC._solve`` ->
    ``DenseQP.solve``): its DenseQP, vectors, result, and what ``lifted_qp`` needs (the MPC, the
    problem, modes, x0 and references)."""

    def __init__(self):
        self.records = []
        self._ctx = None

    def __enter__(self):
        rec, self._orig = self, (TubeMPC._solve, qpmod.DenseQP.solve)
        orig_mpc, orig_qp = self._orig

        def mpc_solve(mpc, prob, x0, modes, terminal, x_ref, u_ref, *a, **k):
            rec._ctx = dict(mpc=mpc, prob=prob, modes=list(modes), x0=np.array(x0),
                            x_ref=np.array(x_ref), u_ref=np.array(u_ref))
            return orig_mpc(mpc, prob, x0, modes, terminal, x_ref, u_ref, *a, **k)

        def qp_solve(qp, f, b, lb, ub, x0=None):
            res = orig_qp(qp, f, b, lb, ub, x0)
            rec.records.append(dict(rec._ctx or {}, qp=qp, f=np.array(f), b=np.array(b),
                                    lb=np.array(lb), ub=np.array(ub), result=res))
            return res

        TubeMPC._solve, qpmod.DenseQP.solve = mpc_solve, qp_solve
        return self

    def __exit__(self, *exc):
        TubeMPC._solve, qpmod.DenseQP.solve = self._orig


def lifted_qp(rec):
    """The condensed QP of a record (``control.condensed.condense``: inputs v only, the states eliminated) in
    its lifted, sparse form: variables (v, x_1 .. x_Nt), the dynamics x_{i+1} = A_i x_i + B_i u_i
    + c_i (x_0 = x0) as equalities, cost (33) on the states directly, each kept constraint row
    h_x x_i + h_u u <= h - t on its own step.  Its right-hand side is the condensed row's plus
    what the condensed form moved there (G_x x0 + h_x d_i; for step 0 nothing: x_0 = x0 is no
    variable), so both forms have the same feasible inputs and the same optimal v.
    Returns (H, f, A, b, lb, ub, Aeq, beq), scipy CSC matrices."""
    import scipy.sparse as sp

    mpc, prob, modes = rec["mpc"], rec["prob"], rec["modes"]
    n, m = mpc.n, mpc.m
    Nt, nv, nu = prob.Nt, prob.nv, prob.nu
    x0, x_ref, u_ref = rec["x0"], rec["x_ref"], rec["u_ref"]
    soft = nv > nu
    nR = nu // m
    blocks = [mpc.R] * nR + ([np.array([[mpc.soft_weight]])] if soft else []) + \
        [mpc.Q] * (Nt - 1) + [mpc.P]
    H = 2 * sp.block_diag(blocks, format="csc")
    f = np.concatenate([np.tile(-2 * mpc.R @ u_ref, nR), [mpc.soft_weight] if soft else [],
                        np.tile(-2 * mpc.Q @ x_ref, Nt - 1), -2 * mpc.P @ x_ref])
    nw = nv + Nt * n
    # dynamics: x_{i+1} - A_i x_i - B_i u_i = c_i (+ A_0 x0 for i = 0)
    eq = []
    beq = np.zeros(Nt * n)
    for i, md in enumerate(modes):
        A, B, c = mpc._map(md)
        r = slice(i * n, (i + 1) * n)
        eq.append(sp.coo_matrix((np.ones(n), (np.arange(r.start, r.stop), nv + np.arange(i * n, (i + 1) * n))),
                                shape=(Nt * n, nw)))
        eq.append(_placed(-B, r.start, i * m, (Nt * n, nw)))
        if i > 0:
            eq.append(_placed(-A, r.start, nv + (i - 1) * n, (Nt * n, nw)))
        beq[r] = c + (A @ x0 if i == 0 else 0.0)
    Aeq = sp.csc_matrix(sum(eq[1:], eq[0]))
    # the kept rows (one per group of equal condensed rows, as the QP solved)
    rep = np.arange(prob.nrows) if prob.row_order is None else prob.row_order[prob.row_starts]
    Hx, Hu, step = prob.Hx_rows[rep], prob.Hu_rows[rep], prob.rstep[rep]
    nr = rep.size
    rows, cols, vals = [], [], []
    r_u, c_u = np.nonzero(Hu)
    rows.append(r_u); cols.append(step[r_u] * m + c_u); vals.append(Hu[r_u, c_u])
    if soft:
        term = np.flatnonzero(prob.is_term[rep])
        rows.append(term); cols.append(np.full(term.size, nu)); vals.append(-np.ones(term.size))
    r_x, c_x = np.nonzero(Hx * (step >= 1)[:, None])
    rows.append(r_x); cols.append(nv + (step[r_x] - 1) * n + c_x); vals.append(Hx[r_x, c_x])
    G = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nr, nw))
    moved = prob.Gx[rep] @ x0 + np.einsum("rj,rj->r", Hx, prob.d2.reshape(Nt + 1, n)[step])
    b = rec["b"] + np.where(step >= 1, moved, 0.0)
    lb = np.concatenate([rec["lb"], np.full(Nt * n, -np.inf)])
    ub = np.concatenate([rec["ub"], np.full(Nt * n, np.inf)])
    return H, f, G, b, lb, ub, Aeq, beq


def _placed(M, r0, c0, shape):
    import scipy.sparse as sp

    M = sp.coo_matrix(M)
    return sp.coo_matrix((M.data, (M.row + r0, M.col + c0)), shape=shape)


AGREEMENT_BAR = 1e-6   # max |du| relative to the input range for a solver to agree with DAQP


def verdict(row, bar=AGREEMENT_BAR):
    """"agrees" where a replayed row's inputs are within ``bar`` of DAQP's (relative to the input
    range) and every status is DAQP's, else "DISAGREES: ..." naming what differs."""
    why = []
    if row["max_du_rel"] > bar:
        why.append(f"max|du|={row['max_du_rel']:.1e} > {bar:.0e}")
    if row["status_mismatches"]:
        why.append(f"{row['status_mismatches']} of {row['qps']} statuses differ, {row['statuses']}")
    return "DISAGREES: " + "; ".join(why) if why else "agrees"


def replay(records, solver, formulation="dense"):
    """Each recorded QP solved again with ``solver``: the condensed one through a DenseQP per
    recorded problem (as the MPC caches them), or ``lifted_qp``'s.  Returns the per-QP solve
    latency (ms), max |du| of the inputs against the recorded solution relative to the input
    range, the largest objective gap |J - J_rec| / max(1, |J_rec|) (J: the condensed objective at
    the solver's v, J_rec at the recorded one), the statuses (counts, and how many differ from the
    recorded ones) and the :func:`verdict`."""
    lat, du, gap, statuses, mismatches = [], 0.0, 0.0, {}, 0
    qps = {}
    for rec in records:
        ref, prob = rec["result"], rec["prob"]
        if formulation == "dense":
            qp = qps.get(id(rec["qp"]))
            if qp is None:
                qp = qps[id(rec["qp"])] = qpmod.DenseQP(rec["qp"].H, rec["qp"].A, solver=solver)
            t = time.perf_counter()
            res = qp.solve(rec["f"], rec["b"], rec["lb"], rec["ub"])
        else:
            H, f, A, b, lb, ub, Aeq, beq = lifted_qp(rec)
            t = time.perf_counter()
            res = qpmod.solve_qp(H, f, A, b, lb, ub, solver=solver, Aeq=Aeq, beq=beq)
        lat.append(time.perf_counter() - t)
        statuses[res.status] = statuses.get(res.status, 0) + 1
        mismatches += res.status != ref.status
        if res.ok and ref.ok:
            nu, mpc = prob.nu, rec["mpc"]
            span = np.tile(mpc.u_high - mpc.u_low, nu // mpc.m)
            du = max(du, float(np.max(np.abs(res.x[:nu] - ref.x[:nu]) / span)))
            obj, obj_ref = (0.5 * v @ (rec["qp"].H @ v) + rec["f"] @ v
                            for v in (res.x[:ref.x.size], ref.x))
            gap = max(gap, abs(obj - obj_ref) / max(1.0, abs(obj_ref)))
    lat = np.array(lat) * 1e3
    row = {"solver": solver, "formulation": formulation, "qps": len(records),
           "median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99)),
           "max_du_rel": du, "obj_gap_rel": float(gap), "statuses": statuses,
           "status_mismatches": int(mismatches)}
    row["verdict"] = verdict(row)
    return row


def bench_solvers(solvers, steps, agent_dir=None, preset_name="default", trajectory_qps=12):
    """The ``--solvers`` comparison (module docstring); ``trajectory_qps``: how many of the
    swing-up optimisation's QPs are replayed (evenly spaced, the last -- cell-constrained -- one
    included); 0 skips the swing-up."""
    import qpsolvers

    out = {"transition": [], "swingup": []}
    for N in (10, 20, 40):
        with QPRecorder() as rec:
            bench_controller(N, steps, "daqp")
        for s in solvers:
            loop = bench_controller(N, steps, s)
            row = replay(rec.records, s)
            row.update(horizon=N, step_median_ms=loop["median_ms"], step_p99_ms=loop["p99_ms"],
                       step_statuses=loop["statuses"])
            out["transition"].append(row)
    if trajectory_qps:
        from trajectory import swingup_agent

        from agents.evaluation import initial_states

        agent, env, _ = swingup_agent(preset_name, agent_dir)
        x0 = np.asarray(initial_states(env, 1, seed=0)[0], float)   # as benchmarks/trajectory.py
        with QPRecorder() as rec:
            t = time.perf_counter()
            sol = agent._tracker.optimise(x0)
            out["swingup_optimise_s"] = time.perf_counter() - t
        out["swingup_status"] = sol.status
        records = rec.records
        keep = np.unique(np.linspace(0, len(records) - 1, min(trajectory_qps, len(records))).round().astype(int))
        records = [records[i] for i in keep]
        out["swingup_qp_size"] = {"variables": int(records[0]["prob"].nv),
                                  "rows": int(records[0]["qp"].A.shape[0]),
                                  "recorded": len(rec.records)}
        for s in solvers:
            forms = ["dense"] + (["sparse"] if s in qpsolvers.sparse_solvers else [])
            for form in forms:
                out["swingup"].append(replay(records, s, form))
    return out


def _solver_table(res):
    lines = ["problem         solver    form    step med/p99 ms   QP med/p99 ms      max|du|/range  "
             "obj gap   status (mismatch vs DAQP)  verdict"]
    for r in res["transition"] + res["swingup"]:
        prob = f"transition N={r['horizon']}" if "horizon" in r else "swing-up"
        step = f"{r['step_median_ms']:7.3f} {r['step_p99_ms']:8.3f}" if "horizon" in r else " " * 16
        lines.append(f"{prob:<16}{r['solver']:<10}{r['formulation']:<8}{step}  {r['median_ms']:8.3f} "
                     f"{r['p99_ms']:8.3f}  {r['max_du_rel']:13.2e}  {r['obj_gap_rel']:8.1e}  "
                     f"{r['statuses']} ({r['status_mismatches']})  {r['verdict']}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--steps", type=int, default=None,
                    help="closed-loop steps per run (default 1000; 300 with --solvers)")
    ap.add_argument("--solvers", nargs="?", const="all", default=None, metavar="A,B,...",
                    help="compare these QP solvers (default all installed) instead (module docstring)")
    ap.add_argument("--agent-dir", default=None, help="--solvers: a saved swing-up agent")
    ap.add_argument("--preset", default="default", choices=["quick", "default"],
                    help="--solvers: preset of the swing-up agent learnt without --agent-dir")
    ap.add_argument("--trajectory-qps", type=int, default=12,
                    help="--solvers: swing-up QPs replayed (0: skip the swing-up)")
    args = ap.parse_args()
    if args.solvers is not None:
        names = list(qpmod.installed_solvers()) if args.solvers == "all" else \
            [qpmod.check_solver(s.strip()) for s in args.solvers.split(",") if s.strip()]
        res = bench_solvers(names, args.steps or 300, args.agent_dir, args.preset, args.trajectory_qps)
        res["note"] = ("wall-clock on a shared 2-core machine; single run; "
                       f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
        print(json.dumps(res, indent=1) if args.json else _solver_table(res))
        return
    steps = args.steps or 1000
    res = {"gare": bench_gare(50), "controller": []}
    for N in (10, 20, 40):
        res["controller"].append(bench_controller(N, steps, "daqp"))
    res["controller"].append(bench_controller(20, min(steps, 300), "osqp"))
    res["sequence"] = bench_sequence(20, min(steps, 500))
    res["note"] = ("wall-clock on a shared 2-core machine; single run; "
                   f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        for k, v in res.items():
            print(k, v)


if __name__ == "__main__":
    main()
