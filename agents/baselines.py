"""Model-free RL baselines (stable-baselines3 SAC, TD3, PPO) on the na_envs benchmarks.

Every baseline runs on the benchmark's environment exactly as ``agents.suite.BENCHMARKS`` makes it
(same kwargs, hence the same control period as the abstraction agent: 10 ms for the pendulum and
the leg, 50 ms for the vehicle) and is evaluated by the shared loop ``agents.evaluation``.

Task scaling (documented deviation from a raw SB3 run): the policy sees the observation mapped
affinely from the task's state domain X = [state_low, state_high] to [-1, 1] and acts in [-1, 1],
mapped back to the input box U. The leg's torques (|u| <= 0.15 / 0.06 N m) and its centimetre
target would otherwise be far below PPO's initial action noise (std 1) and the nets' input scale.
The map uses only the task's declared domain, the same data the abstraction agent gets.
:class:`BaselineAgent` applies it, so its ``predict`` takes and returns physical values.

Hyperparameters (rl-baselines3-zoo, https://github.com/DLR-RM/rl-baselines3-zoo). No zoo entry
exists for our tasks; the closest is **Pendulum-v1** (low-dimensional state, one bounded torque,
dense distance-like reward), used for all three benchmarks:

* ``hyperparams/sac.yml``, ``Pendulum-v1``: ``learning_rate: 1e-3`` (all else SB3 defaults:
  net [256, 256], batch 256, buffer 1e6, learning_starts 100, train_freq 1, gradient_steps 1,
  gamma 0.99, tau 0.005, ent_coef "auto"); ``n_timesteps: 20000``.
* ``hyperparams/td3.yml``, ``Pendulum-v1`` (``Pendulum-v0`` in older revisions): ``gamma: 0.98``,
  ``buffer_size: 200000``, ``learning_starts: 10000``, ``noise_type: normal``, ``noise_std: 0.1``,
  ``gradient_steps: -1``, ``train_freq: [1, "episode"]``, ``learning_rate: 1e-3``,
  ``net_arch: [400, 300]``; ``n_timesteps: 20000``.
* ``hyperparams/ppo.yml``, ``Pendulum-v1`` (tuned): ``n_envs: 4``, ``n_steps: 1024``,
  ``gae_lambda: 0.95``, ``gamma: 0.9``, ``n_epochs: 10``, ``ent_coef: 0.0``,
  ``learning_rate: 1e-3``, ``clip_range: 0.2``, ``use_sde: True``, ``sde_sample_freq: 4``;
  ``n_timesteps: 1e5``.

Budget-dependent changes (our documented choices, see :data:`BUDGETS`): the quick and default
budgets are far below the zoo's ``n_timesteps``, so TD3's ``learning_starts`` is capped at 20 %
of the budget (the zoo's 10000 random steps are half of its 20000) and PPO's rollout
(``n_envs * n_steps``) is shrunk so that at least ~8 policy updates happen. The default budget also
uses smaller nets ([64, 64]) for SAC and TD3 so that a useful number of updates fits into the
time the default run has (measured steps/s in :data:`MEASURED_STEPS_PER_S`).

Caching: ``cache_dir/<benchmark>/<algo>-seed<k>-<hash>.zip`` (SB3's own zip: torch state dicts
and JSON-able data, not a pickle of our objects) with ``<same>.json`` beside it (the config, its
hash, library versions and the training info). A model is reused when its config hash matches;
any change to the config (algorithm, budget, hyperparameters, seed, env, curve settings) gives a
new hash and trains a new model.
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import na_envs  # noqa: F401  (registers the na_envs/* ids)

from .evaluation import initial_states, run_episode
from .suite import BENCHMARKS, Benchmark

ALGOS = ("sac", "td3", "ppo")

#: rl-baselines3-zoo Pendulum-v1 entries (see the module docstring for the files and keys).
ZOO_HYPERPARAMETERS = {
    "sac": {"learning_rate": 1e-3},
    "td3": {"gamma": 0.98, "buffer_size": 200_000, "learning_starts": 10_000,
            "noise_type": "normal", "noise_std": 0.1, "gradient_steps": -1,
            "train_freq": [1, "episode"], "learning_rate": 1e-3,
            "policy_kwargs": {"net_arch": [400, 300]}},
    "ppo": {"n_envs": 4, "n_steps": 1024, "gae_lambda": 0.95, "gamma": 0.9, "n_epochs": 10,
            "ent_coef": 0.0, "learning_rate": 1e-3, "clip_range": 0.2, "use_sde": True,
            "sde_sample_freq": 4},
}

#: Training environment steps per second, 1 torch thread, nets [64, 64] (SAC/TD3) and PPO with
#: 4 envs x 256 steps, measured on the shared 2-core development machine at load 5-6 (other
#: sessions running): "wall" is what we saw, "cpu" is steps per CPU-second of this process, i.e.
#: the rate on an otherwise idle core. The budgets below are sized on the cpu rates.
MEASURED_STEPS_PER_S = {
    "pendulum": {"sac": {"wall": 58.7}, "td3": {"wall": 64.2}, "ppo": {"wall": 262.8}},
    "vehicle": {"sac": {"wall": 41.0, "cpu": 92.6}, "td3": {"wall": 60.6, "cpu": 203.8},
                "ppo": {"wall": 151.9, "cpu": 950.1}},
    "leg": {"sac": {"wall": 12.6, "cpu": 98.3}, "td3": {"wall": 23.6, "cpu": 168.9},
            "ppo": {"wall": 166.5, "cpu": 937.3}},
}

#: Per-preset training budgets: total environment steps per algorithm, the learning-curve
#: settings and hyperparameter overrides on top of the zoo entries.
BUDGETS = {
    # smoke test: a few thousand steps, seconds per run
    "quick": {
        "total_timesteps": {"sac": 2000, "td3": 2000, "ppo": 4096},
        "curve_every": 500, "curve_states": 2,
        "overrides": {"sac": {"policy_kwargs": {"net_arch": [64, 64]}},
                      "td3": {"policy_kwargs": {"net_arch": [64, 64]}},
                      "ppo": {"n_envs": 2, "n_steps": 256}},
    },
    # ~1 minute of CPU per (benchmark, algorithm) at the measured rates (SAC ~95, TD3 ~180,
    # PPO ~940 steps/s): 9 runs ~10 CPU-minutes, leaving margin for load and evaluation within
    # the default run's 30 minutes (abstraction agent ~10 of them)
    "default": {
        "total_timesteps": {"sac": 8000, "td3": 10_000, "ppo": 50_000},
        "curve_every": 2000, "curve_states": 2,
        "overrides": {"sac": {"policy_kwargs": {"net_arch": [64, 64]}},
                      "td3": {"policy_kwargs": {"net_arch": [64, 64]}},
                      "ppo": {"n_envs": 4, "n_steps": 1024}},
    },
    # the zoo's nets ([256, 256] SAC: ~22 steps/s wall at load 5, ~3-4x that on an idle core;
    # TD3 [400, 300] ~17 steps/s wall) and 5x the zoo's Pendulum-v1 steps for SAC/TD3, 10x for
    # PPO. Estimated wall time on the idle 2-core machine: SAC ~25-30 min, TD3 ~25-30 min,
    # PPO ~20 min per (benchmark, seed), i.e. ~4 h for 3 benchmarks x 3 algorithms x 1 seed.
    "full": {
        "total_timesteps": {"sac": 100_000, "td3": 100_000, "ppo": 1_000_000},
        "curve_every": 10_000, "curve_states": 4,
        "overrides": {"sac": {}, "td3": {}, "ppo": {}},
    },
}


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class BaselineConfig:
    """Everything that determines a trained baseline; its JSON hash names the cached model."""

    algo: str
    total_timesteps: int
    hyperparameters: dict = field(default_factory=dict)
    seed: int = 0
    env_id: str = "na_envs/InvertedPendulum-v0"
    env_kwargs: dict = field(default_factory=dict)
    curve_every: int = 0            # learning-curve evaluation every this many samples (0: end only)
    curve_states: int = 2           # initial states per learning-curve evaluation

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose from {list(ALGOS)}")
        if int(self.total_timesteps) < 1:
            raise ValueError(f"total_timesteps must be >= 1, got {self.total_timesteps!r}")
        if int(self.curve_every) < 0 or int(self.curve_states) < 1:
            raise ValueError(f"bad learning-curve settings: curve_every={self.curve_every!r}, "
                             f"curve_states={self.curve_states!r}")
        _canonical(self.to_dict())  # raises TypeError early if not JSON-able

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return _canonical(self.to_dict())

    @property
    def hash(self) -> str:
        """First 12 hex digits of the SHA-256 of the canonical JSON (sorted keys)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:12]

    @classmethod
    def from_dict(cls, d: dict) -> "BaselineConfig":
        return cls(**d)


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def resolve_benchmark(benchmark_name_or_env_id: str) -> Benchmark:
    """The suite's benchmark by name or env id; another env id gets no kwargs and "reach"."""
    if benchmark_name_or_env_id in BENCHMARKS:
        return BENCHMARKS[benchmark_name_or_env_id]
    for b in BENCHMARKS.values():
        if b.env_id == benchmark_name_or_env_id:
            return b
    if isinstance(benchmark_name_or_env_id, str) and "/" in benchmark_name_or_env_id:
        name = benchmark_name_or_env_id.replace("/", "_").replace(":", "_")
        return Benchmark(name, benchmark_name_or_env_id, {}, "reach")
    raise ValueError(f"unknown benchmark or env id {benchmark_name_or_env_id!r}; "
                     f"choose from {sorted(BENCHMARKS)} or a registered env id")


