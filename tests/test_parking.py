"""Tests of na_envs/Parking-v0 (issue 8): highway-env parking behind the na_envs conventions."""

import gymnasium as gym
import numpy as np
import pytest

import na_envs  # noqa: F401  (registers the envs)
import test_envs as env_checks   # the generic env checks, run here on the parking env
from na_envs.data import sample_transitions

PARKING = "na_envs/Parking-v0"
SUBSTEPS, SIM_DT = 3, 1.0 / 15


def make(**kwargs):
    return gym.make(PARKING, **kwargs)


def bicycle_reference(state, u, substeps=SUBSTEPS, dt=SIM_DT, half_length=2.5):
    """Independent re-statement of highway-env's Vehicle.step (kinematic bicycle, Euler)."""
    x, y, th, v = state
    a, delta = u
    beta = np.arctan(0.5 * np.tan(delta))
    for _ in range(substeps):
        x, y = x + v * np.cos(th + beta) * dt, y + v * np.sin(th + beta) * dt
        th = th + v * np.sin(beta) / half_length * dt
        v = v + a * dt
    return np.array([x, y, th, v])


def footprint(x, length=5.0, width=2.0):
    from highway_env.vehicle.objects import Obstacle

    probe = Obstacle(None, x[:2], heading=x[2])
    probe.LENGTH, probe.WIDTH = length, width
    return probe.polygon()


def touches_parked_car(env, x):
    from highway_env.utils import are_polygons_intersecting

    hw = env.unwrapped.highway_env
    ego = footprint(x)
    return any(are_polygons_intersecting(ego, v.polygon(), np.zeros(2), np.zeros(2))[0]
               for v in hw.road.vehicles[1:])


def path_follower(x, radius=6.0, goal_x=2.0, y0=1.5):
    """A hand-made controller: aisle line y = y0, quarter arc of ``radius``, line x = goal_x."""
    px, py, th, v = x
    cx, cy = goal_x - radius, y0 + radius
    if px < cx:
        psi, e, kappa = 0.0, py - y0, 0.0
    elif py > cy:
        psi, e, kappa = np.pi / 2, goal_x - px, 0.0
    else:
        d = np.array([px - cx, py - cy])
        psi, e, kappa = np.arctan2(d[1], d[0]) + np.pi / 2, radius - np.linalg.norm(d), 1 / radius
    delta_ff = np.arctan(2 * np.tan(np.arcsin(2.5 * kappa)))
    beta = np.arctan(0.5 * np.tan(delta_ff))
    err = np.angle(np.exp(1j * (psi - th - beta)))
    steer = np.clip(delta_ff + 1.5 * err - 0.6 * e, -np.pi / 4, np.pi / 4)
    return np.array([np.clip(4 * ((1.5 if py < 12.5 else 0.0) - v), -5, 5), steer])


# ------------------------------------------------------------------ the generic env checks
@pytest.mark.parametrize("check", [
    env_checks.test_env_checkers_pass, env_checks.test_reset_state_round_trip,
    env_checks.test_bad_reset_states_raise,
    env_checks.test_bad_actions_raise_and_out_of_box_actions_are_clipped,
    env_checks.test_render_rgb_array_headless,
    env_checks.test_sample_transitions_deterministic_and_in_domain,
], ids=lambda f: f.__name__)
def test_generic_env_checks(check):
    check(PARKING)


def test_seeded_determinism_and_fixed_scene():
    env_checks.test_seeded_determinism(PARKING, {})
    scenes = []
    for seed in (0, 1):
        env = make()
        env.reset(seed=seed)
        hw = env.unwrapped.highway_env
        scenes.append(np.array([[*v.position, v.heading] for v in hw.road.vehicles[1:]]
                               + [[*hw.vehicle.goal.position, hw.vehicle.goal.heading]]))
    np.testing.assert_array_equal(scenes[0], scenes[1])     # highway-env draws nothing
    np.testing.assert_allclose(scenes[0], [[-2, 14, np.pi / 2], [6, 14, np.pi / 2], [2, 14, np.pi / 2]])


def test_import_na_envs_does_not_import_highway_env():
    code = ("import sys, gymnasium, na_envs; assert 'highway_env' not in sys.modules; "
            "env = gymnasium.make('na_envs/Parking-v0'); env.reset(seed=0); "
            "assert 'highway_env' in sys.modules; "
            "assert not [m for m in sys.modules if m.split('.')[0] == 'agents']; print('ok')")
    env_checks.assert_prints_ok_in_a_fresh_process(code)


