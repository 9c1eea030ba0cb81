"""Planar double-pendulum robot leg in MuJoCo (Farid & Jungers, section 6.2, eqs. 54-55).

Model ``assets/leg.xml``: hip at the origin, hinge joints q1 (hip) and q2 (knee) about the same
axis, angles from the downward vertical; L1 = 0.2 m, L2 = 0.172 m, point masses m1 = 0.211 kg at
the knee and m2 = 0.141 kg at the foot, joint damping 0.005 N m s/rad, gravity 9.8 m/s^2, no
contacts, timestep 1 ms (MuJoCo semi-implicit Euler). End effector, eq. (54), z_e pointing DOWN::

    x_e = L1 sin q1 + L2 sin(q1 + q2),   z_e = L1 cos q1 + L2 cos(q1 + q2)
    [xdot_e, zdot_e] = J(q) qdot,  J = [[L1 c1 + L2 c12, L2 c12], [-L1 s1 - L2 s12, -L2 s12]]

q = 0 hangs straight down: a stable equilibrium at x_e = 0, z_e = L1 + L2 = 0.372 m. Statics of a
constant torque tau (gravity balance): tau2 = m2 g L2 sin(q1 + q2),
tau1 = (m1 + m2) g L1 sin q1 + m2 g L2 sin(q1 + q2).

=================  ==========================================================================
id                 ``na_envs/Leg-v0`` (max_episode_steps 300 = 3 s at dt 10 ms)
observation        [x_e, z_e, xdot_e, zdot_e] (m, m/s), float64; unbounded Box;
                   info["joint_state"] = [q1, q2, q1dot, q2dot]
domain X           x_e in [-0.35, 0.35], z_e in [0.10, 0.38], xdot_e, zdot_e in [-3.5, 3.5]: it
                   holds the paper's chirp experiment (seeds 0-2: |x_e| <= 0.30, z_e >= 0.19,
                   |xdot_e| <= 2.2, |zdot_e| <= 1.1)
                   and the image of the joint sampling box below; leaving it is a violation.
                   Points with sqrt(x_e^2 + z_e^2) > 0.372 are in the box but unreachable.
action             torques [tau1, tau2] in [-0.15, 0.15] x [-0.06, 0.06] N m (twice the chirp
                   amplitudes; the model's ctrlrange); clipped
dt                 frame_skip * 1 ms; default frame_skip 10 -> 10 ms
initial state      released at rest with the knee bent: joint state (0.15, 0.3, 0, 0), observation
                   (0.1047, 0.3526, 0, 0) (``INITIAL_JOINT_STATE``); the hanging rest q = 0 is
                   reachable through ``reset(options={"joint_state": np.zeros(4)})``
target             box x_e in [-0.01, 0.01], z_e in [0.3634, 0.3714], xdot_e, zdot_e in
                   [-0.05, 0.05]: around the steady state of tau* = (-0.06, 0.04) N m, i.e.
                   q* = (-0.1455, +0.3146) rad, (x_e, z_e) = (0.0000, 0.3674) m; tau* is 40 / 67 %
                   of the limits. (Statically the holdable workspace is small: gravity
                   torques m g L are 0.69 / 0.24 N m against limits 0.15 / 0.06 N m.)
                   Why this task (and not the hanging rest to the steady state of (-0.08, 0),
                   q2* = 0.116, the first version): see "Cartesian state and knee branches".
reward             -||w * (x - c)||_2 + 1 per step in the target - 10 on a violation,
                   c the target centre, w = 1 / domain width
termination        leaving X (``terminate_on_violation``, default True); success only if
                   ``terminate_on_success`` (default False: reach-and-hold task)
=================  ==========================================================================

Cartesian state and knee branches: the observation is the image of the joint state under a
2-to-1 map (the knee bent either way gives the same foot point); the two branches meet at q2 = 0,
where J is singular (det J = -L1 L2 sin q2), e.g. at the hanging rest state.
``reset(options={"state": obs})`` solves the inverse kinematics on the branch q2 >= 0 (the target
lies on it), joint velocities by J^-1 (least squares at q2 = 0, where a radial velocity is not
attainable and raises ValueError). ``reset(options={"joint_state": [q1, q2, q1dot, q2dot]})``
sets the joint state exactly (its image must lie in X).

The end-effector dynamics Yddot = f(Y, Ydot, tau) of eq. (55) are a function only on one branch:
the mirror configuration (other knee sign, same foot point) accelerates differently, and near the
fold q2 = 0 the radial coordinate is quadratic in q2 (z_e ~ 0.372 - 0.046 q2^2). The paper's chirp
experiment starts from hanging rest and crosses q2 = 0 about 200 times in 80 s (half its samples
per branch, also with a bias torque on the knee: the resonant swing whips the knee over), so a
model learned from it averages both branches: held-out one-step velocity errors of 0.03-0.05 m/s
(1.5 x that is the tube's W) against about 0.01-0.03 m/s that the torque limits can change in one
10 ms step - no tube-MPC is feasible. Hence the task lies on the branch q2 > 0 with the knee bent
(start q2 = 0.3, target q2* = 0.31) and :func:`na_envs.data.sample_transitions` draws joint states
uniformly from ``JOINT_SAMPLING_BOX`` (q1 in [-0.35, 0.3], q2 in [0.1, 0.6] rad, q1dot in [-1, 1],
q2dot in [-2, 2] rad/s): that branch, at the task's speeds (the abstraction agent's "default" leg
preset learns from these; "paper" from the chirp). ``CHIRP_JOINT_BOX`` keeps the chirp data's joint
ranges (|q| <= 0.82, |q1dot| <= 4.2, |q2dot| <= 9.4, both branches).

Rendering (``render_mode="rgb_array"``, 240 x 320) is offscreen: ``MUJOCO_GL`` is set to "egl"
(or "osmesa" when only OSMesa is found) if unset before mujoco is first imported.
"""
from __future__ import annotations

