"""Data the agents learn from: sampled transitions and the leg's chirp identification experiment.

* :func:`sample_transitions` - n transitions (x, u, x_next): x uniform in the task domain (set
  through ``reset(options)``; for the leg a joint state uniform in its joint sampling box, see
  :mod:`na_envs.leg`), u uniform in the action box, one ``env.step`` each (paper: 1500 vehicle,
  1000 pendulum samples).
* :func:`explore_transitions` - n transitions along trajectories from the env's own resets under
  random piecewise-constant inputs: for envs whose state cannot be set (``na_envs.wrap``).
* :func:`chirp_experiment` - the identification experiment of section 6.2 on ``na_envs/Leg-v0``.
"""
from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def sample_transitions(env, n: int, seed: int, progress: bool = False):
    """(X, U, X_next) of shapes (n, nx), (n, nu), (n, nx); the same seed gives the same arrays.

    ``env`` may be wrapped; its unwrapped env is stepped (no time limit). The env is seeded once
    with ``seed`` (its own noise, e.g. the pendulum's disturbance, is part of the data); starts
    and inputs come from ``numpy.random.default_rng(seed)``.
    """
    n = _positive_int(n, "n")
    base = env.unwrapped
    task = base.task
    rng = np.random.default_rng(seed)
    base.reset(seed=int(seed))
    X = np.empty((n, task.n_state))
    U = np.empty((n, task.n_action))
    X_next = np.empty((n, task.n_state))
    for i in tqdm(range(n), disable=not progress, desc=f"sampling {task.name}"):
        X[i], _ = base.reset(options=base.transition_sampling_options(rng))
        U[i] = rng.uniform(task.action_low, task.action_high)
        X_next[i], *_ = base.step(U[i])
    return X, U, X_next


