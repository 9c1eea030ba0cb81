"""A long nominal's seed by direct transcription on the learned network (CasADi / IPOPT).

The trajectory optimiser (``control.trajectory``) is a sequential QP over the cells of its
rollout: single shooting from u_ref held, local. Where the route to the target is not monotone
(a cart-pole's pole swung up from hanging within a 1.5 m rail), its rollouts stay near the
start and no horizon ends in the target. Direct transcription makes every state x_0..x_N a
variable beside the inputs and asks

    min_{x, u}  sum_i ((x_N - x_goal)_i / r_i)^2 + w_u / N sum_k |u_k|^2
    s.t.        x_{k+1} = NN(x_k, u_k)                (the network's own map, ReLU as max(., 0))
                x_low + margin <= x_k <= x_high - margin,   u_low <= u_k <= u_high
                x_N in the target box shrunk about its centre by ``target_shrink``
                x_0 = x0

with r the target's half-widths. The state constraints bind at every step from the first
iterate on (the rollout of single shooting meets them only where it goes), so the search can
follow a route that first moves away from the target. The inputs are piecewise constant over
``block`` steps (fewer variables). Each ReLU is smoothed to a softplus of ``sharpness`` beta,
max(y, 0) + log(1 + exp(-beta |y|)) / beta (at most ln 2 / beta above it): at the kinks of the
exact ReLU IPOPT's Newton steps stall (on a cart-pole swing-up over 250 steps it ran out of
iterations, or declared the problem infeasible, from both guesses, where the smoothed problem
converged in 2-18 s). The seed is the converged solution's inputs, clipped to the input box;
its rollout on the exact network is reported (``rollout_gap``: how far it leaves the domain,
``first_in_target``), and the caller's re-optimisation over the cells closes that gap or not.

What comes out is a warm start, no certificate: the caller re-optimises it with the cell
constraints and the tube (``TrajectoryTracker.optimise(x0, u_init=...)``), and only that
solution is tracked and certified as the trajectory module states. Obstacles are not in the
transcription (they are unions of cells, not one box each); the agent uses it for tasks
without obstacles.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..model.network import ReLUNetwork


@dataclass
class TranscriptionResult:
    """The seed of one guess: its inputs (N, m), or None where IPOPT did not converge; IPOPT's
    status; the rollout of the inputs on the exact network: how far it leaves the domain at
    worst (``rollout_gap``, <= 0 inside) and its first step in the target (None: never); the
    seconds spent."""

    guess: str
    inputs: np.ndarray | None
    status: str
    rollout_gap: float | None
    first_in_target: int | None
    seconds: float

    def summary(self) -> dict:
        return {"guess": self.guess, "converged": self.inputs is not None, "status": self.status,
                "rollout_gap": self.rollout_gap, "first_in_target": self.first_in_target,
                "seconds": self.seconds}


def _network_step(network: ReLUNetwork, sharpness: float):
    """x+ = E x + F y(x, u), each ReLU a softplus of ``sharpness`` (module docstring), as a
    CasADi function of (x, u)."""
    import casadi as ca

    n, m = network.n_state, network.n_input
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    o = ca.vertcat(x, u)
    for w, b in zip(network.weights[:-1], network.biases[:-1]):
        y = ca.mtimes(w, o) + b
        o = ca.fmax(y, 0) + ca.log1p(ca.exp(-sharpness * ca.fabs(y))) / sharpness
    y = ca.mtimes(network.weights[-1], o) + network.biases[-1]
    E, F = network.output_map
    return ca.Function("nn_step", [x, u], [ca.mtimes(E, x) + ca.mtimes(F, y)])


def rollout(network: ReLUNetwork, x0, U) -> np.ndarray:
    """States x_0..x_N of inputs U (N, m) on the network."""
    X = [np.asarray(x0, float)]
    for u in U:
        X.append(network.forward(np.r_[X[-1], u]))
    return np.array(X)


def _guesses(x0, x_goal, u_ref, N: int, blocks: int):
    """Initial iterates (name, states (N+1, n), input blocks (blocks, m)), with u_ref: the
    straight line from x0 to x_goal, then the start held (on a cart-pole swing-up over 250
    steps the line converged in 3-7 s, the start held was declared infeasible after 20 s)."""
    U = np.tile(u_ref, (blocks, 1))
    line = x0 + np.linspace(0.0, 1.0, N + 1)[:, None] * (x_goal - x0)
    held = np.tile(x0, (N + 1, 1))
    return [("straight line", line, U), ("start held", held, U)]


def transcribe(network: ReLUNetwork, x0, horizon: int, x_low, x_high, target_low, target_high,
               u_low, u_high, u_ref, *, margin=0.0, block: int = 5, target_shrink: float = 0.8,
               input_weight: float = 1e-3, sharpness=(20.0, 100.0, 500.0),
               max_iter: int = 1000):
    """Seeds of ``horizon`` steps from x0 into the target inside the domain (module
    docstring): one ``TranscriptionResult`` per guess of ``_guesses``, yielded as each is
    solved (the caller stops at the first it can use)."""
    import casadi as ca

    n, m = network.n_state, network.n_input
    x0 = np.asarray(x0, float)
    x_low, x_high = np.asarray(x_low, float), np.asarray(x_high, float)
    lo, hi = x_low + margin, x_high - margin
    t_lo, t_hi = np.asarray(target_low, float), np.asarray(target_high, float)
    centre, half = (t_lo + t_hi) / 2, (t_hi - t_lo) / 2
    if int(horizon) != horizon or horizon < 1 or int(block) != block or block < 1:
        raise ValueError(f"horizon and block must be positive integers, got {horizon!r}, {block!r}")
    if not np.all(np.isfinite(x0)) or np.any(x0 < x_low) or np.any(x0 > x_high):
        raise ValueError(f"x0 must be a finite state in the domain, got {x0}")
    sharpness = np.atleast_1d(np.asarray(sharpness, float))
    if sharpness.size == 0 or not np.all(sharpness > 0):
        raise ValueError(f"sharpness must be positive numbers, got {sharpness!r}")
    N, block = int(horizon), int(block)
    blocks = -(-N // block)
    u_low, u_high = np.asarray(u_low, float), np.asarray(u_high, float)
    steps = [_network_step(network, float(b)).map(N, "serial") for b in sharpness]
    for name, Xg, Ug in _guesses(x0, centre, np.asarray(u_ref, float), N, blocks):
        t0 = time.perf_counter()
        values, status = None, "not solved"
        for step in steps:              # each sharper smoothing from the last one's solution
            opti = ca.Opti()
            X, Ub = opti.variable(n, N + 1), opti.variable(m, blocks)
            U = ca.repmat(Ub, block, 1).reshape((m, blocks * block))[:, :N] if block > 1 else Ub
            opti.subject_to(X[:, 1:] == step(X[:, :-1], U))
            opti.subject_to(X[:, 0] == x0)
            for j in range(m):
                opti.subject_to(opti.bounded(u_low[j], Ub[j, :], u_high[j]))
            for i in range(n):
                opti.subject_to(opti.bounded(lo[i], X[i, :], hi[i]))
                opti.subject_to(opti.bounded(centre[i] - target_shrink * half[i], X[i, N],
                                             centre[i] + target_shrink * half[i]))
            opti.minimize(ca.sumsqr((X[:, N] - centre) / half)
                          + input_weight / blocks * ca.sumsqr(Ub))
            opti.set_initial(X, Xg.T)
            opti.set_initial(Ub, np.reshape(Ug, (blocks, m)).T)
            opti.solver("ipopt", {"print_time": 0},
                        {"max_iter": int(max_iter), "print_level": 0, "sb": "yes"})
            try:
                sol = opti.solve()
            except RuntimeError:         # not converged: keep the smoother one's solution
                status = str(opti.stats()["return_status"])
                break
            status = str(opti.stats()["return_status"])
            values = np.reshape(sol.value(Ub), (m, blocks)).T
            Xg, Ug = np.reshape(sol.value(X), (n, N + 1)).T, values
        inputs = gap = first = None
        if values is not None:
            inputs = np.repeat(np.clip(values, u_low, u_high), block, axis=0)[:N]
            S = rollout(network, x0, inputs)
            gap = float(max(np.max(x_low - S), np.max(S - x_high)))
            in_target = np.all((S >= t_lo) & (S <= t_hi), axis=1)
            first = int(np.argmax(in_target)) if in_target.any() else None
        yield TranscriptionResult(name, inputs, status, gap, first, time.perf_counter() - t0)