# ------------------------------------------------------------------ task data
def test_task_data_matches_highway_env():
    env = make()
    task, hw = env.unwrapped.task, env.unwrapped.highway_env
    np.testing.assert_array_equal(task.action_low, [-5.0, -np.pi / 4])
    np.testing.assert_array_equal(task.action_high, [5.0, np.pi / 4])
    assert hw.action_type.acceleration_range == (-5.0, 5.0)
    assert task.dt == pytest.approx(1 / hw.config["policy_frequency"]) == pytest.approx(0.2)
    goal = hw.vehicle.goal
    assert task.target.contains(np.r_[goal.position, goal.heading, 0.0])
    assert not task.target.contains(task.initial_state)
    assert task.state_box.contains(task.initial_state) and task.initial_box.contains(task.initial_state)
    starts = np.array([env.reset(seed=s)[0] for s in range(10)])
    assert task.initial_box.contains(starts).all() and np.ptp(starts[:, 0]) > 0.1
    for region in (task.target, task.initial_box):   # no obstacle box meets the target or starts
        corners = np.array(np.meshgrid(*zip(region.low, region.high))).reshape(4, -1).T
        assert not any(o.contains(c) for o in task.obstacles for c in corners)
    assert len(task.obstacles) == 10 and all(o.dim == 4 for o in task.obstacles)   # 2 cars x 5


def test_no_two_region_boxes_share_a_face_plane_inside_the_domain():
    """The cell complex cuts along every face; shared planes would join bits (see module doc)."""
    task = make().unwrapped.task
    faces = set()
    for region in (task.target, *task.obstacles):
        for j in range(4):
            for value in (region.low[j], region.high[j]):
                if task.state_low[j] < value < task.state_high[j]:      # not a domain wall
                    key = (j, round(float(value), 9))
                    assert key not in faces, key
                    faces.add(key)
    tight = make(face_margin=0.0).unwrapped.task       # the mirror-image cars do share planes
    half = len(tight.obstacles) // 2
    assert tight.obstacles[1].low[1] == tight.obstacles[1 + half].low[1]
    with pytest.raises(ValueError, match="face_margin"):
        make(face_margin=-1.0)


def test_max_half_extents_equals_brute_force():
    from na_envs.parking import max_half_extents

    rng = np.random.default_rng(0)
    for _ in range(20):
        lo = rng.uniform(-4, 4)
        hi = lo + rng.uniform(0, 3)
        t = np.linspace(lo, hi, 20001)
        hx, hy = max_half_extents(5.0, 2.0, lo, hi)
        assert hx == pytest.approx(np.max(2.5 * np.abs(np.cos(t)) + np.abs(np.sin(t))), abs=1e-7)
        assert hy == pytest.approx(np.max(2.5 * np.abs(np.sin(t)) + np.abs(np.cos(t))), abs=1e-7)
        assert hx <= np.hypot(2.5, 1.0) + 1e-12
    with pytest.raises(ValueError, match="empty"):
        max_half_extents(5.0, 2.0, 1.0, 0.0)


def test_obstacle_boxes_are_conservative_and_not_vacuous():
    env = make()
    task = env.unwrapped.task
    X = task.state_box.sample(np.random.default_rng(1), 3000)
    inside = np.array([any(o.contains(x) for o in task.obstacles) for x in X])
    touching = np.array([touches_parked_car(env, x) for x in X])
    assert touching.any() and not np.any(touching & ~inside)   # touching => inside a box
    assert np.any(inside & ~touching)                          # the boxes are conservative


def test_finer_heading_slices_are_less_conservative():
    """The default slices subdivide the low-heading slice of the two edges pi/2 -+ 0.3: every box
    lies in a coarse one (no margins), and at the mouth of the spot, turning in, fewer free
    states are inside a box (both conservative)."""
    from na_envs.task import Box

    coarse_edges = (np.pi / 2 - 0.3, np.pi / 2 + 0.3)
    fine = make(face_margin=0.0).unwrapped.task.obstacles
    coarse = make(face_margin=0.0, heading_slices=coarse_edges).unwrapped.task.obstacles
    assert len(fine) > len(coarse)
    for b in fine:
        assert any(np.all(b.low >= c.low - 1e-12) and np.all(b.high <= c.high + 1e-12) for c in coarse)
    rng = np.random.default_rng(3)
    env = make()
    X = Box([0.0, 9.0, np.pi / 2 - 0.9, -1.0], [4.0, 12.0, np.pi / 2 - 0.3, 1.0]).sample(rng, 2000)
    touching = np.array([touches_parked_car(env, x) for x in X])
    spurious = {}
    for name, edges in (("default", None), ("coarse", coarse_edges)):
        task = (make() if edges is None else make(heading_slices=edges)).unwrapped.task
        inside = np.array([any(o.contains(x) for o in task.obstacles) for x in X])
        assert not np.any(touching & ~inside)
        spurious[name] = int(np.sum(inside & ~touching))
    assert spurious["default"] < spurious["coarse"], spurious


