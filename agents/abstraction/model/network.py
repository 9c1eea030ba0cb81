"""Numpy side of the neural abstraction: a feed-forward ReLU network and its per-cell affine maps.

Torch-free.  `agents.abstraction.model.training.ReLUModel.export()` returns a :class:`ReLUNetwork`.

Notation (paper, section 3): z = [x, u] (d = n + m), hidden layers l = 1..L with pre-activations
y_l = W_l o_{l-1} + b_l, o_0 = z, o_l = ReLU(y_l); raw output y = W_{L+1} o_L + b_{L+1}; the
next state is x_next = E x + F y (`output_map`), which covers the three training targets:

* "next_state":   E = 0, F = I
* "delta":        E = I, F = I                      (y = x_next - x)
* "acceleration": x = [q, qdot] (n = 2k), y = qddot, semi-implicit Euler with step dt:
  qdot_next = qdot + dt y, q_next = q + dt qdot_next, i.e. E = [[I, dt I], [0, I]],
  F = [[dt^2 I], [dt I]].
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TARGETS = ("next_state", "delta", "acceleration")


def output_map_for(target: str, n_state: int, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(E, F) with x_next = E x + F y for a training `target` (see module docstring)."""
    if target == "next_state":
        return np.zeros((n_state, n_state)), np.eye(n_state)
    if target == "delta":
        return np.eye(n_state), np.eye(n_state)
    if target == "acceleration":
        if n_state % 2:
            raise ValueError(f"target 'acceleration' needs an even state dimension [q, qdot], got n_state={n_state}")
        if dt is None or not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"target 'acceleration' needs a positive step dt, got dt={dt!r}")
        k = n_state // 2
        eye = np.eye(k)
        E = np.block([[eye, dt * eye], [np.zeros((k, k)), eye]])
        F = np.vstack([dt * dt * eye, dt * eye])
        return E, F
    raise ValueError(f"unknown target {target!r}; expected one of {TARGETS}")


