"""A long nominal trajectory through the cells, and the hybrid controller that tracks it.

For tasks whose cell path is not a motion the inputs can make directly -- a torque-limited
swing-up must pump energy over several swings, so from the hanging cell the upright cell is
reached only by first going the other way -- the receding-horizon tube-MPC (horizon ~20 steps)
sees no progress and pushes against gravity.  ``tracking="trajectory"`` instead optimises one
nominal motion over a long horizon N_T (hundreds of steps) on the piecewise-affine model of the
network, and tracks it with the per-cell minimax error gain:

    u_t = u_bar_t - K_{sigma_t} (x_t - x_bar_t)                       (eq. 31, time-indexed nominal)

**Optimisation** (``optimise_trajectory``): the cost is (33) over N_T steps,
J(U) = sum_{i=1}^{N_T - 1} ||x_i - x_r||_Q^2 + ||x_{N_T} - x_r||_P^2 + sum_i ||u_i - u_r||_R^2, with
x_{i+1} = A_{sigma_i} x_i + B_{sigma_i} u_i + c_{sigma_i} the network's exact affine map of the
cell holding (x_i, u_i) (eq. 14), plus an exact penalty on predicted states outside the domain
and on steps in barrier cells.  It is a sequential QP on the mode sequence with a backtracking
line search: from the current inputs U, roll out the modes; solve the tube-MPC QP with those
modes' maps (domain and input box, no cell rows: ``TubeMPC.solve(cell_constraints=False)``) for
U_qp; accept U + a (U_qp - U) for the largest a in 1, 1/2, ..., 2^-6 whose rollout lowers J.
J falls at every accepted step, so the iteration cannot cycle (the undamped iteration of
``TubeMPC.solve_sequence`` oscillates over long horizons).  It stops when the rolled-out modes
no longer change, when no step lowers J, or after ``max_iter`` QPs.  A final QP constrains
every step to its mode's cell (tightened as the agent's ``tighten`` says) and the tube, as
``solve_sequence``'s final solve does; if the tightening makes it infeasible, the accepted
inputs and their rollout are kept (status "uncertified": consistent with the model, but pairs
near a cell face are not kept a tube-width inside) -- unless that rollout passes a barrier cell or
leaves the domain (status "infeasible": never returned as a trajectory).

**Starts** (``sampled_starts``, ``optimise_multistart``): the sequential QP is local; where the
motion from u_ref held leads to the wrong local optimum (a car that must swing wide to turn into
a parking spot stops in front of it), random piecewise-constant input sequences are rolled out,
the best few by rollout cost are optimised too, and the best result is kept (certified first,
then by rollout cost); the samples are scored together through the network's affine pieces
without building their cells (``rollout_costs``, ``cells.batch``).  With the agent's obstacle
``guards`` (``TubeMPC.guards``) the QPs keep the nominal off the obstacles next to its rollout; a
rollout through a barrier then keeps the last allowed mode, as ``TubeMPC.rollout_modes`` does.

**Tracking** (``TrajectoryTracker``): the nominal is propagated along the trajectory; when the
measured state leaves the tube cross-section of its step (the model error exceeded W), the rest
of the trajectory is re-optimised from the measured state (shrinking horizon, warm-started with
the remaining inputs; the sampled starts too if that gives no certified trajectory:
``reoptimise``; ``start`` with a warm start does the same, e.g. an episode that starts elsewhere
than the offline trajectory, warm-started with its inputs).  With
``tube="one_step"`` (its margin holds for one step only) it is re-solved at every step, as
the receding-horizon controller re-solves: while the measured state is in the tube, first by one
QP over the cells of the warm start's rollout (the tube-MPC on those cells, every step in its
cell: a certified re-solve costs one QP instead of the line search's QPs and rollouts), then
with the warm start's first inputs repaired where its own cells admit none
(``repair_first_inputs``), the sequential QP only where neither is certified.  With fewer than ``min_horizon`` steps left it is no
longer re-optimised; when it is used up, ``step`` returns None and the agent's receding-horizon
controller takes over (catch and hold the target) -- or, with the agent's
``trajectory_restart``, a new trajectory is started before that while outside the target.
A tracked step is certified by the sound tube where there is one, else one step ahead at run time:
the model's prediction at the applied input, widened by W, inside the tube's next cross-section
(``TrajectoryTracker``).
"""
from __future__ import annotations

