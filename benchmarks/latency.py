"""Controller-step latency of learned agents on the benchmarks, against the real-time budget.

For each benchmark and seed: learn the agent (``--preset``, default "default"; learning includes
the offline warm-up, ``AbstractionAgent.warm_up``), run ``--episodes`` episodes from the fixed
initial states of ``agents.evaluation.initial_states`` and print, per benchmark, the controller
step's median / p99 / max (ms), the half control period it should stay under, the p99 over the
episodes after each agent's first (which builds the QPs of the sequences the real loop visits),
the condensed QPs built per step (``control.condensed.condense``: one per new mode sequence), the
mean time of one condensed-QP build, and the warm-up's seconds.

python benchmarks/latency.py [--benchmark vehicle,pendulum,leg] [--seeds 1] [--episodes 2] [--json]
    [--agent-config '{"error_bound": {"closed_loop_rounds": 1}}']

Timings depend on the (shared) machine: compare runs made one after the other on an idle CPU.
"""
from __future__ import annotations

import argparse
import json
import os
import time

# Small matrices everywhere: one BLAS thread, as evaluate.py; before numpy.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402


class _CondenseTimer:
    """Counts and times ``condense`` calls made through ``TubeMPC._problem``."""

    def __init__(self):
        self.calls, self.seconds = 0, 0.0

    def __enter__(self):
        from agents.abstraction.control import tube_mpc
        self._module, self._orig = tube_mpc, tube_mpc.condense

        def timed(*args, **kwargs):
            t = time.perf_counter()
            out = self._orig(*args, **kwargs)
            self.seconds += time.perf_counter() - t
            self.calls += 1
            return out

        tube_mpc.condense = timed
        return self

    def __exit__(self, *exc):
        self._module.condense = self._orig


def bench(name: str, seeds: int, episodes: int, preset_name: str, overrides=None) -> dict:
    import gymnasium

    import na_envs  # noqa: F401  (registers the environments)
    from agents.abstraction.agent import AbstractionAgent
    from agents.abstraction.config import preset
    from agents.evaluation import initial_states, run_episode
    from agents.suite import get_benchmark

    b = get_benchmark(name)
    env = gymnasium.make(b.env_id, **b.env_kwargs)
    ms, later, warm, steps = [], [], [], 0     # later: the steps after each agent's first episode
    timer = _CondenseTimer()
    for seed in range(seeds):
        agent = AbstractionAgent(env, preset(name, preset_name, **(overrides or {}))).learn(seed=seed)
        warm.append(agent.report.get("warm_up", {}).get("seconds", 0.0))
        with timer:
            for k, x0 in enumerate(initial_states(env, episodes, seed)):
                rec = run_episode(env, agent, seed=1000 * seed + k, initial_state=x0,
                                  success_kind=b.success_kind)
                ms += list(rec.controller_ms)
                if k > 0:
                    later += list(rec.controller_ms)
                steps += rec.steps
    a = np.asarray(ms)
    half_period_ms = 500.0 * env.unwrapped.task.dt
    return {"benchmark": name, "seeds": seeds, "episodes": seeds * episodes, "steps": steps,
            "median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "half_period_ms": half_period_ms,
            # the first real episode builds the QPs of the mode sequences the real loop visits
            "p99_after_first_episode_ms": float(np.percentile(later, 99)) if later else None,
            "condensed_per_step": timer.calls / max(steps, 1),
            "condense_ms": 1e3 * timer.seconds / max(timer.calls, 1),
            "warm_up_s": float(np.mean(warm))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--benchmark", default="vehicle,pendulum,leg")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--preset", default="default")
    p.add_argument("--agent-config", type=json.loads, default={},
                   help="overrides of the preset (a JSON object, AgentConfig.replace's names)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rows = [bench(name, args.seeds, args.episodes, args.preset, args.agent_config)
            for name in args.benchmark.split(",")]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'benchmark':10s} {'median':>7s} {'p99':>7s} {'max':>7s} {'budget':>7s} "
          f"{'p99 later':>9s} {'QPs built/step':>14s} {'ms/build':>8s} {'warm-up s':>9s}")
    for r in rows:
        later = r["p99_after_first_episode_ms"]
        print(f"{r['benchmark']:10s} {r['median_ms']:7.2f} {r['p99_ms']:7.1f} {r['max_ms']:7.1f} "
              f"{r['half_period_ms']:7.1f} {'-' if later is None else f'{later:.1f}':>9s} "
              f"{r['condensed_per_step']:14.2f} {r['condense_ms']:8.2f} {r['warm_up_s']:9.1f}")


if __name__ == "__main__":
    main()
