"""Tests of na_envs/Swingup-v0 (issue 8): dm_control's pendulum swingup behind the na_envs conventions."""

import gymnasium as gym
import numpy as np
import pytest

import na_envs  # noqa: F401  (registers the envs)
import test_envs as shared   # the environment issue's checks, run here on Swingup-v0

SWINGUP = "na_envs/Swingup-v0"


# ------------------------------------------------------------------ the shared env checks
def test_env_checkers_pass():
    shared.test_env_checkers_pass(SWINGUP)


def test_task_is_plain_data_consistent_with_spaces():
    shared.test_task_is_plain_data_consistent_with_spaces(SWINGUP)


def test_seeded_determinism():
    shared.test_seeded_determinism(SWINGUP, {})


def test_reset_state_round_trip():
    shared.test_reset_state_round_trip(SWINGUP)


def test_bad_reset_states_raise():
    shared.test_bad_reset_states_raise(SWINGUP)


def test_bad_actions_raise_and_out_of_box_actions_are_clipped():
    shared.test_bad_actions_raise_and_out_of_box_actions_are_clipped(SWINGUP)


def test_render_rgb_array_headless():
    shared.test_render_rgb_array_headless(SWINGUP)


def test_sample_transitions_deterministic_and_in_domain():
    shared.test_sample_transitions_deterministic_and_in_domain(SWINGUP)


def test_registration_and_bad_constructor_arguments():
    assert gym.spec(SWINGUP).max_episode_steps == 1000
    for bad in (0, 1.5, -2, True):
        with pytest.raises(ValueError, match="n_sub_steps"):
            gym.make(SWINGUP, n_sub_steps=bad)
    with pytest.raises(ValueError, match="target"):
        gym.make(SWINGUP, target=((0.0,), (1.0, 2.0)))


def test_import_na_envs_imports_neither_mujoco_nor_dm_control():
    code = ("import sys, gymnasium, na_envs; gymnasium.make('na_envs/InvertedPendulum-v0').reset(seed=0); "
            "assert 'mujoco' not in sys.modules and 'dm_control' not in sys.modules; "
            "gymnasium.make('na_envs/Swingup-v0'); assert 'dm_control' in sys.modules; print('ok')")
    shared.assert_prints_ok_in_a_fresh_process(code)


# ------------------------------------------------------------------ physics = dm_control's
def test_steps_equal_dm_control_suite_swingup_exactly():
    """Same state, same torques: our env and suite.load('pendulum', 'swingup') agree bit for bit."""
    from dm_control import suite

    dm_env = suite.load("pendulum", "swingup", task_kwargs={"random": 0})
    assert dm_env.control_timestep() == pytest.approx(0.02)
    env = gym.make(SWINGUP).unwrapped
    assert env.task.dt == dm_env.control_timestep()
    np.testing.assert_array_equal(env.task.action_low, dm_env.action_spec().minimum)
    np.testing.assert_array_equal(env.task.action_high, dm_env.action_spec().maximum)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x0 = env.task.state_box.sample(rng) * [1.0, 0.3]
        env.reset(options={"state": x0})
        dm_env.reset()
        with dm_env.physics.reset_context():
            dm_env.physics.named.data.qpos["hinge"] = x0[0] + np.pi
            dm_env.physics.named.data.qvel["hinge"] = x0[1]
        for u in rng.uniform(-1, 1, size=(40, 1)):
            obs, _, term, _, info = env.step(u)
            step = dm_env.step(u)
            q, qd = dm_env.physics.named.data.qpos["hinge"][0], dm_env.physics.named.data.qvel["hinge"][0]
            np.testing.assert_array_equal(info["hinge"], [q, qd])
            np.testing.assert_allclose(obs, [q - np.pi, qd], rtol=0, atol=1e-15)
            np.testing.assert_array_equal(step.observation["velocity"], [obs[1]])
            assert env.suite_reward() == step.reward
            if term:
                break


