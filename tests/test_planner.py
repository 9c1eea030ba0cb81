"""Planners on real cell complexes of small ReLU nets (fully enumerable)."""
import itertools
import json
import math

import networkx as nx
import numpy as np
import pytest

from agents.abstraction.planning.costs import BoxDistanceHeuristic, CachedCost, GeometricCost
from agents.abstraction.model.network import ReLUNetwork
from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.cells.keys import hamming, key_pattern, pattern_key
from agents.abstraction.planning.bco import bco_plan
from agents.abstraction.planning.moves import candidate_cells
from agents.abstraction.planning.plan import Plan
from agents.abstraction.planning.search import cost_to_go, shortest_path


def make_complex(W1, b1, lower, upper, n_state, regions=None):
    """Complex of a one-hidden-layer net with first layer (W1, b1) (the output layer is irrelevant
    to the cells)."""
    W1 = np.asarray(W1, float)
    net = ReLUNetwork([W1, np.ones((n_state, W1.shape[0]))], [np.asarray(b1, float), np.zeros(n_state)],
                      n_state=n_state, n_input=W1.shape[1] - n_state)
    return CellComplex(net, np.asarray(lower, float), np.asarray(upper, float), regions=regions)


def random_complex(seed, neurons=6):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(neurons, 3))
    b = rng.uniform(-0.5, 0.5, size=neurons)
    return make_complex(W, b, -np.ones(3), np.ones(3), n_state=2)


def grid_complex(x_cuts, y_cuts, x_max, y_max):
    """Cells = the rectangles of a grid in (x, y) (input u in [-1, 1] is not cut)."""
    rows = [[1.0, 0.0, 0.0]] * len(x_cuts) + [[0.0, 1.0, 0.0]] * len(y_cuts)
    b = [-c for c in x_cuts] + [-c for c in y_cuts]
    return make_complex(rows, b, [0.0, 0.0, -1.0], [x_max, y_max, 1.0], n_state=2)


def grid_cell(cx, i, j):
    return cx.cell_at(np.array([i + 0.5, j + 0.5, 0.0]))


def labelled(cx, seed, p_barrier=0.2, p_target=0.5):
    """Start: the left-most cell; targets: a random part of the right-most cells; random barriers."""
    rng = np.random.default_rng(seed + 100)
    cells = sorted(cx.enumerate(), key=lambda c: c.centre[0])
    start, rest = cells[0], cells[1:]
    right = [c for c in rest if c.centre[0] > 0.4]
    targets = {c.key for c in right if rng.random() < p_target} or {right[-1].key}
    barrier = {c.key for c in rest if c.key not in targets and rng.random() < p_barrier}
    return cells, start, targets, barrier


def full_graph(cells, barrier, cost, n_max):
    g = nx.DiGraph()
    for c in cells:
        if c.key not in barrier:
            g.add_node(c.key)
    for a, b in itertools.permutations(cells, 2):
        if a.key in barrier or b.key in barrier or not 1 <= hamming(a, b) <= n_max:
            continue
        w = cost(a, b)
        if math.isfinite(w):
            g.add_edge(a.key, b.key, weight=w)
    return g


def exact_optimum(g, start, targets):
    dist = nx.single_source_dijkstra_path_length(g, start.key, weight="weight")
    reach = [dist[t] for t in targets if t in dist]
    return min(reach) if reach else math.inf


def assert_valid(plan, cx, start, targets, barrier, n_max, cost):
    assert plan.keys[0] == start.key
    assert plan.keys[-1] in targets
    assert len(set(plan.keys)) == len(plan.keys)
    for a, b, w in zip(plan.keys, plan.keys[1:], plan.edge_costs):
        assert 1 <= hamming(a, b) <= n_max
        assert b not in barrier
        ca, cb = cx.cell(key_pattern(a)), cx.cell(key_pattern(b))
        assert ca is not None and cb is not None
        assert w == pytest.approx(cost(ca, cb))
    assert plan.total_cost == pytest.approx(sum(plan.edge_costs))


class AsymmetricCost:
    """Geometric cost plus a direction-dependent term: cost(a, b) != cost(b, a)."""

    def __init__(self, n_state):
        self.geo = GeometricCost(n_state)

    def __call__(self, a, b):
        return self.geo(a, b) + max(0.0, b.centre[0] - a.centre[0])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n_max", [1, 2])
