"""na_envs.wrap (a foreign Gymnasium env behind the na_envs conventions), exploration data, and
the abstraction agent learning from given transitions (agents.abstraction.data)."""

import gymnasium
import numpy as np
import pytest

import na_envs
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.config import preset
from agents.abstraction.data import as_transitions, coverage
from agents.evaluation import run_episode
from na_envs.data import explore_transitions

PENDULUM_TASK = dict(state_low=[-np.pi, -8.0], state_high=[np.pi, 8.0],
                     target=([-0.1, -0.5], [0.1, 0.5]), initial_box=([-0.3, -0.2], [0.3, 0.2]))
# InvertedPendulum-v5: state [cart x, pole angle, cart speed, pole speed]
CARTPOLE_TASK = dict(state_low=[-1.0, -0.2, -3.0, -3.0], state_high=[1.0, 0.2, 3.0, 3.0],
                     target=([-0.5, -0.05, -1.0, -0.5], [0.5, 0.05, 1.0, 0.5]))
SMALL = dict(samples=300, hidden=(8,), train_options={"epochs": 30, "batch_size": 64})
# agents this small certify no tube (the diagnosis warns); the tests check the data path only
uncertified = pytest.mark.filterwarnings("ignore:.*no certified tube:RuntimeWarning")


def pendulum(task=PENDULUM_TASK, steps=50, **kwargs):
    return na_envs.wrap(gymnasium.make("Pendulum-v1", max_episode_steps=steps), task, **kwargs)


class StateObservedEnv(gymnasium.Env):
    """x+ = x + dt u, observed exactly: no family default, so the observation is the state."""

    observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float64)
    dt = 0.1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-0.5, 0.5, 2)
        return self.x.copy(), {}

    def step(self, action):
        self.x = self.x + self.dt * np.asarray(action, float)
        return self.x.copy(), 0.0, False, False, {}


def test_wrapped_pendulum_reads_sets_and_steps_the_classic_state():
    env = pendulum()
    base = env.env.unwrapped
    assert env.family == "classic" and env.can_set_state and env.unwrapped is env
    assert env.task.dt == pytest.approx(0.05) and env.task.n_action == 1
    np.testing.assert_allclose(env.task.initial_state, [0.0, 0.0])    # the initial box's centre
    x, info = env.reset(seed=0, options={"state": [0.2, -0.1]})
    np.testing.assert_allclose(x, [0.2, -0.1])
    np.testing.assert_allclose(base.state, [0.2, -0.1])
    assert info["observation"] is None and not info["is_success"]
    x1, reward, terminated, truncated, info = env.step([5.0])       # above the 2 N m limit
    assert info["action_clipped"] and info["action_applied"][0] == 2.0
    np.testing.assert_allclose(x1, base.state)
    np.testing.assert_allclose(info["observation"], [np.cos(x1[0]), np.sin(x1[0]), x1[1]], atol=1e-6)
    assert x1[1] > -0.1 and reward < 0 and not terminated and not truncated
    x, _ = env.reset(seed=1)                                           # the env's own reset
    np.testing.assert_allclose(x, base.state)


def test_wrapped_mujoco_inverted_pendulum_state_is_qpos_qvel():
    env = na_envs.wrap(gymnasium.make("InvertedPendulum-v5"), CARTPOLE_TASK)
    base = env.env.unwrapped
    assert env.family == "mujoco" and env.task.dt == pytest.approx(base.dt)
    x, _ = env.reset(seed=0, options={"state": [0.1, 0.05, 0.0, 0.2]})
    np.testing.assert_allclose(base.data.qpos, [0.1, 0.05])
    np.testing.assert_allclose(base.data.qvel, [0.0, 0.2])
    x1, _, terminated, _, info = env.step([1.0])
    np.testing.assert_allclose(x1, np.r_[base.data.qpos, base.data.qvel])
    assert x1[2] > 0 and not terminated and info["violation"] is None    # pushed right
    # the pole falls past the domain edge: a violation ends the episode
    env.reset(options={"state": [0.0, 0.19, 0.0, 2.0]})
    *_, terminated, _, info = env.step([0.0])
    assert terminated and info["violation"] == "out_of_domain"


