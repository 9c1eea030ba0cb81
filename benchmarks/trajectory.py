"""Trajectory benchmark: the swing-up's long nominal (``tracking="trajectory"``).

Learns the swing-up agent (``--preset``, seed 0; ~20 s at "default") or loads a saved one
(``--agent-dir``, e.g. ``results/swingup/agent_seed0``), then times ``optimise_trajectory`` from
the task's initial state and from ``--starts`` other initial states (the evaluation's list), cold
(u_ref held) and warm-started with the offline inputs: CPU seconds, QPs, line-search steps, the
rollout cost and whether the nominal ends within 0.3 rad of upright.

python benchmarks/trajectory.py [--preset quick|default] [--agent-dir DIR] [--starts 3] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):   # as evaluate.py
    os.environ.setdefault(_var, "1")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

import na_envs  # noqa: E402,F401  (registers the environments)
from agents.abstraction.agent import AbstractionAgent  # noqa: E402
from agents.abstraction.config import preset  # noqa: E402
from agents.evaluation import initial_states  # noqa: E402
from agents.suite import get_benchmark  # noqa: E402


def swingup_agent(preset_name="default", agent_dir=None):
    """(agent, env, CPU seconds): the swing-up agent loaded from ``agent_dir``, else learnt at
    ``preset_name`` with seed 0."""
    bench = get_benchmark("swingup")
    env = gymnasium.make(bench.env_id, **bench.env_kwargs)
    t = time.process_time()
    agent = AbstractionAgent.load(agent_dir, env) if agent_dir else \
        AbstractionAgent(env, preset("swingup", preset_name)).learn(seed=0)
    return agent, env, time.process_time() - t


def one(agent, x0, u_init, label):
    t = time.process_time()
    s = agent._tracker.optimise(np.asarray(x0, float), u_init=u_init)
    cpu = time.process_time() - t
    end = None if s.x_bar is None else s.x_bar[-1].tolist()
    return {"start": label, "x0": np.round(x0, 4).tolist(), "warm": u_init is not None,
            "status": s.status, "cpu_s": cpu, "qp_solves": s.qp_solves,
            "iterations": s.info.get("iterations"), "rollout_cost": s.info.get("rollout_cost"),
            "x_end": end, "ends_upright": end is not None and abs(end[0] - np.pi) < 0.3}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default", choices=["quick", "default"])
    ap.add_argument("--agent-dir", default=None)
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    agent, env, learn_s = swingup_agent(args.preset, args.agent_dir)
    offline = agent.trajectory.u_bar if agent.trajectory is not None and agent.trajectory.ok else None
    starts = initial_states(env, args.starts + 1, seed=0)
    rows = [one(agent, starts[0], None, "task initial state")]
    for k, x0 in enumerate(starts[1:], 1):
        rows += [one(agent, x0, None, f"start {k}"), one(agent, x0, offline, f"start {k}")]
    out = {"horizon": agent.config.trajectory.horizon, "learn_or_load_cpu_s": learn_s, "runs": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"swing-up trajectory, horizon {out['horizon']} (learn/load {learn_s:.1f} s CPU)")
    print("start                 warm  status        CPU s   QPs  iters  rollout cost  upright")
    for r in rows:
        print(f"{r['start']:<21} {str(r['warm']):<5} {r['status']:<12} {r['cpu_s']:6.2f} {r['qp_solves']:5d} "
              f"{r['iterations']:6d} {r['rollout_cost']:13.4g}  {r['ends_upright']}")


if __name__ == "__main__":
    main()
