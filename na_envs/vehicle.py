"""Kinematic vehicle path-planning benchmark (Farid & Jungers, section 6.1, eq. 53).

Dynamics, eq. (53), with phi_k = arctan(tan(w_k) / 2) and dt = 0.05 s::

    x_{k+1}     = x_k     + dt v_k cos(theta_k + phi_k) / cos(phi_k)
    y_{k+1}     = y_k     + dt v_k sin(theta_k + phi_k) / cos(phi_k)
    theta_{k+1} = theta_k + dt v_k tan(w_k)

=================  ==========================================================================
id                 ``na_envs/Vehicle-v0`` (max_episode_steps 400 = 20 s)
observation        [x, y, theta] (m, m, rad), float64; unbounded Box (the physical state)
domain X           [-2.5, 2.5] x [-2.5, 2.5] x [-pi/2, pi/2] (paper); leaving it is a violation
action             u = [v, w] in [-1, 1]^2 (rear-wheel speed m/s, steering angle rad); clipped
dt                 0.05 s (one env.step = one step of eq. 53)
initial state      (-2.0, 0.0, 0.0)   [paper gives none; ours]
obstacle           box x in [-0.6, 0.6], y in [-0.9, 0.9] (any theta) - blocks the straight line
target             box x in [1.6, 2.2], y in [-0.3, 0.3] (any theta)
reward             -||(x - 1.9, y - 0.0) / 5||_2  + 10 on success - 10 on a violation
termination        success (``terminate_on_success``, default True); violation - collision with
                   an obstacle or leaving X (``terminate_on_violation``, default True)
violations         checked at the sampled states x_k (discrete time), closed regions
=================  ==========================================================================

kwargs: ``obstacles`` (list of regions: (low, high) pairs over (x, y) or the full state, or
:class:`~na_envs.task.Box` / :class:`~na_envs.task.Polytope`), ``target``, ``initial_state``,
``initial_box`` (reset draws uniformly from it with ``self.np_random`` unless
``options={"state": x}``), ``terminate_on_success``, ``terminate_on_violation``,
``success_reward``, ``violation_penalty``, ``render_mode`` ("rgb_array"); ``max_episode_steps``
through ``gymnasium.make``.
"""
from __future__ import annotations

import numpy as np

from .base import NAEnv, build_task
from .canvas import BLACK, BLUE, GREEN, GREY, RED, Canvas
from .task import Box, Polytope

DT = 0.05
STATE_LOW = np.array([-2.5, -2.5, -np.pi / 2])
STATE_HIGH = np.array([2.5, 2.5, np.pi / 2])
DEFAULT_INITIAL_STATE = (-2.0, 0.0, 0.0)
DEFAULT_OBSTACLES = (((-0.6, -0.9), (0.6, 0.9)),)
DEFAULT_TARGET = ((1.6, -0.3), (2.2, 0.3))


def vehicle_step(state: np.ndarray, action: np.ndarray, dt: float = DT) -> np.ndarray:
    """One step of eq. (53)."""
    x, y, theta = state
    v, w = action
    phi = np.arctan(np.tan(w) / 2.0)
    return np.array([x + dt * v * np.cos(theta + phi) / np.cos(phi),
                     y + dt * v * np.sin(theta + phi) / np.cos(phi),
                     theta + dt * v * np.tan(w)])


class VehicleEnv(NAEnv):
    """Nonholonomic vehicle of eq. (53) reaching a target box around obstacles (see module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}

    def __init__(self, *, obstacles=DEFAULT_OBSTACLES, target=DEFAULT_TARGET,
                 initial_state=DEFAULT_INITIAL_STATE, initial_box=None,
                 terminate_on_success: bool = True, terminate_on_violation: bool = True,
                 success_reward: float = 10.0, violation_penalty: float = 10.0,
                 render_mode: str | None = None):
        task = build_task(
            "vehicle", state_low=STATE_LOW, state_high=STATE_HIGH, action_low=[-1.0, -1.0],
            action_high=[1.0, 1.0], dt=DT, initial_state=initial_state, target=target,
            obstacles=obstacles, initial_box=initial_box, state_names=("x", "y", "theta"),
            action_names=("v", "w"))
        super().__init__(task, render_mode=render_mode, terminate_on_success=terminate_on_success,
                         terminate_on_violation=terminate_on_violation,
                         success_reward=success_reward, violation_penalty=violation_penalty)
        self._state = self._check_state(task.initial_state, "initial_state")
        self._trace: list[np.ndarray] = []

    def _set_state(self, x):
        self._state = np.array(x, dtype=np.float64)

    def _get_state(self):
        return self._state

    def _on_reset(self):
        self._trace = [self._state[:2].copy()]

    def _advance(self, u):
        self._state = vehicle_step(self._state, u, self.task.dt)
        self._trace.append(self._state[:2].copy())
        return {}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        lo, hi = self.task.state_low, self.task.state_high
        canvas = Canvas(240, 240, (lo[0], hi[0]), (lo[1], hi[1]), background=(250, 250, 250))
        theta = self._state[2]
        for region, color in [*((o, BLUE) for o in self.task.obstacles), (self.task.target, GREEN)]:
            if isinstance(region, Box):
                canvas.box(region.low[:2], region.high[:2], color)
            elif isinstance(region, Polytope):  # slice at the current heading
                canvas.halfspaces(region.A[:, :2], region.b - region.A[:, 2] * theta, color)
        canvas.dots(np.array(self._trace), GREY)
        p = self._state[:2]
        canvas.disk(p, 0.08, RED)
        canvas.segment(p, p + 0.2 * np.array([np.cos(theta), np.sin(theta)]), 0.03, BLACK)
        return canvas.image