def test_shortest_path_matches_networkx_and_bco_is_no_better(seed, n_max):
    cx = random_complex(seed)
    cells, start, targets, barrier = labelled(cx, seed)
    cost = AsymmetricCost(2)
    opt = exact_optimum(full_graph(cells, barrier, cost, n_max), start, targets)
    plan = shortest_path(cx, start, targets, barrier, cost, n_max=n_max)
    if math.isinf(opt):
        assert plan.status == "unreachable"
    else:
        assert plan.status == "reached"
        assert plan.total_cost == pytest.approx(opt)
        assert_valid(plan, cx, start, targets, barrier, n_max, cost)
    bco = bco_plan(cx, start, targets, barrier, cost, n_max=n_max, max_steps=200)
    assert bco.status in ("reached", "stalled", "budget exhausted")
    if bco.reached:
        assert_valid(bco, cx, start, targets, barrier, n_max, cost)
        assert bco.total_cost >= opt - 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_facet_walk_finds_every_nonempty_flip_on_one_layer_nets(seed):
    cx = random_complex(seed, neurons=5)
    for cell in cx.enumerate()[:6]:
        for n_max in (1, 2, 3):
            flips = {c.key for c in candidate_cells(cx, cell, n_max, "flips")}
            facets = {c.key for c in candidate_cells(cx, cell, n_max, "facets")}
            assert flips == facets
            assert all(1 <= hamming(k, cell) <= n_max for k in flips)


def test_astar_with_consistent_heuristic_expands_no_more():
    for seed in range(4):
        cx = random_complex(seed, neurons=7)
        cells, start, targets, barrier = labelled(cx, seed, p_target=0.05)
        cost = GeometricCost(2)
        tcentres = np.array([c.centre[:2] for c in cells if c.key in targets])

        def h(cell):  # min distance to a target centre: consistent for the geometric cost
            return float(np.min(np.linalg.norm(tcentres - cell.centre[:2], axis=1)))

        dij = shortest_path(cx, start, targets, barrier, cost)
        ast = shortest_path(cx, start, targets, barrier, cost, heuristic=h)
        assert ast.status == dij.status
        if dij.reached:
            assert ast.total_cost == pytest.approx(dij.total_cost)
            assert ast.expanded <= dij.expanded


def test_box_heuristic_is_admissible_on_grid():
    cx = grid_complex([1, 2, 3], [1, 2], 4, 3)
    targets = {grid_cell(cx, 3, 0).key}
    cost = GeometricCost(2)
    h = BoxDistanceHeuristic(cost, [3, 0], [4, 1])
    dij = shortest_path(cx, grid_cell(cx, 0, 0), targets, None, cost)
    ast = shortest_path(cx, grid_cell(cx, 0, 0), targets, None, cost, heuristic=h)
    assert ast.total_cost == pytest.approx(dij.total_cost) == pytest.approx(3.0)
    assert ast.expanded < dij.expanded


def test_greedy_bco_strictly_worse_than_optimum():
    # 4 x 2 grid; going up is cheap (0.5), coming down expensive (3), otherwise 1. Greedy BCO
    # takes the cheap first step up and pays 3 to come down at the end; the optimum stays low.
    cx = grid_complex([1, 2, 3], [1], 4, 2)
    start, target = grid_cell(cx, 0, 0), grid_cell(cx, 3, 0)

    def toll(a, b):
        up_a, up_b = a.centre[1] > 1, b.centre[1] > 1
        return 0.5 if (up_b and not up_a) else 3.0 if (up_a and not up_b) else 1.0

    bco = bco_plan(cx, start, {target.key}, None, toll, n_max=1)
    opt = shortest_path(cx, start, {target.key}, None, toll, n_max=1)
    assert bco.reached and opt.reached
    assert opt.total_cost == pytest.approx(3.0)
    assert bco.total_cost == pytest.approx(6.5)
    assert bco.keys[1] == grid_cell(cx, 0, 1).key


