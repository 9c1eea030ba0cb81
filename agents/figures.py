"""Figures of section 6: partitions with the plan and trajectory, loss curves, tubes, phase portraits.

Every function takes plain data (arrays, lists of dicts from the agent's step log) and writes one
PNG; matplotlib runs with the headless Agg back-end.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from agents.abstraction.geometry.polytope import HPolytope  # noqa: E402


def slice_cells(complex_, z0, dims=(0, 1), grid: int = 60):
    """The cells met by the 2-D slice of D through z0 along ``dims``, with their slice polygons.

    Returns a list of (cell, vertices (k, 2)). Cells are found by sampling a grid on the slice
    (lazy: nothing else is built); each polygon is the exact slice {s : A (z0 + P s) <= b}.
    """
    z0 = np.asarray(z0, float)
    lo, hi = complex_.lower[list(dims)], complex_.upper[list(dims)]
    P = np.zeros((complex_.dim, 2))
    P[dims[0], 0] = P[dims[1], 1] = 1.0
    base = z0.copy()
    base[list(dims)] = 0.0
    seen, out = set(), []
    for a in np.linspace(lo[0], hi[0], grid):
        for b in np.linspace(lo[1], hi[1], grid):
            z = base + P @ np.array([a, b])
            cell = complex_.cell_at(np.clip(z, complex_.lower, complex_.upper))
            if cell.key in seen:
                continue
            seen.add(cell.key)
            poly = cell.polytope
            sl = HPolytope(poly.A @ P, poly.b - poly.A @ base)
            try:
                verts = sl.vertices_2d()
            except ValueError:
                continue
            if verts is not None and len(verts) >= 3:
                out.append((cell, np.asarray(verts)))
    return out


def plot_partition(path, complex_, labels, z0, dims=(0, 1), trajectory=None, plan_keys=(),
                   names=("x", "y"), title="", grid: int = 60):
    """Fig. 12/15 style: a slice of the cells; initial red, target green, obstacles blue."""
    fig, ax = plt.subplots(figsize=(6, 5.2))
    plan = set(plan_keys)
    for cell, verts in slice_cells(complex_, z0, dims, grid):
        if labels.is_barrier(cell):
            face = "#4a74c9"
        elif labels.is_target(cell):
            face = "#5cb85c"
        elif labels.initial is not None and cell.key == labels.initial.key:
            face = "#d9534f"
        elif cell.key in plan:
            face = "#f6e3a1"
        else:
            face = "white"
        ax.add_patch(Polygon(verts, closed=True, facecolor=face, edgecolor="0.55", lw=0.4))
    if trajectory is not None:
        tr = np.asarray(trajectory)
        ax.plot(tr[:, dims[0]], tr[:, dims[1]], "-", color="navy", lw=1.6, label="real trajectory")
        ax.plot(tr[0, dims[0]], tr[0, dims[1]], "o", color="navy")
        ax.legend(loc="lower left", fontsize=8)
    ax.set_xlim(complex_.lower[dims[0]], complex_.upper[dims[0]])
    ax.set_ylim(complex_.lower[dims[1]], complex_.upper[dims[1]])
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title(title or "cells (slice); red initial, green target, blue obstacle, yellow plan",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_loss(path, history: dict, title="training loss"):
    """Figs. 11b/14b/16b: per-epoch MSE (normalised targets) on a log scale."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name, values in history.items():
        if values:
            ax.semilogy(np.arange(1, len(values) + 1), values, label=name)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised)")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_tube_time(path, runs: dict, dt: float, dim: int = 0, name="theta [rad]", target=None):
    """Fig. 17: real vs nominal over time with the tube band, one panel per disturbance level.

    ``runs``: {label: step log (list of dicts with x, x_bar, tube)}.
    """
    fig, axes = plt.subplots(len(runs), 1, figsize=(6.5, 2.4 * len(runs)), sharex=True, squeeze=False)
    for ax, (label, log) in zip(axes[:, 0], runs.items()):
        x = np.array([s["x"][dim] for s in log])
        xb = np.array([s["x_bar"][dim] for s in log])
        tb = np.array([s["tube"][dim] for s in log])
        t = dt * np.arange(len(log))
        ax.fill_between(t, xb - tb, xb + tb, color="0.8", label="tube")
        ax.plot(t, xb, color="tab:blue", lw=1.2, label="nominal")
        ax.plot(t, x, color="tab:red", lw=1.0, ls="--", label="real")
        if target is not None:
            ax.axhspan(target[0], target[1], color="tab:green", alpha=0.15, label="target")
        ax.set_ylabel(name)
        ax.set_title(label, fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_phase(path, runs: dict, dims=(0, 1), names=("theta", "theta_dot"), every: int = 5):
    """Fig. 18: phase portraits, real and nominal, with the tube's cross-section boxes."""
    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 3.8), squeeze=False)
    for ax, (label, log) in zip(axes[0], runs.items()):
        x = np.array([s["x"] for s in log])
        xb = np.array([s["x_bar"] for s in log])
        tb = np.array([s["tube"] for s in log])
        for k in range(0, len(log), every):
            w, h = 2 * tb[k, dims[0]], 2 * tb[k, dims[1]]
            ax.add_patch(Rectangle((xb[k, dims[0]] - w / 2, xb[k, dims[1]] - h / 2), w, h,
                                   facecolor="0.85", edgecolor="0.6", lw=0.4))
        ax.plot(xb[:, dims[0]], xb[:, dims[1]], color="tab:blue", lw=1.2, label="nominal")
        ax.plot(x[:, dims[0]], x[:, dims[1]], color="tab:red", lw=0.9, ls="--", label="real")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(label, fontsize=9)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
