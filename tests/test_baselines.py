"""RL baselines: tiny trainings on every env, the shared evaluation loop, caching, seeding."""
import json
import os

import gymnasium as gym
import numpy as np
import pytest

from agents import baselines as B
from agents.comparison import comparison_rows
from agents.evaluation import initial_states, run_episode
from agents.suite import BENCHMARKS

# tiny nets / batches so that a few hundred steps take about a second
TINY = {
    "sac": {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 16, "learning_starts": 50,
            "buffer_size": 1000},
    "td3": {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 16, "learning_starts": 50,
            "buffer_size": 1000, "train_freq": 1, "gradient_steps": 1},
    "ppo": {"policy_kwargs": {"net_arch": [16, 16]}, "n_envs": 1, "n_steps": 64,
            "batch_size": 32, "n_epochs": 1},
}


def tiny_config(bench, algo, seed=0, steps=200, curve_every=0, **hp):
    return B.baseline_config(bench, algo, steps, seed, hyperparameters={**TINY[algo], **hp},
                             curve_every=curve_every, curve_states=1)


@pytest.mark.parametrize("bench", sorted(BENCHMARKS))
@pytest.mark.parametrize("algo", B.ALGOS)
def test_trains_and_runs_in_shared_loop(bench, algo):
    cfg = tiny_config(bench, algo)
    agent = B.BaselineAgent.train(bench, algo, cfg, seed=0)
    info = agent.info
    assert agent.samples >= cfg.total_timesteps
    assert agent.offline_seconds > 0
    curve = info["learning_curve"]   # curve_every=0: one point, at the end of training
    assert len(curve) == 1 and curve[0]["samples"] == agent.samples
    assert 0 <= curve[0]["success_rate"] <= 1 and 0 <= curve[0]["violation_rate"] <= 1

    b = BENCHMARKS[bench]
    env = gym.make(b.env_id, **b.env_kwargs)
    task = env.unwrapped.task
    x0 = initial_states(env, 1, seed=0)[0]
    rec = run_episode(env, agent, seed=0, initial_state=x0, success_kind=b.success_kind,
                      max_steps=12)
    assert 1 <= rec.steps <= 12
    assert rec.actions.shape == (rec.steps, task.action_low.size)
    # the policy's [-1, 1] actions map into the physical input box (the leg's is +-0.15 / 0.06)
    assert np.all(rec.actions >= task.action_low - 1e-12)
    assert np.all(rec.actions <= task.action_high + 1e-12)
    row = comparison_rows({algo: [rec]}, {algo: agent.offline_seconds}, {algo: agent.samples})[0]
    assert row["samples"] == agent.samples and row["episodes"] == 1
    env.close()


def test_cached_model_is_reused_and_changed_config_retrains(tmp_path):
    cfg = tiny_config("pendulum", "sac", steps=120, curve_every=60)
    calls = B.TRAINING_CALLS["count"]
    model, info = B.train_baseline("pendulum", "sac", cfg, 0, tmp_path)
    assert B.TRAINING_CALLS["count"] == calls + 1 and not info["cached"]
    zip_path, json_path = B.cache_paths(tmp_path, "pendulum", cfg)
    curve = info["learning_curve"]   # every 60 samples: at 60 and 120
    assert [p["samples"] for p in curve] == [60, 120]
    assert all(0 <= p["success_rate"] <= 1 and 0 <= p["violation_rate"] <= 1 for p in curve)
    assert zip_path.name == f"sac-seed0-{cfg.hash}.zip" and zip_path.exists()
    meta = json.loads(json_path.read_text())
    assert meta["hash"] == cfg.hash and B.BaselineConfig.from_dict(meta["config"]) == cfg
    mtime = os.path.getmtime(zip_path)

    model2, info2 = B.train_baseline("pendulum", "sac", cfg, 0, tmp_path)
    assert B.TRAINING_CALLS["count"] == calls + 1, "a matching cached model must not retrain"
    assert info2["cached"] and os.path.getmtime(zip_path) == mtime
    assert info2["learning_curve"] == info["learning_curve"]
    obs = np.array([0.1, -0.3])
    assert np.allclose(model.predict(obs, deterministic=True)[0],
                       model2.predict(obs, deterministic=True)[0])

    agent = B.BaselineAgent(model, B.TaskScaling(gym.make("na_envs/InvertedPendulum-v0").unwrapped.task), info)
    agent.save(tmp_path / "saved")
    back = B.BaselineAgent.load(tmp_path / "saved")
    assert back.samples == agent.samples and back.offline_seconds == agent.offline_seconds
    assert np.allclose(back.predict(obs)[0], agent.predict(obs)[0])

    changed = tiny_config("pendulum", "sac", steps=120, curve_every=60, learning_rate=5e-4)
    assert changed.hash != cfg.hash
    _, info3 = B.train_baseline("pendulum", "sac", changed, 0, tmp_path)
    assert B.TRAINING_CALLS["count"] == calls + 2 and not info3["cached"]
    assert B.cache_paths(tmp_path, "pendulum", changed)[0].exists()


