"""The automatic configuration: an ``AgentConfig`` chosen from the task alone, for a system that
has no tuned preset (``preset(benchmark, "auto")``, ``auto_config(env.unwrapped.task)``).

Every choice is a rule on what the task declares -- its dimensions, the target box against the
domain, the obstacles -- and ``auto_choices(task)`` returns each one with its rule in words. The
rules:

* **Data and model.** Uniform samples of D = X x U (an env whose state cannot be set explores
  instead, ``DataConfig.source``): 400 per dimension of D, between 1000 and 8000. One hidden
  layer of 8 neurons per dimension of D, between 16 and 64, predicting the increment x+ - x
  (``target="delta"``), the default training (full batch, 3000 epochs, cosine decay).
* **Weights.** The stage cost measures the distance to the target in units of the target box's
  width per coordinate: Q_jj = 1 / width_j^2 (``q_weights`` = (range_j / width_j)^2, scaled to a
  largest weight of 1 and at least 0.01), so a coordinate the target leaves free (a heading)
  weighs least, a narrow one most. R and the minimax game's weights are the MPC's, as in
  ``ControlConfig``.
* **Tracking** (``tracking="auto"``, ``agents.abstraction.identify``). With obstacles: the exact
  planner (A* over the input slice with the geodesic heuristic) and the pursuit point along its
  free regions where, run on the model, that reaches the target within the episode's steps.
  Without obstacles: no cell path; the tube-MPC tracks the target where it reaches it on the
  model. Else, either way, one long optimised nominal with its horizon found (energy pumping; a
  car that must back into a spot), from ``TRAJECTORY_SAMPLES`` sampled piecewise-constant starts
  where there are obstacles (the wide arc into a parking spot is no local improvement of the
  direct approach), re-solved every step with the one-step tube and replaced by a new one when
  it runs out outside the target (``trajectory.tube="one_step"``, ``trajectory.restart``).
* **Identification.** Where eps exceeds the one-step input authority in every actuated
  dimension, the model is learned again with twice the samples and neurons, up to twice
  (``model.grow_rounds``).
* **Tube scheme.** Re-solved from the measured state at every step (``reinit="always"``) over 20
  steps, the domain walls and obstacle faces tightened by the one-step error bound W at every
  step of the horizon (``tighten="safety"``, ``tube="one_step"``), obstacle faces guarding every
  QP. What it certifies is the applied step: the next real state lies within W of the nominal's
  first prediction, inside the tightened domain (README, "What is and is not guaranteed"); the
  plan beyond it is not certified. With the neuron facets untightened a stage-wise tube would not
  be sound beyond that step either (the real pair may leave the nominal's cells), and it empties
  the domain over the horizon where W is large against the input authority (Gymnasium's
  ``InvertedPendulum-v5``: 0/5 held with it, 5/5 with the one-step margin). The terminal cost
  is the target cell's infinite-horizon LQR cost-to-go (``terminal_cost="lqr"``; 10 x Q where the
  cell's (A, B) has none, a car at rest): 20 steps are 0.2 s on a 100 Hz cart-pole, too short to
  see the cart drift while the pole is held, unless the terminal cost prices it (dm_control
  ``cartpole`` ``balance``: 0/2 held with 10 x Q, 2/2 with the LQR cost-to-go).

What the rules cannot see, and a tuned preset adds: the sound multi-step tube (the vehicle's
``tighten="tube"``), and a long nominal where the plan's pursuit reaches the target on the model
but not on the real system.
"""
from __future__ import annotations

import numpy as np

from .config import AgentConfig

#: samples per dimension of D = X x U, and their bounds
SAMPLES_PER_DIM, SAMPLES_MIN, SAMPLES_MAX = 400, 1000, 8000
#: hidden neurons per dimension of D, and their bounds
NEURONS_PER_DIM, NEURONS_MIN, NEURONS_MAX = 8, 16, 64
#: the least Q weight (relative to the largest)
MIN_WEIGHT = 0.01
#: identification rounds that grow the model (agents.abstraction.identify)
GROW_ROUNDS = 2
#: sampled starts of a long nominal among obstacles (the tuned parking preset's)
TRAJECTORY_SAMPLES = 500


