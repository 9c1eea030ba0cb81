"""Guided BCO (Alg. 1 on d + V), certified multi-bit moves, the geodesic heuristic, failed plans
in the agent's report, and the seeded vehicle layouts."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from agents.abstraction.agent import AbstractionAgent
from agents.abstraction.cells.labels import label_cells
from agents.abstraction.planning.bco import bco_plan, guided_bco_plan
from agents.abstraction.planning.costs import GeometricCost
from agents.abstraction.planning.geodesic import GeodesicHeuristic, plane_boxes, segment_free
from agents.abstraction.planning.moves import candidate_cells, move_distance
from agents.abstraction.planning.plan import Plan
from agents.abstraction.planning.search import shortest_path
from na_envs.task import Box
from tests.test_planner import (AsymmetricCost, assert_valid, exact_optimum, full_graph, labelled,
                                make_complex, random_complex)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("n_max", [1, 2])
@pytest.mark.parametrize("cost_kind", ["geometric", "asymmetric"])
def test_guided_bco_equals_the_exact_optimum_on_enumerated_graphs(seed, n_max, cost_kind):
    cx = random_complex(seed)
    cells, start, targets, barrier = labelled(cx, seed)
    cost = GeometricCost(2) if cost_kind == "geometric" else AsymmetricCost(2)
    opt = exact_optimum(full_graph(cells, barrier, cost, n_max), start, targets)
    by_key = {c.key: c for c in cells}
    plan = guided_bco_plan(cx, start, targets, barrier, cost, n_max, candidates="flips",
                           target_cells=[by_key[k] for k in targets])
    if math.isinf(opt):
        assert plan.status == "unreachable" and math.isinf(plan.total_cost)
        return
    assert plan.reached and plan.method == "bco+cost-to-go"
    assert plan.total_cost == pytest.approx(opt)
    assert_valid(plan, cx, start, targets, barrier, n_max, cost)
    exact = shortest_path(cx, start, targets, barrier, cost, n_max, candidates="flips")
    assert exact.total_cost == pytest.approx(plan.total_cost)
    # the guided walk never does worse than Alg. 1 as printed
    printed = bco_plan(cx, start, targets, barrier, cost, n_max, max_steps=200)
    assert not printed.reached or printed.total_cost >= plan.total_cost - 1e-9


def test_guided_bco_with_a_start_heuristic_stops_early_and_stays_optimal():
    cx = random_complex(7, neurons=8)
    cells, start, targets, barrier = labelled(cx, 7, p_barrier=0.1)
    cost = GeometricCost(2)
    opt = exact_optimum(full_graph(cells, barrier, cost, 1), start, targets)
    by_key = {c.key: c for c in cells}
    seeds = [by_key[k] for k in targets]
    full = guided_bco_plan(cx, start, targets, barrier, cost, 1, target_cells=seeds)
    early = guided_bco_plan(cx, start, targets, barrier, cost, 1, target_cells=seeds, start_heuristic=cost)
    assert full.total_cost == pytest.approx(opt) and early.total_cost == pytest.approx(opt)
    assert early.expanded <= full.expanded


def test_a_failed_bco_walk_has_no_path_cost():
    cx = random_complex(1)
    cells, start, targets, barrier = labelled(cx, 1)
    plan = bco_plan(cx, start, targets, barrier, GeometricCost(2), 1, max_steps=1)
    if not plan.reached:
        assert math.isinf(plan.total_cost) and "not a path cost" in plan.reason
        assert math.isinf(Plan.from_dict(plan.to_dict()).total_cost)


def _obstacle_complex():
    """(x, y, u) in [0, 2]^2 x [-1, 1], cut by x = 1.5 and y = 1 (two neurons) and refined by a thin
    obstacle box [0.9, 1.1] x [0.6, 1.4] and a target box at the top right: from the start cell
    (x < 0.9, 0.6 < y < 1) the cell beyond the obstacle is two flips (its two x faces) away."""
    obstacle = (np.vstack([np.eye(2), -np.eye(2)]), np.array([1.1, 1.4, -0.9, -0.6]))
    target = (np.vstack([np.eye(2), -np.eye(2)]), np.array([2.0, 2.0, -1.6, -1.6]))
    cx = make_complex([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [-1.5, -1.0], [0, 0, -1], [2, 2, 1], 2,
                      regions=[target, obstacle])
    labels = label_cells(cx, initial_state=[0.2, 0.8], initial_input=[0.0], target=target,
                         obstacles=[obstacle])
    return cx, labels


def test_an_n_max_2_move_through_an_obstacle_is_refused():
    cx, labels = _obstacle_complex()
    start = labels.initial
    free = lambda c: not labels.is_barrier(c)  # noqa: E731
    raw = [c for c in candidate_cells(cx, start, 2, "flips") if not labels.is_barrier(c)]
    certified = list(candidate_cells(cx, start, 2, "flips", free, certify=labels.segment_free))
    crossing = [c for c in raw if not labels.segment_free(start, c)]
    assert crossing, "the layout must offer a 2-bit flip across the obstacle"
    assert all(c.key not in {d.key for d in certified} for c in crossing)
    assert all(labels.segment_free(start, c) or move_distance(cx, start, c) <= 1 for c in certified)
    for planner in (shortest_path, bco_plan):
        plan = planner(cx, start, labels.is_target, labels.is_barrier, GeometricCost(2), 2,
                       candidates="flips", certify=labels.segment_free)
        cells = [cx.cell(np.array([ch == "1" for ch in k])) for k in plan.keys]
        assert all(labels.segment_free(a, b) for a, b in zip(cells, cells[1:]))


def test_segment_free_against_a_box():
    cx, labels = _obstacle_complex()
    assert not labels.segment_free(np.array([0.2, 0.2, 0.0]), np.array([1.8, 1.2, 0.0]))
    assert labels.segment_free(np.array([0.2, 0.2, 0.0]), np.array([1.8, 0.2, 0.0]))
    assert labels.segment_free(np.array([0.2, 0.6, 0.0]), np.array([1.8, 0.6, 0.0]))  # along a face
    assert not labels.segment_free(np.array([0.2, 0.8, 0.0]), np.array([1.3, 0.8, 0.0]))


def test_geodesic_heuristic_is_the_shortest_free_path_and_consistent():
    pi = np.pi
    boxes = plane_boxes([Box([-0.5, -1, -pi / 2], [0.5, 1, pi / 2]), Box([-2, -2, 0], [-1.5, -1.5, 1])],
                        (0, 1), [-2.5, -2.5, -pi / 2], [2.5, 2.5, pi / 2])
    assert boxes.shape == (1, 4)            # the second box spans only part of theta: left out
    h = GeodesicHeuristic(GeometricCost(3, dims=(0, 1)), [1.6, -0.3], [2.2, 0.3], boxes)
    around = math.hypot(1.5, 1.0) + 1.0 + math.hypot(1.1, 0.7)
    assert h.distance([-2.0, 0.0]) == pytest.approx(around)
    assert h.distance([2.0, 0.0]) == 0.0 and h.distance([1.0, 0.0]) == pytest.approx(0.6)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2.5, 2.5, (300, 2))
    pts = pts[~((np.abs(pts[:, 0]) < 0.5) & (np.abs(pts[:, 1]) < 1.0))]
    for a, b in zip(pts[::2], pts[1::2]):
        assert h.distance(a) >= math.dist(a, np.clip(a, [1.6, -0.3], [2.2, 0.3])) - 1e-9
        if segment_free(a, b, boxes):
            assert h.distance(a) <= math.dist(a, b) + h.distance(b) + 1e-9


def test_geodesic_heuristic_with_a_heading_is_admissible_and_consistent():
    """A cost measuring (x, y, heading): the plane's geodesic combined with the heading's distance
    to the target interval, h = hypot(V_X, r)."""
    pi = np.pi
    boxes = plane_boxes([Box([-0.5, -1, -pi], [0.5, 1, pi])], (0, 1), [-2.5, -2.5, -pi], [2.5, 2.5, pi])
    lo, hi = [1.6, -0.3, 1.0], [2.2, 0.3, 1.5]
    h = GeodesicHeuristic(GeometricCost(3, dims=(0, 1, 2)), lo, hi, boxes)
    plane = GeodesicHeuristic(GeometricCost(3, dims=(0, 1)), lo[:2], hi[:2], boxes)
    assert h.distance([-2.0, 0.0, 0.0]) == pytest.approx(math.hypot(plane.distance([-2.0, 0.0]), 1.0))
    assert h.distance([2.0, 0.0, 1.2]) == 0.0 and h.distance([2.0, 0.0, 2.0]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="3 coordinates"):
        h.distance([0.0, 0.0])
    rng = np.random.default_rng(1)
    pts = rng.uniform([-2.5, -2.5, -pi], [2.5, 2.5, pi], (400, 3))
    pts = pts[~((np.abs(pts[:, 0]) < 0.5) & (np.abs(pts[:, 1]) < 1.0))]
    for a, b in zip(pts[::2], pts[1::2]):
        assert h.distance(a) >= math.dist(a, np.clip(a, lo, hi)) - 1e-9       # admissible
        if segment_free(a, b, boxes):
            assert h.distance(a) <= math.dist(a, b) + h.distance(b) + 1e-9   # consistent


def test_wall_to_the_border_is_not_passed_along_the_border():
    pi = np.pi
    wall = Box([-0.1, -2.5, -pi / 2], [0.1, 1.5, pi / 2])       # open only above y = 1.5
    boxes = plane_boxes([wall], (0, 1), [-2.5, -2.5, -pi / 2], [2.5, 2.5, pi / 2])
    h = GeodesicHeuristic(GeometricCost(3, dims=(0, 1)), [1.6, -2.4], [2.2, -2.0], boxes)
    assert h.distance([-2.0, -2.2]) > 2 * 3.5                   # up to y = 1.5 and back down


def _agent_with(planner, bco, exact):
    cfg = SimpleNamespace(planning=SimpleNamespace(planner=planner, slice="input"),
                          control=SimpleNamespace(tracking="waypoints"))
    cells = SimpleNamespace(cells=lambda: [1, 2, 3])
    agent = AbstractionAgent.__new__(AbstractionAgent)
    agent.config, agent.plan, agent.bco, agent.guided = cfg, exact, bco, None
    agent.plan_complex = agent.complex = cells
    return agent


def test_a_failed_bco_is_the_agents_active_plan_and_is_reported_as_failed():
    exact = Plan(["0", "1"], [1.0], 1.0, "reached", "ok")
    bco = Plan(["0", "1"], [0.5], math.inf, "stalled", "stalled at 1")
    agent = _agent_with("bco", bco, exact)
    assert agent.active_plan is bco                 # not swapped for the exact plan
    summary = agent._plan_summary()
    assert summary["active"]["status"] == "stalled" and math.isinf(summary["active"]["cost"])
    assert summary["tracking"] == "target (the bco plan stalled)"
    assert summary["exact"]["status"] == "reached"
    assert _agent_with("exact", bco, exact)._plan_summary()["tracking"] == "waypoints"


def test_unknown_planner_is_refused():
    import gymnasium

    import na_envs  # noqa: F401
    from agents.abstraction.config import preset

    env = gymnasium.make("na_envs/Vehicle-v0")
    with pytest.raises(ValueError, match="planner 'astar'"):
        AbstractionAgent(env, preset("vehicle", "quick", planning={"planner": "astar"}))
    with pytest.raises(ValueError, match="slice 'x'"):
        AbstractionAgent(env, preset("vehicle", "quick", planning={"slice": "x"}))
