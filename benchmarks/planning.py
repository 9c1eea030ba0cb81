"""Planning benchmark: BCO (Alg. 1) vs the exact planner on the vehicle abstraction.

    python benchmarks/planning.py --json
    python benchmarks/planning.py --layouts [--layout-seeds 3] [--joint]
    python benchmarks/planning.py --parking 6 [--position-weight-ratio 0.05]

Setup: ``na_envs/Vehicle-v0`` with its default layout (initial (-2, 0, 0), obstacle box
x in [-0.6, 0.6], y in [-0.9, 0.9], target box x in [1.6, 2.2], y in [-0.3, 0.3]); 1500 sampled
transitions (paper); a 5 -> 25 -> 3 ReLU net predicting the increment x+ - x, trained here in
numpy (full-batch Adam on normalised data; the normalisation folded into the weights) so the
script does not depend on the training module; the joint-domain complex refined by the target and
obstacle faces; geometric edge cost (distance between cell centres in state coordinates
(x, y, theta)) until the transition-QP cost exists. Each planner run gets a fresh complex and a
fresh cost cache, so LPs and cost evaluations are its own.

Runs: BCO as written (all flips, Alg. 1) and BCO guided by the distance-to-target heuristic,
each with n_max = 1 and 2; the exact planner: Dijkstra and A* (same heuristic, consistent for this
cost) with n_max = 1 (facet neighbours) and n_max = 2 over the facet walk (exact for one hidden
layer, multi-bit moves only through free cells); ``--flips2`` adds A* over all flips (BCO's graph,
which may cut a barrier's corner; slow). One A* run uses the joint-space distance instead.
``--layouts``: the seeded layouts of ``na_envs.layouts`` (K in {1, 2, 4, 8, 16} boxes and the maze),
each with its planner-independent kinematic check, planned as the agent plans (the joint cells
meeting the input slab at u = 0, the geodesic A* heuristic, multi-bit moves certified): A*, BCO as
printed (Alg. 1) and guided BCO, n_max = 1; ``--joint`` adds A* over every joint cell (the planner
before the slice, 20 000 expansions). Per layout and planner: found or not, seconds, cells built,
expansions, path cost (none for a failure), the check's answer.

``--parking N``: the parking agent of seeds 0..N-1 (its default preset, learnt through the agent,
so with the torch training module) planned with A* over the input slice as the preset's planning
section says (``planner="exact"``; ``--position-weight-ratio`` overrides which state coordinates
the edge cost measures: the preset's 0 measures all, 0.05 leaves the speed out); per seed: status,
expansions, seconds, cells on the path, cost.

Figures: status, path cost, cells on the path, cells expanded, cost evaluations, LPs, seconds (wall;
``cpu_seconds``: process CPU time, steadier on a shared machine; ``complex_cell_seconds``: the part
spent building cells and their neighbours) and the gap to the exact optimum of the same n_max and cost.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time

import numpy as np

from agents.abstraction.planning.costs import BoxDistanceHeuristic, CachedCost, GeometricCost
from agents.abstraction.cells.labels import label_cells
from agents.abstraction.model.network import ReLUNetwork
from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.planning.bco import bco_plan
from agents.abstraction.planning.search import shortest_path


def train_delta_net(X, U, Xn, hidden=25, epochs=3000, lr=1e-2, seed=0):
    """Full-batch Adam (cosine-decayed lr) on normalised (z, x+ - x); returns a ReLUNetwork."""
    rng = np.random.default_rng(seed)
    Z = np.hstack([X, U])
    Y = Xn - X
    zm, zs = Z.mean(0), Z.std(0)
    ym, ys = Y.mean(0), Y.std(0)
    Zn, Yn = (Z - zm) / zs, (Y - ym) / ys
    d, n = Z.shape[1], Y.shape[1]
    params = [rng.normal(size=(hidden, d)) / np.sqrt(d), np.zeros(hidden),
              rng.normal(size=(n, hidden)) / np.sqrt(hidden), np.zeros(n)]
    m = [np.zeros_like(p) for p in params]
    v = [np.zeros_like(p) for p in params]
    for t in range(1, epochs + 1):
        W1, b1, W2, b2 = params
        pre = Zn @ W1.T + b1
        act = np.maximum(pre, 0.0)
        err = act @ W2.T + b2 - Yn
        gout = 2.0 * err / len(Zn)
        gpre = (gout @ W2) * (pre > 0)
        grads = [gpre.T @ Zn, gpre.sum(0), gout.T @ act, gout.sum(0)]
        step = lr * 0.5 * (1 + math.cos(math.pi * t / epochs))
        for i, g in enumerate(grads):
            m[i] = 0.9 * m[i] + 0.1 * g
            v[i] = 0.999 * v[i] + 0.001 * g * g
            params[i] = params[i] - step * (m[i] / (1 - 0.9 ** t)) / (np.sqrt(v[i] / (1 - 0.999 ** t)) + 1e-8)
    W1, b1, W2, b2 = params
    # fold the normalisation: pre = W1 (z - zm)/zs + b1 ; y = ys * (W2 o + b2) + ym
    W1f = W1 / zs
    b1f = b1 - W1f @ zm
    W2f = ys[:, None] * W2
    b2f = ys * b2 + ym
    return ReLUNetwork([W1f, W2f], [b1f, b2f], n_state=X.shape[1], n_input=U.shape[1], target="delta")


def target_box(task):
    t = task.target
    if hasattr(t, "low") and hasattr(t, "high"):
        return np.asarray(t.low, float), np.asarray(t.high, float)
    return None


def run(name, fn, make_complex, task, n_max, joint=False, **kw):
    cx = make_complex()
    labels = label_cells(cx, task)
    cost = CachedCost(GeometricCost(cx, joint=joint))
    box = target_box(task)
    if box is not None and joint:  # the heuristic measures where the cost does: (x, u)
        box = (np.r_[box[0], task.action_low], np.r_[box[1], task.action_high])
    heuristic = BoxDistanceHeuristic(cost.cost, *box) if (kw.pop("guided", False) and box) else None
    if heuristic is not None:
        kw["heuristic"] = heuristic
    if not kw.pop("build_barriers", False):   # as the agent plans: barrier cells decided by key
        kw["barrier_key"] = labels.barrier_key()
    t0, p0, c0 = time.perf_counter(), time.process_time(), cx.stats.get("seconds", 0.0)
    plan = fn(cx, labels.initial, labels.is_target, labels.is_barrier, cost, n_max=n_max, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - p0
    return {"planner": name, "n_max": n_max, "cost": "joint" if joint else "state", "status": plan.status,
            "path_cost": plan.total_cost if math.isfinite(plan.total_cost) else None,
            "cells_on_path": len(plan.keys), "expanded": plan.expanded,
            "cost_evaluations": plan.cost_evaluations, "lps": plan.lps, "seconds": round(wall, 4), "cpu_seconds": round(cpu, 4),
            "complex_cell_seconds": round(cx.stats.get("seconds", 0.0) - c0, 4),
            "reason": plan.reason}


def layout_runs(net, layout_seeds: int = 1, joint: bool = False, slab: float = 1e-3) -> list[dict]:
    """The ``--layouts`` rows (module doc)."""
    import gymnasium

    from agents.abstraction.planning.bco import guided_bco_plan
    from agents.abstraction.planning.geodesic import GeodesicHeuristic, plane_boxes
    from na_envs.layouts import LAYOUT_BOXES, env_kwargs, maze_layout, vehicle_layout

    rows = []
    cases = [(k, s) for k in LAYOUT_BOXES for s in range(layout_seeds)] + \
            [("maze", s) for s in range(layout_seeds)]
    for k, seed in cases:
        layout = maze_layout(seed) if k == "maze" else vehicle_layout(k, seed)
        task = gymnasium.make("na_envs/Vehicle-v0", **env_kwargs(layout)).unwrapped.task
        u0 = np.zeros(2)
        dims = np.array([0, 1])
        lo_t, hi_t = task.target.low[dims], task.target.high[dims]
        check = layout["check"]
        planners = [("astar", "input"), ("bco", "input"), ("bco_guided", "input")]
        if joint:
            planners.append(("astar", "joint"))
        for name, where in planners:
            half = slab if where == "input" else 1.0
            cx = CellComplex(net, np.r_[task.state_low, u0 - half], np.r_[task.state_high, u0 + half],
                             regions=[task.target, *task.obstacles])
            labels = label_cells(cx, task, initial_input=u0)
            geometric = GeometricCost(3, dims=dims)
            cost = CachedCost(geometric)
            heuristic = GeodesicHeuristic(geometric, lo_t, hi_t,
                                          plane_boxes(task.obstacles, dims, task.state_low, task.state_high, lo_t, hi_t))
            kw = dict(barrier_key=labels.barrier_key(), certify=labels.segment_free)
            args = (cx, labels.initial, labels.is_target, labels.is_barrier, cost)
            t0 = time.perf_counter()
            if name == "astar":
                plan = shortest_path(*args, 1, heuristic, max_expansions=20000, **kw)
            elif name == "bco":
                plan = bco_plan(*args, 1, max_steps=1000, candidates="facets", **kw)
            else:
                seed_cell = cx.cell_at(np.r_[(lo_t + hi_t) / 2, 0.0, u0])
                plan = guided_bco_plan(*args, 1, target_cells=[seed_cell], start_heuristic=geometric, **kw)
            rows.append({"layout": f"{k} boxes" if k != "maze" else "maze", "seed": seed,
                         "boxes": len(task.obstacles), "planner": name, "cells": where,
                         "found": plan.reached, "status": plan.status,
                         "seconds": round(time.perf_counter() - t0, 3), "cells_built": len(cx.cells()),
                         "expanded": plan.expanded,
                         "path_cost": round(plan.total_cost, 4) if plan.reached else None,
                         "check_feasible": check["feasible"], "check_steps": check["steps"],
                         "check_seconds": round(check["seconds"], 2)})
            print(" ".join(f"{k}={v}" for k, v in rows[-1].items()), flush=True)
    return rows


def parking_runs(seeds: int, ratio: float | None = None) -> list[dict]:
    """A* on the parking agent of each seed (module docstring, ``--parking``)."""
    import warnings

    import gymnasium
    import na_envs  # noqa: F401  (registers the envs)
    from agents.abstraction.agent import AbstractionAgent
    from agents.abstraction.config import preset

    planning = {"planner": "exact"} if ratio is None else {"planner": "exact",
                                                           "position_weight_ratio": ratio}
    rows = []
    for seed in range(seeds):
        cfg = preset("parking", "default", planning=planning, tracking="target")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            agent = AbstractionAgent(gymnasium.make("na_envs/Parking-v0"), cfg).learn(seed=seed)
        p = agent.plan
        rows.append({"seed": seed, "status": p.status, "expanded": p.expanded,
                     "seconds": round(p.seconds, 2), "cells_on_path": len(p.keys) if p.reached else None,
                     "path_cost": round(p.total_cost, 4) if p.reached else None,
                     "position_weight_ratio": cfg.planning.position_weight_ratio})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    ap.add_argument("--samples", type=int, default=1500)
    ap.add_argument("--hidden", type=int, default=25)
    ap.add_argument("--epochs", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=200, help="BCO step budget")
    ap.add_argument("--flips2", action="store_true",
                    help="also run the exact planner with n_max=2 over all flips (slow: an LP per pattern)")
    ap.add_argument("--quick", action="store_true", help="skip the uninformed Dijkstra runs")
    ap.add_argument("--build-barriers", action="store_true",
                    help="build barrier cells too (no barrier_key): the planners before that saving")
    ap.add_argument("--layouts", action="store_true",
                    help="plan on the seeded layouts of na_envs.layouts (module doc)")
    ap.add_argument("--layout-seeds", type=int, default=1, help="layouts per K (with --layouts)")
    ap.add_argument("--joint", action="store_true", help="with --layouts: also A* over all joint cells")
    ap.add_argument("--parking", type=int, default=0, metavar="N",
                    help="plan the parking agents of seeds 0..N-1 (module docstring)")
    ap.add_argument("--position-weight-ratio", type=float, default=None,
                    help="with --parking: planning.position_weight_ratio (default: the preset's)")
    args = ap.parse_args(argv)

    if args.parking:
        parking_runs(args.parking, args.position_weight_ratio)
        return 0
    import gymnasium
    import na_envs  # noqa: F401  (registers the envs)
    from na_envs.data import sample_transitions

    env = gymnasium.make("na_envs/Vehicle-v0")
    task = env.unwrapped.task
    t0 = time.perf_counter()
    X, U, Xn = sample_transitions(env, args.samples, seed=args.seed)
    net = train_delta_net(X, U, Xn, hidden=args.hidden, epochs=args.epochs, seed=args.seed)
    train_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed + 1)
    Zt = np.c_[rng.uniform(task.state_low, task.state_high, (2000, 3)),
               rng.uniform(task.action_low, task.action_high, (2000, 2))]
    from na_envs.vehicle import vehicle_step
    truth = np.array([vehicle_step(z[:3], z[3:]) for z in Zt])
    err = np.abs(net.forward(Zt) - truth).max(0)

    if args.layouts:
        rows = layout_runs(net, args.layout_seeds, args.joint)
        if args.json:
            print(json.dumps({"benchmark": "planning/layouts", "train_seconds": round(train_s, 2),
                              "runs": rows}, indent=1))
        return 0
    lower = np.r_[task.state_low, task.action_low]
    upper = np.r_[task.state_high, task.action_high]
    regions = [task.target, *task.obstacles]
    make_complex = lambda: CellComplex(net, lower, upper, regions=regions)
    cx0 = make_complex()

    runs = []
    go = functools.partial(run, build_barriers=args.build_barriers)
    for n_max in (1, 2):
        runs.append(go("bco", bco_plan, make_complex, task, n_max, max_steps=args.max_steps))
        runs.append(go("bco+heuristic", bco_plan, make_complex, task, n_max, max_steps=args.max_steps,
                        guided=True))
        if n_max == 1:
            if not args.quick:
                runs.append(go("dijkstra", shortest_path, make_complex, task, 1))
            runs.append(go("astar", shortest_path, make_complex, task, 1, guided=True))
            runs.append(go("astar", shortest_path, make_complex, task, 1, guided=True, joint=True))
        else:
            runs.append(go("astar[facets]", shortest_path, make_complex, task, 2, guided=True,
                            candidates="facets"))
            if not args.quick:
                runs.append(go("dijkstra[facets]", shortest_path, make_complex, task, 2,
                                candidates="facets"))
            if args.flips2:
                runs.append(go("astar[flips]", shortest_path, make_complex, task, 2, guided=True,
                                candidates="flips"))
    for n_max in (1, 2):
        exact = [r for r in runs if r["n_max"] == n_max and r["cost"] == "state"
                 and r["planner"].startswith(("dijkstra", "astar")) and r["path_cost"] is not None]
        opt = min((r["path_cost"] for r in exact), default=None)
        for r in runs:
            if r["n_max"] == n_max and r["cost"] == "state":
                r["optimum"] = opt
                r["gap"] = (None if opt is None or r["path_cost"] is None
                            else round(r["path_cost"] / opt - 1.0, 4) if opt > 0 else 0.0)
    out = {
        "benchmark": "planning/vehicle", "cost": "geometric (centre distance, state coords)",
        "samples": args.samples, "net": f"5->{args.hidden}->3 (delta)", "train_seconds": round(train_s, 2),
        "model_max_abs_error": np.round(err, 4).tolist(), "n_bits": cx0.n_bits,
        "initial_state": np.asarray(task.initial_state).tolist(), "runs": runs,
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for r in runs:
            print(f"{r['planner']:>16} n_max={r['n_max']} {r['cost']} {r['status']:>16} cost={r['path_cost']} "
                  f"gap={r.get('gap')} path={r['cells_on_path']} exp={r['expanded']} "
                  f"evals={r['cost_evaluations']} lps={r['lps']} {r['seconds']}s (cpu {r['cpu_seconds']}s, "
                  f"cells {r['complex_cell_seconds']}s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
