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
the sequences that start alike (the prefixes of ``TubeMPC.solve_sequence``'s bisection). The
arithmetic of both is compiled (``condensed_kernels``) over a table of each mode's step data
(``StepTable``: its map, gain and closed-loop rows, filled on a mode's first use).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..compiled import kernel_array
from .condensed_kernels import condensed_arrays, group_equal_rows, recursion_steps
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

    @cached_property
    def nbytes(self) -> int:
        """The memory it holds, roughly: its arrays, and H and the rows of the QP three times
        (the QP's copies, their least-distance form and the solver workspace's, ``qp.DenseQP``)."""
        arrays = sum(v.nbytes for v in vars(self).values() if isinstance(v, np.ndarray))
        return arrays + 3 * (self.qp.H.nbytes + self.qp.A.nbytes)


def condense(mpc, modes, terminal, cell_constraints, soft, Zfix, keys=None) -> CondensedQP:
    """The condensed QP of ``mpc`` (a TubeMPC) over ``modes`` (module docstring); ``Zfix``: the
    fixed tube's generators, or None for the stage-wise / one-step tube; ``keys``: the modes'
    keys (default computed). The arithmetic is ``condensed_kernels.condensed_arrays``."""
    if keys is None:
        keys = tuple(mode_key(md) for md in modes)
    n, m = mpc.n, mpc.m
    Nt = len(modes)
    table = mpc.step_table
    idx = table.slots(mpc, modes, keys)
    joint_T = terminal is not None and terminal.joint
    nu = Nt * m + (m if joint_T else 0)
    nv = nu + (1 if (soft and terminal is not None) else 0)
    Mr, PW, dev = mpc.recursions.get(mpc, modes, keys, idx)
    # rows per step i: the cell of sigma_i (i < Nt, ``cell_constraints``), its guards, the
    # domain (i > 0), the terminal set (i = Nt); each row as [h_x, h_u, h, c, kind] with
    # c = (h_x - K' h_u) * mask its tightening direction (kind 0 cell, 1 domain, 2 terminal,
    # 3 guard; ``TubeMPC.step_rows``, cached per mode), assembled for all steps at once; the
    # input box of steps 0 .. Nt-1 (and of u_N) is tightened along each step's gain
    blocks = [mpc.step_rows(modes[i], cell_constraints, i > 0) for i in range(Nt)]
    last = [mpc.step_rows(None, False, True)]
    Kst = table.K[idx]
    if terminal is not None:
        Ht, ht = np.asarray(terminal.H, float), np.asarray(terminal.h, float)
        if terminal.joint:
            if Ht.shape[1] != n + m:
                raise ValueError("joint terminal polytope needs n + m columns")
            K = Kst[-1] if terminal.gain is None else np.asarray(terminal.gain, float)
            mask = None if terminal.tighten is None else np.asarray(terminal.tighten, bool)
            Hx, Hu = Ht[:, :n], Ht[:, n:]
            Kst = np.concatenate([Kst, K[None]])
            if terminal.gain is None:       # the last mode's gain, asked where it enters
                Ci = mpc._tightening(modes[-1], Hx, Hu, mask)
            else:
                Ci = Hx - Hu @ K if mask is None else (Hx - Hu @ K) * mask[:, None]
        else:
            if Ht.shape[1] != n:
                raise ValueError("state terminal polytope needs n columns")
            Hx, Hu, Ci = Ht, np.zeros((Ht.shape[0], m)), Ht
        last.append(np.hstack([Hx, Hu, ht[:, None], Ci, np.full((len(ht), 1), 2.0)]))
    blocks.append(np.vstack(last))
    rows = np.vstack(blocks)
    rstep = np.repeat(np.arange(Nt + 1), [b.shape[0] for b in blocks])
    fixed = Zfix is not None
    (M, Hc, Fx, fc, Fr, Fu, Cz, cz, dd, Gm, gm, Gx, t0, box0, lb, ub, Mall) = condensed_arrays(
        Mr, PW, Nt, nv, nu, mpc.Q, mpc.P, mpc.R, mpc.soft_weight, rows, rstep, Kst,
        np.arange(Kst.shape[0]), mpc.u_low, mpc.u_high, mpc.tighten_inputs, fixed,
        kernel_array(Zfix) if fixed else np.zeros((n, 0)), table.Ac, table.B, idx)
    # Rows equal in (G, Gx) (e.g. a cell's state bound and the domain wall on the same
    # coordinate) bound the same affine function of (v, x0): the QP keeps one of each group,
    # with the least right-hand side of the group at each solve (same feasible set).
    order = starts = None
    G_qp = Gm
    if Gm.shape[0]:
        groups, inv, collided = group_equal_rows(Gm, Gx)
        if collided:    # unequal rows of equal projections: group by the rows themselves
            _, first, inv = np.unique(np.hstack([Gm, Gx]), axis=0, return_index=True,
                                      return_inverse=True)
            rank = np.empty(first.size, int)
            rank[np.argsort(first, kind="stable")] = np.arange(first.size)
            groups, inv = first.size, rank[inv.ravel()]
        if groups < Gm.shape[0]:    # groups in the order of their first row
            order = np.argsort(inv, kind="stable")
            starts = np.searchsorted(inv[order], np.arange(groups))
            G_qp = Gm[order[starts]]
    kind = rows[:, -1]
    return CondensedQP(
        qp=DenseQP(Hc, G_qp, solver=mpc.solver), Nt=Nt, nv=nv, nu=nu, joint_T=joint_T,
        fixed=fixed, S2=M[:, :, :n].reshape(-1, n), T2=M[:, :, n:n + nv].reshape(-1, nv),
        d2=M[:, :, -1].ravel(), Fxr=np.hstack([Fx, Fr]), Fu=Fu, fc=fc, Cz=Cz, cz=cz, dd=dd,
        G=Gm, g=gm, Gx=Gx, Hx_rows=rows[:, :n], Hu_rows=rows[:, n:n + m], t0=t0, g_t0=gm - t0,
        rstep=rstep, is_cell=kind == 0, is_term=kind == 2, nrows=Gm.shape[0], row_order=order,
        row_starts=starts, Mall=None if fixed else Mall, lb0=lb, ub0=ub, box0=box0,
        deviation=dev)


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

    def get(self, mpc, modes, keys, idx):
        """(Mr, PW, dev) over ``modes`` (their ``keys``, their slots ``idx`` in
        ``mpc.step_table``): Mr (N+1, n+1, n+N m+1), PW (N+1, n, n+N n; the one-step
        tube 2n), dev (N, n)."""
        n, m, Nt = mpc.n, mpc.m, len(modes)
        # PW's columns in use after k steps: Phi's n and W's k n (the one-step tube's W alone)
        width = (lambda k: 2 * n) if mpc.tube == "one_step" else (lambda k: n + k * n)
        hit = self._prefix.get(keys)
        if hit is not None:
            _, Mr, PW, dev = hit
            cols = np.r_[np.arange(n + Nt * m), Mr.shape[2] - 1]
            return (np.ascontiguousarray(Mr[:Nt + 1][:, :, cols]),
                    np.ascontiguousarray(PW[:Nt + 1, :, :width(Nt)]), dev[:Nt].copy())
        k0 = next((k for k in range(Nt - 1, 0, -1) if keys[:k] in self._prefix), 0)
        Mr = np.zeros((Nt + 1, n + 1, n + Nt * m + 1))
        PW = np.zeros((Nt + 1, n, width(Nt)))
        dev = np.zeros((Nt, n))
        if k0:
            _, M0, P0, d0 = self._prefix[keys[:k0]]
            Mr[:k0 + 1, :, :n + k0 * m] = M0[:k0 + 1, :, :n + k0 * m]
            Mr[:k0 + 1, :, -1] = M0[:k0 + 1, :, -1]
            PW[:k0 + 1, :, :width(k0)] = P0[:k0 + 1, :, :width(k0)]
            dev[:k0] = d0[:k0]
        else:
            Mr[0, :n, :n] = np.eye(n)
            Mr[0, n, -1] = 1.0
            PW[0, :, :n] = np.eye(n)
        self._extend(mpc, idx, Mr, PW, dev, k0)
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
    def _extend(mpc, idx, Mr, PW, dev, start):
        """Steps ``start`` .. N-1 of the recursion (class docstring), in place
        (``condensed_kernels.recursion_steps``)."""
        t = mpc.step_table
        one_step = mpc.tube == "one_step"
        use_dev = mpc.deviation is not None and not one_step
        recursion_steps(Mr, PW, dev, start, idx, t.Ac, t.B, t.AK, mpc.eps, one_step, use_dev,
                        t.GK, t.active, t.margin, *t.deviation_args)


class StepTable:
    """What a prediction step in a mode needs, per mode key, in arrays indexed by slot (the
    kernels' inputs, ``condensed_kernels``): [A c; 0 1] (the map on (x, 1)), B, the gain K,
    A - B K and, with a network-deviation bound (``model.deviation``), the closed-loop rows
    G_x - G_u K, the pattern bits and the margins of ``NetworkDeviation.closed_loop_rows``.
    A slot is filled on a mode's first use; the arrays double when full. Where the gain does not
    enter the tube (``TubeMPC.gain_in_tube`` False: the one-step tube from E_0 = {0} with an
    untightened input box) the slot keeps K = 0 and A_K = A, which only E_0's maps read, and the
    mode's gain is not asked."""

    def __init__(self, n: int, m: int, deviation=None):
        self._slot: dict = {}
        self.n, self.m, self._deviation = n, m, deviation
        neurons = deviation.network.n_neurons if deviation is not None else 1
        cap = 64
        self.Ac, self.B = np.zeros((cap, n + 1, n + 1)), np.zeros((cap, n, m))
        self.K, self.AK = np.zeros((cap, m, n)), np.zeros((cap, n, n))
        self.GK, self.margin = np.zeros((cap, neurons, n)), np.zeros((cap, neurons))
        self.active = np.zeros((cap, neurons), bool)
        self.deviation_args = (np.ones(1, np.int64), np.zeros(0), np.zeros(1, np.int64),
                               np.zeros((n, 1))) if deviation is None else deviation.kernel_args()

    def slots(self, mpc, modes, keys) -> np.ndarray:
        """The slots of ``modes`` (their ``keys``), filling those met first."""
        get = self._slot.get
        out = [get(k) for k in keys]
        if None in out:
            out = [s if s is not None else self._fill(mpc, md, k)
                   for s, md, k in zip(out, modes, keys)]
        return np.array(out, dtype=np.int64)

    def _fill(self, mpc, mode, key) -> int:
        s = self._slot.get(key)         # (a mode met twice in one sequence)
        if s is not None:
            return s
        A, B, c = mpc._map(mode)
        n, m = self.n, self.m
        if A.shape != (n, n) or B.shape != (n, m) or c.shape != (n,):
            raise ValueError(f"mode {key!r} has A{A.shape}, B{B.shape}, c{c.shape}; expected "
                             f"({n},{n}), ({n},{m}), ({n},)")
        K = mpc.gain(mode) if mpc.gain_in_tube else np.zeros((m, n))
        s = len(self._slot)
        if s == self.Ac.shape[0]:
            for name in ("Ac", "B", "K", "AK", "GK", "margin", "active"):
                arr = getattr(self, name)
                setattr(self, name, np.concatenate([arr, np.zeros_like(arr)]))
        self.Ac[s, :n, :n], self.Ac[s, :n, n], self.Ac[s, n, n] = A, c, 1.0
        self.B[s], self.K[s], self.AK[s] = B, K, A - B @ K
        if self._deviation is not None:
            GK, active, margin = self._deviation.closed_loop_rows(mode, K)
            self.GK[s], self.active[s], self.margin[s] = GK, active, margin
        self._slot[key] = s
        return s
