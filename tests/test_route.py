"""The waypoint route (planning/route.py) and the obstacle geometry it uses (CellLabels)."""
import numpy as np
import pytest

from agents.abstraction.cells.labels import CellLabels, label_cells
from agents.abstraction.planning.costs import GeometricCost
from agents.abstraction.planning.route import WaypointRoute
from agents.abstraction.planning.search import shortest_path

from tests.test_planner import make_complex


def _box(xl, xh, yl, yh):
    return (np.vstack([np.eye(2), -np.eye(2)]), np.array([xh, yh, -xl, -yl]))


# (x, y, u) in [0, 4] x [0, 2] x [-1, 1]. Box A's top (y = 1) and box B's bottom (y = 1.05) are
# face lines 5 cm apart: the shortest plan from (0.4, 0.5) over A and under B runs through the
# thin strip 1 < y < 1.05 between them.
A, B, TARGET = _box(1.0, 1.4, 0.0, 1.0), _box(2.4, 2.8, 1.05, 2.0), _box(3.4, 3.9, 0.2, 0.8)
GOAL = np.array([3.65, 0.5])
CLEARANCE = np.array([0.1, 0.1])


@pytest.fixture(scope="module")
def layout():
    cx = make_complex([[1.0, 0.0, 0.0]], [-3.2], [0, 0, -1], [4, 2, 1], 2, regions=[TARGET, A, B])
    labels = label_cells(cx, initial_state=[0.4, 0.5], initial_input=[0.0], target=TARGET,
                         obstacles=[A, B])

    def replan(cell):
        return shortest_path(cx, cell, labels.is_target, labels.is_barrier, GeometricCost(2))

    bits = np.concatenate([cx.region_bits[1], cx.region_bits[2]])
    return cx, labels, replan, replan(labels.initial), bits


def _route(layout, pursuit=True, reach=np.inf):
    cx, labels, replan, plan, bits = layout
    route = WaypointRoute(cx, bits, GOAL, [0.0], [], replan, obstacles=labels if pursuit else None,
                          step=CLEARANCE, clearance=CLEARANCE, reach=reach)
    route.set_plan(plan)
    return route


def _inside(point, box, grow=0.0):
    H, h = box
    return bool(np.all(H @ point[:2] < h + grow))


def test_the_plan_runs_through_the_thin_strip(layout):
    route = _route(layout)
    heights = [hi[1] - lo[1] for lo, hi in route.boxes]
    assert layout[3].reached and min(heights) == pytest.approx(0.05)


def test_pursuit_heads_past_the_thin_strip_where_the_next_centre_is_a_parking_spot(layout):
    labels = layout[1]
    x = np.array([0.5, 0.97])                       # in the start region, just under the strip
    old = _route(layout, pursuit=False).reference(x)[0]
    assert np.linalg.norm(old - x) < 0.1            # the next region's centre: next to the state
    new = _route(layout).reference(x)[0]
    assert new[0] > 1.0 and np.linalg.norm(new - x) > 0.5   # beyond the strip, along the route
    assert labels.segments_free(x, new[None], CLEARANCE / 2)[0]
    assert not any(_inside(new, box, 0.099) for box in (A, B))   # moved away from the faces


def test_the_pursuit_point_stays_within_reach(layout):
    x = np.array([0.5, 0.97])
    far = _route(layout).reference(x)[0]
    near = _route(layout, reach=0.6).reference(x)[0]
    assert np.max(np.abs(far - x)) > 0.6 >= np.max(np.abs(near - x))
    assert near[0] > 0.9                            # still well past the next centre (x = 0.5)
    start = np.array([0.4, 0.5])                    # nothing in sight within 1 cm: the first in sight
    assert np.max(np.abs(_route(layout, reach=0.01).reference(start)[0] - start)) > 0.01


@pytest.mark.parametrize("reach", [np.inf, 0.6])
def test_every_reference_along_the_route_is_in_sight_and_outside_the_obstacles(layout, reach):
    labels = layout[1]
    route = _route(layout, reach=reach)
    for x in [np.array(p) for p in ([0.4, 0.5], [0.9, 0.9], [0.95, 1.02], [1.2, 1.2],
                                    [1.9, 1.02], [2.0, 0.8], [2.6, 0.5], [3.0, 0.5])]:
        ref = route.reference(x)[0]
        assert not any(_inside(ref, box) for box in (A, B)), (x, ref)
        assert labels.segments_free(x, ref[None])[0], (x, ref)
        assert route.replans == 0


