"""Inverted pendulum with bounded disturbance (Farid & Jungers, section 6.3, eq. 56 + friction).

Eq. (56) with the viscous friction k the paper names (but leaves out of (56)) added as a torque::

    theta_ddot = (g / l) sin(theta) - k / (m l^2) theta_dot + u / (m l^2) + w,   |w| <= w_max

theta = 0 is upright (unstable). Integration: semi-implicit Euler with h = 0.001 s (the paper's
sampling time), ``frame_skip`` sub-steps per env.step (control period dt = frame_skip * h)::

    theta_dot <- theta_dot + h * theta_ddot(theta, theta_dot, u, w_i);   theta <- theta + h * theta_dot

=================  ==========================================================================
id                 ``na_envs/InvertedPendulum-v0`` (max_episode_steps 300 = 3 s at dt 10 ms)
observation        [theta, theta_dot] (rad, rad/s), float64; unbounded Box
domain X           [-pi/2, pi/2] x [-2.5, 2.5] (paper); leaving it is a violation
action             torque u in [-1, 1] N m, shape (1,); clipped; held over the control period
constants          g = 9.8 m/s^2, l = 0.172 m, m = 0.141 kg, k = 0.1 N m s/rad
                   (g/l = 57.0 1/s^2, 1/(m l^2) = 239.7 1/(kg m^2), k/(m l^2) = 24.0 1/s)
dt                 frame_skip * 0.001 s; default frame_skip 10 -> 10 ms (paper: 1 ms, frame_skip=1)
disturbance        w drawn per integration sub-step with ``self.np_random``:
                   "uniform": w ~ U[-w_max, w_max]; "bang_bang": w = s * w_max with a sign s drawn
                   at reset and flipped with probability ``switch_probability`` (default 0.05) per
                   sub-step (worst-case-like); "none": w = 0. Default w_max = 0.05 rad/s^2
                   (paper: 0.01, 0.05, 0.10). info["disturbance"]: the frame_skip values of w used.
initial state      (0, 0) (paper: 0 deg)
target             theta in [pi/4 - 0.035, pi/4 + 0.035] (about +-2 deg), theta_dot in
                   [-0.25, 0.25] rad/s (paper: 45 deg); holding pi/4 takes u = -m g l sin(pi/4)
                   = -0.168 N m
reward             -||((theta - pi/4) / pi, theta_dot / 5)||_2 + 1 per step in the target
                   - 10 on a violation
termination        leaving X (``terminate_on_violation``, default True); success only if
                   ``terminate_on_success`` (default False: reach-and-hold task)
=================  ==========================================================================

``env.unwrapped.params`` exposes the physical constants for tests only: an agent must learn the
dynamics from transitions and never read them.
"""
from __future__ import annotations

import numpy as np

from .base import NAEnv, build_task
from .canvas import BLACK, GREEN, RED, Canvas
from .task import Box

H = 0.001
STATE_LOW = np.array([-np.pi / 2, -2.5])
STATE_HIGH = np.array([np.pi / 2, 2.5])
DEFAULT_TARGET = ((np.pi / 4 - 0.035, -0.25), (np.pi / 4 + 0.035, 0.25))
DISTURBANCES = ("uniform", "bang_bang", "none")
PARAMS = {"g": 9.8, "l": 0.172, "m": 0.141, "k": 0.1, "h": H}


def pendulum_acceleration(theta, theta_dot, u, w=0.0, params=PARAMS):
    """theta_ddot of eq. (56) with the friction torque -k theta_dot."""
    g, l, m, k = params["g"], params["l"], params["m"], params["k"]
    inertia = m * l * l
    return (g / l) * np.sin(theta) - (k / inertia) * theta_dot + u / inertia + w


class InvertedPendulumEnv(NAEnv):
    """Torque-driven inverted pendulum of eq. (56) with bounded disturbance (see module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, *, frame_skip: int = 10, w_max: float = 0.05, disturbance: str = "uniform",
                 switch_probability: float = 0.05, initial_state=(0.0, 0.0), initial_box=None,
                 target=DEFAULT_TARGET, obstacles=(), terminate_on_success: bool = False,
                 terminate_on_violation: bool = True, success_reward: float = 1.0,
                 violation_penalty: float = 10.0, render_mode: str | None = None):
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        if not (np.isfinite(w_max) and w_max >= 0):
            raise ValueError(f"w_max must be a finite number >= 0, got {w_max!r}")
        if disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance must be one of {DISTURBANCES}, got {disturbance!r}")
        if not 0.0 <= switch_probability <= 1.0:
            raise ValueError(f"switch_probability must be in [0, 1], got {switch_probability!r}")
        self.frame_skip = int(frame_skip)
        self.w_max = float(w_max)
        self.disturbance = disturbance
        self.switch_probability = float(switch_probability)
        self.params = dict(PARAMS)
        task = build_task(
            "inverted_pendulum", state_low=STATE_LOW, state_high=STATE_HIGH, action_low=[-1.0],
            action_high=[1.0], dt=self.frame_skip * H, initial_state=initial_state, target=target,
            obstacles=obstacles, initial_box=initial_box, state_names=("theta", "theta_dot"),
            action_names=("u",), disturbance_bound=self.disturbance_step_bound())
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / task.dt))}
        super().__init__(task, render_mode=render_mode, terminate_on_success=terminate_on_success,
                         terminate_on_violation=terminate_on_violation,
                         success_reward=success_reward, violation_penalty=violation_penalty)
        self._state = self._check_state(task.initial_state, "initial_state")
        self._sign = 1.0

    def disturbance_step_bound(self) -> np.ndarray:
        """How far |w| <= w_max can move one control step (frame_skip semi-implicit sub-steps of
        h): |d theta_dot| <= w_max F h and |d theta| <= w_max h^2 F (F + 1) / 2. Declared in
        ``task.disturbance_bound`` (the disturbance level is task data; the dynamics are not)."""
        F, w = self.frame_skip, self.w_max
        return np.array([w * H * H * F * (F + 1) / 2, w * F * H])

    def _set_state(self, x):
        self._state = np.array(x, dtype=np.float64)

    def _get_state(self):
        return self._state

    def _on_reset(self):
        self._sign = 1.0 if self.np_random.random() < 0.5 else -1.0

    def _draw_disturbance(self) -> np.ndarray:
        n = self.frame_skip
        if self.disturbance == "none" or self.w_max == 0.0:
            return np.zeros(n)
        if self.disturbance == "uniform":
            return self.np_random.uniform(-self.w_max, self.w_max, size=n)
        flips = self.np_random.random(n) < self.switch_probability
        signs = self._sign * np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)
        self._sign = float(signs[-1])
        return signs * self.w_max

    def _advance(self, u):
        w = self._draw_disturbance()
        theta, theta_dot = self._state
        torque = float(u[0])
        for wi in w:
            theta_dot += H * pendulum_acceleration(theta, theta_dot, torque, wi, self.params)
            theta += H * theta_dot
        self._state = np.array([theta, theta_dot])
        return {"disturbance": w}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(200, 200, (-1.2, 1.2), (-1.2, 1.2), background=(250, 250, 250))
        target = self.task.target
        if isinstance(target, Box):
            for angle in (target.low[0], target.high[0]):
                canvas.segment((0, 0), (1.1 * np.sin(angle), 1.1 * np.cos(angle)), 0.02, GREEN)
        theta = self._state[0]
        tip = np.array([np.sin(theta), np.cos(theta)])
        canvas.segment((0, 0), tip, 0.06, BLACK)
        canvas.disk(tip, 0.1, RED)
        canvas.disk((0, 0), 0.04, BLACK)
        return canvas.image