def test_dm_control_adapter_exposes_the_physics_state():
    from dm_control import suite

    env = na_envs.wrap(na_envs.DMControlEnv(suite.load("cartpole", "balance")), dict(
        state_low=[-1.0, -1.0, -5.0, -5.0], state_high=[1.0, 1.0, 5.0, 5.0],
        target=([-1.0, -0.1], [1.0, 0.1])))
    physics = env.env.physics
    assert env.family == "dm_control" and env.task.dt == pytest.approx(0.01)
    x, _ = env.reset(seed=0, options={"state": [0.1, 0.05, 0.0, 0.0]})
    np.testing.assert_allclose(physics.data.qpos, [0.1, 0.05])
    x1, *_ = env.step([1.0])
    assert x1[2] > 0


def test_without_a_family_the_observation_is_the_state_and_cannot_be_set():
    env = na_envs.wrap(StateObservedEnv(), dict(state_low=[-1, -1], state_high=[1, 1],
                                                target=([0.8, 0.8], [1, 1])))
    assert env.family == "observation" and not env.can_set_state
    x, _ = env.reset(seed=0)
    x1, *_ = env.step([1.0, -1.0])
    np.testing.assert_allclose(x1 - x, [0.1, -0.1])
    with pytest.raises(ValueError, match="set_state"):
        env.reset(options={"state": [0.0, 0.0]})
    with pytest.raises(ValueError, match="set_state"):
        env.transition_sampling_options(np.random.default_rng(0))


@pytest.mark.parametrize("change, match", [
    (dict(state_low=[-1, -1, -1], state_high=[1, 1, 1], target=([-0.1], [0.1])), "3 states"),
    (dict(state_low=[-1], state_high=[1], target=([-0.1], [0.1]), initial_box=None), "1 states"),
    (dict(action_low=[-1, -1], action_high=[1, 1]), "2 inputs"),
    (dict(action_low=[-3.0], action_high=[3.0]), r"not inside the env's action space"),
    (dict(target=([2 * np.pi, 0.0], [3 * np.pi, 1.0])), "target .* outside the domain"),
    (dict(state_high=[np.pi, np.inf]), "state_high must be finite"),
    (dict(state_high=[np.pi, np.nan]), "state_high must be finite"),
    (dict(initial_state=[0.0, np.nan]), "initial_state contains NaN"),
    (dict(initial_box=([3.0, 0.0], [4.0, 1.0])), "initial_box .* not inside the domain"),
    (dict(dt=0.0), "dt must be positive"),
    (dict(horizon=3), "horizon"),
])
def test_bad_tasks_raise_naming_the_value(change, match):
    with pytest.raises(ValueError, match=match):
        pendulum({**PENDULUM_TASK, **change})


def test_discrete_action_space_and_non_finite_states_raise():
    with pytest.raises(ValueError, match="Box action space, got Discrete"):
        na_envs.wrap(gymnasium.make("CartPole-v1"), dict(state_low=[-1] * 4, state_high=[1] * 4,
                                                           target=([-1], [1])))
    with pytest.raises(ValueError, match="NaN"):
        pendulum(get_state=lambda env: np.array([0.0, np.nan]))
    env = pendulum()
    with pytest.raises(ValueError, match="outside the domain"):
        env.reset(options={"state": [4.0, 0.0]})
    with pytest.raises(ValueError, match="NaN"):
        env.step([np.nan])


def test_na_envs_tasks_share_the_target_check():
    """The same check_task guards na_envs' own envs."""
    with pytest.raises(ValueError, match="target .* outside the domain"):
        gymnasium.make("na_envs/InvertedPendulum-v0", target=([2.0, -1.0], [2.5, 1.0]))