import time

import numpy as np

from .controller import StepInfo, feedback_input
from .status import Status
from .tube import Terminal, mode_key
from .tube_mpc import MPCSolution, TubeMPC

__all__ = ["rollout_objective", "rollout_cost", "rollout_costs", "optimise_trajectory",
           "repair_first_inputs", "sampled_starts", "optimise_multistart", "TrajectoryTracker"]


def rollout_objective(mpc: TubeMPC, X, U, replaced, x_ref, u_ref, terminal=None):
    """(J, violation), each (S,), of S rollouts at once: X (S, N + 1, n) the states from x0, U
    (S, N, m) the inputs, replaced (S, N) whether a step's mode was replaced (a disallowed cell).

    J is the cost (33), sum_{i<N-1} ||x_{i+1} - x_r||_Q^2 + ||x_N - x_r||_P^2 + sum_i ||u_i - u_r||_R^2,
    plus ``mpc.soft_weight`` times the penalty: the violation (the total distance of the predicted
    states outside the domain box and the number of replaced steps) and, for a state terminal set
    H x_N <= h, the QP's exact penalty s + s^2 of its largest violation s."""
    D, DU = X[:, 1:] - x_ref, U - u_ref
    J = np.einsum("sni,ij,snj->s", D[:, :-1], mpc.Q, D[:, :-1]) \
        + np.einsum("si,ij,sj->s", D[:, -1], mpc.P, D[:, -1]) \
        + np.einsum("sni,ij,snj->s", DU, mpc.R, DU)
    violation = np.sum(replaced, axis=1) + (np.maximum(X[:, 1:] - mpc.x_high, 0).sum((1, 2))
                                             + np.maximum(mpc.x_low - X[:, 1:], 0).sum((1, 2)))
    penalty = violation
    if terminal is not None and not terminal.joint:
        slack = np.maximum(0.0, np.max(X[:, -1] @ terminal.H.T - terminal.h, axis=1))
        penalty = violation + slack + slack ** 2
    return J + mpc.soft_weight * penalty, violation


def rollout_cost(mpc: TubeMPC, x0, U, locate, allowed, x_ref, u_ref, terminal=None):
    """(J, modes, states, violation) of the inputs U rolled through the piecewise model from x0
    (``rollout_objective``); states is (len(U) + 1, n); violation > 0 when a step is in a
    disallowed cell or a predicted state outside the domain."""
    # a disallowed step keeps the previous mode (TubeMPC.rollout_modes), so the final QP keeps it
    # in an allowed cell (or fails); the step is penalised
    modes, states, replaced = mpc.rollout_modes(x0, U, locate, allowed, with_replaced=True)
    if modes is None:
        return np.inf, None, None, np.inf
    J, violation = rollout_objective(mpc, states[None], np.asarray(U, float)[None],
                                     np.asarray(replaced)[None], x_ref, u_ref, terminal)
    return float(J[0]), modes, states, float(violation[0])


