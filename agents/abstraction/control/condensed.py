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
give the part of the cost (33) free of v, so that the reported cost is J itself. The step-by-step
part of a build, the recursions of the prediction and of the tube (``Recursions``), is shared by
the sequences that start alike (the prefixes of ``TubeMPC.solve_sequence``'s bisection); the rest
is a few products over all steps at once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .qp import DenseQP
from .tube import mode_key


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

    @property
    def nbytes(self) -> int:
        """The memory it holds, roughly: its arrays, and H and the rows of the QP twice (the
        QP's copies and the solver workspace's)."""
        arrays = sum(v.nbytes for v in vars(self).values() if isinstance(v, np.ndarray))
        return arrays + 2 * (self.qp.H.nbytes + self.qp.A.nbytes)


def condense(mpc, modes, terminal, cell_constraints, soft, Zfix, keys=None) -> CondensedQP:
    """The condensed QP of ``mpc`` (a TubeMPC) over ``modes`` (module docstring); ``Zfix``: the
    fixed tube's generators, or None for the stage-wise / one-step tube; ``keys``: the modes'
    keys (default computed)."""
    if keys is None:
        keys = tuple(mode_key(md) for md in modes)
    n, m = mpc.n, mpc.m
    Nt = len(modes)
    Ks = [mpc.gain(md) for md in modes]
    joint_T = terminal is not None and terminal.joint
    nu = Nt * m + (m if joint_T else 0)
    nv = nu + (1 if (soft and terminal is not None) else 0)
    Mr, PW, dev = mpc.recursions.get(mpc, modes, keys)
    if mpc.tube == "one_step":      # E_i = W alone: only W's n generator columns are in use
        PW = PW[:, :, :2 * n]
    nz = n + nv + 1
    M = np.zeros((Nt + 1, n, nz))            # [S_i | T_i | d_i] with the QP's extra columns
    M[:, :, :n + Nt * m] = Mr[:, :n, :-1]
    M[:, :, -1] = Mr[:, :n, -1]
    S, T, d = M[:, :, :n], M[:, :, n:n + nv], M[:, :, -1]
    Phi, Wpad = PW[:, :, :n], PW[:, :, n:]
    # cost (33) over steps 1..Nt (weight Q, P at Nt): the Gram sum_i M_i' W_i M_i holds the
    # quadratic terms in v (T'WT), v x x0 (T'WS), v (T'Wd) and those free of v (S'WS, S'Wd,
    # d'Wd); sum_i M_i' W_i the terms in x_ref. Linear term f = Fx x0 + fc + Fr x_ref + Fu u_ref:
    # the references stay out of the cache key.
    Wt = np.empty((Nt, n, n)); Wt[:] = mpc.Q; Wt[-1] = mpc.P
    Ms = M[1:]
    gram = Ms.reshape(-1, nz).T @ np.matmul(Wt, Ms).reshape(-1, nz)
    MW = np.einsum("iak,iab->kb", Ms, Wt)
    sT = slice(n, n + nv)
    Hc, Fx, fc, Fr = gram[sT, sT].copy(), gram[sT, :n].copy(), gram[sT, -1].copy(), -MW[sT]
    Fu = np.zeros((nv, m))
    # constant part of J (33): sum_i ||S_i x0 + d_i - x_r||^2_{W_i}, as a quadratic in (x0, x_r)
    cSS, cSd, cSW, cdd = gram[:n, :n], gram[:n, -1], MW[:n], float(gram[-1, -1])
    cdW = np.einsum("iab,ib->a", Wt, Ms[:, :, -1])
    cWsum = (Nt - 1) * mpc.Q + mpc.P
    Rblk, Rstack = mpc.input_weights(Nt + (1 if joint_T else 0))
    Hc[:nu, :nu] += Rblk
    Fu[:nu] -= Rstack
    if nv > nu:
        Hc[nu, nu] += mpc.soft_weight
        fc[nu] += 0.5 * mpc.soft_weight
    Hc, Fx, fc, Fr, Fu = 2 * Hc, 2 * Fx, 2 * fc, 2 * Fr, 2 * Fu
    # constraints: rows (Gx_row, Gu_row) per step with tightening directions C (rows x n)
    lb = np.full(nv, -np.inf); ub = np.full(nv, np.inf)
    # rows per step i: the cell of sigma_i (i < Nt, ``cell_constraints``), its guards, the
    # domain (i > 0), the terminal set (i = Nt); each row as [h_x, h_u, h, c, kind] with
    # c = (h_x - K' h_u) * mask its tightening direction (kind 0 cell, 1 domain, 2 terminal,
    # 3 guard; ``TubeMPC.step_rows``, cached per mode), assembled for all steps at once
    blocks = [mpc.step_rows(modes[i], cell_constraints, i > 0) for i in range(Nt)]
    lb_dirs = [(i, Ks[i]) for i in range(Nt)]
    last = [mpc.step_rows(None, False, True)]
    if terminal is not None:
        Ht, ht = np.asarray(terminal.H, float), np.asarray(terminal.h, float)
        if terminal.joint:
            if Ht.shape[1] != n + m:
                raise ValueError("joint terminal polytope needs n + m columns")
            K = Ks[-1] if terminal.gain is None else np.asarray(terminal.gain, float)
            mask = None if terminal.tighten is None else np.asarray(terminal.tighten, bool)
            Hx, Hu = Ht[:, :n], Ht[:, n:]
            lb_dirs.append((Nt, K))
        else:
            if Ht.shape[1] != n:
                raise ValueError("state terminal polytope needs n columns")
            Hx, Hu, mask = Ht, np.zeros((Ht.shape[0], m)), None
            K = Ks[-1]
        Ci = Hx - Hu @ K
        if mask is not None:
            Ci = Ci * mask[:, None]
        last.append(np.hstack([Hx, Hu, ht[:, None], Ci, np.full((len(ht), 1), 2.0)]))
    blocks.append(np.vstack(last))
    rows = np.vstack(blocks)
    counts = np.array([b.shape[0] for b in blocks])
    rstep = np.repeat(np.arange(Nt + 1), counts)
    per_step = _PerStep(rstep, counts)
    Hx_all, Hu_all, h_all = rows[:, :n], rows[:, n:n + m], rows[:, n + m]
    C, kind = rows[:, n + m + 1:2 * n + m + 1], rows[:, -1].astype(int)
    is_term = kind == 2
    # x_i = S_i x0 + T_i v + d_i, so a row (hx, hu) of step i reads
    # (hx T_i + hu at input block i [- slack]) v <= h - hx d_i - (hx S_i) x0
    HM = per_step.product(Hx_all, M)
    Gx, Gm, gm = HM[:, :n], HM[:, n:n + nv].copy(), h_all - HM[:, -1]
    hu_rows = np.flatnonzero(Hu_all.any(1))
    if hu_rows.size:   # input block i (the terminal's u_N is block Nt)
        cols = rstep[hu_rows, None] * m + np.arange(m)
        Gm[hu_rows[:, None], cols] += Hu_all[hu_rows]
    if nv > nu:
        Gm[is_term, nu] -= 1.0
    # tightening of the general rows for E_0 = {0}, and per-row maps for E_0 != {0}
    if Zfix is not None:
        t0 = np.abs(C @ Zfix).sum(1)
        M0 = None
        box0 = np.tile(np.abs(Zfix).sum(1), (Nt + 1, 1))
    else:
        CP = per_step.product(C, PW)
        M0, t0 = CP[:, :n], np.abs(CP[:, n:]).sum(1)
        box0 = np.abs(Wpad).sum(2)
    # input bounds: u_i in U tightened by h_{E_i}(K_i row), and their maps for E_0 != {0}
    if nv > nu:
        lb[nu] = 0.0
    KPhi = np.zeros((nu, n))
    steps = np.array([i for i, _ in lb_dirs])
    Kst = np.array([K for _, K in lb_dirs])                    # (steps, m, n)
    if Zfix is not None:
        ti = np.abs(Kst @ Zfix).sum(2)
    else:
        KP = np.matmul(Kst, PW[steps])
        ti = np.abs(KP[:, :, n:]).sum(2)
        if mpc.tighten_inputs:
            KPhi[:] = KP[:, :, :n].reshape(-1, n)
    if not mpc.tighten_inputs:
        ti = np.zeros_like(ti)
    lb[:nu] = np.tile(mpc.u_low, len(steps)) + ti.ravel()
    ub[:nu] = np.tile(mpc.u_high, len(steps)) - ti.ravel()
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
        weights = np.sqrt(np.arange(2.0, nv + n + 2.0))
        # (elementwise, not a matrix product: equal rows must project to equal floats)
        proj = (Gm * weights[:nv]).sum(1) + (Gx * weights[nv:]).sum(1)
        _, first, inv = np.unique(proj, return_index=True, return_inverse=True)
        rep = first[inv.ravel()]
        dup = np.flatnonzero(rep != np.arange(rep.size))
        if dup.size and not (np.array_equal(Gm[dup], Gm[rep[dup]])
                             and np.array_equal(Gx[dup], Gx[rep[dup]])):
            GG = np.hstack([Gm, Gx])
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


class _PerStep:
    """Products of each constraint row with its step's matrix, rows grouped by step (``rstep``
    sorted, ``counts`` rows a step): the rows are scattered into a zero-padded (steps, R, .)
    block, multiplied by the steps' matrices in one batched product and gathered back --
    ``einsum("rj,rjk->rk", rows, mats[rstep])`` (to rounding) without copying a matrix per row."""

    def __init__(self, rstep, counts):
        self.shape = (len(counts), int(counts.max()) if counts.size else 0)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.index = rstep * self.shape[1] + (np.arange(rstep.size) - starts[rstep])

    def product(self, rows, mats):
        """Row r of the result: rows[r] @ mats[rstep[r]]."""
        padded = np.zeros((self.shape[0] * self.shape[1], rows.shape[1]))
        padded[self.index] = rows
        out = np.matmul(padded.reshape(*self.shape, rows.shape[1]), mats)
        return out.reshape(-1, mats.shape[2])[self.index]


class Recursions:
    """The prediction and error recursions of mode sequences, shared by their prefixes.

    For modes sigma_0 .. sigma_{N-1}: M_i = [S_i | T_i | d_i] over a last row e_d' that carries the
    affine term (M_{i+1} = [A_i c_i; 0 1] M_i, then T_{i+1}'s block i = B_i, zero in T_i), and
    PW_i = [Phi_i | Wg_i]: the error propagation Phi_{i+1} = A_K,i Phi_i (applied to E_0) and the
    W-part generators of E_i (zero-padded, i n of them at step i; the one-step tube keeps W
    alone), with W_i = diag(eps + D_i) entering E_{i+1} (D_i the network-deviation bound on
    sigma_i + E_i, ``mpc.deviation``; stage-wise tube only). Step i depends only on sigma_0 ..
    sigma_i, so the recursion of a sequence is the first steps of that of any sequence it is a
    prefix of (the columns of T and Wg beyond its length are zero there): ``get`` slices a known
    longer sequence, or resumes from the longest known prefix -- the horizon bisection and the
    held tail of ``TubeMPC.solve_sequence`` re-use their candidate's steps. At most
    ``max_entries`` sequences are kept (oldest out)."""

    def __init__(self, max_entries: int = 64):
        self.max_entries = max_entries
        self._entries: list = []            # (keys, Mr, PW, dev), oldest first
        self._prefix: dict = {}             # keys[:k] -> entry holding it

    def get(self, mpc, modes, keys):
        """(Mr, PW, dev) over ``modes`` (their ``keys``): Mr (N+1, n+1, n+N m+1), PW
        (N+1, n, n+N n), dev (N, n)."""
        n, m, Nt = mpc.n, mpc.m, len(modes)
        hit = self._prefix.get(keys)
        if hit is not None:
            _, Mr, PW, dev = hit
            cols = np.r_[np.arange(n + Nt * m), Mr.shape[2] - 1]
            return Mr[:Nt + 1][:, :, cols], PW[:Nt + 1, :, :n + Nt * n], dev[:Nt].copy()
        k0 = next((k for k in range(Nt - 1, 0, -1) if keys[:k] in self._prefix), 0)
        Mr = np.zeros((Nt + 1, n + 1, n + Nt * m + 1))
        PW = np.zeros((Nt + 1, n, n + Nt * n))
        dev = np.zeros((Nt, n))
        if k0:
            _, M0, P0, d0 = self._prefix[keys[:k0]]
            Mr[:k0 + 1, :, :n + k0 * m] = M0[:k0 + 1, :, :n + k0 * m]
            Mr[:k0 + 1, :, -1] = M0[:k0 + 1, :, -1]
            PW[:k0 + 1, :, :n + k0 * n] = P0[:k0 + 1, :, :n + k0 * n]
            dev[:k0] = d0[:k0]
        else:
            Mr[0, :n, :n] = np.eye(n)
            Mr[0, n, -1] = 1.0
            PW[0, :, :n] = np.eye(n)
        self._extend(mpc, modes, Mr, PW, dev, k0)
        entry = (keys, Mr, PW, dev)
        self._entries.append(entry)
        for k in range(1, Nt + 1):
            self._prefix[keys[:k]] = entry
        if len(self._entries) > self.max_entries:
            old = self._entries.pop(0)
            for k in range(1, len(old[0]) + 1):
                if self._prefix.get(old[0][:k]) is old:
                    del self._prefix[old[0][:k]]
        return Mr, PW, dev.copy()

    @staticmethod
    def _extend(mpc, modes, Mr, PW, dev, start):
        """Steps ``start`` .. N-1 of the recursion (class docstring), in place."""
        n, m, Nt = mpc.n, mpc.m, len(modes)
        flat = PW.reshape(-1)
        one_step = mpc.tube == "one_step"
        deviation = None if one_step else mpc.deviation
        ones = np.ones(Nt * n)
        cols = PW.shape[2]
        diag = np.arange(n) * (cols + 1)    # W_i's diagonal block at (row (i+1) n, column k)
        for i in range(start, Nt):
            Ac, B, AK, rows = mpc.step_data(modes[i])
            np.matmul(Ac, Mr[i], out=Mr[i + 1])
            Mr[i + 1, :n, n + i * m:n + (i + 1) * m] = B
            k = n if one_step else n + i * n                # columns of [Phi_i | Wg_i] in use
            np.matmul(AK, PW[i, :, :k], out=PW[i + 1, :, :k])
            w = mpc.eps
            if deviation is not None and i > 0:   # E_0 = {0}: no departure at step 0
                GK, active, margin = rows
                dev[i] = deviation.from_support(active, margin, np.abs(GK @ PW[i, :, n:k]) @ ones[:k - n])
                w = mpc.eps + dev[i]
            flat[(i + 1) * n * cols + k + diag] = w
