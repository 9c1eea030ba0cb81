"""Approximation error bound eps per state dimension (eq. 15), each kind under its own name.

* "heldout_max", "heldout_q50/q90/q99", "heldout_mean": |x_next - NN(x, u)| on held-out transitions.
* "lipschitz": a data-driven covering bound
      eps_i <= max_j |e_i(z_j)| + (L_net,i + L_sys,i) * r_cover,
  where e = f - NN on the samples z_j, L_net,i = max over cells of the 2-norm of row i of [A B]
  (exact Lipschitz constant of the piecewise-affine net over the cells given: the cells met by the
  data, or an enumeration), L_sys,i the largest slope |f_i(z) - f_i(z')| / ||z - z'|| over
  nearest-neighbour data pairs (an estimate, not a guarantee), and r_cover the covering radius of
  the samples in D (largest distance from a dense set of random points of D to the nearest
  sample).  Distances are Euclidean in z = [x, u].

Torch-free.  The tube uses whichever bound the caller names: ``bound[name]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .network import ReLUNetwork


@dataclass
class ErrorBound:
    bounds: dict = field(default_factory=dict)     # name -> per-dim array
    details: dict = field(default_factory=dict)    # components of the covering bound etc.

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.bounds:
            raise ValueError(f"unknown bound {name!r}; available: {sorted(self.bounds)}")
        return self.bounds[name]

    def names(self) -> list[str]:
        return sorted(self.bounds)

    def to_dict(self) -> dict:
        conv = lambda v: np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
        return {"bounds": {k: conv(v) for k, v in self.bounds.items()},
                "details": {k: conv(v) for k, v in self.details.items()}}


def _check(network, X, U, X_next):
    X, U, X_next = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (X, U, X_next))
    if X.shape[1] != network.n_state or U.shape[1] != network.n_input or X_next.shape != X.shape \
            or U.shape[0] != X.shape[0]:
        raise ValueError(f"shapes X {X.shape}, U {U.shape}, X_next {X_next.shape} do not fit "
                         f"n_state={network.n_state}, n_input={network.n_input}")
    if X.shape[0] < 1:
        raise ValueError("need at least one transition")
    return X, U, X_next


def heldout_errors(network: ReLUNetwork, X, U, X_next, quantiles=(0.5, 0.9, 0.99)) -> ErrorBound:
    """Max, mean and quantiles of |x_next - NN(x, u)| per state dim on held-out transitions;
    ``details["max_at"]``: per state dim, the held-out (x, u) of its largest error (where the
    model is worst: e.g. a step the system clips, which a continuous model cannot follow)."""
    X, U, X_next = _check(network, X, U, X_next)
    Z = np.hstack([X, U])
    err = np.abs(X_next - network.forward(Z))
    out = ErrorBound()
    out.bounds["heldout_max"] = err.max(axis=0)
    out.details["max_at"] = Z[err.argmax(axis=0)]
    out.bounds["heldout_mean"] = err.mean(axis=0)
    for q in quantiles:
        out.bounds[f"heldout_q{round(100 * q):02d}"] = np.quantile(err, q, axis=0)
    out.details["n_heldout"] = int(X.shape[0])
    return out


def coverage(network: ReLUNetwork, epsilon, X, U, X_next) -> tuple[float | None, np.ndarray | None]:
    """(fraction of the transitions with |x_next - NN(x, u)| <= epsilon in every state dimension,
    largest error per dimension); (None, None) without a finite transition.  Rows with a
    non-finite next state (an episode cut short) are skipped."""
    X, U, X_next = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (X, U, X_next))
    keep = np.all(np.isfinite(X_next), axis=1)
    if not keep.any():
        return None, None
    err = np.abs(X_next[keep] - network.forward(np.hstack([X[keep], U[keep]])))
    return float(np.mean(np.all(err <= np.asarray(epsilon, float), axis=1))), err.max(0)


def net_lipschitz(network: ReLUNetwork, patterns) -> np.ndarray:
    """Per output dim, max over the given cells' patterns of ||row i of [A B]||_2."""
    L = np.zeros(network.n_state)
    for p in np.atleast_2d(patterns):
        A, B, _ = network.affine(p)
        L = np.maximum(L, np.linalg.norm(np.hstack([A, B]), axis=1))
    return L


def system_lipschitz(Z, X_next, k: int = 8) -> np.ndarray:
    """Per state dim, max slope |f_i(z) - f_i(z')| / ||z - z'|| over k-nearest-neighbour pairs."""
    tree = cKDTree(Z)
    dist, idx = tree.query(Z, k=min(k + 1, Z.shape[0]))
    dist, idx = dist[:, 1:], idx[:, 1:]
    ok = dist > 1e-12
    diff = np.abs(X_next[idx] - X_next[:, None, :])            # (N, k, n)
    slope = np.where(ok[..., None], diff / np.where(ok, dist, 1.0)[..., None], 0.0)
    return slope.reshape(-1, X_next.shape[1]).max(axis=0)


def covering_radius(Z, lower, upper, n_probe: int = 20000, seed: int = 0) -> float:
    """Largest distance from random probe points of D (and its corners, d <= 10) to the nearest sample."""
    rng = np.random.default_rng(seed)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    probes = lower + (upper - lower) * rng.random((n_probe, lower.size))
    if lower.size <= 10:
        corners = np.array(np.meshgrid(*[[0, 1]] * lower.size, indexing="ij")).reshape(lower.size, -1).T
        probes = np.vstack([probes, np.where(corners, upper, lower)])
    return float(cKDTree(Z).query(probes)[0].max())


def error_bound(network: ReLUNetwork, X, U, X_next, X_train=None, U_train=None, X_next_train=None,
                lower=None, upper=None, patterns=None, quantiles=(0.5, 0.9, 0.99), seed: int = 0) -> ErrorBound:
    """All bounds: held-out statistics on (X, U, X_next), and with the training transitions and
    the domain D = [lower, upper] also the Lipschitz covering bound ("lipschitz").  `patterns`:
    cells for L_net (default: the patterns met by all the given data)."""
    out = heldout_errors(network, X, U, X_next, quantiles)
    if X_train is None or lower is None or upper is None:
        return out
    Xt, Ut, Xnt = _check(network, X_train, U_train, X_next_train)
    Zt = np.hstack([Xt, Ut])
    Zall = np.vstack([Zt, np.hstack([np.atleast_2d(X), np.atleast_2d(U)])])
    Xn_all = np.vstack([Xnt, np.atleast_2d(X_next)])
    if patterns is None:
        patterns = np.unique(network.pattern(Zall), axis=0)
    L_net = net_lipschitz(network, patterns)
    L_sys = system_lipschitz(Zall, Xn_all)
    r = covering_radius(Zall, lower, upper, seed=seed)
    e_data = np.abs(Xn_all - network.forward(Zall)).max(axis=0)
    out.bounds["lipschitz"] = e_data + (L_net + L_sys) * r
    out.details.update(lipschitz_net=L_net, lipschitz_system=L_sys, covering_radius=r,
                       data_max=e_data, n_cells_for_lipschitz=int(np.atleast_2d(patterns).shape[0]))
    return out
