#!/usr/bin/env python
"""Reproduce section 6 of the paper on the na_envs benchmarks, and report what it does not.

    python evaluate.py                       # all benchmarks, default preset
    python evaluate.py --benchmark pendulum --preset quick --seeds 2
    python evaluate.py --agent all --backend dask --address tcp://HOST:8786 --out /shared/results
    python evaluate.py --agent all --resume      # after a crash or Ctrl-C: only the missing units

For each benchmark it learns the abstraction agent once per seed (for the pendulum once per seed
and disturbance level), runs the episodes with the shared evaluation loop, and writes into
``<out>/<benchmark>/``: ``results.json`` (every rate, timing and error statistic, with the
paper's figures beside ours), ``table.md`` / ``table.csv`` (the paper-style table) and PNG figures.

Work is split into units, one per (benchmark, agent, preset, seed): learn that agent and run its
episodes. Units run in local processes (``--backend local``, joblib) or on a Dask cluster
(``--backend dask``, see agents/sweep.py); each finished unit is written at once to
``<out>/<benchmark>/units/<agent>-<preset>-seed<k>.json`` (seed 0's abstraction agent to
``<out>/<benchmark>/agent_seed0/``), and the tables are built from those files, so ``--resume``
after an interruption computes only the units that are missing, made with another configuration
or code version, or corrupt. ``timing.total_s`` in results.json is the compute time of the
benchmark's units (wherever and whenever they ran) plus the time to tabulate them.

Definitions used in the tables:
* error statistics (Tables 1-3): per step, real minus nominal state (x_k - x_bar_k, x_bar_k the
  nominal the controller predicted for step k one step earlier) over all steps of all episodes;
  "max" and "mean" of its absolute value, "var" of the signed error;
* success: see agents/evaluation.py (reach without violation; for hold tasks also in the target
  at the last step); violation rate: episodes with any constraint violation; hold rate (hold
  tasks): steps in the target after it was first reached, with the episodes that left it;
* tube containment: steps whose measured state lies in the tube cross-section predicted for it;
* model validity: steps whose real (x, u) lies in the cell used for the prediction.

(Over 500 lines: the command line, the units and the per-benchmark tables and figures of the main
job; the aggregation is in agents/results.py, the sweep engine in agents/sweep.py.)
"""
from __future__ import annotations

import argparse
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

from agents.results import (_append_rates, _closed_loop_error, _error_stats, _errors,  # noqa: E402,F401
                            _rates_rows, _step_rates, _write_table, summarise)

