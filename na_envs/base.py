"""Conventions shared by every na_envs environment (docs/interfaces.md, "Env conventions").

* ``reset(seed=..., options={"state": x})`` sets the exact state; a state of the wrong shape,
  with non-finite entries or outside the task's domain box raises ``ValueError`` naming it.
  Without options the state is drawn uniformly from ``task.initial_box`` (with ``self.np_random``)
  when there is one, else it is ``task.initial_state``.
* ``step(action)``: an action of the wrong size or with NaN/inf raises ``ValueError``; an action
  outside the action box is clipped to it and ``info["action_clipped"]`` is True.
* ``info`` always holds ``state`` (the full physical state), ``is_success`` (state inside the
  target region), ``constraint_violation`` (bool), ``violation`` (None, ``"collision"`` = inside
  an obstacle, ``"out_of_domain"`` = outside the domain box; out of domain wins when both),
  ``action_clipped`` and ``action_applied`` (the clipped action; None after reset).
* Reward (smooth, for RL baselines)::

      r = -|| w * (x - c) ||_2  +  success_reward * is_success  -  violation_penalty * violation

  with c the target's centre and w = 1 / (domain width) on the dimensions the target restricts
  (see :func:`na_envs.task.region_centre_and_weights`).
* Termination: on success if ``terminate_on_success``, on a violation if ``terminate_on_violation``.
  Truncation (``max_episode_steps``) comes from the registration's TimeLimit wrapper.
* The observation space is unbounded: the physical state can leave the task domain (that is a
  violation); the domain itself is ``task.state_low`` / ``task.state_high``.
* All randomness comes from ``self.np_random``.

The checks are functions of the task (:func:`check_task`, :func:`check_state`,
:func:`check_action`, :func:`classify`, :func:`step_info`), so that :func:`na_envs.wrap` applies
the same ones to a foreign Gymnasium env.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .task import Box, Task, as_region, region_centre_and_weights


def check_vector(value, size: int, name: str) -> np.ndarray:
    """``value`` as a float64 vector of length ``size``; ValueError (naming it) if it is not one
    or if it holds NaN/inf."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric, got {value!r}") from err
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN/inf: {arr}")
    return arr


def build_task(name: str, *, state_low, state_high, action_low, action_high, dt: float,
               initial_state, target, obstacles=(), initial_box=None,
               state_names=(), action_names=(), disturbance_bound=None) -> Task:
    """A :class:`Task` from user-level specifications (regions through :func:`as_region`)."""
    state_low = np.asarray(state_low, dtype=np.float64)
    state_high = np.asarray(state_high, dtype=np.float64)
    n = state_low.shape[0]
    initial_state = check_vector(initial_state, n, f"{name} initial_state")
    box = None if initial_box is None else as_region(initial_box, state_low, state_high, "initial_box")
    if box is not None and not isinstance(box, Box):
        raise ValueError(f"initial_box must be a box, got {initial_box!r}")
    if obstacles is None:
        obstacles = ()
    return Task(
        name=name, state_low=state_low, state_high=state_high,
        action_low=np.asarray(action_low, dtype=np.float64),
        action_high=np.asarray(action_high, dtype=np.float64), dt=float(dt),
        initial_state=initial_state, initial_box=box,
        target=as_region(target, state_low, state_high, "target"),
        obstacles=tuple(as_region(o, state_low, state_high, f"obstacle {i}") for i, o in enumerate(obstacles)),
        state_names=tuple(state_names), action_names=tuple(action_names),
        disturbance_bound=disturbance_bound)


def check_task(task: Task) -> None:
    """ValueError (naming the bad value) unless the task can be controlled as a benchmark: finite
    domain and input boxes with low < high, a target that meets the domain, an initial state (and
    initial box) inside the domain."""
    for name in ("state_low", "state_high", "action_low", "action_high"):
        value = getattr(task, name)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"task {task.name!r}: {name} must be finite, got {value}")
    for kind in ("state", "action"):
        low, high = getattr(task, f"{kind}_low"), getattr(task, f"{kind}_high")
        if np.any(low >= high):
            raise ValueError(f"task {task.name!r}: {kind}_low {low} must be below {kind}_high {high}")
    if isinstance(task.target, Box):
        if np.any(np.maximum(task.target.low, task.state_low) > np.minimum(task.target.high, task.state_high)):
            raise ValueError(f"task {task.name!r}: target [{task.target.low}, {task.target.high}] lies "
                             f"outside the domain [{task.state_low}, {task.state_high}]")
    else:
        try:
            region_centre_and_weights(task.target, task.state_low, task.state_high)
        except ValueError as err:
            raise ValueError(f"task {task.name!r}: target polytope lies outside the domain ({err})") from None
    box = task.initial_box
    if box is not None and not (task.state_box.contains(box.low) and task.state_box.contains(box.high)):
        raise ValueError(f"task {task.name!r}: initial_box [{box.low}, {box.high}] is not inside the "
                         f"domain [{task.state_low}, {task.state_high}]")
    check_state(task, task.initial_state, f"task {task.name!r} initial_state")


def check_state(task: Task, x, name: str = "state") -> np.ndarray:
    """Validated copy of a state of ``task``: shape (n,), finite, inside the domain box."""
    x = check_vector(x, task.n_state, name)
    if not task.state_box.contains(x):
        bad = np.flatnonzero((x < task.state_low) | (x > task.state_high))
        names = [task.state_names[i] if task.state_names else str(i) for i in bad]
        raise ValueError(
            f"{name} {x} is outside the domain [{task.state_low}, {task.state_high}] "
            f"in {', '.join(names)}")
    return x


