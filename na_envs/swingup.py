"""dm_control's ``pendulum`` ``swingup`` task behind the na_envs conventions (issue 8).

The physics is dm_control's own: ``dm_control.suite.pendulum.Physics`` built from the suite's
``pendulum.xml`` (``get_model_and_assets()``), the state set through ``physics.reset_context()``
and ``physics.named.data.qpos/qvel``, one control period = ``physics.set_control(u)`` then
``physics.step(n_sub_steps)`` exactly as ``dm_control.rl.control.Environment.step`` does for
``suite.load("pendulum", "swingup")`` (control_timestep = physics timestep = 0.02 s, so
n_sub_steps = 1; MuJoCo Euler integrator). No wrapper library (shimmy) is used: it would expose
dm_control's observation (cos/sin of the pole angle, velocity), not a settable physical state, and
add a dependency for the 20 lines below.

Model (suite ``pendulum.xml``): a 1 kg point-like mass (sphere, radius 0.05) on a massless 0.5 m
pole, hinge damping 0.1 N m s/rad, gravity 9.81, timestep 0.02 s, motor gear 1 with
ctrlrange [-1, 1] N m. The hinge angle q is 0 with the pole UP. With I = 0.251 kg m^2 (m l^2 plus
the sphere's own inertia)::

    theta_ddot = -(m g l / I) sin(theta) - (b / I) theta_dot + u / I
               = -19.5 sin(theta) - 0.40 theta_dot + 3.98 u

The largest torque, 1 N m, is 20 % of the gravity torque m g l = 4.9 N m: the pendulum cannot be
lifted directly and must pump energy over several swings (it can hold itself statically only
within asin(1 / 4.9) = 11.8 deg of upright).

=================  ==========================================================================
id                 ``na_envs/Swingup-v0`` (max_episode_steps 1000 = 20 s at dt 20 ms, the suite's
                   time limit): the bang-bang pump u = sign(theta_dot) from hanging rest
                   comes within 0.3 rad of upright after 305 steps (6.1 s); energy shaping +
                   linear feedback balances in the target from about step 320 (tested)
observation        [theta, theta_dot] (rad, rad/s), float64; unbounded Box.
                   theta = q - pi: the UNWRAPPED hinge angle measured from hanging, so hanging is 0,
                   upright is +pi (and -pi): the task reaches +pi without any wrap-around, and
                   the dynamics are a smooth function of theta on the whole domain.
                   info["hinge"] = [q, q_dot] (dm_control's qpos/qvel)
domain X           theta in [-pi, 3 pi / 2], theta_dot in [-10, 10] rad/s: swings of either sign
                   up to the opposite upright, an overshoot of pi/2 past the target, and the
                   speed of a fall from upright (sqrt(2 m g (2 l) / I) = 8.8 rad/s) plus margin;
                   leaving it is a violation
action             torque u in [-1, 1] N m, shape (1,) (the actuator's ctrlrange); clipped
dt                 0.02 s (dm_control's control timestep for this task; ``n_sub_steps`` > 1 runs
                   several physics steps per control period)
initial state      hanging at rest (0, 0) (dm_control draws q uniformly instead; a fixed start is
                   the harder, classic swing-up). ``INITIAL_BOX`` = |theta| <= 0.1 rad,
                   |theta_dot| <= 0.1 rad/s: small perturbations for multi-episode runs
                   (``initial_box=INITIAL_BOX``)
target             theta in [pi - 8 deg, pi + 8 deg], theta_dot in [-0.5, 0.5] rad/s. dm_control's
                   reward is 1 when the pole's vertical component cos(q) >= cos(8 deg) (no
                   velocity condition); we keep its angle tolerance and add |theta_dot| <= 0.5 so
                   that "in the target" means balanced, not passing through. Holding the edge
                   needs |u| = 4.9 sin(8 deg) = 0.68 N m < 1, so the whole target is holdable.
reward             -||((theta - pi) / (2.5 pi), theta_dot / 20)||_2 + 1 per step in the target
                   - 10 on a violation (the na_envs reward; ``suite_reward()`` gives dm_control's)
termination        leaving X (``terminate_on_violation``, default True); success only if
                   ``terminate_on_success`` (default False: reach-and-hold task)
=================  ==========================================================================

Rendering (``render_mode="rgb_array"``, 240 x 320) is ``physics.render`` with the suite's "fixed"
camera, offscreen: ``MUJOCO_GL`` is chosen as in :mod:`na_envs.leg` (egl, else osmesa) before
dm_control is first imported. dm_control and mujoco are imported only when this module is.
"""
from __future__ import annotations

