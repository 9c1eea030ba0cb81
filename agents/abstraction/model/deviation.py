"""How far the network departs from a cell's affine map on the cell enlarged by a tube.

On cell sigma (activation pattern lambda) the network is the affine map f_sigma (eq. 14):
x_next = A_sigma x + B_sigma u + c_sigma.  The tube-MPC's error dynamics (eq. 31)

    e+ = (A_sigma - B_sigma K) e + w,      |w| <= eps,

assume the real pair z = (x, u) lies in sigma.  With the nominal pair z_bar in sigma and the real
pair z = z_bar + delta, delta in the joint tube T = {(e, -K e) : e in E} (E a zonotope with centre
0, generators G; T has generators J = [G; -K G]), the real next state is

    x+ = f(z) + w = f_sigma(z) + d(z) + w,   so   e+ = (A_sigma - B_sigma K) e + d + w,

and the tube stays sound when W is enlarged by a bound on the deviation d(z) = f(z) - f_sigma(z)
over sigma + T.  :class:`NetworkDeviation` bounds it exactly from the weights (no sampling):

* Per hidden neuron j with pattern pre-activation y_j(z) = G_j z + g_j (eq. 19; affine on all of
  R^d once the earlier layers follow lambda) and sign s_j = +1 if lambda_j = 1 (active) else -1,
  the **margin** m_j = min_{z in sigma} s_j y_j(z) >= 0 (an LP over the cell; 0 for a neuron whose
  hyperplane bounds the cell) and the tube's support h_j = h_T(G_j) = ||G_j J||_1 (T is symmetric).
  Over sigma + T, s_j y_j >= m_j - h_j.
* Layer by layer, with Delta_j a bound on |y_j(z) - (G_j z + g_j)| (0 in the first layer): the
  neuron's output differs from its pattern's (lambda_j y_j) by at most
  max(Delta_j, max(0, h_j - m_j)) if active, max(0, h_j - m_j + Delta_j) if inactive; the next
  layer's Delta is |W_{l+1}| times those; the deviation of x_next is |F W_{L+1}| times the last
  layer's (F: the output map, ``ReLUNetwork.output_map``).  For one hidden layer this is
  sum_j |F W_2[:, j]| max(0, h_j - m_j): a neuron contributes only where the tube reaches its
  hyperplane.

**Result** (assumptions: the nominal pair lies in sigma; the real pair lies in sigma + T, i.e. the
real error is in E and the applied input is u_bar - K e, unsaturated; the real system differs from
the network by at most eps on D, and sigma + T lies in D): |d_i(z)| <= ``bound(mode, J)[i]`` for
every output i.  The bound is 0 when T = {0} and grows at most linearly with T's size.  Tested
against sampled worst cases in ``tests/test_deviation.py``.
"""
from __future__ import annotations

import numpy as np

from ..geometry import lp


class NetworkDeviation:
    """``bound(mode, J)``: per state dimension, the largest |f(z) - f_sigma(z)| for z in the
    mode's cell enlarged by the zonotope with generators J ((n + m) x q, centre 0); module
    docstring.  ``mode``: a cell (``pattern``, joint polytope ``polytope.A/b``); margins are cached
    per ``mode.key``."""

    def __init__(self, network):
        self.network = network
        self._layers = [w.shape[0] for w in network.weights[:-1]]
        E, F = network.output_map
        self._out = np.abs(F @ network.weights[-1])           # |F W_{L+1}|
        self._abs_w = [np.abs(w) for w in network.weights[1:-1]]
        self._margins: dict = {}
        self._closed: dict = {}                               # mode key -> (K, G_x - G_u K)

    def margins(self, mode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G, active, m): the pattern pre-activations' linear part G (neurons x d), the pattern
        bits, and the margins m_j = min over the cell of s_j y_j (>= 0); cached per mode key."""
        key = getattr(mode, "key", None)
        hit = self._margins.get(key) if key is not None else None
        if hit is not None:
            return hit
        net = self.network
        pattern = np.asarray(mode.pattern)[:net.n_neurons].astype(bool)
        G, g = net.preactivation_affine(pattern)
        s = np.where(pattern, 1.0, -1.0)
        A, b = np.asarray(mode.polytope.A, float), np.asarray(mode.polytope.b, float)
        m = np.empty(net.n_neurons)
        for j in range(net.n_neurons):
            res = lp.linprog(s[j] * G[j], A, b)
            if res.status != "optimal":
                raise ValueError(f"margin LP of neuron {j} on cell {key!r} ended {res.status!r}")
            m[j] = max(0.0, float(res.fun) + s[j] * g[j])
        out = (G, pattern, m)
        if key is not None:
            self._margins[key] = out
        return out

    def bound(self, mode, J) -> np.ndarray:
        """|f(z) - f_sigma(z)| per state dimension over the cell + {J xi : |xi|_inf <= 1}."""
        J = np.asarray(J, float)
        if J.size == 0:
            return np.zeros(self.network.n_state)
        G, active, m = self.margins(mode)
        return self.from_support(active, m, np.abs(G @ J).sum(1))   # h_T(G_j), T symmetric

    def closed_loop_rows(self, mode, K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G_x - G_u K, active, m): the pattern pre-activations' linear part on the error under
        u = u_bar - K e, the pattern bits and the margins (``margins``); cached per mode key
        and gain. For the joint tube of an error set with generators E, G [E; -K E] =
        (G_x - G_u K) E, so ``from_support(active, m, |(G_x - G_u K) E| 1)`` is
        ``bound(mode, [E; -K E])`` (the tube-MPC's inner loop, ``control.condensed``)."""
        G, active, m = self.margins(mode)
        key = getattr(mode, "key", None)
        hit = self._closed.get(key) if key is not None else None
        if hit is None or not (hit[0] is K or np.array_equal(hit[0], K)):
            n = self.network.n_state
            hit = (K, (G[:, :n] - G[:, n:] @ K, active, m))
            if key is not None:
                self._closed[key] = hit
        return hit[1]

    def kernel_args(self) -> tuple:
        """``from_support``'s data as the compiled recursion takes it
        (``control.condensed_kernels``): the hidden layers' sizes, |W_{l+1}| of the layers after
        the first flattened with each one's offset, and |F W_{L+1}|."""
        sizes = np.array(self._layers, np.int64)
        flat = np.concatenate([w.ravel() for w in self._abs_w]) if self._abs_w else np.zeros(0)
        at = np.cumsum([0] + [w.size for w in self._abs_w], dtype=np.int64)
        return sizes, flat.astype(float), at, np.ascontiguousarray(self._out, dtype=float)

    def from_support(self, active, m, h) -> np.ndarray:
        """The bound from the tube's support h_j in each neuron's normal direction, given the
        pattern bits and margins of ``margins`` (module docstring)."""
        reach = h - m
        if len(self._layers) == 1:        # one hidden layer: sum_j |F W_2[:, j]| max(0, h_j - m_j)
            return self._out @ np.maximum(reach, 0.0)
        dev = None
        delta = np.zeros(self._layers[0])
        start = 0
        for l, size in enumerate(self._layers):
            sl = slice(start, start + size)
            a, r = active[sl], reach[sl]
            dev = np.where(a, np.maximum(delta, np.maximum(r, 0.0)), np.maximum(r + delta, 0.0))
            if l + 1 < len(self._layers):
                delta = self._abs_w[l] @ dev
            start += size
        return self._out @ dev
