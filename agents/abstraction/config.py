"""Configuration of the abstraction agent, in one section per stage of the pipeline, and its
presets per benchmark.

``AgentConfig`` has six sections -- ``data``, ``model``, ``error_bound``, ``cells``, ``planning``,
``control`` and ``trajectory`` -- each a small dataclass; every numeric threshold the pipeline uses
is a named field with a comment. ``AgentConfig.to_dict`` / ``from_dict`` give the JSON round trip
(``{"data": {...}, "model": {...}, ...}``); a flat dict as written by earlier versions of this
package (``{"samples": 1500, "horizon": 20, "trajectory_horizon": 0, ...}``) still loads, each flat
name mapped to its section by ``FLAT_NAMES``.

``preset(benchmark, name, **overrides)``: ``paper`` keeps the paper's sizes and training (section
6: Adam, lr 1e-3, batch 64, 200 epochs; vehicle 1500 samples / 25 neurons, leg 8000 / 40,
pendulum 1000 / 16). ``default`` is what we measured to work better (README, "Presets");
``quick`` is a smoke-test size. Overrides are flat names (``horizon=7``) or whole sections
(``control={"horizon": 7}``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields


@dataclass(frozen=True)
class DataConfig:
    samples: int = 1500
    source: str = "uniform"             # "uniform" (na_envs.data.sample_transitions; an env whose
                                        # state cannot be set explores instead) | "explore"
                                        # (na_envs.data.explore_transitions) | "chirp" (leg)
    validation_fraction: float = 0.2    # held out for the error bound
    explore_hold: int = 10              # exploration: an input is held 1..explore_hold steps
    coverage_bins: int = 4              # coverage report: grid intervals per dimension of D
    coverage_min_samples: int = 5       # coverage report: a grid cell with fewer is "sparse"


@dataclass(frozen=True)
class ModelConfig:
    """The ReLU model (agents.abstraction.model.training.ReLUModel)."""

    hidden: tuple = (25,)
    target: str = "delta"               # "next_state" | "delta" | "acceleration"
    train_preset: str = "default"       # "default" | "paper"
    train_options: dict = field(default_factory=dict)
    grow_rounds: int = 0                # learn again with 2 x samples and neurons while eps exceeds
                                        # the one-step input authority (agents.abstraction.identify)


@dataclass(frozen=True)
class ErrorBoundConfig:
    """The disturbance box W of the tube (agents.abstraction.model.error_bound)."""

    kind: str = "heldout_max"           # which bound sets W
    safety_factor: float = 1.5          # paper: tube radius 1.5 x max model error
    confidence_beta: float = 1e-3       # confidence 1 - beta of the held-out bound's statement
    closed_loop_rounds: int = 0         # rounds of closed-loop refinement (agent.refine_error_bound)
    closed_loop_episodes: int = 4       # episodes per round, from fresh starts


@dataclass(frozen=True)
class CellsConfig:
    refine_regions: bool = True         # cut cells along obstacle/target faces


@dataclass(frozen=True)
class PlanningConfig:
    planner: str = "exact"              # the plan the controller follows: "exact" (A*) |
                                        # "bco_guided" (Alg. 1's greedy step on d + V, V the exact
                                        # cost-to-go) | "bco" (Alg. 1 as printed) | "none" (no cell
                                        # path: for tracking "target"/"trajectory", which use none)
    n_max: int = 1
    edge_cost: str = "geometric"        # "geometric" | "qp" (transition-QP optimal value)
    max_expansions: int = 20000
    bco_max_steps: int = 1000           # step budget of Alg. 1 as printed
    compare: bool = False               # also make (and report) the other two planners' plans
    slice: str = "joint"                # "input": plan over the joint cells that meet the input
                                        # slab u_ref +- slice_width x range / 2 (their state
                                        # footprints at the holding input) | "joint": all cells
    slice_width: float = 1e-3           # the slab's width, a fraction of the input range
    heuristic: str = "box"              # A* heuristic of the geometric cost: "geodesic" (obstacle-
                                        # aware cost-to-go in the plane of the first two positions,
                                        # with the other positions' distance to the target; the box
                                        # distance where fewer than two coordinates are positions;
                                        # report["plan"]["heuristic"] names the one used) | "box"
                                        # (distance to the target box)
    candidates: str = "auto"            # moves of every planner: "auto" (facets for n_max = 1,
                                        # else flips) | "facets" | "flips"; multi-bit moves
                                        # certified free (CellLabels.segment_free)
    position_weight_ratio: float = 0.05  # state coordinates whose Q weight exceeds this fraction of
                                        # the largest are "positions": the geometric edge cost and
                                        # the waypoints measure and move those only
    waypoint_step: float | None = 0.02  # pursuit point of tracking="waypoints" (planning/route.py):
                                        # the route's polyline sampled every this fraction of each
                                        # position's range, the farthest sample in sight tracked;
                                        # None: always the next region's centre
    waypoint_clearance: float = 0.02    # samples moved this fraction of each position's range away
                                        # from the obstacles where there is room; in sight: the
                                        # segment misses the obstacles grown by half of it
    waypoint_reach: float = 0.15        # ... and the sample tracked lies within this fraction of
                                        # each position's range of the state (vehicle: 0.75 m, what
                                        # the 15-step horizon covers at full speed)


@dataclass(frozen=True)
class ControlConfig:
    """Tube-MPC + minimax gain (agents.abstraction.control)."""

    horizon: int = 20
    q_weights: tuple = ()               # per state dim, relative to (domain range)^2; () -> ones
    r_weights: tuple = ()               # per input dim, relative to (input range)^2; () -> ones
    input_weight_scale: float = 1e-2    # R = input_weight_scale x diag(r_weights / range^2)
    terminal_factor: float = 10.0       # P = terminal_factor x Q
    terminal_cost: str = "scaled"       # "scaled" (P above) | "lqr" (the target cell's infinite-
                                        # horizon LQR cost-to-go, agent._terminal_weight)
    gain_q: tuple = ()                  # minimax Q (35); () -> Q of the MPC
    gain_r: tuple = ()                  # minimax R (35); () -> R of the MPC
    alpha: float = 0.9                  # discount of the game (35)
    gamma: float | None = None          # None: 1.5 x the smallest feasible (robust_gain)
    tracking: str = "waypoints"         # "waypoints" along the plan's free regions | "target" |
                                        # "trajectory" (agents.abstraction.control.trajectory) |
                                        # "auto": "waypoints" (with a planner) or "target"
                                        # where it reaches the target on the model, else
                                        # "trajectory" with its horizon found
                                        # (agents.abstraction.identify)
    mode_iterations: int = 5            # most QPs of the mode-sequence iteration per step
                                        # (control/tube_mpc.py, solve_sequence; fewer are faster:
                                        # the leg's default preset 1, the pendulum's 2; on the
                                        # vehicle 2 held the tube on 99.84 % of the steps over 20
                                        # seeds, not 99.97 %, and its p99 rose 22.9 -> 29.2 ms:
                                        # docs/experiments.md)
    iteration_damping: float = 1.0      # the mode-sequence iteration's step toward each QP's
                                        # inputs from its second QP on (1: undamped; in (0, 1])
    warm_up: bool = True                # after learning, run the controller on the model from
                                        # the initial set: cells, gains and margins offline
                                        # (AbstractionAgent.warm_up)
    warm_up_runs: int = 0               # warm-up: runs more per start, disturbed in W (the
                                        # leg's preset: 4; docs/experiments.md)
    gc_freeze: bool = True              # at each episode start collect the cyclic garbage and
                                        # freeze the live objects (agents.abstraction.collector):
                                        # no step pays a collection over the cell complex and
                                        # the caches
    reinit: str = "tube_exit"           # nominal restarts at the measured state: "tube_exit" |
                                        # "always" | "cheaper" (also where that plan costs less;
                                        # control/controller.py)
    tube: str = "stagewise"             # the MPC's error sets: "stagewise" E_{i+1} = A_K E_i + W |
                                        # "one_step" E_i = W (reinit="always": certifies the next
                                        # step only; control/tube_mpc.py)
    tighten: str = "all"                # tube tightening: "all" | "safety" | "tube" (control.safety)
                                        # (agents.abstraction.control.safety)
    guard_obstacles: bool = True        # keep the bordering obstacle faces in every QP
    best_effort: bool = True            # no certified step: a tube-free QP with hard domain/guard
                                        # rows, else a stabilising gain (False: hold the last input)
    qp_solver: str = "daqp"             # QP solver of the tube-MPC and the trajectory optimiser:
                                        # "daqp" (direct) or any qpsolvers one installed (control/qp.py;
                                        # benchmarks/control.py --solvers measures them)


@dataclass(frozen=True)
class TrajectoryConfig:
    """The long optimised nominal of ``tracking="trajectory"``."""

    horizon: int = 0                    # N_T, steps of the optimised nominal
    input_margin: float = 0.1           # fraction of the input range left to the feedback
    terminal_factor: float = 1e4        # P_T = factor x Q at step N_T (no hard terminal set)
    iterations: int = 30                # QPs of the sequential-QP line search
    tube: str = "stagewise"             # the nominal's tube: "stagewise" | "one_step" (re-solved
                                        # every step; TubeMPC)
    samples: int = 0                    # random piecewise-constant starts (0: u_ref held only)
    pieces: int = 5                     # pieces of a sampled start
    keep: int = 4                       # best sampled starts (by rollout cost) optimised
    restart: bool = False               # fewer than control.horizon steps left outside the target:
                                        # optimise a new one from the state (else the tube-MPC
                                        # takes over when it is used up)
    wall_margin: float = 0.0            # the nominal keeps this fraction of each state's range
                                        # inside the domain walls (its QP's state box)
    route_cost_factor: float | None = None  # inside the tube, a re-solve costing over this times
                                        # the nominal's remaining J is refused (None: no such rule;
                                        # TrajectoryTracker.reoptimise)


SECTIONS = {"data": DataConfig, "model": ModelConfig, "error_bound": ErrorBoundConfig,
            "cells": CellsConfig, "planning": PlanningConfig, "control": ControlConfig,
            "trajectory": TrajectoryConfig}
_TUPLES = {("model", "hidden"), ("control", "q_weights"), ("control", "r_weights"),
           ("control", "gain_q"), ("control", "gain_r")}

# flat field names of earlier versions (and of preset overrides) -> (section, field)
FLAT_NAMES = {name: (sec, name) for sec, cls in SECTIONS.items() for name in
              (f.name for f in fields(cls)) if sec not in ("trajectory", "error_bound")}
FLAT_NAMES.update({"data": ("data", "source"), "error_bound": ("error_bound", "kind"),
                   "safety_factor": ("error_bound", "safety_factor")})
FLAT_NAMES.update({f"trajectory_{f.name}": ("trajectory", f.name) for f in fields(TrajectoryConfig)})
del FLAT_NAMES["source"]
# names that are both a section and an old flat field: a section when given a dict/section object
_AMBIGUOUS = {"data", "error_bound"}


@dataclass(frozen=True)
class AgentConfig:
    """Everything the abstraction agent's pipeline needs, as plain data (JSON round trip)."""

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    error_bound: ErrorBoundConfig = field(default_factory=ErrorBoundConfig)
    cells: CellsConfig = field(default_factory=CellsConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)

    def replace(self, **overrides) -> "AgentConfig":
        """A copy with ``overrides``: flat names (``horizon=7``, ``trajectory_horizon=60``) or
        sections (``control={"horizon": 7}`` or a ``ControlConfig``)."""
        sections = {s: asdict(getattr(self, s)) for s in SECTIONS}
        for name, value in overrides.items():
            if name in SECTIONS and (name not in _AMBIGUOUS or isinstance(value, (dict, SECTIONS[name]))):
                value = asdict(value) if isinstance(value, SECTIONS[name]) else dict(value)
                unknown = set(value) - set(sections[name])
                if unknown:
                    raise ValueError(f"unknown {name} config keys {sorted(unknown)}; known: "
                                     f"{sorted(sections[name])}")
                sections[name].update(value)
            elif name in FLAT_NAMES:
                sec, key = FLAT_NAMES[name]
                sections[sec][key] = value
            else:
                raise ValueError(f"unknown agent config key {name!r}; sections: {sorted(SECTIONS)}, "
                                 f"flat names: {sorted(FLAT_NAMES)}")
        return AgentConfig(**{s: SECTIONS[s](**_tuples(s, d)) for s, d in sections.items()})

    def to_dict(self) -> dict:
        out = {}
        for s in SECTIONS:
            d = asdict(getattr(self, s))
            out[s] = {k: list(v) if (s, k) in _TUPLES and isinstance(v, tuple) else v
                      for k, v in d.items()}
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "AgentConfig":
        """From :meth:`to_dict`'s nested form, or from an earlier version's flat dict (every key a
        flat name of ``FLAT_NAMES``; "data" and "error_bound" are sections when their value is a
        dict, else the old flat fields)."""
        return cls().replace(**dict(d))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)


