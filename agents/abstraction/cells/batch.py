"""The piecewise-affine model on many points at once, without building their cells.

A rollout through the cells (``TubeMPC.rollout_modes``) locates each (x, u) in its cell and
applies the cell's affine map (eq. 14).  Locating a point whose pattern has not been met yet
builds its cell (rows, Chebyshev ball: ~1 ms), which makes scoring hundreds of random input
sequences (``control.trajectory.sampled_starts``) slow where they wander into new cells.  What a
rollout needs of a cell is less than the cell: its activation pattern sigma (eq. 12), its affine
map, and whether it is a barrier.  All three follow from the pattern alone:

* the pattern of z = [x; u] (clipped to D, as ``CellComplex.locate`` clips) is the sign of the
  pre-activations along z's own ReLU path, then of the region faces (``patterns``);
* the map of pattern sigma at z is the network with sigma's masks,
  x+ = E x + F (W_L (lambda_{L-1} * (... lambda_1 * (W_1 z + b_1) ...)) + b_L) = A_sigma x +
  B_sigma u + c_sigma (eqs. 14, 19; ``next_state``), the same affine function as the cell's map,
  rounded differently;
* a cell is a barrier iff all its bits of some obstacle say "inside", where every obstacle is
  refined into the complex (``CellLabels.barrier_key``'s rule; ``barrier``).

A point on a cell boundary gets the pattern with the boundary bit active (>= 0), where ``locate``
takes the cell of a nearby point: both maps agree at the point itself (the network is continuous),
the barrier flags may not.  The one boundary a rollout meets often, a point clipped onto a wall
of D, gets the bit of each region face that does not cut D (a face on that wall) from the side D
lies on, as every cell has it.
"""
from __future__ import annotations

import numpy as np

__all__ = ["BatchModel"]


class BatchModel:
    """Patterns, maps and barrier flags of many points (module docstring).

    complex: the ``CellComplex``; labels: its ``CellLabels`` or None (no obstacles).  Build it
    with ``for_complex``, which returns None where the barrier flag cannot be read off the
    pattern (an obstacle not refined into the complex)."""

    def __init__(self, complex, spans=()):
        net = complex.network
        self.lower, self.upper = complex.lower, complex.upper
        self.n = net.n_state
        self._hidden = list(zip(net.weights[:-1], net.biases[:-1]))
        self._out = (net.weights[-1], net.biases[-1])
        E, F = net.output_map
        self._E, self._F = np.asarray(E, float), np.asarray(F, float)
        self._R, self._r0 = complex._R, complex._r0
        self._const = np.flatnonzero(complex._bit_const >= 0)     # faces not cutting D
        self._const_bits = complex._bit_const[self._const] == 1
        self._spans = [(int(a), int(b)) for a, b in spans]     # obstacle bit ranges
        # every span's columns side by side, and where each starts (one reduceat for them all)
        self._span_cols = np.concatenate([np.arange(a, b) for a, b in self._spans]) \
            if self._spans else np.zeros(0, int)
        self._span_starts = np.cumsum([0] + [b - a for a, b in self._spans[:-1]])

    @classmethod
    def for_complex(cls, complex, labels=None) -> "BatchModel | None":
        if labels is None or not labels.obstacles:
            return cls(complex)
        if any(i is None for i in labels.obstacle_index):
            return None
        spans = []
        for i in labels.obstacle_index:
            bits = complex.region_bits[i]
            if bits.size == 0:          # an obstacle with no face inside D covers D
                return None
            spans.append((bits[0], bits[-1] + 1))              # a region's bits are contiguous
        return cls(complex, spans)

    def patterns(self, Z) -> np.ndarray:
        """(S, n_bits) bool: the pattern of each row of Z, clipped to D (neurons, then faces)."""
        Zc = np.minimum(np.maximum(np.asarray(Z, float), self.lower), self.upper)
        bits, o = [], Zc
        for W, b in self._hidden:
            y = o @ W.T + b
            bits.append(y >= 0.0)
            o = np.maximum(y, 0.0)
        bits.append(Zc @ self._R.T + self._r0 >= 0.0)
        bits = np.hstack(bits)
        bits[:, self._const] = self._const_bits     # a point clipped onto such a face's wall
        return bits

    def barrier(self, bits) -> np.ndarray:
        """(S,) bool: whether each pattern's cell is a barrier (inside some obstacle)."""
        if not self._spans:
            return np.zeros(len(bits), dtype=bool)
        inside = ~np.logical_or.reduceat(bits[:, self._span_cols], self._span_starts, axis=1)
        return inside.any(axis=1)

    def next_state(self, Z, bits) -> np.ndarray:
        """(S, n): A_sigma x + B_sigma u + c_sigma at each row z = [x; u] of Z (not clipped), with
        sigma the row's pattern in ``bits``."""
        Z = np.asarray(Z, float)
        o, k = Z, 0
        for W, b in self._hidden:
            h = b.size
            o = (o @ W.T + b) * bits[:, k:k + h]
            k += h
        W, b = self._out
        return Z[:, :self.n] @ self._E.T + (o @ W.T + b) @ self._F.T
