"""Tests of the na_envs environment suite (issue 2): API conventions, physics, data helpers."""
import warnings

import gymnasium as gym
import numpy as np
import pytest

import na_envs  # noqa: F401  (registers the envs)
from na_envs.data import chirp_experiment, moving_average, sample_transitions
from na_envs.task import Box, Polytope, as_region

VEHICLE, PENDULUM, LEG = "na_envs/Vehicle-v0", "na_envs/InvertedPendulum-v0", "na_envs/Leg-v0"
ALL = [VEHICLE, PENDULUM, LEG]
INFO_KEYS = {"state", "is_success", "constraint_violation", "violation", "action_clipped", "action_applied"}


def make(env_id, **kwargs):
    return gym.make(env_id, **kwargs)


def random_actions(env, n, seed, scale=1.3):
    """Actions in (and slightly beyond) the action box, from a fixed generator."""
    rng = np.random.default_rng(seed)
    low, high = env.unwrapped.task.action_low, env.unwrapped.task.action_high
    mid, half = (low + high) / 2, (high - low) / 2
    return mid + half * rng.uniform(-scale, scale, size=(n, low.size))


# ------------------------------------------------------------------ API conventions
@pytest.mark.parametrize("env_id", ALL)
def test_env_checkers_pass(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
    env.close()


def assert_prints_ok_in_a_fresh_process(code: str) -> None:
    """Run ``code`` in a new interpreter (a clean sys.modules); it must print "ok"."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_make_with_module_prefix_in_a_fresh_process_imports_no_agents_nor_mujoco():
    code = ("import sys, gymnasium; env = gymnasium.make('na_envs:na_envs/Vehicle-v0'); env.reset(seed=0); "
            "assert 'mujoco' not in sys.modules, 'mujoco imported'; "
            "assert 'highway_env' not in sys.modules and 'dm_control' not in sys.modules, 'simulator imported'; "
            "assert not [m for m in sys.modules if m.split('.')[0] == 'agents'], 'agents imported'; print('ok')")
    assert_prints_ok_in_a_fresh_process(code)


def test_registration_ids_module_prefix_and_time_limit():
    env = gym.make("na_envs:na_envs/Vehicle-v0")
    assert env.spec.max_episode_steps == 400
    assert gym.spec(PENDULUM).max_episode_steps == 300 and gym.spec(LEG).max_episode_steps == 300
    env = gym.make(VEHICLE, max_episode_steps=7, obstacles=[])
    env.reset(seed=0)
    truncated = [env.step([0.1, 0.0])[3] for _ in range(7)]
    assert truncated == [False] * 6 + [True]


@pytest.mark.parametrize("env_id", ALL)
def test_task_is_plain_data_consistent_with_spaces(env_id):
    env = make(env_id)
    task = env.unwrapped.task
    assert env.action_space.shape == (task.n_action,)
    np.testing.assert_array_equal(env.action_space.low, task.action_low)
    np.testing.assert_array_equal(env.action_space.high, task.action_high)
    assert env.observation_space.shape == (task.n_state,) and env.observation_space.dtype == np.float64
    assert task.target.dim == task.n_state and all(o.dim == task.n_state for o in task.obstacles)
    assert task.state_box.contains(task.initial_state)
    assert not task.target.contains(task.initial_state)
    obs, info = env.reset(seed=1)
    np.testing.assert_allclose(obs, task.initial_state, atol=1e-12)
    assert INFO_KEYS <= set(info) and info["action_applied"] is None


@pytest.mark.parametrize("env_id,kwargs", [(VEHICLE, {}), (PENDULUM, {"disturbance": "uniform"}),
                                           (PENDULUM, {"disturbance": "bang_bang", "w_max": 0.1}),
                                           (LEG, {})])
def test_seeded_determinism(env_id, kwargs):
    def rollout(seed):
        env = make(env_id, **kwargs)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in random_actions(env, 25, seed=11):
            obs, r, term, trunc, info = env.step(a)
            out += [obs, [r], info.get("disturbance", [])]
        return np.concatenate([np.ravel(v) for v in out])

    np.testing.assert_array_equal(rollout(5), rollout(5))
    if env_id == PENDULUM:  # the disturbance is random: another seed gives another trajectory
        assert not np.array_equal(rollout(5), rollout(6))


@pytest.mark.parametrize("env_id", [VEHICLE, PENDULUM])
def test_reset_state_round_trip(env_id):
    env = make(env_id)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = env.unwrapped.task.state_box.sample(rng)
        obs, info = env.reset(options={"state": x})
        np.testing.assert_array_equal(obs, x)
        np.testing.assert_array_equal(info["state"], x)


def test_leg_reset_state_round_trip_through_inverse_kinematics():
    env = make(LEG)
    rng = np.random.default_rng(1)
    for _ in range(10):
        joint = np.r_[rng.uniform(-0.6, 0.6), rng.uniform(0.05, 0.8), rng.uniform(-2, 2, 2)]
        obs, info = env.reset(options={"joint_state": joint})
        np.testing.assert_allclose(info["joint_state"], joint, atol=1e-12)
        obs2, info2 = env.reset(options={"state": obs})   # IK on the branch q2 >= 0
        np.testing.assert_allclose(info2["joint_state"], joint, atol=1e-9)
        np.testing.assert_allclose(obs2, obs, atol=1e-12)
    obs, info = env.reset(options={"state": [0.0, 0.372, 0.0, 0.0]})  # singular hanging point
    np.testing.assert_allclose(info["joint_state"], 0.0, atol=1e-6)


@pytest.mark.parametrize("env_id", ALL)
def test_bad_reset_states_raise(env_id):
    env = make(env_id)
    task = env.unwrapped.task
    n = task.n_state
    outside = task.state_high + 0.5
    for bad, match in [(np.zeros(n + 1), "shape"), (np.full(n, np.nan), "NaN"),
                       (np.r_[np.inf, np.zeros(n - 1)], "inf"), (outside, "outside the domain"),
                       ("abc", "numeric")]:
        with pytest.raises(ValueError, match=match):
            env.reset(options={"state": bad})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"stat": task.initial_state})


def test_leg_bad_states_raise():
    env = make(LEG)
    with pytest.raises(ValueError, match="out of reach"):
        env.reset(options={"state": [0.3, 0.37, 0.0, 0.0]})      # in the box, beyond L1 + L2
    with pytest.raises(ValueError, match="not attainable"):
        env.reset(options={"state": [0.0, 0.372, 0.0, 0.5]})     # radial velocity at full stretch
    with pytest.raises(ValueError, match="joint_state"):
        env.reset(options={"joint_state": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="outside the domain"):
        env.reset(options={"joint_state": [0.0, 0.0, 20.0, 0.0]})  # foot speed 7.4 m/s


@pytest.mark.parametrize("env_id", ALL)
def test_bad_actions_raise_and_out_of_box_actions_are_clipped(env_id):
    env = make(env_id)
    task = env.unwrapped.task
    m = task.n_action
    env.reset(seed=0)
    for bad, match in [(np.full(m, np.nan), "NaN"), (np.full(m, -np.inf), "NaN/inf"),
                       (np.zeros(m + 1), "entries"), ("abc", "numeric")]:
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    big = task.action_high * 3.0
    twin = make(env_id)
    env.reset(seed=4)
    twin.reset(seed=4)
    obs, _, _, _, info = env.step(big)
    obs_twin, _, _, _, info_twin = twin.step(task.action_high)
    assert info["action_clipped"] and not info_twin["action_clipped"]
    np.testing.assert_array_equal(info["action_applied"], task.action_high)
    np.testing.assert_array_equal(obs, obs_twin)
    assert INFO_KEYS <= set(info)


# ------------------------------------------------------------------ vehicle
def eq53(state, action, dt=0.05):
    x, y, th = state
    v, w = action
    phi = np.arctan(np.tan(w) / 2)
    return np.array([x + dt * v * np.cos(th + phi) / np.cos(phi),
                     y + dt * v * np.sin(th + phi) / np.cos(phi), th + dt * v * np.tan(w)])


def test_vehicle_step_equals_eq53():
    env = make(VEHICLE, obstacles=[])
    rng = np.random.default_rng(2)
    for u in [(1.0, 0.0), (1.0, 1.0), (-0.5, -1.0), (0.3, 0.7), *rng.uniform(-1, 1, (5, 2))]:
        x = np.r_[rng.uniform(-2, 2, 2), rng.uniform(-1.4, 1.4)]
        env.reset(options={"state": x})
        obs, *_ = env.step(np.asarray(u))
        np.testing.assert_allclose(obs, eq53(x, u), rtol=0, atol=1e-14)
    assert env.unwrapped.task.dt == 0.05


def test_vehicle_default_layout_blocks_the_straight_line():
    task = make(VEHICLE).unwrapped.task
    start, goal = task.initial_state, task.target.centre
    line = start + np.linspace(0, 1, 200)[:, None] * (np.r_[goal[:2], 0.0] - start)
    assert any(task.obstacles[0].contains(line))
    assert task.target.contains(np.array([1.9, 0.0, 1.2]))  # any heading


def test_vehicle_violations_success_and_termination():
    env = make(VEHICLE)
    env.reset(options={"state": [-0.62, 0.0, 0.0]})       # 2 cm in front of the obstacle
    _, r, term, _, info = env.step([1.0, 0.0])
    assert info["violation"] == "collision" and info["constraint_violation"] and term and r < -9
    env.reset(options={"state": [2.48, 2.0, 0.0]})
    _, _, term, _, info = env.step([1.0, 0.0])
    assert info["violation"] == "out_of_domain" and term
    env = make(VEHICLE, terminate_on_violation=False)
    env.reset(options={"state": [-0.62, 0.0, 0.0]})
    _, _, term, _, info = env.step([1.0, 0.0])
    assert info["violation"] == "collision" and not term
    env.reset(options={"state": [1.58, 0.0, 0.0]})
    _, r, term, _, info = env.step([1.0, 0.0])
    assert info["is_success"] and term and info["violation"] is None and r > 9


def test_vehicle_region_kwargs_and_initial_box():
    tri = Polytope(np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    env = make(VEHICLE, obstacles=[((0.0, 0.0), (0.5, 0.5)), tri,
                                   Box([-2, -2, 0.5], [-1.5, -1.5, 1.0])],
               target=((1.0, 1.0), (2.0, 2.0)), initial_box=((-2.2, -0.2), (-1.8, 0.2)))
    task = env.unwrapped.task
    assert [o.dim for o in task.obstacles] == [3, 3, 3] and task.target.dim == 3
    np.testing.assert_array_equal(task.obstacles[0].high, [0.5, 0.5, np.pi / 2])
    assert env.unwrapped.classify(np.array([0.2, 0.2, 1.0]))[1] == "collision"
    assert env.unwrapped.classify(np.array([-1.7, -1.7, 0.7]))[1] == "collision"
    assert env.unwrapped.classify(np.array([-1.7, -1.7, 0.0]))[1] is None
    starts = np.array([env.reset(seed=s)[0] for s in range(20)])
    assert task.initial_box.contains(starts).all() and np.ptp(starts[:, 0]) > 0.1
    np.testing.assert_array_equal(env.reset(seed=3)[0], env.reset(seed=3)[0])
    with pytest.raises(ValueError, match="target"):
        make(VEHICLE, target=((0.0,), (1.0, 2.0)))


# ------------------------------------------------------------------ inverted pendulum
def eq56(theta, theta_dot, u, g=9.8, l=0.172, m=0.141, k=0.1):
    return g / l * np.sin(theta) - k / (m * l * l) * theta_dot + u / (m * l * l)


def test_pendulum_acceleration_equals_eq56_with_friction():
    env = make(PENDULUM, frame_skip=1, disturbance="none")
    assert env.unwrapped.task.dt == pytest.approx(0.001)
    for x, u in [((0.0, 0.0), 0.5), ((0.5, -1.0), -0.3), ((-1.2, 2.0), 1.0), ((np.pi / 4, 0.1), -0.17)]:
        env.reset(options={"state": x})
        (th, thd), *_ = env.step([u])
        acc = (thd - x[1]) / 0.001
        assert acc == pytest.approx(eq56(*x, u), rel=1e-9, abs=1e-9)
        assert th == pytest.approx(x[0] + 0.001 * thd, rel=0, abs=1e-15)  # semi-implicit Euler


def test_pendulum_disturbance_enters_every_substep():
    for kind in ["uniform", "bang_bang"]:
        env = make(PENDULUM, w_max=0.1, disturbance=kind, frame_skip=10)
        env.reset(seed=0)
        ws = []
        for _ in range(60):
            x = env.unwrapped._state.copy()
            obs, _, _, _, info = env.step([0.2])
            w = info["disturbance"]
            assert w.shape == (10,) and np.all(np.abs(w) <= 0.1)
            th, thd = x
            for wi in w:  # the drawn w is what was integrated
                thd += 0.001 * (eq56(th, thd, 0.2) + wi)
                th += 0.001 * thd
            np.testing.assert_allclose(obs, [th, thd], atol=1e-12)
            ws.append(w)
            env.reset(options={"state": [0.0, 0.0]})
        ws = np.concatenate(ws)
        if kind == "bang_bang":
            assert set(np.round(ws, 12)) == {-0.1, 0.1}
            assert 0 < np.count_nonzero(np.diff(ws)) < len(ws) / 4   # switches, but rarely
        else:
            assert np.std(ws) > 0.04
    with pytest.raises(ValueError, match="disturbance"):
        make(PENDULUM, disturbance="gaussian")


def test_pendulum_holding_torque_keeps_target_and_counts_success():
    env = make(PENDULUM, disturbance="none")
    u_hold = -0.141 * 9.8 * 0.172 * np.sin(np.pi / 4)
    env.reset(options={"state": [np.pi / 4, 0.0]})
    for _ in range(50):
        obs, r, term, _, info = env.step([u_hold])
    np.testing.assert_allclose(obs, [np.pi / 4, 0.0], atol=1e-9)
    assert info["is_success"] and not term and r > 0.99   # hold task: no termination by default
    env.reset(options={"state": [1.5, 2.0]})
    _, _, term, _, info = env.step([1.0])
    assert info["violation"] == "out_of_domain" and term


# ------------------------------------------------------------------ leg
def statics(tau, m1=0.211, m2=0.141, l1=0.2, l2=0.172, g=9.8):
    """Gravity torque balance: tau2 = m2 g l2 sin(q1+q2), tau1 = (m1+m2) g l1 sin q1 + tau2."""
    q12 = np.arcsin(tau[1] / (m2 * g * l2))
    q1 = np.arcsin((tau[0] - tau[1]) / ((m1 + m2) * g * l1))
    return np.array([q1, q12 - q1])


def test_leg_end_effector_equals_eq54_and_mujoco_site():
    import mujoco

    env = make(LEG)
    base = env.unwrapped
    foot = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_SITE, "foot")
    rng = np.random.default_rng(3)
    for _ in range(5):
        joint = rng.uniform([-0.8, -0.8, -2, -4], [0.8, 0.8, 2, 4])
        obs, info = env.reset(options={"joint_state": joint})
        q1, q2 = base.data.qpos
        np.testing.assert_allclose(obs[:2], [0.2 * np.sin(q1) + 0.172 * np.sin(q1 + q2),
                                             0.2 * np.cos(q1) + 0.172 * np.cos(q1 + q2)], atol=1e-14)
        site = base.data.site_xpos[foot]
        np.testing.assert_allclose(obs[:2], [site[0], -site[2]], atol=1e-12)
        jacp = np.zeros((3, 2))
        mujoco.mj_jacSite(base.model, base.data, jacp, None, foot)
        v = jacp @ base.data.qvel
        np.testing.assert_allclose(obs[2:], [v[0], -v[2]], atol=1e-12)
    assert base.model.opt.timestep == 0.001 and env.unwrapped.task.dt == pytest.approx(0.01)


def test_leg_hanging_rest_is_equilibrium():
    env = make(LEG)
    obs0, _ = env.reset(options={"joint_state": np.zeros(4)})
    np.testing.assert_allclose(obs0, [0.0, 0.372, 0.0, 0.0], atol=1e-15)
    for _ in range(100):
        obs, _, term, _, info = env.step([0.0, 0.0])
    np.testing.assert_allclose(info["joint_state"], 0.0, atol=1e-12)
    assert not term
    env.reset(options={"joint_state": [0.1, 0.0, 0.0, 0.0]})   # displaced: it swings back
    for _ in range(20):
        _, _, _, _, info = env.step([0.0, 0.0])
    assert info["joint_state"][2] < -0.1


@pytest.mark.parametrize("tau", [(-0.06, 0.04), (0.06, 0.03)])
def test_leg_constant_torque_steady_state_matches_statics(tau):
    env = make(LEG, frame_skip=100)   # 100 ms per step, 120 s of simulated time
    env.reset(seed=0)
    for _ in range(1200):
        _, _, _, _, info = env.step(np.asarray(tau))
    np.testing.assert_allclose(info["joint_state"][:2], statics(tau), atol=2e-3)
    np.testing.assert_allclose(info["joint_state"][2:], 0.0, atol=2e-3)
    if tau == (-0.06, 0.04):   # the documented target is around this steady state
        assert info["is_success"]


def test_leg_default_task_lies_on_the_sampled_knee_branch():
    from na_envs.leg import JOINT_SAMPLING_BOX, inverse_kinematics

    env = make(LEG)
    task = env.unwrapped.task
    obs0, info = env.reset(seed=0)
    np.testing.assert_allclose(obs0, task.initial_state, atol=1e-15)
    centre = (task.target.low + task.target.high) / 2
    for joint in (info["joint_state"], inverse_kinematics(centre)):
        assert JOINT_SAMPLING_BOX.contains(joint), joint      # inside the uniform data's box
        assert joint[1] >= 0.1                                # bent knee: away from the fold q2 = 0
    assert not task.target.contains(obs0)
    X, _, _ = sample_transitions(env, 200, seed=0)
    joints = np.array([inverse_kinematics(x) for x in X])
    assert np.all(joints[:, 1] > 0)                           # one branch: no 2-to-1 averaging


# ------------------------------------------------------------------ rendering
@pytest.mark.parametrize("env_id", ALL)
def test_render_rgb_array_headless(env_id):
    env = make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for a in random_actions(env, 10, seed=0, scale=1.0):
        env.step(a)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and min(img.shape[:2]) >= 100
    assert img.std() > 1 and not np.array_equal(img, first)   # something is drawn, and it moves
    env.close()
    assert make(env_id).unwrapped.render() is None   # no render_mode: nothing drawn


# ------------------------------------------------------------------ data helpers
@pytest.mark.parametrize("env_id", ALL)
def test_sample_transitions_deterministic_and_in_domain(env_id):
    env = make(env_id)
    task = env.unwrapped.task
    X, U, Xn = sample_transitions(env, 50, seed=7)
    assert X.shape == (50, task.n_state) and U.shape == (50, task.n_action) and Xn.shape == X.shape
    assert task.state_box.contains(X).all() and task.action_box.contains(U).all()
    X2, U2, Xn2 = sample_transitions(make(env_id), 50, seed=7)
    for a, b in [(X, X2), (U, U2), (Xn, Xn2)]:
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(X, sample_transitions(env, 50, seed=8)[0])
    assert np.std(X, axis=0).min() > 0
    if env_id == VEHICLE:
        np.testing.assert_allclose(Xn, np.array([eq53(x, u) for x, u in zip(X, U)]), atol=1e-14)
    with pytest.raises(ValueError, match="n must be"):
        sample_transitions(env, 0, seed=0)


def test_chirp_experiment_dataset():
    env = make(LEG)
    data = chirp_experiment(env, duration_s=20.0, seed=0)
    n = 2000
    for key in ["Y", "Ydot", "Yddot", "tau", "q", "qdot", "qddot", "qacc_true", "U"]:
        assert data[key].shape == (n, 2), key
    assert data["X"].shape == data["X_next"].shape == (n, 4)
    assert np.abs(data["tau"]).max(axis=0) == pytest.approx([0.075, 0.028], rel=0.01)
    from na_envs.leg import forward_kinematics

    np.testing.assert_allclose(data["Y"], forward_kinematics(data["q"]), atol=1e-15)
    np.testing.assert_allclose(data["X"][1:], data["X_next"][:-1])
    # the semi-implicit Euler relation of the "acceleration" model holds for the velocities
    np.testing.assert_allclose(data["X_next"][:, 2:], data["X"][:, 2:] + data["dt"] * data["Yddot"], atol=1e-9)
    # smoothed Euler-difference accelerations follow MuJoCo's true joint accelerations
    err = np.sqrt(np.mean((data["qddot"] - data["qacc_true"]) ** 2, axis=0))
    assert np.all(err < 0.15 * np.sqrt(np.mean(data["qacc_true"] ** 2, axis=0)))
    assert env.unwrapped.task.state_box.contains(data["X"]).all()
    again = chirp_experiment(make(LEG), duration_s=20.0, seed=0)
    np.testing.assert_array_equal(again["X"], data["X"])
    other = chirp_experiment(env, duration_s=20.0, seed=1)
    assert not np.allclose(other["tau"], data["tau"])
    coarse = chirp_experiment(env, duration_s=20.0, seed=0, encoder_counts=4096)
    step = 2 * np.pi / 4096
    np.testing.assert_allclose(coarse["q"] / step, np.round(coarse["q"] / step), atol=1e-6)
    with pytest.raises(ValueError, match="Leg"):
        chirp_experiment(make(VEHICLE), duration_s=1.0)


def test_moving_average():
    x = np.arange(10.0)[:, None] ** 2
    np.testing.assert_allclose(moving_average(x, 3)[:, 0], [(a * a + (a + 1) ** 2 + (a + 2) ** 2) / 3 for a in range(8)])
    with pytest.raises(ValueError, match="odd"):
        moving_average(x, 4)


# ------------------------------------------------------------------ task data
def test_box_polytope_and_region_padding():
    box = Box([0.0, -1.0], [1.0, 1.0])
    assert box.contains([0.5, 0.0]) and not box.contains([1.5, 0.0])
    np.testing.assert_array_equal(box.contains(np.array([[0.5, 0.0], [2.0, 0.0]])), [True, False])
    H, h = box.as_polytope()
    assert Polytope(H, h).contains([1.0, 1.0]) and not Polytope(H, h).contains([1.0, 1.01])
    low, high = np.array([-1.0, -1.0, -3.0]), np.array([1.0, 1.0, 3.0])
    region = as_region(((0.0,), (0.5,)), low, high)
    np.testing.assert_array_equal(region.low, [0.0, -1.0, -3.0])
    poly = as_region(Polytope([[1.0, 0.0]], [0.2]), low, high)
    assert poly.A.shape == (1, 3) and poly.contains([0.1, 5.0, 5.0])
    with pytest.raises(ValueError, match="exceeds"):
        Box([1.0], [0.0])
    with pytest.raises(ValueError, match="region"):
        as_region("box", low, high)


def test_pendulum_declared_disturbance_bound_holds():
    """task.disturbance_bound bounds how far the disturbance moves one control step."""
    rng = np.random.default_rng(5)
    for kind in ("uniform", "bang_bang"):
        noisy = gym.make("na_envs/InvertedPendulum-v0", w_max=0.1, disturbance=kind).unwrapped
        clean = gym.make("na_envs/InvertedPendulum-v0", w_max=0.1, disturbance="none").unwrapped
        bound = noisy.task.disturbance_bound
        assert bound is not None and np.all(bound > 0)
        noisy.reset(seed=1)
        worst = np.zeros(2)
        for _ in range(50):
            x = rng.uniform([-1.0, -2.0], [1.0, 2.0])
            u = rng.uniform(-0.3, 0.3, 1)
            noisy.reset(options={"state": x})
            clean.reset(options={"state": x})
            a, *_ = noisy.step(u)
            b, *_ = clean.step(u)
            worst = np.maximum(worst, np.abs(a - b))
        assert np.all(worst <= bound + 1e-12)
        assert np.all(worst >= 0.2 * bound)     # and it is not vacuous
