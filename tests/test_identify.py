"""The identification after learning (agents/abstraction/identify.py): the model grown while eps
exceeds the input authority, and tracking="auto" choosing target tracking or a long nominal."""

from types import SimpleNamespace

import gymnasium
import numpy as np
import pytest

import na_envs  # noqa: F401  (registers the environments)
from agents.abstraction import identify
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.config import AgentConfig, preset
from na_envs.task import Box


def test_authority_ratio_takes_the_best_actuated_dimension():
    assert identify.authority_ratio({"epsilon_ratio": [3.9, 1.7]}) == pytest.approx(1.7)
    assert identify.too_coarse({"epsilon_ratio": [None, 1.2]})          # None: unactuated
    assert not identify.too_coarse({"epsilon_ratio": [5.0, 0.4]})
    assert identify.authority_ratio({"epsilon_ratio": [None, None]}) is None
    assert not identify.too_coarse({"epsilon_ratio": []})


def test_grown_doubles_samples_and_neurons_up_to_the_caps():
    cfg = AgentConfig().replace(samples=1200, hidden=(24,), model={"grow_rounds": 2})
    g = identify.grown(cfg)
    assert (g.data.samples, g.model.hidden, g.model.grow_rounds) == (2400, (48,), 1)
    top = cfg.replace(samples=identify.SAMPLES_CAP, hidden=(identify.NEURONS_CAP,))
    assert identify.grown(top) is None
    half = identify.grown(cfg.replace(samples=identify.SAMPLES_CAP - 1, hidden=(100,)))
    assert (half.data.samples, half.model.hidden) == (identify.SAMPLES_CAP, (identify.NEURONS_CAP,))


def test_horizons_are_fractions_of_the_budget_and_longer_than_the_mpc():
    assert identify.horizons(1000, 20) == [125, 250, 500]
    assert identify.horizons(100, 20) == [40, 50]


def _integrator(u):
    """An agent on the scalar integrator x+ = x + u on [-1, 1], target [0.8, 0.9], that applies
    the constant input u."""
    task = SimpleNamespace(initial_state=[0.0], state_low=[-1.0], state_high=[1.0],
                           target=Box([0.8], [0.9]))
    return SimpleNamespace(task=task, predict=lambda x, episode_start: (np.array([u]), None),
                           network=SimpleNamespace(forward=lambda z: z[:1] + z[1:]))


def test_model_reaches_runs_the_controller_on_the_network():
    """A controller that pushes right reaches the target, one that pushes left leaves the
    domain."""
    assert identify.model_reaches(_integrator(0.125), 50) == (True, 7)
    assert identify.model_reaches(_integrator(-0.3), 50) == (False, 4)
    assert identify.model_reaches(_integrator(0.0), 20) == (False, 20)


def test_model_reaches_adds_the_disturbance_to_every_prediction():
    """u = 0 stays at 0; a disturbance of 0.125 a step carries the state into the target."""
    push = lambda t: np.array([0.125])                                    # noqa: E731
    assert identify.model_reaches(_integrator(0.0), 50, disturbance=push) == (True, 7)


def _quick(config):
    return config.replace(train_options={"epochs": 300}, model={"grow_rounds": 0})


def test_auto_tracking_keeps_the_target_where_the_mpc_reaches_it_on_the_model():
    env = gymnasium.make("na_envs/InvertedPendulum-v0")
    cfg = _quick(preset("pendulum", "quick")).replace(tracking="auto", planner="none")
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    rec = agent.report["identification"]
    assert rec["first_tracking_on_model"]["reached"] and rec["tracking"] == "target"
    assert agent.config.control.tracking == "target" and agent.trajectory is None