import ctypes.util
import math
import os
import sys

import numpy as np

from assets import asset_path

from .base import NAEnv, build_task, check_vector
from .task import Box


def _configure_offscreen_gl() -> None:
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules:
        return
    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"


_configure_offscreen_gl()
import mujoco  # noqa: E402  (after choosing the GL backend)

L1, L2 = 0.2, 0.172
M1, M2 = 0.211, 0.141
G = 9.8
H = 0.001
STATE_LOW = np.array([-0.35, 0.10, -3.5, -3.5])
STATE_HIGH = np.array([0.35, 0.38, 3.5, 3.5])
ACTION_LOW = np.array([-0.15, -0.06])
ACTION_HIGH = np.array([0.15, 0.06])
HANGING_STATE = np.array([0.0, L1 + L2, 0.0, 0.0])
INITIAL_JOINT_STATE = np.array([0.15, 0.3, 0.0, 0.0])      # bent knee, at rest (released)
TARGET_TORQUE = np.array([-0.06, 0.04])
TARGET_HALFWIDTH = np.array([0.01, 0.004, 0.05, 0.05])
# Joint-state sampling box of sample_transitions: the task's knee branch q2 > 0, away from the
# fold q2 = 0 and at the speeds of the task (see module doc, "Cartesian state and knee branches").
JOINT_SAMPLING_BOX = Box(np.array([-0.35, 0.1, -1.0, -2.0]), np.array([0.3, 0.6, 1.0, 2.0]))
# The identification experiment's joint ranges (both branches), kept for reference.
CHIRP_JOINT_BOX = Box(np.array([-0.8, -0.8, -4.5, -9.0]), np.array([0.8, 0.8, 4.5, 9.0]))


def forward_kinematics(q) -> np.ndarray:
    """(x_e, z_e) of eq. (54) for joint angles q = (q1, q2); q of shape (2,) or (N, 2)."""
    q = np.asarray(q, dtype=np.float64)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([L1 * np.sin(q1) + L2 * np.sin(q12), L1 * np.cos(q1) + L2 * np.cos(q12)], axis=-1)