PRESETS = ("quick", "default", "paper", "full", "auto")
AGENTS = ("abstraction", "sac", "td3", "ppo")
DEFAULT_SEEDS = {"quick": 1, "default": 3, "paper": 3, "full": 5, "auto": 3}
DEFAULT_EPISODES = {"quick": 1, "default": 2, "paper": 2, "full": 2, "auto": 2}
DEFAULT_JOBS = max(1, os.cpu_count() or 1)
BACKENDS = ("local", "dask")
#: the source a unit's result depends on (hashed into its code version, agents/sweep.py)
UNIT_CODE = ("evaluate.py", "agents", "na_envs", "assets")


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
                        "abstraction agent and the long RL training budgets, 'auto' the "
                        "abstraction agent configured from the task alone "
                        "(agents/abstraction/auto.py; RL at their default budgets) (default: default)")
    p.add_argument("--seeds", type=int, default=None,
                   help="number of seeds 0..N-1; each seed learns its own agent "
                        f"(default: {DEFAULT_SEEDS})")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per seed, from a fixed list of initial states (default: {DEFAULT_EPISODES})")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--jobs", type=int, default=DEFAULT_JOBS,
                   help="parallel processes (joblib) for the units with --backend local, or the "
                        "number of one-thread workers of the local cluster with --backend dask and "
                        "no --address; results do not depend on it "
                        f"(default: the number of cores, {DEFAULT_JOBS})")
    p.add_argument("--backend", default="local", choices=BACKENDS,
                   help="where the units (benchmark, agent, preset, seed) run: 'local' processes "
                        "(joblib, --jobs of them) or a 'dask' cluster: the one at --address, or "
                        "without it a local cluster of --jobs one-thread workers (needs "
                        "pip install -e '.[distributed]'); results do not depend on it "
                        "(default: local)")
    p.add_argument("--address", default=None,
                   help="scheduler address of a running Dask cluster, e.g. tcp://10.0.0.1:8786 "
                        "(with --backend dask; --out must then be a path the workers can write "
                        "to, e.g. a shared filesystem, for the RL model cache)")
    p.add_argument("--resume", action="store_true",
                   help="keep the units already written to --out whose configuration (agent and "
                        "environment config, episodes, code version) matches; compute the rest "
                        "(missing, stale or corrupt files are reported and computed again)")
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
    p.add_argument("--qp-solver", default=None, metavar="NAME",
                   help="QP solver of the abstraction agent's tube-MPC and trajectory optimiser: "
                        "daqp or any installed qpsolvers solver (benchmarks/control.py --solvers "
                        "compares them; default: the preset's, daqp)")
    p.add_argument("--agent-config", default="{}", metavar="JSON",
                   help="overrides of the abstraction agent's preset (a JSON object of "
                        """AgentConfig.replace arguments: flat names or sections), e.g. '{"control": """
                        """{"tighten": "safety", "horizon": 20}}' (default: none)""")
    args = p.parse_args(argv)

    def json_object(option, text):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as err:
            p.error(f"{option} must be a JSON object, got {text!r} ({err})")
        if not isinstance(value, dict):
            p.error(f"{option} must be a JSON object, got {value!r}")
        return value

    args.agent_config = json_object("--agent-config", args.agent_config)
    args.env_kwargs = json_object("--env-kwargs", args.env_kwargs)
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
    if args.qp_solver is not None:
        from agents.abstraction.control.qp import check_solver

        try:
            check_solver(args.qp_solver)
        except ValueError as err:
            p.error(f"--qp-solver: {err}")
        args.agent_config = {**args.agent_config, "qp_solver": args.qp_solver}
    if args.agent_config:   # fail fast: unknown keys are named
        from agents.abstraction.config import preset

        for name in args.benchmarks:
            try:
                preset(name, _agent_preset(args.preset), env_kwargs=args.env_kwargs,
                       **args.agent_config)
            except (TypeError, ValueError) as err:
                p.error(f"--agent-config {args.agent_config}: {err}")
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
        missing = [b for b in args.benchmarks
                   if agent_preset != "auto" and agent_preset not in AGENT_PRESETS.get(b, {})]
        if missing:
            known = sorted(AGENT_PRESETS.get(missing[0], {})) + ["auto"]
            p.error(f"no {agent_preset!r} agent preset for {missing} (the paper gives none for them); "
                    f"their presets: {', '.join(known)} (auto: configured from the task alone)")
    if args.seeds < 1:
        p.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.address and args.backend != "dask":
        p.error("--address needs --backend dask")
    if args.backend == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            p.error("--backend dask needs Dask distributed: pip install -e '.[distributed]'")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {str(out)!r} exists and is not a folder")
    return args


# --------------------------------------------------------------------------- one seed


def benchmark_of(name: str, env_kwargs=None):
    """The suite's benchmark ``name``, with ``env_kwargs`` (``--env-kwargs``) over its own."""
    from dataclasses import replace

    from agents.suite import get_benchmark

    bench = get_benchmark(name)
    return replace(bench, env_kwargs={**bench.env_kwargs, **env_kwargs}) if env_kwargs else bench


