"""The arithmetic of a condensed tube-MPC QP (``condensed``), compiled with numba.

A control step builds a condensed QP for each mode sequence it meets first (``condensed``,
eqs. 25 and 33-34), a few hundred products of matrices of a few rows each. In numpy each of
those costs a call's overhead (3-60 us) rather than its arithmetic, so a build took 0.6-1.2 ms on
the benchmarks; compiled, the same loops take a tenth of that. Three kernels:

* :func:`recursion_steps`: the prediction and tube recursions of ``condensed.Recursions``
  (M_{i+1} = [A_i c_i; 0 1] M_i, Phi_{i+1} = A_K,i Phi_i, W_i = diag(eps + D_i), D_i the
  network-deviation bound of ``model.deviation`` on sigma_i + E_i);
* :func:`condensed_arrays`: the cost (33) as H, f's maps and the part free of v (its blocks by
  backward recursions over the steps, :func:`_cost_blocks`: O(N^2) in the horizon), the rows of
  every step condensed onto v and x_0, their tightenings for E_0 = {0}, the maps of E_0's
  generators, the tightened input box;
* :func:`group_equal_rows`: the rows equal in (G, G_x), grouped (``condensed``).

Every product is a loop over its inner index in a fixed order, so an entry's rounding does not
depend on how many columns the product has (a sequence's recursion sliced from a longer one's
equals its own bit for bit) and the same inputs give the same floats on every machine. Compiled
on first use and cached on disk (numba's ``cache=True``: a few seconds once per installation).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _from_support(active, margin, h, layers, absw, absw_at, out):
    """``NetworkDeviation.from_support``: the deviation bound per output from the tube's support
    h_j in each neuron's normal direction (``model.deviation`` module docstring); ``layers``: the
    hidden layers' sizes, ``absw``: |W_{l+1}| of the layers after the first, flattened from
    ``absw_at[l]``, ``out``: |F W_{L+1}|."""
    delta = np.zeros(layers[0])
    dev = np.zeros(layers[0])
    start = 0
    for l in range(layers.size):
        size = layers[l]
        dev = np.empty(size)
        for j in range(size):
            r = h[start + j] - margin[start + j]
            if active[start + j]:
                dev[j] = max(delta[j], max(r, 0.0))
            else:
                dev[j] = max(r + delta[j], 0.0)
        if l + 1 < layers.size:
            nxt = layers[l + 1]
            delta = np.zeros(nxt)
            base = absw_at[l]
            for a in range(nxt):
                s = 0.0
                for b in range(size):
                    s += absw[base + a * size + b] * dev[b]
                delta[a] = s
        start += size
    res = np.zeros(out.shape[0])
    for a in range(out.shape[0]):
        s = 0.0
        for b in range(out.shape[1]):
            s += out[a, b] * dev[b]
        res[a] = s
    return res


@njit(cache=True)
def _left_product(F, src, dst, lo, hi):
    """dst[:, lo:hi] = F src[:, lo:hi], each entry summed over F's columns in order (zero
    entries of F skipped)."""
    for a in range(F.shape[0]):
        for c in range(lo, hi):
            dst[a, c] = 0.0
        for b in range(F.shape[1]):
            f = F[a, b]
            if f != 0.0:
                for c in range(lo, hi):
                    dst[a, c] += f * src[b, c]


@njit(cache=True)
def recursion_steps(Mr, PW, dev, start, idx, Ac, B, AK, eps, one_step, use_dev, GK, active,
                    margin, layers, absw, absw_at, out):
    """Steps ``start`` .. N-1 of ``condensed.Recursions`` in place: Mr (N+1, n+1, n+N m+1),
    PW (N+1, n, n+N n), dev (N, n); step i in the mode of table slot ``idx[i]`` (its
    [A c; 0 1], B, A - B K in ``Ac``, ``B``, ``AK``; with ``use_dev`` the closed-loop
    pre-activation rows G_x - G_u K, pattern bits and margins of ``model.deviation``)."""
    N = idx.size
    n = PW.shape[1]
    m = B.shape[2]
    n1, cols_m = Mr.shape[1], Mr.shape[2]
    for i in range(start, N):
        s = idx[i]
        used = n + i * m                  # Mr[i]'s nonzero columns: these and the affine one
        Mr[i + 1] = 0.0
        _left_product(Ac[s], Mr[i], Mr[i + 1], 0, used)
        _left_product(Ac[s], Mr[i], Mr[i + 1], cols_m - 1, cols_m)
        for a in range(n):
            for j in range(m):
                Mr[i + 1, a, n + i * m + j] = B[s, a, j]
        k = n if one_step else n + i * n
        _left_product(AK[s], PW[i], PW[i + 1], 0, k)
        w = eps.copy()
        if use_dev and i > 0:         # E_0 = {0}: no departure at step 0
            nn = GK.shape[1]
            h = np.zeros(nn)
            tmp = np.empty(k - n)
            for j in range(nn):
                tmp[:] = 0.0
                for b in range(n):
                    f = GK[s, j, b]
                    if f != 0.0:
                        for c in range(n, k):
                            tmp[c - n] += f * PW[i, b, c]
                tot = 0.0
                for c in range(k - n):
                    tot += abs(tmp[c])
                h[j] = tot
            d = _from_support(active[s], margin[s], h, layers, absw, absw_at, out)
            for a in range(n):
                dev[i, a] = d[a]
                w[a] = eps[a] + d[a]
        for a in range(n):
            PW[i + 1, a, k + a] = w[a]


@njit(cache=True)
def _add_product(X, Y, out, transpose):
    """out += X Y (X' Y with ``transpose``), each entry accumulated from its value over the inner
    index in order."""
    rows = X.shape[1] if transpose else X.shape[0]
    inner = X.shape[0] if transpose else X.shape[1]
    for a in range(rows):
        for b in range(Y.shape[1]):
            acc = out[a, b]
            for c in range(inner):
                acc += (X[c, a] if transpose else X[a, c]) * Y[c, b]
            out[a, b] = acc


@njit(cache=True)
def _cost_blocks(M, Ac, B, idx, Nt, Q, P):
    """The blocks of the cost (33) over steps 1..Nt, x_i = S_i x0 + T_i v + d_i (M_i = [S_i T_i
    .. d_i]), weights W_i = Q (i < Nt) and P (i = Nt), with T_i's block j = Phi(i, j+1) B_j
    (Phi(i, j) = A_{i-1} ... A_j, identity for i = j): by the backward recursions

        Lam_j = W_j + A_j' Lam_{j+1} A_j,   Om_j = W_j + A_j' Om_{j+1},
        lam_j = W_j d_j + A_j' lam_{j+1}

    from Lam_Nt = Om_Nt = P, lam_Nt = P d_Nt (the sums over i >= j of Phi(i, j)' W_i Phi(i, j),
    Phi(i, j)' W_i and Phi(i, j)' W_i d_i), the input blocks j, k <= j read

        (T'WT)_jk = B_j' Lam_{j+1} A_j ... A_{k+1} B_k,  (T'WS)_j = B_j' Lam_{j+1} S_{j+1},
        (T'Wd)_j = B_j' lam_{j+1},  (sum_i T_i' W_i)_j = B_j' Om_{j+1}

    (O(N^2 n^2 m), not the O(N^3) of summing M_i' W_i M_i); the state parts S'WS, S'W, S'Wd,
    d'Wd and sum_i W_i d_i are summed over i directly.
    Returns (T'WT, T'WS, T'Wd, sum T'W, S'WS, sum S'W, S'Wd, d'Wd, sum W d)."""
    n = Q.shape[0]
    m = B.shape[2]
    nz = M.shape[2]
    nT = Nt * m
    TWT = np.zeros((nT, nT))
    TWS = np.zeros((nT, n))
    TWd = np.zeros(nT)
    TW = np.zeros((nT, n))
    SWS = np.zeros((n, n))
    SW = np.zeros((n, n))
    SWd = np.zeros(n)
    dW = np.zeros(n)
    dWd = 0.0
    WS = np.empty((n, n))
    Wd = np.empty(n)
    for i in range(1, Nt + 1):            # WS = W_i S_i, Wd = W_i d_i
        Wt = P if i == Nt else Q
        WS[:] = 0.0
        _add_product(Wt, M[i, :, :n], WS, False)
        for a in range(n):
            acc = 0.0
            for c in range(n):
                acc += Wt[a, c] * M[i, c, nz - 1]
            Wd[a] = acc
        for a in range(n):
            dW[a] += Wd[a]
            dWd += M[i, a, nz - 1] * Wd[a]
            acc = 0.0
            for c in range(n):
                acc += M[i, c, a] * Wd[c]
            SWd[a] += acc
            for b in range(n):
                acc = 0.0
                acc2 = 0.0
                for c in range(n):
                    acc += M[i, c, a] * WS[c, b]
                    acc2 += M[i, c, a] * Wt[c, b]
                SWS[a, b] += acc
                SW[a, b] += acc2
    Lam = P.copy()
    Om = P.copy()
    lam = np.zeros(n)
    for a in range(n):
        for c in range(n):
            lam[a] += P[a, c] * M[Nt, c, nz - 1]
    G = np.empty((m, n))
    G2 = np.empty((m, n))
    AtL = np.empty((n, n))
    tmp = np.empty((n, n))
    new = np.empty(n)
    for j in range(Nt - 1, -1, -1):
        Bj = B[idx[j]]
        G[:] = 0.0
        _add_product(Bj, Lam, G, True)    # G = B_j' Lam_{j+1}
        for a in range(m):
            r = j * m + a
            for b in range(n):
                acc = 0.0
                for c in range(n):
                    acc += G[a, c] * M[j + 1, c, b]
                TWS[r, b] = acc
                acc = 0.0
                for c in range(n):
                    acc += Bj[c, a] * Om[c, b]
                TW[r, b] = acc
            acc = 0.0
            for c in range(n):
                acc += Bj[c, a] * lam[c]
            TWd[r] = acc
        G2[:] = G
        for k in range(j, -1, -1):        # (T'WT)_jk = G A_j ... A_{k+1} B_k
            if k < j:
                G[:] = 0.0
                _add_product(G2, Ac[idx[k + 1], :n, :n], G, False)
                G2[:] = G
            Bk = B[idx[k]]
            for a in range(m):
                for b in range(m):
                    acc = 0.0
                    for c in range(n):
                        acc += G2[a, c] * Bk[c, b]
                    TWT[j * m + a, k * m + b] = acc
                    TWT[k * m + b, j * m + a] = acc
        if j >= 1:                        # Lam_j, Om_j, lam_j
            A = Ac[idx[j], :n, :n]
            AtL[:] = 0.0
            _add_product(A, Lam, AtL, True)
            tmp[:] = Q
            _add_product(AtL, A, tmp, False)          # Lam_j
            AtL[:] = Q
            _add_product(A, Om, AtL, True)            # Om_j
            for a in range(n):
                acc = 0.0
                for c in range(n):
                    acc += Q[a, c] * M[j, c, nz - 1]
                for c in range(n):
                    acc += A[c, a] * lam[c]
                new[a] = acc
            Lam[:] = tmp
            Om[:] = AtL
            lam[:] = new
    return TWT, TWS, TWd, TW, SWS, SW, SWd, dWd, dW


@njit(cache=True)
def condensed_arrays(Mr, PW, Nt, nv, nu, Q, P, R, soft_weight, rows, rstep, Kst, kst, u_low,
                     u_high, tighten_inputs, fixed, Zfix, Ac, B, idx):
    """The arrays of ``condensed.condense`` (its comments give each one's meaning): from the
    recursion (Mr, PW; PW's columns those of the tube in use; ``Ac``, ``B`` the step table's maps,
    ``idx`` each step's slot), the rows [h_x, h_u, h, c, kind]
    of every step (``rstep``: each row's step), the gains ``Kst`` of the input-box steps ``kst``
    and, with ``fixed``, the fixed tube's generators ``Zfix``.

    Returns (M, Hc, Fx, fc, Fr, Fu, Cz, cz, dd, Gm, gm, Gx, t0, box0, lb, ub, Mall)."""
    n = PW.shape[1]
    m = R.shape[0]
    q = PW.shape[2] - n
    nz = n + nv + 1
    ncm = n + Nt * m                      # Mr's columns before its affine one
    M = np.zeros((Nt + 1, n, nz))
    for i in range(Nt + 1):
        for a in range(n):
            for c in range(ncm):
                M[i, a, c] = Mr[i, a, c]
            M[i, a, nz - 1] = Mr[i, a, Mr.shape[2] - 1]
    # cost (33) over steps 1..Nt (weight Q, P at Nt), by blocks (``_cost_blocks``)
    TWT, TWS, TWd, TW, SWS, SW, SWd, dWd, dW = _cost_blocks(M, Ac, B, idx, Nt, Q, P)
    Hc = np.zeros((nv, nv))
    Fx = np.zeros((nv, n))
    fc = np.zeros(nv)
    Fr = np.zeros((nv, n))
    Fu = np.zeros((nv, m))
    nT = Nt * m
    for r in range(nT):
        for c in range(nT):
            Hc[r, c] = TWT[r, c]
        for c in range(n):
            Fx[r, c] = TWS[r, c]
            Fr[r, c] = -TW[r, c]
        fc[r] = TWd[r]
    nR = nu // m
    for blk in range(nR):
        for a in range(m):
            for b in range(m):
                Hc[blk * m + a, blk * m + b] += R[a, b]
                Fu[blk * m + a, b] -= R[a, b]
    if nv > nu:
        Hc[nu, nu] += soft_weight
        fc[nu] += 0.5 * soft_weight
    Hc *= 2.0
    Fx *= 2.0
    fc *= 2.0
    Fr *= 2.0
    Fu *= 2.0
    # the cost's terms free of v: z' Cz z + cz' z + dd, z = (x0, x_ref, u_ref)
    Cz = np.zeros((2 * n + m, 2 * n + m))
    cz = np.zeros(2 * n + m)
    for a in range(n):
        for b in range(n):
            Cz[a, b] = SWS[a, b]
            Cz[a, n + b] = -2.0 * SW[a, b]
            Cz[n + a, n + b] = (Nt - 1) * Q[a, b] + P[a, b]
        cz[a] = 2.0 * SWd[a]
        cz[n + a] = -2.0 * dW[a]
    for a in range(m):
        for b in range(m):
            Cz[2 * n + a, 2 * n + b] = nR * R[a, b]
    dd = dWd
    # rows: x_i = S_i x0 + T_i v + d_i, so a row (hx, hu) of step i reads
    # (hx T_i + hu at input block i [- slack]) v <= h - hx d_i - (hx S_i) x0
    nr = rows.shape[0]
    Gm = np.zeros((nr, nv))
    Gx = np.zeros((nr, n))
    gm = np.empty(nr)
    t0 = np.zeros(nr)
    M0 = np.zeros((nr, n))
    HM = np.zeros(nz)
    CP = np.zeros(n + q)
    for r in range(nr):
        i = rstep[r]
        used = min(n + i * m, nz - 1)
        HM[:] = 0.0
        for a in range(n):
            f = rows[r, a]
            if f != 0.0:
                for c in range(used):
                    HM[c] += f * M[i, a, c]
                HM[nz - 1] += f * M[i, a, nz - 1]
        for c in range(n):
            Gx[r, c] = HM[c]
        for c in range(nv):
            Gm[r, c] = HM[n + c]
        gm[r] = rows[r, n + m] - HM[nz - 1]
        for j in range(m):
            hu = rows[r, n + j]
            if hu != 0.0:
                Gm[r, i * m + j] += hu
        kind = rows[r, rows.shape[1] - 1]
        if nv > nu and kind == 2.0:
            Gm[r, nu] -= 1.0
        # tightening for E_0 = {0}: h_{E_i}(c) = |c Wg_i|_1, and c Phi_i (E_0's map)
        cbase = n + m + 1
        if fixed:
            tot = 0.0
            for g in range(Zfix.shape[1]):
                acc = 0.0
                for a in range(n):
                    acc += rows[r, cbase + a] * Zfix[a, g]
                tot += abs(acc)
            t0[r] = tot
        else:
            CP[:] = 0.0
            for a in range(n):
                f = rows[r, cbase + a]
                if f != 0.0:
                    for c in range(n + q):
                        CP[c] += f * PW[i, a, c]
            for c in range(n):
                M0[r, c] = CP[c]
            tot = 0.0
            for c in range(n, n + q):
                tot += abs(CP[c])
            t0[r] = tot
    box0 = np.zeros((Nt + 1, n))
    for i in range(Nt + 1):
        for a in range(n):
            tot = 0.0
            if fixed:
                for g in range(Zfix.shape[1]):
                    tot += abs(Zfix[a, g])
            else:
                for c in range(n, n + q):
                    tot += abs(PW[i, a, c])
            box0[i, a] = tot
    # input bounds: u_i in U tightened by h_{E_i}(K_i row), and their maps for E_0 != {0}
    lb = np.full(nv, -np.inf)
    ub = np.full(nv, np.inf)
    if nv > nu:
        lb[nu] = 0.0
    KPhi = np.zeros((nv, n))
    for s in range(kst.size):
        i = kst[s]
        for j in range(m):
            ti = 0.0
            if fixed:
                for g in range(Zfix.shape[1]):
                    acc = 0.0
                    for a in range(n):
                        acc += Kst[s, j, a] * Zfix[a, g]
                    ti += abs(acc)
            else:
                for c in range(n + q):
                    acc = 0.0
                    for a in range(n):
                        acc += Kst[s, j, a] * PW[i, a, c]
                    if c < n:
                        if tighten_inputs:
                            KPhi[s * m + j, c] = acc
                    else:
                        ti += abs(acc)
            if not tighten_inputs:
                ti = 0.0
            lb[s * m + j] = u_low[j] + ti
            ub[s * m + j] = u_high[j] - ti
    # E_0 != {0}: one stacked map to the row tightenings, the input-bound tightenings and the
    # tube half-widths, |Mall G0| 1 (``condensed``)
    Mall = np.zeros((0, n))
    if not fixed:
        Mall = np.zeros((nr + nv + (Nt + 1) * n, n))
        for r in range(nr):
            for c in range(n):
                Mall[r, c] = M0[r, c]
        for r in range(nv):
            for c in range(n):
                Mall[nr + r, c] = KPhi[r, c]
        for i in range(Nt + 1):
            for a in range(n):
                for c in range(n):
                    Mall[nr + nv + i * n + a, c] = PW[i, a, c]
    return M, Hc, Fx, fc, Fr, Fu, Cz, cz, dd, Gm, gm, Gx, t0, box0, lb, ub, Mall


@njit(cache=True)
def group_equal_rows(Gm, Gx):
    """The rows equal in (Gm, Gx), grouped: (groups, inv, collided). Rows are sorted by their
    projection on fixed irrational weights; a run of equal projections is one group, numbered
    in the order of its first row (``inv``: each row's group); ``collided``: a run held unequal
    rows (the caller then groups by the rows themselves)."""
    nr, nv = Gm.shape
    n = Gx.shape[1]
    weights = np.sqrt(np.arange(2.0, nv + n + 2.0))
    proj = np.empty(nr)
    for r in range(nr):
        acc = 0.0
        for c in range(nv):
            acc += Gm[r, c] * weights[c]
        for c in range(n):
            acc += Gx[r, c] * weights[nv + c]
        proj[r] = acc
    order = np.argsort(proj, kind="mergesort")
    rep = np.arange(nr)                   # each row's group: its first row
    collided = False
    k = 0
    while k < nr:
        j = k
        first = order[k]
        while j + 1 < nr and proj[order[j + 1]] == proj[order[k]]:
            j += 1
            if order[j] < first:
                first = order[j]
        for t in range(k, j + 1):
            r = order[t]
            rep[r] = first
            if r != first:
                for c in range(nv):
                    if Gm[r, c] != Gm[first, c]:
                        collided = True
                for c in range(n):
                    if Gx[r, c] != Gx[first, c]:
                        collided = True
        k = j + 1
    inv = np.empty(nr, np.int64)
    groups = 0
    for r in range(nr):
        if rep[r] == r:
            inv[r] = groups
            groups += 1
        else:
            inv[r] = inv[rep[r]]
    return groups, inv, collided
