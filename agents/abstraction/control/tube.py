"""Modes, terminal sets and tube sets of the tube-MPC (``tube_mpc``).

A *mode* is any object with an affine map ``A, B, c`` (x+ = A x + B u + c, eq. 14) and a joint
polytope H [x; u] <= h (``mode.polytope.A / .b``, e.g. a partition ``Cell``, or ``mode.H / .h``),
keyed by ``mode.key`` when it has one. Terminal sets are state polytopes (the target box) or the
joint polytope of the next cell. Error sets are zonotopes with centre 0 (generator matrices):
order reduction (Girard) and the outer approximation of the minimal RPI set (Rakovic et al. 2005).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# ---------------------------------------------------------------- adapters
def joint_polytope(mode):
    """(H, h) of a mode's joint polytope H [x; u] <= h (HPolytope ``polytope.A/b`` or ``H/h``)."""
    poly = getattr(mode, "polytope", None)
    if poly is not None and hasattr(poly, "A"):
        return np.asarray(poly.A, dtype=float), np.asarray(poly.b, dtype=float).ravel()
    if hasattr(mode, "H"):
        return np.asarray(mode.H, dtype=float), np.asarray(mode.h, dtype=float).ravel()
    raise ValueError(f"mode {mode!r} has neither polytope.A/b nor H/h")


def affine_map(mode):
    """(A, B, c) of a mode: x+ = A x + B u + c (eq. 14/25)."""
    return (np.asarray(mode.A, dtype=float), np.asarray(mode.B, dtype=float),
            np.asarray(mode.c, dtype=float).ravel())


def mode_key(mode):
    k = getattr(mode, "key", None)
    return k if k is not None else id(mode)


@dataclass
class Terminal:
    """Terminal constraint: ``joint=False``: H x_N <= h;  ``joint=True``: H [x_N; u_N] <= h for some
    u_N (the next cell).  ``gain``: error gain used for tightening a joint terminal (default: the
    last step's).  ``key``: cache key."""

    H: np.ndarray
    h: np.ndarray
    joint: bool = False
    gain: np.ndarray | None = None
    key: object = None
    tighten: np.ndarray | None = None      # bool per row (True: tighten by the tube); None: all


def terminal_from_mode(mode, gain=None, tighten=None) -> Terminal:
    H, h = joint_polytope(mode)
    return Terminal(H, h, True, gain, ("mode", mode_key(mode)), tighten)


def terminal_box(low, high) -> Terminal:
    low, high = np.asarray(low, float), np.asarray(high, float)
    n = low.size
    H = np.vstack([np.eye(n), -np.eye(n)])
    h = np.concatenate([high, -low])
    keep = np.isfinite(h)
    return Terminal(H[keep], h[keep], False, None, ("box", low.tobytes(), high.tobytes()))


# ---------------------------------------------------------------- zonotopes / mRPI
def reduce_zonotope(G: np.ndarray, max_generators: int) -> np.ndarray:
    """Outer order reduction (Girard): keep the longest generators, box the rest."""
    n, q = G.shape
    if q <= max_generators:
        return G
    keep = max(max_generators - n, 0)
    aG = np.abs(G)
    score = aG.sum(0) - aG.max(0)
    order = np.argsort(-score)
    box = aG[:, order[keep:]].sum(1)
    return np.hstack([G[:, order[:keep]], np.diag(box)])


def mrpi_outer(A_K: np.ndarray, eps: np.ndarray, a_max: float = 0.02, s_max: int = 200):
    """Outer approximation of the minimal RPI set of e+ = A_K e + w, |w_j| <= eps_j (Rakovic 2005).

    Returns (generators, a, s): Z = (1 - a)^{-1} sum_{k<s} A_K^k W as a zonotope; None if no s <= s_max
    achieves A_K^s W within a W with a <= a_max (then use the stage-wise tube).
    """
    n = A_K.shape[0]
    eps = np.asarray(eps, float)
    W = np.diag(eps)
    gens, M = [W], np.eye(n)
    for s in range(1, s_max + 1):
        M = A_K @ M
        img = np.abs(M) @ eps
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(eps > 0, img / np.where(eps > 0, eps, 1.0),
                             np.where(img > 1e-15, np.inf, 0.0))
        a = float(ratio.max()) if n else 0.0
        if a <= a_max:
            G = np.hstack(gens) / (1.0 - a)
            return G, a, s
        gens.append(M @ W)
    return None
