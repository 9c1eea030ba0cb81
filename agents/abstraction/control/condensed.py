"""The condensed tube-MPC QP of one mode sequence (eqs. 33-34 over cells sigma_0 .. sigma_{N-1}).

Decision vector v = (u_bar_0, ..., u_bar_{N-1}[, u_N][, s]): the nominal inputs, the terminal
input u_N of a joint terminal set (the next cell), the slack s >= 0 of a softened terminal set.
The nominal prediction is affine in v and x_0: x_bar_i = S_i x_0 + T_i v + d_i (eq. 25 with each
step's cell map). The QP is

    minimise 0.5 v' H v + f' v,   f = Fxr [x_0; x_ref] + Fu u_ref + fc,
    subject to G v <= g - t - Gx x_0,   lb <= v <= ub,

where a row of step i (the cell of sigma_i, the guards, the domain, the terminal set) is tightened
by t = h_{E_i}(c) for its direction c = h_x - K_i' h_u, the support of the error set E_i of the tube
(``TubeMPC`` module docstring; with ``mpc.deviation``, E_{i+1} = A_K,i E_i + W + D_i, D_i the box
of the network's departure from sigma_i's affine map on sigma_i + E_i, ``model.deviation``): t0
for E_0 = {0} and the map ``Mall`` turning E_0's generators into the extra row, input-bound and
tube-width tightenings. H, G and the maps depend only on the
mode sequence, the terminal set and two flags, so a ``CondensedQP`` is built once per such key
(``TubeMPC._problem``) and re-solved with new vectors every control step. ``Cz``, ``cz`` and ``dd``
give the part of the cost (33) free of v, so that the reported cost is J itself.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .qp import DenseQP


@dataclass
class CondensedQP:
    """One condensed QP (module docstring); arrays are read-only by convention."""

    qp: DenseQP                     # H and the (duplicate-merged) rows of G, with its workspace
    Nt: int                         # horizon (number of modes)
    nv: int                         # variables: inputs, terminal input, slack
    nu: int                         # inputs and terminal input (the slack is variable nu)
    joint_T: bool                   # a joint terminal set (terminal input u_N present)
    fixed: bool                     # fixed (mRPI) tube instead of the stage-wise one
    S2: np.ndarray                  # stacked S_i ((Nt+1) n x n)
    T2: np.ndarray                  # stacked T_i ((Nt+1) n x nv)
    d2: np.ndarray                  # stacked d_i ((Nt+1) n)
    Fxr: np.ndarray                 # linear cost term in [x_0; x_ref]
    Fu: np.ndarray                  # linear cost term in u_ref
    fc: np.ndarray                  # constant linear cost term
    Cz: np.ndarray                  # cost free of v: z' Cz z + cz' z + dd, z = (x_0, x_ref, u_ref)
    cz: np.ndarray
    dd: float
    G: np.ndarray                   # all constraint rows (before merging duplicates)
    g: np.ndarray                   # their right-hand sides (before tightening and x_0)
    Gx: np.ndarray                  # their x_0 coefficients
    Hx_rows: np.ndarray             # each row's (h_x, h_u) before condensing (per its step)
    Hu_rows: np.ndarray
    t0: np.ndarray                  # their tightening for E_0 = {0}
    g_t0: np.ndarray                # g - t0
    rstep: np.ndarray               # step index of each row
    is_cell: np.ndarray             # rows of the cells' polytopes
    is_term: np.ndarray             # rows of the terminal set
    nrows: int
    row_order: np.ndarray | None    # duplicate rows: order and group starts (np.minimum.reduceat)
    row_starts: np.ndarray | None
    Mall: np.ndarray | None         # E_0 generators -> row, input-bound and tube tightenings
    lb0: np.ndarray                 # variable bounds for E_0 = {0}
    ub0: np.ndarray
    box0: np.ndarray                # tube half-widths per step for E_0 = {0}
    deviation: np.ndarray           # (Nt, n) network-deviation bound added to W per step


def condense(mpc, modes, terminal, cell_constraints, soft, Zfix) -> CondensedQP:
    """The condensed QP of ``mpc`` (a TubeMPC) over ``modes`` (module docstring); ``Zfix``: the
    fixed tube's generators, or None for the stage-wise / one-step tube."""
    n, m = mpc.n, mpc.m
    Nt = len(modes)
    maps = [mpc._map(md) for md in modes]
    Ks = [mpc.gain(md) for md in modes]
    joint_T = terminal is not None and terminal.joint
    nu = Nt * m + (m if joint_T else 0)
    nv = nu + (1 if (soft and terminal is not None) else 0)
    # prediction x_i = S_i x0 + T_i v + d_i
    S = np.zeros((Nt + 1, n, n)); T = np.zeros((Nt + 1, n, nv)); d = np.zeros((Nt + 1, n))
    S[0] = np.eye(n)
    # error propagation Phi_i (applied to E_0) and W-part generators
    Phi = np.zeros((Nt + 1, n, n)); Phi[0] = np.eye(n)
    Wg = [np.zeros((n, 0))]
    W = np.diag(mpc.eps)
    dev = np.zeros((Nt, n))      # network-deviation bound per step (``mpc.deviation``)
    for i, (A, B, c) in enumerate(maps):
        if A.shape != (n, n) or B.shape != (n, m) or c.shape != (n,):
            raise ValueError(f"mode {i} has A{A.shape}, B{B.shape}, c{c.shape}; expected "
                             f"({n},{n}), ({n},{m}), ({n},)")
        S[i + 1] = A @ S[i]
        T[i + 1] = A @ T[i]
        T[i + 1][:, i * m:(i + 1) * m] += B
        d[i + 1] = A @ d[i] + c
        AK = A - B @ Ks[i]
        Phi[i + 1] = AK @ Phi[i]
        if mpc.tube == "one_step":
            Wg.append(W)
            continue
        Wi = W
        if mpc.deviation is not None:   # the network's departure from sigma_i's map on sigma_i + E_i
            dev[i] = mpc.deviation.bound(modes[i], np.vstack([Wg[i], -Ks[i] @ Wg[i]]))
            Wi = np.diag(mpc.eps + dev[i])
        Wg.append(np.hstack([AK @ Wg[i], Wi]))
    # cost
    # linear term f = Fx x0 + fc + Fr x_ref + Fu u_ref: the references stay out of the cache key
    Hc = np.zeros((nv, nv)); Fx = np.zeros((nv, n)); fc = np.zeros(nv)
    Fr = np.zeros((nv, n)); Fu = np.zeros((nv, m))
    # constant part of J (33): sum_i ||S_i x0 + d_i - x_r||^2_{W_i}, as a quadratic in (x0, x_r)
    cSS = np.zeros((n, n)); cSd = np.zeros(n); cSW = np.zeros((n, n)); cdW = np.zeros(n)
    cdd = 0.0
    for i in range(1, Nt + 1):
        Wt = mpc.P if i == Nt else mpc.Q
        TW = T[i].T @ Wt
        Hc += TW @ T[i]
        Fx += TW @ S[i]
        fc += TW @ d[i]
        Fr -= TW
        SW = S[i].T @ Wt
        cSS += SW @ S[i]; cSd += SW @ d[i]; cSW += SW
        dW = Wt @ d[i]
        cdW += dW; cdd += float(d[i] @ dW)
    cWsum = (Nt - 1) * mpc.Q + mpc.P
    for i in range(Nt + (1 if joint_T else 0)):
        sl = slice(i * m, (i + 1) * m)
        Hc[sl, sl] += mpc.R
        Fu[sl] -= mpc.R
    if nv > nu:
        Hc[nu, nu] += mpc.soft_weight
        fc[nu] += 0.5 * mpc.soft_weight
    Hc, Fx, fc, Fr, Fu = 2 * Hc, 2 * Fx, 2 * fc, 2 * Fr, 2 * Fu
    # constraints: rows (Gx_row, Gu_row) per step with tightening directions C (rows x n)
    lb = np.full(nv, -np.inf); ub = np.full(nv, np.inf)
    lb_dirs = []  # (var index, K row, step) for input bounds
    I = np.eye(n)
    fin_hi, fin_lo = np.isfinite(mpc.x_high), np.isfinite(mpc.x_low)
    domain = (np.vstack([I[fin_hi], -I[fin_lo]]), np.zeros((fin_hi.sum() + fin_lo.sum(), m)),
              np.concatenate([mpc.x_high[fin_hi], -mpc.x_low[fin_lo]]), False, None)
    # rows per step i: the cell of sigma_i (i < Nt, ``cell_constraints``), the domain (i > 0),
    # the terminal set (i = Nt); each as (Hx, Hu, h, C) with C = (Hx - Hu K) * mask the
    # tightening directions, then assembled for all steps at once below
    blocks = []          # (Hx, Hu, h, C, step, kind: 0 cell, 1 domain, 2 terminal)
    dom = (domain[0], domain[1], domain[2], domain[0])
    for i in range(Nt + 1):
        last = i == Nt
        K = Ks[min(i, Nt - 1)]
        if not last and cell_constraints:
            blocks.append((*mpc._cell_block(modes[i], i, Ks[i]), i, 0))
        if not last and mpc.guards is not None:    # also where they are not cell facets
            blocks.append((*mpc._guard_block(modes[i], i, Ks[i]), i, 3))
        if i > 0:
            blocks.append((*dom, i, 1))
        if last and terminal is not None:
            Ht, ht = np.asarray(terminal.H, float), np.asarray(terminal.h, float)
            if terminal.joint:
                if Ht.shape[1] != n + m:
                    raise ValueError("joint terminal polytope needs n + m columns")
                K = Ks[-1] if terminal.gain is None else np.asarray(terminal.gain, float)
                mask = None if terminal.tighten is None else np.asarray(terminal.tighten, bool)
                Hx, Hu = Ht[:, :n], Ht[:, n:]
            else:
                if Ht.shape[1] != n:
                    raise ValueError("state terminal polytope needs n columns")
                Hx, Hu, mask = Ht, np.zeros((Ht.shape[0], m)), None
            Ci = Hx - Hu @ K
            if mask is not None:
                Ci = Ci * mask[:, None]
            blocks.append((Hx, Hu, ht, Ci, i, 2))
        if i < Nt or joint_T:
            lb_dirs.append((i, K))
    blocks = [b for b in blocks if b[0].shape[0]]
    if blocks:
        Hx_all = np.vstack([b[0] for b in blocks])
        Hu_all = np.vstack([b[1] for b in blocks])
        h_all = np.concatenate([b[2] for b in blocks])
        C = np.vstack([b[3] for b in blocks])
        rstep = np.concatenate([np.full(b[0].shape[0], b[4]) for b in blocks])
        kind = np.concatenate([np.full(b[0].shape[0], b[5]) for b in blocks])
    else:
        Hx_all, Hu_all, C = np.zeros((0, n)), np.zeros((0, m)), np.zeros((0, n))
        h_all, rstep, kind = np.zeros(0), np.zeros(0, int), np.zeros(0, int)
    is_term = kind == 2
    # x_i = S_i x0 + T_i v + d_i, so a row (hx, hu) of step i reads
    # (hx T_i + hu at input block i [- slack]) v <= h - hx d_i - (hx S_i) x0
    Gm = np.einsum("rj,rjk->rk", Hx_all, T[rstep])
    hu_rows = np.flatnonzero(Hu_all.any(1))
    if hu_rows.size:   # input block i (the terminal's u_N is block Nt)
        cols = rstep[hu_rows, None] * m + np.arange(m)
        Gm[hu_rows[:, None], cols] += Hu_all[hu_rows]
    if nv > nu:
        Gm[is_term, nu] -= 1.0
    gm = h_all - np.einsum("rj,rj->r", Hx_all, d[rstep])
    Gx = np.einsum("rj,rjk->rk", Hx_all, S[rstep])
    # tightening of the general rows for E_0 = {0}, and per-row maps for E_0 != {0}
    Wg_all = Wg
    ones = np.ones(max(Nt * n, 1))
    if Zfix is not None:
        t0 = np.abs(C @ Zfix).sum(1)
        M0 = None
    else:
        Wpad = np.zeros((Nt + 1, n, Nt * n))   # W-part generators of E_i, zero-padded
        for i in range(1, Nt + 1):
            Wpad[i, :, :Wg[i].shape[1]] = Wg[i]
        t0 = np.abs(np.einsum("rj,rjk->rk", C, Wpad[rstep])) @ ones[:Nt * n]
        M0 = np.einsum("rj,rjk->rk", C, Phi[rstep]) if C.shape[0] else np.zeros((0, n))
    # input bounds: u_i in U tightened by h_E(K_j row)
    Krows = []
    for i, K in lb_dirs:
        Krows.append((i, K))
    if Zfix is not None:
        box0 = np.tile(np.abs(Zfix).sum(1), (Nt + 1, 1))
    else:
        box0 = np.abs(Wpad) @ ones[:Nt * n]
    if nv > nu:
        lb[nu] = 0.0
    KPhi = np.zeros((nu, n))
    for i, K in Krows:
        j = min(i, Nt)
        sl = slice(j * m, (j + 1) * m)
        if Zfix is not None:
            ti = np.abs(K @ Zfix).sum(1)
        else:
            ti = np.abs(K @ Wg_all[i]) @ ones[:Wg_all[i].shape[1]]
            KPhi[sl] = K @ Phi[i]
        if not mpc.tighten_inputs:
            ti = np.zeros_like(ti)
            KPhi[sl] = 0.0
        lb[sl] = mpc.u_low + ti
        ub[sl] = mpc.u_high - ti
    # The cost's terms free of the decision variables, so that ``cost`` is J of (33) itself
    # (plus the slack penalty): sum_i ||S_i x0 + d_i - x_ref||^2_{Q|P} + sum ||u_ref||^2_R
    # over the input blocks = z' Cz z + cz' z + dd with z = (x0, x_ref, u_ref).
    nR = Nt + (1 if joint_T else 0)
    Cz = np.zeros((2 * n + m, 2 * n + m))
    Cz[:n, :n] = cSS; Cz[:n, n:2 * n] = -2.0 * cSW; Cz[n:2 * n, n:2 * n] = cWsum
    Cz[2 * n:, 2 * n:] = nR * mpc.R
    cz = np.concatenate([2.0 * cSd, -2.0 * cdW, np.zeros(m)])
    # Rows equal in (G, Gx) (e.g. a cell's state bound and the domain wall on the same
    # coordinate) bound the same affine function of (v, x0): the QP keeps one of each group,
    # with the least right-hand side of the group at each solve (same feasible set).
    order = starts = None
    G_qp = Gm
    if Gm.shape[0]:
        # group equal rows by a projection on fixed irrational weights (a 1-D sort, much
        # cheaper than np.unique(axis=0)); a collision of unequal rows (checked) falls back
        GG = np.hstack([Gm, Gx])
        proj = (GG * np.sqrt(np.arange(2.0, GG.shape[1] + 2.0))).sum(1)
        _, first, inv = np.unique(proj, return_index=True, return_inverse=True)
        if first.size < GG.shape[0] and not np.array_equal(GG, GG[first][inv.ravel()]):
            _, first, inv = np.unique(GG, axis=0, return_index=True, return_inverse=True)
        if first.size < Gm.shape[0]:
            # groups in the order of their first row
            rank = np.empty(first.size, int)
            rank[np.argsort(first, kind="stable")] = np.arange(first.size)
            inv = rank[inv.ravel()]
            order = np.argsort(inv, kind="stable")
            starts = np.searchsorted(inv[order], np.arange(first.size))
            G_qp = Gm[order[starts]]
    # E_0 != {0}: one stacked map (n columns) to the row tightenings (M0), the input-bound
    # tightenings (KPhi, one row per variable) and the tube half-widths (Phi), so a solve
    # turns E_0's generators G0 into all three with one product: |Mall G0| 1.
    Mall = None
    if Zfix is None:
        KPhi_v = np.zeros((nv, n)); KPhi_v[:nu] = KPhi
        Mall = np.vstack([M0, KPhi_v, Phi.reshape(-1, n)])
    return CondensedQP(
        qp=DenseQP(Hc, G_qp, solver=mpc.solver), Nt=Nt, nv=nv, nu=nu, joint_T=joint_T,
        fixed=Zfix is not None, S2=S.reshape(-1, n), T2=T.reshape(-1, nv), d2=d.ravel(),
        Fxr=np.hstack([Fx, Fr]), Fu=Fu, fc=fc, Cz=Cz, cz=cz, dd=cdd, G=Gm, g=gm, Gx=Gx, Hx_rows=Hx_all, Hu_rows=Hu_all, t0=t0,
        g_t0=gm - t0, rstep=rstep, is_cell=kind == 0, is_term=is_term, nrows=Gm.shape[0],
        row_order=order, row_starts=starts, Mall=Mall, lb0=lb, ub0=ub, box0=box0,
        deviation=dev)
