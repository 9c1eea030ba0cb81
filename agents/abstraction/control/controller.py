"""Hybrid transition controller: tube-MPC nominal + minimax error feedback (eqs. 31, 52).

    u = u_bar - K_e (x - x_bar)        (sign convention of ``minimax``: u~ = -K_e x~, eq. 45)

Scheme (tube-MPC with a propagated nominal):
* The nominal state x_bar is propagated by the nominal model: after each step x_bar <- the plan's
  x_bar_1, and the error set E (zonotope, starts at {0}) <- (A - B K) E + W (order-reduced outer
  approximation), or stays the fixed tube Z.  Each step re-solves the QP from (x_bar, E); for a
  one-cell transition (``mode``) without re-initialisation that problem is the previous one shifted,
  so the shortest-horizon search skips the horizons below the previous exact one - 1
  (``TubeMPC.solve_transition(min_exact=...)``, needs the MPC's own gain): one QP per step.
* The nominal is re-initialised at the measured state (x_bar = x, E = {0}) when the error leaves the
  tube's interval hull (|x - x_bar| > half-width + tol: the model error exceeded W), when the QP
  from the propagated nominal fails, or is not solved as posed (a shortened horizon, relaxed)
  while the one from the measured state is, or every step with ``reinit="always"``
  (Chisci-style).  With ``reinit="cheaper"`` the plan from the measured state is also solved
  where the propagated nominal's is solved as posed, and taken where its cost J (33) is lower
  (both are certified from their own start, x in x_bar + E: the choice of the initial nominal
  among two, as the tube-MPC of Mayne et al. 2005 optimises it); K_e acts where the propagated
  nominal goes on.
* Fallback when the QP fails after re-initialisation: the previous plan shifted by one step
  (status FALLBACK_SHIFTED); when it is used up, the best-effort mode (``best_effort``: MPCs of the
  same weights, tried in turn, e.g. with the one-step margin W on the domain and the guards, then
  without): a QP over the rolled-out cells with the domain, the input box and the obstacle guards
  hard and the cell rows dropped (``TubeMPC.solve_relaxed``; over the full horizon, then one
  step; the first solution whose rollout keeps its cells and, with ``predict``, whose one-step
  prediction by the model keeps the margin W from the domain walls and the ``obstacles``; where
  none does, the input of those and of a grid of the input box that keeps the most), status
  BEST_EFFORT; if none has a solution, a stabilising gain toward the
  reference, u = u_ref - K (x - x_ref) with the gain of the cell holding (x, u_ref), clipped to the
  input box (FALLBACK_GAIN). Without ``best_effort`` (or where no cell holds the state), u_ref or
  the last action is held (FALLBACK_HOLD). None of these steps is certified; the nominal is
  re-initialised at the next step.  Never raises.
* Saturation: u is clipped to [u_low, u_high]; ``saturations`` counts the steps where it happened.
* Certified steps (``StepInfo.certified``): the QP was solved as posed (OPTIMAL); with a sound
  plan (``sound_plan``: the MPC's network-deviation bound, ``TubeMPC(deviation=...)``, or every
  cell row tightened with the stage-wise tube) also a step of the shifted previous plan
  (FALLBACK_SHIFTED) of an OPTIMAL solution while x lies in its tube: that plan's stage-wise tube
  holds along all its steps under u = u_bar_k - K_e (x - x_bar_k) (``model.deviation``; the
  classical tube-MPC argument where every row is tightened), so K_e acts there and the plan stays
  a certified fallback; such a step is also taken instead of a new solution that is not solved
  as posed (shortened, relaxed). Without a sound plan the last plan solved as posed goes on
  (uncertified, FALLBACK_SHIFTED) instead of a new one not solved as posed where more of it is
  left than the new one spans and x lies in its tube: a shortened plan certifies its few steps,
  not that the state can be stopped after them (parking under ``auto`` accelerated toward a car
  on a 1-step plan, and the next step could not brake in time).

Goals (``set_transition``): ``mode`` + ``terminal`` (paper's one-cell transition, shortest horizon
scheme), ``modes`` (an explicit sequence, truncated/extended with its last mode to the horizon),
or ``locate`` (+ ``allowed``): the mode-sequence iteration of ``TubeMPC.solve_sequence``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .status import Status
from .tube import Terminal, affine_map, mode_key, reduce_zonotope
from .tube_mpc import MPCSolution, TubeMPC

__all__ = ["HybridController", "StepInfo", "feedback_input"]


def feedback_input(u_bar, K, x, x_bar, u_low, u_high, tol: float = 1e-12):
    """The hybrid law (31, 52), u = u_bar - K (x - x_bar) (u_bar alone without a gain K), clipped
    to the input box [u_low, u_high]; returns (u, whether a component was clipped by > tol)."""
    u = u_bar - K @ (x - x_bar) if K is not None else np.array(u_bar, float)
    u_sat = np.minimum(np.maximum(u, u_low), u_high)
    return u_sat, bool((np.abs(u_sat - u) > tol).any())


@dataclass
class StepInfo:
    status: Status                  # the solution's status or FALLBACK_SHIFTED / FALLBACK_HOLD
    mode: object                    # key of the mode of step 0
    x_bar: np.ndarray               # nominal state used at this step
    u_bar: np.ndarray
    tube_halfwidth: np.ndarray      # interval hull of the error set at this step
    saturated: bool
    reinitialised: bool
    solve_time: float
    horizon: int = 0
    terminal_reached: bool = False
    qp_iterations: int = 0
    solution: MPCSolution | None = field(default=None, repr=False)
    certified: bool = False         # the step's input is covered by a certified tube (below)


class HybridController:
    """u = u_bar - K_e (x - x_bar) around the tube-MPC nominal; see module docstring.

    mpc: a TubeMPC.  gain: K_e (m x n) or callable mode -> K_e; default the MPC's own gain (the
    tube is computed with it, so they should agree).  u_low/u_high: saturation box (default the
    MPC's).  reinit: "tube_exit" | "always" | "cheaper" (module docstring).  max_generators:
    order of the tracked error zonotope.
    best_effort: TubeMPCs (the same weights and boxes; a one-step tube or none) for the best-effort
    mode, tried in turn, or None (module docstring). predict: the model x+ = f(x, u) (the
    network), with which the best-effort input is checked one step ahead against the domain.
    sound_plan: whether an OPTIMAL plan's stage-wise tube holds along all its steps (default:
    with the MPC's network-deviation bound; the caller also sets it where every cell row is
    tightened), so that its later steps are certified while x is in their tube.
    mode_iterations: the most QPs of the mode-sequence iteration per step
    (``TubeMPC.solve_sequence(max_iter=...)``; its repair's ``reference_tail`` with
    ``reinit="always"``); iteration_damping: its damping
    (``solve_sequence(damping=...)``, 1: undamped). obstacles: state polytopes (H, h), H y <= h, that
    the best-effort mode keeps its one-step prediction out of (with ``predict``), as it keeps it
    inside the domain.
    """

    def __init__(self, mpc: TubeMPC, gain=None, u_low=None, u_high=None, *, reinit="tube_exit",
                 max_generators: int | None = None, tube_tol: float = 1e-9,
                 best_effort: TubeMPC | list | None = None, predict: Callable | None = None,
                 sound_plan: bool | None = None, mode_iterations: int = 5,
                 iteration_damping: float = 1.0, obstacles=()):
        if int(mode_iterations) != mode_iterations or mode_iterations < 1:
            raise ValueError(f"mode_iterations must be a positive integer, got {mode_iterations!r}")
        if not 0.0 < iteration_damping <= 1.0:
            raise ValueError(f"iteration_damping must lie in (0, 1], got {iteration_damping!r}")
        self.mode_iterations = int(mode_iterations)
        self.iteration_damping = float(iteration_damping)
        self.obstacles = [(np.atleast_2d(np.asarray(H, float)), np.asarray(h, float).ravel())
                          for H, h in obstacles]
        for H, h in self.obstacles:
            if H.shape != (h.size, mpc.n) or not (np.isfinite(H).all() and np.isfinite(h).all()):
                raise ValueError(f"an obstacle must be finite (H, h) with H of shape (k, {mpc.n}) "
                                 f"and h of k entries, got {H.shape} and {h.shape}")
        if reinit not in ("tube_exit", "always", "cheaper"):
            raise ValueError(f"reinit must be 'tube_exit', 'always' or 'cheaper', got {reinit!r}")
        if (mpc.deviation is not None or mpc.tube == "one_step") and reinit != "always":
            tube = "one-step tube" if mpc.deviation is None else \
                "tube with the network-deviation bound"
            raise ValueError(f"a {tube} starts from E_0 = {{0}}: it needs reinit='always', got "
                             f"{reinit!r}")
        self.mpc = mpc
        n, m = mpc.n, mpc.m
        # the shift argument of ``TubeMPC.solve_transition(min_exact=...)`` needs the error set
        # propagated with the gain the MPC tightens with
        self._own_gain = gain is None
        if gain is None:
            self._gain = mpc.gain
        elif callable(gain):
            self._gain = lambda md: np.asarray(gain(md), float)
        else:
            K = np.asarray(gain, float)
            if K.shape != (m, n) or not np.all(np.isfinite(K)):
                raise ValueError(f"gain must be a finite {m}x{n} matrix, got shape {K.shape}")
            self._gain = lambda md: K
        self.u_low = mpc.u_low if u_low is None else np.asarray(u_low, float)
        self.u_high = mpc.u_high if u_high is None else np.asarray(u_high, float)
        self.reinit = reinit
        self.max_generators = max_generators or 8 * n
        self.tube_tol = tube_tol
        self.best_effort = [best_effort] if isinstance(best_effort, TubeMPC) else best_effort
        self.predict = predict
        # whether a plan solved as posed keeps its stage-wise tube along all its steps: with the
        # network-deviation bound, or with every cell row tightened (the caller says which)
        self.sound_plan = mpc.deviation is not None if sound_plan is None else bool(sound_plan)
        self._goal: dict = {}
        self._AK: dict = {}                   # mode key -> A - B K_e
        self._W = np.diag(mpc.eps)            # generators of W
        self.reset()

    # ------------------------------------------------------------ goal / state
    def set_transition(self, *, mode=None, terminal: Terminal | None = None, modes=None,
                       locate: Callable | None = None, allowed: Callable | None = None,
                       x_ref=None, u_ref=None):
        """Set the current goal (one of ``mode``, ``modes``, ``locate``); keeps the nominal."""
        if sum(v is not None for v in (mode, modes, locate)) != 1:
            raise ValueError("give exactly one of mode, modes, locate")
        x_ref, u_ref = self.mpc._refs(x_ref, u_ref)
        self._goal = dict(mode=mode, terminal=terminal, modes=None if modes is None else list(modes),
                          locate=locate, allowed=allowed, x_ref=x_ref, u_ref=u_ref)
        self._hint = None
        self._min_exact = None

    def reset(self, x=None):
        self.x_bar = None if x is None else np.asarray(x, float).copy()
        self.E = np.zeros((self.mpc.n, 0))
        self.plan: MPCSolution | None = None
        self._plan_step = 0
        self._hint = None
        self._min_exact = None
        self.last_u = None
        self.saturations = 0
        self.steps = 0
        self.fallbacks = 0
        self.reinits = 0

    def contains(self, x, tol: float = 1e-9) -> bool | None:
        """Whether the measured x lies in the current tube cross-section x_bar + E (None before
        the first step): the tube-containment check, made before ``step`` may re-initialise."""
        if self.x_bar is None:
            return None
        return bool(np.all(np.abs(np.asarray(x, float) - self.x_bar) <= self._error_box() + tol))

    # ------------------------------------------------------------ internals
    def _error_box(self):
        if self._fixed_Z is not None:
            return np.abs(self._fixed_Z).sum(1)
        return np.abs(self.E) @ np.ones(self.E.shape[1])   # (faster than .sum(1) for small E)

    @property
    def _fixed_Z(self):
        if self.mpc.tube in ("stagewise", "one_step") or self.plan is None:
            return None
        md = self.plan.modes[0] if self.plan.modes else None
        Z = self.mpc.fixed_tube(md) if md is not None and self.mpc._K is not None else None
        return None if Z is None else Z[0]

    def _solve(self, x_bar, shifted=False):
        """Solve for the goal from the nominal ``x_bar``; ``shifted``: the nominal and error set
        are the previous solution's step 1 (no re-initialisation, no fallback in between)."""
        g = self._goal
        if not g:
            raise ValueError("call set_transition(...) before step()")
        N = self.mpc.N
        if g["mode"] is not None:
            sol = self.mpc.solve_transition(x_bar, g["mode"], g["terminal"], g["x_ref"], g["u_ref"],
                                            self.E, horizon_hint=self._hint,
                                            min_exact=self._min_exact if shifted else None)
        elif g["modes"] is not None:
            ms = g["modes"][:N] + [g["modes"][-1]] * max(0, N - len(g["modes"]))
            sol = self.mpc.solve(x_bar, ms, g["terminal"], g["x_ref"], g["u_ref"], self.E,
                                 terminal_soft=g["terminal"] is not None)
        else:
            u_init = None
            if self.plan is not None and self.plan.u_bar is not None:
                u_init = self.plan.u_bar[self._plan_step + 1:]
                if len(u_init) == 0:
                    u_init = None
            cur = self.plan.modes[min(self._plan_step + 1, len(self.plan.modes) - 1)] \
                if self.plan is not None and self.plan.modes else None
            sol = self.mpc.solve_sequence(x_bar, g["locate"], g["allowed"], g["terminal"],
                                          g["x_ref"], g["u_ref"], self.E, u_init=u_init,
                                          current_mode=cur, max_iter=self.mode_iterations,
                                          damping=self.iteration_damping,
                                          reference_tail=self.reinit == "always")
        return sol

    def _shift_preferred(self, x, new: MPCSolution) -> bool:
        """Whether the last plan goes on instead of ``new`` (solved, not as posed: shortened or
        relaxed): the last plan was solved as posed, has a next step, and x lies in its tube
        there; and either the plan is sound (``sound_plan``: that next step is certified, module
        docstring) or more of it is left than ``new`` spans (not certified either way, but its
        continuation is the longer one the model allows: a shortened plan certifies its few
        steps, not that the state can be stopped after them)."""
        p, k = self.plan, self._plan_step + 1
        return bool(p is not None and p.status == Status.OPTIMAL
                    and p.u_bar is not None and k < len(p.u_bar) and p.tube_halfwidth is not None
                    and np.all(np.abs(x - p.x_bar[k]) <= p.tube_halfwidth[k] + self.tube_tol)
                    and (self.sound_plan or len(p.u_bar) - k > new.horizon))

    def _without_solution(self, x):
        """(status, u_bar, mode) when neither a solution nor a shifted plan exists: the
        best-effort QP, the stabilising gain, or the hold (module docstring). ``u_bar`` is applied
        as it is (the nominal is reset to x, so the feedback term is zero; ``mode`` is None for
        the gain and the hold)."""
        g = self._goal
        if self.best_effort and g.get("locate") is not None:
            sols = []
            for mpc in self.best_effort:
                for N in dict.fromkeys((mpc.N, 1)):
                    sol = mpc.solve_relaxed(x, g["locate"], g["allowed"], g["x_ref"], g["u_ref"],
                                            horizon=N)
                    if sol.status != Status.BEST_EFFORT:
                        continue
                    if sol.info.get("consistent") and (
                            self.predict is None or self._safety_margin(x, sol.u_bar[0]) >= 1.0):
                        return Status.BEST_EFFORT, sol.u_bar[0], sol.modes[0]   # _safest's 1st
                    sols.append(sol)
            if sols:
                return (Status.BEST_EFFORT, *self._safest(x, sols))
            md = g["locate"](np.concatenate([x, g["u_ref"]]))
            if md is not None:
                u = g["u_ref"] - self._gain(md) @ (x - g["x_ref"])
                return Status.FALLBACK_GAIN, np.clip(u, self.u_low, self.u_high), None
        u_bar = g["u_ref"] if self.last_u is None else self.last_u
        return Status.FALLBACK_HOLD, np.clip(u_bar, self.u_low, self.u_high), None

    def _safest(self, x, sols):
        """(u_bar, mode) of the best-effort solutions ``sols`` (in order of preference): the first
        consistent one (its rollout keeps its cells), else the first; with ``predict`` (the model
        itself, x+ = NN(x, u)), the first whose one-step prediction keeps the margin W from the
        domain walls and the obstacles, else, among those inputs and a grid of the input box (3
        levels per input, m <= 3), the input whose prediction keeps the most margin, in units of
        W (``_safety_margin``)."""
        ordered = [s for s in sols if s.info.get("consistent")] + \
            [s for s in sols if not s.info.get("consistent")]
        if self.predict is None:
            return ordered[0].u_bar[0], ordered[0].modes[0]
        margins = [self._safety_margin(x, s.u_bar[0]) for s in ordered]
        for s, mgn in zip(ordered, margins):
            if mgn >= 1.0:
                return s.u_bar[0], s.modes[0]
        m = self.u_low.size
        grid = np.array(np.meshgrid(*[np.linspace(lo, hi, 3) for lo, hi in
                                      zip(self.u_low, self.u_high)], indexing="ij")).reshape(m, -1).T \
            if m <= 3 else np.zeros((0, m))
        grid_margins = [self._safety_margin(x, u) for u in grid]
        k = int(np.argmax(margins + grid_margins))
        if k < len(ordered):
            return ordered[k].u_bar[0], ordered[k].modes[0]
        return grid[k - len(ordered)], None

    def _safety_margin(self, x, u) -> float:
        """How far NN(x, u) lies from the unsafe set, in units of W: the least of its distance
        inside each finite domain wall divided by eps_j, and for each obstacle H y <= h of the
        largest (H_j y - h_j) / h_W(H_j) over its faces (how far beyond a face it lies outside the
        obstacle; h_W(H_j) = |H_j| eps, the support of W); raw distances where eps is 0. Below 1
        the disturbance could carry the next state across a wall or into an obstacle."""
        xn = np.asarray(self.predict(x, u), float)
        eps = self.mpc.eps
        scale = np.where(eps > 0, eps, 1.0)
        d = np.concatenate([(self.mpc.x_high - xn) / scale, (xn - self.mpc.x_low) / scale])
        d = d[np.isfinite(d)]
        margin = float(d.min()) if d.size else np.inf
        for H, h in self.obstacles:
            support = np.abs(H) @ eps
            margin = min(margin, float(np.max((H @ xn - h) / np.where(support > 0, support, 1.0))))
        return margin

    # ------------------------------------------------------------ step
    def step(self, x):
        """One control step at measured state x -> (u, StepInfo).  Never raises on solver failure."""
        t0 = time.perf_counter()
        x = np.asarray(x, float).ravel()
        if x.size != self.mpc.n or not np.isfinite(x).all():
            raise ValueError(f"state must be a finite vector of length {self.mpc.n}, got {x}")
        reinit = False
        E_saved, x_bar_saved = self.E, self.x_bar
        if self.x_bar is None or self.reinit == "always":
            reinit = True
        elif (np.abs(x - self.x_bar) > self._error_box() + self.tube_tol).any():
            reinit = True
        if reinit:
            self.x_bar, self.E = x.copy(), np.zeros((self.mpc.n, 0))
        sol = self._solve(self.x_bar, shifted=not reinit)
        # the plan from the measured state with E_0 = {0} (certified from its own start too),
        # against the propagated nominal's: where that failed or was not solved as posed (a
        # shortened horizon, relaxed), taken if solved as posed (or if the propagated one failed);
        # with reinit="cheaper", where that was solved as posed, taken if its cost is lower
        challenge = not reinit and (sol.status != Status.OPTIMAL or self.reinit == "cheaper")
        if challenge:
            x_bar_prop, E_prop = self.x_bar, self.E
            self.x_bar, self.E = x.copy(), np.zeros((self.mpc.n, 0))
            fresh = self._solve(self.x_bar)
            if sol.status != Status.OPTIMAL:
                better = fresh.status == Status.OPTIMAL or not sol.ok
            else:
                better = fresh.status == Status.OPTIMAL and fresh.cost < sol.cost
            if better:
                sol, reinit = fresh, True
            else:
                self.x_bar, self.E = x_bar_prop, E_prop
        if reinit:
            self.reinits += 1
        qp_it = sol.qp_iterations
        certified = False
        # a new plan not solved as posed gives way to the next step of a plan that was
        declined = sol.ok and sol.status != Status.OPTIMAL and self._shift_preferred(x, sol)
        if sol.ok and not declined:
            status = sol.status
            certified = status == Status.OPTIMAL
            self.plan, self._plan_step = sol, 0
            u_bar, x_next, md = sol.u_bar[0], sol.x_bar[1], sol.modes[0]
            box = sol.tube_halfwidth[0]
            self._hint = max(sol.horizon - 1, 1)
            # solve_transition found sol.horizon the shortest exact horizon: next step's shifted
            # problem misses the terminal constraint below sol.horizon - 1
            self._min_exact = sol.horizon - 1 if (
                self._own_gain and self._goal["mode"] is not None and sol.status == Status.OPTIMAL) \
                else None
        else:
            self.fallbacks += 1
            self._min_exact = None
            p, k = self.plan, self._plan_step + 1
            if p is not None and p.u_bar is not None and k < len(p.u_bar):
                status = Status.FALLBACK_SHIFTED
                self._plan_step = k
                u_bar, x_next, md = p.u_bar[k], p.x_bar[k + 1], p.modes[k]
                # the shifted plan's nominal is where the nominal would be: keep tracking it
                box = p.tube_halfwidth[k] if p.tube_halfwidth is not None else self._error_box()
                # back to the nominal (and error set) the plan was made for
                self.x_bar, self.E = p.x_bar[k].copy(), E_saved
                if x_bar_saved is None or not np.allclose(x_bar_saved, p.x_bar[k]):
                    self.E = np.zeros((self.mpc.n, 0))
                # with the deviation bound the plan's stage-wise tube holds along the whole plan
                # (model.deviation): u = u_bar_k - K (x - x_bar_k) keeps x in x_bar_k + E_k
                certified = self.sound_plan and p.status == Status.OPTIMAL and \
                    bool(np.all(np.abs(x - p.x_bar[k]) <= box + self.tube_tol))
            else:
                status, u_bar, md = self._without_solution(x)
                x_next, box = None, self._error_box()
                self.plan = None
        # the gain acts where the state is off the nominal (not on a nominal just re-solved at x)
        K = self._gain(md) if md is not None and np.any(x != self.x_bar) else None
        u_sat, saturated = feedback_input(u_bar, K, x, self.x_bar, self.u_low, self.u_high)
        self.saturations += saturated
        info = StepInfo(status, None if md is None else mode_key(md), self.x_bar.copy(),
                        np.array(u_bar, float), np.array(box, float), saturated, reinit,
                        time.perf_counter() - t0, sol.horizon if sol.ok and not declined else 0,
                        bool(sol.ok and not declined and sol.terminal_reached and sol.horizon <= 1),
                        qp_it, sol, certified)
        # propagate the nominal and its error set
        if x_next is None:
            self.x_bar = None
        else:
            key = mode_key(md)
            plan, k = self.plan, self._plan_step
            if self.mpc.deviation is not None and plan is not None:
                # the plan's next cross-section (W and the deviation bound, interval hull)
                self.E = np.diag(plan.tube_halfwidth[k + 1])
            elif not self.E.shape[1]:          # E_0 = {0}: E_1 = W
                self.E = self._W.copy()
            else:
                AK = self._AK.get(key)
                if AK is None:   # closed loop of the mode (its map and gain are fixed, as the
                    A, B, _ = affine_map(md)   # MPC's QP cache assumes)
                    AK = self._AK[key] = A - B @ self._gain(md)
                self.E = reduce_zonotope(np.hstack([AK @ self.E, self._W]), self.max_generators)
            self.x_bar = np.array(x_next, float)
        self.last_u = u_sat
        self.steps += 1
        return u_sat, info
