"""na_envs - Gymnasium environments of the neural-abstraction benchmarks (Farid & Jungers, sec. 6).

``import na_envs`` registers (namespace ``na_envs``)::

    na_envs/Vehicle-v0           kinematic vehicle, eq. (53)              max_episode_steps 400
    na_envs/InvertedPendulum-v0  inverted pendulum, eq. (56) + friction   max_episode_steps 300
    na_envs/Leg-v0               MuJoCo double-pendulum leg, eq. (54-55)  max_episode_steps 300
    na_envs/Parking-v0           highway-env parking (kinematic bicycle)  see na_envs.parking
    na_envs/Swingup-v0           dm_control pendulum swing-up (MuJoCo)    see na_envs.swingup
    na_envs/WrappedPendulum-v0, na_envs/WrappedInvertedPendulum-v0, na_envs/Reacher-v0,
    na_envs/PointMass-v0, na_envs/CartpoleBalance-v0, na_envs/CartpoleSwingup-v0,
    na_envs/MountainCar-v0
                                 other simulators' envs through na_envs.wrap, with a task each
                                 (na_envs.foreign: Gymnasium Pendulum-v1, InvertedPendulum-v5,
                                 Reacher-v5, dm_control point_mass easy, cartpole balance and swingup,
                                 MountainCarContinuous-v0)

so both ``gymnasium.make("na_envs/Vehicle-v0")`` (after ``import na_envs``) and
``gymnasium.make("na_envs:na_envs/Vehicle-v0")`` work; kwargs (and ``max_episode_steps``) go
through ``gymnasium.make``. Each unwrapped env has a ``task`` (:class:`na_envs.task.Task`).
``na_envs.wrap(env, task, get_state=None, set_state=None)`` puts any Gymnasium env with a Box
action space behind the same conventions (:mod:`na_envs.wrap`). The envs never import the agents. mujoco, highway-env and dm_control are imported only when
the env that needs them is made.
"""
from gymnasium.envs.registration import register, registry

from .task import Box, Polytope, Task
from .wrap import DMControlEnv, TaskWrapper, wrap

__all__ = ["Box", "Polytope", "Task", "ENV_IDS", "wrap", "TaskWrapper", "DMControlEnv"]

ENV_IDS = {
    "na_envs/Vehicle-v0": ("na_envs.vehicle:VehicleEnv", 400),
    "na_envs/InvertedPendulum-v0": ("na_envs.inverted_pendulum:InvertedPendulumEnv", 300),
    "na_envs/Leg-v0": ("na_envs.leg:LegEnv", 300),
    "na_envs/Parking-v0": ("na_envs.parking:ParkingEnv", 200),
    "na_envs/Swingup-v0": ("na_envs.swingup:SwingupEnv", 1000),
    "na_envs/WrappedPendulum-v0": ("na_envs.foreign:wrapped_pendulum", 100),
    "na_envs/WrappedInvertedPendulum-v0": ("na_envs.foreign:wrapped_inverted_pendulum", 100),
    "na_envs/Reacher-v0": ("na_envs.foreign:reacher", 100),
    "na_envs/PointMass-v0": ("na_envs.foreign:point_mass", 300),
    "na_envs/CartpoleBalance-v0": ("na_envs.foreign:cartpole_balance", 300),
    "na_envs/CartpoleSwingup-v0": ("na_envs.foreign:cartpole_swingup", 1000),
    "na_envs/MountainCar-v0": ("na_envs.foreign:mountain_car", 999),
}

for _env_id, (_entry_point, _steps) in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)