def run_seed(benchmark: str, preset_name: str, seed: int, episodes: int, variants=None,
             keep_agent: bool = True, agent_dir=None, env_kwargs=None, overrides=None):
    """Learn one agent and run its episodes; returns plain data (JSON-able plus trajectories).

    ``variants``: [(label, env_kwargs)] of environments to run the same agent on (the pendulum's
    disturbance levels and kinds); the agent learns on the first, and before each variant its
    tube is re-sized for that variant's declared disturbance bound. Default: one variant, the
    benchmark's own environment. Seed 0's agent is returned under ``_agent`` when ``keep_agent``
    (in-process runs) and saved to ``agent_dir`` when given (for the figures of parallel runs).
    ``env_kwargs``: over the benchmark's own (``benchmark_of``), under each variant's.
    ``overrides``: of the preset (``--agent-config``, ``--qp-solver``; AgentConfig.replace).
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
    agent = AbstractionAgent(envs[0], preset(benchmark, _agent_preset(preset_name),
                                             env_kwargs=env_kwargs, **(overrides or {})))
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
                       "states": [r.states.tolist() for r in records], "epsilon": agent.epsilon.tolist(),
                       "diagnosis": agent.report["diagnosis"],
                       "closed_loop_error": _closed_loop_error(agent, records)}
    report = dict(agent.report)
    report["timing"]["offline_s"] = offline_s
    out = {
        "seed": seed, "report": report, "variants": runs, "env_kwargs": dict(env_kwargs or {}),
        "loss": agent.loss_history, "cells_built": len(agent.complex.cells()),
        "plan_keys": list(agent.active_plan.keys) if agent.active_plan is not None else [],
        "plan_cells": len(agent.active_plan.keys) if agent.active_plan is not None else None,
        "gains": agent.gain_summaries(),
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


# --------------------------------------------------------------------------- units
def _rl_budget(preset_name):
    """The RL budget preset of an evaluate.py preset (the paper gives none for the baselines, the
    automatic configuration is the abstraction agent's)."""
    return "default" if preset_name in ("paper", "auto") else preset_name


def _agent_preset(preset_name):
    """The abstraction agent's preset of an evaluate.py preset."""
    return "default" if preset_name == "full" else preset_name


def _abstraction_variants(benchmark):
    """[label, env kwargs] of the environments one abstraction unit runs on (see run_seed)."""
    if benchmark != "pendulum":
        return None
    from agents.suite import PENDULUM_DISTURBANCES, PENDULUM_LEVELS

    return [[f"{level}/{kind}", {"w_max": level, "disturbance": kind}]
            for level in PENDULUM_LEVELS for kind in PENDULUM_DISTURBANCES]


def code_version():
    """This checkout's code version (agents/sweep.py: package version, SHA-256 of the source,
    library versions), part of every unit's configuration."""
    from agents.sweep import code_version as version

    return version(Path(__file__).resolve().parent, UNIT_CODE)


def sweep_units(args):
    """The units of this run, in order: per benchmark, per agent, per seed. A unit's config
    (hashed; what ``--resume`` compares) is its spec, the agent's full config, the benchmark's
    environment and the code version."""
    from dataclasses import asdict

    from agents.sweep import Unit

    out = Path(args.out).resolve()
    code = code_version()
    units = []
    for name in args.benchmarks:
        bench = benchmark_of(name, args.env_kwargs)
        env = {"env_id": bench.env_id, "env_kwargs": bench.env_kwargs, "success_kind": bench.success_kind}
        for agent in args.agents:
            for seed in range(args.seeds):
                unit = {"benchmark": name, "agent": agent, "preset": args.preset, "seed": seed}
                spec = {**unit, "episodes": args.episodes, "env_kwargs": dict(args.env_kwargs)}
                artefacts = None
                if agent == "abstraction":
                    from agents.abstraction.config import preset

                    overrides = dict(getattr(args, "agent_config", {}))
                    spec["variants"] = _abstraction_variants(name)
                    spec["overrides"] = overrides
                    agent_config = json.loads(preset(name, _agent_preset(args.preset),
                                                     env_kwargs=args.env_kwargs, **overrides).to_json())
                    artefacts = out / name / "agent_seed0" if seed == 0 else None
                else:
                    from agents.baselines import BaselineConfig, baseline_config

                    budget = _baseline_budget(name, agent, _rl_budget(args.preset), seed, args.env_kwargs)
                    config = budget if isinstance(budget, BaselineConfig) else \
                        baseline_config(name, agent, budget, seed)
                    agent_config = asdict(config)
                    spec["cache_dir"] = str(out / name / "baselines")
                config = {**{k: v for k, v in spec.items() if k != "cache_dir"},
                          "agent_config": agent_config, "environment": env, "code_version": code}
                units.append(Unit(key=f"{name}/{agent}/{args.preset}/seed{seed}", unit=unit, spec=spec,
                                  config=config, path=out / name / "units" / f"{agent}-{args.preset}-seed{seed}.json",
                                  artefact_dir=artefacts))
    return units


def run_unit(spec):
    """One unit (on a worker): learn the agent of (benchmark, agent, preset, seed) and run its
    episodes; returns {"result": JSON-able, "files": {name: bytes}} (seed 0's saved abstraction
    agent, for the figures). RL models go to the cache folder ``spec["cache_dir"]``."""
    name, agent, seed = spec["benchmark"], spec["agent"], spec["seed"]
    if agent == "abstraction":
        import tempfile

        from agents.sweep import pack_dir

        with tempfile.TemporaryDirectory(prefix="na-unit-") as tmp:
            agent_dir = Path(tmp) / "agent" if seed == 0 else None
            out = run_seed(name, spec["preset"], seed, spec["episodes"], spec.get("variants"),
                           keep_agent=False, agent_dir=agent_dir, env_kwargs=spec["env_kwargs"],
                           overrides=spec.get("overrides"))
            out.pop("_agent_dir", None)
            files = pack_dir(agent_dir) if agent_dir is not None and agent_dir.is_dir() else {}
        return {"result": out, "files": files}

    import gymnasium

    import na_envs  # noqa: F401  (registers the environments)
    from agents.baselines import BaselineAgent
    from agents.evaluation import initial_states, run_episode

    bench = benchmark_of(name, spec["env_kwargs"])
    budget = _baseline_budget(name, agent, _rl_budget(spec["preset"]), seed, spec["env_kwargs"])
    model = BaselineAgent.train(name, agent, budget, seed, cache_dir=spec["cache_dir"])
    env = gymnasium.make(bench.env_id, **bench.env_kwargs)
    records = [run_episode(env, model, seed=1000 * seed + k, initial_state=x0,
                           success_kind=bench.success_kind).summary()
               for k, x0 in enumerate(initial_states(env, spec["episodes"], seed))]
    env.close()
    return {"result": {"seed": seed, "episodes": records, "offline_s": model.offline_seconds,
                       "samples": model.samples, "learning_curve": model.info.get("learning_curve", []),
                       "model_cached": bool(model.info.get("cached"))}}


def _unit_results(benchmark, agent, args):
    """The results of one benchmark's units of ``agent`` in seed order, from their unit files
    (``_wall_s``: the unit's compute time). Seed 0's abstraction result points to its saved
    agent (``_agent_dir``)."""
    from agents.sweep import read_unit

    outs = []
    for u in sweep_units(args):
        if u.unit["benchmark"] != benchmark or u.unit["agent"] != agent:
            continue
        status, data = read_unit(u)
        if status != "done":
            raise RuntimeError(f"unit {u.key}: {status} ({data})")
        res = dict(data["result"], _wall_s=data.get("wall_s") or 0.0)
        if u.artefact_dir is not None and data.get("files"):
            res["_agent_dir"] = str(u.artefact_dir)
        outs.append(res)
    return outs


def _run_seeds(benchmark, args, variants=None, out_dir=None):
    """The abstraction agent's per-seed results of ``benchmark``, from the unit files (the
    units, ``variants`` included, were computed by the sweep in :func:`main`)."""
    return _unit_results(benchmark, "abstraction", args)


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


def evaluate_pendulum(args, out_dir):
    from agents.suite import PENDULUM_DISTURBANCES, PENDULUM_LEVELS, get_benchmark

    seeds_out = _run_seeds("pendulum", args, out_dir=out_dir)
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
              "paper mean", "paper var", "paper max", "success rate", "hold rate",
              "tube containment"]
    rows = []
    for level in PENDULUM_LEVELS:
        d, p = per_level[str(level)], paper[str(level)]
        e = d["theta_error_deg"]
        rows.append([level, p["tube"], e.get("mean"), e.get("var"), e.get("max"), p["mean"], p["var"],
                     p["max"], d["summary"]["success_rate"], d["summary"].get("hold_rate"),
                     d["summary"]["tube_containment_rate"]])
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
            "samples": int(_env_samples(ok[0]["report"])) if ok else 0}