def test_sub_steps_compose_physics_steps():
    one = gym.make(SWINGUP).unwrapped
    three = gym.make(SWINGUP, n_sub_steps=3).unwrapped
    assert three.task.dt == pytest.approx(0.06)
    x0 = np.array([0.7, -1.3])
    one.reset(options={"state": x0})
    three.reset(options={"state": x0})
    for _ in range(3):
        a, *_ = one.step([0.4])
    b, *_ = three.step([0.4])
    np.testing.assert_array_equal(a, b)


def test_angle_coordinate_hanging_zero_upright_pi():
    env = gym.make(SWINGUP).unwrapped
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0.0, 0.0])
    assert info["hinge"][0] == pytest.approx(np.pi)
    assert env.physics.pole_vertical() == pytest.approx(-1.0)        # pole pointing down
    for _ in range(100):                                               # hanging rest: equilibrium
        obs, _, term, _, info = env.step([0.0])
    np.testing.assert_allclose(obs, 0.0, atol=1e-12)
    assert not term and not info["is_success"]
    env.reset(options={"state": [np.pi, 0.0]})
    assert env.physics.pole_vertical() == pytest.approx(1.0)         # upright
    # unwrapped: past upright the angle keeps growing (no jump to -pi)
    env.reset(options={"state": [np.pi - 0.05, 3.0]})
    obs, *_ = env.step([0.0])
    assert obs[0] > np.pi


def test_target_matches_suite_upright_reward_with_small_velocity():
    env = gym.make(SWINGUP).unwrapped
    target = env.task.target
    tol = np.deg2rad(8.0)
    for dtheta, expected in [(0.0, 1.0), (0.9 * tol, 1.0), (-0.9 * tol, 1.0), (1.1 * tol, 0.0),
                             (-1.1 * tol, 0.0), (0.5, 0.0)]:
        obs, info = env.reset(options={"state": [np.pi + dtheta, 0.0]})
        assert env.suite_reward() == expected
        assert info["is_success"] == bool(expected) == target.contains(obs)
    assert not target.contains(np.array([np.pi, 1.0]))                 # passing through fast
    assert not target.contains(np.array([-np.pi, 0.0]))                 # the other upright: not ours


def test_torque_limit_forces_energy_pumping_and_task_is_solvable_in_an_episode():
    env = gym.make(SWINGUP).unwrapped
    env.reset(seed=0)
    highest = 0.0
    for _ in range(200):                       # full torque one way: it cannot lift the pole
        obs, *_ = env.step([1.0])
        highest = max(highest, obs[0])
    assert highest < np.pi / 2
    # energy shaping + linear feedback near upright, within 500 of the registered 1000 steps
    env = gym.make(SWINGUP, max_episode_steps=500)
    obs, _ = env.reset(seed=0)
    inertia, mgl, in_target = 0.251, 4.905, []
    for _ in range(500):
        theta, omega = obs
        if abs(theta - np.pi) < 0.4:
            u = -inertia * (40.0 * (theta - np.pi) + 8.0 * omega)
        else:
            energy = 0.5 * inertia * omega ** 2 - mgl * np.cos(theta)
            u = 5.0 * (mgl - energy) * (1.0 if omega >= 0 else -1.0)
        obs, _, term, trunc, info = env.step([u])
        in_target.append(info["is_success"])
        assert not term
    assert trunc and in_target[-1] and 50 < np.argmax(in_target) < 450


def test_initial_box_draws_small_perturbations():
    from na_envs.swingup import INITIAL_BOX

    env = gym.make(SWINGUP, initial_box=INITIAL_BOX)
    starts = np.array([env.reset(seed=s)[0] for s in range(20)])
    assert INITIAL_BOX.contains(starts).all() and np.ptp(starts[:, 0]) > 0.05
    np.testing.assert_array_equal(env.reset(seed=3)[0], env.reset(seed=3)[0])
