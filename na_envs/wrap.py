"""Any Gymnasium env with a Box action space behind the na_envs conventions: :func:`wrap`.

The agents need, from an env, its task (``env.unwrapped.task``), the state as the observation,
the ``info`` keys of :mod:`na_envs.base`, and -- to sample transitions uniformly over the domain --
``reset(options={"state": x})``. :class:`TaskWrapper` adds these to a foreign env:

* **task**: a :class:`~na_envs.task.Task`, or the keyword arguments of
  :func:`na_envs.base.build_task` (``state_low``, ``state_high``, ``target``, ``obstacles``,
  ``initial_box``, ...), where ``name``, ``action_low``/``action_high`` and ``dt`` default to the
  env's (its id, its action space, ``env.unwrapped.dt``) and ``initial_state`` to the centre of
  ``initial_box`` (else the state after the env's own reset). Checked by
  :func:`na_envs.base.check_task`, as every na_envs task is, and against the env: as many states
  as ``get_state`` reads, as many inputs as the action space has, the input box inside it.
* **state**: ``get_state(env) -> array`` and ``set_state(env, x)`` (``env`` = the env given to
  :func:`wrap`). ``None`` takes the family's default (:data:`FAMILIES`, the first that fits):

  ==============  ================================  ======================================
  family          state                             set by
  ==============  ================================  ======================================
  mujoco          ``[qpos, qvel]`` of               ``unwrapped.set_state(qpos, qvel)``
                  ``unwrapped.data`` (Gymnasium)
  dm_control      ``[qpos, qvel]`` of               ``physics.reset_context()``
                  ``unwrapped.physics``
                  (:class:`DMControlEnv`)
  classic         ``unwrapped.state``               assigning ``unwrapped.state``
  observation     the env's observation             cannot be set
  ==============  ================================  ======================================

  ``set_state=False``: never set the state (the agent then explores from the env's own resets,
  :func:`na_envs.data.explore_transitions`).

The wrapper's observation is the state (unbounded Box, float64); the env's own observation is in
``info["observation"]`` (None after a reset to a given state: the env did not observe it). The
reward is the env's. An episode ends when the env ends it, on a violation (leaving the domain or
entering an obstacle; ``terminate_on_violation``, default True) or on success
(``terminate_on_success``, default False: hold tasks). Actions are checked and clipped to the
task's input box as in :mod:`na_envs.base`. ``reset`` without a state option is the env's own.

``unwrapped`` is the wrapper itself: the agents and ``agents.evaluation`` read
``env.unwrapped.task`` and call ``env.unwrapped.reset/step``, as for na_envs' own envs; the foreign
env stays at ``.env``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from .base import build_task, check_action, check_state, check_task, step_info
from .task import Task, as_region


# ----------------------------------------------------------------------------- state families
def _is_mujoco(env) -> bool:
    base = env.unwrapped
    return hasattr(base, "set_state") and hasattr(getattr(base, "data", None), "qpos")


def mujoco_state(env) -> np.ndarray:
    data = env.unwrapped.data
    return np.concatenate([data.qpos, data.qvel])


def set_mujoco_state(env, x) -> None:
    nq = env.unwrapped.model.nq
    env.unwrapped.set_state(x[:nq], x[nq:])


def _is_dm_control(env) -> bool:
    return hasattr(getattr(env.unwrapped, "physics", None), "reset_context")


def physics_state(env) -> np.ndarray:
    data = env.unwrapped.physics.data
    return np.concatenate([data.qpos, data.qvel])


def set_physics_state(env, x) -> None:
    physics = env.unwrapped.physics
    nq = physics.model.nq
    with physics.reset_context():
        physics.data.qpos[:] = x[:nq]
        physics.data.qvel[:] = x[nq:]


def _is_classic(env) -> bool:
    return getattr(env.unwrapped, "state", None) is not None


def classic_state(env) -> np.ndarray:
    return np.array(env.unwrapped.state, dtype=np.float64)


def set_classic_state(env, x) -> None:
    env.unwrapped.state = np.array(x, dtype=np.float64)


#: (family, test, get_state, set_state), tried in order after the env's first reset
FAMILIES = (("mujoco", _is_mujoco, mujoco_state, set_mujoco_state),
            ("dm_control", _is_dm_control, physics_state, set_physics_state),
            ("classic", _is_classic, classic_state, set_classic_state))


# ----------------------------------------------------------------------------- the wrapper
class TaskWrapper(gym.Wrapper):
    """A foreign Gymnasium env with a task and a readable (optionally settable) state (module doc).
    ``reset`` options other than "state" go to the env."""

    def __init__(self, env: gym.Env, task, get_state: Callable | None = None,
                 set_state: Callable | None | bool = None, *, terminate_on_success: bool = False,
                 terminate_on_violation: bool = True, seed: int | None = None):
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"na_envs.wrap needs a 1-D Box action space, got {space!r}")
        super().__init__(env)
        obs, _ = env.reset(seed=seed)      # some envs (classic control) have no state before it
        self._obs = obs
        self.family, _, default_get, default_set = next(
            (family for family in FAMILIES if family[1](env)), ("observation", None, None, None))
        self._get_state = get_state or default_get
        self._state_source = "state read by get_state" if get_state else \
            ("observation" if default_get is None else f"{self.family} state")
        self._set_state = None if set_state is False else (set_state or default_set)
        x0 = self._read_state()
        self.task = self._as_task(task, x0)
        check_task(self.task)
        self._check_state_size(self.task.state_low, x0)
        self._check_action_box(space)
        self.terminate_on_success = bool(terminate_on_success)
        self.terminate_on_violation = bool(terminate_on_violation)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.task.n_state,),
                                                dtype=np.float64)
        self.action_space = gym.spaces.Box(self.task.action_low, self.task.action_high,
                                           dtype=np.float64)

    # ------------------------------------------------------------------ set-up
    def _as_task(self, task, x0: np.ndarray) -> Task:
        if isinstance(task, Task):
            return task
        if not isinstance(task, Mapping):
            raise ValueError(f"task must be a na_envs Task or a dict of build_task arguments, got {task!r}")
        spec = dict(task)
        if "state_low" not in spec or "state_high" not in spec or "target" not in spec:
            raise ValueError(f"task needs state_low, state_high and target, got keys {sorted(spec)}")
        self._check_state_size(spec["state_low"], x0)
        base, space = self.env.unwrapped, self.env.action_space
        spec.setdefault("name", self.env.spec.id if self.env.spec else type(base).__name__)
        spec.setdefault("action_low", space.low)
        spec.setdefault("action_high", space.high)
        if "dt" not in spec:
            if getattr(base, "dt", None) is None:
                raise ValueError(f"task needs dt: {type(base).__name__} has no dt attribute")
            spec["dt"] = base.dt
        if "initial_state" not in spec:
            box = spec.get("initial_box")
            spec["initial_state"] = x0 if box is None else \
                as_region(box, spec["state_low"], spec["state_high"], "initial_box").centre
        try:
            return build_task(**spec)
        except TypeError as err:      # an unknown or missing keyword
            raise ValueError(f"task: {err}") from None

    @staticmethod
    def _check_state_size(state_low, x0: np.ndarray) -> None:
        n = np.size(state_low)
        if n != x0.size:
            raise ValueError(f"the task has {n} states (state_low {state_low}) but the env's state "
                             f"has {x0.size}: {x0}")

    def _check_action_box(self, space: gym.spaces.Box) -> None:
        task = self.task
        if space.shape != (task.n_action,):
            raise ValueError(f"task {task.name!r} has {task.n_action} inputs (action_low "
                             f"{task.action_low}) but the env's action space has shape {space.shape}")
        tol = 1e-6 * np.maximum(1.0, np.abs(space.high - space.low))
        if np.any(task.action_low < space.low - tol) or np.any(task.action_high > space.high + tol):
            raise ValueError(f"task {task.name!r}: input box [{task.action_low}, {task.action_high}] "
                             f"is not inside the env's action space [{space.low}, {space.high}]")

    # ------------------------------------------------------------------ state
    @property
    def unwrapped(self) -> "TaskWrapper":
        """The wrapper itself: the env that has the task (module doc)."""
        return self

    @property
    def spec(self):
        """The spec ``gymnasium.make`` gave this env (``na_envs.foreign``'s registered ids), else
        the foreign env's."""
        return self.__dict__.get("_task_spec") or self.env.spec

    @spec.setter
    def spec(self, value) -> None:
        self.__dict__["_task_spec"] = value

    @property
    def can_set_state(self) -> bool:
        """Whether ``reset(options={"state": x})`` works."""
        return self._set_state is not None

    def _read_state(self) -> np.ndarray:
        raw = self._obs if self._get_state is None else self._get_state(self.env)
        source = self._state_source
        try:
            x = np.array(raw, dtype=np.float64).ravel()
        except (TypeError, ValueError) as err:
            raise ValueError(f"the env's {source} is not a numeric vector ({raw!r}): pass get_state") from err
        if not np.all(np.isfinite(x)):
            raise ValueError(f"the env's {source} contains NaN/inf: {x}")
        return x

    def state(self) -> np.ndarray:
        """The current state, checked (shape (n,), finite)."""
        x = self._read_state()
        if x.size != self.task.n_state:
            raise ValueError(f"the env's state has {x.size} entries, the task {self.task.n_state}: {x}")
        return x

    def transition_sampling_options(self, rng: np.random.Generator) -> dict:
        """Reset options for one transition start uniform in the domain (as :class:`NAEnv`)."""
        if not self.can_set_state:
            raise ValueError(f"{self.task.name}: the state cannot be set (no set_state), so "
                             "transitions cannot be sampled by reset-to-state")
        return {"state": self.task.state_box.sample(rng)}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = {} if options is None else dict(options)
        x_set = options.pop("state", None)
        if x_set is not None:
            if not self.can_set_state:
                raise ValueError(f"{self.task.name}: reset(options={{'state': ...}}) needs set_state "
                                 "(na_envs.wrap(env, task, set_state=...))")
            x_set = check_state(self.task, x_set, "options['state']")
        self._obs, info = self.env.reset(seed=seed, options=options or None)
        if x_set is not None:
            self._set_state(self.env, x_set)
            self._obs = None
        x = self.state()
        return x.copy(), {**info, "observation": self._obs, **step_info(self.task, x, None, False)}

    def step(self, action):
        u, clipped = check_action(self.task, action)
        self._obs, reward, terminated, truncated, info = self.env.step(
            u.astype(self.env.action_space.dtype))
        x = self.state()
        info = {**info, "observation": self._obs, **step_info(self.task, x, u, clipped)}
        terminated = bool(terminated) or (self.terminate_on_success and info["is_success"]) \
            or (self.terminate_on_violation and info["constraint_violation"])
        return x.copy(), float(reward), bool(terminated), bool(truncated), info


def wrap(env: gym.Env, task, get_state: Callable | None = None,
         set_state: Callable | None | bool = None, **kwargs: Any) -> TaskWrapper:
    """``env`` behind the na_envs conventions with ``task`` (module doc); ``kwargs``:
    ``terminate_on_success``, ``terminate_on_violation``, ``seed`` (of the first reset)."""
    return TaskWrapper(env, task, get_state, set_state, **kwargs)


# ----------------------------------------------------------------------------- dm_control
class DMControlEnv(gym.Env):
    """A dm_control environment (``dm_control.suite.load(...)``) as a Gymnasium env, for
    :func:`wrap`: the flattened observation, a Box action space from ``action_spec()``, reward
    ``timestep.reward``; an episode that ends with discount 0 is terminated, else truncated (the
    suite's time limit). ``reset(seed=s)`` reseeds the task's random state. ``physics`` and ``dt``
    (the control timestep) are the environment's."""

    def __init__(self, dm_env):
        self.dm_env = dm_env
        spec = dm_env.action_spec()
        self.action_space = gym.spaces.Box(np.broadcast_to(spec.minimum, spec.shape).astype(np.float64),
                                           np.broadcast_to(spec.maximum, spec.shape).astype(np.float64),
                                           dtype=np.float64)
        size = sum(int(np.prod(s.shape)) for s in dm_env.observation_spec().values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)
        self.dt = float(dm_env.control_timestep())

    @property
    def physics(self):
        return self.dm_env.physics

    @staticmethod
    def _flat(timestep) -> np.ndarray:
        return np.concatenate([np.ravel(v) for v in timestep.observation.values()]).astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.dm_env.task._random = np.random.RandomState(seed)
        return self._flat(self.dm_env.reset()), {}

    def step(self, action):
        ts = self.dm_env.step(action)
        last = ts.last()
        return (self._flat(ts), float(ts.reward or 0.0), bool(last and ts.discount == 0),
                bool(last and ts.discount != 0), {})