class ReLUNetwork:
    """Feed-forward ReLU net with exact per-pattern affine maps (eqs. 12, 14, 19 for L layers).

    Parameters
    ----------
    weights, biases : W_1..W_{L+1} with W_i of shape (out_i, in_i), and b_1..b_{L+1}.
        W_1 has d = n_state + n_input columns (state columns first); the last layer has
        `output_map[1].shape[1]` rows.  Normalisation is assumed folded in.
    n_state, n_input : n and m.
    target : "next_state" | "delta" | "acceleration" (informative; the map is `output_map`).
    output_map : (E, F); default from :func:`output_map_for` (needs `dt` for "acceleration").
    """

    def __init__(self, weights, biases, n_state: int, n_input: int, target: str = "next_state",
                 output_map=None, dt: float | None = None):
        if target not in TARGETS:
            raise ValueError(f"unknown target {target!r}; expected one of {TARGETS}")
        if len(weights) != len(biases) or len(weights) < 2:
            raise ValueError(f"need >= 2 layers with one bias each, got {len(weights)} weights and {len(biases)} biases")
        self.weights = [np.array(w, dtype=float) for w in weights]
        self.biases = [np.array(b, dtype=float).reshape(-1) for b in biases]
        self.n_state, self.n_input = int(n_state), int(n_input)
        self.target, self.dt = target, dt
        d = self.n_state + self.n_input
        prev = d
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if w.ndim != 2 or w.shape[1] != prev or b.shape[0] != w.shape[0]:
                raise ValueError(f"layer {i + 1}: weight shape {w.shape} / bias shape {b.shape} do not chain from width {prev}")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"layer {i + 1}: weights or biases contain NaN/inf")
            prev = w.shape[0]
        if output_map is None:
            output_map = output_map_for(target, self.n_state, dt)
        E, F = (np.array(a, dtype=float) for a in output_map)
        if E.shape != (self.n_state, self.n_state) or F.shape != (self.n_state, prev):
            raise ValueError(f"output_map shapes E {E.shape}, F {F.shape} do not fit n_state={self.n_state}, output width={prev}")
        self.output_map = (E, F)
        self.layer_sizes = tuple(w.shape[0] for w in self.weights[:-1])
        self.n_neurons = int(sum(self.layer_sizes))
        self._offsets = np.concatenate([[0], np.cumsum(self.layer_sizes)]).astype(int)

    # ------------------------------------------------------------------ evaluation
    @property
    def dim(self) -> int:
        return self.n_state + self.n_input

    def _check_z(self, z):
        z = np.asarray(z, dtype=float)
        if z.shape[-1] != self.dim or z.ndim > 2:
            raise ValueError(f"z must have shape (d,) or (N, d) with d={self.dim}, got {z.shape}")
        return z

    def preactivations(self, z) -> np.ndarray:
        """All hidden pre-activations y_l (concatenated in neuron order), shape (N, n_neurons) or (n_neurons,)."""
        z = self._check_z(z)
        o = np.atleast_2d(z)
        out = []
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            y = o @ w.T + b
            out.append(y)
            o = np.maximum(y, 0.0)
        res = np.concatenate(out, axis=1)
        return res[0] if z.ndim == 1 else res

    def raw_output(self, z) -> np.ndarray:
        z = self._check_z(z)
        o = np.atleast_2d(z)
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            o = np.maximum(o @ w.T + b, 0.0)
        y = o @ self.weights[-1].T + self.biases[-1]
        return y[0] if z.ndim == 1 else y

    def forward(self, z) -> np.ndarray:
        """x_next = E x + F y(z) for z of shape (d,) or (N, d)."""
        z = self._check_z(z)
        E, F = self.output_map
        y = np.atleast_2d(self.raw_output(z))
        x = np.atleast_2d(z)[:, : self.n_state]
        xn = x @ E.T + y @ F.T
        return xn[0] if z.ndim == 1 else xn

    __call__ = forward

    def pattern(self, z) -> np.ndarray:
        """Activation pattern (eq. 12): neuron active iff its pre-activation >= 0."""
        return self.preactivations(z) >= 0.0

    # ------------------------------------------------------------------ affine maps
    def _check_pattern(self, pattern) -> np.ndarray:
        p = np.asarray(pattern)
        if p.ndim != 1 or p.shape[0] < self.n_neurons:
            raise ValueError(f"pattern must be a 1-D array of length >= n_neurons={self.n_neurons}, got shape {p.shape}")
        return p[: self.n_neurons].astype(bool)

    def preactivation_affine(self, pattern) -> tuple[np.ndarray, np.ndarray]:
        """(G, g): pre-activations of all neurons = G z + g where earlier layers follow `pattern` (eq. 19).

        Row j of layer l uses only the bits of layers < l.  Extra bits beyond n_neurons (region faces)
        are ignored.
        """
        p = self._check_pattern(pattern)
        M, m = np.eye(self.dim), np.zeros(self.dim)
        G, g = [], []
        for l, (w, b) in enumerate(zip(self.weights[:-1], self.biases[:-1])):
            Gl, gl = w @ M, w @ m + b
            G.append(Gl)
            g.append(gl)
            lam = p[self._offsets[l]: self._offsets[l + 1]].astype(float)
            M, m = lam[:, None] * Gl, lam * gl
        return np.vstack(G), np.concatenate(g)

    def output_affine(self, pattern) -> tuple[np.ndarray, np.ndarray]:
        """(M, m): raw output y = M z + m on the cell of `pattern`."""
        p = self._check_pattern(pattern)
        M, m = np.eye(self.dim), np.zeros(self.dim)
        for l, (w, b) in enumerate(zip(self.weights[:-1], self.biases[:-1])):
            lam = p[self._offsets[l]: self._offsets[l + 1]].astype(float)
            M, m = lam[:, None] * (w @ M), lam * (w @ m + b)
        return self.weights[-1] @ M, self.weights[-1] @ m + self.biases[-1]

    def affine(self, pattern) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, c) with x_next = A x + B u + c on the cell of `pattern` (eq. 14 generalised to L layers)."""
        M, m = self.output_affine(pattern)
        E, F = self.output_map
        AB = F @ M
        AB[:, : self.n_state] += E
        return AB[:, : self.n_state].copy(), AB[:, self.n_state:].copy(), F @ m

    # ------------------------------------------------------------------ save / load
    def save(self, path) -> None:
        """Save as .npz (no pickle): weights, biases, output map and metadata (JSON)."""
        arrays = {f"W{i}": w for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases)})
        arrays["E"], arrays["F"] = self.output_map
        meta = dict(n_state=self.n_state, n_input=self.n_input, target=self.target, dt=self.dt,
                    n_layers=len(self.weights))
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(Path(path), **arrays)

    @classmethod
    def load(cls, path) -> "ReLUNetwork":
        with np.load(Path(path), allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            k = meta["n_layers"]
            return cls([f[f"W{i}"] for i in range(k)], [f[f"b{i}"] for i in range(k)],
                       meta["n_state"], meta["n_input"], meta["target"], (f["E"], f["F"]), meta["dt"])

    def __repr__(self) -> str:
        return (f"ReLUNetwork({self.dim} -> {' -> '.join(map(str, self.layer_sizes))} -> "
                f"{self.weights[-1].shape[0]}, target={self.target!r})")