def test_cache_hit_with_tuple_env_kwargs(tmp_path):
    """The vehicle's env kwargs hold tuples, which the JSON sidecar stores as lists: still a hit."""
    cfg = tiny_config("vehicle", "ppo", steps=64, curve_every=64)
    assert isinstance(cfg.env_kwargs["initial_box"], tuple)
    calls = B.TRAINING_CALLS["count"]
    B.train_baseline("vehicle", "ppo", cfg, 0, tmp_path)
    _, info = B.train_baseline("vehicle", "ppo", cfg, 0, tmp_path)
    assert info["cached"] and B.TRAINING_CALLS["count"] == calls + 1


def test_same_seed_same_policy_and_other_seed_differs():
    obs = np.array([0.3, 0.5])
    acts = []
    for seed in (3, 3, 4):
        cfg = B.baseline_config("pendulum", "ppo", 64, seed, hyperparameters=TINY["ppo"],
                                curve_every=0, curve_states=1)
        model, _ = B.train_baseline("pendulum", "ppo", cfg, seed)
        acts.append(model.predict(obs, deterministic=True)[0])
    assert np.array_equal(acts[0], acts[1])
    assert not np.array_equal(acts[0], acts[2])


def test_config_hash_is_stable_and_sensitive():
    a = B.BaselineConfig("sac", 100, {"learning_rate": 1e-3, "batch_size": 8}, 0)
    b = B.BaselineConfig("sac", 100, {"batch_size": 8, "learning_rate": 1e-3}, 0)
    assert a.hash == b.hash and len(a.hash) == 12
    assert B.BaselineConfig.from_dict(json.loads(a.to_json())).hash == a.hash
    for other in (B.BaselineConfig("sac", 101, a.hyperparameters, 0),
                  B.BaselineConfig("sac", 100, {"learning_rate": 1e-3, "batch_size": 9}, 0),
                  B.BaselineConfig("sac", 100, a.hyperparameters, 1),
                  B.BaselineConfig("td3", 100, a.hyperparameters, 0)):
        assert other.hash != a.hash


def test_budgets_and_zoo_adaptation():
    assert set(B.BUDGETS) == {"quick", "default", "full"}
    for preset in B.BUDGETS:
        for algo in B.ALGOS:
            cfg = B.baseline_config("pendulum", algo, preset)
            assert cfg.total_timesteps == B.BUDGETS[preset]["total_timesteps"][algo]
            hp = cfg.hyperparameters
            if algo == "td3":
                assert hp["learning_starts"] <= max(1, cfg.total_timesteps // 5)
                assert hp["gamma"] == B.ZOO_HYPERPARAMETERS["td3"]["gamma"]
            if algo == "ppo":
                assert hp["n_steps"] * hp["n_envs"] * 8 <= max(cfg.total_timesteps, 8 * 16 * hp["n_envs"])
                assert hp["batch_size"] <= hp["n_steps"] * hp["n_envs"]
    assert B.BUDGETS["quick"]["total_timesteps"]["sac"] < B.BUDGETS["default"]["total_timesteps"]["sac"] \
        < B.BUDGETS["full"]["total_timesteps"]["sac"]
    # the benchmark's env kwargs are used unchanged (same control period as every other agent)
    for name, bench in BENCHMARKS.items():
        cfg = B.baseline_config(name, "sac", "quick")
        assert cfg.env_id == bench.env_id and cfg.env_kwargs == bench.env_kwargs
    assert B.baseline_config("na_envs/Leg-v0", "sac", "quick").env_id == BENCHMARKS["leg"].env_id


def test_task_scaling_maps_the_boxes():
    env = gym.make(BENCHMARKS["leg"].env_id)
    task = env.unwrapped.task
    s = B.TaskScaling(task)
    assert np.allclose(s.to_env_action(-np.ones(2)), task.action_low)
    assert np.allclose(s.to_env_action(np.ones(2)), task.action_high)
    assert np.allclose(s.to_env_action(5 * np.ones(2)), task.action_high)   # clipped
    assert np.allclose(s.to_policy_obs(task.state_low), -1)
    assert np.allclose(s.to_policy_obs((task.state_low + task.state_high) / 2), 0)
    env.close()


@pytest.mark.parametrize("bad", [
    lambda: B.baseline_config("pendulum", "ddpg", "quick"),
    lambda: B.baseline_config("pendulum", "sac", "huge"),
    lambda: B.baseline_config("pendulum", "sac", 0),
    lambda: B.baseline_config("nowhere", "sac", "quick"),
    lambda: B.BaselineConfig("sac", 10, {}, 0, curve_states=0),
    lambda: B.train_baseline("pendulum", "td3", B.baseline_config("pendulum", "sac", 10), 0),
    lambda: B.train_baseline("vehicle", "sac", B.baseline_config("pendulum", "sac", 10), 0),
])
def test_bad_input_raises_value_error(bad):
    with pytest.raises(ValueError):
        bad()


def test_training_leaves_no_logger_folder_in_the_temp_dir(tmp_path, monkeypatch):
    """SB3's default logger makes an empty SB3-<date> folder in the temp dir per training run."""
    import tempfile
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    B.train_baseline("pendulum", "ppo", tiny_config("pendulum", "ppo", steps=64, curve_every=64), 0)
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3")] == []