def _tuples(section: str, d: dict) -> dict:
    return {k: tuple(v) if (section, k) in _TUPLES and isinstance(v, (list, tuple)) else v
            for k, v in d.items()}


def _config(**flat) -> AgentConfig:
    return AgentConfig().replace(**flat)


_PAPER_TRAINING = dict(train_preset="paper")
# A stiff error feedback for the upright pendulum: the minimax gain must dominate the model's
# bias at the (unstable) 45-degree equilibrium, else the hold drifts out of the target.
# The vehicle: the sound tube (tighten="tube": the network-deviation bound in W, no neuron facet
# tightened), re-solved from the measured state every step (Chisci et al. 2001); a failed re-solve
# keeps the last certified plan with K_e acting.  The error gain's input weight is 100 x the
# MPC's: the cheap-input gain (|K| ~ 4) swings the input so far across the neurons that the
# deviation bound triples the tube every step; 15 steps: 10 left a start standing still in its
# cell (a fixed point of the mode iteration), 20 outgrew the tube on a third of the steps.
# Its mode-sequence iteration undamped (control.iteration_damping = 1): damped by 1/2 it certified
# 99.2 % of the steps over 20 seeds (96.6 % undamped), but the 16-box layout's seed 4 then crawled
# 174 steps on shortened plans (42 % certified; undamped 100 %): the crawl moves between seeds
# rather than going away (docs/experiments.md).
_VEHICLE_CONTROL = dict(q_weights=(1.0, 1.0, 0.01), horizon=15, reinit="always", tighten="tube",
                        gain_r=(0.25, 0.25))
