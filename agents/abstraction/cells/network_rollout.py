"""The network's own rollout with the pattern of every step, compiled with numba.

The tube-MPC's mode-sequence iteration rolls an input sequence through the piecewise-affine
model (``TubeMPC.rollout_modes``): at each step it locates the pair z_k = (x_k, u_k) in a cell
(``CellComplex.locate``: the pattern of z_k clipped to D) and applies that cell's map,
x_{k+1} = A_sigma x_k + B_sigma u_k + c_sigma (eq. 14). Step by step in numpy that is ~17 us of
call overhead per step. :func:`network_rollout` runs the same recursion in one compiled call:
the pattern lambda_k of clip(z_k) (the layers' pre-activations, then the region faces, as
``CellComplex._point_bits``) and

    x_{k+1} = E x_k + F (W_{L+1} a_L + b_{L+1}),  a_l = lambda_k,l * (W_l a_{l-1} + b_l),  a_0 = z_k,

the network with its units fixed to the pattern lambda_k, i.e. the affine map of the cell of
lambda_k evaluated at z_k (eq. 19; equal to A_sigma x_k + B_sigma u_k + c_sigma up to rounding,
also where z_k lies outside D and was clipped for the pattern alone).

With gains ``Ks`` the inputs are the error feedback along a nominal (x_bar, u_bar) instead,
u_k = clip(u_bar_k - K_k (x_k - x_bar_k), u_low, u_high) (eq. 31), written into ``U`` as the
rollout goes: with D's bounds infinite and no region faces that is the network's own rollout
x_{k+1} = NN(x_k, u_k) under the feedback (``CellComplex.feedback_rollout``, the shifted candidate
of ``TrajectoryTracker.shifted_inputs``).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _accumulate(W, v, out):
    """out += W v, each entry accumulated over W's columns in order."""
    for r in range(W.shape[0]):
        acc = out[r]
        for j in range(W.shape[1]):
            acc += W[r, j] * v[j]
        out[r] = acc


@njit(cache=True)
def network_rollout(x0, U, Ks, Xbar, u_low, u_high, lower, upper, F1, f1, Wh, Wh_at, bh, bh_at,
                    sizes, Wout, bout, E, Fo):
    """(xs, bits): the states x_0 .. x_N and each step's pattern bits (module docstring).
    ``Ks`` (N, m, n), ``Xbar`` (N, n): the error feedback's gains and nominal states, U holding
    u_bar on entry and the applied inputs on return (no feedback: ``Ks`` with no rows).
    ``F1``, ``f1``: the first layer stacked over the region faces (``CellComplex._first``);
    ``Wh``, ``bh``: the hidden layers after the first, flattened from ``Wh_at[l]``,
    ``bh_at[l]``; ``sizes``: the hidden layers' sizes; ``Wout``, ``bout``: the output layer;
    ``E``, ``Fo``: the output map x_next = E x + Fo y (``ReLUNetwork.output_map``)."""
    N, m = U.shape
    feedback = Ks.shape[0] > 0
    n = x0.size
    d = n + m
    h1 = sizes[0]
    nfaces = F1.shape[0] - h1
    nneur = 0
    for l in range(sizes.size):
        nneur += sizes[l]
    widest = 0
    for l in range(sizes.size):
        widest = max(widest, sizes[l])
    xs = np.empty((N + 1, n))
    bits = np.empty((N, nneur + nfaces), np.bool_)
    xs[0] = x0
    z = np.empty(d)
    zc = np.empty(d)
    y = np.empty(F1.shape[0])
    o = np.empty(widest)              # the clipped point's activations (for the pattern)
    a = np.empty(widest)              # the point's values under that pattern
    o2 = np.empty(widest)
    a2 = np.empty(widest)
    yout = np.empty(Wout.shape[0])
    for k in range(N):
        if feedback:
            for r in range(m):
                acc = U[k, r]
                for j in range(n):
                    acc -= Ks[k, r, j] * (xs[k, j] - Xbar[k, j])
                U[k, r] = min(max(acc, u_low[r]), u_high[r])
        for j in range(n):
            z[j] = xs[k, j]
        for j in range(m):
            z[n + j] = U[k, j]
        for j in range(d):
            zc[j] = min(max(z[j], lower[j]), upper[j])
        y[:] = 0.0
        _accumulate(F1, zc, y)
        y += f1
        for r in range(nfaces):
            bits[k, nneur + r] = y[h1 + r] >= 0.0
        for r in range(h1):
            on = y[r] >= 0.0
            bits[k, r] = on
            o[r] = y[r] if on else 0.0
            if on:
                acc = 0.0
                for j in range(d):
                    acc += F1[r, j] * z[j]
                a[r] = acc + f1[r]
            else:
                a[r] = 0.0
        start, width = h1, h1
        for l in range(1, sizes.size):
            size = sizes[l]
            base, bb = Wh_at[l - 1], bh_at[l - 1]
            for r in range(size):
                acc = 0.0
                acc2 = 0.0
                for j in range(width):
                    w = Wh[base + r * width + j]
                    acc += w * o[j]
                    acc2 += w * a[j]
                acc += bh[bb + r]
                on = acc >= 0.0
                bits[k, start + r] = on
                o2[r] = acc if on else 0.0
                a2[r] = acc2 + bh[bb + r] if on else 0.0
            for r in range(size):
                o[r] = o2[r]
                a[r] = a2[r]
            start += size
            width = size
        yout[:] = 0.0
        _accumulate(Wout, a[:width], yout)
        yout += bout
        xs[k + 1] = 0.0
        _accumulate(E, z[:n], xs[k + 1])
        _accumulate(Fo, yout, xs[k + 1])
    return xs, bits
