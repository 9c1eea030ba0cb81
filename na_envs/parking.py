"""highway-env's ``parking-v0`` behind the na_envs conventions (issue 8).

The physics is highway-env's own (1.12): its kinematic bicycle ``Vehicle.step`` (speed a state,
acceleration and front-wheel steering the inputs, 3 Euler substeps of 1/15 s per control period,
slip angle beta = arctan(tan(delta) / 2), heading rate v sin(beta) / (L / 2), L = 5 m), stepped
through ``highway_env``'s ``_simulate`` loop with its ``ContinuousAction`` mapping. We only fix the scene.

=================  ==========================================================================
id                 ``na_envs/Parking-v0`` (max_episode_steps 200 = 40 s)
observation        [x, y, heading, speed] (m, m, rad, m/s) of highway-env's ego vehicle, float64;
                   unbounded Box. The heading is highway-env's, never wrapped.
domain X           x in [-6, 5], y in [-1, 17], heading in [-0.5, 2.1], speed in [-2, 2]: the aisle
                   in front of the goal spot and the spot itself; the heading range holds the
                   whole manoeuvre (0 -> pi/2) with margins and no wrap-around (|heading| < pi)
action             u = [acceleration, steering] in [-5, 5] m/s^2 x [-pi/4, pi/4] rad (highway-env's
                   ContinuousAction ranges, physical units; mapped linearly to its [-1, 1]^2)
dt                 0.2 s = 1 / policy_frequency (5 Hz; simulation_frequency 15 Hz, 3 substeps)
initial state      (-4.5, 1.5, 0.0, 0.0): stopped in the aisle, facing +x; ``initial_box``
                   x +-0.5, y +-0.5, heading +-0.1 around it, speed 0
target             the goal spot ("a", "b", 7) (centre (2, 14), heading pi/2) as a box:
                   |x - 2| <= 0.5, |y - 14| <= 1.5, |heading - pi/2| <= 0.25, |speed| <= 1
obstacles          the two parked cars in the neighbouring spots ("a", "b", 6) and ("a", "b", 8)
                   (centres (-2, 14), (6, 14)) and highway-env's walls, as boxes of ego *centres*
                   (see :func:`centre_obstacles`): per heading slice the obstacle's bounding
                   box grown by the ego footprint's largest half-extents over that slice -
                   outside every box the ego's footprint cannot touch the obstacle. Slice edges
                   pi/2 - 0.9, - 0.6, - 0.3, + 0.3 (``HEADING_SLICES``): 0.3 rad slices over the
                   turn into the spot, where the footprint's x-extent changes fastest (2.7 m at
                   0.38 rad, 1.0 m at pi/2); below pi/2 - 0.9 it is within 0.2 m of its maximum
                   anyway. With the two edges pi/2 -+ 0.3 alone the box of headings below
                   pi/2 - 0.3 left the ego's centre a 0.6 m gap at the mouth of the spot (1.5 m
                   now for headings in [pi/2 - 0.6, pi/2 - 0.3]).
                   The walls (y = +-21, x = +-35) lie outside the default domain (leaving the
                   domain is a violation first), so the default task lists 10 boxes (2 cars x 5).
                   Box k is grown by ``face_margin`` x (k + 1) (1 mm / 1 mrad steps) so that no
                   two boxes share a face plane (see "Distinct faces" below)
reward             the na_envs reward (see :mod:`na_envs.base`) over (x, y, heading, speed)
termination        success; violation = highway-env's own collision test (the ego's footprint
                   intersects a parked car or a wall at any 1/15 s substep) OR the state in an
                   obstacle box OR leaving X
render             highway-env's own ``rgb_array`` (600 x 300 px, view centred on the ego, screen
                   y pointing down as in highway-env)
=================  ==========================================================================

highway-env configuration (``ParkingEnv.highway_config``) and why:

* ``vehicles_count`` 0, ``add_walls`` False and a fixed scene instead: highway-env's reset draws
  the ego heading and the goal spot at random; our ``_create_vehicles`` places the goal landmark
  and the parked cars (``Vehicle.make_on_lane(..., longitudinal=4, speed=0)``, as highway-env
  does) in fixed spots and the four walls of highway-env's 70 m x 42 m lot where highway-env puts
  them. Nothing in the scene uses a random generator, so every seed gives the same scene; the
  ego is placed exactly (position, heading, speed) on every reset, the parked cars are put back.
* ``policy_frequency`` 5, ``simulation_frequency`` 15: highway-env's defaults for parking.
* ``duration`` 1e9: truncation is the registration's TimeLimit (200 steps), not highway-env's.
* ``action``: ContinuousAction with explicit ranges (-5, 5) m/s^2 and (-pi/4, pi/4) rad.
* ``crash_physics`` (our kwarg, default False): the parked cars and walls are made non-solid, so
  highway-env still detects the intersection (its ``hit`` flag, which we read) but does not apply
  its crash response (impact displacement, forced braking), which would make the one-step
  dynamics discontinuous near obstacles and spoil the learned model. The episode ends on that
  violation anyway (``terminate_on_violation``). With ``crash_physics=True`` highway-env's
  collision response is kept and ``info["crashed"]`` is the ego's ``crashed`` flag.

Distinct faces: the agent's cell complex cuts D along every face plane of every region. Faces of
different boxes on one plane (the two cars are mirror images, and neighbouring heading slices
share their edge) make cells whose facet neighbour differs in several bits, which the planner's
facet walk (``agents.abstraction.planning.moves.candidate_cells``, n_max = 1) drops - the lot then looks
disconnected ("unreachable"). The growing margins keep every plane distinct; they only enlarge
the (already conservative) boxes.

``info`` adds ``crashed`` (highway-env collision during the step). A step is highway-env's
``AbstractEnv.step`` less its observation, reward and info (pandas-heavy and unused here): the
clock and ``_simulate`` (ContinuousAction.act, road.act, road.step with collision checks).

kwargs: ``initial_state``, ``initial_box``, ``state_low``/``state_high`` (domain),
``goal_spot`` and ``parked_spots`` (highway-env lane indices), ``target_tolerance`` (half-widths
in x, y, heading, speed), ``heading_slices`` (heading edges for the obstacle boxes),
``face_margin`` (m / rad, default 1e-3; 0 gives the tight boxes),
``crash_physics``, ``policy_frequency``, ``simulation_frequency``, ``terminate_on_success``,
``terminate_on_violation``, ``success_reward``, ``violation_penalty``, ``render_mode``
("rgb_array": highway-env's own renderer).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from highway_env.envs.parking_env import ParkingEnv as _HighwayParkingEnv
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle

from .base import NAEnv, build_task, check_vector
from .task import Box

ACCELERATION_RANGE = (-5.0, 5.0)
STEERING_RANGE = (-np.pi / 4, np.pi / 4)
STATE_LOW = np.array([-6.0, -1.0, -0.5, -2.0])
STATE_HIGH = np.array([5.0, 17.0, 2.1, 2.0])
DEFAULT_INITIAL_STATE = (-4.5, 1.5, 0.0, 0.0)
DEFAULT_INITIAL_BOX = ((-5.0, 1.0, -0.1, 0.0), (-4.0, 2.0, 0.1, 0.0))
GOAL_SPOT = ("a", "b", 7)
PARKED_SPOTS = (("a", "b", 6), ("a", "b", 8))
TARGET_TOLERANCE = (0.5, 1.5, 0.25, 1.0)
HEADING_SLICES = tuple(np.pi / 2 + d for d in (-0.9, -0.6, -0.3, 0.3))
#: obstacle box k (over all obstacles and heading slices) is grown by FACE_MARGIN * (k + 1)
FACE_MARGIN = 1e-3
#: highway-env's parking lot walls (ParkingEnv._create_vehicles): (centre, heading, length, width)
WALLS = tuple(((0.0, y), 0.0, 70.0, 1.0) for y in (-21.0, 21.0)) + \
    tuple(((x, 0.0), np.pi / 2, 42.0, 1.0) for x in (-35.0, 35.0))


# ------------------------------------------------------------------ geometry
def max_half_extents(length: float, width: float, lo: float, hi: float) -> tuple[float, float]:
    """Largest half-extents along x and y of a length x width rectangle over headings [lo, hi].

    Along x: ``f(t) = L/2 |cos t| + W/2 |sin t|`` (along y the same with t -> t - pi/2). f is
    smooth between multiples of pi/2 (where it has local minima), so its maximum is at an end of
    [lo, hi] or at a stationary point ``t = +-arctan(W / L) + k pi`` inside it.
    """
    if not lo <= hi:
        raise ValueError(f"heading interval [{lo}, {hi}] is empty")
    a, b = length / 2, width / 2
    crit = np.arctan2(b, a)
    ks = np.arange(np.floor(lo / np.pi) - 1, np.ceil(hi / np.pi) + 2)
    cand = np.concatenate([[lo, hi], crit + ks * np.pi, -crit + ks * np.pi,
                           np.pi / 2 - crit + ks * np.pi, np.pi / 2 + crit + ks * np.pi])
    t = cand[(cand >= lo) & (cand <= hi)]
    hx = a * np.abs(np.cos(t)) + b * np.abs(np.sin(t))
    hy = a * np.abs(np.sin(t)) + b * np.abs(np.cos(t))
    return float(hx.max()), float(hy.max())


def rectangle_aabb(centre, heading: float, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box (low, high) of a rectangle (highway-env's ``polygon``)."""
    hx, hy = max_half_extents(length, width, heading, heading)
    c = np.asarray(centre, dtype=np.float64)
    return c - [hx, hy], c + [hx, hy]


