"""The shared evaluation loop: every agent (abstraction or RL baseline) is run the same way.

An agent is anything with the stable-baselines3 signature
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.
Agents that keep a per-step record (the abstraction agent) expose ``episode_log()``; it is copied
into the episode record.

Success is defined per task kind and written into every record:

* ``"reach"`` (vehicle): the target region is entered with no constraint violation before it;
* ``"reach_and_hold"`` (pendulum, leg): the target is reached, the state is inside it at the last
  step, and no violation happened.

Success of a hold task looks at the last step only, so a hold that leaves the target and comes
back (a limit cycle around a target edge) succeeds where the last step falls inside. Every hold
record therefore also has ``hold_rate``: the fraction of the steps after the target was first
reached at which the state was inside it (None for reach tasks and episodes that never reach).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class EpisodeRecord:
    """What one episode produced: rates, effort, timing and the trajectory."""

    seed: int
    initial_state: list
    success: bool
    reached: bool
    final_in_target: bool
    violation: bool
    violation_steps: int
    violation_kinds: list
    steps: int
    first_violation_step: int | None
    time_to_target_s: float | None
    control_effort: float
    episode_return: float
    controller_ms: list = field(repr=False)
    states: np.ndarray = field(repr=False, default=None)
    actions: np.ndarray = field(repr=False, default=None)
    agent_log: list = field(repr=False, default_factory=list)
    start_ms: float | None = None      # the agent's start_episode (planning before step 1), if any
    hold_rate: float | None = None     # hold tasks: steps in the target after first reaching it

    def summary(self) -> dict:
        """JSON-able summary (no trajectories)."""
        return {
            "seed": self.seed,
            "initial_state": self.initial_state,
            "success": self.success,
            "reached": self.reached,
            "final_in_target": self.final_in_target,
            "violation": self.violation,
            "violation_steps": self.violation_steps,
            "violation_kinds": sorted(set(self.violation_kinds)),
            "steps": self.steps,
            "first_violation_step": self.first_violation_step,
            "first_violation_state": None if self.first_violation_step is None or self.states is None
            else [float(v) for v in self.states[self.first_violation_step]],
            "time_to_target_s": self.time_to_target_s,
            "control_effort": self.control_effort,
            "return": self.episode_return,
            "controller_ms_median": float(np.median(self.controller_ms)) if self.controller_ms else None,
            "start_ms": self.start_ms,
            "hold_rate": self.hold_rate,
            # the agent's per-step certification (abstraction agent; None for the RL baselines)
            "certified_step_rate": float(np.mean([bool(s["certified"]) for s in self.agent_log]))
            if self.agent_log and all("certified" in s for s in self.agent_log) else None,
        }


def initial_states(env, n: int, seed: int) -> list[np.ndarray]:
    """A fixed list of ``n`` initial states for ``seed``, the same for every agent.

    The task's default initial state comes first; when the task has an initial box, the others are
    drawn uniformly in it with a generator seeded by ``seed`` (else they repeat the default).
    """
    task = env.unwrapped.task
    rng = np.random.default_rng(seed)
    states = [np.asarray(task.initial_state, dtype=float)]
    box = getattr(task, "initial_box", None)
    for _ in range(n - 1):
        if box is None:
            states.append(states[0].copy())
        else:
            states.append(rng.uniform(box.low, box.high))
    return states


def run_episode(env, agent, seed: int, initial_state=None, success_kind: str = "reach",
                max_steps: int | None = None) -> EpisodeRecord:
    """Run one episode of ``agent`` on ``env`` from ``initial_state`` and record it."""
    if success_kind not in ("reach", "reach_and_hold"):
        raise ValueError(f"unknown success_kind {success_kind!r}")
    options = None if initial_state is None else {"state": np.asarray(initial_state, dtype=float)}
    obs, info = env.reset(seed=seed, options=options)
    # an agent that plans before its first step (AbstractionAgent.start_episode) does it here,
    # with the system at rest in its initial state: that time is no control step's
    start_ms = agent.start_episode(obs) if hasattr(agent, "start_episode") else None
    dt = float(env.unwrapped.task.dt)
    states, actions, ms = [np.asarray(info.get("state", obs), dtype=float)], [], []
    reached = violation = False
    first_violation_step = None
    violation_steps, kinds = 0, []
    time_to_target = None
    effort = ret = 0.0
    state, episode_start = None, True
    in_target = bool(info.get("is_success", False))
    steps = 0
    held = after = 0                    # steps in the target, steps after first reaching it
    while True:
        t0 = time.perf_counter()
        action, state = agent.predict(obs, state=state, episode_start=episode_start, deterministic=True)
        ms.append(1e3 * (time.perf_counter() - t0))
        episode_start = False
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        applied = np.asarray(info.get("action_applied", action), dtype=float)
        actions.append(applied)
        states.append(np.asarray(info.get("state", obs), dtype=float))
        effort += float(np.sum(applied ** 2))
        ret += float(reward)
        in_target = bool(info.get("is_success", False))
        if info.get("constraint_violation", False):
            violation = True
            violation_steps += 1
            kinds.append(str(info.get("violation")))
            if first_violation_step is None:
                first_violation_step = steps
        if reached:
            after += 1
            held += in_target
        if in_target and not reached:
            reached = first_violation_step is None
            if reached:
                time_to_target = steps * dt
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            break
    log = list(agent.episode_log()) if hasattr(agent, "episode_log") else []
    if success_kind == "reach":
        success = reached and not violation
    else:
        success = reached and in_target and not violation
    return EpisodeRecord(
        seed=seed, initial_state=[float(v) for v in states[0]], success=bool(success),
        reached=bool(reached), final_in_target=in_target, violation=violation,
        violation_steps=violation_steps, violation_kinds=kinds, steps=steps,
        first_violation_step=first_violation_step,
        time_to_target_s=time_to_target, control_effort=effort, episode_return=ret,
        controller_ms=ms, states=np.array(states), actions=np.array(actions), agent_log=log,
        start_ms=start_ms,
        hold_rate=held / after if success_kind == "reach_and_hold" and after else None)
