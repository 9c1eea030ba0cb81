"""End to end on a foreign env: Gymnasium's MuJoCo ``InvertedPendulum-v5`` through ``na_envs.wrap``.

Task (state [cart x, pole angle, cart speed, pole speed], input the cart force command in
[-3, 3], dt 0.04 s = the env's two 20 ms MuJoCo steps):
  domain   x in [-1, 1] (the rail), angle in [-0.2, 0.2] rad (the env ends the episode beyond),
           x_dot in [-3, 3] m/s, angle_dot in [-5, 5] rad/s (what random inputs reach before the
           pole falls);
  target   |x| <= 0.5, |angle| <= 0.05 rad, |x_dot| <= 1, |angle_dot| <= 0.5: balanced near the
           centre, held to the end (success "reach_and_hold");
  initial  angle 0.1 rad at rest at x = 0, then starts uniform in |x|, |angle|, |x_dot|,
           |angle_dot| <= 0.1.
Agent: ``--config auto`` (the default) the automatic configuration of the task
(``agents.abstraction.auto``: 2000 samples, 40 neurons); ``--config pendulum``
``preset("pendulum", "default")`` with the 4-state weights (q_weights and gain_q left to their
defaults: ones over the ranges) and ``--samples`` (default 3000). Uniform reset-to-state
transitions (``--explore``: learnt on a wrap without set_state, so from exploration of the env's
own resets; the episodes start from the same set states either way).

    python benchmarks/wrapped_inverted_pendulum.py --seed 0 --episodes 5 --steps 100
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np

import na_envs
from na_envs.foreign import TASKS
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.auto import auto_config
from agents.abstraction.config import preset
from agents.evaluation import initial_states, run_episode
from agents.results import _step_rates

TASK = TASKS["WrappedInvertedPendulum"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", choices=("auto", "pendulum"), default="auto")
    ap.add_argument("--samples", type=int, default=None,
                    help="uniform samples (default: auto's choice; 3000 with --config pendulum)")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--explore", action="store_true", help="explore from the env's resets")
    ap.add_argument("--agent-config", type=json.loads, default={},
                    help="overrides of the configuration (a JSON object, AgentConfig.replace)")
    args = ap.parse_args()

    def make(**kwargs):
        return na_envs.wrap(gymnasium.make("InvertedPendulum-v5", max_episode_steps=args.steps),
                            TASK, **kwargs)

    env = make()            # episodes start from set states, the same for both kinds of data
    if args.config == "auto":
        cfg = auto_config(env.unwrapped.task,
                          **({} if args.samples is None else {"samples": args.samples}))
    else:
        cfg = preset("pendulum", "default", samples=args.samples or 3000, q_weights=(), gain_q=())
    cfg = cfg.replace(**args.agent_config)
    t = time.perf_counter()
    agent = AbstractionAgent(make(set_state=False) if args.explore else env, cfg).learn(seed=args.seed)
    learn_s = time.perf_counter() - t
    records = [run_episode(env, agent, seed=args.seed + i, initial_state=x0,
                           success_kind="reach_and_hold")
               for i, x0 in enumerate(initial_states(env, args.episodes, args.seed))]
    rates = _step_rates([r.agent_log for r in records])
    out = {
        "config": args.config, "data": agent.report["data"]["source"], "samples": agent.samples, "learn_s": round(learn_s, 1),
        "epsilon": np.round(agent.epsilon, 4).tolist(),
        "sparse_fraction": agent.report["data"]["coverage"]["grid"]["sparse_fraction"],
        "certifiable": agent.report["diagnosis"]["certifiable"],
        "not_certifiable_because": agent.report["diagnosis"]["reasons"],
        "success": f"{sum(r.success for r in records)}/{len(records)}",
        "episodes_with_violation": sum(r.violation for r in records),
        "reached": sum(r.reached for r in records),
        "steps": [r.steps for r in records],
        "final_state": [np.round(r.states[-1], 3).tolist() for r in records],
        **{k: rates[k] for k in ("model_validity_rate", "tube_containment_rate",
                                 "certified_step_rate", "best_effort_rate", "saturation_rate",
                                 "control_step_ms_median")},
        "episodes": [r.summary() for r in records],
    }
    print(json.dumps({k: v for k, v in out.items() if k != "episodes"}, indent=1))
    print(json.dumps([{k: e[k] for k in ("initial_state", "success", "violation_kinds", "steps",
                                         "time_to_target_s")} for e in out["episodes"]], indent=0))


if __name__ == "__main__":
    main()
