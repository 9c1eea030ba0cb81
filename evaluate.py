#!/usr/bin/env python
"""Reproduce section 6 of the paper on the na_envs benchmarks, and report what it does not.

    python evaluate.py                       # all benchmarks, default preset
    python evaluate.py --benchmark pendulum --preset quick --seeds 2

For each benchmark it learns the abstraction agent once per seed (for the pendulum once per seed
and disturbance level), runs the episodes with the shared evaluation loop, and writes into
``<out>/<benchmark>/``: ``results.json`` (every rate, timing and error statistic, with the
paper's figures beside ours), ``table.md`` / ``table.csv`` (the paper-style table) and PNG figures.

Definitions used in the tables:
* error statistics (Tables 1-3): per step, real minus nominal state (x_k - x_bar_k, x_bar_k the
  nominal the controller predicted for step k one step earlier) over all steps of all episodes;
  "max" and "mean" of its absolute value, "var" of the signed error;
* success: see agents/evaluation.py (reach without violation; for hold tasks also in the target
  at the last step); violation rate: episodes with any constraint violation;
* tube containment: steps whose measured state lies in the tube cross-section predicted for it;
* model validity: steps whose real (x, u) lies in the cell used for the prediction.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

# Small matrices everywhere: multi-threaded BLAS only adds overhead (measured: a vehicle episode
# took 21.7 s with the default threads and 9.7 s with one). Set before numpy is imported.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

PRESETS = ("quick", "default", "paper", "full")
AGENTS = ("abstraction", "sac", "td3", "ppo")
DEFAULT_SEEDS = {"quick": 1, "default": 3, "paper": 3, "full": 5}
DEFAULT_EPISODES = {"quick": 1, "default": 2, "paper": 2, "full": 2}
DEFAULT_JOBS = max(1, os.cpu_count() or 1)


def parse_args(argv=None):
    from agents.suite import BENCHMARKS, PAPER_BENCHMARKS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--benchmark", default="all",
                   help=f"comma-separated benchmarks among {sorted(BENCHMARKS)}, or 'all' (default: "
                        f"the paper's {', '.join(PAPER_BENCHMARKS)})")
    p.add_argument("--preset", default="default", choices=PRESETS,
                   help="agent sizes/training: 'quick' smoke test, 'default' measured-better "
                        "settings, 'paper' the paper's sizes and training, 'full' default for the "
                        "abstraction agent and the long RL training budgets (default: default)")
    p.add_argument("--seeds", type=int, default=None,
                   help="number of seeds 0..N-1; each seed learns its own agent "
                        f"(default: {DEFAULT_SEEDS})")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per seed, from a fixed list of initial states (default: {DEFAULT_EPISODES})")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--jobs", type=int, default=DEFAULT_JOBS,
                   help="parallel processes (joblib) for the abstraction agent's seeds and the RL "
                        "baselines' training runs; results do not depend on it "
                        f"(default: the number of cores, {DEFAULT_JOBS})")
    p.add_argument("--agent", default="abstraction",
                   help="comma-separated agents among abstraction, sac, td3, ppo, or 'all': the RL "
                        "baselines (stable-baselines3) run on the same environments, seeds and "
                        "initial states and add a comparison table (default: abstraction)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--env-kwargs", default="{}", metavar="JSON",
                   help="keyword arguments (a JSON object) for every environment of the chosen "
                        "benchmarks, over their own, for every agent: another layout or start, "
                        """e.g. '{"initial_state": [-3, 4, 0.3, 0], "initial_box": [[-3.5, 3.5, 0.2, 0], """
                        """[-2.5, 4.5, 0.4, 0]]}' for parking (default: none)""")
    args = p.parse_args(argv)
    try:
        args.env_kwargs = json.loads(args.env_kwargs)
    except json.JSONDecodeError as err:
        p.error(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r} ({err})")
    if not isinstance(args.env_kwargs, dict):
        p.error(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    names = sorted(BENCHMARKS) if args.benchmark == "all" else [
        b.strip() for b in args.benchmark.split(",") if b.strip()]
    bad = [b for b in names if b not in BENCHMARKS]
    if bad or not names:
        p.error(f"unknown benchmark {bad or args.benchmark!r}; choose from {sorted(BENCHMARKS)} or 'all'")
    args.benchmarks = list(PAPER_BENCHMARKS) if args.benchmark == "all" else names
    if args.env_kwargs:      # fail fast: every chosen benchmark's environment takes them
        import gymnasium

        import na_envs  # noqa: F401  (registers the environments)

        for name in args.benchmarks:
            bench = benchmark_of(name, args.env_kwargs)
            try:
                gymnasium.make(bench.env_id, **bench.env_kwargs).close()
            except (TypeError, ValueError) as err:
                p.error(f"--env-kwargs {args.env_kwargs} do not fit {name} ({bench.env_id}): {err}")
    args.seeds = DEFAULT_SEEDS[args.preset] if args.seeds is None else args.seeds
    args.episodes = DEFAULT_EPISODES[args.preset] if args.episodes is None else args.episodes
    agents = list(AGENTS) if args.agent == "all" else [a.strip() for a in args.agent.split(",") if a.strip()]
    bad_agents = [a for a in agents if a not in AGENTS]
    if bad_agents or not agents:
        p.error(f"unknown agent {bad_agents or args.agent!r}; choose from {list(AGENTS)} or 'all'")
    args.agents = agents
    if "abstraction" in agents:
        from agents.abstraction.config import PRESETS as AGENT_PRESETS

        agent_preset = "default" if args.preset == "full" else args.preset
        missing = [b for b in args.benchmarks if agent_preset not in AGENT_PRESETS.get(b, {})]
        if missing:
            p.error(f"no {agent_preset!r} agent preset for {missing} (the paper gives none for them); "
                    f"their presets: {', '.join(sorted(AGENT_PRESETS.get(missing[0], {})))}")
    if args.seeds < 1:
        p.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {str(out)!r} exists and is not a folder")
    return args


# --------------------------------------------------------------------------- one seed
def _step_rates(logs):
    steps = [s for log in logs for s in log]
    if not steps:
        return {}
    tube = [s["in_tube"] for s in steps if s["in_tube"] is not None]
    return {
        "steps": len(steps),
        "model_validity_rate": float(np.mean([s["model_valid"] for s in steps])),
        "tube_containment_rate": float(np.mean(tube)) if tube else None,
        "saturation_rate": float(np.mean([s["saturated"] for s in steps])),
        "qp_fallback_rate": float(np.mean([s["status"].startswith("fallback") for s in steps])),
        "reinit_rate": float(np.mean([s["reinitialised"] for s in steps])),
        "control_step_ms_median": float(np.median([s["solve_ms"] for s in steps])),
        "control_step_ms_p99": float(np.percentile([s["solve_ms"] for s in steps], 99)),
    }


def _errors(logs, transform=None):
    """Real minus nominal per step: x_k - x_bar_k, where x_bar_k is the nominal state the
    controller predicted for step k at step k-1 (before any re-initialisation; the first step of
    an episode has none). Optionally mapped, e.g. to joint angles."""
    rows = []
    for log in logs:
        for s in log:
            if s.get("x_pred") is None:
                continue
            x, xb = np.asarray(s["x"]), np.asarray(s["x_pred"])
            rows.append(transform(x) - transform(xb) if transform else x - xb)
    return np.array(rows)


def _error_stats(err, names, scale=1.0):
    if err.size == 0:
        return {}
    return {n: {"max": float(np.abs(err[:, i]).max() * scale), "var": float(np.var(err[:, i] * scale)),
                "mean": float(np.abs(err[:, i]).mean() * scale)} for i, n in enumerate(names)}


def benchmark_of(name: str, env_kwargs=None):
    """The suite's benchmark ``name``, with ``env_kwargs`` (``--env-kwargs``) over its own."""
    from dataclasses import replace

    from agents.suite import get_benchmark

    bench = get_benchmark(name)
    return replace(bench, env_kwargs={**bench.env_kwargs, **env_kwargs}) if env_kwargs else bench


def run_seed(benchmark: str, preset_name: str, seed: int, episodes: int, variants=None,
             keep_agent: bool = True, agent_dir=None, env_kwargs=None):
    """Learn one agent and run its episodes; returns plain data (JSON-able plus trajectories).

    ``variants``: [(label, env_kwargs)] of environments to run the same agent on (the pendulum's
    disturbance levels and kinds); the agent learns on the first, and before each variant its
    tube is re-sized for that variant's declared disturbance bound. Default: one variant, the
    benchmark's own environment. Seed 0's agent is returned under ``_agent`` when ``keep_agent``
    (in-process runs) and saved to ``agent_dir`` when given (for the figures of parallel runs).
    ``env_kwargs``: over the benchmark's own (``benchmark_of``), under each variant's.
    """
    import gymnasium

    import na_envs  # noqa: F401  (registers the environments)
    from agents.abstraction.agent import AbstractionAgent
    from agents.abstraction.config import preset
    from agents.evaluation import initial_states, run_episode

    bench = benchmark_of(benchmark, env_kwargs)
    variants = variants or [("", {})]
    envs = [gymnasium.make(bench.env_id, **{**bench.env_kwargs, **kw}) for _, kw in variants]
    t0 = time.perf_counter()
    agent = AbstractionAgent(envs[0], preset(benchmark, "default" if preset_name == "full" else preset_name))
    try:
        agent.learn(seed=seed)
    except ValueError as exc:        # e.g. a target inside an obstacle: a failure with its reason
        return {"seed": seed, "failed": f"{type(exc).__name__}: {exc}", "variants": {}}
    offline_s = time.perf_counter() - t0
    runs = {}
    for (label, _), env in zip(variants, envs):
        agent.set_disturbance_bound(env.unwrapped.task.disturbance_bound)
        records = [run_episode(env, agent, seed=1000 * seed + k, initial_state=x0,
                               success_kind=bench.success_kind)
                   for k, x0 in enumerate(initial_states(env, episodes, seed))]
        runs[label] = {"episodes": [r.summary() for r in records], "logs": [r.agent_log for r in records],
                       "states": [r.states.tolist() for r in records], "epsilon": agent.epsilon.tolist()}
    report = dict(agent.report)
    report["timing"]["offline_s"] = offline_s
    out = {
        "seed": seed, "report": report, "variants": runs, "env_kwargs": dict(env_kwargs or {}),
        "loss": agent.loss_history, "cells_built": len(agent.complex.cells()),
        "plan_keys": list(agent.active_plan.keys) if agent.active_plan is not None else [],
        "plan_cells": len(agent.active_plan.keys) if agent.active_plan is not None else None,
        "gains": {k: g.source for k, g in agent._gains.items()},
    }
    if seed == 0 and keep_agent:
        out["_agent"] = agent           # for the partition/loss figures (in-process runs only)
    if seed == 0 and agent_dir is not None:
        agent.save(agent_dir)
        out["_agent_dir"] = str(agent_dir)
    return out


def _variant(seeds_out, label):
    """Per-seed results restricted to one variant (episodes, logs, states at the top level)."""
    out = []
    for s in seeds_out:
        v = s.get("variants", {}).get(label)
        if "failed" in s:
            out.append(s)
        elif v is not None:
            out.append({**s, **v})
    return out


# --------------------------------------------------------------------------- aggregation
def summarise(benchmark, seeds_out, preset_name, extra=None):
    from agents.suite import get_benchmark

    bench = get_benchmark(benchmark)
    eps = [e for s in seeds_out for e in s.get("episodes", [])]
    logs = [l for s in seeds_out for l in s.get("logs", [])]
    failures = [{"seed": s["seed"], "reason": s["failed"]} for s in seeds_out if "failed" in s]
    ok = [s for s in seeds_out if "failed" not in s]
    # a plan that did not reach a target cell: its episodes run (and fail); the reason is reported
    # (planner="none" makes no plan: nothing to report)
    plans = [s["report"]["plan"] for s in ok]
    on_plan = [s["plan_cells"] for s in ok if s["plan_cells"] is not None]
    # the planner the controller follows (report["plan"]["active"]; older reports: bco, else exact)
    def active(p):
        return p.get("active") if "active" in p else (p.get("bco") or p.get("exact"))

    failures += [{"seed": s["seed"], "reason": "{planner} plan {status}: {reason}".format(
                      planner=p["planner"], **active(p))}
                 for s, p in zip(ok, plans) if active(p) is not None and active(p)["status"] != "reached"]
    failures += [{"seed": s["seed"], "episode": k, "reason": _episode_failure(e)}
                 for s in ok for k, e in enumerate(s.get("episodes", [])) if not e["success"]]
    timing_keys = ("data_s", "train_s", "partition_s", "plan_s", "gains_s", "trajectory_s", "offline_s")
    timing = {k: float(np.mean([s["report"]["timing"].get(k, np.nan) for s in ok]))
              for k in timing_keys if any(k in s["report"]["timing"] for s in ok)}
    rates = _step_rates(logs)
    res = {
        "benchmark": benchmark, "preset": preset_name, "seeds": len(seeds_out),
        "episodes": len(eps) + sum("failed" in s for s in seeds_out),
        "success_rate": float(np.mean([e["success"] for e in eps]
                                      + [False] * sum("failed" in s for s in seeds_out)))
        if eps or failures else 0.0,
        "violation_rate": float(np.mean([e["violation"] for e in eps])) if eps else None,
        "failures": failures,
        **rates,
        "samples": ok[0]["report"]["samples"] if ok else None,
        "epsilon": {"per_state_dim": np.mean([s["report"]["epsilon"] for s in ok], 0).tolist() if ok else None,
                    "bound": ok[0]["report"]["epsilon_bound"] if ok else None},
        "model_error_heldout": {"max": np.max([s["report"]["error_heldout"]["max"] for s in ok], 0).tolist()
                                if ok else None},
        "cells": {"built": float(np.mean([s["cells_built"] for s in ok])) if ok else None,
                  "on_plan": float(np.mean(on_plan)) if on_plan else None},
        # costs of failed plans are None (inf in the agent's report): a failure is no path cost
        "plan": {"planner": plans[0]["planner"] if ok else None,
                 "cost": [_plan_cost(active(p)) for p in plans],
                 "status": [(active(p) or {}).get("status", "not planned") for p in plans],
                 **{f"{name}_{what}": [(_plan_cost(p.get(name)) if what == "cost"
                                        else (p.get(name) or {}).get("status", "not planned"))
                                       for p in plans]
                    for name in ("exact", "bco", "bco_guided") for what in ("cost", "status")}},
        "timing": {**timing,
                   "control_step_ms_median": rates.get("control_step_ms_median"),
                   "control_step_ms_p99": rates.get("control_step_ms_p99")},
        "gain_sources": sorted({v for s in ok for v in s["gains"].values()}),
        "per_episode": eps,
        "paper": bench.paper_table,
    }
    if extra:
        res.update(extra)
    return res


def _plan_cost(p):
    """A reached plan's cost, else None (a failed plan has no path cost)."""
    if not p or p.get("status") != "reached":
        return None
    c = p.get("cost")
    return float(c) if c is not None and np.isfinite(float(c)) else None


def _episode_failure(e) -> str:
    """Why an episode failed, in words (violation kinds, or the step limit)."""
    if e.get("violation"):
        return f"violation ({', '.join(e.get('violation_kinds') or ['?'])}) after {e.get('steps')} steps"
    return f"target not reached in {e.get('steps')} steps"


def _write_table(out_dir, title, header, rows):
    md = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    (out_dir / "table.md").write_text("\n".join(md) + "\n")
    with open(out_dir / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return "\n".join(md)


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _rates_rows(res):
    keys = ("success_rate", "violation_rate", "tube_containment_rate", "model_validity_rate",
            "saturation_rate", "qp_fallback_rate")
    rows = [[k, res.get(k)] for k in keys]
    t = res["timing"]
    rows += [[k, t.get(k)] for k in ("data_s", "train_s", "partition_s", "plan_s", "gains_s",
                                     "trajectory_s", "control_step_ms_median", "control_step_ms_p99")
             if k in t]
    plan = res.get("plan") or {}
    for name, label in (("exact", "plan A* (cost; status)"), ("bco", "plan BCO Alg. 1 (cost; status)"),
                        ("bco_guided", "plan guided BCO (cost; status)")):
        if plan.get(f"{name}_status") and any(v != "not planned" for v in plan[f"{name}_status"]):
            rows.append([label + (" [active]" if plan.get("planner") == name else ""),
                         "; ".join(f"{_fmt(c) if c is not None else 'no path'} ({st})"
                                   for c, st in zip(plan[f"{name}_cost"], plan[f"{name}_status"]))])
    rows += [["cells built (mean)", res["cells"]["built"]], ["cells on plan (mean)", res["cells"]["on_plan"]],
             ["samples", res["samples"]], ["epsilon", res["epsilon"]["per_state_dim"]]]
    return rows


# --------------------------------------------------------------------------- benchmarks
def _run_seeds(benchmark, args, variants=None, out_dir=None):
    from joblib import Parallel, delayed

    from tqdm.auto import tqdm

    seeds = range(args.seeds)
    jobs = min(args.jobs, args.seeds)
    if jobs > 1:
        agent_dir = None if out_dir is None else Path(out_dir) / "agent_seed0"
        runs = Parallel(n_jobs=jobs, return_as="generator")(
            delayed(run_seed)(benchmark, args.preset, s, args.episodes, variants, False, agent_dir,
                              args.env_kwargs)
            for s in seeds)
        outs = list(tqdm(runs, total=len(seeds), desc=f"{benchmark} ({jobs} jobs)", leave=False))
    else:
        outs = [run_seed(benchmark, args.preset, s, args.episodes, variants,
                         env_kwargs=args.env_kwargs)
                for s in tqdm(seeds, desc=benchmark, leave=False)]
    return outs


def _leg_joints(y):
    from na_envs.leg import inverse_kinematics

    try:
        return inverse_kinematics(y)[:2]
    except ValueError:
        return np.full(2, np.nan)


# How Tables 1-2 report the error, real minus nominal: (names, map of the state, scale, units,
# title). Other benchmarks report it per state coordinate, in the task's units.
ERROR_TABLES = {
    "vehicle": (("dx", "dy", "dtheta"), None, 1.0, ("m", "m", "rad"),
                "Table 1 (vehicle): real minus nominal"),
    "leg": (("q1", "q2"), _leg_joints, 180 / np.pi, ("deg", "deg"),
            "Table 2 (leg): joint-angle error, real minus nominal"),
}


def evaluate_benchmark(benchmark, args, out_dir):
    """Learn, run and tabulate one benchmark (every one but the pendulum's disturbance sweep)."""
    import gymnasium

    import na_envs  # noqa: F401  (registers the environments)

    bench = benchmark_of(benchmark, args.env_kwargs)
    seeds_out = _variant(_run_seeds(benchmark, args, out_dir=out_dir), "")
    logs = [l for s in seeds_out for l in s.get("logs", [])]
    if benchmark in ERROR_TABLES:
        names, transform, scale, unit, title = ERROR_TABLES[benchmark]
    else:
        task = gymnasium.make(bench.env_id, **bench.env_kwargs).unwrapped.task
        names = tuple(f"d{n}" for n in task.state_names) or tuple(f"dx{i}" for i in range(task.n_state))
        transform, scale, unit = None, 1.0, ("",) * len(names)
        title = f"{benchmark}: real minus nominal (state units)"
    err = _errors(logs, transform)
    err = err[np.all(np.isfinite(err), axis=1)] if err.size else err
    stats = _error_stats(err, names, scale)
    res = summarise(benchmark, seeds_out, args.preset, {"error_statistics": stats})
    res["_comparison"] = _comparison_data(seeds_out)
    paper = bench.paper_table
    header = ["error", "ours max", "ours var", "ours mean"]
    header += ["paper max", "paper var", "paper mean", "unit"] if paper else ["unit"]
    rows = []
    for n, u in zip(names, unit):
        ours = [stats.get(n, {}).get(k) for k in ("max", "var", "mean")]
        theirs = [paper[n][k] for k in ("max", "var", "mean")] if paper else []
        rows.append([n, *ours, *theirs, u])
    text = _write_table(out_dir, title, header, rows)
    text += "\n\n" + _append_rates(out_dir, res)
    _figures_reach(benchmark, seeds_out, out_dir, args)
    return res, text


def _append_rates(out_dir, res):
    rows = _rates_rows(res)
    md = ["| quantity | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in rows]
    if res["failures"]:
        md += ["", "Failures: " + "; ".join(f"seed {f['seed']}: {f['reason']}" for f in res["failures"])]
    with open(out_dir / "table.md", "a") as f:
        f.write("\n" + "\n".join(md) + "\n")
    with open(out_dir / "table.csv", "a", newline="") as f:
        csv.writer(f).writerows(rows)
    return "\n".join(md)


def evaluate_pendulum(args, out_dir):
    from agents.suite import PENDULUM_DISTURBANCES, PENDULUM_LEVELS, get_benchmark

    variants = [(f"{level}/{kind}", {"w_max": level, "disturbance": kind})
                for level in PENDULUM_LEVELS for kind in PENDULUM_DISTURBANCES]
    seeds_out = _run_seeds("pendulum", args, variants, out_dir)
    per_level, all_seeds, fig_runs = {}, [], {}
    for level in PENDULUM_LEVELS:
        outs = []
        for kind in PENDULUM_DISTURBANCES:
            o = _variant(seeds_out, f"{level}/{kind}")
            outs += o
            if o and o[0].get("logs"):
                fig_runs[f"w_max = {level} ({kind})"] = o[0]["logs"][0]
        logs = [l for s in outs for l in s.get("logs", [])]
        err = _errors(logs)
        stats = _error_stats(err, ("theta", "theta_dot"))
        eps_theta = float(np.mean([s["epsilon"][0] for s in outs if "epsilon" in s])) if outs else None
        per_level[str(level)] = {
            "summary": summarise("pendulum", outs, args.preset),
            "theta_error_deg": {k: v * (180 / np.pi) if k != "var" else v * (180 / np.pi) ** 2
                                for k, v in stats.get("theta", {}).items()},
            "tube_radius_theta_deg": None if eps_theta is None else eps_theta * 180 / np.pi,
        }
        all_seeds += outs
    res = summarise("pendulum", all_seeds, args.preset, {"levels": per_level})
    # the comparison with the RL baselines uses the benchmark's own environment (w_max = 0.05, uniform)
    res["_comparison"] = _comparison_data(_variant(seeds_out, f"{0.05}/uniform"))
    paper = get_benchmark("pendulum").paper_table
    header = ["w_max", "tube", "ours mean |dtheta| [deg]", "ours var [deg^2]", "ours max [deg]",
              "paper mean", "paper var", "paper max", "success rate", "tube containment"]
    rows = []
    for level in PENDULUM_LEVELS:
        d, p = per_level[str(level)], paper[str(level)]
        e = d["theta_error_deg"]
        rows.append([level, p["tube"], e.get("mean"), e.get("var"), e.get("max"), p["mean"], p["var"],
                     p["max"], d["summary"]["success_rate"], d["summary"]["tube_containment_rate"]])
    text = _write_table(out_dir, "Table 3 (pendulum, 0 -> 45 deg): angular error, real minus nominal",
                        header, rows)
    text += "\n\n" + _append_rates(out_dir, res)
    if not args.no_figures and fig_runs:
        from agents.figures import plot_phase, plot_tube_time

        ag = _seed0_agent("pendulum", all_seeds)
        target = None
        if ag is not None:
            target = (ag.task.target.low[0], ag.task.target.high[0])
        uniform = {k: v for k, v in fig_runs.items() if "uniform" in k} or fig_runs
        plot_tube_time(out_dir / "fig17_theta_tube.png", uniform, dt=0.01, target=target)
        plot_phase(out_dir / "fig18_phase.png", uniform)
        if ag is not None:
            _common_figures(ag, all_seeds[0], out_dir, dims=(0, 1), names=("theta", "theta_dot"))
    return res, text


def _seed0_agent(benchmark, seeds_out):
    """Seed 0's abstraction agent: kept in process, or loaded from where a worker saved it."""
    for s in seeds_out:
        if "_agent" in s:
            return s["_agent"]
        if "_agent_dir" in s:
            import gymnasium

            import na_envs  # noqa: F401  (registers the environments)
            from agents.abstraction.agent import AbstractionAgent

            bench = benchmark_of(benchmark, s.get("env_kwargs"))
            return AbstractionAgent.load(s["_agent_dir"], gymnasium.make(bench.env_id, **bench.env_kwargs))
    return None


def _common_figures(agent, seed_out, out_dir, dims, names):
    from agents.figures import plot_loss, plot_partition

    plot_loss(out_dir / "loss.png", agent.loss_history, f"training loss ({agent.task.name})")
    z0 = np.concatenate([agent.task.initial_state, agent.u_ref])
    traj = np.array(seed_out["states"][0]) if seed_out.get("states") else None
    plot_partition(out_dir / "partition.png", agent.complex, agent.labels, z0, dims, traj,
                   seed_out.get("plan_keys", ()), names,
                   title=f"{agent.task.name}: cells sliced at the other coordinates of (x0, u_ref)")


def _figures_reach(benchmark, seeds_out, out_dir, args):
    if args.no_figures:
        return
    agent = _seed0_agent(benchmark, seeds_out)
    if agent is None:
        return
    s0 = next(s for s in seeds_out if s.get("seed") == 0)
    names = tuple(agent.task.state_names[:2]) or ("x0", "x1")
    _common_figures(agent, s0, out_dir, (0, 1), names)
    logs = s0.get("logs") or []
    if agent.trajectory is not None and logs:     # tracking="trajectory": nominal, tube and real
        from agents.figures import plot_phase, plot_tube_time

        run = {"seed 0, episode 0 (optimised nominal, then the tube-MPC)": logs[0]}
        box = agent.task.target
        band = (box.low[0], box.high[0]) if hasattr(box, "low") else None
        plot_tube_time(out_dir / "trajectory_tube.png", run, dt=agent.task.dt, name=names[0], target=band)
        plot_phase(out_dir / "trajectory_phase.png", run, names=names)


def _comparison_data(seeds_out):
    ok = [s for s in seeds_out if "failed" not in s]
    return {"episodes": [e for s in seeds_out for e in s.get("episodes", [])],
            "offline_s": float(np.mean([s["report"]["timing"]["offline_s"] for s in ok])) if ok else float("nan"),
            "samples": int(ok[0]["report"]["samples"]) if ok else 0}


def _baseline_budget(benchmark, algo, budget, seed, env_kwargs):
    """What ``train_baseline`` takes for one run: the budget preset, or with ``env_kwargs`` the
    preset's config on those environments (another config hash: its own cached model)."""
    from dataclasses import replace

    from agents.baselines import baseline_config

    if not env_kwargs:
        return budget
    config = baseline_config(benchmark, algo, budget, seed)
    return replace(config, env_kwargs={**config.env_kwargs, **env_kwargs})


def _train_baseline(benchmark, algo, budget, seed, cache_dir):
    """Train one baseline into the cache (worker of :func:`compare_baselines`)."""
    from agents.baselines import train_baseline

    train_baseline(benchmark, algo, budget, seed, cache_dir=cache_dir)


def compare_baselines(benchmark, args, out_dir, abstraction=None):
    """Train (or reuse from the cache) each RL baseline per seed, run it with the shared loop on
    the same seeds and initial states as the abstraction agent, and write the comparison table
    (comparison.md/.csv/.json) and the learning curves (learning_curves.png)."""
    import gymnasium

    from agents.baselines import BaselineAgent
    from agents.comparison import comparison_markdown, comparison_rows, plot_learning_curves, write_comparison
    from agents.evaluation import initial_states, run_episode

    from tqdm.auto import tqdm

    bench = benchmark_of(benchmark, args.env_kwargs)
    preset_budget = "default" if args.preset == "paper" else args.preset

    def budget(algo, seed):
        return _baseline_budget(benchmark, algo, preset_budget, seed, args.env_kwargs)

    results, offline, samples, curves = {}, {}, {}, {}
    if abstraction is not None:
        results["abstraction"] = abstraction["episodes"]
        offline["abstraction"], samples["abstraction"] = abstraction["offline_s"], abstraction["samples"]
    env = gymnasium.make(bench.env_id, **bench.env_kwargs)
    algos = [a for a in args.agents if a != "abstraction"]
    if args.jobs > 1:   # train every (algo, seed) into the cache in parallel; the loop below loads
        from joblib import Parallel, delayed

        runs = [(a, s) for a in algos for s in range(args.seeds)]
        done = Parallel(n_jobs=args.jobs, return_as="generator")(
            delayed(_train_baseline)(benchmark, a, budget(a, s), s, out_dir / "baselines")
            for a, s in runs)
        list(tqdm(done, total=len(runs), desc=f"{benchmark} RL training ({args.jobs} jobs)", leave=False))
    for algo in algos:
        records, times, n = [], [], []
        curves[algo] = []
        for seed in tqdm(range(args.seeds), desc=f"{benchmark} {algo}", leave=False):
            agent = BaselineAgent.train(benchmark, algo, budget(algo, seed), seed,
                                        cache_dir=out_dir / "baselines")
            times.append(agent.offline_seconds)
            n.append(agent.samples)
            curves[algo].append(agent.info.get("learning_curve", []))
            records += [run_episode(env, agent, seed=1000 * seed + k, initial_state=x0,
                                    success_kind=bench.success_kind).summary()
                        for k, x0 in enumerate(initial_states(env, args.episodes, seed))]
        results[algo], offline[algo], samples[algo] = records, float(np.mean(times)), int(np.mean(n))
    rows = comparison_rows(results, offline, samples)
    title = f"{benchmark}: agents on the same seeds and initial states ({args.preset})"
    write_comparison(rows, out_dir, title=title)
    if curves and not args.no_figures:
        plot_learning_curves(curves, samples.get("abstraction"), out_dir / "learning_curves.png",
                             title=f"{benchmark}: RL learning curves")
    return comparison_markdown(rows, title)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


def main(argv=None):
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    summary = {}
    for name in args.benchmarks:
        t0 = time.perf_counter()
        bdir = out / name
        bdir.mkdir(parents=True, exist_ok=True)
        res, text = None, ""
        if "abstraction" in args.agents:
            if name == "pendulum":
                res, text = evaluate_pendulum(args, bdir)
            else:
                res, text = evaluate_benchmark(name, args, bdir)
        if any(a != "abstraction" for a in args.agents):
            text += "\n\n" + compare_baselines(name, args, bdir, res and res["_comparison"])
        total = time.perf_counter() - t0
        if res is not None:
            res["timing"]["total_s"] = total
            res["env_kwargs"] = args.env_kwargs
            (bdir / "results.json").write_text(json.dumps(_jsonable(res), indent=2))
        print(f"\n## {name} ({args.preset}, {args.seeds} seed(s) x {args.episodes} episode(s), "
              f"{total:.0f} s)\n")
        print(text)
        summary[name] = {"success_rate": None if res is None else res["success_rate"], "total_s": total}
    print(f"\nwrote {out}/ in {time.perf_counter() - t_all:.0f} s: " + json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