# Plans over the input slice with the geodesic heuristic (README, "Planning on obstacle fields"):
# over all joint cells A* exhausts its budget at 16 boxes, and a re-plan during an episode costs a
# whole search. The paper's BCO (Alg. 1) and guided BCO plan beside A* for the table (compare).
_VEHICLE_PLANNING = dict(slice="input", heuristic="geodesic", compare=True)
# The leg's one-step velocity error (W) is of the order of what the torque limits can change in a
# step (about 0.01-0.03 m/s): as for the vehicle, the nominal restarts at the measured state every
# step and only the safety rows (domain walls) are tightened; else the stage-wise tube empties the
# tightened input box within 2 steps and every QP is infeasible. What this certifies is the next
# step (x_bar_1 + W inside the tightened walls), so every later step keeps that one-step margin W
# (tube="one_step"): a stage-wise tube there certified nothing more, and where the cells' closed
# loop contracts slowly (rho(A - B K) 0.98) it outgrew the gap between the target and the domain
# wall within the horizon, leaving 88 % of one seed's steps on shortened horizons (20 seeds:
# 92.4 % certified with it, 99.6 % without; docs/experiments.md).
# warm-up runs disturbed in W: the leg's slow steps are cells met first in the real loop (p99 over
# 20 seeds 24.1 -> 15.0 ms; on the vehicle, whose slow steps are new mode sequences, no gain)
_LEG_CONTROL = dict(tracking="target", horizon=20, reinit="always", tighten="safety",
                    tube="one_step", warm_up_runs=4)