def jacobian(q) -> np.ndarray:
    """d(x_e, z_e)/dq of eq. (54); shape (2, 2) or (N, 2, 2)."""
    q = np.asarray(q, dtype=np.float64)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q12), np.sin(q12)
    return np.stack([np.stack([L1 * c1 + L2 * c12, L2 * c12], axis=-1),
                     np.stack([-L1 * s1 - L2 * s12, -L2 * s12], axis=-1)], axis=-2)


def end_effector_state(joint_state) -> np.ndarray:
    """[x_e, z_e, xdot_e, zdot_e] from [q1, q2, q1dot, q2dot] (shape (4,) or (N, 4))."""
    joint_state = np.asarray(joint_state, dtype=np.float64)
    if joint_state.shape == (4,):  # fast path for a single state (the env's step)
        q1, q2, w1, w2 = joint_state.tolist()
        s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
        return np.array([L1 * s1 + L2 * s12, L1 * c1 + L2 * c12,
                         (L1 * c1 + L2 * c12) * w1 + L2 * c12 * w2,
                         -(L1 * s1 + L2 * s12) * w1 - L2 * s12 * w2])
    q, qdot = joint_state[..., :2], joint_state[..., 2:]
    return np.concatenate([forward_kinematics(q), np.einsum("...ij,...j->...i", jacobian(q), qdot)], axis=-1)