def baseline_config(benchmark_name_or_env_id: str, algo: str, budget="default", seed: int = 0,
                    hyperparameters: dict | None = None, **fields) -> BaselineConfig:
    """The config of one baseline: zoo hyperparameters, then the budget's, then ``hyperparameters``.

    ``budget``: a preset name of :data:`BUDGETS` or a number of environment steps (then the
    default preset's other settings). ``fields`` override other config fields (``curve_every``...).
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")
    bench = resolve_benchmark(benchmark_name_or_env_id)
    if isinstance(budget, str):
        if budget not in BUDGETS:
            raise ValueError(f"unknown budget preset {budget!r}; choose from {sorted(BUDGETS)}")
        preset, steps = BUDGETS[budget], BUDGETS[budget]["total_timesteps"][algo]
    elif isinstance(budget, (int, np.integer)) and not isinstance(budget, bool) and budget >= 1:
        preset, steps = BUDGETS["default"], int(budget)
    else:
        raise ValueError(f"budget must be a preset name or a positive int, got {budget!r}")
    hp = _merge(ZOO_HYPERPARAMETERS[algo], preset["overrides"][algo])
    hp = _adapt_to_budget(algo, hp, steps)
    hp = _merge(hp, hyperparameters or {})
    kw = {"curve_every": preset["curve_every"], "curve_states": preset["curve_states"]}
    kw.update(fields)
    return BaselineConfig(algo=algo, total_timesteps=steps, hyperparameters=hp, seed=int(seed),
                          env_id=bench.env_id, env_kwargs=dict(bench.env_kwargs), **kw)


def _adapt_to_budget(algo: str, hp: dict, steps: int) -> dict:
    """Scale the zoo's warm-up and rollout lengths to a small budget (module docstring)."""
    hp = dict(hp)
    if "learning_starts" in hp:
        hp["learning_starts"] = int(min(hp["learning_starts"], max(1, steps // 5)))
    if algo == "ppo":
        n_envs = int(hp.get("n_envs", 1))
        while hp.get("n_steps", 2048) * n_envs * 8 > steps and hp.get("n_steps", 2048) > 16:
            hp["n_steps"] = int(hp.get("n_steps", 2048)) // 2
        batch = int(hp.get("batch_size", 64))
        hp["batch_size"] = int(min(batch, hp["n_steps"] * n_envs))
    return hp


# ------------------------------------------------------------------ task scaling and the agent

class TaskScaling:
    """Affine maps between physical values and the policy's [-1, 1] coordinates (module doc)."""

    def __init__(self, task):
        self.obs_low = np.asarray(task.state_low, float)
        self.obs_high = np.asarray(task.state_high, float)
        self.act_low = np.asarray(task.action_low, float)
        self.act_high = np.asarray(task.action_high, float)

    def to_policy_obs(self, obs):
        obs = np.asarray(obs, float)
        return 2.0 * (obs - self.obs_low) / (self.obs_high - self.obs_low) - 1.0

    def to_env_action(self, a):
        a = np.clip(np.asarray(a, float), -1.0, 1.0)
        return self.act_low + (a + 1.0) * 0.5 * (self.act_high - self.act_low)


class ScaledTaskEnv(gym.Wrapper):
    """The env as the policy sees it: observations and actions in [-1, 1] (``TaskScaling``)."""

    def __init__(self, env):
        super().__init__(env)
        self.scaling = TaskScaling(env.unwrapped.task)
        n, m = self.scaling.obs_low.size, self.scaling.act_low.size
        if env.observation_space.shape != (n,):
            raise ValueError(f"observation shape {env.observation_space.shape} does not match the "
                             f"task's state domain of dimension {n}")
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (m,), np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.scaling.to_policy_obs(obs), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(self.scaling.to_env_action(action))
        return self.scaling.to_policy_obs(obs), r, term, trunc, info


class BaselineAgent:
    """A trained SB3 model behind the agent interface of ``agents.evaluation``.

    ``predict`` takes the physical observation and returns the physical action; ``offline_seconds``
    (training wall time, learning-curve evaluations excluded) and ``samples`` (environment steps
    used for training) are what the comparison table reports.
    """

    def __init__(self, model, scaling: TaskScaling, info: dict | None = None):
        self.model = model
        self.scaling = scaling
        self.info = dict(info or {})
        self.offline_seconds = float(self.info.get("training_seconds", 0.0))
        self.samples = int(self.info.get("samples", 0))

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, state = self.model.predict(self.scaling.to_policy_obs(obs), state=state,
                                           episode_start=episode_start, deterministic=deterministic)
        return self.scaling.to_env_action(action), state

    def save(self, directory) -> None:
        """``directory/model.zip`` (SB3 zip) and ``directory/baseline.json`` (info, scaling)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.model.save(str(d / "model.zip"))
        (d / "baseline.json").write_text(json.dumps(
            {"info": self.info, "scaling": {k: getattr(self.scaling, k).tolist() for k in
                                            ("obs_low", "obs_high", "act_low", "act_high")}},
            indent=2, sort_keys=True, default=str))

    @classmethod
    def load(cls, directory) -> "BaselineAgent":
        """The agent written by :meth:`save`."""
        d = Path(directory)
        meta = json.loads((d / "baseline.json").read_text())
        algo = meta["info"]["config"]["algo"]
        model = _algo_class(algo).load(str(d / "model.zip"), device="cpu")
        scaling = TaskScaling.__new__(TaskScaling)
        for k, v in meta["scaling"].items():
            setattr(scaling, k, np.asarray(v, float))
        return cls(model, scaling, meta["info"])

    @classmethod
    def train(cls, benchmark_name_or_env_id, algo, budget_or_config="default", seed=0,
              cache_dir=None, progress=False) -> "BaselineAgent":
        model, info = train_baseline(benchmark_name_or_env_id, algo, budget_or_config, seed,
                                     cache_dir, progress)
        env = gym.make(info["config"]["env_id"], **info["config"]["env_kwargs"])
        try:
            return cls(model, TaskScaling(env.unwrapped.task), info)
        finally:
            env.close()


# ------------------------------------------------------------------ training

def _algo_class(algo):
    from stable_baselines3 import PPO, SAC, TD3
    return {"sac": SAC, "td3": TD3, "ppo": PPO}[algo]


def _sb3_kwargs(config: BaselineConfig, n_actions: int) -> tuple[int, dict]:
    """(n_envs, SB3 constructor kwargs) from the JSON hyperparameters."""
    import torch.nn as nn
    hp = copy.deepcopy(config.hyperparameters)
    n_envs = int(hp.pop("n_envs", 1))
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", 0.1)
    if noise_type is not None:
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
        kinds = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
        if noise_type not in kinds:
            raise ValueError(f"unknown noise_type {noise_type!r}; choose from {sorted(kinds)}")
        hp["action_noise"] = kinds[noise_type](mean=np.zeros(n_actions),
                                               sigma=float(noise_std) * np.ones(n_actions))
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = (int(hp["train_freq"][0]), str(hp["train_freq"][1]))
    pk = hp.get("policy_kwargs")
    if pk and "activation_fn" in pk:
        acts = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
        if pk["activation_fn"] not in acts:
            raise ValueError(f"unknown activation_fn {pk['activation_fn']!r}; choose from {sorted(acts)}")
        pk["activation_fn"] = acts[pk["activation_fn"]]
    return n_envs, hp


def _make_callback(config, bench, scaling, progress):
    from stable_baselines3.common.callbacks import BaseCallback

    class _Curve(BaseCallback):
        """Learning curve with the shared evaluation loop, and a tqdm bar."""

        def __init__(self):
            super().__init__()
            self.curve, self.eval_seconds, self.eval_samples = [], 0.0, 0
            self.env = gym.make(config.env_id, **config.env_kwargs)
            self.states = initial_states(self.env, config.curve_states, seed=config.seed)
            self.next_at = config.curve_every if config.curve_every > 0 else None
            self.bar = None

        def _on_training_start(self):
            if progress:
                from tqdm.auto import tqdm
                self.bar = tqdm(total=config.total_timesteps, desc=f"{config.algo} {bench.name}",
                                unit="step")

        def evaluate(self):
            t0 = time.perf_counter()
            agent = BaselineAgent(self.model, scaling)
            recs = [run_episode(self.env, agent, seed=10_000 * (config.seed + 1) + i,
                                initial_state=x0, success_kind=bench.success_kind)
                    for i, x0 in enumerate(self.states)]
            self.eval_samples += sum(r.steps for r in recs)
            self.curve.append({
                "samples": int(self.num_timesteps),
                "success_rate": float(np.mean([r.success for r in recs])),
                "violation_rate": float(np.mean([r.violation for r in recs])),
                "return_mean": float(np.mean([r.episode_return for r in recs])),
            })
            self.eval_seconds += time.perf_counter() - t0

        def _on_step(self):
            if self.bar is not None:
                self.bar.n = min(self.num_timesteps, config.total_timesteps)
                self.bar.refresh()
            if self.next_at is not None and self.num_timesteps >= self.next_at:
                self.evaluate()
                while self.next_at <= self.num_timesteps:
                    self.next_at += config.curve_every
            return True

        def _on_training_end(self):
            if not self.curve or self.curve[-1]["samples"] != self.num_timesteps:
                self.evaluate()
            if self.bar is not None:
                self.bar.close()
            self.env.close()

    return _Curve()


#: Number of times ``train_baseline`` actually trained (not loaded) a model in this process.
TRAINING_CALLS = {"count": 0}


def cache_paths(cache_dir, bench_name: str, config: BaselineConfig) -> tuple[Path, Path]:
    """(model zip, sidecar JSON) of ``config`` under ``cache_dir/<benchmark>/``."""
    stem = f"{config.algo}-seed{config.seed}-{config.hash}"
    d = Path(cache_dir) / bench_name
    return d / f"{stem}.zip", d / f"{stem}.json"


def train_baseline(benchmark_name_or_env_id: str, algo: str, budget_or_config="default",
                   seed: int = 0, cache_dir=None, progress: bool = False):
    """Train (or load from the cache) one SB3 baseline; returns ``(model, info)``.

    ``budget_or_config``: a preset of :data:`BUDGETS`, a number of environment steps, or a
    :class:`BaselineConfig` (its ``algo``/``seed`` must equal the arguments). ``info``:
    ``config``, ``hash``, ``training_seconds`` (learning-curve evaluations excluded),
    ``eval_seconds``, ``samples`` (environment steps used for training), ``eval_samples``,
    ``learning_curve`` (list of {samples, success_rate, violation_rate, return_mean}),
    ``cached`` (True when loaded), ``path``.
    """
    import torch
    torch.set_num_threads(1)
    bench = resolve_benchmark(benchmark_name_or_env_id)
    if isinstance(budget_or_config, BaselineConfig):
        config = budget_or_config
        if config.algo != algo or config.seed != seed:
            raise ValueError(f"config (algo={config.algo!r}, seed={config.seed}) does not match the "
                             f"arguments (algo={algo!r}, seed={seed})")
        if config.env_id != bench.env_id:
            raise ValueError(f"config env_id {config.env_id!r} does not match benchmark "
                             f"{bench.name!r} ({bench.env_id!r})")
    else:
        config = baseline_config(benchmark_name_or_env_id, algo, budget_or_config, seed)
    cls = _algo_class(algo)
    zip_path = json_path = None
    if cache_dir is not None:
        zip_path, json_path = cache_paths(cache_dir, bench.name, config)
        if zip_path.exists() and json_path.exists():
            meta = json.loads(json_path.read_text())
            # compare as JSON: the sidecar holds lists where the config has tuples (env kwargs)
            if meta.get("hash") == config.hash and meta.get("config") == json.loads(config.to_json()):
                model = cls.load(str(zip_path), device="cpu")
                info = dict(meta["info"], cached=True, path=str(zip_path))
                return model, info

    TRAINING_CALLS["count"] += 1
    def make():
        return ScaledTaskEnv(gym.make(config.env_id, **config.env_kwargs))
    from stable_baselines3.common.env_util import make_vec_env
    probe = make()
    scaling, n_actions = probe.scaling, probe.action_space.shape[0]
    probe.close()
    n_envs, kwargs = _sb3_kwargs(config, n_actions)
    venv = make_vec_env(make, n_envs=n_envs, seed=config.seed)
    model = cls("MlpPolicy", venv, seed=config.seed, device="cpu", verbose=0, **kwargs)
    # no output: SB3's own default logger makes an empty SB3-<date> folder in the temp dir per run
    from stable_baselines3.common.logger import Logger
    model.set_logger(Logger(folder=None, output_formats=[]))
    callback = _make_callback(config, bench, scaling, progress)
    t0 = time.perf_counter()
    model.learn(total_timesteps=config.total_timesteps, callback=callback)
    wall = time.perf_counter() - t0
    venv.close()
    info = {
        "config": config.to_dict(), "hash": config.hash, "benchmark": bench.name,
        "training_seconds": wall - callback.eval_seconds, "eval_seconds": callback.eval_seconds,
        "samples": int(model.num_timesteps), "eval_samples": int(callback.eval_samples),
        "steps_per_second": model.num_timesteps / max(wall - callback.eval_seconds, 1e-9),
        "learning_curve": callback.curve, "cached": False,
    }
    if zip_path is not None:
        zip_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = zip_path.with_name(zip_path.stem + ".tmp.zip")
        model.save(str(tmp))
        os.replace(tmp, zip_path)
        meta = {"config": config.to_dict(), "hash": config.hash, "info": info,
                "versions": _versions()}
        tmpj = json_path.with_suffix(".json.tmp")
        tmpj.write_text(json.dumps(meta, indent=2, sort_keys=True))
        os.replace(tmpj, json_path)   # the sidecar is written last: it marks a complete entry
        info["path"] = str(zip_path)
    return model, info


def _versions() -> dict:
    import stable_baselines3
    import torch
    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gym.__version__, "numpy": np.__version__}
