"""Seeded random ReLU nets for benchmarks and tests (the documented generator).

`random_net(d_in, hidden, n_state=None, seed=0)`: weights W_i ~ N(0, 1/in_i) (He-like scale), biases
b_i ~ U(-0.5, 0.5); z-domain [-1, 1]^d_in.  n_state defaults to d_in - min(2, d_in - 1) (the rest
are inputs), the output has n_state rows and target "delta".  Same seed -> same net.
"""

from __future__ import annotations

import numpy as np

from agents.abstraction.model.network import ReLUNetwork


def random_net(d_in: int, hidden=(16,), n_state: int | None = None, seed: int = 0,
               target: str = "delta", dt: float | None = None) -> ReLUNetwork:
    rng = np.random.default_rng(seed)
    if n_state is None:
        n_state = d_in - min(2, d_in - 1)
    sizes = [d_in, *hidden]
    n_out = n_state // 2 if target == "acceleration" else n_state
    W = [rng.normal(0, 1 / np.sqrt(a), size=(b, a)) for a, b in zip(sizes[:-1], sizes[1:])]
    B = [rng.uniform(-0.5, 0.5, size=b) for b in sizes[1:]]
    W.append(rng.normal(0, 1 / np.sqrt(sizes[-1]), size=(n_out, sizes[-1])))
    B.append(rng.uniform(-0.5, 0.5, size=n_out))
    return ReLUNetwork(W, B, n_state, d_in - n_state, target=target, dt=dt)


def unit_domain(d: int):
    return -np.ones(d), np.ones(d)


NETS = {  # name: (d_in, hidden)
    "3->16": (3, (16,)),
    "4->20": (4, (20,)),
    "5->25": (5, (25,)),
    "6->40": (6, (40,)),
    "3->16->16": (3, (16, 16)),
}


def vehicle_step(X, U, dt: float = 0.05):
    """Eq. (53): kinematic vehicle, state [x, y, theta], input [v, w] (steering angle w)."""
    X, U = np.atleast_2d(X), np.atleast_2d(U)
    v, w = U[:, 0], U[:, 1]
    phi = np.arctan(np.tan(w) / 2.0)
    th = X[:, 2]
    return np.c_[X[:, 0] + dt * v * np.cos(th + phi) / np.cos(phi),
                 X[:, 1] + dt * v * np.sin(th + phi) / np.cos(phi),
                 th + dt * v * np.tan(w)]


VEHICLE_LOW = np.array([-2.5, -2.5, -np.pi / 2, -1.0, -1.0])
VEHICLE_HIGH = np.array([2.5, 2.5, np.pi / 2, 1.0, 1.0])


def vehicle_data(n: int, seed: int = 0):
    """n uniform transitions of eq. (53) over X x U: (X, U, X_next)."""
    rng = np.random.default_rng(seed)
    Z = VEHICLE_LOW + (VEHICLE_HIGH - VEHICLE_LOW) * rng.random((n, 5))
    return Z[:, :3], Z[:, 3:], vehicle_step(Z[:, :3], Z[:, 3:])
