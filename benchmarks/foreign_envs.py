"""The abstraction agent on environments that are not benchmarks, with the automatic
configuration (``agents.abstraction.auto``) and no tuning: each env through ``na_envs.wrap`` with
its task, uniform reset-to-state samples, ``--seeds`` agents x ``--episodes`` episodes from
``agents.evaluation.initial_states`` (the task's initial state, then uniform in its initial box),
success = reach the target and hold it to the last step (mountain-car: reach it, where the env
ends the episode).

The envs and their tasks are ``na_envs.foreign``'s (registered ids); ``evaluate.py --benchmark
wrapped_pendulum,... --preset auto`` runs the same agents with the full tables.

    python benchmarks/foreign_envs.py --env pendulum-v1,point-mass --seeds 10 --episodes 2
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np

import na_envs  # noqa: F401  (registers the environments)
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.auto import auto_config
from agents.evaluation import initial_states, run_episode
from agents.results import _step_rates


ENVS = {"pendulum-v1": "na_envs/WrappedPendulum-v0",
        "inverted-pendulum-v5": "na_envs/WrappedInvertedPendulum-v0",
        "reacher-v5": "na_envs/Reacher-v0", "point-mass": "na_envs/PointMass-v0",
        "cartpole-balance": "na_envs/CartpoleBalance-v0", "cartpole-swingup": "na_envs/CartpoleSwingup-v0",
        "mountain-car": "na_envs/MountainCar-v0"}
#: success: reach the target and hold it to the last step, or only reach it where the env ends
#: the episode at its goal
SUCCESS = {"mountain-car": "reach"}


def run(name: str, seeds: int, episodes: int, overrides: dict) -> dict:
    out = {"env": name, "episodes": 0, "success": 0, "violations": 0, "learn_s": [], "logs": []}
    for seed in range(seeds):
        env = gymnasium.make(ENVS[name])
        t = time.perf_counter()
        agent = AbstractionAgent(env, auto_config(env.unwrapped.task, **overrides)).learn(seed=seed)
        out["learn_s"].append(time.perf_counter() - t)
        for i, x0 in enumerate(initial_states(env, episodes, seed)):
            r = run_episode(env, agent, seed=1000 * seed + i, initial_state=x0,
                            success_kind=SUCCESS.get(name, "reach_and_hold"))
            out["episodes"] += 1
            out["success"] += bool(r.success)
            out["violations"] += bool(r.violation)
            out["logs"].append(r.agent_log)
        print(f"{name} seed {seed}: {out['success']}/{out['episodes']} so far, "
              f"{out['violations']} with a violation", flush=True)
    rates = _step_rates(out.pop("logs"))
    out.update({k: rates[k] for k in ("certified_step_rate", "tube_containment_rate",
                                      "best_effort_rate", "control_step_ms_median")})
    out["learn_s"] = float(np.median(out["learn_s"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default=",".join(ENVS), help=f"comma-separated among {list(ENVS)}")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--agent-config", type=json.loads, default={},
                    help="overrides of the automatic configuration (a JSON object)")
    args = ap.parse_args()
    names = [n.strip() for n in args.env.split(",") if n.strip()]
    bad = [n for n in names if n not in ENVS]
    if bad:
        ap.error(f"unknown env {bad}; choose from {list(ENVS)}")
    rows = [run(n, args.seeds, args.episodes, args.agent_config) for n in names]
    print("| env | success | episodes with a violation | certified steps | tube containment | "
          "best-effort steps | controller ms (median) | learn s (median) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['env']} | {r['success']}/{r['episodes']} | {r['violations']} | "
              f"{r['certified_step_rate']:.1%} | {r['tube_containment_rate']:.1%} | "
              f"{r['best_effort_rate']:.1%} | {r['control_step_ms_median']:.1f} | {r['learn_s']:.0f} |")


if __name__ == "__main__":
    main()