# ------------------------------------------------------------------ physics
def test_step_is_highway_env_bicycle_from_the_placed_state():
    env = make(terminate_on_violation=False)
    rng = np.random.default_rng(2)
    for _ in range(10):
        x = env.unwrapped.task.state_box.sample(rng)
        u = rng.uniform(env.unwrapped.task.action_low, env.unwrapped.task.action_high)
        obs, _ = env.reset(options={"state": x})
        np.testing.assert_array_equal(obs, x)
        obs, *_ = env.step(u)
        np.testing.assert_allclose(obs, bicycle_reference(x, u), rtol=0, atol=1e-12)


def test_collisions_from_highway_env_and_from_the_boxes():
    env = make()
    env.reset(options={"state": [-0.5, 12.0, np.pi / 2, 0.0]})       # overlaps the left car
    _, r, term, _, info = env.step([0.0, 0.0])
    assert info["crashed"] and info["violation"] == "collision" and term and r < -9
    env.reset(options={"state": [0.5, 10.0, np.pi / 2, 0.0]})        # in a box, 0.5 m clear
    _, _, term, _, info = env.step([0.0, 0.0])
    assert not info["crashed"] and info["violation"] == "collision" and term
    env.reset(options={"state": [2.0, 13.0, np.pi / 2, 0.0]})        # in the spot: free
    _, _, term, _, info = env.step([0.0, 0.0])
    assert not info["crashed"] and info["violation"] is None and info["is_success"] and term


def test_crash_physics_option_keeps_highway_env_crash_response_and_reset_restores_the_scene():
    soft, hard = make(terminate_on_violation=False), make(crash_physics=True, terminate_on_violation=False)
    x = [-0.5, 9.5, np.pi / 2, 2.0]          # driving into the left car
    for env in (soft, hard):
        env.reset(options={"state": x})
        for _ in range(3):
            _, _, _, _, info = env.step([0.0, 0.0])
        assert info["crashed"]
    assert soft.unwrapped.highway_env.vehicle.crashed is False
    assert hard.unwrapped.highway_env.vehicle.crashed
    assert not np.allclose(soft.unwrapped._get_state(), hard.unwrapped._get_state())
    free = np.array([-4.0, 2.0, 0.0, 1.0])
    hard.reset(options={"state": free})     # crash flag, impact and the pushed cars are reset
    np.testing.assert_array_equal(hard.unwrapped.highway_env.road.vehicles[1].position, [-2.0, 14.0])
    obs, *_ = hard.step([1.0, 0.5])
    np.testing.assert_allclose(obs, bicycle_reference(free, (1.0, 0.5)), atol=1e-12)


def test_a_hand_made_path_follower_parks_without_violation():
    env = make()
    for seed in range(3):
        x, _ = env.reset(seed=seed)
        for _ in range(100):
            x, _, term, _, info = env.step(path_follower(x))
            if term:
                break
        assert info["is_success"] and info["violation"] is None, (seed, x)


def test_transitions_follow_the_bicycle_model():
    env = make()
    X, U, Xn = sample_transitions(env, 40, seed=3)
    np.testing.assert_allclose(Xn, [bicycle_reference(x, u) for x, u in zip(X, U)], atol=1e-12)


def test_bad_kwargs_raise():
    with pytest.raises(ValueError, match="multiple"):
        make(policy_frequency=4)
    with pytest.raises(ValueError, match="positive integer"):
        make(policy_frequency=0)
    with pytest.raises(ValueError, match="spot"):
        make(goal_spot=("a", "b", 99))
    with pytest.raises(ValueError, match="target_tolerance"):
        make(target_tolerance=(0.5, 0.5, 0.0, 1.0))
    with pytest.raises(ValueError, match="2 pi"):
        make(state_low=(-6, -1, -4, -2), state_high=(5, 17, 3, 2))
    env = make(policy_frequency=15)
    assert env.unwrapped.task.dt == pytest.approx(1 / 15)
