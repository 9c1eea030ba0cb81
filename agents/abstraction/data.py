"""Transitions given to the agent (``learn(data=...)``) and the coverage of the domain by data.

* :func:`as_transitions` - (X, U, X_next) from a triple of arrays, a mapping or an ``.npz`` file
  with keys ``X``, ``U``, ``X_next``, or a Minari dataset (recorded on the wrapped env, so that
  the observations are the state: X_next of a step is the next step's X), checked against the
  task's sizes; ValueError naming the bad array.
* :func:`coverage` - how the data cover the joint domain D = X x U: the share of the cells of a
  coarse grid over D holding fewer than k samples, and per dimension the least-filled bin.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

KEYS = ("X", "U", "X_next")


def _minari_arrays(dataset) -> dict:
    """X, U, X_next of every episode of a Minari dataset (observations = states)."""
    X, U, X_next = [], [], []
    for episode in dataset.iterate_episodes():
        obs = np.asarray(episode.observations, dtype=np.float64)
        if obs.ndim != 2:
            raise ValueError(f"Minari episode {episode.id}: observations must be state vectors "
                             f"(record the wrapped env), got shape {obs.shape}")
        X.append(obs[:-1]), U.append(np.asarray(episode.actions, dtype=np.float64)), X_next.append(obs[1:])
    if not X:
        raise ValueError("the Minari dataset has no episodes")
    return {"X": np.concatenate(X), "U": np.concatenate(U), "X_next": np.concatenate(X_next)}


def as_transitions(data, n_state: int, n_action: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(X, U, X_next, source) of ``data`` (module doc); source names where they came from
    ("arrays", "npz <path>", "minari <id>")."""
    if isinstance(data, (str, Path)):
        path = Path(data)
        with np.load(path) as npz:
            missing = [k for k in KEYS if k not in npz.files]
            if missing:
                raise ValueError(f"{path} lacks array(s) {missing}; it has {npz.files}")
            arrays, source = {k: npz[k] for k in KEYS}, f"npz {path}"
    elif hasattr(data, "iterate_episodes"):
        arrays = _minari_arrays(data)
        source = f"minari {getattr(getattr(data, 'spec', None), 'dataset_id', '')}".strip()
    elif isinstance(data, Mapping):
        missing = [k for k in KEYS if k not in data]
        if missing:
            raise ValueError(f"data lacks key(s) {missing}; expected {list(KEYS)}, got {sorted(data)}")
        arrays, source = {k: data[k] for k in KEYS}, "arrays"
    else:
        try:
            arrays, source = dict(zip(KEYS, data, strict=True)), "arrays"
        except (TypeError, ValueError) as err:
            raise ValueError("data must be (X, U, X_next), a dict or .npz file with those keys, or a "
                             f"Minari dataset; got {type(data).__name__}") from err
    widths = {"X": n_state, "U": n_action, "X_next": n_state}
    out = []
    for key in KEYS:
        try:
            a = np.asarray(arrays[key], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"data {key} must be numeric") from err
        if a.ndim != 2 or a.shape[1] != widths[key]:
            raise ValueError(f"data {key} must have shape (N, {widths[key]}), got {a.shape}")
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            raise ValueError(f"data {key} contains NaN/inf in {bad.sum()} row(s), first row "
                             f"{int(np.flatnonzero(bad)[0])}")
        out.append(a)
    rows = {k: a.shape[0] for k, a in zip(KEYS, out)}
    if len(set(rows.values())) != 1:
        raise ValueError(f"data X, U, X_next must have the same number of rows, got {rows}")
    if rows["X"] < 2:
        raise ValueError(f"data X has {rows['X']} row(s); need at least 2 (training and held-out)")
    return out[0], out[1], out[2], source


def coverage(X, U, lower, upper, bins: int = 4, min_samples: int = 5, histogram_bins: int = 10,
             state_names=(), action_names=()) -> dict:
    """Coverage of D = [lower, upper] (joint state-input box) by the pairs z = (x, u).

    ``grid``: D cut into ``bins`` intervals per dimension (bins^d cells); the share of those cells
    with fewer than ``min_samples`` samples (``sparse_fraction``) and with none
    (``empty_fraction``). ``per_dimension``: each coordinate's histogram over its range
    (``histogram_bins`` bins) - the smallest bin count and the empty bins. ``outside_fraction``:
    samples outside D (not counted in the grid)."""
    X, U = np.asarray(X, float), np.asarray(U, float)
    Z = np.hstack([X, U])
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = Z.shape[1]
    names = [*(state_names or (f"x{i}" for i in range(X.shape[1]))),
             *(action_names or (f"u{j}" for j in range(U.shape[1])))]
    inside = np.all((Z >= lower) & (Z <= upper), axis=1)
    unit = (Z[inside] - lower) / (upper - lower)
    index = np.minimum((unit * bins).astype(int), bins - 1)
    counts = np.unique(index, axis=0, return_counts=True)[1] if len(index) else np.zeros(0, int)
    cells = bins ** d
    per_dimension = []
    for j in range(d):
        hist = np.histogram(unit[:, j], bins=histogram_bins, range=(0.0, 1.0))[0]
        per_dimension.append({"name": names[j], "min_bin_count": int(hist.min()),
                              "empty_bins": int((hist == 0).sum())})
    return {"samples": int(len(Z)), "outside_fraction": float(1 - inside.mean()),
            "grid": {"bins_per_dimension": bins, "cells": cells, "min_samples": min_samples,
                     "sparse_fraction": float(1 - (counts >= min_samples).sum() / cells),
                     "empty_fraction": float(1 - len(counts) / cells)},
            "histogram_bins": histogram_bins, "per_dimension": per_dimension}