import numpy as np

from .base import NAEnv, build_task
from .leg import _configure_offscreen_gl
from .task import Box

_configure_offscreen_gl()
from dm_control.suite import pendulum as _suite_pendulum  # noqa: E402  (after the GL backend)

DT = 0.02
STATE_LOW = np.array([-np.pi, -10.0])
STATE_HIGH = np.array([1.5 * np.pi, 10.0])
ANGLE_TOLERANCE = np.deg2rad(_suite_pendulum._ANGLE_BOUND)   # 8 deg, the suite's upright reward
SPEED_TOLERANCE = 0.5
DEFAULT_TARGET = ((np.pi - ANGLE_TOLERANCE, -SPEED_TOLERANCE), (np.pi + ANGLE_TOLERANCE, SPEED_TOLERANCE))
INITIAL_STATE = np.zeros(2)
INITIAL_BOX = Box([-0.1, -0.1], [0.1, 0.1])


def hinge_to_state(q: float, q_dot: float) -> np.ndarray:
    """[theta, theta_dot] of dm_control's hinge position/velocity (theta = q - pi)."""
    return np.array([q - np.pi, q_dot])


class SwingupEnv(NAEnv):
    """dm_control pendulum swing-up on dm_control's Physics (see module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, *, n_sub_steps: int = 1, initial_state=INITIAL_STATE, initial_box=None,
                 target=DEFAULT_TARGET, obstacles=(), terminate_on_success: bool = False,
                 terminate_on_violation: bool = True, success_reward: float = 1.0,
                 violation_penalty: float = 10.0, render_mode: str | None = None,
                 width: int = 320, height: int = 240):
        if isinstance(n_sub_steps, bool) or int(n_sub_steps) != n_sub_steps or n_sub_steps < 1:
            raise ValueError(f"n_sub_steps must be a positive integer, got {n_sub_steps!r}")
        self.n_sub_steps = int(n_sub_steps)
        self.physics = _suite_pendulum.Physics.from_xml_string(*_suite_pendulum.get_model_and_assets())
        h = float(self.physics.timestep())
        if abs(h - DT) > 1e-12:
            raise ValueError(f"dm_control pendulum timestep {h} != {DT}")
        ctrl_low, ctrl_high = self.physics.model.actuator_ctrlrange[0]
        task = build_task(
            "swingup", state_low=STATE_LOW, state_high=STATE_HIGH, action_low=[ctrl_low],
            action_high=[ctrl_high], dt=self.n_sub_steps * h, initial_state=initial_state,
            target=target, obstacles=obstacles, initial_box=initial_box,
            state_names=("theta", "theta_dot"), action_names=("torque",))
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / task.dt))}
        super().__init__(task, render_mode=render_mode, terminate_on_success=terminate_on_success,
                         terminate_on_violation=terminate_on_violation,
                         success_reward=success_reward, violation_penalty=violation_penalty)
        self._width, self._height = int(width), int(height)
        self._obs = None
        self._set_state(self._check_state(task.initial_state, "initial_state"))

    # ------------------------------------------------------------- state handling
    def _set_state(self, x):
        with self.physics.reset_context():
            self.physics.named.data.qpos["hinge"] = x[0] + np.pi
            self.physics.named.data.qvel["hinge"] = x[1]
        self._obs = np.array(x, dtype=np.float64)   # exact round trip of reset(options)

    def hinge(self) -> np.ndarray:
        """dm_control's [qpos, qvel] of the hinge."""
        return np.array([self.physics.named.data.qpos["hinge"][0],
                         self.physics.named.data.qvel["hinge"][0]], dtype=np.float64)

    def _get_state(self):
        if self._obs is None:
            self._obs = hinge_to_state(*self.hinge())
        return self._obs

    def _extra_info(self):
        return {"hinge": self.hinge()}

    def _advance(self, u):
        self.physics.set_control(u)
        self.physics.step(self.n_sub_steps)
        self._obs = None
        return {}

    def suite_reward(self) -> float:
        """dm_control's swingup reward of the current state: 1 if cos(q) >= cos(8 deg), else 0."""
        return float(self.physics.pole_vertical() >= _suite_pendulum._COSINE_BOUND)

    # ------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.physics.render(height=self._height, width=self._width, camera_id="fixed").copy()
