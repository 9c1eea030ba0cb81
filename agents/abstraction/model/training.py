"""ReLU dynamics model (section 2.2, eq. 13): the only torch module of the project.

`ReLUModel` trains a feed-forward ReLU net on transitions (x, u, x_next) and exports a numpy
:class:`~agents.abstraction.model.network.ReLUNetwork` with the input/output normalisation folded into
the first and last layers.  What the net learns (`target`):

* "next_state":   y = x_next
* "delta":        y = x_next - x
* "acceleration": x = [q, qdot] (half the dims each), y = (qdot_next - qdot) / dt; the next state
  is rebuilt by semi-implicit Euler: qdot_next = qdot + dt y, q_next = q + dt qdot_next.

`fit(X, U, X_next)` derives y from the transitions; `fit_targets(X, U, Y)` trains on given targets
directly (e.g. accelerations measured by the leg's dataset).

Presets: "paper" = Adam lr 1e-3, batch 64, 200 epochs, no lr decay (the paper's training);
"default" = Adam lr 1e-2 with cosine decay to 1e-4, full batch (batch_size=None), 3000 epochs.
Measured on the vehicle (eq. 53, 1500 uniform samples, 5->25, "delta", max |error| over 20,000
held-out uniform transitions, [x, y, theta]): paper [0.0263, 0.0121, 0.0294], default
[0.0210, 0.0113, 0.0120]; rms [0.0029, 0.0019, 0.0040] vs [0.0016, 0.0015, 0.0015].
Both normalise inputs and outputs (folded into the exported weights).
"""

from __future__ import annotations

import numpy as np
import torch

from .network import ReLUNetwork, TARGETS, output_map_for

PRESETS = {
    "paper": dict(lr=1e-3, batch_size=64, epochs=200, cosine=False, lr_min=1e-3, weight_decay=0.0),
    "default": dict(lr=1e-2, batch_size=None, epochs=3000, cosine=True, lr_min=1e-4, weight_decay=0.0),
}


