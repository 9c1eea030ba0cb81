"""Tube-MPC over a mode sequence: the transition problem (33)-(34), generalised across cells.

(Over 500 lines: the horizon search and the mode-sequence iteration share the solver's caches of
condensed QPs, gains, maps and cell rows, and the contract below; the QP itself is built in
``condensed``, the sets in ``tube``.)

A *mode* is any object with an affine map ``A (n x n), B (n x m), c (n,)`` (x+ = A x + B u + c)
and a joint polytope H [x; u] <= h given as ``mode.polytope.A / mode.polytope.b`` (an HPolytope,
e.g. a partition ``Cell``) or ``mode.H / mode.h``.  Modes are compared by ``mode.key`` if present,
else by identity.

Nominal prediction over sigma_0 .. sigma_{N-1}:  x_bar_{i+1} = A_i x_bar_i + B_i u_bar_i + c_i, with
(x_bar_i, u_bar_i) in the tightened polytope of sigma_i, x_bar_i in the tightened domain box and
u_bar_i in the tightened input box.  Real pair = (x_bar_i + e_i, u_bar_i - K_i e_i) (sign
convention of ``minimax``), error dynamics e+ = (A_i - B_i K_i) e + w, w in W = {|w_j| <= eps_j}.

Tube (error sets E_i, zonotopes with centre 0):
* ``tube="stagewise"`` (Chisci et al. 2001): E_0 given (default {0}), E_{i+1} = A_K,i E_i + W, so a
  row (h_x, h_u) of step i is tightened by h_{E_i}(h_x - K_i' h_u) = sum_{k<i} h_W(Phi' c) + ...;
  valid for non-contractive A_K and per-mode gains.
* ``tube="fixed"``: E_i = Z for all i, Z = (1 - a)^{-1} F_s the outer approximation of the minimal
  RPI set (Rakovic et al. 2005) of a common A_K with rho(A_K) < 1 (A_K^s W within a W).
* ``tube="one_step"``: E_i = W for i >= 1: the error of one step of a nominal that is re-solved
  from the measured state at every step (only its first input is applied, so the next real state
  is x_bar_1 + w); the later steps keep the same margin instead of a growing one -- for long
  horizons over which the stage-wise tube of a system with unstabilisable directions (a car's
  position) outgrows the domain. It certifies the next step, not recursive feasibility. It starts
  from E_0 = {0} (an error set passed in is refused).
* ``deviation`` (optional, ``model.deviation.NetworkDeviation``): with the stage-wise tube,
  E_{i+1} = A_K,i E_i + W + D_i, D_i the box of the network's departure from sigma_i's affine map
  on sigma_i + E_i (exact from the weights).  The real pair may then leave the nominal's cell, so
  the neuron facets need no tightening, and the tube holds over the whole horizon under
  u = u_bar_i - K_i e_i (assumptions in ``model.deviation``); it starts from E_0 = {0} (a
  nominal re-solved at the measured state).
* ``tighten_rows(mode)`` (optional) says which rows of a mode's polytope are tightened; the others
  bind the nominal only. The agent uses it to tighten the safety rows (domain walls, obstacle and
  target faces) and leave the neuron facets untightened when the nominal restarts at the measured
  state every step (``HybridController(reinit="always")``): the applied pair is then the nominal's
  step-0 pair, inside its cell, so the prediction of the real step is exact up to W.
The per-step cross-section is exposed as the half-widths of the interval hull of E_i
(``MPCSolution.tube_halfwidth``) and the per-row support values (``tightening``).

Cost (33): sum_i ||x_bar_i - x_r||_Q^2 + ||u_bar_i - u_r||_R^2 + ||x_bar_N - x_r||_P^2, plus
``soft_weight`` (s + s^2) for the slack s >= 0 of a softened terminal constraint.

Terminal set (optional): a state polytope G x <= g (e.g. the target box) or a joint polytope of the
next cell (exists u_N with (x_bar_N, u_N) in it, tightened with that cell's gain).

Horizon scheme (``solve_transition``, the paper's one-cell form, all steps in the current cell):
the terminal step is the *shortest* horizon Nt <= N whose terminal constraint is met exactly; each
QP softens the terminal constraint by an exact penalty, so a QP is infeasible (the state must leave
the cell before Nt: shorten), met with slack > 0, or met exactly.  Slack > 0 has two causes: the
next cell is out of reach in Nt steps (the slack falls as Nt grows: lengthen), or the stage-wise
tube, which grows with the step index (linearly when rho(A_K) ~ 1), has made the tightened
terminal step unreachable (the slack rises with Nt: shorten) -- the second is what long horizons
hit.  The search starts from a hint (the previous horizon - 1; N // 2 without one); from a relaxed
start it lengthens while the slack does not rise, then shortens while it does not rise; from an
exact horizon it gallops down (1, 2, 4, ... steps) and bisects to the shortest exact one (exact
horizons form an interval).  When no Nt meets the terminal set, the solved relaxed solution with
the least slack is returned with status "relaxed": the terminal constraint is then only a cost, so
the controller still progresses.  ``min_exact`` skips the probes of horizons known to be inexact:
``HybridController`` passes the previous exact horizon - 1 when the problem is the previous one
shifted (no re-initialisation), since a k-step exact plan of the shifted problem, prepended with
the applied u_bar_0, would have been a (k + 1)-step exact plan of the previous one (its error set
E_1 is contained in the propagated E_0', so the shifted constraints are at least as tight); the
search then costs one QP per step.  Each QP's H and constraint matrix depend only on the mode
sequence, terminal set and flags (the cache key): x0, the references and E_0 enter its vectors,
and a cached problem keeps its DAQP workspace (``qp.DenseQP``), so a cache hit costs one solve.
A mode's gain, affine map and cell rows are cached per mode key (a mode is immutable). A callable
gain is asked only where it enters the QP (``gain_in_tube``, ``_tightening``): with the one-step
tube, whose E_0 is {0}, and an untightened input box, only a tightened row with an input part
needs it, so a safety-tightened nominal re-solved at the measured state (the leg) asks none;
``modes_used`` lists the modes met, for a report of every cell's gain made off the control loop.

Mode-sequence iteration (``solve_sequence``, the DESIGN.md pendulum scheme): roll the current input
sequence through the piecewise model with the caller's ``locate(z)``; disallowed or unknown modes
are replaced by the previous step's mode; solve the QP with those maps (domain and input box only,
terminal soft), repeat until the modes agree (where the tube empties the tightened input box
before step N, so that no QP over N steps exists, the iteration runs over the steps before that,
its last input held beyond; with ``damping`` d < 1 the inputs are damped from the second QP on,
u <- u + d (u_QP - u) before the rollout: the undamped iteration can alternate between sequences
without settling); then solve once with every step constrained to its mode's tightened
polytope, and the last predicted state in a mode too (the caller's terminal set,
else some u with (x_bar_N, u) in the mode of the last step), so no predicted state is left
unconstrained. When the iterated modes admit no feasible QP, the modes of the initial inputs and
of u_ref held are tried.  Where a candidate is infeasible over the full horizon, its longest
feasible prefix (searched out from the last repair's, then bisected: the prefixes of a feasible
prefix are feasible, up to the terminal rows' gain; ``_longest_true``) is extended to the full
horizon with its last cell held (the rollout's later cell changes are what the tightened QP could
not meet in time; ``info["held_tail"]`` counts the held steps); where that is infeasible, with
``reference_tail``, the prefix (or one of half its steps, or of one step) followed by the cells of
u_ref held from its end (``info["reference_tail"]``: a cell is one of (x, u), so a held cell keeps
the prefix's motion going, where the reference input may bring the nominal to rest); where those
are infeasible too, the full-horizon plan of the initial modes where it is solved as posed
(``info["initial_modes"]``), else the prefix alone (status "short_horizon"); only a candidate
without a feasible prefix passes to the next, and with none "infeasible" (the controller then
falls back).  ``guards``
(optional, the agent's obstacle faces): half-spaces per mode, tightened, in every QP -- the
iteration's, so its inputs do not run through an obstacle the final cell-constrained QP would
then have to avoid, and the cell-constrained ones, where a face is often not a facet of the cell
(a neuron facet lies between the cell and the obstacle) and so would not be tightened as a cell
row: the nominal could then pass within the tube's width of the obstacle; a rollout step in a
disallowed cell then keeps the last allowed mode for the rest of the horizon
(``rollout_modes``).  Shortcut (same result, one QP): the final QP of the initial modes is solved
first; when none of the rows the iteration's QP lacks is active at its solution and its rollout
keeps the modes, it is what the iteration would return (see ``solve_sequence``).  Cycles (same
result, fewer QPs): undamped, each iteration is a function of its modes and span alone (a QP's
solution depends on its data alone, ``qp.DenseQP``), so where those return to an earlier
iteration's the rest repeats with that period, and the modes the last iteration would give are
taken from the cycle (on the leg's approach most steps alternate between two sequences).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..compiled import kernel_array
from .condensed import CondensedQP, Recursions, StepTable, condense
from .qp import check_solver
from .status import SOLVED, Status
from .tube import (Terminal, affine_map, joint_polytope, mode_key, mrpi_outer, reduce_zonotope,  # noqa: F401
                   terminal_box, terminal_from_mode)

__all__ = ["joint_polytope", "affine_map", "mode_key", "Terminal", "terminal_from_mode",
           "terminal_box", "mrpi_outer", "reduce_zonotope", "MPCSolution", "TubeMPC"]


# ---------------------------------------------------------------- solution
@dataclass
class MPCSolution:
    status: Status                  # see agents.abstraction.control.status
    x_bar: np.ndarray | None        # (Nt+1, n)
    u_bar: np.ndarray | None        # (Nt, m)
    modes: list
    horizon: int
    cost: float = np.inf
    u_terminal: np.ndarray | None = None
    terminal_slack: float = 0.0
    terminal_reached: bool = False
    tube_halfwidth: np.ndarray | None = None     # (Nt+1, n) interval hull of E_i
    tightening: np.ndarray | None = None         # support value per constraint row
    row_step: np.ndarray | None = None           # step index of each constraint row
    qp_iterations: int = 0
    qp_solves: int = 0
    mode_iterations: int = 0
    qp_status: str = ""
    solve_time: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in SOLVED


def _mat(M, shape, name):
    M = np.asarray(M, dtype=float)
    if M.ndim == 0 and shape[0] == shape[1]:
        M = M * np.eye(shape[0])
    elif M.ndim == 1 and M.size == shape[0] == shape[1]:
        M = np.diag(M)
    if M.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(M, M.T):
        raise ValueError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(M).min() < -1e-12:
        raise ValueError(f"{name} must be positive semi-definite")
    return kernel_array(M)


def _longest_true(ok: Callable[[int], bool], n: int, hint: int | None = None) -> int:
    """The largest k in 1 .. n - 1 with ok(k), for ok monotone (true up to some k, false after)
    and ok(n) known false; 0 where ok(1) is false. Without a hint a bisection (about log2 n
    probes); with one, probes out from the hint by doubling steps, then a bisection of the bracket:
    at most 2 probes when the answer is the hint or one less (a repair one step after the last).
    Under monotonicity both give the same k."""
    lo, hi = 0, n                                   # ok(lo) (or lo = 0), not ok(hi)
    hint = None if hint is None else min(hint, n - 1)
    if hint is not None and hint > 0:
        step = 1
        if ok(hint):
            lo = hint
            while lo + step < hi and ok(lo + step):
                lo += step
                step *= 2
            hi = min(hi, lo + step)
        else:
            hi = hint
            while hi - step > lo and not ok(hi - step):
                hi -= step
                step *= 2
            lo = max(lo, hi - step)                 # probed true, or 0
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _vec(v, n, name, allow_inf=False):
    v = np.asarray(v, dtype=float).ravel()
    if v.size == 1 and n > 1:
        v = np.full(n, float(v[0]))
    if v.size != n:
        raise ValueError(f"{name} must have {n} entries, got {v.size}")
    if not (np.isfinite(v).all() if not allow_inf else not np.isnan(v).any()):
        raise ValueError(f"{name} contains NaN" + ("" if allow_inf else " or inf"))
    return kernel_array(v)


class TubeMPC:
    """Tube-MPC for the nominal system over a mode sequence (eqs. 33-34).

    Q, R, P: stage/terminal weights (P default Q).  horizon: N.  x_low/x_high: domain box X;
    u_low/u_high: input box U.  w_bound: eps (per-dim disturbance bound, W = {|w| <= eps}).
    gain: K (m x n, u~ = -K x~) or a callable mode -> K.  tube: "stagewise" | "fixed" | "auto"
    ("fixed" needs a constant gain with rho(A - B K) < 1 for every mode; "auto" picks it when
    possible).  solver: the QP solver, "daqp" (direct, cached workspaces) or any other of
    ``qp.installed_solvers()`` (through qpsolvers; ValueError naming the installed ones
    otherwise).  soft_weight: exact-penalty weight of terminal slack.  cache_mb: the memory the
    condensed QPs kept for re-use may take (``CondensedQP.nbytes``; least recently used out; a
    hold near many cell faces re-visits hundreds of mode sequences, 50-300 kB each).
    """

    def __init__(self, Q, R, *, horizon, x_low, x_high, u_low, u_high, w_bound, gain,
                 P=None, tube="stagewise", solver="daqp", soft_weight=1e5, terminal_tol=1e-6,
                 cache_mb: float = 256.0, tighten_rows: Callable | None = None,
                 tighten_inputs: bool = True, guards: Callable | None = None, deviation=None):
        x_low = np.asarray(x_low, dtype=float).ravel()
        n = x_low.size
        u_low = np.asarray(u_low, dtype=float).ravel()
        m = u_low.size
        self.n, self.m = n, m
        self.Q = _mat(Q, (n, n), "Q")
        self.R = _mat(R, (m, m), "R")
        if np.linalg.eigvalsh(self.R).min() <= 0:
            raise ValueError("R must be positive definite")
        self.P = self.Q.copy() if P is None else _mat(P, (n, n), "P")
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.N = int(horizon)
        self.x_low = _vec(x_low, n, "x_low", True)
        self.x_high = _vec(x_high, n, "x_high", True)
        self.u_low = _vec(u_low, m, "u_low", True)
        self.u_high = _vec(u_high, m, "u_high", True)
        if np.any(self.x_low > self.x_high) or np.any(self.u_low > self.u_high):
            raise ValueError("box lower bounds must not exceed upper bounds")
        self.eps = _vec(w_bound, n, "w_bound")
        if np.any(self.eps < 0):
            raise ValueError(f"w_bound must be non-negative, got {self.eps}")
        if callable(gain):
            self._gain_fn, self._K = gain, None
        else:
            K = np.asarray(gain, dtype=float).reshape(m, n) if np.size(gain) == m * n else None
            if K is None or not np.all(np.isfinite(K)):
                raise ValueError(f"gain must be an {m}x{n} matrix or a callable")
            self._gain_fn, self._K = None, K
        if tube not in ("stagewise", "fixed", "auto", "one_step"):
            raise ValueError(f"tube must be 'stagewise', 'fixed', 'auto' or 'one_step', got {tube!r}")
        self.tube, self.solver = tube, check_solver(solver)
        # the network's departure from the mode's affine map on the mode + the joint tube
        # (``model.deviation.NetworkDeviation``: closed_loop_rows, from_support), added to W stage
        # by stage
        if deviation is not None and tube not in ("stagewise", "one_step"):
            raise ValueError(f"a network-deviation bound needs tube='stagewise', got tube={tube!r}")
        self.deviation = deviation
        # whether a mode's gain enters the condensed QP beyond its tightened rows: the stage-wise
        # tube (A_K E_i), the input box (K E_i), the deviation bound's closed-loop rows; without
        # them (one-step tube from E_0 = {0}, untightened inputs) the step table keeps K = 0
        self.gain_in_tube = tube != "one_step" or bool(tighten_inputs) or deviation is not None
        self.soft_weight = float(soft_weight)
        self.terminal_tol = float(terminal_tol)
        if not cache_mb > 0:
            raise ValueError(f"cache_mb must be positive, got {cache_mb!r}")
        self._cache: dict = {}     # QP key -> CondensedQP, least recently used first
        self._cache_bytes, self._cache_limit = 0, float(cache_mb) * 2 ** 20
        # tighten_rows(mode) -> bool per row of the mode's polytope (True: tighten by the tube);
        # default all rows. Rows left untightened bind the nominal only (see module docstring).
        self.tighten_rows = tighten_rows
        # tighten_inputs=False: the input box binds the nominal inputs only (sound when the
        # nominal restarts at the measured state each step: only u_bar_0 is applied, untightened)
        self.tighten_inputs = bool(tighten_inputs)
        # guards(mode) -> (H, h): half-spaces H [x; u] <= h holding on the mode's cell, kept (and
        # tightened by the tube) in every QP, with or without cell constraints (module docstring).
        # The agent passes, per obstacle the cell is outside of by a single face, that face.
        self.guards = guards
        self._guards: dict = {}    # mode key -> guard block (Hx, Hu, h, C)
        self._Z: dict = {}
        self._gains: dict = {}     # mode key -> K (callable gain)
        self._maps: dict = {}      # mode key -> (A, B, c)
        self._modes: dict = {}     # mode key -> mode (``modes_used``)
        # per mode key, what a prediction step needs, for the condensed builds' kernels
        self.step_table = StepTable(n, m, deviation)
        self.recursions = Recursions()  # the condensed QPs' recursions, shared by prefixes
        self._blocks: dict = {}    # mode key -> cell rows (``_cell_block``)
        self._rows: dict = {}      # (mode key, flags) -> a step's rows (``step_rows``)
        self._try_shortcut = True  # solve_sequence: try the shortcut (see there)
        self._prefix_hint = None   # solve_sequence: the last repair's feasible prefix (speed only)

    # ------------------------------------------------------------ gains / tube
    def gain(self, mode) -> np.ndarray:
        """K of ``mode`` (a callable gain is asked once per mode key: a mode's gain is fixed, as
        the QP cache already assumes)."""
        if self._gain_fn is None:
            return self._K
        k = mode_key(mode)
        K = self._gains.get(k)
        if K is None:
            K = self._gains[k] = np.asarray(self._gain_fn(mode), float)
        return K

    def _map(self, mode):
        """``affine_map(mode)``, cached per mode key."""
        k = mode_key(mode)
        abc = self._maps.get(k)
        if abc is None:
            abc = self._maps[k] = affine_map(mode)
            self._modes[k] = mode
        return abc

    def modes_used(self) -> dict:
        """Every mode whose map a QP of this MPC has used, by mode key (its gain may not have been
        asked: ``gain_in_tube``)."""
        return dict(self._modes)

    def _tightening(self, mode, Hx, Hu, mask=None) -> np.ndarray:
        """C = (H_x - H_u K) * mask: the tightening directions of the rows (H_x, H_u) of a step in
        ``mode`` under u = u_bar - K e (module docstring; ``mask`` the tightened rows, default all).
        The gain is asked only where a tightened row has an input part: elsewhere C = H_x * mask."""
        tightened = np.any(Hu != 0, axis=1)
        if mask is not None:
            tightened &= mask
        C = Hx - Hu @ self.gain(mode) if tightened.any() else Hx
        return C if mask is None else C * mask[:, None]

    def _cell_block(self, mode):
        """(Hx, Hu, h, C) of a mode's joint polytope, C the tightening directions of its rows
        (``_tightening`` with the ``tighten_rows`` mask); cached per mode key."""
        k = mode_key(mode)
        blk = self._blocks.get(k)
        if blk is None:
            H, h = joint_polytope(mode)
            n, m = self.n, self.m
            if H.shape[1] != n + m:
                raise ValueError(f"mode {k!r} polytope has {H.shape[1]} columns, expected {n + m}")
            Hx, Hu = H[:, :n], H[:, n:]
            mask = None if self.tighten_rows is None else np.asarray(self.tighten_rows(mode), bool)
            blk = self._blocks[k] = (Hx, Hu, h, self._tightening(mode, Hx, Hu, mask))
        return blk

    def step_rows(self, mode, cell_constraints: bool, domain: bool) -> np.ndarray:
        """The constraint rows of one prediction step in ``mode`` as [h_x, h_u, h, c, kind]
        (``condensed``): the mode's cell rows (with ``cell_constraints``; kind 0), its guards
        (kind 3), the domain walls (with ``domain``, i.e. after step 0; kind 1); cached per mode
        key and flags. ``mode=None``: the domain walls alone (the last predicted state)."""
        key = (None if mode is None else mode_key(mode), bool(cell_constraints), bool(domain))
        rows = self._rows.get(key)
        if rows is None:
            n, m = self.n, self.m
            parts = []
            if mode is not None:
                if cell_constraints:
                    parts.append((*self._cell_block(mode), 0.0))
                if self.guards is not None:
                    parts.append((*self._guard_block(mode), 3.0))
            if domain:
                I = np.eye(n)
                fin_hi, fin_lo = np.isfinite(self.x_high), np.isfinite(self.x_low)
                Hx = np.vstack([I[fin_hi], -I[fin_lo]])
                parts.append((Hx, np.zeros((Hx.shape[0], m)),
                              np.concatenate([self.x_high[fin_hi], -self.x_low[fin_lo]]), Hx, 1.0))
            rows = np.vstack([np.zeros((0, 2 * n + m + 2))]
                             + [np.hstack([Hx, Hu, h[:, None], C, np.full((len(h), 1), kd)])
                                for Hx, Hu, h, C, kd in parts])
            rows.setflags(write=False)
            self._rows[key] = rows
        return rows

    def _guard_block(self, mode):
        """(Hx, Hu, h, C) of a mode's ``guards`` (all tightened; cached per mode key)."""
        k = mode_key(mode)
        blk = self._guards.get(k)
        if blk is None:
            H, h = self.guards(mode)
            H, h = np.asarray(H, float).reshape(-1, self.n + self.m), np.asarray(h, float).ravel()
            Hx, Hu = H[:, :self.n], H[:, self.n:]
            blk = self._guards[k] = (Hx, Hu, h, self._tightening(mode, Hx, Hu))
        return blk

    def fixed_tube(self, mode):
        """mRPI outer approximation for the constant gain on ``mode`` (None if unavailable)."""
        if self._K is None:
            return None
        k = mode_key(mode)
        if k not in self._Z:
            A, B, _ = affine_map(mode)
            AK = A - B @ self._K
            self._Z[k] = mrpi_outer(AK, self.eps) if np.max(np.abs(np.linalg.eigvals(AK))) < 1 else None
        return self._Z[k]

    def _use_fixed(self, modes):
        if self.tube in ("stagewise", "one_step"):
            return None
        Zs = [self.fixed_tube(md) for md in modes]
        if any(z is None for z in Zs):
            if self.tube == "fixed":
                raise ValueError("tube='fixed' needs a constant gain with rho(A - B K) < 1 in every mode")
            return None
        # one zonotope valid for all modes: take the one with the largest interval hull per mode
        # only if all modes share it (same A_K); otherwise fall back to stage-wise
        G0 = Zs[0][0]
        if all(z[0].shape == G0.shape and np.allclose(z[0], G0) for z in Zs):
            return G0
        if self.tube == "fixed":
            raise ValueError("tube='fixed' needs the same closed loop A - B K in every mode")
        return None

    # ------------------------------------------------------------ condensed QP
    @staticmethod
    def _key(mode_keys, terminal, cell_constraints, soft):
        """QP cache key: the mode sequence, the terminal set and the two flags (not x0, the
        references or E_0, which enter the vectors only)."""
        return (mode_keys,
                None if terminal is None else (terminal.key if terminal.key is not None else id(terminal)),
                bool(cell_constraints), bool(soft))

    def _problem(self, modes, terminal, cell_constraints, soft, key=None) -> CondensedQP:
        if key is None:
            key = self._key(tuple(mode_key(md) for md in modes), terminal, cell_constraints, soft)
        prob = self._cache.pop(key, None)       # least recently used out: re-inserted last
        if prob is None:
            Zfix = self._use_fixed(modes)
            prob = condense(self, modes, terminal, cell_constraints, soft, Zfix, keys=key[0])
            self._cache_bytes += prob.nbytes
            while self._cache and self._cache_bytes > self._cache_limit:
                self._cache_bytes -= self._cache.pop(next(iter(self._cache))).nbytes
        self._cache[key] = prob
        return prob

    def _refs(self, x_ref, u_ref):
        x_ref = np.zeros(self.n) if x_ref is None else _vec(x_ref, self.n, "x_ref")
        u_ref = np.zeros(self.m) if u_ref is None else _vec(u_ref, self.m, "u_ref")
        return x_ref, u_ref

    def _error_gens(self, error_set):
        """Generators (n x q, q >= 1) of E_0, or None for E_0 = {0}."""
        if error_set is None or not np.size(error_set) or not np.any(error_set):
            return None
        if self.deviation is not None or self.tube == "one_step":
            tube = "one-step" if self.deviation is None else "network-deviation"
            raise ValueError(f"the {tube} tube starts from E_0 = {{0}}: re-solve from the "
                             "measured state (HybridController(reinit='always'))")
        return np.asarray(error_set, float).reshape(self.n, -1)

    def solve(self, x0, modes: Sequence, terminal: Terminal | None = None, x_ref=None, u_ref=None,
              error_set: np.ndarray | None = None, cell_constraints: bool = True,
              terminal_soft: bool = False, warm: np.ndarray | None = None) -> MPCSolution:
        """One QP: predicted step i uses modes[i] (horizon = len(modes)).

        error_set: generators (n x q) of E_0 (zonotope, centre 0) for the stage-wise tube; ignored
        by the fixed tube.  Returns an MPCSolution whose status is "optimal" (terminal met),
        "relaxed" (soft terminal with slack > terminal_tol) or a failure status.
        """
        t_start = time.perf_counter()
        x0 = _vec(x0, self.n, "x0")
        x_ref, u_ref = self._refs(x_ref, u_ref)
        modes = list(modes)
        if not modes:
            raise ValueError("modes must hold at least one mode")
        prob = self._problem(modes, terminal, cell_constraints, terminal_soft)
        return self._solve(prob, x0, modes, terminal, x_ref, u_ref, self._error_gens(error_set),
                           warm, t_start)

    def _solve(self, prob, x0, modes, terminal, x_ref, u_ref, G0, warm, t_start,
               finish=True) -> MPCSolution:
        """``solve`` on a built problem with checked vectors (G0: ``_error_gens``).  With
        ``finish=False`` only the status and the terminal slack are filled in (the horizon search
        needs no more); ``_finish`` completes the solution it keeps."""
        nv, nu = prob.nv, prob.nu
        lb, ub = prob.lb0, prob.ub0
        box_add = None
        if G0 is not None and not prob.fixed:
            # support values of E_0 = G0 B_inf in every direction at once: rows, inputs, tube
            # (a product with ones: numpy's sum over a short last axis is several times slower)
            sup = np.abs(prob.Mall @ G0) @ np.ones(G0.shape[1])
            r = prob.nrows
            t = prob.t0 + sup[:r]
            ti = sup[r:r + nv]
            lb, ub = lb + ti, ub - ti
            box_add = sup[r + nv:]
            b = prob.g - t - prob.Gx @ x0
        else:
            t = prob.t0
            b = prob.g_t0 - prob.Gx @ x0
        f = prob.Fxr @ np.concatenate([x0, x_ref]) + prob.Fu @ u_ref + prob.fc
        sol_b = b
        if prob.row_order is not None:
            b = np.minimum.reduceat(b[prob.row_order], prob.row_starts)
        res = prob.qp.solve(f, b, lb, ub, x0=warm)
        sol = MPCSolution(Status(res.status) if not res.ok else Status.OPTIMAL, None, None, modes, prob.Nt,
                          tightening=t, row_step=prob.rstep, qp_iterations=res.iterations,
                          qp_solves=1, qp_status=res.status)
        if res.ok:
            v = res.x
            sol.terminal_slack = float(v[nu]) if nv > nu else 0.0
            sol.terminal_reached = terminal is not None and sol.terminal_slack <= self.terminal_tol
            if nv > nu and sol.terminal_slack > self.terminal_tol:
                sol.status = Status.RELAXED
            sol.info["v"] = v
        sol.info["_objective"] = res.objective
        sol.info["_box_add"] = box_add
        sol.info["_b"] = sol_b
        if finish:
            self._finish(sol, prob, x0, x_ref, u_ref)
        sol.solve_time = time.perf_counter() - t_start
        return sol

    def _finish(self, sol, prob, x0, x_ref, u_ref):
        """Tube cross-sections, nominal trajectory, inputs and the cost J of (33) of a solve."""
        Nt, nu, m = prob.Nt, prob.nu, self.m
        box = prob.box0
        box_add = sol.info.pop("_box_add", None)
        sol.info.pop("_b", None)
        if box_add is not None:
            box = box + box_add.reshape(box.shape)
        sol.tube_halfwidth = box
        objective = sol.info.pop("_objective", np.inf)
        v = sol.info.get("v")
        if sol.ok and v is not None:
            sol.x_bar = (prob.S2 @ x0 + prob.T2 @ v + prob.d2).reshape(Nt + 1, self.n)
            sol.u_bar = v[:Nt * m].reshape(Nt, m)
            sol.u_terminal = v[Nt * m:nu] if prob.joint_T else None
            z = np.concatenate([x0, x_ref, u_ref])
            sol.cost = float(objective + z @ (prob.Cz @ z) + prob.cz @ z + prob.dd)

    # ------------------------------------------------------------ paper form with horizon search
    def solve_transition(self, x0, mode, terminal: Terminal, x_ref=None, u_ref=None,
                         error_set=None, horizon_hint: int | None = None,
                         min_exact: int | None = None) -> MPCSolution:
        """Paper's one-cell transition: every step in ``mode``, terminal in ``terminal``.

        Shortest horizon Nt <= N meeting the terminal constraint exactly (see module docstring);
        "relaxed" if none does.  ``min_exact``: horizons below it are known to miss the terminal
        constraint (``HybridController`` passes the previous exact horizon - 1 when this problem
        is the previous one shifted by a step: same goal, x0 = its x_bar_1, error set propagated
        with the MPC's gain -- a feasible k-step plan here, prepended with the applied u_bar_0,
        would be a feasible (k+1)-step plan there); they are not probed.
        """
        t_start = time.perf_counter()
        N = self.N
        h = max(N // 2, 1) if horizon_hint is None else int(min(max(horizon_hint, 1), N))
        lo_known = 0 if min_exact is None else int(min(max(min_exact, 1), h)) - 1
        results: dict[int, MPCSolution] = {}
        x0 = _vec(x0, self.n, "x0")
        x_ref, u_ref = self._refs(x_ref, u_ref)
        G0 = self._error_gens(error_set)
        mk = mode_key(mode)

        def run(k):
            if k not in results:
                t1 = time.perf_counter()
                modes = [mode] * k
                prob = self._problem(modes, terminal, True, True,
                                     key=self._key((mk,) * k, terminal, True, True))
                results[k] = (self._solve(prob, x0, modes, terminal, x_ref, u_ref, G0, None, t1,
                                          finish=False), prob)
            return results[k][0]

        def walk_down(k, best):
            # From an exact solution ``best`` at k + 1: the shortest exact horizon below it.
            # Exact horizons form an interval (reaching the next cell in j steps means reaching
            # it in j + 1 while the tube grows slowly), so gallop down (k, k - 1, k - 3, ...) to
            # the first inexact horizon, then bisect between it and the last exact one.
            hi, lo, step = k + 1, lo_known, 1        # hi exact; lo inexact (0: none found)
            while hi - step > lo:
                s2 = run(hi - step)
                if s2.status != Status.OPTIMAL:
                    lo = hi - step
                    break
                best, hi, step = s2, hi - step, 2 * step
            while hi - lo > 1:
                mid = (lo + hi) // 2
                s2 = run(mid)
                if s2.status == Status.OPTIMAL:
                    best, hi = s2, mid
                else:
                    lo = mid
            return best

        best = None
        s = run(h)
        if s.status == Status.OPTIMAL:
            best = walk_down(h - 1, s)
        elif s.status == Status.RELAXED:
            # Slack > 0 at h has two causes: the next cell is out of reach in h steps (slack falls
            # with the horizon: lengthen), or the tube, growing with the step index, has made the
            # terminal step unreachable (slack rises with the horizon: shorten).  Lengthen while
            # the slack does not rise, then shorten while it does not rise.
            prev = s
            for k in range(h + 1, N + 1):
                s2 = run(k)
                if s2.status == Status.OPTIMAL:
                    best = s2
                    break
                if not s2.ok or s2.terminal_slack > prev.terminal_slack + self.terminal_tol:
                    break
                prev = s2
            if best is None:
                prev = s
                for k in range(h - 1, 0, -1):
                    s2 = run(k)
                    if s2.status == Status.OPTIMAL:
                        best = walk_down(k - 1, s2)
                        break
                    if not s2.ok or s2.terminal_slack > prev.terminal_slack + self.terminal_tol:
                        break
                    prev = s2
            if best is None:  # no exact horizon: the relaxed one closest to the terminal set
                relaxed = [r for r, _ in results.values() if r.status == Status.RELAXED]
                best = min(relaxed, key=lambda r: (r.terminal_slack, -r.horizon))
        else:  # infeasible at h: the state must leave sooner
            for k in range(h - 1, 0, -1):
                s2 = run(k)
                if s2.ok:
                    best = walk_down(k - 1, s2) if s2.status == Status.OPTIMAL else s2
                    break
        if best is None:
            best = s
        self._finish(best, results[best.horizon][1], x0, x_ref, u_ref)
        if best.status == Status.OPTIMAL and best.horizon < N:
            best.info["shortened"] = True
        best.qp_solves = len(results)
        best.qp_iterations = sum(r.qp_iterations for r, _ in results.values())
        best.solve_time = time.perf_counter() - t_start
        return best

    @staticmethod
    def _extra_rows_inactive(prob, sol, terminal_rows: bool, tol: float = 1e-9) -> bool:
        """Whether the cell rows (and with ``terminal_rows`` the terminal rows) of a solved
        problem all hold with slack > tol at its solution (so none is active)."""
        extra = prob.is_cell | prob.is_term if terminal_rows else prob.is_cell
        if not extra.any():
            return True
        v = sol.info["v"]
        slack = sol.info["_b"][extra] - prob.G[extra] @ v
        return bool((slack > tol * (1.0 + np.abs(sol.info["_b"][extra]))).all())

    def _input_box_steps(self, modes, terminal) -> int:
        """How many leading steps of the iteration's QP over ``modes`` (no cell rows) keep a
        non-empty input box once tightened by the tube (K_i E_i, for E_0 = {0}); len(modes) where
        all do."""
        prob = self._problem(modes, terminal, False, terminal is not None)
        nu = len(modes) * self.m
        empty = np.flatnonzero(prob.lb0[:nu] > prob.ub0[:nu])
        return int(empty[0] // self.m) if empty.size else len(modes)

    # ------------------------------------------------------------ mode-sequence iteration
    def rollout_modes(self, x0, u_seq, locate: Callable, allowed: Callable | None = None,
                      fallback_mode=None, with_replaced: bool = False):
        """Roll u_seq through the piecewise model; return (modes, states), and with
        ``with_replaced`` a per-step list of whether the step's mode was replaced. None(s) if
        step 0 has no mode.

        A disallowed or unknown mode is replaced by the previous step's mode; with ``guards``, from
        the first such step on the previous mode is kept, so the next QP's guards are those of the
        last allowed cell (the later cells' guards would belong to the far side of the obstacle
        the rollout went through, and contradict them)."""
        x = np.asarray(x0, float)
        U = np.asarray(u_seq, float)
        modes, xs, replaced = [], [x], []
        prev, hold = fallback_mode, False
        batch = getattr(locate, "rollout", None)
        if batch is not None and len(U):
            # the locator's own rollout (``CellComplex.rollout``: the same steps, compiled), up
            # to the first mode it cannot give or that is not allowed; step by step from there
            states, cells = batch(x, U)
            for md in cells:
                if allowed is not None and not allowed(md):
                    break
                modes.append(md)
                replaced.append(False)
            k = len(modes)
            xs, x = list(states[:k + 1]), states[k]
            prev = modes[-1] if k else prev
            U = U[k:]
        for u in U:
            z = np.concatenate([x, u])
            md = None if hold else locate(z)
            swap = md is None or (allowed is not None and not allowed(md))
            if swap:
                hold = self.guards is not None and prev is not None
                md = prev
            if md is None:
                return (None, None, None) if with_replaced else (None, None)
            A, B, c = self._map(md)
            x = A @ x + B @ u + c
            modes.append(md)
            xs.append(x)
            replaced.append(swap)
            prev = md
        return (modes, np.array(xs), replaced) if with_replaced else (modes, np.array(xs))

    def solve_relaxed(self, x0, locate: Callable, allowed: Callable | None = None, x_ref=None,
                      u_ref=None, u_init=None, horizon: int | None = None, current_mode=None,
                      max_iter: int = 3) -> MPCSolution:
        """The best-effort QP: the mode-sequence iteration of ``solve_sequence`` without its final,
        cell-constrained solve. Each step uses its rolled-out cell's affine map; the domain, the
        input box and the guards are hard rows (tightened by this MPC's tube: a one-step margin
        W, or none with ``w_bound=0``), the cell rows are dropped and there is no terminal set.
        The iteration starts from ``u_init`` (default u_ref held) and, where that gives no
        solution whose rollout keeps its cells ("consistent"), from each corner of the input box
        held (m <= 3): a cell's map extrapolated far outside the cell can make a feasible problem
        look infeasible. The first consistent solution is returned, else the cheapest solved one.
        A solved QP has status BEST_EFFORT: its first input respects the hard rows for the model,
        but nothing is certified (the cell rows are dropped, so a step may leave its cell)."""
        t_start = time.perf_counter()
        N = self.N if horizon is None else int(horizon)
        x0 = _vec(x0, self.n, "x0")
        x_ref, u_ref = self._refs(x_ref, u_ref)
        starts = [np.tile(u_ref, (N, 1)) if u_init is None else np.array(u_init, float).reshape(-1, self.m)]
        if self.m <= 3:
            corners = np.array(np.meshgrid(*[[0, 1]] * self.m, indexing="ij")).reshape(self.m, -1).T
            starts += [np.tile(np.where(c, self.u_high, self.u_low), (N, 1)) for c in corners]
        best, solves, last = None, 0, None
        for U in starts:
            if U.shape[0] < N:
                U = np.vstack([U, np.tile(U[-1] if len(U) else u_ref, (N - U.shape[0], 1))])
            U = np.clip(U[:N], self.u_low, self.u_high)
            modes, _ = self.rollout_modes(x0, U, locate, allowed, current_mode)
            if modes is None:
                continue
            for _ in range(max_iter):
                s = last = self.solve(x0, modes, None, x_ref, u_ref, cell_constraints=False)
                solves += 1
                if not s.ok:
                    break
                new_modes, _ = self.rollout_modes(x0, s.u_bar, locate, allowed, current_mode)
                s.info["consistent"] = [mode_key(a) for a in new_modes] == [mode_key(b) for b in modes]
                if best is None or (s.info["consistent"], -s.cost) > (best.info["consistent"], -best.cost):
                    best = s
                if s.info["consistent"]:
                    break
                modes = new_modes
            if best is not None and best.info["consistent"]:
                break
        if best is None:
            sol = last if last is not None else MPCSolution(Status.INFEASIBLE, None, None, [], N,
                                                            qp_status="no mode at x0")
        else:
            sol = best
            sol.status = Status.BEST_EFFORT
        sol.qp_solves = solves
        sol.solve_time = time.perf_counter() - t_start
        return sol

    def solve_sequence(self, x0, locate: Callable, allowed: Callable | None = None,
                       terminal: Terminal | None = None, x_ref=None, u_ref=None, error_set=None,
                       u_init=None, max_iter: int = 5, horizon: int | None = None,
                       current_mode=None, shortcut: bool = True,
                       damping: float = 1.0, reference_tail: bool = False) -> MPCSolution:
        """Mode-sequence iteration (module docstring).  ``u_init``: (N, m) initial inputs (e.g. the
        previous plan shifted); default u_ref repeated.  ``current_mode`` is used when locate(z_0)
        gives no allowed mode.  ``shortcut=False``: never take the shortcut or skip a cycle
        (same result, more QPs; for checks).  ``damping`` in (0, 1]: the iteration's step toward
        each QP's inputs from its second QP on (1: undamped).  ``reference_tail``: the repair also tries a prefix
        followed by the cells of u_ref held (for a nominal re-solved from the measured state
        every step, where the tail only shows that the state can be brought to rest; a
        propagated nominal follows its plan, and a tail at rest stalled the pendulum below its
        target)."""
        if not 0.0 < damping <= 1.0:
            raise ValueError(f"damping must lie in (0, 1], got {damping!r}")
        t_start = time.perf_counter()
        N = self.N if horizon is None else int(horizon)
        x0 = _vec(x0, self.n, "x0")
        x_ref, u_ref = self._refs(x_ref, u_ref)
        U = np.tile(u_ref, (N, 1)) if u_init is None else np.array(u_init, float).reshape(-1, self.m)
        if U.shape[0] < N:
            U = np.vstack([U, np.tile(U[-1] if len(U) else u_ref, (N - U.shape[0], 1))])
        U = np.clip(U[:N], self.u_low, self.u_high)
        qp_solves, qp_it = 0, 0
        modes, _ = self.rollout_modes(x0, U, locate, allowed, current_mode)
        first_modes = modes
        if modes is None:
            return MPCSolution(Status.INFEASIBLE, None, None, [], N, qp_status="no mode at x0",
                               solve_time=time.perf_counter() - t_start)
        G0 = self._error_gens(error_set)
        # Shortcut, same result as the iteration below: solve the final QP of the initial modes
        # first.  If none of its rows that the iteration's QP lacks (the cells' rows; the
        # terminal rows when the caller gives no terminal set) is active, its solution also
        # solves the iteration's QP (KKT: those multipliers are 0; the terminal input u_N is then
        # decoupled), so when it rolls out to the same modes the iteration would stop at once
        # and solve this very QP.  Tried while it pays: after a shortcut, or after an iteration
        # whose modes agreed within two solves (the previous call's outcome; speed only).
        fast, sig0 = None, tuple(mode_key(md) for md in modes)
        if shortcut and self._try_shortcut:
            k_md = modes[N - 1]
            term = terminal if terminal is not None else terminal_from_mode(
                k_md, tighten=None if self.tighten_rows is None else self.tighten_rows(k_md))
            fast_prob = self._problem(modes, term, True, terminal is not None)
            fast = self._solve(fast_prob, x0, modes, term, x_ref, u_ref, G0, None, t_start,
                               finish=False)
            qp_solves += 1; qp_it += fast.qp_iterations
            if fast.ok and self._extra_rows_inactive(fast_prob, fast, terminal is None):
                u_fast = fast.info["v"][:N * self.m].reshape(N, self.m)
                fast_modes, _ = self.rollout_modes(x0, u_fast, locate, allowed, current_mode)
                if [mode_key(a) for a in fast_modes] == [mode_key(b) for b in modes]:
                    self._finish(fast, fast_prob, x0, x_ref, u_ref)
                    fast.mode_iterations, fast.qp_solves, fast.qp_iterations = 1, qp_solves, qp_it
                    fast.info["shortcut"] = True
                    fast.solve_time = time.perf_counter() - t_start
                    return fast
        it, same, k_it = 0, False, N        # k_it: the steps the iteration's QPs span
        U_prev = U                          # the inputs the modes were rolled out from
        # undamped, the cycle skip (module docstring): each (modes' keys, span) seen -> the
        # iteration after which it held, and each iteration's modes
        visited, history = {}, []
        keys = tuple(mode_key(md) for md in modes)
        for it in range(1, max_iter + 1):
            if damping == 1.0 and shortcut:
                # the state before this iteration is the one after iteration it - 1; where it
                # was seen after iteration j, iterations j+1.. repeat with period it - 1 - j,
                # and the last one (max_iter) ends where iteration j + (max_iter - j) mod p did
                state = (keys, k_it)
                j = visited.get(state)
                if j is not None:
                    modes = history[j + (max_iter - j) % (it - 1 - j)]
                    it = max_iter
                    break
                visited[state] = it - 1
                history.append(modes)
            s = self.solve(x0, modes[:k_it], terminal, x_ref, u_ref, error_set,
                           cell_constraints=False, terminal_soft=terminal is not None)
            qp_solves += 1; qp_it += s.qp_iterations
            if not s.ok:
                # where the tube empties the tightened input box before step N, no QP over N
                # steps exists whatever the modes: iterate over the steps before that instead
                k = self._input_box_steps(modes, terminal) if k_it == N else 0
                if not 0 < k < k_it:
                    break
                k_it = k
                continue
            U_it = s.u_bar if k_it == N else \
                np.vstack([s.u_bar, np.tile(s.u_bar[-1], (N - k_it, 1))])   # last input held
            if it >= 2 and damping != 1.0:     # damped from the second QP on (module docstring)
                U_it = U_prev + damping * (U_it - U_prev)
            U_prev = U_it
            new_modes, _ = self.rollout_modes(x0, U_it, locate, allowed, current_mode)
            new_keys = tuple(mode_key(md) for md in new_modes)
            same = new_keys == keys
            modes, keys = new_modes, new_keys
            if same:
                break
        self._try_shortcut = bool(same and it <= 2)
        # Final solves, every step in its mode's tightened polytope, over the full horizon: the
        # iterated modes first, then (where they admit no plan at any horizon) the modes of the
        # initial inputs and of u_ref held, which start from cells the state is known to reach.
        def candidates():               # the rollout of u_ref held only where it is needed
            yield modes
            yield first_modes
            held, _ = self.rollout_modes(x0, np.tile(u_ref, (N, 1)), locate, allowed, current_mode)
            if held is not None:
                yield held

        solved: dict = {}

        def final_qp(cand, k):
            # Soundness: the last predicted state x_bar_k must also lie in an allowed cell. With
            # no terminal set of the caller's, it must admit some u with (x_bar_k, u) in the mode
            # the rollout gave step k (the last step's mode for k = N), tightened like a stage.
            nonlocal fast, qp_solves, qp_it
            md = cand[min(k, len(cand) - 1)]
            key = (tuple(mode_key(m) for m in cand[:k]), mode_key(md))
            if key in solved:
                return solved[key]
            term = terminal if terminal is not None else terminal_from_mode(
                md, tighten=None if self.tighten_rows is None else self.tighten_rows(md))
            if fast is not None and k == N and key[0] == sig0:
                sol, fast = fast, None                      # the shortcut's QP: solved
                self._finish(sol, fast_prob, x0, x_ref, u_ref)
            else:
                qp_solves += 1
                sol = self.solve(x0, cand[:k], term, x_ref, u_ref, error_set,
                                 cell_constraints=True, terminal_soft=terminal is not None)
                qp_it += sol.qp_iterations
            solved[key] = sol
            return sol

        final = None
        for cand in candidates():
            final = final_qp(cand, N)
            if final.ok or N == 1:
                break
            # Infeasible over the full horizon: the candidate's longest feasible prefix k (a
            # feasible prefix's own prefixes are feasible, so bisect), then the full horizon again
            # with the steps after k held in the prefix's last cell (the rollout's cell changes
            # there are what the tightened QP could not meet in time); else the k-step plan
            # ("short_horizon").  The candidates come in order of preference: a repaired plan of
            # the iterated modes wins over the initial modes' full plan, which may keep the
            # nominal in a cell the cost wants to leave (measured on the pendulum: the hold
            # drifted out of its target); a shortened one does not.
            lo = _longest_true(lambda k: final_qp(cand, k).ok, N, self._prefix_hint)
            self._prefix_hint = lo or None
            if lo == 0:
                continue
            short = final_qp(cand, lo)                      # solved in the search
            final = final_qp(list(cand[:lo]) + [cand[lo - 1]] * (N - lo), N)
            if final.ok:
                final.info["held_tail"] = N - lo
                break
            # else the prefix (or a shorter one), then the cells of u_ref held from where it
            # ends: a cell is one of (x, u), so the prefix's last cell held keeps the inputs of
            # its motion, where the reference input may bring the nominal to rest (a car stops)
            for j in dict.fromkeys((lo, max(lo // 2, 1), 1)) if reference_tail else ():
                tail, _ = self.rollout_modes(short.x_bar[j], np.tile(u_ref, (N - j, 1)), locate,
                                             allowed, cand[j - 1])
                if tail is not None:
                    final = final_qp(list(cand[:j]) + list(tail), N)
                    if final.ok:
                        final.info["reference_tail"] = N - j
                        break
            if final.ok:
                break
            # a shortened plan of the iterated modes gives way to the initial modes' full plan
            # where that is solved as posed (one QP; on the pendulum's hold most such steps)
            if cand is modes and first_modes is not modes:
                alt = final_qp(first_modes, N)
                if alt.status == Status.OPTIMAL:
                    final = alt
                    final.info["initial_modes"] = True
                    break
            final = short
            if final.status == Status.OPTIMAL:
                final.status = Status.SHORT_HORIZON
            else:
                final.info["short"] = True
            break
        final.mode_iterations = it
        final.qp_solves, final.qp_iterations = qp_solves, qp_it
        final.solve_time = time.perf_counter() - t_start
        return final
