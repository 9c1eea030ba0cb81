"""Labelling of initial / target / barrier cells on refined and unrefined complexes."""
from dataclasses import dataclass

import numpy as np
import pytest

from agents.abstraction.planning.automaton import WeightedAutomaton
from agents.abstraction.planning.costs import CachedCost, GeometricCost
from agents.abstraction.cells.labels import (
    InitialInObstacleError, LabellingError, TargetInObstacleError, label_cells)
from agents.abstraction.model.network import ReLUNetwork
from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.planning.search import shortest_path


@dataclass(frozen=True)
class Box:  # the as_polytope() protocol of na_envs.task.Box, without importing na_envs
    low: np.ndarray
    high: np.ndarray

    def as_polytope(self):
        n = len(self.low)
        return np.vstack([np.eye(n), -np.eye(n)]), np.r_[self.high, -np.asarray(self.low)]

    def contains(self, x, strict=0.0):
        x = np.atleast_2d(x)
        return np.all((x > np.asarray(self.low) + strict) & (x < np.asarray(self.high) - strict), axis=1)


@dataclass
class Task:
    initial_state: np.ndarray
    target: Box
    obstacles: tuple


OBST = Box(np.array([-0.3, -0.6]), np.array([0.3, 0.6]))
TARGET = Box(np.array([0.6, -0.3]), np.array([1.0, 0.3]))
TASK = Task(np.array([-0.8, 0.0]), TARGET, (OBST,))


def net(seed, neurons=5):
    rng = np.random.default_rng(seed)
    return ReLUNetwork([rng.normal(size=(neurons, 3)), rng.normal(size=(2, neurons))],
                       [rng.uniform(-0.5, 0.5, neurons), np.zeros(2)], 2, 1)


def complex_(seed, refined, neurons=5):
    regions = [TARGET, OBST] if refined else None
    return CellComplex(net(seed, neurons), -np.ones(3), np.ones(3), regions=regions)


def free_start(cx):
    """A state whose cell (at u = 0) does not meet the obstacle (for unrefined complexes)."""
    H, h = OBST.as_polytope()
    for z in samples(500, seed=7):
        if not cx.cell_meets(cx.cell_at(np.r_[z[:2], 0.0]), H, h):
            return z[:2]
    raise AssertionError("no free start cell")


def samples(n=400, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 3))


@pytest.mark.parametrize("seed", range(3))
def test_refined_labels_are_exact(seed):
    cx = complex_(seed, refined=True)
    lab = label_cells(cx, TASK)
    assert lab.target_index == 0 and lab.obstacle_index == [1]
    for z in samples(seed=seed):
        cell = cx.cell_at(z)
        x = z[:2]
        if OBST.contains(x, 1e-6)[0]:
            assert lab.is_barrier(cell)
        if TARGET.contains(x, 1e-6)[0]:
            assert lab.is_target(cell)
        if not OBST.contains(x, -1e-6)[0]:  # outside the closed obstacle
            assert not lab.is_barrier(cell)
        if not TARGET.contains(x, -1e-6)[0]:
            assert not lab.is_target(cell)


@pytest.mark.parametrize("seed", range(3))
def test_unrefined_barrier_is_conservative_and_target_inside(seed):
    cx = complex_(seed, refined=False, neurons=12)
    x0 = free_start(cx)
    inside = label_cells(cx, TASK, initial_state=x0)
    meets = label_cells(cx, TASK, initial_state=x0, target_rule="meets")
    assert inside.target_index is None and inside.obstacle_index == [None]
    Ht, ht = TARGET.as_polytope()
    for z in samples(seed=seed):
        cell = cx.cell_at(z)
        if OBST.contains(z[:2], 1e-6)[0]:
            assert inside.is_barrier(cell)           # every cell meeting the obstacle is a barrier
        if TARGET.contains(z[:2], 1e-6)[0] and not inside.is_barrier(cell):
            assert meets.is_target(cell)
        if inside.is_target(cell):
            assert meets.is_target(cell)
            H = np.hstack([Ht, np.zeros((4, 1))])   # footprint inside the target: support <= h
            assert np.all(cell.polytope.support(H) <= ht + 1e-6)


def test_initial_cell_and_input_choice():
    cx = complex_(0, refined=True)
    lab = label_cells(cx, TASK)
    z0 = np.r_[TASK.initial_state, 0.0]  # default input: centre of U = [-1, 1]
    assert lab.initial.key == cx.cell_at(z0).key
    assert lab.initial.polytope.contains(z0, tol=1e-9)
    lab2 = label_cells(cx, TASK, initial_input=[0.9])
    assert lab2.initial.key == cx.cell_at(np.r_[TASK.initial_state, 0.9]).key
    assert "initial" in lab.labels_of(lab.initial) and "barrier" not in lab.labels_of(lab.initial)
    with pytest.raises(ValueError, match="initial input"):
        label_cells(cx, TASK, initial_input=[0.0, 0.0])