@pytest.mark.parametrize("reached", [True, False])
def test_auto_tracking_with_a_plan_pursues_it_where_it_reaches_on_the_model(monkeypatch, reached):
    """With obstacles (a planner) the first choice of tracking="auto" is the plan's pursuit
    ("waypoints"): kept where it reaches the target on the model, else a long nominal is tried
    (from the configured sampled starts) and, where one is optimised, tracked."""
    env = gymnasium.make("na_envs/Vehicle-v0")
    cfg = preset("vehicle", "auto").replace(samples=800, hidden=(16,), train_options={"epochs": 200},
                                            model={"grow_rounds": 0}, trajectory={"samples": 20})
    assert cfg.control.tracking == "auto" and cfg.planning.planner == "exact"
    monkeypatch.setattr(identify, "model_reaches",
                        lambda agent, budget, *a, **k: (reached, 10 if reached else budget))
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    rec = agent.report["identification"]
    assert rec["first_tracking_on_model"]["tracking"] == "waypoints"
    if reached:
        assert rec["tracking"] == "waypoints" and agent.config.control.tracking == "waypoints"
        assert agent.trajectory is None and "trajectory_horizons" not in rec
    else:
        assert rec["trajectory_horizons"]
        if agent.trajectory is not None:
            assert agent.config.control.tracking == "trajectory"
            assert rec["tracking"] == f"trajectory ({agent.config.trajectory.horizon} steps)"
        else:
            assert rec["tracking"] == "waypoints (no long nominal found)"


def test_auto_tracking_takes_a_long_nominal_where_the_mpc_cannot_pump_energy():
    """The torque-limited swing-up: the 20-step MPC never leaves the bottom on the model, so a
    long nominal is optimised at each horizon of the episode budget (here 400 steps: 50, 100,
    200) until one ends in the target, else the one ending nearest is kept."""
    env = gymnasium.make("na_envs/Swingup-v0", max_episode_steps=400)
    cfg = preset("swingup", "auto").replace(samples=2400, hidden=(48,), train_options={"epochs": 1000},
                                             model={"grow_rounds": 0})
    assert cfg.control.tracking == "auto"
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    rec = agent.report["identification"]
    assert not rec["first_tracking_on_model"]["reached"]
    tried = rec["trajectory_horizons"]
    assert [t["horizon"] for t in tried] == [50, 100, 200][:len(tried)]
    chosen = agent.config.trajectory.horizon
    assert agent.config.control.tracking == "trajectory" and rec["tracking"] == f"trajectory ({chosen} steps)"
    assert agent.trajectory is not None and agent.trajectory.horizon == chosen
    assert np.isfinite(min(t["end_distance"] for t in tried))
    if not any(t["ends_in_target"] for t in tried):
        assert chosen == min(tried, key=lambda t: t["end_distance"])["horizon"]
    else:
        assert tried[-1]["ends_in_target"] and chosen == tried[-1]["horizon"]


def test_auto_tracking_goes_back_to_the_target_where_no_long_nominal_is_optimised():
    """A coarse swing-up model (300 epochs): every long nominal is infeasible, so the agent
    tracks the target again instead of keeping a failed trajectory."""
    env = gymnasium.make("na_envs/Swingup-v0", max_episode_steps=400)
    with pytest.warns(RuntimeWarning, match="no route to the target: on the model, the target-"
                                            r"tracking MPC did not reach it in 400 steps"):
        agent = AbstractionAgent(env, _quick(preset("swingup", "auto"))).learn(seed=0)
    rec = agent.report["identification"]
    assert not rec["first_tracking_on_model"]["reached"]
    assert rec["trajectory_horizons"] and all(
        t["status"] == "infeasible" and not np.isfinite(t["end_distance"]) for t in rec["trajectory_horizons"])
    assert rec["tracking"] == "target (no long nominal found)"
    assert agent.config.control.tracking == "target" and agent.trajectory is None and agent._tracker is None


def test_a_coarse_model_is_learned_again_larger():
    """A model of 300 samples and 8 neurons for the swing-up: its eps exceeds what the torque
    changes in a step, so it is learned again with 600 samples and 16 neurons."""
    env = gymnasium.make("na_envs/Swingup-v0", max_episode_steps=200)
    cfg = preset("swingup", "auto").replace(samples=300, hidden=(8,), tracking="target",
                                             train_options={"epochs": 300}, model={"grow_rounds": 1})
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    models = agent.report["identification"]["models"]
    assert models[0]["too_coarse"] and models[0]["authority_ratio"] > 1
    assert [(m["samples"], m["hidden"]) for m in models] == [(300, [8]), (600, [16])]
    assert agent.samples == 600 and agent.network.n_neurons == 16