# ----------------------------------------------------------------------------- data
def test_explore_transitions_follow_trajectories_from_the_env_resets():
    env = pendulum(set_state=False)
    X, U, Xn = explore_transitions(env, 200, seed=3, hold=5)
    assert X.shape == (200, 2) and U.shape == (200, 1) and Xn.shape == (200, 2)
    assert env.task.state_box.contains(X).all()
    assert np.all(np.abs(U) <= 2.0)
    chained = np.all(np.isclose(Xn[:-1], X[1:]), axis=1)
    assert chained.mean() > 0.8                          # mostly consecutive steps, some resets
    same_input = np.all(U[1:] == U[:-1], axis=1)
    assert 0.3 < same_input.mean() < 0.95                 # piecewise constant, held 1..5 steps
    X2, U2, _ = explore_transitions(pendulum(set_state=False), 200, seed=3, hold=5)
    np.testing.assert_array_equal(X, X2)
    np.testing.assert_array_equal(U, U2)


def test_as_transitions_accepts_arrays_dicts_and_npz(tmp_path):
    rng = np.random.default_rng(0)
    X, U, Xn = rng.normal(size=(10, 2)), rng.normal(size=(10, 1)), rng.normal(size=(10, 2))
    np.savez(tmp_path / "d.npz", X=X, U=U, X_next=Xn)
    for data in ((X, U, Xn), {"X": X, "U": U, "X_next": Xn}, tmp_path / "d.npz", str(tmp_path / "d.npz")):
        X2, U2, Xn2, source = as_transitions(data, 2, 1)
        np.testing.assert_array_equal(Xn2, Xn)
    assert source.startswith("npz")


@pytest.mark.parametrize("bad, match", [
    (lambda X, U, Xn: (X, U[:, [0, 0]], Xn), r"data U must have shape \(N, 1\)"),
    (lambda X, U, Xn: (X, U, Xn[:-1]), "same number of rows"),
    (lambda X, U, Xn: (X[:, 0], U, Xn), r"data X must have shape \(N, 2\)"),
    (lambda X, U, Xn: (X, U, np.where(np.arange(10)[:, None] == 4, np.inf, Xn)), "data X_next contains NaN/inf .* row 4"),
    (lambda X, U, Xn: (np.where(np.arange(10)[:, None] == 7, np.nan, X), U, Xn), "data X contains NaN/inf .* row 7"),
    (lambda X, U, Xn: {"X": X, "U": U}, r"lacks key\(s\) \['X_next'\]"),
    (lambda X, U, Xn: (X, U), r"data must be \(X, U, X_next\)"),
    (lambda X, U, Xn: (X[:1], U[:1], Xn[:1]), "at least 2"),
])
def test_bad_transition_data_raise_naming_the_array(bad, match):
    rng = np.random.default_rng(0)
    X, U, Xn = rng.normal(size=(10, 2)), rng.normal(size=(10, 1)), rng.normal(size=(10, 2))
    with pytest.raises(ValueError, match=match):
        as_transitions(bad(X, U, Xn), 2, 1)


def test_coverage_counts_sparse_cells_and_empty_bins():
    # 100 samples in the lower-left quarter of a 2-D domain [0, 1]^2 (1-D input [0, 1] fixed at 0.1)
    rng = np.random.default_rng(0)
    X = rng.uniform(0.0, 0.5, size=(100, 2))
    U = np.full((100, 1), 0.1)
    out = coverage(np.vstack([X, [[2.0, 0.0]]]), np.vstack([U, [[0.1]]]), [0, 0, 0], [1, 1, 1],
                   bins=2, min_samples=5, histogram_bins=4)
    assert out["grid"]["cells"] == 8 and out["grid"]["sparse_fraction"] == pytest.approx(7 / 8)
    assert out["outside_fraction"] == pytest.approx(1 / 101)
    x0, x1, u0 = out["per_dimension"]
    assert x0["name"] == "x0" and x0["empty_bins"] == 2 and x0["min_bin_count"] == 0
    assert u0["name"] == "u0" and u0["empty_bins"] == 3


