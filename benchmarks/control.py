"""Control benchmark: GARE solve times, hybrid-controller per-step latency, QP iterations.

``controller``: the one-cell transition (3 states, 2 inputs) at horizons 10, 20, 40 (DAQP) and 20
(OSQP); ``sequence``: the mode-sequence iteration over four cells (horizon 20).

python benchmarks/control.py --json      (timings depend on the (shared) machine)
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args()
    res = {"gare": bench_gare(50), "controller": []}
    for N in (10, 20, 40):
        res["controller"].append(bench_controller(N, args.steps, "daqp"))
    res["controller"].append(bench_controller(20, min(args.steps, 300), "osqp"))
    res["sequence"] = bench_sequence(20, min(args.steps, 500))
    res["note"] = ("wall-clock on a shared 2-core machine; single run; "
                   f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        for k, v in res.items():
            print(k, v)


if __name__ == "__main__":
    main()