def test_two_bit_flip_beats_one_bit_path_fig7():
    cx = grid_complex([1], [1], 2, 2)
    start, target = grid_cell(cx, 0, 0), grid_cell(cx, 1, 1)
    cost = GeometricCost(2)
    one = shortest_path(cx, start, {target.key}, None, cost, n_max=1)
    two = shortest_path(cx, start, {target.key}, None, cost, n_max=2)
    assert one.total_cost == pytest.approx(2.0)
    assert two.total_cost == pytest.approx(math.sqrt(2.0))
    assert hamming(two.keys[0], two.keys[1]) == 2
    h = BoxDistanceHeuristic(cost, [1, 1], [2, 2])
    bco1 = bco_plan(cx, start, {target.key}, None, cost, n_max=1, heuristic=h)
    bco2 = bco_plan(cx, start, {target.key}, None, cost, n_max=2, heuristic=h)
    assert bco2.total_cost < bco1.total_cost


@pytest.mark.parametrize("n_max", [1, 2])
def test_walled_off_target_is_unreachable_for_both(n_max):
    # columns x in [2, 4] are barrier: 2 columns thick, so no 2-bit flip jumps over them
    cx = grid_complex([1, 2, 3, 4], [1], 5, 2)
    barrier = lambda c: 2 < c.centre[0] < 4
    target = {grid_cell(cx, 4, 0).key}
    start = grid_cell(cx, 0, 0)
    sp = shortest_path(cx, start, target, barrier, GeometricCost(2), n_max=n_max)
    assert sp.status == "unreachable" and math.isinf(sp.total_cost)
    bco = bco_plan(cx, start, target, barrier, GeometricCost(2), n_max=n_max, max_steps=50)
    assert bco.status == "stalled"
    assert all(not 2 < cx.cell(key_pattern(k)).centre[0] < 4 for k in bco.keys)


def test_infinite_cost_edges_are_not_taken():
    cx = grid_complex([1, 2], [], 3, 1)
    start, target = grid_cell(cx, 0, 0), grid_cell(cx, 2, 0)
    blocked = lambda a, b: math.inf if b.centre[0] > 2 else 1.0
    assert shortest_path(cx, start, {target.key}, None, blocked).status == "unreachable"
    assert bco_plan(cx, start, {target.key}, None, blocked).status == "stalled"


def test_bco_budget_exhausted():
    cx = grid_complex([1, 2, 3, 4], [], 5, 1)
    start, target = grid_cell(cx, 0, 0), grid_cell(cx, 4, 0)
    plan = bco_plan(cx, start, {target.key}, None, GeometricCost(2), max_steps=2)
    assert plan.status == "budget exhausted" and len(plan.edge_costs) == 2
    sp = shortest_path(cx, start, {target.key}, None, GeometricCost(2), max_expansions=2)
    assert sp.status == "budget exhausted"


def test_start_forms_targets_as_predicate_and_plan_json():
    cx = grid_complex([1, 2], [1], 3, 2)
    start = grid_cell(cx, 0, 0)
    is_target = lambda c: c.centre[0] > 2 and c.centre[1] > 1
    cost = CachedCost(GeometricCost(2))
    by_cell = shortest_path(cx, start, is_target, None, cost)
    by_key = shortest_path(cx, start.key, is_target, None, cost)
    by_pat = shortest_path(cx, start.pattern, is_target, None, cost)
    assert by_cell.keys == by_key.keys == by_pat.keys
    assert by_key.cost_evaluations == 0 and by_cell.cost_evaluations > 0  # second run: cache hits
    back = Plan.from_dict(json.loads(json.dumps(by_cell.to_dict())))
    assert back == by_cell
    fail = shortest_path(cx, start, set(), None, cost)
    assert Plan.from_dict(json.loads(json.dumps(fail.to_dict()))).total_cost == math.inf
    with pytest.raises(ValueError, match="barrier"):
        shortest_path(cx, start, is_target, {start.key}, cost)
    with pytest.raises(ValueError, match="n_max"):
        bco_plan(cx, start, is_target, None, cost, n_max=0)


