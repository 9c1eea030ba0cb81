"""The batched rollout (cells.batch, trajectory.rollout_costs) against the exact one through the
cells: the same patterns, maps, barrier flags and rollout costs, without building a cell."""
import numpy as np
import pytest

from agents.abstraction.cells.batch import BatchModel
from agents.abstraction.cells.labels import label_cells
from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.control.trajectory import rollout_cost, rollout_costs, sampled_starts
from agents.abstraction.control.tube_mpc import TubeMPC
from agents.abstraction.model.network import ReLUNetwork
from tests.test_labels import OBST, TARGET, Box, Task

# an obstacle with a face on the domain's top wall (x2 = 1): a point clipped onto that wall
# lies on the face, whose bit every cell has from the side D lies on
WALL_OBST = Box(np.array([0.5, 0.6]), np.array([0.9, 1.0]))


def network(seed, layers=(6,), target="delta"):
    rng = np.random.default_rng(seed)
    sizes = [3, *layers, 2]
    W = [rng.normal(size=(b, a)) * (0.3 if k == len(sizes) - 2 else 1.0)
         for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))]
    b = [rng.uniform(-0.5, 0.5, s) for s in sizes[1:]]
    return ReLUNetwork(W, b, 2, 1, target)


def setup(seed, layers=(6,), guards=False):
    cx = CellComplex(network(seed, layers), -np.ones(3), np.ones(3),
                     regions=[TARGET, OBST, WALL_OBST])
    labels = label_cells(cx, Task(np.array([-0.8, 0.0]), TARGET, (OBST, WALL_OBST)),
                         target_index=0, obstacle_index=[1, 2])
    mpc = TubeMPC(np.eye(2), np.eye(1), horizon=15, x_low=-np.ones(2), x_high=np.ones(2),
                  u_low=-np.ones(1), u_high=np.ones(1), w_bound=np.full(2, 0.01),
                  gain=np.zeros((1, 2)), guards=(lambda md: None) if guards else None)
    return cx, labels, mpc


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("layers", [(6,), (5, 4)])
def test_patterns_maps_and_barriers_are_those_of_the_cells(seed, layers):
    cx, labels, _ = setup(seed, layers)
    batch = BatchModel.for_complex(cx, labels)
    Z = np.random.default_rng(10 + seed).uniform(-1.3, 1.3, size=(300, 3))   # some outside D
    bits = batch.patterns(Z)
    nxt, bar = batch.next_state(Z, bits), batch.barrier(bits)
    for z, p, xn, b in zip(Z, bits, nxt, bar):
        cell = cx.locate(z)
        assert np.array_equal(p, cell.pattern)
        assert np.allclose(xn, cell.A @ z[:2] + cell.B @ z[2:] + cell.c, atol=1e-12)
        assert b == labels.is_barrier(cell)
    assert bar.any() and not bar.all()


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("guards", [False, True])
def test_rollout_costs_equal_the_exact_rollouts(seed, guards):
    """Random inputs, large enough to push the state through the obstacles and out of the
    domain: every cost (infinite ones too) equals ``rollout_cost``'s through ``locate``."""
    cx, labels, mpc = setup(seed, guards=guards)
    batch = BatchModel.for_complex(cx, labels)
    allowed = lambda md: not labels.is_barrier(md)      # noqa: E731
    x_ref, u_ref = np.array([0.8, 0.0]), np.zeros(1)
    rng = np.random.default_rng(seed)
    hits = 0
    for x0 in rng.uniform(-0.95, 0.95, size=(6, 2)):
        Us = rng.uniform(-1, 1, size=(40, 15, 1)) * 3.0
        J = rollout_costs(mpc, x0, Us, batch, x_ref, u_ref)
        exact = np.array([rollout_cost(mpc, x0, U, cx.locate, allowed, x_ref, u_ref)[0] for U in Us])
        assert np.array_equal(np.isinf(J), np.isinf(exact))
        fin = np.isfinite(exact)
        assert np.allclose(J[fin], exact[fin], rtol=1e-9)
        hits += int((exact[fin] > mpc.soft_weight).sum())     # penalised: a barrier or a wall
    assert hits > 0


def test_sampled_starts_pick_the_same_starts_batched_or_not():
    cx, labels, mpc = setup(1, guards=True)
    batch = BatchModel.for_complex(cx, labels)
    allowed = lambda md: not labels.is_barrier(md)      # noqa: E731
    args = (mpc, np.array([-0.8, 0.0]), cx.locate, allowed, np.array([0.8, 0.0]), np.zeros(1))
    one = sampled_starts(*args, samples=60, pieces=3, keep=4, rng=np.random.default_rng(5))
    both = sampled_starts(*args, samples=60, pieces=3, keep=4, rng=np.random.default_rng(5),
                          batch=batch)
    assert len(one) == 4 and all(np.array_equal(a, b) for a, b in zip(one, both))


def test_no_batch_model_where_an_obstacle_is_not_refined_into_the_complex():
    from types import SimpleNamespace

    cx = CellComplex(network(0), -np.ones(3), np.ones(3), regions=[TARGET])
    unrefined = SimpleNamespace(obstacles=[OBST.as_polytope()], obstacle_index=[None])
    assert BatchModel.for_complex(cx, unrefined) is None
    assert BatchModel.for_complex(cx, None) is not None
