"""ReLUNetwork: forward/pattern/affine consistency (eqs. 12, 14, 19), output maps, save/load."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _nets import random_net  # noqa: E402

from agents.abstraction.model.network import ReLUNetwork, output_map_for  # noqa: E402


@pytest.mark.parametrize("target", ["next_state", "delta", "acceleration"])
@pytest.mark.parametrize("hidden", [(7,), (5, 6), (4, 3, 5)])
def test_affine_of_pattern_reproduces_forward(target, hidden):
    rng = np.random.default_rng(0)
    net = random_net(6, hidden, n_state=4, seed=2, target=target, dt=0.05 if target == "acceleration" else None)
    Z = rng.uniform(-1, 1, size=(200, 6))
    P = net.pattern(Z)
    assert P.shape == (200, net.n_neurons)
    for z, p in zip(Z, P):
        A, B, c = net.affine(p)
        assert np.allclose(A @ z[:4] + B @ z[4:] + c, net.forward(z), atol=1e-12)
        G, g = net.preactivation_affine(p)
        assert np.allclose(G @ z + g, net.preactivations(z), atol=1e-12)


def test_acceleration_output_map_is_semi_implicit_euler():
    E, F = output_map_for("acceleration", 4, 0.1)
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, -1.0])
    qd = x[2:] + 0.1 * y
    assert np.allclose(E @ x + F @ y, np.r_[x[:2] + 0.1 * qd, qd])
    E, F = output_map_for("delta", 3)
    assert np.allclose(E, np.eye(3)) and np.allclose(F, np.eye(3))


def test_save_load(tmp_path):
    net = random_net(5, (6, 4), n_state=3, seed=1, target="delta")
    net.save(tmp_path / "n.npz")
    net2 = ReLUNetwork.load(tmp_path / "n.npz")
    Z = np.random.default_rng(1).uniform(-1, 1, (50, 5))
    assert np.array_equal(net.forward(Z), net2.forward(Z))
    assert net2.layer_sizes == (6, 4) and net2.n_neurons == 10 and net2.target == "delta"


def test_bad_input():
    net = random_net(3, (4,), seed=0)
    with pytest.raises(ValueError, match="d=3"):
        net.forward(np.zeros(4))
    with pytest.raises(ValueError, match="n_neurons=4"):
        net.affine(np.zeros(2, dtype=bool))
    with pytest.raises(ValueError, match="chain"):
        ReLUNetwork([np.zeros((4, 2)), np.zeros((1, 4))], [np.zeros(4), np.zeros(1)], 1, 2)
    with pytest.raises(ValueError, match="NaN"):
        ReLUNetwork([np.full((4, 3), np.nan), np.zeros((1, 4))], [np.zeros(4), np.zeros(1)], 1, 2)
    with pytest.raises(ValueError, match="dt"):
        output_map_for("acceleration", 2, None)
    with pytest.raises(ValueError, match="even"):
        output_map_for("acceleration", 3, 0.1)
    with pytest.raises(ValueError, match="unknown target"):
        output_map_for("speed", 2)