def _env_samples(report) -> int:
    """The system's transitions an agent used offline: its training data and the closed-loop
    episodes of the error-bound refinement (``report["env_samples"]``; reports from before that
    count held the training data only)."""
    return report.get("env_samples", report["samples"])


def _baseline_budget(benchmark, algo, budget, seed, env_kwargs):
    """What ``train_baseline`` takes for one run: the budget preset, or with ``env_kwargs`` the
    preset's config on those environments (another config hash: its own cached model)."""
    from dataclasses import replace

    from agents.baselines import baseline_config

    if not env_kwargs:
        return budget
    config = baseline_config(benchmark, algo, budget, seed)
    return replace(config, env_kwargs={**config.env_kwargs, **env_kwargs})


def compare_baselines(benchmark, args, out_dir, abstraction=None):
    """Write the comparison table (comparison.md/.csv/.json) and the learning curves
    (learning_curves.png) of the RL baselines' units (each trained, or reused from the cache, and
    run with the shared loop on the same seeds and initial states as the abstraction agent)."""
    from agents.comparison import comparison_markdown, comparison_rows, plot_learning_curves, write_comparison

    results, offline, samples, curves = {}, {}, {}, {}
    if abstraction is not None:
        results["abstraction"] = abstraction["episodes"]
        offline["abstraction"], samples["abstraction"] = abstraction["offline_s"], abstraction["samples"]
    for algo in [a for a in args.agents if a != "abstraction"]:
        runs = _unit_results(benchmark, algo, args)
        results[algo] = [e for r in runs for e in r["episodes"]]
        offline[algo] = float(np.mean([r["offline_s"] for r in runs]))
        samples[algo] = int(np.mean([r["samples"] for r in runs]))
        curves[algo] = [r["learning_curve"] for r in runs]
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


