"""Configuration of the abstraction agent, and its presets per benchmark.

``paper`` keeps the paper's sizes and training (section 6: Adam, lr 1e-3, batch 64, 200 epochs;
vehicle 1500 samples / 25 neurons, leg 8000 / 40, pendulum 1000 / 16). ``default`` is what we
measured to work better (see README, "Presets"); ``quick`` is a smoke-test size.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace


@dataclass
class AgentConfig:
    """Everything the abstraction agent's pipeline needs, as plain data (JSON round trip)."""

    # data
    samples: int = 1500
    data: str = "uniform"               # "uniform" (na_envs.data.sample_transitions) | "chirp" (leg)
    validation_fraction: float = 0.2    # held out for the error bound
    # model (agents.abstraction.model.ReLUModel)
    hidden: tuple = (25,)
    target: str = "delta"               # "next_state" | "delta" | "acceleration"
    train_preset: str = "default"       # "default" | "paper"
    train_options: dict = field(default_factory=dict)
    # error bound and tube
    error_bound: str = "heldout_max"    # which bound sets W (see agents.abstraction.error_bound)
    safety_factor: float = 1.5          # paper: tube radius 1.5 x max model error
    # abstraction
    refine_regions: bool = True         # cut cells along obstacle/target faces
    # planning
    planner: str = "exact"              # "exact" (Dijkstra) | "bco" (Alg. 1) | "none" (no cell
                                        # path: for tracking "target"/"trajectory", which use none)
    n_max: int = 1
    edge_cost: str = "geometric"        # "geometric" | "qp" (transition-QP optimal value)
    max_expansions: int = 20000
    # control (tube-MPC + minimax)
    horizon: int = 20
    q_weights: tuple = ()               # per state dim, relative to (domain range)^2; () -> ones
    r_weights: tuple = ()               # per input dim, relative to (input range)^2; () -> ones
    terminal_factor: float = 10.0       # P = terminal_factor x Q
    gain_q: tuple = ()                  # minimax Q (35); () -> Q of the MPC
    gain_r: tuple = ()                  # minimax R (35); () -> R of the MPC
    alpha: float = 0.9                  # discount of the game (35)
    gamma: float | None = None          # None: 1.5 x the smallest feasible (robust_gain)
    tracking: str = "waypoints"         # "waypoints" along the plan's free regions | "target" |
                                        # "trajectory" (agents.abstraction.trajectory)
    trajectory_horizon: int = 0         # N_T, steps of the optimised nominal ("trajectory" only)
    trajectory_input_margin: float = 0.1    # fraction of the input range left to the feedback
    trajectory_terminal_factor: float = 1e4  # P_T = factor x Q at step N_T (no hard terminal set)
    trajectory_iterations: int = 30     # QPs of the sequential-QP line search
    trajectory_tube: str = "stagewise"  # the nominal's tube: "stagewise" | "one_step" (re-solved
                                        # every step; TubeMPC)
    trajectory_samples: int = 0         # random piecewise-constant starts (0: u_ref held only)
    trajectory_pieces: int = 5          # pieces of a sampled start
    trajectory_keep: int = 4            # best sampled starts (by rollout cost) optimised
    trajectory_restart: bool = False    # fewer than `horizon` steps of the trajectory left outside
                                        # the target: optimise a new one from the state (else the
                                        # tube-MPC takes over when it is used up)
    reinit: str = "tube_exit"           # nominal restarts at the measured state: "tube_exit" | "always"
    tighten: str = "all"                # tube tightening of cell rows: "all" | "safety" (see tube_mpc)
    guard_obstacles: bool = True        # keep the bordering obstacle faces in the iteration's QPs
    qp_solver: str = "daqp"             # QP solver of the tube-MPC and the trajectory optimiser:
                                        # "daqp" (direct) or any qpsolvers one installed (qp.py;
                                        # benchmarks/control.py --solvers measures them)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        for k in ("q_weights", "r_weights", "gain_q", "gain_r"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "AgentConfig":
        d = dict(d)
        for k in ("hidden", "q_weights", "r_weights", "gain_q", "gain_r"):
            if k in d:
                d[k] = tuple(d[k])
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown agent config keys {sorted(unknown)}")
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)


_PAPER_TRAINING = dict(train_preset="paper")
# A stiff error feedback for the upright pendulum: the minimax gain must dominate the model's
# bias at the (unstable) 45-degree equilibrium, else the hold drifts out of the target.
# The vehicle's one-step model error is a large part of its step (0.05 m): the nominal restarts
# at the measured state every step (Chisci et al. 2001) and only the safety rows are tightened.
_VEHICLE_CONTROL = dict(q_weights=(1.0, 1.0, 0.01), horizon=20, reinit="always", tighten="safety")
# The leg's one-step velocity error (W) is of the order of what the torque limits can change in a
# step (about 0.01-0.03 m/s): as for the vehicle, the nominal restarts at the measured state every
# step and only the safety rows (domain walls) are tightened; else the stage-wise tube empties the
# tightened input box within 2 steps and every QP is infeasible.
_LEG_CONTROL = dict(tracking="target", horizon=20, reinit="always", tighten="safety")
_SWINGUP_CONTROL = dict(tracking="trajectory", trajectory_horizon=440, horizon=20,
                        q_weights=(1.0, 0.01), reinit="always", tighten="safety")