def optimise_trajectory(mpc: TubeMPC, x0, locate, allowed=None, x_ref=None, u_ref=None,
                        terminal: Terminal | None = None, u_init=None, horizon: int | None = None,
                        max_iter: int = 30, max_halvings: int = 6,
                        keep_uncertified: bool = True) -> MPCSolution:
    """The nominal trajectory of the module docstring: an MPCSolution over ``horizon`` steps
    (default ``mpc.N``), with ``info["iterations"]``, ``info["rollout_cost"]`` (J of the last
    accepted inputs), ``info["rollout_costs"]`` (J of the start and of every accepted step) and
    ``info["line_search"]`` (the step sizes taken).  ``u_init`` (k x m, k <= horizon) warm-starts it
    (padded with its last input); default u_ref held.  ``max_iter=0``: no line search, the
    final QP alone (the tube-MPC over the cells of u_init's rollout).  ``keep_uncertified=False``:
    where the final QP fails, it is returned as it is (not ok), without the QP that keeps the
    accepted inputs as an uncertified trajectory -- for callers that take a certified one only."""
    t_start = time.perf_counter()
    N = mpc.N if horizon is None else int(horizon)
    x0 = np.asarray(x0, float)
    x_ref, u_ref = mpc._refs(x_ref, u_ref)
    U = _initial_inputs(mpc, u_init, N, u_ref)
    J, modes, X, bad = rollout_cost(mpc, x0, U, locate, allowed, x_ref, u_ref, terminal)
    if modes is None:
        return MPCSolution(Status.INFEASIBLE, None, None, [], N, qp_status="no allowed mode at x0",
                           solve_time=time.perf_counter() - t_start)
    steps, costs, qp_solves, qp_it = [], [J], 0, 0
    for _ in range(max_iter):
        s = mpc.solve(x0, modes, terminal, x_ref, u_ref, cell_constraints=False,
                      terminal_soft=terminal is not None)
        qp_solves += 1
        qp_it += s.qp_iterations
        if not s.ok:
            break
        a, accepted = 1.0, False
        for _ in range(max_halvings + 1):
            U_new = U + a * (s.u_bar - U)
            J_new, modes_new, X_new, bad_new = rollout_cost(mpc, x0, U_new, locate, allowed,
                                                            x_ref, u_ref, terminal)
            if J_new < J:
                accepted = True
                break
            a /= 2
        if not accepted:
            break
        steps.append(a)
        costs.append(J_new)
        same = a == 1.0 and [mode_key(p) for p in modes_new] == [mode_key(p) for p in modes]
        U, J, modes, X, bad = U_new, J_new, modes_new, X_new, bad_new
        if same:       # the QP's solution rolls out to its own modes: a fixed point
            break
    final = mpc.solve(x0, modes, terminal, x_ref, u_ref, cell_constraints=True,
                      terminal_soft=terminal is not None)
    qp_solves += 1
    qp_it += final.qp_iterations
    if not final.ok and keep_uncertified:   # keep the accepted inputs and their rollout
        fixed = mpc.solve(x0, modes, terminal, x_ref, u_ref, cell_constraints=False,
                          terminal_soft=terminal is not None)
        qp_solves += 1
        if fixed.ok:    # a rollout through a barrier cell or out of the domain is no trajectory
            fixed.x_bar, fixed.u_bar, fixed.cost = X, U, J
            fixed.status = Status.UNCERTIFIED if bad == 0 else Status.INFEASIBLE
        final = fixed
    final.mode_iterations = len(steps)
    final.qp_solves, final.qp_iterations = qp_solves, qp_it
    final.info.update(iterations=len(steps), rollout_cost=J, rollout_costs=costs, line_search=steps)
    final.solve_time = time.perf_counter() - t_start
    return final


def _initial_inputs(mpc: TubeMPC, u_init, N: int, u_ref) -> np.ndarray:
    """``u_init`` as N inputs in the nominal input box (padded with its last input; None or
    empty: u_ref held)."""
    U = np.tile(u_ref, (N, 1)) if u_init is None or not len(u_init) else \
        np.asarray(u_init, float).reshape(-1, mpc.m)
    if len(U) < N:
        U = np.vstack([U, np.tile(U[-1], (N - len(U), 1))])
    return np.clip(U[:N], mpc.u_low, mpc.u_high)


def repair_first_inputs(mpc: TubeMPC, x0, locate, allowed, x_ref, u_ref, u_init,
                        terminal: Terminal | None = None,
                        horizon: int | None = None) -> MPCSolution | None:
    """A certified trajectory from x0 near the warm start ``u_init`` whose own cells admit none
    (the measured state is a little off its nominal, e.g. beyond a tightened wall the nominal ran
    along, and the first cells are slivers that leave no input to come back): the QP over the
    warm start's modes without cell rows (domain, input box and guards tightened, as in the line
    search) says which input corrects it now; its first j inputs (j = 1, 2, 4, ... < horizon)
    followed by the warm start's others, re-solved over the cells of their rollout
    (``optimise_trajectory`` with no line search).  The first OPTIMAL one, else None.  (On
    parking's trajectory, which runs along the tightened speed wall, j = 1 repairs some warm
    starts and j = 16 others.)"""
    N = mpc.N if horizon is None else int(horizon)
    x_ref, u_ref = mpc._refs(x_ref, u_ref)
    U = _initial_inputs(mpc, u_init, N, u_ref)
    modes, _ = mpc.rollout_modes(np.asarray(x0, float), U, locate, allowed)
    if modes is None:
        return None
    s = mpc.solve(x0, modes, terminal, x_ref, u_ref, cell_constraints=False,
                  terminal_soft=terminal is not None)
    if not s.ok:
        return None
    for j in 2 ** np.arange(max(N - 1, 1).bit_length()):
        cand = optimise_trajectory(mpc, x0, locate, allowed, x_ref, u_ref, terminal,
                                   u_init=np.vstack([s.u_bar[:j], U[j:]]), horizon=N, max_iter=0,
                                   keep_uncertified=False)
        if cand.status == Status.OPTIMAL:
            cand.info["repaired_inputs"] = int(j)
            return cand
    return None


