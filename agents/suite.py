"""The benchmark suite of section 6: which environment, which task kind, and the paper's figures.

Plain data shared by ``evaluate.py`` and the RL baselines, so that every agent runs on the same
environments, control periods and seeds.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Benchmark:
    """One benchmark: an environment id with its kwargs, and how an episode is judged."""

    name: str
    env_id: str
    env_kwargs: dict = field(default_factory=dict)
    success_kind: str = "reach"              # see agents.evaluation
    paper_table: dict = field(default_factory=dict)
    description: str = ""


# The paper's Tables 1-3 (section 6), copied as printed. Table 1's mean errors exceed some of
# its maxima (0.192 m > 0.171 m for dx): we reproduce the numbers as printed and say so.
PAPER_TABLE_1 = {  # vehicle: real minus nominal, max / variance / mean
    "dx": {"max": 0.171, "var": 0.049, "mean": 0.192, "unit": "m"},
    "dy": {"max": 0.132, "var": 0.061, "mean": 0.083, "unit": "m"},
    "dtheta": {"max": 0.112, "var": 0.054, "mean": 0.072, "unit": "rad"},
}
PAPER_TABLE_2 = {  # leg: joint-angle errors in degrees
    "q1": {"max": 7.34, "var": 0.043, "mean": 0.20, "unit": "deg"},
    "q2": {"max": 5.75, "var": 0.021, "mean": 0.15, "unit": "deg"},
}
PAPER_TABLE_3 = {  # pendulum: tube size / disturbance level -> angular error statistics
    "0.01": {"tube": "small", "mean": 0.35, "var": 0.04, "max": 0.82},
    "0.05": {"tube": "medium", "mean": 1.07, "var": 0.26, "max": 2.45},
    "0.1": {"tube": "large", "mean": 2.84, "var": 0.88, "max": 5.33},
}

PENDULUM_LEVELS = (0.01, 0.05, 0.10)
PENDULUM_DISTURBANCES = ("uniform", "bang_bang")

BENCHMARKS = {
    "vehicle": Benchmark(
        "vehicle", "na_envs/Vehicle-v0",
        {"initial_box": ((-2.2, -0.3, -0.2), (-1.8, 0.3, 0.2))}, "reach", PAPER_TABLE_1,
        "kinematic vehicle (eq. 53) around an obstacle to a target box"),
    "pendulum": Benchmark(
        "pendulum", "na_envs/InvertedPendulum-v0", {}, "reach_and_hold", PAPER_TABLE_3,
        "inverted pendulum (eq. 56 with friction) from 0 to 45 degrees under bounded disturbance"),
    "leg": Benchmark(
        "leg", "na_envs/Leg-v0", {}, "reach_and_hold", PAPER_TABLE_2,
        "MuJoCo double-pendulum leg, end-effector to a target box"),
    # third-party simulators (issue 8), opt-in: not in evaluate.py's "all"
    "parking": Benchmark(
        "parking", "na_envs/Parking-v0", {}, "reach", {},
        "highway-env parking: kinematic bicycle into a spot between two parked cars"),
    "swingup": Benchmark(
        "swingup", "na_envs/Swingup-v0",
        {"initial_box": ((-0.1, -0.1), (0.1, 0.1))}, "reach_and_hold", {},
        "dm_control pendulum swing-up (torque 20 % of gravity's): reach upright and hold"),
    # other simulators' envs through na_envs.wrap (na_envs.foreign): no tuned preset, so
    # evaluate.py runs them with --preset auto
    "wrapped_pendulum": Benchmark(
        "wrapped_pendulum", "na_envs/WrappedPendulum-v0", {}, "reach_and_hold", {},
        "Gymnasium Pendulum-v1: hold upright from tilts up to 0.3 rad"),
    "wrapped_inverted_pendulum": Benchmark(
        "wrapped_inverted_pendulum", "na_envs/WrappedInvertedPendulum-v0", {}, "reach_and_hold", {},
        "Gymnasium MuJoCo InvertedPendulum-v5: balance the pole near the rail's centre"),
    "reacher": Benchmark(
        "reacher", "na_envs/Reacher-v0", {}, "reach_and_hold", {},
        "Gymnasium MuJoCo Reacher-v5: the fingertip to a fixed target, held"),
    "point_mass": Benchmark(
        "point_mass", "na_envs/PointMass-v0", {}, "reach_and_hold", {},
        "dm_control point_mass easy: reach the centre and stay"),
    "cartpole_balance": Benchmark(
        "cartpole_balance", "na_envs/CartpoleBalance-v0", {}, "reach_and_hold", {},
        "dm_control cartpole balance: hold the pole upright, the cart near the centre"),
    "cartpole_swingup": Benchmark(
        "cartpole_swingup", "na_envs/CartpoleSwingup-v0", {}, "reach_and_hold", {},
        "dm_control cartpole swingup: swing the hanging pole up, then balance it"),
    "mountain_car": Benchmark(
        "mountain_car", "na_envs/MountainCar-v0", {}, "reach", {},
        "Gymnasium MountainCarContinuous-v0: rock the car up the right hill (energy to pump)"),
}

#: evaluate.py's "all": the paper's benchmarks (the others are opt-in by name)
PAPER_BENCHMARKS = ("pendulum", "vehicle", "leg")


def get_benchmark(name: str) -> Benchmark:
    """The benchmark called ``name``; a clear error for an unknown one."""
    try:
        return BENCHMARKS[name]
    except KeyError:
        raise ValueError(f"unknown benchmark {name!r}; choose from {sorted(BENCHMARKS)}") from None