def centre_obstacles(aabb_low, aabb_high, ego_length: float, ego_width: float,
                     state_low, state_high, heading_edges=HEADING_SLICES,
                     margins=0.0) -> list[Box]:
    """Boxes of ego states (x, y, heading, speed, ...) whose footprint may touch an obstacle.

    The heading domain is cut at ``heading_edges``; slice k, [t0, t1], widened by its margin m_k
    (``margins``: one number, or one per slice) to [t0 - m_k, t1 + m_k], gives the obstacle's
    bounding box (``aabb_low``, ``aabb_high`` over (x, y)) grown by the ego's largest half-extents
    over the widened slice (:func:`max_half_extents`) plus m_k. Footprints that intersect have
    intersecting bounding boxes, so a state outside every box is collision-free (conservative;
    margins only grow the boxes). Boxes are clipped to the domain; those that miss it are left out.
    """
    state_low = np.asarray(state_low, dtype=np.float64)
    state_high = np.asarray(state_high, dtype=np.float64)
    edges = [state_low[2], *sorted(e for e in heading_edges if state_low[2] < e < state_high[2]),
             state_high[2]]
    margins = np.broadcast_to(np.asarray(margins, dtype=np.float64), (len(edges) - 1,))
    if np.any(margins < 0) or not np.all(np.isfinite(margins)):
        raise ValueError(f"margins must be finite and >= 0, got {margins}")
    boxes = []
    for (t0, t1), m in zip(zip(edges[:-1], edges[1:]), margins):
        t0, t1 = t0 - m, t1 + m
        hx, hy = max_half_extents(ego_length, ego_width, t0, t1)
        low = np.r_[np.asarray(aabb_low) - [hx + m, hy + m], t0, state_low[3:]]
        high = np.r_[np.asarray(aabb_high) + [hx + m, hy + m], t1, state_high[3:]]
        low, high = np.maximum(low, state_low), np.minimum(high, state_high)
        if np.all(low <= high):
            boxes.append(Box(low, high))
    return boxes