def rollout_costs(mpc: TubeMPC, x0, Us, batch, x_ref, u_ref) -> np.ndarray:
    """``rollout_cost``'s J (no terminal set) of every input sequence in Us (S x N x m) at once,
    through ``batch`` (a ``cells.batch.BatchModel``: the patterns, maps and barrier flags of the
    cells without building them); the same rules as ``rollout_modes``: a step in a barrier cell keeps the
    previous step's mode (with ``guards``, for the rest of the horizon), is penalised, and at step
    0 makes J infinite.  Equal to ``rollout_cost`` up to the rounding of the maps."""
    Us = np.asarray(Us, float)
    S, N, _ = Us.shape
    X = np.tile(np.asarray(x0, float), (S, 1))
    states, replaced = [X], np.zeros((S, N), dtype=bool)
    held = np.zeros(S, dtype=bool)
    dead, prev = None, None
    for i in range(N):
        Z = np.hstack([X, Us[:, i]])
        bits = batch.patterns(Z)
        swap = held | batch.barrier(bits)
        if i == 0:
            dead = swap.copy()                  # no allowed mode at x0
        else:
            bits[swap] = prev[swap]
            if mpc.guards is not None:
                held = swap
        X = batch.next_state(Z, bits)
        prev = bits
        states.append(X)
        replaced[:, i] = swap
    J, _ = rollout_objective(mpc, np.stack(states, axis=1), Us, replaced, x_ref, u_ref)
    J[dead] = np.inf
    return J


def sampled_starts(mpc: TubeMPC, x0, locate, allowed, x_ref, u_ref, *, samples: int, pieces: int,
                   keep: int, rng, horizon: int | None = None, batch=None) -> list:
    """The ``keep`` best of ``samples`` random piecewise-constant input sequences (``pieces``
    pieces, random switching steps, each piece uniform in the nominal input box), by rollout
    cost (module docstring, "Starts"); with ``batch`` (``cells.batch.BatchModel``) all scored at
    once by ``rollout_costs``, else one by one by ``rollout_cost``."""
    N = mpc.N if horizon is None else int(horizon)
    pieces = max(1, min(int(pieces), N))
    x_ref, u_ref = mpc._refs(x_ref, u_ref)
    Us = []
    for _ in range(int(samples)):
        cuts = np.sort(rng.choice(np.arange(1, N), pieces - 1, replace=False)) if pieces > 1 \
            else np.zeros(0, int)
        values = rng.uniform(mpc.u_low, mpc.u_high, (pieces, mpc.m))
        Us.append(np.repeat(values, np.diff(np.concatenate([[0], cuts, [N]])), axis=0))
    if not Us:
        return []
    if batch is not None:
        J = rollout_costs(mpc, x0, np.stack(Us), batch, x_ref, u_ref)
    else:
        J = np.array([rollout_cost(mpc, x0, U, locate, allowed, x_ref, u_ref)[0] for U in Us])
    return [Us[k] for k in np.argsort(J, kind="stable")[:keep]]


def optimise_multistart(mpc: TubeMPC, x0, locate, allowed=None, x_ref=None, u_ref=None,
                        terminal: Terminal | None = None, u_inits=(None,),
                        horizon: int | None = None, max_iter: int = 30,
                        keep_uncertified: bool = True, **sampling) -> MPCSolution:
    """``optimise_trajectory`` from each of ``u_inits`` (None: u_ref held) and, with ``sampling``
    (``sampled_starts``' samples/pieces/keep/rng), from the sampled starts; the best by (certified
    first, then rollout cost).  ``info["starts"]``: how many were optimised.
    ``keep_uncertified``: ``optimise_trajectory``'s."""
    t_start = time.perf_counter()
    inits = list(u_inits)
    if sampling.get("samples"):
        inits += sampled_starts(mpc, x0, locate, allowed, x_ref, u_ref, horizon=horizon, **sampling)
    best = None
    for U in inits:
        s = optimise_trajectory(mpc, x0, locate, allowed, x_ref, u_ref, terminal, u_init=U,
                                horizon=horizon, max_iter=max_iter,
                                keep_uncertified=keep_uncertified)
        if best is None or _rank(s) < _rank(best):
            best = s
    best.info["starts"] = len(inits)
    best.solve_time = time.perf_counter() - t_start
    return best


