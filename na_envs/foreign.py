"""Environments of other simulators behind the na_envs conventions (:func:`na_envs.wrap`), with a
task each, registered so that ``evaluate.py --benchmark <name> --preset auto`` runs them (they
have no tuned preset). The state is the family's default (classic ``unwrapped.state``, MuJoCo and
dm_control ``[qpos, qvel]``); success is reaching the target and holding it to the last step
(``MountainCar``: reaching it).

* ``na_envs/WrappedPendulum-v0`` -- Gymnasium's ``Pendulum-v1`` (100 steps of 0.05 s): domain
  |angle from upright| <= 1 rad, |rate| <= 4; target |angle| <= 0.1, |rate| <= 0.5; start 0.3 rad
  at rest, then uniform in |angle|, |rate| <= 0.3.
* ``na_envs/WrappedInvertedPendulum-v0`` -- Gymnasium MuJoCo ``InvertedPendulum-v5`` (100 steps
  of 0.04 s; state cart x, pole angle, their speeds; force command in [-3, 3]): domain |x| <= 1
  (the rail), |angle| <= 0.2 rad (where the env ends the episode itself), |x_dot| <= 3,
  |rate| <= 5; target |x| <= 0.5, |angle| <= 0.05, |x_dot| <= 1, |rate| <= 0.5; start 0.1 rad at
  rest at x = 0, then uniform in every |coordinate| <= 0.1.
* ``na_envs/Reacher-v0`` -- Gymnasium MuJoCo ``Reacher-v5`` (100 steps of 0.02 s), a fixed
  target: the state is the arm's (shoulder and elbow angles, their speeds; ``get_state`` /
  ``set_state`` below), the goal body is put at the fingertip of the joint angles
  ``REACHER_GOAL`` = (0.8, 1.2) rad at every set state. Domain shoulder in [-0.5, 1.6], elbow in
  [-0.5, 2.0], speeds <= 6 rad/s; target the goal angles +- 0.1 rad, speeds <= 0.5; start
  |angles| <= 0.1 at rest (the env's own reset range).
* ``na_envs/PointMass-v0`` -- dm_control ``point_mass`` ``easy`` (300 steps of 0.02 s): domain
  |x|, |y| <= 0.29 (inside the walls), speeds <= 0.15 (the terminal speed at full input is 0.1);
  target |x|, |y| <= 0.02 (the suite's target radius is 0.015), speeds <= 0.05; start (0.2, 0.2)
  at rest, then uniform in |x|, |y| <= 0.25 at rest.
* ``na_envs/CartpoleBalance-v0`` -- dm_control ``cartpole`` ``balance`` (300 steps of 0.01 s):
  domain |x| <= 1.5 (the rail ends at 1.8), |angle| <= 0.5 rad, |x_dot| <= 3, |rate| <= 5;
  target |x| <= 0.5, |angle| <= 0.1, |x_dot| <= 1, |rate| <= 1; start 0.1 rad at rest, then
  |x| <= 0.2, |angle| <= 0.1, speeds <= 0.1.
* ``na_envs/CartpoleSwingup-v0`` -- dm_control ``cartpole`` ``swingup`` (1000 steps of 0.01 s;
  the pole starts hanging, angle pi): domain |x| <= 1.5, angle in [-0.6, pi + 1.0] (swinging up
  through decreasing angles, after one swing the other way: with pi + 0.7 the swing-up exists,
  but only with the pole on that wall, none with 2 % of each range to spare at 90 % of the
  force), |x_dot| <= 4, |rate| <= 10; target as
  balance's (|x| <= 0.5, |angle| <= 0.1, |x_dot| <= 1, |rate| <= 1); start hanging at rest at
  x = 0, then |x| <= 0.2, angle within 0.1 of pi, at rest. A non-monotone route: the force
  (at most about 1 g on the cart) must pump energy.
* ``na_envs/MountainCar-v0`` -- Gymnasium's ``MountainCarContinuous-v0`` (999 steps; the env has
  no time step, so dt = 1 step; state position, velocity): domain position in [-1.1, 0.5],
  |velocity| <= 0.06, kept inside where the env clips (the left wall at -1.2, where the velocity
  is reset to 0; the right end at 0.6; the speed limit 0.07): a clipped step is a jump the ReLU
  model would fit only with a large error, and eps is the largest one (with the env's own limits
  as the domain, eps in position was 0.054 against 0.0012 here); target position in [0.45, 0.5]
  (the env's goal), any speed in the domain; start at rest at -0.5, then uniform in [-0.6, -0.4]
  at rest (the env's own reset range). Success: reach the target (the env ends the episode
  there). A non-monotone route: the force (at most 0.0015 per step against gravity's 0.0025)
  must rock the car back and forth.

Each factory takes task overrides as keyword arguments (``build_task``'s, e.g. ``target=``).
gymnasium, MuJoCo and dm_control are imported when the env is made.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from .wrap import DMControlEnv, wrap

TASKS = {
    "WrappedPendulum": dict(
        state_low=[-1.0, -4.0], state_high=[1.0, 4.0], target=([-0.1, -0.5], [0.1, 0.5]),
        initial_state=[0.3, 0.0], initial_box=([-0.3, -0.3], [0.3, 0.3]),
        state_names=("angle", "rate"), action_names=("torque",)),
    "WrappedInvertedPendulum": dict(
        state_low=[-1.0, -0.2, -3.0, -5.0], state_high=[1.0, 0.2, 3.0, 5.0],
        target=([-0.5, -0.05, -1.0, -0.5], [0.5, 0.05, 1.0, 0.5]),
        initial_state=[0.0, 0.1, 0.0, 0.0],
        initial_box=([-0.1, -0.1, -0.1, -0.1], [0.1, 0.1, 0.1, 0.1]),
        state_names=("x", "angle", "x_dot", "angle_dot"), action_names=("force",)),
    "Reacher": dict(
        state_low=[-0.5, -0.5, -6.0, -6.0], state_high=[1.6, 2.0, 6.0, 6.0],
        target=([0.7, 1.1, -0.5, -0.5], [0.9, 1.3, 0.5, 0.5]),
        initial_state=[0.0, 0.0, 0.0, 0.0],
        initial_box=([-0.1, -0.1, 0.0, 0.0], [0.1, 0.1, 0.0, 0.0]),
        state_names=("shoulder", "elbow", "shoulder_dot", "elbow_dot"),
        action_names=("shoulder_torque", "elbow_torque")),
    "PointMass": dict(
        state_low=[-0.29, -0.29, -0.15, -0.15], state_high=[0.29, 0.29, 0.15, 0.15],
        target=([-0.02, -0.02, -0.05, -0.05], [0.02, 0.02, 0.05, 0.05]),
        initial_state=[0.2, 0.2, 0.0, 0.0],
        initial_box=([-0.25, -0.25, 0.0, 0.0], [0.25, 0.25, 0.0, 0.0]),
        state_names=("x", "y", "x_dot", "y_dot"), action_names=("force_x", "force_y")),
    "CartpoleBalance": dict(
        state_low=[-1.5, -0.5, -3.0, -5.0], state_high=[1.5, 0.5, 3.0, 5.0],
        target=([-0.5, -0.1, -1.0, -1.0], [0.5, 0.1, 1.0, 1.0]),
        initial_state=[0.0, 0.1, 0.0, 0.0],
        initial_box=([-0.2, -0.1, -0.1, -0.1], [0.2, 0.1, 0.1, 0.1]),
        state_names=("x", "angle", "x_dot", "angle_dot"), action_names=("force",)),
    "CartpoleSwingup": dict(
        state_low=[-1.5, -0.6, -4.0, -10.0], state_high=[1.5, np.pi + 1.0, 4.0, 10.0],
        target=([-0.5, -0.1, -1.0, -1.0], [0.5, 0.1, 1.0, 1.0]),
        initial_state=[0.0, np.pi, 0.0, 0.0],
        initial_box=([-0.2, np.pi - 0.1, 0.0, 0.0], [0.2, np.pi + 0.1, 0.0, 0.0]),
        state_names=("x", "angle", "x_dot", "angle_dot"), action_names=("force",)),
    "MountainCar": dict(
        state_low=[-1.1, -0.06], state_high=[0.5, 0.06], target=([0.45, -0.06], [0.5, 0.06]),
        dt=1.0, initial_state=[-0.5, 0.0], initial_box=([-0.6, 0.0], [-0.4, 0.0]),
        state_names=("position", "velocity"), action_names=("force",)),
}


#: Reacher-v5's fixed goal: joint angles (shoulder, elbow) whose fingertip the target is
REACHER_GOAL = (0.8, 1.2)
_REACHER_LINKS = (0.1, 0.11)       # shoulder to elbow, elbow to fingertip (reacher.xml)


def _reacher_state(env) -> np.ndarray:
    d = env.unwrapped.data
    return np.r_[d.qpos[:2], d.qvel[:2]]


def _set_reacher_state(env, x) -> None:
    """The arm at x = (angles, speeds); the goal body at the fingertip of REACHER_GOAL."""
    q1, q2 = REACHER_GOAL
    a, b = _REACHER_LINKS
    goal = [a * np.cos(q1) + b * np.cos(q1 + q2), a * np.sin(q1) + b * np.sin(q1 + q2)]
    env.unwrapped.set_state(np.r_[x[:2], goal], np.r_[x[2:4], 0.0, 0.0])


def _dm_control(domain: str, task: str) -> DMControlEnv:
    from dm_control import suite

    return DMControlEnv(suite.load(domain, task))


def wrapped_pendulum(**task):
    return wrap(gym.make("Pendulum-v1"), {**TASKS["WrappedPendulum"], **task})


def wrapped_inverted_pendulum(**task):
    return wrap(gym.make("InvertedPendulum-v5"), {**TASKS["WrappedInvertedPendulum"], **task})


def reacher(**task):
    return wrap(gym.make("Reacher-v5"), {**TASKS["Reacher"], **task}, get_state=_reacher_state,
                set_state=_set_reacher_state)


def point_mass(**task):
    return wrap(_dm_control("point_mass", "easy"), {**TASKS["PointMass"], **task})


def cartpole_balance(**task):
    return wrap(_dm_control("cartpole", "balance"), {**TASKS["CartpoleBalance"], **task})


def cartpole_swingup(**task):
    return wrap(_dm_control("cartpole", "swingup"), {**TASKS["CartpoleSwingup"], **task})


def mountain_car(**task):
    return wrap(gym.make("MountainCarContinuous-v0"), {**TASKS["MountainCar"], **task})


__all__ = ["TASKS", "REACHER_GOAL", "wrapped_pendulum", "wrapped_inverted_pendulum", "reacher",
           "point_mass", "cartpole_balance", "cartpole_swingup", "mountain_car"]
