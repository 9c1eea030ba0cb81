"""Seeded vehicle layouts and their planner-independent kinematic check (na_envs.layouts)."""
import gymnasium
import numpy as np
import pytest

import na_envs  # noqa: F401
from na_envs.layouts import env_kwargs, kinematic_search, maze_layout, replay, vehicle_layout


@pytest.mark.parametrize("k", [1, 4])
def test_layout_is_seeded_feasible_and_fits_the_env(k):
    a, b = vehicle_layout(k, 3), vehicle_layout(k, 3)
    assert a["obstacles"] == b["obstacles"] and len(a["obstacles"]) == k
    assert a["check"]["feasible"] and replay(a["check"]["inputs"], a["obstacles"])
    env = gymnasium.make("na_envs/Vehicle-v0", **env_kwargs(a))
    assert len(env.unwrapped.task.obstacles) == k
    # the check's inputs drive the real env into the target without a violation
    env.reset(options={"state": np.array([-2.0, 0.0, 0.0])})
    for u in a["check"]["inputs"]:
        _, _, terminated, _, info = env.step(np.array(u))
        if terminated:
            break
    assert terminated and info["is_success"]


def test_walled_off_target_is_infeasible_and_maze_has_walls():
    wall = [[[1.0, -2.5], [1.2, 2.5]]]
    assert not kinematic_search(wall)["feasible"]
    m = maze_layout(0)
    assert len(m["obstacles"]) == 6 and m["check"]["feasible"]


def test_bad_layout_arguments():
    with pytest.raises(ValueError, match="k must be an int >= 1"):
        vehicle_layout(0)
    with pytest.raises(ValueError, match="min_gap"):
        vehicle_layout(2, min_gap=0)