def test_restart_restores_the_learned_route(layout):
    route = _route(layout, pursuit=False)
    learned = list(route.regions)
    x_off = np.array([3.0, 1.8])                    # right of B, above the target: off the route
    route.reference(x_off)                          # -> a new plan from there
    assert route.replans == 1 and route.regions != learned
    route.restart()
    assert route.regions == learned and route.replans == 0 and route.progress == 0


def test_a_one_region_route_replans_from_a_state_off_it(layout):
    cx, labels, replan, _, bits = layout
    route = WaypointRoute(cx, bits, GOAL, [0.0], [], replan, obstacles=labels, step=CLEARANCE,
                          clearance=CLEARANCE)
    route.set_plan(replan(cx.cell_at(np.array([3.5, 0.5, 0.0]))))     # from inside the target
    assert len(route.regions) == 1
    ref = route.reference(np.array([0.4, 0.5]))[0]
    assert route.replans == 1 and not np.allclose(ref, GOAL)   # not the goal behind box A


def test_segments_free_agrees_with_dense_sampling():
    class Geometry:        # what segments_free reads: the obstacles, their tolerance, the dims
        obstacles, tol = [A, B], 1e-9
        complex = type("C", (), {"n_state": 2})()
        _grown = CellLabels._grown
    geo = Geometry()
    rng = np.random.default_rng(0)
    a = rng.uniform([0, 0], [4, 2], (300, 2))
    b = rng.uniform([0, 0], [4, 2], (300, 2))
    pts = a + np.linspace(0, 1, 4001)[:, None, None] * (b - a)       # (samples, segments, 2)
    for grow in (0.0, 0.1):
        free = np.array([CellLabels.segments_free(geo, p, q[None], grow)[0] for p, q in zip(a, b)])
        hit = np.zeros(len(a), bool)
        start_in = np.zeros(len(a), bool)
        for H, h in (A, B):
            hit |= np.any(np.all(pts @ H.T < h + grow, axis=-1), axis=0)
            start_in |= np.all(a @ H.T < h + grow, axis=-1)
        assert (~start_in).sum() > 200 and hit[~start_in].any() and not hit[~start_in].all()
        assert np.array_equal(free[~start_in], ~hit[~start_in])   # from outside: exactly the hits
    # a start inside the grown box: the segment may stay as close as it is, no closer
    x = np.array([0.95, 0.5])                      # 5 cm left of A
    assert CellLabels.segments_free(geo, x, np.array([[0.95, 1.5]]), 0.1)[0]    # along the face
    assert not CellLabels.segments_free(geo, x, np.array([[0.99, 1.5]]), 0.1)[0]  # towards it


def test_push_out_moves_points_through_the_nearest_grown_face(layout):
    labels = layout[1]
    pts = np.array([[1.2, 1.03], [0.95, 0.5], [1.2, 1.5], [2.6, 1.0]])
    out = labels.push_out(pts, CLEARANCE)
    assert out[0] == pytest.approx([1.2, 1.1 + 1e-9])      # over A: up to its grown top
    assert out[1] == pytest.approx([0.9 - 1e-9, 0.5])      # left of A: out to the left
    assert out[2] == pytest.approx(pts[2])                 # clear of both: stays
    # under B and 5 cm over... B's grown bottom is 0.95, A is away: down to it
    assert out[3] == pytest.approx([2.6, 0.95 - 1e-9])
    assert not any(_inside(p, box, 0.1 - 1e-6) for p in out[:2] for box in (A, B))
    # by A's top right corner: straight out from the corner, to 0.1 from it (rounding it)
    corner = labels.push_out(np.array([[1.45, 1.02]]), CLEARANCE)[0]
    assert np.linalg.norm(corner - [1.4, 1.0]) == pytest.approx(0.1)
    assert (corner - [1.4, 1.0]) / 0.1 == pytest.approx(np.array([0.05, 0.02]) / np.hypot(0.05, 0.02))