def _report_sweep(report, units):
    """Say on stderr what the sweep did; returns the exit status (0, 1: units failed,
    128 + signal: interrupted)."""
    say = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    say(f"units: {len(report.done)} computed, {len(report.resumed)} taken from their files"
        f" (--resume), {len(report.failed)} failed, of {len(units)} ({report.backend})")
    for key, reason in report.failed:
        say(f"  failed: {key}: {reason}")
    if report.interrupted is not None:
        import signal

        name = signal.Signals(report.interrupted).name
        say(f"interrupted by {name}: lost the {len(report.lost)} unit(s) in flight"
            + (": " + ", ".join(report.lost) if report.lost else ""))
        say(f"the {len(report.done) + len(report.resumed)} finished unit(s) are in their files; "
            "run the same command with --resume to compute only the rest")
        return 128 + int(report.interrupted)
    if report.failed:
        say("the other units are in their files; run the same command with --resume to retry the failed ones")
    return 1 if report.failed else 0


def main(argv=None):
    from agents.sweep import git_commit, run_units

    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    units = sweep_units(args)
    try:
        report = run_units(units, "evaluate:run_unit", backend=args.backend, jobs=args.jobs,
                           address=args.address, resume=args.resume, code_include=UNIT_CODE,
                           git=git_commit(Path(__file__).resolve().parent))
    except (OSError, TimeoutError) as err:    # no scheduler at --address, or no worker joined
        print(f"evaluate.py: the Dask cluster at {args.address} cannot be used: {err}", file=sys.stderr)
        return 2
    status = _report_sweep(report, units)
    if report.interrupted is not None:
        return status
    incomplete = {key.split("/")[0] for key, _ in report.failed}
    summary = {}
    for name in args.benchmarks:
        if name in incomplete:
            print(f"\n## {name}: units failed, no tables written (see above)\n")
            summary[name] = {"success_rate": None, "failed": True}
            continue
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
        # compute time of the benchmark's units (wherever and whenever they ran) + tabulation
        compute = sum(r["_wall_s"] for a in args.agents for r in _unit_results(name, a, args))
        total = compute + time.perf_counter() - t0
        if res is not None:
            res["timing"]["total_s"] = total
            res["env_kwargs"] = args.env_kwargs
            (bdir / "results.json").write_text(json.dumps(_jsonable(res), indent=2))
        print(f"\n## {name} ({args.preset}, {args.seeds} seed(s) x {args.episodes} episode(s), "
              f"{total:.0f} s)\n")
        print(text)
        summary[name] = {"success_rate": None if res is None else res["success_rate"], "total_s": total}
    print(f"\nwrote {out}/ in {time.perf_counter() - t_all:.0f} s: " + json.dumps(summary))
    return status


if __name__ == "__main__":
    sys.exit(main())