_SWINGUP_CONTROL = dict(tracking="trajectory", trajectory_horizon=440, horizon=20,
                        q_weights=(1.0, 0.01), reinit="always", tighten="safety")
# parking's slow steps are re-solves that meet cells first in the real loop (a cell's polytope
# and minimax gain): 4 warm-up runs disturbed in W meet most of them offline (about 6 s a seed;
# docs/experiments.md)
_PARKING_CONTROL = dict(tracking="trajectory", trajectory_horizon=60, trajectory_tube="one_step",
                        trajectory_restart=True, warm_up_runs=4,
                        q_weights=(1.0, 1.0, 0.1, 0.01), horizon=10, reinit="always",
                        tighten="safety", gain_r=(0.01, 0.4))
# the exact plan, for planner="exact" (the preset plans none): the input slice, every state
# coordinate in the edge cost, the speed included (the "parking" preset's comment)
_PARKING_PLANNING = dict(slice="input", heuristic="geodesic", position_weight_ratio=0.0)
_PENDULUM_GAIN = dict(gain_q=(10.0, 0.01), gain_r=(0.001,), alpha=0.99)

PRESETS: dict[str, dict[str, AgentConfig]] = {
    "vehicle": {
        "paper": _config(samples=1500, hidden=(25,), target="next_state", **_PAPER_TRAINING,
                         **_VEHICLE_CONTROL, **_VEHICLE_PLANNING),
        # eps refined on the closed loop's own transitions (agent.refine_error_bound): the
        # uniform held-out max covers 87-94 % of them, one refit 100 %; 8 episodes a round, not 4:
        # over 20 seeds the tube held in 99.97 % of steps, not 99.84 % (docs/experiments.md)
        "default": _config(samples=1500, hidden=(25,), target="delta",
                           train_options={"epochs": 400, "batch_size": 64}, **_VEHICLE_CONTROL,
                           **_VEHICLE_PLANNING,
                           error_bound={"closed_loop_rounds": 2, "closed_loop_episodes": 8}),
        "quick": _config(samples=1500, hidden=(25,), target="delta",
                         train_options={"epochs": 200, "batch_size": 64}, **_VEHICLE_CONTROL,
                         **_VEHICLE_PLANNING),
    },
    "pendulum": {
        "paper": _config(samples=1000, hidden=(16,), target="acceleration", **_PAPER_TRAINING,
                         tracking="target", horizon=20, q_weights=(1.0, 0.01), **_PENDULUM_GAIN),
        # the propagated nominal, re-initialised also where the plan from the measured state
        # costs less (reinit="cheaper"): with re-initialisation on tube exit alone (the paper's
        # scheme, kept in "paper" and "quick") the hold cycled out of the target in 37 of 240
        # episodes over 20 seeds, with it in 15 (240/240 success); re-solved every step, seed 9
        # stalled short of the target in 8 episodes (docs/experiments.md). Two QPs of the
        # mode-sequence iteration a step, not 5: over 20 seeds 1 episode left the target, not 15,
        # and the controller's p99 was 6.7 ms, not 8.2 (with 1: 15 left, 5.8 ms)
        "default": _config(samples=1000, hidden=(16,), target="delta", tracking="target",
                           horizon=20, q_weights=(1.0, 0.01), reinit="cheaper",
                           mode_iterations=2,
                           train_options={"epochs": 800, "batch_size": 32, "lr": 3e-3},
                           **_PENDULUM_GAIN),
        "quick": _config(samples=1000, hidden=(16,), target="delta", tracking="target",
                         horizon=15, q_weights=(1.0, 0.01),
                         train_options={"epochs": 400, "batch_size": 64},
                         **_PENDULUM_GAIN),
    },
    "leg": {
        # paper: the chirp identification of section 6.2 (from hanging rest: both knee branches).
        "paper": _config(samples=8000, data="chirp", hidden=(40,), target="acceleration",
                         **_PAPER_TRAINING, **_LEG_CONTROL),
        # default: uniform joint-state samples on the task's knee branch (na_envs.leg
        # JOINT_SAMPLING_BOX): the Cartesian dynamics are a function there (one branch, away from
        # the fold q2 = 0), so the model error - the tube's W - drops below the input authority.
        # One QP of the mode-sequence iteration a step (the iteration goes on across steps from
        # the last plan's inputs): over 20 seeds as certified and successful as with 5, the
        # controller's p99 8.8 ms, not 12.5 (docs/experiments.md)
        "default": _config(samples=8000, data="uniform", hidden=(40,), target="acceleration",
                           **{**_LEG_CONTROL, "mode_iterations": 1}),
        "quick": _config(samples=3000, data="uniform", hidden=(24,), target="acceleration",
                         train_options={"epochs": 1500}, **_LEG_CONTROL),
    },
    # highway-env parking (README, "Results"; docs/experiments.md, "Parking"). The target-tracking
    # MPC stops in front of the spot or drives into a parked car: the nominal is a 60-step (12 s)
    # trajectory optimised from 500 sampled piecewise-constant starts (the wide arc into the spot
    # is not a local improvement of the direct approach), re-solved at every step with a one-step
    # tube (the stage-wise tube of the car's position outgrows the lot over 60 steps), obstacle
    # faces guarding its QPs. No cell path (planner="none"): the trajectory follows none; tracking
    # the exact plan with the pursuit point parks 2 of 6 (docs/experiments.md). For that plan the
    # edge cost measures every state coordinate (_PARKING_PLANNING): with the speed left out, its
    # cells cost nothing to cross and A* exhausts its 20 000 expansions on seed 2 of 3; with it
    # A* reaches on seeds 0-5 in 5 600-15 200 expansions. 24 neurons: half the
    # one-step error of 12; a 100x costlier input in the minimax game (the default gain turns a
    # heading error into a 1.4 m/s speed tube within 5 steps).
    "parking": {
        "default": _config(samples=3000, hidden=(24,), target="delta", planner="none",
                           train_options={"epochs": 400, "batch_size": 64},
                           trajectory_samples=500, **_PARKING_CONTROL, **_PARKING_PLANNING),
        "quick": _config(samples=3000, hidden=(24,), target="delta", planner="none",
                         train_options={"epochs": 200, "batch_size": 64},
                         trajectory_samples=200, **_PARKING_CONTROL, **_PARKING_PLANNING),
    },
    # dm_control swing-up: the receding-horizon MPC (20 steps) never pumps energy, so the nominal
    # is one optimised 440-step (8.8 s) motion, tracked with the minimax gains, then the tube-MPC
    # catches and holds (agents.abstraction.control.trajectory; docs/experiments.md, "Swing-up").
    # 64 neurons: the 16 of the pendulum preset leave a one-step error of 0.066 rad/s, close to
    # the 0.08 rad/s the torque can change per step, and every QP is infeasible.
    "swingup": {
        "default": _config(samples=4000, hidden=(64,), target="acceleration", **_SWINGUP_CONTROL,
                           train_options={"epochs": 10000, "lr": 3e-3}, **_PENDULUM_GAIN),
        "quick": _config(samples=2000, hidden=(32,), target="acceleration", **_SWINGUP_CONTROL,
                         train_options={"epochs": 2000, "lr": 3e-3}, **_PENDULUM_GAIN),
    },
}