def check_action(task: Task, action) -> tuple[np.ndarray, bool]:
    """(the action clipped to the input box, whether it was clipped); ValueError for an action of
    the wrong size or with NaN/inf."""
    m = task.n_action
    try:
        a = np.array(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"action must be numeric, got {action!r}") from err
    if a.size != m:
        raise ValueError(f"action must have {m} entries, got shape {a.shape}: {action!r}")
    a = a.reshape(m)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN/inf: {a}")
    u = np.clip(a, task.action_low, task.action_high)
    return u, bool(np.any(u != a))


def classify(task: Task, x: np.ndarray) -> tuple[bool, str | None]:
    """(is_success, violation kind) of a state: "out_of_domain" wins over "collision"."""
    if not task.state_box.contains(x):
        violation = "out_of_domain"
    elif any(o.contains(x) for o in task.obstacles):
        violation = "collision"
    else:
        violation = None
    return bool(task.target.contains(x)), violation


def step_info(task: Task, x: np.ndarray, u: np.ndarray | None, clipped: bool) -> dict[str, Any]:
    """The ``info`` keys every env gives (module docstring) for state x after applying u."""
    success, violation = classify(task, x)
    return {"state": x.copy(), "is_success": success,
            "constraint_violation": violation is not None, "violation": violation,
            "action_clipped": clipped, "action_applied": None if u is None else u.copy()}


class NAEnv(gym.Env):
    """Base class: validation, clipping, info, reward and termination; subclasses do physics.

    Subclasses set ``self.task`` (before calling ``super().__init__``) and implement
    ``_set_state(x)``, ``_get_state()``, ``_advance(u) -> dict`` (extra info of one control
    period) and ``render()``. They may override ``_check_state`` (extra validity conditions),
    ``_reset_from_options`` (extra option keys) and ``_extra_info()``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    #: option keys ``reset`` understands (subclasses extend)
    reset_option_keys: tuple[str, ...] = ("state",)
    #: ``reset(options={"state": x})`` works (the agents sample transitions through it)
    can_set_state = True

    def __init__(self, task: Task, *, render_mode: str | None = None,
                 terminate_on_success: bool = True, terminate_on_violation: bool = True,
                 success_reward: float = 10.0, violation_penalty: float = 10.0):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        check_task(task)
        self.task = task
        self.render_mode = render_mode
        self.terminate_on_success = bool(terminate_on_success)
        self.terminate_on_violation = bool(terminate_on_violation)
        self.success_reward = float(success_reward)
        self.violation_penalty = float(violation_penalty)
        n, m = task.n_state, task.n_action
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self.action_space = gym.spaces.Box(task.action_low, task.action_high, dtype=np.float64)
        self._domain = task.state_box
        self._reward_centre, self._reward_weights = region_centre_and_weights(
            task.target, task.state_low, task.state_high)

    # ----------------------------------------------------------------- validation
    def _check_state(self, x, name: str = "state") -> np.ndarray:
        """Validated copy of a state: shape (n,), finite, inside the domain box."""
        return check_state(self.task, x, name)

    def _check_action(self, action) -> tuple[np.ndarray, bool]:
        return check_action(self.task, action)

    # ----------------------------------------------------------------- hooks
    def _set_state(self, x: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _get_state(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _advance(self, u: np.ndarray) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _extra_info(self) -> dict[str, Any]:
        return {}

    def _reset_from_options(self, options: dict) -> bool:
        """Set the state from ``options``; False when no state option is present."""
        if options.get("state") is not None:
            self._set_state(self._check_state(options["state"], "options['state']"))
            return True
        return False

    def _reset_default(self) -> None:
        if self.task.initial_box is not None:
            self._set_state(self._check_state(self.task.initial_box.sample(self.np_random), "initial state"))
        else:
            self._set_state(self._check_state(self.task.initial_state, "initial_state"))

    def transition_sampling_options(self, rng: np.random.Generator) -> dict:
        """Reset options for one uniformly drawn transition start (used by
        :func:`na_envs.data.sample_transitions`): here, x uniform in the domain box."""
        return {"state": self._domain.sample(rng)}

    # ----------------------------------------------------------------- classification
    def classify(self, x: np.ndarray) -> tuple[bool, str | None]:
        """(is_success, violation kind) of a state."""
        return classify(self.task, x)

    def _info(self, u: np.ndarray | None, clipped: bool) -> dict[str, Any]:
        info = step_info(self.task, self._get_state(), u, clipped)
        info.update(self._extra_info())
        return info

    def reward(self, x: np.ndarray, success: bool, violated: bool) -> float:
        d = float(np.linalg.norm(self._reward_weights * (x - self._reward_centre)))
        return -d + self.success_reward * success - self.violation_penalty * violated

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - set(self.reset_option_keys)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {self.reset_option_keys}")
        if not self._reset_from_options(options):
            self._reset_default()
        self._on_reset()
        return self._get_state().copy(), self._info(None, False)

    def _on_reset(self) -> None:
        """Hook after the state is set (e.g. reset a render trace or a disturbance)."""

    def step(self, action):
        u, clipped = self._check_action(action)
        extra = self._advance(u)
        info = self._info(u, clipped)
        info.update(extra)
        x = info["state"]
        success, violated = info["is_success"], info["constraint_violation"]
        terminated = (self.terminate_on_success and success) or (self.terminate_on_violation and violated)
        return x.copy(), self.reward(x, success, violated), bool(terminated), False, info