_PARKING_CONTROL = dict(tracking="trajectory", trajectory_horizon=60, trajectory_tube="one_step",
                        trajectory_restart=True,
                        q_weights=(1.0, 1.0, 0.1, 0.01), horizon=10, reinit="always",
                        tighten="safety", gain_r=(0.01, 0.4))
_PENDULUM_GAIN = dict(gain_q=(10.0, 0.01), gain_r=(0.001,), alpha=0.99)

PRESETS: dict[str, dict[str, AgentConfig]] = {
    "vehicle": {
        "paper": AgentConfig(samples=1500, hidden=(25,), target="next_state", **_PAPER_TRAINING,
                             **_VEHICLE_CONTROL),
        "default": AgentConfig(samples=1500, hidden=(25,), target="delta",
                               train_options={"epochs": 400, "batch_size": 64}, **_VEHICLE_CONTROL),
        "quick": AgentConfig(samples=1500, hidden=(25,), target="delta",
                             train_options={"epochs": 200, "batch_size": 64}, **_VEHICLE_CONTROL),
    },
    "pendulum": {
        "paper": AgentConfig(samples=1000, hidden=(16,), target="acceleration", **_PAPER_TRAINING,
                             tracking="target", horizon=20, q_weights=(1.0, 0.01), **_PENDULUM_GAIN),
        "default": AgentConfig(samples=1000, hidden=(16,), target="delta", tracking="target",
                               horizon=20, q_weights=(1.0, 0.01),
                               train_options={"epochs": 800, "batch_size": 32, "lr": 3e-3},
                               **_PENDULUM_GAIN),
        "quick": AgentConfig(samples=1000, hidden=(16,), target="delta", tracking="target",
                             horizon=15, q_weights=(1.0, 0.01),
                             train_options={"epochs": 400, "batch_size": 64},
                             **_PENDULUM_GAIN),
    },
    "leg": {
        # paper: the chirp identification of section 6.2 (from hanging rest: both knee branches).
        "paper": AgentConfig(samples=8000, data="chirp", hidden=(40,), target="acceleration",
                             **_PAPER_TRAINING, **_LEG_CONTROL),
        # default: uniform joint-state samples on the task's knee branch (na_envs.leg
        # JOINT_SAMPLING_BOX): the Cartesian dynamics are a function there (one branch, away from
        # the fold q2 = 0), so the model error - the tube's W - drops below the input authority.
        "default": AgentConfig(samples=8000, data="uniform", hidden=(40,), target="acceleration",
                               **_LEG_CONTROL),
        "quick": AgentConfig(samples=3000, data="uniform", hidden=(24,), target="acceleration",
                             train_options={"epochs": 1500}, **_LEG_CONTROL),
    },
    # highway-env parking (issue 8): 40/40 episodes over 20 seeds (README, "Simulators nobody
    # here wrote"). The target-tracking MPC stops in front of the spot or drives into a parked
    # car (16/40): the nominal is a 60-step (12 s) trajectory optimised from 500 sampled
    # piecewise-constant starts (the wide arc into the spot is not a local improvement of the
    # direct approach), re-solved at every step with a one-step tube (the stage-wise tube of the
    # car's position outgrows the lot over 60 steps), obstacle faces guarding its QPs.
    # No cell path (planner="none"): the trajectory follows none, and the A* search exhausts its
    # budget at 24 neurons and 10 obstacle boxes. 24 neurons: half the one-step error of 12; a
    # 100x costlier input in the minimax game (the default gain turns a heading error into a
    # 1.4 m/s speed tube within 5 steps).
    "parking": {
        "default": AgentConfig(samples=3000, hidden=(24,), target="delta", planner="none",
                               train_options={"epochs": 400, "batch_size": 64},
                               trajectory_samples=500, **_PARKING_CONTROL),
        "quick": AgentConfig(samples=3000, hidden=(24,), target="delta", planner="none",
                             train_options={"epochs": 200, "batch_size": 64},
                             trajectory_samples=200, **_PARKING_CONTROL),
    },
    # dm_control swing-up (issue 8): the receding-horizon MPC (20 steps) never pumps energy, so
    # the nominal is one optimised 440-step (8.8 s) motion, tracked with the minimax gains, then
    # the tube-MPC catches and holds (agents.abstraction.trajectory; README, "Swing-up").
    # 64 neurons: the 16 of the pendulum preset leave a one-step error of 0.066 rad/s, close to
    # the 0.08 rad/s the torque can change per step, and every QP is infeasible.
    "swingup": {
        "default": AgentConfig(samples=4000, hidden=(64,), target="acceleration", **_SWINGUP_CONTROL,
                               train_options={"epochs": 10000, "lr": 3e-3}, **_PENDULUM_GAIN),
        "quick": AgentConfig(samples=2000, hidden=(32,), target="acceleration", **_SWINGUP_CONTROL,
                             train_options={"epochs": 2000, "lr": 3e-3}, **_PENDULUM_GAIN),
    },
}


def preset(benchmark: str, name: str = "default", **overrides) -> AgentConfig:
    """The agent configuration of ``benchmark`` under preset ``name``, with ``overrides``."""
    if benchmark not in PRESETS:
        raise ValueError(f"no agent presets for benchmark {benchmark!r}; known: {sorted(PRESETS)}")
    if name not in PRESETS[benchmark]:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS[benchmark])}")
    return replace(PRESETS[benchmark][name], **overrides)