def _rank(s: MPCSolution) -> tuple:
    """The order of ``optimise_multistart``'s choice: solved, certified, then rollout cost."""
    return (not s.ok, s.status != Status.OPTIMAL, s.info.get("rollout_cost", np.inf))


class TrajectoryTracker:
    """Track an optimised nominal trajectory (module docstring).

    mpc: the long-horizon TubeMPC (its horizon is N_T, its input box the nominal's, narrower than
    the saturation box ``u_low``/``u_high`` so the error feedback has room).  locate/allowed: as
    for ``TubeMPC.solve_sequence``.  min_horizon: re-optimise only while at least this many steps
    are left (else hand over).  tube_tol: slack of the tube-exit test.  sampling: None, or
    ``sampled_starts``' samples/pieces/keep and a ``seed`` (the generator is re-seeded at every
    ``start``, so an episode is reproducible).  sound_tube: whether the MPC's stage-wise tube
    holds along the trajectory (every neuron facet tightened, or the network-deviation bound in
    W): a step k > 0 of an OPTIMAL trajectory is then certified while x is in its tube
    (``StepInfo.certified``); otherwise only a step just re-optimised from x (k = 0) is, or one
    that ``predict`` (the model x+ = NN(x, u)) certifies one step ahead: NN(x, u) + W lies in the
    tube's next cross-section, |NN(x, u) - x_bar_{k+1}| + eps <= half-width_{k+1}, at the applied
    (clipped) u.  Under |w| <= eps the next state is then in x_bar_{k+1} + E_{k+1}, inside the
    domain walls the trajectory's QP tightened by E_{k+1} -- wherever the real pair lies (the
    network is evaluated at it, not the nominal cell's map), but for that one step only."""

    def __init__(self, mpc: TubeMPC, locate, allowed, x_ref, u_ref, u_low, u_high, *,
                 terminal: Terminal | None = None, max_iter: int = 30, min_horizon: int = 20,
                 tube_tol: float = 1e-9, sampling: dict | None = None, sound_tube: bool = False,
                 predict=None, route_cost_factor: float | None = None, feedback_rollout=None):
        self.sound_tube = bool(sound_tube) and mpc.tube == "stagewise"
        self.predict = predict
        # predict's rollout under the error feedback in one call (``CellComplex.feedback_rollout``)
        self.feedback_rollout = feedback_rollout
        if route_cost_factor is not None and not route_cost_factor >= 1:
            raise ValueError(f"route_cost_factor must be None or >= 1, got {route_cost_factor!r}")
        self.route_cost_factor = route_cost_factor
        self.mpc, self.locate, self.allowed = mpc, locate, allowed
        self.x_ref, self.u_ref = np.asarray(x_ref, float), np.asarray(u_ref, float)
        self.u_low, self.u_high = np.asarray(u_low, float), np.asarray(u_high, float)
        self.terminal, self.max_iter, self.min_horizon = terminal, max_iter, min_horizon
        self.tube_tol = tube_tol
        self.sampling = dict(sampling or {})
        self._seed = self.sampling.pop("seed", 0)
        self._rng = np.random.default_rng(self._seed)
        self.solution: MPCSolution | None = None
        self.t, self._offset, self.reoptimisations = 0, 0, 0
        self.last_in_tube = None    # whether the last measured x lay in its step's tube
        self.last_x_pred = None     # the nominal the last step was predicted at

    def optimise(self, x0, u_init=None, horizon=None, sample: bool = True,
                 max_iter: int | None = None, keep_uncertified: bool = True) -> MPCSolution:
        """The trajectory from x0: from ``u_init`` (None: u_ref held) and, with ``sampling`` and
        ``sample``, from the sampled starts too; ``max_iter`` QPs of the line search (default the
        tracker's); ``keep_uncertified``: ``optimise_trajectory``'s."""
        sampling = dict(self.sampling, rng=self._rng) if sample and self.sampling.get("samples") \
            else {}
        return optimise_multistart(self.mpc, x0, self.locate, self.allowed, self.x_ref, self.u_ref,
                                   self.terminal, u_inits=(u_init,), horizon=horizon,
                                   max_iter=self.max_iter if max_iter is None else max_iter,
                                   keep_uncertified=keep_uncertified, **sampling)

    def reoptimise(self, x0, u_init, horizon=None, in_tube: bool = False,
                   route_cost: float | None = None) -> MPCSolution:
        """The trajectory from x0 warm-started with ``u_init``.  With ``in_tube`` (x0 within the
        tube of the nominal the warm start continues: the one-step tube's routine re-solve)
        first the modes of its rollout re-solved by one QP, every step in its cell
        (``optimise_trajectory`` with no line search: the tube-MPC over the warm start's cells),
        then its first inputs repaired (``repair_first_inputs``).  Where neither is certified
        (OPTIMAL), or x0 left the tube, the sequential QP from the
        warm start; where that is not certified either, also a cold start -- u_ref held, as the
        offline trajectory started, and the sampled starts (``optimise``) -- the best of them by
        ``_rank``: a warm start from another state can lead the local optimisation astray (a
        mountain car started 0.06 further up its valley, where the offline inputs rock it at the
        wrong times).

        ``route_cost``: J of the current nominal's remaining steps (``step`` passes it where the
        tracker has a ``route_cost_factor``).  Inside the tube, a candidate other than the QP
        over the warm start's cells is kept only where its rollout costs at most
        ``route_cost_factor`` times that; where none does, the result is not ok (the caller goes
        on along the current nominal): a certified re-solve that gives up the route (a
        cart-pole's swing-up abandoned mid-swing, where the shifted candidate met the rail) is
        worse than the nominal it replaces."""
        def keeps_route(sol):
            return route_cost is None or self.route_cost_factor is None or not in_tube or (
                sol.ok and self._rollout_cost(x0, sol.u_bar)
                <= self.route_cost_factor * route_cost)

        new = None
        if in_tube:
            new = self.optimise(x0, u_init=u_init, horizon=horizon, sample=False, max_iter=0,
                                keep_uncertified=False)     # taken only where certified
            if new.status == Status.OPTIMAL:
                return new
            repaired = self.repair(x0, u_init, horizon)
            if repaired is not None and keeps_route(repaired):
                return repaired
        new = self.optimise(x0, u_init=u_init, horizon=horizon, sample=False)
        if new.status != Status.OPTIMAL:
            cold = self.optimise(x0, u_init=None, horizon=horizon)
            if _rank(cold) < _rank(new):
                new = cold
        if not keeps_route(new):
            return MPCSolution(Status.INFEASIBLE, None, None, [], new.horizon,
                               qp_status="every re-solve gives up the route")
        return new

    def _remaining_cost(self, s: MPCSolution, k: int) -> float:
        """J of the nominal ``s`` from its step k on (its own states and inputs)."""
        X, U = s.x_bar[k:], s.u_bar[k:]
        J, _ = rollout_objective(self.mpc, X[None], U[None], np.zeros((1, len(U)), bool),
                                 self.x_ref, self.u_ref, self.terminal)
        return float(J[0])

    def _rollout_cost(self, x0, U) -> float:
        """J of inputs U's rollout from x0 (``rollout_cost``)."""
        return rollout_cost(self.mpc, x0, U, self.locate, self.allowed, self.x_ref, self.u_ref,
                            self.terminal)[0]

    def repair(self, x0, u_init, horizon=None) -> MPCSolution | None:
        """``repair_first_inputs`` of the warm start ``u_init`` from x0."""
        return repair_first_inputs(self.mpc, x0, self.locate, self.allowed, self.x_ref,
                                   self.u_ref, u_init, self.terminal, horizon)

    def shifted_inputs(self, x, s: MPCSolution, k: int) -> np.ndarray:
        """The warm start of a re-solve from x at step k of ``s``: its inputs from step k with
        the error feedback, rolled out on the model from x, u_j = sat(u_bar_j - K_j (x_j -
        x_bar_j)), x_{j+1} = NN(x_j, u_j) (the shifted candidate of tube MPC, eq. 31 along the
        nominal). The rollout of the bare inputs u_bar_k.. from a perturbed x drifts away from
        the nominal where the system is unstable along it (a cart-pole's pole near upright):
        its cells, the re-solve's constraints, then lead away from the target. Without a model
        (``predict``), the bare inputs; with ``feedback_rollout``, in one call."""
        if self.predict is None:
            return s.u_bar[k:]
        if self.feedback_rollout is not None:
            K = np.array([self.mpc.gain(md) for md in s.modes[k:s.horizon]])
            return self.feedback_rollout(x, s.u_bar[k:s.horizon], s.x_bar[k:s.horizon], K,
                                         self.mpc.u_low, self.mpc.u_high)
        x_hat, out = np.asarray(x, float), []
        for j in range(k, s.horizon):
            u, _ = feedback_input(s.u_bar[j], self.mpc.gain(s.modes[j]), x_hat, s.x_bar[j],
                                  self.mpc.u_low, self.mpc.u_high)
            out.append(u)
            x_hat = np.asarray(self.predict(x_hat, u), float)
        return np.array(out)

    def _next_in_tube(self, x, u, s: MPCSolution, k: int) -> bool:
        """The one-step certificate of a tracked step (class docstring): NN(x, u) + W inside the
        tube's cross-section at step k + 1."""
        if self.predict is None:
            return False
        gap = np.abs(np.asarray(self.predict(x, u), float) - s.x_bar[k + 1]) + self.mpc.eps
        return bool(np.all(gap <= s.tube_halfwidth[k + 1] + self.tube_tol))

    def start(self, x0, u_init=None, solution: MPCSolution | None = None) -> MPCSolution:
        """Track from step 0 the given ``solution`` (made from x0), else one optimised from x0:
        with a warm start ``u_init`` by ``reoptimise``, without one from u_ref held and the sampled
        starts."""
        self._rng = np.random.default_rng(self._seed)
        if solution is None:
            solution = self.optimise(x0) if u_init is None else self.reoptimise(x0, u_init)
        self.solution = solution
        self.t, self._offset, self.reoptimisations = 0, 0, 0
        self.last_in_tube, self.last_x_pred = None, None
        return self.solution

    @property
    def remaining(self) -> int:
        """Steps of the current nominal not yet tracked (0 without one)."""
        s = self.solution
        return 0 if s is None else s.horizon - (self.t - self._offset)

    @property
    def active(self) -> bool:
        s = self.solution
        return s is not None and s.ok and self.t - self._offset < s.horizon

    def step(self, x):
        """(u, StepInfo) for the measured x at the current step, or None once the trajectory is
        used up (or failed): the caller's controller takes over."""
        if not self.active:
            return None
        t0 = time.perf_counter()
        x = np.asarray(x, float)
        s, k = self.solution, self.t - self._offset
        in_tube = bool(np.all(np.abs(x - s.x_bar[k]) <= s.tube_halfwidth[k] + self.tube_tol))
        self.last_in_tube, self.last_x_pred = in_tube, s.x_bar[k].tolist()
        reoptimised = False
        if (self.mpc.tube == "one_step" or not in_tube) and s.horizon - k >= self.min_horizon:
            route = None if self.route_cost_factor is None else self._remaining_cost(s, k)
            new = self.reoptimise(x, self.shifted_inputs(x, s, k), horizon=s.horizon - k,
                                  in_tube=in_tube, route_cost=route)
            self.reoptimisations += 1
            reoptimised = True
            if new.ok:
                self.solution, self._offset, s, k = new, self.t, new, 0
        md = s.modes[k]
        K = self.mpc.gain(md)
        u_sat, saturated = feedback_input(s.u_bar[k], K, x, s.x_bar[k], self.u_low, self.u_high)
        certified = s.status == Status.OPTIMAL and (
            k == 0 or (self.sound_tube and in_tube) or self._next_in_tube(x, u_sat, s, k))
        info = StepInfo(s.status, mode_key(md), s.x_bar[k].copy(), s.u_bar[k].copy(),
                        s.tube_halfwidth[k].copy(), saturated, reoptimised,
                        time.perf_counter() - t0, s.horizon - k, False, 0, None, certified)
        self.t += 1
        return u_sat, info