@pytest.mark.parametrize("seed", range(3))
def test_cost_to_go_is_backward_dijkstra_with_forward_costs(seed):
    cx = random_complex(seed)
    cells, _, targets, barrier = labelled(cx, seed)
    cost = AsymmetricCost(2)
    g = full_graph(cells, barrier, cost, 1)
    ctg = cost_to_go(cx, targets, barrier, cost, seeds=[c for c in cells if c.key in targets])
    for c in cells:
        if c.key in barrier:
            assert c.key not in ctg
            continue
        opt = exact_optimum(g, c, targets)
        if math.isinf(opt):
            assert c.key not in ctg
            continue
        assert ctg.value[c.key] == pytest.approx(opt)
        plan = ctg.plan_from(c.key)
        assert plan.reached and plan.keys[-1] in targets
        assert plan.total_cost == pytest.approx(opt)
        assert sum(plan.edge_costs) == pytest.approx(opt)
        for a, b, w in zip(plan.keys, plan.keys[1:], plan.edge_costs):
            assert w == pytest.approx(cost(cx.cell(key_pattern(a)), cx.cell(key_pattern(b))))
    back = type(ctg).from_dict(json.loads(json.dumps(ctg.to_dict())))
    assert back.value == ctg.value and back.next_key == ctg.next_key


def test_cost_to_go_within_explored_cells():
    cx = grid_complex([1, 2, 3], [1], 4, 2)
    cost = CachedCost(GeometricCost(2))
    target = {grid_cell(cx, 3, 1).key}
    fwd = shortest_path(cx, grid_cell(cx, 0, 0), target, None, cost)
    ctg = cost_to_go(cx, target, None, cost, within=cost.keys())
    assert set(ctg.value) <= cost.keys()
    assert ctg.value[fwd.keys[0]] == pytest.approx(fwd.total_cost)
    assert ctg.plan_from(fwd.keys[0]).keys[-1] in target


def test_key_pattern_round_trip():
    p = np.array([True, False, True, True])
    assert pattern_key(p) == "1011" and (key_pattern("1011") == p).all()
    with pytest.raises(ValueError):
        key_pattern("10a")


def test_multi_bit_moves_across_barrier_corners_only_in_flips_mode():
    # 2 x 2 grid, both cells beside the diagonal are barriers: Alg. 1's flips jump the corner,
    # the facet walk offers a 2-bit move only through free adjacent cells
    cx = grid_complex([1], [1], 2, 2)
    start, target = grid_cell(cx, 0, 0), grid_cell(cx, 1, 1)
    barrier = {grid_cell(cx, 1, 0).key, grid_cell(cx, 0, 1).key}
    cost = GeometricCost(2)
    flips = shortest_path(cx, start, {target.key}, barrier, cost, n_max=2, candidates="flips")
    facets = shortest_path(cx, start, {target.key}, barrier, cost, n_max=2, candidates="facets")
    assert flips.reached and flips.keys == [start.key, target.key]
    assert facets.status == "unreachable"
    assert bco_plan(cx, start, {target.key}, barrier, cost, n_max=2, candidates="facets").status == "stalled"
    free = shortest_path(cx, start, {target.key}, {grid_cell(cx, 1, 0).key}, cost, n_max=2, candidates="facets")
    assert free.keys == [start.key, target.key]