# ------------------------------------------------------------------ highway-env scene
N_SPOTS = 14   # highway-env's ParkingEnv._create_road default: 14 spots per row


def check_spot(spot, name: str) -> tuple:
    """A highway-env parking lane index ("a", "b", k) (row y > 0) or ("b", "c", k) (y < 0),
    0 <= k < 14; ValueError naming it otherwise."""
    try:
        a, b, k = spot
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a lane index (from, to, k), got {spot!r}") from err
    if (a, b) not in (("a", "b"), ("b", "c")) or isinstance(k, bool) or int(k) != k \
            or not 0 <= k < N_SPOTS:
        raise ValueError(f"{name} {spot!r} is not a parking spot: use ('a', 'b', k) or "
                         f"('b', 'c', k) with 0 <= k < {N_SPOTS}")
    return (a, b, int(k))
class _FixedParkingLot(_HighwayParkingEnv):
    """highway-env's ParkingEnv with a fixed scene (config keys ``na_goal_spot``,
    ``na_parked_spots``, ``na_walls``, ``na_solid_obstacles``)."""

    def _create_vehicles(self) -> None:
        cfg = self.config
        ego = self.action_type.vehicle_class(self.road, [0.0, 0.0], 0.0, 0.0)
        ego.color = VehicleGraphics.EGO_COLOR
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]
        lane = self.road.network.get_lane(tuple(cfg["na_goal_spot"]))
        ego.goal = Landmark(self.road, lane.position(lane.length / 2, 0), heading=lane.heading)
        self.road.objects.append(ego.goal)
        self.na_obstacles = []
        for spot in cfg["na_parked_spots"]:
            v = Vehicle.make_on_lane(self.road, tuple(spot), longitudinal=4.0, speed=0.0)
            v.solid = cfg["na_solid_obstacles"]
            v.check_collisions = False   # the ego checks against it; parked/wall pairs are skipped
            self.road.vehicles.append(v)
            self.na_obstacles.append(v)
        for centre, heading, length, width in cfg["na_walls"]:
            wall = Obstacle(self.road, list(centre), heading=heading)
            wall.LENGTH, wall.WIDTH = length, width
            wall.diagonal = np.hypot(length, width)
            wall.solid = cfg["na_solid_obstacles"]
            wall.check_collisions = False
            self.road.objects.append(wall)
            self.na_obstacles.append(wall)
        self.na_parked_poses = [(v.position.copy(), v.heading) for v in self.road.vehicles[1:]]