def test_target_inside_obstacle_raises_naming_both():
    cx = complex_(0, refined=True)
    small = Box(np.array([-0.1, -0.1]), np.array([0.1, 0.1]))
    with pytest.raises(TargetInObstacleError, match=r"target region .* inside obstacle 0"):
        label_cells(cx, TASK, target=small)
    assert issubclass(TargetInObstacleError, ValueError)
    # partly overlapping is fine: the overlapping cells are barriers, not targets
    overlap = Box(np.array([0.0, -0.1]), np.array([0.8, 0.1]))
    lab = label_cells(cx, TASK, target=overlap, target_rule="meets")
    cell = cx.cell_at([0.1, 0.0, 0.0])
    assert lab.is_barrier(cell) and not lab.is_target(cell)
    with pytest.raises(LabellingError, match="no interior"):
        label_cells(cx, TASK, target=Box(np.array([2.0, 2.0]), np.array([3.0, 3.0])))


def test_initial_state_in_obstacle_or_barrier_cell_raises():
    cx = complex_(1, refined=False, neurons=12)
    with pytest.raises(InitialInObstacleError, match=r"x0=\[0.0, 0.0\] lies inside obstacle 0"):
        label_cells(cx, TASK, initial_state=[0.0, 0.0])
    # outside the obstacle, but in an unrefined cell whose footprint meets it
    lab = label_cells(cx, TASK, initial_state=free_start(cx))
    near = next(z for z in samples(2000) if not OBST.contains(z[:2], -1e-3)[0]
                and lab.is_barrier(cx.cell_at(np.r_[z[:2], 0.0])))
    with pytest.raises(InitialInObstacleError, match="barrier cell .* meets obstacle 0"):
        label_cells(cx, TASK, initial_state=near[:2])


def test_bad_regions_raise():
    cx = complex_(0, refined=False)
    with pytest.raises(ValueError, match="target"):
        label_cells(cx, TASK, target=(np.eye(3), np.ones(3)))
    with pytest.raises(ValueError, match="initial state"):
        label_cells(cx, TASK, initial_state=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="target_rule"):
        label_cells(cx, TASK, target_rule="touches")


@pytest.mark.parametrize("seed", range(3))
def test_plan_on_refined_complex_avoids_obstacle(seed):
    cx = complex_(seed, refined=True)
    lab = label_cells(cx, TASK)
    cost = CachedCost(GeometricCost(2))
    plan = shortest_path(cx, lab.initial, lab.is_target, lab.is_barrier, cost)
    assert plan.reached
    assert not any(lab.is_barrier(c) for c in plan.cells)
    assert lab.is_target(plan.cells[-1])
    assert TARGET.contains(plan.cells[-1].centre[:2])[0]
    aut = WeightedAutomaton.from_exploration(cx, cost, lab, meta=lab.describe())
    assert aut.keys_with("initial") == [lab.initial.key]
    assert "target" in aut.cells[plan.keys[-1]].labels
    assert not any("barrier" in aut.cells[k].labels for k in plan.keys)
    assert WeightedAutomaton.from_json(aut.to_json()) == aut


@pytest.mark.parametrize("seed", range(2))
def test_refined_labels_exact_with_flush_and_shared_faces(seed):
    """An obstacle flush with the target (right face on the target's left face) and a second
    obstacle sharing its face planes: the labels stay exact (region bits keep their own faces even
    where faces coincide) and the target is reached through the coincident face."""
    flush = Box(np.array([-0.3, 0.3]), np.array([0.6, 0.8]))      # right face x = 0.6 = target's left
    mirror = Box(np.array([-0.3, -0.8]), np.array([0.6, -0.3]))    # shares x = -0.3 and x = 0.6
    task = Task(np.array([-0.8, 0.0]), TARGET, (flush, mirror))
    cx = CellComplex(net(seed), -np.ones(3), np.ones(3), regions=[TARGET, flush, mirror])
    assert cx.plane_groups
    lab = label_cells(cx, task)
    assert lab.target_index == 0 and lab.obstacle_index == [1, 2]
    for z in samples(seed=seed):
        cell, x = cx.cell_at(z), z[:2]
        in_obs = any(o.contains(x, 1e-6)[0] for o in (flush, mirror))
        out_obs = all(not o.contains(x, -1e-6)[0] for o in (flush, mirror))
        assert (not in_obs or lab.is_barrier(cell)) and (not out_obs or not lab.is_barrier(cell))
        if TARGET.contains(x, 1e-6)[0]:
            assert lab.is_target(cell)
        if not TARGET.contains(x, -1e-6)[0]:
            assert not lab.is_target(cell)
    plan = shortest_path(cx, lab.initial, lab.is_target, lab.is_barrier, GeometricCost(2))
    assert plan.status == "reached"