def auto_choices(task) -> dict:
    """{choice: {"value": ..., "rule": words}} for ``task`` (module docstring)."""
    n, m = int(task.n_state), int(task.n_action)
    d = n + m
    samples = int(np.clip(SAMPLES_PER_DIM * d, SAMPLES_MIN, SAMPLES_MAX))
    width = int(np.clip(NEURONS_PER_DIM * d, NEURONS_MIN, NEURONS_MAX))
    span = np.asarray(task.state_high, float) - np.asarray(task.state_low, float)
    target = task.target
    if hasattr(target, "low") and hasattr(target, "high"):
        lo = np.maximum(np.asarray(target.low, float), task.state_low)
        hi = np.minimum(np.asarray(target.high, float), task.state_high)
        ratio = (span / np.maximum(hi - lo, 1e-12 * span)) ** 2
        q = tuple(float(w) for w in np.maximum(ratio / ratio.max(), MIN_WEIGHT))
    else:                           # a polytope target: every coordinate alike
        q = (1.0,) * n
    obstacles = len(task.obstacles) > 0
    return {
        "samples": {"value": samples, "rule": f"{SAMPLES_PER_DIM} per dimension of D ({d}), "
                                              f"within [{SAMPLES_MIN}, {SAMPLES_MAX}]"},
        "hidden": {"value": (width,), "rule": f"one layer of {NEURONS_PER_DIM} neurons per dimension "
                                              f"of D, within [{NEURONS_MIN}, {NEURONS_MAX}]"},
        "target": {"value": "delta", "rule": "the increment x+ - x"},
        "q_weights": {"value": q, "rule": f"(range / target width)^2 per coordinate, the largest "
                                          f"1, at least {MIN_WEIGHT}"},
        "tracking": {"value": "auto",
                     "rule": f"{len(task.obstacles)} obstacle(s): " + (
                         "the pursuit point along the exact plan" if obstacles
                         else "no cell path; the tube-MPC tracks the target") + (
                         " where it reaches the target on the model, else one long optimised "
                         "nominal, its horizon found (agents.abstraction.identify)") + (
                         f", from {TRAJECTORY_SAMPLES} sampled starts, re-solved every step with "
                         "the one-step tube, a new one where it runs out outside the target"
                         if obstacles else "")},
        "grow_rounds": {"value": GROW_ROUNDS,
                        "rule": f"up to {GROW_ROUNDS} times twice the samples and neurons while "
                                "eps exceeds the one-step input authority in every actuated "
                                "dimension (agents.abstraction.identify)"},
        "planner": {"value": "exact" if obstacles else "none",
                    "rule": "A* over the input slice, geodesic heuristic" if obstacles
                    else "no obstacles: no cell path"},
        "scheme": {"value": "reinit=always, tighten=safety, tube=one_step, horizon 20, "
                            "terminal_cost=lqr",
                   "rule": "re-solved from the measured state every step, domain walls and "
                           "obstacle faces tightened by the one-step bound; the target cell's "
                           "LQR cost-to-go as the terminal cost"},
    }


def auto_config(task, **overrides) -> AgentConfig:
    """The automatic ``AgentConfig`` of ``task`` (module docstring), with ``overrides`` (flat
    names or sections, :meth:`AgentConfig.replace`)."""
    c = auto_choices(task)
    config = AgentConfig().replace(
        samples=c["samples"]["value"], hidden=c["hidden"]["value"], target=c["target"]["value"],
        q_weights=c["q_weights"]["value"], tracking=c["tracking"]["value"],
        planner=c["planner"]["value"], horizon=20, reinit="always", tighten="safety",
        tube="one_step", terminal_cost="lqr", guard_obstacles=True,
        model={"grow_rounds": c["grow_rounds"]["value"]})
    if c["planner"]["value"] == "exact":
        config = config.replace(planning={"slice": "input", "heuristic": "geodesic"},
                                trajectory={"samples": TRAJECTORY_SAMPLES, "tube": "one_step",
                                            "restart": True})
    return config.replace(**overrides)


__all__ = ["auto_choices", "auto_config"]