class ParkingEnv(NAEnv):
    """highway-env parking with a fixed scene behind the na_envs conventions (see module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, *, initial_state=DEFAULT_INITIAL_STATE, initial_box=DEFAULT_INITIAL_BOX,
                 state_low=STATE_LOW, state_high=STATE_HIGH, goal_spot=GOAL_SPOT,
                 parked_spots=PARKED_SPOTS, target_tolerance=TARGET_TOLERANCE,
                 heading_slices=HEADING_SLICES, face_margin: float = FACE_MARGIN,
                 crash_physics: bool = False,
                 policy_frequency: int = 5, simulation_frequency: int = 15,
                 terminate_on_success: bool = True, terminate_on_violation: bool = True,
                 success_reward: float = 10.0, violation_penalty: float = 10.0,
                 render_mode: str | None = None):
        for name, f in (("policy_frequency", policy_frequency), ("simulation_frequency", simulation_frequency)):
            if isinstance(f, bool) or int(f) != f or f < 1:
                raise ValueError(f"{name} must be a positive integer, got {f!r}")
        if simulation_frequency % policy_frequency:
            raise ValueError(f"simulation_frequency {simulation_frequency} must be a multiple of "
                             f"policy_frequency {policy_frequency}")
        state_low = check_vector(state_low, 4, "state_low")
        state_high = check_vector(state_high, 4, "state_high")
        if np.any(state_low >= state_high):
            raise ValueError(f"state_low {state_low} must be below state_high {state_high}")
        if state_high[2] - state_low[2] >= 2 * np.pi:
            raise ValueError(f"heading range [{state_low[2]}, {state_high[2]}] must be shorter than 2 pi")
        tol = check_vector(target_tolerance, 4, "target_tolerance")
        if np.any(tol <= 0):
            raise ValueError(f"target_tolerance must be positive, got {tol}")
        self.crash_physics = bool(crash_physics)
        self.highway_config = {
            "action": {"type": "ContinuousAction", "acceleration_range": ACCELERATION_RANGE,
                       "steering_range": STEERING_RANGE},
            "policy_frequency": int(policy_frequency), "simulation_frequency": int(simulation_frequency),
            "duration": 1e9, "vehicles_count": 0, "add_walls": False, "controlled_vehicles": 1,
            "na_goal_spot": goal_spot, "na_parked_spots": parked_spots,
            "na_walls": WALLS, "na_solid_obstacles": self.crash_physics,
        }
        goal_spot = check_spot(goal_spot, "goal_spot")
        parked_spots = tuple(check_spot(s, f"parked_spots[{i}]") for i, s in enumerate(parked_spots))
        if goal_spot in parked_spots:
            raise ValueError(f"goal_spot {goal_spot} is also a parked spot")
        self._hw = _FixedParkingLot(config=self.highway_config, render_mode=render_mode)
        self._hw.reset(seed=0)
        ego = self._hw.vehicle
        goal = ego.goal
        centre = np.r_[goal.position, goal.heading, 0.0]
        target = Box(centre - tol, centre + tol)
        if not (np.isfinite(face_margin) and face_margin >= 0):
            raise ValueError(f"face_margin must be finite and >= 0, got {face_margin!r}")
        obstacles = []
        n_slices = 1 + sum(state_low[2] < e < state_high[2] for e in heading_slices)
        for i, obj in enumerate(self._hw.na_obstacles):
            low, high = rectangle_aabb(obj.position, obj.heading, obj.LENGTH, obj.WIDTH)
            margins = face_margin * (1 + i * n_slices + np.arange(n_slices))  # all distinct
            obstacles += centre_obstacles(low, high, ego.LENGTH, ego.WIDTH, state_low, state_high,
                                          heading_slices, margins)
        task = build_task(
            "parking", state_low=state_low, state_high=state_high,
            action_low=[ACCELERATION_RANGE[0], STEERING_RANGE[0]],
            action_high=[ACCELERATION_RANGE[1], STEERING_RANGE[1]], dt=1.0 / policy_frequency,
            initial_state=initial_state, target=target, obstacles=obstacles,
            initial_box=initial_box, state_names=("x", "y", "heading", "speed"),
            action_names=("acceleration", "steering"))
        super().__init__(task, render_mode=render_mode, terminate_on_success=terminate_on_success,
                         terminate_on_violation=terminate_on_violation,
                         success_reward=success_reward, violation_penalty=violation_penalty)
        self.metadata = {**self.metadata, "render_fps": int(policy_frequency)}
        self._crashed = False
        self._set_state(self._check_state(task.initial_state, "initial_state"))

    # ----------------------------------------------------------------- physics hooks
    @property
    def highway_env(self) -> _HighwayParkingEnv:
        """The wrapped highway-env environment (its road, vehicles, config)."""
        return self._hw

    def _set_state(self, x):
        hw = self._hw
        for v, (pos, heading) in zip(hw.road.vehicles[1:], hw.na_parked_poses):
            v.position, v.heading, v.speed = pos.copy(), heading, 0.0
            v.crashed, v.impact, v.action = False, None, {"steering": 0.0, "acceleration": 0.0}
        ego = hw.vehicle
        ego.position = np.array(x[:2], dtype=np.float64)
        ego.heading, ego.speed = float(x[2]), float(x[3])
        ego.action = {"steering": 0.0, "acceleration": 0.0}
        ego.crashed, ego.impact = False, None
        ego.history.clear()
        ego.on_state_update()
        hw.time = hw.steps = 0
        hw.action_type.last_action = np.zeros(2)
        self._crashed = False

    def _get_state(self):
        ego = self._hw.vehicle
        return np.array([ego.position[0], ego.position[1], ego.heading, ego.speed], dtype=np.float64)

    def _advance(self, u):
        hw = self._hw
        for obj in hw.na_obstacles:
            obj.hit = False
        a = np.array([u[0] / ACCELERATION_RANGE[1], u[1] / STEERING_RANGE[1]])  # ranges symmetric
        # highway-env's AbstractEnv.step without its observation/reward/info (pandas-heavy, 60 % of
        # the time, and unused): the clock, then its _simulate loop (act, road.act, road.step).
        hw.time += 1 / hw.config["policy_frequency"]
        hw._simulate(a)
        hit = any(obj.hit for obj in hw.na_obstacles)
        self._crashed = bool(hit or hw.vehicle.crashed)
        return {"crashed": self._crashed}

    def _info(self, u, clipped):
        info = super()._info(u, clipped)
        if self._crashed and not info["constraint_violation"]:
            info["constraint_violation"], info["violation"] = True, "collision"
        info.setdefault("crashed", self._crashed)
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._hw.render()

    def close(self):
        self._hw.close()
        super().close()