def preset(benchmark: str, name: str = "default", env_kwargs: dict | None = None,
           **overrides) -> AgentConfig:
    """The agent configuration of ``benchmark`` under preset ``name``, with ``overrides`` (flat
    names or sections, see :meth:`AgentConfig.replace`). ``name="auto"``: the automatic
    configuration (``agents.abstraction.auto``) of the benchmark's task, its env made with
    ``env_kwargs`` over the suite's; any benchmark of ``agents.suite.BENCHMARKS``. The tuned
    presets do not depend on the env, so they ignore ``env_kwargs``."""
    if name == "auto":
        from .auto import auto_config

        return auto_config(benchmark_task(benchmark, env_kwargs), **overrides)
    if benchmark not in PRESETS:
        raise ValueError(f"no agent presets for benchmark {benchmark!r}; known: {sorted(PRESETS)}")
    if name not in PRESETS[benchmark]:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS[benchmark])}")
    return PRESETS[benchmark][name].replace(**overrides)


def benchmark_task(benchmark: str, env_kwargs: dict | None = None):
    """The task of the suite's ``benchmark`` (``agents.suite``), its env made with ``env_kwargs``
    over the suite's own."""
    import gymnasium

    import na_envs  # noqa: F401  (registers the environments)
    from agents.suite import get_benchmark

    bench = get_benchmark(benchmark)
    env = gymnasium.make(bench.env_id, **{**bench.env_kwargs, **(env_kwargs or {})})
    try:
        return env.unwrapped.task
    finally:
        env.close()


__all__ = ["AgentConfig", "DataConfig", "ModelConfig", "ErrorBoundConfig", "CellsConfig",
           "PlanningConfig", "ControlConfig", "TrajectoryConfig", "PRESETS", "preset", "benchmark_task",
           "FLAT_NAMES"]