def explore_transitions(env, n: int, seed: int, hold: int = 10, progress: bool = False,
                        max_steps_factor: int = 100):
    """(X, U, X_next) along trajectories, without setting the state: from the env's own reset
    (seeded once with ``seed``), an input uniform in the action box is held for 1 to ``hold``
    steps (uniform), then another, until the episode ends or the state leaves the domain; then the
    env is reset again. Transitions that start outside the domain are dropped. ValueError when
    ``max_steps_factor * n`` steps give fewer than n transitions (the resets lie outside the
    domain)."""
    n = _positive_int(n, "n")
    hold = _positive_int(hold, "hold")
    base = env.unwrapped
    task = base.task
    domain = task.state_box
    rng = np.random.default_rng(seed)
    x, _ = base.reset(seed=int(seed))
    X, U, X_next = [], [], []
    held = 0
    with tqdm(total=n, disable=not progress, desc=f"exploring {task.name}") as bar:
        for _ in range(max_steps_factor * n):
            if held == 0:
                u, held = rng.uniform(task.action_low, task.action_high), int(rng.integers(1, hold + 1))
            x_next, _, terminated, truncated, _ = base.step(u)
            held -= 1
            if domain.contains(x):
                X.append(x), U.append(u), X_next.append(x_next)
                bar.update()
                if len(X) == n:
                    break
            x = x_next
            if terminated or truncated or not domain.contains(x):
                x, _ = base.reset()
                held = 0
    if len(X) < n:
        raise ValueError(f"exploring {task.name}: {len(X)} of {n} transitions started in the domain "
                         f"after {max_steps_factor * n} steps; do the env's resets lie in the domain?")
    return np.array(X), np.array(U), np.array(X_next)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average along axis 0 ('valid' part: length N - window + 1)."""
    window = _positive_int(window, "window")
    if window % 2 == 0:
        raise ValueError(f"window must be odd (centred filter), got {window}")
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] < window:
        raise ValueError(f"need at least {window} samples, got {values.shape[0]}")
    c = np.cumsum(np.concatenate([np.zeros((1,) + values.shape[1:]), values]), axis=0)
    return (c[window:] - c[:-window]) / window


def chirp_experiment(env, duration_s: float = 80.0, seed: int = 0, *, amplitudes=(0.075, 0.028),
                     f_max=(3.0, 2.5), f_min: float = 0.1, f_min_jitter: float = 0.2,
                     window: int = 5, encoder_counts: int | None = None) -> dict:
    """The leg identification experiment of section 6.2 (chirp torques, encoder differences).

    Torques: linear chirps ``tau_j(t) = A_j sin(2 pi (f0_j t + (f1_j - f0_j) t^2 / (2 T)) + p_j)``
    with A = (0.075, 0.028) N m, f1 = (3, 2.5) Hz, T = duration_s; the seed draws the phases p_j
    uniformly in [0, 2 pi) and f0_j = f_min (1 + f_min_jitter U[-1, 1]) (f_min 0.1 Hz). The torque
    is held over each control period dt = env's dt (10 ms by default), starting from hanging rest.

    Measurements at the control instants t_k = k dt: "encoder" joint angles q_k (quantised to
    2 pi / encoder_counts when given; default None = exact), then Euler differences
    ``v_k = (q_k - q_{k-1}) / dt``, ``a_k = (v_{k+1} - v_k) / dt`` (so that without smoothing
    ``v_{k+1} = v_k + dt a_k`` and ``q_{k+1} = q_k + dt v_{k+1}``: the semi-implicit Euler step of
    the "acceleration" model), each smoothed by a centred moving average of ``window`` samples
    (default 5 = 50 ms). End-effector quantities: Y = eq. (54) of the encoder angles, Ydot and
    Yddot the same differences and smoothing of Y. ``tau[k]`` is the torque applied on
    [t_k, t_{k+1}).

    Returns a dict of arrays with N = round(duration_s / dt) rows (80 s at 10 ms = 8000, the
    paper's size): ``Y, Ydot, Yddot, tau`` (N, 2) - the (Y, Ydot, tau) -> Yddot dataset of
    eq. (55); the transition form ``X = [Y, Ydot]`` (N, 4), ``U = tau``, ``X_next`` (the next
    row's X); the joint data ``t, q, qdot, qddot`` (measured) and ``q_true, qdot_true,
    qacc_true`` (MuJoCo's state at t_k; qacc of the last 1 ms integration step before t_k); and
    scalars/parameters ``dt, window, amplitudes, f_min_used, f_max, phases``.
    """
    from .leg import LegEnv, forward_kinematics

    base = env.unwrapped
    if not isinstance(base, LegEnv):
        raise ValueError(f"chirp_experiment needs a na_envs Leg env, got {type(base).__name__}")
    window = _positive_int(window, "window")
    if window % 2 == 0:
        raise ValueError(f"window must be odd (centred filter), got {window}")
    if encoder_counts is not None:
        encoder_counts = _positive_int(encoder_counts, "encoder_counts")
    dt = base.task.dt
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive, got {duration_s!r}")
    n = int(round(duration_s / dt))
    h = (window - 1) // 2
    steps = n + 2 * h + 2                       # readings q_0 .. q_steps
    rng = np.random.default_rng(seed)
    amplitudes = np.asarray(amplitudes, dtype=np.float64)
    f_max = np.asarray(f_max, dtype=np.float64)
    phases = rng.uniform(0.0, 2 * np.pi, size=2)
    f0 = f_min * (1.0 + f_min_jitter * rng.uniform(-1.0, 1.0, size=2))
    t = np.arange(steps + 1) * dt
    tau = amplitudes * np.sin(2 * np.pi * (f0 * t[:, None] + (f_max - f0) * t[:, None] ** 2
                                            / (2 * duration_s)) + phases)
    tau = np.clip(tau, base.task.action_low, base.task.action_high)

    base.reset(seed=int(seed), options={"joint_state": np.zeros(4)})
    joint = np.empty((steps + 1, 4))
    qacc = np.empty((steps + 1, 2))
    joint[0], qacc[0] = base.joint_state(), base.data.qacc
    for k in range(steps):
        base.step(tau[k])
        joint[k + 1], qacc[k + 1] = base.joint_state(), base.data.qacc

    q = joint[:, :2].copy()
    if encoder_counts is not None:
        resolution = 2 * np.pi / encoder_counts
        q = np.round(q / resolution) * resolution
    Y = forward_kinematics(q)

    def derivatives(p):
        v = np.diff(p, axis=0) / dt                # v[j] belongs to sample k = j + 1
        a = np.diff(v, axis=0) / dt                # a[j] belongs to sample k = j + 1
        vs = moving_average(v, window)             # sample k = j + 1 + h
        as_ = moving_average(a, window)
        return vs, as_

    qdot_s, qddot_s = derivatives(q)
    Ydot_s, Yddot_s = derivatives(Y)
    rows = np.arange(1 + h, 1 + h + n)              # sample indices k of the dataset (n + 1 for X_next)
    sel_v = rows - 1 - h                            # index into the smoothed arrays
    X_all = np.hstack([Y[1 + h:2 + h + n], Ydot_s[sel_v[0]:sel_v[-1] + 2]])
    return {
        "t": t[rows], "q": q[rows], "qdot": qdot_s[sel_v], "qddot": qddot_s[sel_v],
        "q_true": joint[rows, :2], "qdot_true": joint[rows, 2:], "qacc_true": qacc[rows],
        "Y": Y[rows], "Ydot": Ydot_s[sel_v], "Yddot": Yddot_s[sel_v], "tau": tau[rows],
        "X": X_all[:-1], "U": tau[rows], "X_next": X_all[1:],
        "dt": dt, "window": window, "amplitudes": amplitudes, "f_min_used": f0, "f_max": f_max,
        "phases": phases,
    }