def _box(xl, xh, yl, yh):
    return np.vstack([np.eye(2), -np.eye(2)]), np.array([xh, yh, -xl, -yl])


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n_max", [1, 2])
def test_coincident_faces_keep_free_space_connected(seed, n_max):
    """Two obstacles sharing face planes (left and bottom faces on x = -0.4 and y = -0.3, mirror
    images in y sharing the target's width) and an obstacle face flush with the target's face
    (x = 0.5, opposite orientation): crossing such a plane flips several bits at once and is ONE
    move.  Both candidate modes, the planners and networkx Dijkstra on the fully enumerated graph
    (edges: cells one..n_max hyperplanes apart) agree; the plan crosses a coincident plane."""
    from agents.abstraction.cells.labels import label_cells
    from agents.abstraction.planning.moves import move_distance
    rng = np.random.default_rng(seed)
    target = _box(0.5, 0.9, -0.3, 0.3)
    regions = [target, _box(-0.4, 0.5, 0.3, 0.8), _box(-0.4, 0.5, -0.8, -0.3)]
    W = rng.normal(size=(5, 3))
    cx = make_complex(W, rng.uniform(-0.5, 0.5, 5), -np.ones(3), np.ones(3), n_state=2, regions=regions)
    assert any(len(g) == 3 for g in cx.plane_groups)          # flush: target left, both right faces
    labels = label_cells(cx, initial_state=[-0.8, 0.0], target=target, obstacles=regions[1:])
    cells = cx.enumerate()
    start, cost = labels.initial, GeometricCost(2)
    barrier = {c.key for c in cells if labels.is_barrier(c)}
    targets = {c.key for c in cells if labels.is_target(c)}
    g = nx.DiGraph()
    for a, b in itertools.permutations([c for c in cells if c.key not in barrier], 2):
        if 1 <= cx.plane_distance(a, b) <= n_max:
            g.add_edge(a.key, b.key, weight=cost(a, b))
    opt = exact_optimum(g, start, targets)
    assert math.isfinite(opt)
    for mode in ("facets", "flips"):
        plan = shortest_path(cx, start, labels.is_target, labels.is_barrier, cost, n_max=n_max,
                             candidates=mode)
        assert plan.status == "reached"
        assert plan.total_cost == pytest.approx(opt)
        steps = list(zip(plan.keys, plan.keys[1:]))
        assert all(1 <= move_distance(cx, a, b) <= n_max for a, b in steps)
        assert all(b not in barrier and cx.cell(key_pattern(b)) is not None for a, b in steps)
        assert plan.keys[-1] in targets
        if n_max == 1:
            assert any(hamming(a, b) > 1 for a, b in steps)     # a coincident crossing is used
    for c in cells[:8]:     # the walk and Alg. 1's flips find the same candidates
        assert {x.key for x in candidate_cells(cx, c, n_max, "facets")} == \
            {x.key for x in candidate_cells(cx, c, n_max, "flips")}
    bco = bco_plan(cx, start, labels.is_target, labels.is_barrier, cost, n_max=n_max, max_steps=100,
                   heuristic=lambda c: float(np.linalg.norm(c.centre[:2] - [0.7, 0.0])))
    if bco.reached:
        assert bco.total_cost >= opt - 1e-9
        assert all(1 <= move_distance(cx, a, b) <= n_max for a, b in zip(bco.keys, bco.keys[1:]))


@pytest.mark.parametrize("seed", range(3))
def test_barrier_key_gives_the_same_plans_and_builds_fewer_cells(seed):
    """labels.barrier_key() decides "barrier" from the pattern key exactly as is_barrier does on
    the cell; passed to the planners it only saves building barrier cells: same plans, fewer cells."""
    from agents.abstraction.cells.labels import label_cells
    rng = np.random.default_rng(seed)
    target = _box(0.5, 0.9, -0.3, 0.3)
    obstacles = [_box(-0.3, 0.2, -0.7, 0.6), _box(-0.9, -0.5, 0.4, 0.9)]
    W, b = rng.normal(size=(6, 3)), rng.uniform(-0.5, 0.5, 6)

    def setup():
        cx = make_complex(W, b, -np.ones(3), np.ones(3), n_state=2, regions=[target, *obstacles])
        return cx, label_cells(cx, initial_state=[-0.8, 0.0], target=target, obstacles=obstacles)

    cx, labels = setup()
    is_barrier_key = labels.barrier_key()
    cells = cx.enumerate()
    assert any(labels.is_barrier(c) for c in cells)
    assert all(is_barrier_key(c.key) == labels.is_barrier(c) for c in cells)
    for n_max, run in [(1, "exact"), (2, "exact"), (1, "bco")]:
        plans, built = [], []
        for key_rule in (None, "key"):
            cx, labels = setup()
            kw = {} if key_rule is None else {"barrier_key": labels.barrier_key()}
            if run == "exact":
                plan = shortest_path(cx, labels.initial, labels.is_target, labels.is_barrier,
                                     GeometricCost(2), n_max=n_max, **kw)
            else:
                plan = bco_plan(cx, labels.initial, labels.is_target, labels.is_barrier,
                                GeometricCost(2), n_max=n_max, max_steps=100, **kw)
            plans.append((plan.keys, plan.total_cost, plan.status))
            built.append(len(cx.cells()))
        assert plans[0] == plans[1]
        assert built[1] < built[0]


def test_barrier_key_is_none_without_refined_obstacles():
    from agents.abstraction.cells.labels import label_cells
    cx = grid_complex([1, 2, 3], [1, 2, 3], 4, 4)       # unrefined: barriers by the "meets" rule
    labels = label_cells(cx, initial_state=[0.5, 0.5], target=_box(3.2, 3.8, 3.2, 3.8),
                         obstacles=[_box(1.2, 2.8, 1.2, 2.8)])
    assert labels.barrier_key() is None
    assert labels.is_barrier(grid_cell(cx, 1, 1))
