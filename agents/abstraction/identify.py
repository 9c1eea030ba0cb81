"""A short identification after learning: is the model fine enough, and can the short-horizon
tube-MPC reach the target, or does the task need a long optimised nominal?

Two checks, each a rule on what was learned (the automatic configuration turns them on):

* **Model resolution** (``model.grow_rounds``): the pre-flight diagnosis compares eps with what
  the inputs can change in one step, per state dimension (``control.diagnosis``). Where eps
  exceeds that authority even in the best-actuated dimension (the smallest finite ratio
  eps_j / authority_j is above 1), no input can beat the model's error in any direction, so no
  certified tube exists: the agent learns again with twice the samples and twice the neurons
  (:func:`grown`), up to ``grow_rounds`` times.
* **Route** (``control.tracking="auto"``): the target-tracking tube-MPC is run in closed loop on
  the model itself (x+ = NN(x, u), no disturbance) from the task's initial state for the episode's
  step budget (:func:`model_reaches`). Where it reaches the target, the agent tracks the target.
  Where it does not -- the route is not monotone: a torque-limited swing-up must pump energy, so
  the short horizon sees no progress -- the agent optimises one long nominal
  (``tracking="trajectory"``) with the horizon found, not given: the shortest of budget/8,
  budget/4, budget/2 steps whose optimised trajectory ends in the target (:func:`horizons`), else
  the longest tried.

The choices and what they measured are in ``report["identification"]``.
"""
from __future__ import annotations

import numpy as np

#: growth per round, and the caps
GROWTH, SAMPLES_CAP, NEURONS_CAP = 2, 16000, 128
#: the episode budget where the env declares none
DEFAULT_BUDGET = 1000


def authority_ratio(diagnosis: dict) -> float | None:
    """The smallest finite eps_j / authority_j of a diagnosis (``Diagnosis.to_dict()``), or None
    where no dimension is actuated in one step."""
    ratios = [r for r in diagnosis.get("epsilon_ratio", []) if r is not None and np.isfinite(r)]
    return float(min(ratios)) if ratios else None


def too_coarse(diagnosis: dict) -> bool:
    """Whether eps exceeds the one-step input authority in every actuated dimension."""
    r = authority_ratio(diagnosis)
    return r is not None and r > 1.0


def grown(config):
    """``config`` with GROWTH x the samples and the neurons of each hidden layer (capped) and one
    growth round fewer; None where both are at their caps."""
    samples = min(GROWTH * config.data.samples, SAMPLES_CAP)
    hidden = tuple(min(GROWTH * h, NEURONS_CAP) for h in config.model.hidden)
    if samples == config.data.samples and hidden == tuple(config.model.hidden):
        return None
    return config.replace(samples=samples, hidden=hidden,
                          model={"grow_rounds": config.model.grow_rounds - 1})


def episode_budget(env) -> int:
    """The env's step budget: its spec's max_episode_steps, else DEFAULT_BUDGET."""
    spec = getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None) if spec is not None else None
    return int(steps) if steps else DEFAULT_BUDGET


def model_reaches(agent, budget: int, x0=None, disturbance=None) -> tuple[bool, int]:
    """Run ``agent`` (its controller as configured) in closed loop on its own network from ``x0``
    (default the task's initial state) for up to ``budget`` steps: (reached the target, steps
    run). Leaving the domain ends the run unreached. ``disturbance``: None, or a callable
    ``w(t)`` added to every predicted state, x+ = NN(x, u) + w(t)."""
    task = agent.task
    x = np.asarray(task.initial_state if x0 is None else x0, float)
    low, high = np.asarray(task.state_low, float), np.asarray(task.state_high, float)
    for t in range(budget):
        u, _ = agent.predict(x, episode_start=t == 0)
        x = np.asarray(agent.network.forward(np.concatenate([x, np.asarray(u, float)])), float)
        if disturbance is not None:
            x = x + disturbance(t)
        if not np.all(np.isfinite(x)) or np.any(x < low) or np.any(x > high):
            return False, t + 1
        if task.target.contains(x):
            return True, t + 1
    return False, budget


def horizons(budget: int, mpc_horizon: int) -> list[int]:
    """The trajectory horizons tried, shortest first: budget/8, budget/4, budget/2 (each at least
    twice the MPC's horizon, without repeats)."""
    out = []
    for k in (budget // 8, budget // 4, budget // 2):
        k = max(k, 2 * mpc_horizon)
        if k not in out:
            out.append(k)
    return out
