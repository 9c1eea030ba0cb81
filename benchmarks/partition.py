"""Benchmark of the cell complex (not a test).  Prints one JSON object per net.

    python benchmarks/partition.py --json [--naive] [--no-vehicle] [--nets 3->16,5->25]

Nets: seeded random nets from benchmarks/_nets.py (3->16, 4->20, 5->25, 6->40, 3->16->16) over
[-1, 1]^d, and a vehicle net (eq. 53, 1500 samples, 5->25, "default" preset, seed 0) over the
vehicle's X x U.  Figures: cells, LPs, seconds, cells_per_second of the eager BSP
(CellComplex.enumerate), the cost of materialising every cell's essential polytope, and the lazy
query cost per cell (cell_at + neighbours with essential rows, fresh complex).  --naive adds a
naive Fig. 6 BSP (two scipy.optimize.linprog emptiness LPs per split, no pruning) on the nets
with at most 20 neurons (and those named by --naive-nets) and whether both found the same keys.
6->40 is reported by lazy queries only (its eager enumeration is large; --eager-all forces it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _nets import NETS, VEHICLE_HIGH, VEHICLE_LOW, random_net, unit_domain, vehicle_data  # noqa: E402

from agents.abstraction.geometry import lp  # noqa: E402
from agents.abstraction.cells.keys import pattern_key  # noqa: E402
from agents.abstraction.cells.partition import CellComplex  # noqa: E402


def naive_bsp(net, lower, upper, tol=1e-7):
    """Fig. 6 as written: every node tests both children of every bit with an emptiness LP
    (Chebyshev radius via scipy linprog), keeping all rows (no redundancy removal)."""
    from scipy.optimize import linprog
    d = net.dim
    A0 = np.vstack([np.eye(d), -np.eye(d)])
    b0 = np.r_[upper, -lower]
    n_lp = 0

    def radius(A, b):
        nonlocal n_lp
        n_lp += 1
        nrm = np.linalg.norm(A, axis=1)
        c = np.zeros(d + 1); c[-1] = -1
        res = linprog(c, A_ub=np.c_[A, nrm], b_ub=b, bounds=[(None, None)] * d + [(None, 1e6)], method="highs")
        return -res.fun if res.status == 0 else -np.inf

    nodes = [(A0, b0, np.zeros(0, dtype=bool))]
    for k in range(net.n_neurons):
        new = []
        for A, b, bits in nodes:
            pad = np.zeros(net.n_neurons, dtype=bool); pad[:k] = bits
            G, g = net.preactivation_affine(pad)
            for s in (0, 1):
                sg = 1.0 if s == 0 else -1.0
                A2, b2 = np.vstack([A, sg * G[k]]), np.r_[b, -sg * g[k]]
                if radius(A2, b2) > tol:
                    new.append((A2, b2, np.r_[bits, bool(s)]))
        nodes = new
    return {pattern_key(bits) for _, _, bits in nodes}, n_lp


def lazy_timing(net, lower, upper, n_queries=100, seed=0):
    """Fresh complex; one query = cell_at(random z) + that cell's essential rows + all its
    neighbours (each built with its Chebyshev ball): the planner's unit of work."""
    rng = np.random.default_rng(seed)
    cx = CellComplex(net, lower, upper)
    l0 = lp.COUNTER["lps"]
    t0 = time.perf_counter()
    n_nb = 0
    for _ in range(n_queries):
        z = lower + (upper - lower) * rng.random(lower.size)
        n_nb += len(cx.neighbours(cx.cell_at(z)))
    dt = time.perf_counter() - t0
    return dict(lazy_queries=n_queries, lazy_ms_per_query=round(1e3 * dt / n_queries, 3),
                lazy_ms_per_cell_built=round(1e3 * dt / max(len(cx.cells()), 1), 3),
                lazy_mean_neighbours=round(n_nb / n_queries, 2), lazy_cells_built=len(cx.cells()),
                lazy_lps_per_query=round((lp.COUNTER["lps"] - l0) / n_queries, 2))


def run(name, net, lower, upper, naive, eager=True):
    out = dict(net=name, inputs=net.dim, neurons=net.n_neurons, layers=len(net.layer_sizes))
    if eager:
        cx = CellComplex(net, lower, upper)
        t0 = time.perf_counter()
        cells = cx.enumerate()
        dt = time.perf_counter() - t0
        out.update(cells=len(cells), lps=cx.stats["lps"], seconds=round(dt, 3),
                   cells_per_second=round(len(cells) / dt, 1))
        t1, l1 = time.perf_counter(), lp.COUNTER["lps"]
        n_rows = sum(c.polytope.n_rows for c in cells)
        out.update(essential_seconds=round(time.perf_counter() - t1, 3), essential_lps=lp.COUNTER["lps"] - l1,
                   mean_essential_rows=round(n_rows / len(cells), 2))
        if naive:
            t0 = time.perf_counter()
            keys, n_lp = naive_bsp(net, lower, upper)
            dt = time.perf_counter() - t0
            out["naive"] = dict(cells=len(keys), lps=n_lp, seconds=round(dt, 3),
                                cells_per_second=round(len(keys) / dt, 1))
            out["same_keys"] = keys == {c.key for c in cells}
            out["speedup"] = round(out["naive"]["seconds"] / out["seconds"], 1)
    out.update(lazy_timing(net, lower, upper))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="one JSON object per line (default: also)")
    ap.add_argument("--naive", action="store_true")
    ap.add_argument("--naive-nets", default="", help="comma list of extra nets for --naive (slow)")
    ap.add_argument("--no-vehicle", action="store_true")
    ap.add_argument("--eager-all", action="store_true")
    ap.add_argument("--nets", default=",".join(NETS))
    args = ap.parse_args()
    naive_extra = set(filter(None, args.naive_nets.split(",")))
    for name in filter(None, args.nets.split(",")):
        d, hidden = NETS[name]
        net = random_net(d, hidden, seed=0)
        lo, hi = unit_domain(d)
        naive = args.naive and (sum(hidden) <= 20 or name in naive_extra)
        eager = args.eager_all or name != "6->40"
        print(json.dumps(run(name, net, lo, hi, naive, eager)), flush=True)
    if not args.no_vehicle:
        import torch
        torch.set_num_threads(1)
        from agents.abstraction.model.training import ReLUModel
        X, U, Xn = vehicle_data(1500, seed=0)
        t0 = time.perf_counter()
        net = ReLUModel(3, 2, (25,), target="delta", seed=0).fit(X, U, Xn).export()
        train_s = time.perf_counter() - t0
        res = run("vehicle 5->25 (trained)", net, VEHICLE_LOW, VEHICLE_HIGH, args.naive and "vehicle" in naive_extra)
        res["train_seconds"] = round(train_s, 1)
        print(json.dumps(res), flush=True)


if __name__ == "__main__":
    main()
