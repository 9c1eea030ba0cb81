"""Weighted automaton (Def. 14): built from a planner's exploration, lossless JSON, networkx."""
import math

import networkx as nx
import numpy as np
import pytest

from agents.abstraction.planning.automaton import WeightedAutomaton
from agents.abstraction.planning.costs import CachedCost, GeometricCost
from agents.abstraction.model.network import ReLUNetwork
from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.planning.search import shortest_path


def explored(seed=0):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(6, 3))
    net = ReLUNetwork([W, rng.normal(size=(2, 6))], [rng.uniform(-0.5, 0.5, 6), np.zeros(2)], 2, 1)
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    cells = sorted(cx.enumerate(), key=lambda c: c.key)
    start, target = cells[0], cells[-1]
    cost = CachedCost(GeometricCost(2))
    plan = shortest_path(cx, start, {target.key}, None, cost)
    labels = lambda c: (["initial"] if c.key == start.key else []) + (["target"] if c.key == target.key else [])
    return cx, cost, plan, labels, start, target


def test_from_exploration_holds_every_weighed_edge():
    cx, cost, plan, labels, start, target = explored()
    aut = WeightedAutomaton.from_exploration(cx, cost, labels)
    assert len(aut.transitions) == len(cost) > 0
    for (a, b), w in cost.weights().items():
        assert aut.transitions[(a, b)].weight == w
    assert aut.keys_with("initial") == [start.key]
    assert set(plan.keys) <= set(aut.cells)
    for a, b in zip(plan.keys, plan.keys[1:]):
        assert (a, b) in aut.transitions
    cell = cx.cell(start.pattern)
    np.testing.assert_array_equal(aut.cells[start.key].data["centre"], cell.centre)
    np.testing.assert_array_equal(aut.cells[start.key].data["A"], cell.A)


def test_json_round_trip_is_lossless(tmp_path):
    cx, cost, plan, labels, start, target = explored(1)
    aut = WeightedAutomaton.from_exploration(cx, cost, labels, meta={"n_max": 1, "cost": "geometric"})
    a, b = plan.keys[0], plan.keys[1]
    aut.set_controller(a, b, {"K_e": np.random.default_rng(0).normal(size=(1, 2)), "gamma": 8.0,
                              "horizon": 10, "feasible": True, "note": None, "bounds": (0.1, math.inf)})
    aut.add_transition(b, a, math.inf)
    path = tmp_path / "aut.json"
    text = aut.to_json(path)
    for back in (WeightedAutomaton.from_json(text), WeightedAutomaton.from_json(path)):
        assert back == aut
        assert back.to_json() == text
        c = back.transitions[(a, b)].controller
        assert c["K_e"].dtype == np.float64 and c["bounds"] == (0.1, math.inf)
        assert back.transitions[(b, a)].weight == math.inf
    changed = WeightedAutomaton.from_json(text)
    changed.transitions[(a, b)].controller["K_e"][0, 0] += 1e-15
    assert changed != aut
    with pytest.raises(ValueError, match="format"):
        WeightedAutomaton.from_dict({"format": "other"})


def test_networkx_export_matches_planner_cost():
    cx, cost, plan, labels, start, target = explored(2)
    aut = WeightedAutomaton.from_exploration(cx, cost, labels)
    g = aut.to_networkx()
    assert isinstance(g, nx.DiGraph)
    assert g.number_of_edges() == len(aut.transitions)
    assert g.nodes[target.key]["labels"] == ["target"]
    if plan.reached:
        assert nx.dijkstra_path_length(g, start.key, target.key) == pytest.approx(plan.total_cost)


def test_bad_weights_and_keys_raise():
    aut = WeightedAutomaton()
    with pytest.raises(ValueError):
        aut.add_transition("01", "11", -1.0)
    with pytest.raises(ValueError):
        aut.add_cell("0x1")
    with pytest.raises(ValueError):
        aut.set_controller("01", "11", {})
