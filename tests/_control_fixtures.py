"""Shared hand-built modes for the control tests (no partition/polytope imports)."""
from dataclasses import dataclass

import numpy as np


@dataclass
class Mode:
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    H: np.ndarray
    h: np.ndarray
    key: str

    def contains(self, z, tol=1e-7):
        return bool(np.all(self.H @ z <= self.h + tol))


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = lo.size
    return np.vstack([np.eye(d), -np.eye(d)]), np.concatenate([hi, -lo])


def double_integrator(dt=0.1, c=(0.0, 0.0)):
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[0.5 * dt * dt], [dt]])
    return A, B, np.asarray(c, float)


def pwa_cells(edges=(-2.0, -1.0, 0.0, 1.0, 2.0), dt=0.1):
    """A 2-D double-integrator-like PWA system: cell j covers edges[j] <= x1 <= edges[j+1], with its
    own damping / input gain / drift (so the maps differ across cells)."""
    modes = []
    for j in range(len(edges) - 1):
        damp = 0.05 * j
        gain = 1.0 + 0.3 * j
        A = np.array([[1.0, dt], [0.0, 1.0 - damp * dt]])
        B = np.array([[0.5 * dt * dt * gain], [dt * gain]])
        c = np.array([0.0, 0.02 * (j - 1.5) * dt])
        H, h = box([edges[j], -1.5, -1.0], [edges[j + 1], 1.5, 1.0])
        modes.append(Mode(A, B, c, H, h, f"cell{j}"))
    return modes