def inverse_kinematics(state, tol: float = 1e-9) -> np.ndarray:
    """Joint state [q1, q2, q1dot, q2dot] (knee branch q2 >= 0) of an end-effector state.

    Raises ValueError if the point is out of reach or the velocity is not attainable there."""
    x, z, xd, zd = check_vector(state, 4, "end-effector state")
    r2 = x * x + z * z
    c2 = (r2 - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    if abs(c2) > 1 + tol:
        raise ValueError(f"end-effector point ({x}, {z}) is out of reach: distance {np.sqrt(r2):.6f} "
                         f"not in [{abs(L1 - L2)}, {L1 + L2}]")
    q2 = float(np.arccos(np.clip(c2, -1.0, 1.0)))
    q1 = float(np.arctan2(x, z) - np.arctan2(L2 * np.sin(q2), L1 + L2 * np.cos(q2)))
    J = jacobian([q1, q2])
    v = np.array([xd, zd])
    qdot, *_ = np.linalg.lstsq(J, v, rcond=None)
    if np.linalg.norm(J @ qdot - v) > tol * max(1.0, np.linalg.norm(v)):
        raise ValueError(f"end-effector velocity {v} is not attainable at the singular "
                         f"configuration q = ({q1}, {q2})")
    return np.array([q1, q2, *qdot])


def static_joint_angles(tau) -> np.ndarray:
    """Equilibrium joint angles (|q1|, |q1 + q2| < pi/2 branch) held by a constant torque tau."""
    tau1, tau2 = check_vector(tau, 2, "tau")
    s12 = tau2 / (M2 * G * L2)
    s1 = (tau1 - tau2) / ((M1 + M2) * G * L1)
    if abs(s12) > 1 or abs(s1) > 1:
        raise ValueError(f"torque {tau} cannot be held statically")
    q1 = np.arcsin(s1)
    return np.array([q1, np.arcsin(s12) - q1])



TARGET_JOINT_ANGLES = static_joint_angles(TARGET_TORQUE)
_TARGET_CENTRE = np.concatenate([forward_kinematics(TARGET_JOINT_ANGLES), np.zeros(2)])
DEFAULT_TARGET = (tuple(np.round(_TARGET_CENTRE - TARGET_HALFWIDTH, 4)),
                  tuple(np.round(_TARGET_CENTRE + TARGET_HALFWIDTH, 4)))
INITIAL_STATE = end_effector_state(INITIAL_JOINT_STATE)

class LegEnv(NAEnv):
    """MuJoCo double-pendulum leg, observed in end-effector coordinates (see module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}
    reset_option_keys = ("state", "joint_state")

    def __init__(self, *, frame_skip: int = 10, initial_state=INITIAL_STATE, target=DEFAULT_TARGET,
                 obstacles=(), terminate_on_success: bool = False,
                 terminate_on_violation: bool = True, success_reward: float = 1.0,
                 violation_penalty: float = 10.0, render_mode: str | None = None,
                 width: int = 320, height: int = 240):
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        self.frame_skip = int(frame_skip)
        self.model = mujoco.MjModel.from_xml_path(asset_path("leg.xml"))
        self.data = mujoco.MjData(self.model)
        if abs(self.model.opt.timestep - H) > 1e-12:
            raise ValueError(f"leg.xml timestep {self.model.opt.timestep} != {H}")
        task = build_task(
            "leg", state_low=STATE_LOW, state_high=STATE_HIGH, action_low=ACTION_LOW,
            action_high=ACTION_HIGH, dt=self.frame_skip * H, initial_state=initial_state,
            target=target, obstacles=obstacles, state_names=("x_e", "z_e", "xdot_e", "zdot_e"),
            action_names=("tau1", "tau2"))
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / task.dt))}
        super().__init__(task, render_mode=render_mode, terminate_on_success=terminate_on_success,
                         terminate_on_violation=terminate_on_violation,
                         success_reward=success_reward, violation_penalty=violation_penalty)
        self.params = {"L1": L1, "L2": L2, "m1": M1, "m2": M2, "g": G, "h": H,
                       "damping": self.model.dof_damping.copy()}
        if np.array_equal(task.initial_state, HANGING_STATE):
            self._initial_joint_state = np.zeros(4)
        elif np.array_equal(task.initial_state, INITIAL_STATE):
            self._initial_joint_state = INITIAL_JOINT_STATE.copy()
        else:
            self._initial_joint_state = inverse_kinematics(self._check_state(task.initial_state))
        centre = task.target.centre if isinstance(task.target, Box) else self._reward_centre
        self.model.site_pos[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "target")] = (
            centre[0], 0.0, -centre[1])
        self._width, self._height = int(width), int(height)
        self._renderer = None
        self._obs = None
        self._set_joint_state(self._initial_joint_state)

    # ------------------------------------------------------------- state handling
    def _set_joint_state(self, joint_state: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = joint_state[:2]
        self.data.qvel[:] = joint_state[2:]
        mujoco.mj_forward(self.model, self.data)
        self._obs = None

    def joint_state(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float64)

    def _set_state(self, x):
        self._set_joint_state(inverse_kinematics(x))

    def _get_state(self):
        if self._obs is None:  # cached until the joint state changes
            self._obs = end_effector_state(self.joint_state())
        return self._obs

    def _check_joint_state(self, joint_state, name: str) -> np.ndarray:
        joint_state = check_vector(joint_state, 4, name)
        obs = end_effector_state(joint_state)
        if not self._domain.contains(obs):
            self._check_state(obs, f"end-effector state of {name} {joint_state}")
        return joint_state

    def _reset_from_options(self, options):
        if options.get("state") is not None and options.get("joint_state") is not None:
            raise ValueError("give either options['state'] or options['joint_state'], not both")
        if options.get("joint_state") is not None:
            self._set_joint_state(self._check_joint_state(options["joint_state"], "options['joint_state']"))
            return True
        return super()._reset_from_options(options)

    def _reset_default(self):
        self._set_joint_state(self._initial_joint_state)

    def transition_sampling_options(self, rng):
        """Joint state uniform in ``JOINT_SAMPLING_BOX`` (see module doc)."""
        return {"joint_state": JOINT_SAMPLING_BOX.sample(rng)}

    def _extra_info(self):
        return {"joint_state": self.joint_state()}

    def _advance(self, u):
        self.data.ctrl[:] = u
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._obs = None
        return {}

    # ------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self._height, self._width)
        self._renderer.update_scene(self.data, camera="side")
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
