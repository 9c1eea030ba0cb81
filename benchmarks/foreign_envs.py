"""The abstraction agent on environments that are not benchmarks, with the automatic
configuration (``agents.abstraction.auto``) and no tuning: each env through ``na_envs.wrap`` with
the task below, uniform reset-to-state samples, ``--seeds`` agents x ``--episodes`` episodes from
``agents.evaluation.initial_states`` (the task's initial state, then uniform in its initial box),
success = reach the target and hold it to the last step.

Tasks (state = the family's default: classic ``unwrapped.state``, MuJoCo / dm_control
``[qpos, qvel]``):

* ``pendulum-v1`` -- Gymnasium's Pendulum-v1 (100 steps of 0.05 s): domain |angle| <= 1 rad,
  |rate| <= 4; target |angle| <= 0.1, |rate| <= 0.5; starts |angle|, |rate| <= 0.3.
* ``inverted-pendulum-v5`` -- Gymnasium MuJoCo InvertedPendulum-v5 (100 steps of 0.04 s): the
  task of ``benchmarks/wrapped_inverted_pendulum.py``.
* ``point-mass`` -- dm_control ``point_mass`` ``easy`` (300 steps of 0.02 s): domain |x|, |y| <=
  0.29 (inside the walls), speeds <= 0.15 (the terminal speed at full input is 0.1); target
  |x|, |y| <= 0.02 (the suite's target radius is 0.015), speeds <= 0.05; starts |x|, |y| <= 0.25
  at rest.
* ``cartpole-balance`` -- dm_control ``cartpole`` ``balance`` (300 steps of 0.01 s): domain
  |x| <= 1.5 (the rail ends at 1.8), |angle| <= 0.5 rad, |x_dot| <= 3, |rate| <= 5; target
  |x| <= 0.5, |angle| <= 0.1, |x_dot| <= 1, |rate| <= 1; starts |x| <= 0.2, |angle| <= 0.1, speeds
  <= 0.1.

    python benchmarks/foreign_envs.py --env pendulum-v1,point-mass --seeds 10 --episodes 2
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np

import na_envs
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.auto import auto_config
from agents.evaluation import initial_states, run_episode
from agents.results import _step_rates


def _dm(domain, task, steps):
    from dm_control import suite

    return gymnasium.wrappers.TimeLimit(na_envs.DMControlEnv(suite.load(domain, task)), steps)


def _inverted_pendulum_task():
    from wrapped_inverted_pendulum import TASK     # same folder

    return TASK


ENVS = {
    "pendulum-v1": (lambda: gymnasium.make("Pendulum-v1", max_episode_steps=100), lambda: dict(
        state_low=[-1.0, -4.0], state_high=[1.0, 4.0], target=([-0.1, -0.5], [0.1, 0.5]),
        initial_state=[0.3, 0.0], initial_box=([-0.3, -0.3], [0.3, 0.3]))),
    "inverted-pendulum-v5": (lambda: gymnasium.make("InvertedPendulum-v5", max_episode_steps=100),
                             _inverted_pendulum_task),
    "point-mass": (lambda: _dm("point_mass", "easy", 300), lambda: dict(
        state_low=[-0.29, -0.29, -0.15, -0.15], state_high=[0.29, 0.29, 0.15, 0.15],
        target=([-0.02, -0.02, -0.05, -0.05], [0.02, 0.02, 0.05, 0.05]),
        initial_state=[0.2, 0.2, 0.0, 0.0],
        initial_box=([-0.25, -0.25, 0.0, 0.0], [0.25, 0.25, 0.0, 0.0]))),
    "cartpole-balance": (lambda: _dm("cartpole", "balance", 300), lambda: dict(
        state_low=[-1.5, -0.5, -3.0, -5.0], state_high=[1.5, 0.5, 3.0, 5.0],
        target=([-0.5, -0.1, -1.0, -1.0], [0.5, 0.1, 1.0, 1.0]),
        initial_state=[0.0, 0.1, 0.0, 0.0],
        initial_box=([-0.2, -0.1, -0.1, -0.1], [0.2, 0.1, 0.1, 0.1]))),
}


def run(name: str, seeds: int, episodes: int, overrides: dict) -> dict:
    make, task = ENVS[name]
    out = {"env": name, "episodes": 0, "success": 0, "violations": 0, "learn_s": [], "logs": []}
    for seed in range(seeds):
        env = na_envs.wrap(make(), task())
        t = time.perf_counter()
        agent = AbstractionAgent(env, auto_config(env.unwrapped.task, **overrides)).learn(seed=seed)
        out["learn_s"].append(time.perf_counter() - t)
        for i, x0 in enumerate(initial_states(env, episodes, seed)):
            r = run_episode(env, agent, seed=1000 * seed + i, initial_state=x0,
                            success_kind="reach_and_hold")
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
