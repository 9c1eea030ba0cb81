"""The automatic configuration (agents/abstraction/auto.py): its rules on tasks, its wiring into
``preset`` and ``evaluate.py``, and a foreign env it controls without tuning."""

import gymnasium
import numpy as np
import pytest

import evaluate
import na_envs
from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.auto import auto_choices, auto_config
from agents.abstraction.config import benchmark_task, preset
from agents.evaluation import initial_states, run_episode
from na_envs.base import build_task


def test_vehicle_task_gets_the_plan_and_a_free_heading():
    cfg = preset("vehicle", "auto")
    assert cfg.planning.planner == "exact" and cfg.control.tracking == "auto"
    assert (cfg.trajectory.samples, cfg.trajectory.tube, cfg.trajectory.restart) == (500, "one_step", True)
    assert cfg.planning.slice == "input" and cfg.planning.heuristic == "geodesic"
    q = cfg.control.q_weights                           # the target box spans every heading
    assert q[0] == pytest.approx(1.0) and q[1] == pytest.approx(1.0) and q[2] < 0.02
    assert cfg.data.samples == 2000 and cfg.model.hidden == (40,)   # 5 dimensions of D
    assert (cfg.control.reinit, cfg.control.tighten, cfg.control.tube) == ("always", "safety", "one_step")


def test_env_kwargs_reach_the_rules():
    """Without obstacles no cell path is planned: the identification chooses the tracking."""
    cfg = preset("vehicle", "auto", env_kwargs={"obstacles": []})
    assert cfg.planning.planner == "none" and cfg.control.tracking == "auto"
    assert cfg.model.grow_rounds == 2
    assert preset("vehicle", "auto", horizon=7).control.horizon == 7


def test_weights_measure_the_distance_in_target_widths():
    task = build_task("w", state_low=[-1.0, -10.0, -1.0], state_high=[1.0, 10.0, 1.0],
                      action_low=[-1.0], action_high=[1.0], dt=0.1, initial_state=[0.5, 0.0, 0.0],
                      target=([-0.1, -1.0, -1.0], [0.1, 1.0, 1.0]))
    q = auto_choices(task)["q_weights"]["value"]
    # Q_jj = q_j / range_j^2 = 1 / width_j^2 up to one factor: widths 0.2, 2, 2 (the last free)
    assert q == pytest.approx((1.0, 1.0, 0.01))
    Q = np.asarray(q) / np.array([2.0, 20.0, 2.0]) ** 2
    assert Q[0] / Q[1] == pytest.approx((2.0 / 0.2) ** 2)


def test_sizes_are_clipped_to_their_bounds():
    big = build_task("big", state_low=-np.ones(12), state_high=np.ones(12), action_low=-np.ones(4),
                     action_high=np.ones(4), dt=0.1, initial_state=np.zeros(12),
                     target=(-0.1 * np.ones(12), 0.1 * np.ones(12)))
    c = auto_choices(big)
    assert c["samples"]["value"] == 6400 and c["hidden"]["value"] == (64,)
    small = build_task("small", state_low=[-1.0], state_high=[1.0], action_low=[-1.0],
                       action_high=[1.0], dt=0.1, initial_state=[0.5], target=([-0.1], [0.1]))
    c = auto_choices(small)
    assert c["samples"]["value"] == 1000 and c["hidden"]["value"] == (16,)
    assert all(isinstance(v["rule"], str) and v["rule"] for v in c.values())


def test_evaluate_takes_the_auto_preset_for_every_benchmark():
    args = evaluate.parse_args(["--preset", "auto", "--benchmark", "swingup,parking", "--seeds", "1"])
    assert args.preset == "auto" and args.seeds == 1
    assert evaluate._rl_budget("auto") == "default"
    with pytest.raises(ValueError, match="unknown agent config key"):
        auto_config(benchmark_task("pendulum"), no_such_key=1)