class ReLUModel:
    """Feed-forward ReLU net x_next ~ NN(x, u) (any number of hidden layers).

    Parameters: n_state, n_input; hidden layer widths; target (see module docstring); dt (needed
    for "acceleration"); preset "default" | "paper"; seed; overrides of the preset's keys
    (lr, batch_size, epochs, cosine, lr_min, weight_decay).
    After `fit`, `history = {"train": [...], "val": [...]}` holds the per-epoch MSE on the
    normalised targets.
    """

    def __init__(self, n_state: int, n_input: int, hidden=(25,), target: str = "delta", dt: float | None = None,
                 preset: str = "default", seed: int = 0, **overrides):
        if target not in TARGETS:
            raise ValueError(f"unknown target {target!r}; expected one of {TARGETS}")
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; expected one of {tuple(PRESETS)}")
        bad = set(overrides) - set(PRESETS[preset])
        if bad:
            raise ValueError(f"unknown training options {sorted(bad)}; expected some of {sorted(PRESETS[preset])}")
        hidden = tuple(int(h) for h in hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"hidden must list >= 1 positive widths, got {hidden}")
        self.n_state, self.n_input, self.hidden = int(n_state), int(n_input), hidden
        self.target, self.dt, self.preset, self.seed = target, dt, preset, int(seed)
        self.output_map = output_map_for(target, self.n_state, dt)      # validates dt / n_state
        self.n_out = self.output_map[1].shape[1]
        self.options = {**PRESETS[preset], **overrides}
        self.history = {"train": [], "val": []}
        self._net = None
        self._norm = None

    # ------------------------------------------------------------------ data
    def targets_from_transitions(self, X, U, X_next) -> np.ndarray:
        """The net's training target y for transitions (see module docstring)."""
        X, X_next = np.asarray(X, float), np.asarray(X_next, float)
        if self.target == "next_state":
            return X_next.copy()
        if self.target == "delta":
            return X_next - X
        k = self.n_state // 2
        return (X_next[:, k:] - X[:, k:]) / self.dt

    def _check(self, X, U, Y=None, ny=None):
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_state:
            raise ValueError(f"X must have shape (N, {self.n_state}), got {X.shape}")
        if U.ndim != 2 or U.shape != (X.shape[0], self.n_input):
            raise ValueError(f"U must have shape ({X.shape[0]}, {self.n_input}), got {U.shape}")
        if Y is not None:
            Y = np.asarray(Y, dtype=float)
            if Y.shape != (X.shape[0], ny):
                raise ValueError(f"targets must have shape ({X.shape[0]}, {ny}), got {Y.shape}")
        for name, a in (("X", X), ("U", U), ("targets", Y)):
            if a is not None and not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN/inf")
        return X, U, Y

    # ------------------------------------------------------------------ training
    def fit(self, X, U, X_next, X_val=None, U_val=None, X_next_val=None, progress: bool = False) -> "ReLUModel":
        """Train on transitions; optional validation transitions give history["val"]."""
        X, U, X_next = self._check(X, U, X_next, self.n_state)
        val = None
        if X_val is not None:
            Xv, Uv, Xnv = self._check(X_val, U_val, X_next_val, self.n_state)
            val = (Xv, Uv, self.targets_from_transitions(Xv, Uv, Xnv))
        return self._train(X, U, self.targets_from_transitions(X, U, X_next), val, progress)

    def fit_targets(self, X, U, Y, X_val=None, U_val=None, Y_val=None, progress: bool = False) -> "ReLUModel":
        """Train on (z, y) pairs directly (y in the target's units, e.g. accelerations)."""
        X, U, Y = self._check(X, U, Y, self.n_out)
        val = None
        if X_val is not None:
            val = self._check(X_val, U_val, Y_val, self.n_out)
        return self._train(X, U, Y, val, progress)

    def _train(self, X, U, Y, val, progress):
        o = self.options
        n_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            torch.manual_seed(self.seed)
            gen = torch.Generator().manual_seed(self.seed)
            Z = np.hstack([X, U])
            mz, sz = Z.mean(0), Z.std(0)
            my, sy = Y.mean(0), Y.std(0)
            sz = np.where(sz > 1e-12, sz, 1.0)
            sy = np.where(sy > 1e-12, sy, 1.0)
            self._norm = (mz, sz, my, sy)
            zt = torch.tensor((Z - mz) / sz, dtype=torch.float64)
            yt = torch.tensor((Y - my) / sy, dtype=torch.float64)
            if val is not None:
                zv = torch.tensor((np.hstack([val[0], val[1]]) - mz) / sz, dtype=torch.float64)
                yv = torch.tensor((val[2] - my) / sy, dtype=torch.float64)
            layers, width = [], Z.shape[1]
            for h in self.hidden:
                layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
                width = h
            layers.append(torch.nn.Linear(width, self.n_out))
            net = torch.nn.Sequential(*layers).double()
            opt = torch.optim.Adam(net.parameters(), lr=o["lr"], weight_decay=o["weight_decay"])
            n = zt.shape[0]
            epochs, bs = int(o["epochs"]), int(o["batch_size"] or n)
            sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=o["lr_min"])
                     if o["cosine"] else None)
            self.history = {"train": [], "val": []}
            it = range(epochs)
            if progress:
                from tqdm.auto import tqdm
                it = tqdm(it, desc="fit", leave=False)
            for _ in it:
                perm = torch.randperm(n, generator=gen) if bs < n else torch.arange(n)
                total = 0.0
                for s in range(0, n, bs):
                    idx = perm[s: s + bs]
                    opt.zero_grad()
                    loss = torch.mean((net(zt[idx]) - yt[idx]) ** 2)
                    loss.backward()
                    opt.step()
                    total += float(loss.detach()) * idx.numel()
                self.history["train"].append(total / n)
                if sched is not None:
                    sched.step()
                if val is not None:
                    with torch.no_grad():
                        self.history["val"].append(float(torch.mean((net(zv) - yv) ** 2)))
            self._net = net
            self._exported = None
        finally:
            torch.set_num_threads(n_threads)
        return self

    # ------------------------------------------------------------------ use
    def export(self) -> ReLUNetwork:
        """Numpy ReLUNetwork with normalisation folded in: W1' = W1 diag(1/sz), b1' = b1 - W1' mz,
        W_out' = diag(sy) W_out, b_out' = sy * b_out + my."""
        if self._net is None:
            raise ValueError("model is not trained: call fit() first")
        if getattr(self, "_exported", None) is not None:
            return self._exported
        mz, sz, my, sy = self._norm
        lin = [m for m in self._net if isinstance(m, torch.nn.Linear)]
        W = [m.weight.detach().numpy().astype(float).copy() for m in lin]
        B = [m.bias.detach().numpy().astype(float).copy() for m in lin]
        W[0] = W[0] / sz[None, :]
        B[0] = B[0] - W[0] @ mz
        W[-1] = sy[:, None] * W[-1]
        B[-1] = sy * B[-1] + my
        self._exported = ReLUNetwork(W, B, self.n_state, self.n_input, self.target, self.output_map, self.dt)
        return self._exported

    def predict(self, X, U) -> np.ndarray:
        """x_next predicted for states X (N, n) and inputs U (N, m)."""
        X, U, _ = self._check(np.atleast_2d(X), np.atleast_2d(U))
        return self.export().forward(np.hstack([X, U]))