# ----------------------------------------------------------------------------- learning
class RecordingSetState:
    """A set_state that records calls and refuses: the agent must not reset to a state."""

    def __init__(self):
        self.calls = 0

    def __call__(self, env, x):
        self.calls += 1
        raise RuntimeError("this env cannot be reset to a state")


@pytest.fixture(scope="module")
def explored():
    return explore_transitions(pendulum(set_state=False), 300, seed=0)


@uncertified
def test_agent_learns_from_arrays_without_resetting_to_a_state(explored):
    set_state = RecordingSetState()
    env = pendulum(set_state=set_state)
    agent = AbstractionAgent(env, preset("pendulum", "quick", **SMALL)).learn(seed=0, data=explored)
    assert set_state.calls == 0
    data, bound = agent.report["data"], agent.report["error_bound"]
    assert data["source"] == "arrays" and data["samples"] == 300 == agent.samples
    assert bound["n_heldout"] + bound["n_training"] == 300 and bound["n_heldout"] == 60
    assert "given to learn (arrays)" in bound["statement"] and "N = 60 held-out of 300" in bound["statement"]
    assert 0 <= data["coverage"]["grid"]["sparse_fraction"] <= 1
    assert np.all(np.isfinite(agent.epsilon)) and np.all(agent.epsilon > 0)
    rec = run_episode(env, agent, seed=0, max_steps=5)       # the env's own reset: no set_state
    assert rec.steps == 5 and len(agent.episode_log()) == 5 and set_state.calls == 0
    with pytest.raises(RuntimeError, match="cannot be reset"):
        AbstractionAgent(env, preset("pendulum", "quick", **SMALL)).learn(seed=0)   # uniform data
    assert set_state.calls == 1


@uncertified
def test_agent_explores_when_the_state_cannot_be_set():
    env = pendulum(set_state=False)
    agent = AbstractionAgent(env, preset("pendulum", "quick", **SMALL)).learn(seed=1)
    assert agent.report["data"]["source"] == "explore" and agent.samples == 300
    assert "piecewise-constant" in agent.report["error_bound"]["statement"]


def test_agent_rejects_non_finite_data(explored):
    X, U, Xn = (a.copy() for a in explored)
    U[10, 0] = np.nan
    agent = AbstractionAgent(pendulum(set_state=RecordingSetState()), preset("pendulum", "quick", **SMALL))
    with pytest.raises(ValueError, match="data U contains NaN/inf"):
        agent.learn(seed=0, data=(X, U, Xn))


@pytest.mark.filterwarnings("ignore::UserWarning")     # minari: no author, description etc.
def test_minari_dataset_recorded_on_the_wrapped_env(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    pytest.importorskip("jax")                     # DataCollector needs minari[create]
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = minari.DataCollector(pendulum(steps=30))
    env.reset(seed=0)
    env.action_space.seed(0)
    ends = []                                      # steps after which an episode ended
    for t in range(80):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            ends.append(t)
            env.reset()
    dataset = env.create_dataset(dataset_id="na/pendulum-random-v0", algorithm_name="random")
    X, U, Xn, source = as_transitions(dataset, 2, 1)
    assert source == "minari na/pendulum-random-v0" and X.shape == (80, 2) and U.shape == (80, 1)
    chained = np.isclose(Xn[:-1], X[1:]).all(axis=1)  # steps chain within episodes, in order
    assert set(np.flatnonzero(~chained)) <= set(ends) and chained.sum() >= 79 - len(ends)
    set_state = RecordingSetState()              # learning from it never resets to a state
    agent = AbstractionAgent(pendulum(set_state=set_state), preset("pendulum", "quick", **SMALL))
    agent.learn(seed=0, data=dataset)
    assert set_state.calls == 0 and agent.samples == 80
    assert agent.report["data"]["source"] == "minari na/pendulum-random-v0"
    assert "N = 16 held-out of 80" in agent.report["error_bound"]["statement"]