def test_one_step_tube_needs_a_nominal_re_solved_every_step():
    env = gymnasium.make("na_envs/InvertedPendulum-v0")
    with pytest.raises(ValueError, match="reinit='always'"):
        AbstractionAgent(env, preset("pendulum", "quick", tube="one_step"))
    with pytest.raises(ValueError, match="unknown control.tube"):
        AbstractionAgent(env, preset("pendulum", "quick", reinit="always", tube="fixed"))
    with pytest.raises(ValueError, match="unknown control.terminal_cost"):
        AbstractionAgent(env, preset("pendulum", "quick", terminal_cost="dare"))


def test_auto_holds_a_foreign_pendulum_upright():
    """Gymnasium's Pendulum-v1 (not a benchmark, no preset): reach and hold upright from tilts
    up to 0.3 rad, with no violation."""
    env = na_envs.wrap(gymnasium.make("Pendulum-v1", max_episode_steps=100), dict(
        state_low=[-1.0, -4.0], state_high=[1.0, 4.0], target=([-0.1, -0.5], [0.1, 0.5]),
        initial_box=([-0.3, -0.3], [0.3, 0.3])))
    agent = AbstractionAgent(env, auto_config(env.unwrapped.task)).learn(seed=0)
    assert agent.mpc.tube == "one_step"
    # the terminal cost is the target cell's LQR cost-to-go: P solves that cell's DARE
    cell = agent.complex.locate(np.r_[agent.x_goal, agent.u_ref])
    A, B, Q, R, P = cell.A, cell.B, agent.Q, agent.R, agent.mpc.P
    dare = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q
    assert np.abs(dare).max() < 1e-8 * np.abs(P).max()
    assert agent.report["terminal_cost"].startswith("LQR cost-to-go")
    assert not np.allclose(P, 10 * Q)
    records = [run_episode(env, agent, seed=i, initial_state=x0, success_kind="reach_and_hold")
               for i, x0 in enumerate(initial_states(env, 5, seed=0))]
    assert sum(r.success for r in records) == 5 and not any(r.violation for r in records)


def test_auto_rocks_a_mountain_car_up_its_hill():
    """Gymnasium's MountainCarContinuous-v0 (na_envs/MountainCar-v0; no preset): the force cannot
    climb the hill directly, the MPC stays in the valley on the model, so the identification
    optimises a long nominal; tracked from the default start and from another start of the
    initial box (whose warm start from the offline inputs is not certified there: a cold start
    is optimised too), the car rocks: it backs up the left slope on its way to the goal."""
    env = gymnasium.make("na_envs/MountainCar-v0")
    agent = AbstractionAgent(env, auto_config(env.unwrapped.task)).learn(seed=5)
    rec = agent.report["identification"]
    assert not rec["first_tracking_on_model"]["reached"]
    assert agent.config.control.tracking == "trajectory" and agent.trajectory.status == "optimal"
    for i, x0 in enumerate(initial_states(env, 2, seed=5)):
        r = run_episode(env, agent, seed=i, initial_state=x0, success_kind="reach")
        assert r.success and not r.violation
        assert r.states[:, 0].min() < x0[0] - 0.1          # it backs up the left slope too
    env.close()


@pytest.mark.parametrize("name", ["wrapped_pendulum", "wrapped_inverted_pendulum", "reacher",
                                  "point_mass", "cartpole_balance", "cartpole_swingup",
                                  "mountain_car"])
def test_foreign_envs_are_benchmarks_with_their_tasks(name):
    from agents.suite import get_benchmark
    from na_envs.foreign import TASKS

    bench = get_benchmark(name)
    env = gymnasium.make(bench.env_id)
    task = env.unwrapped.task
    key = bench.env_id.split("/")[1].removesuffix("-v0")
    np.testing.assert_array_equal(task.state_high, TASKS[key]["state_high"])
    x, _ = env.reset(seed=0, options={"state": task.initial_state})
    np.testing.assert_allclose(x, task.initial_state, atol=1e-9)
    assert env.spec.id == bench.env_id and env.spec.max_episode_steps in (100, 300, 999, 1000)
    assert preset(name, "auto").data.samples == auto_choices(task)["samples"]["value"]
    env.close()


def test_evaluate_points_a_benchmark_without_a_preset_to_auto(capsys):
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--benchmark", "point_mass"])
    assert "auto" in capsys.readouterr().err
