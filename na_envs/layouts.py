"""Seeded obstacle layouts for the vehicle (eq. 53) and a planner-independent feasibility check.

``vehicle_layout(k, seed)`` returns ``Vehicle-v0`` keyword arguments ``{"obstacles": [...]}`` with
``k`` axis-aligned boxes over (x, y); ``maze_layout(seed)`` returns walls with one gap each. Both
keep the default initial state (-2, 0, 0) and target box [1.6, 2.2] x [-0.3, 0.3]. The output is
plain JSON, so it goes straight into ``evaluate.py --env-kwargs``::

    python evaluate.py --benchmark vehicle --env-kwargs "$(python -m na_envs.layouts 8 --seed 3)"
    python -m na_envs.layouts maze --seed 0

Every generated layout is checked by :func:`kinematic_search` -- a breadth-first search over a
fine (x, y, theta) grid with the true kinematics of eq. (53) (dt = 0.05 s), motion primitives
v in {-1, 1}, w in {-1, -0.5, 0, 0.5, 1} held for a few steps, violations tested at every sampled
state as the environment does (closed obstacles, theta within the domain). A found path is a real
input sequence (returned, replayable in the env); "not found" is relative to the grid. Layouts the
search cannot solve are redrawn (``attempt`` counts the draws). This module knows nothing of the
abstraction or its planners.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from .vehicle import DEFAULT_INITIAL_STATE, DEFAULT_TARGET, DT, STATE_HIGH, STATE_LOW, vehicle_step

LAYOUT_BOXES = (1, 2, 4, 8, 16)


def _box_gap(a, b) -> float:
    """Width of the widest axis-aligned corridor between two boxes ((lo, hi) pairs): the larger
    of the x and y gaps (negative when they overlap)."""
    (alo, ahi), (blo, bhi) = (np.asarray(a[0]), np.asarray(a[1])), (np.asarray(b[0]), np.asarray(b[1]))
    return float(np.max(np.maximum(blo - ahi, alo - bhi)))


def _as_kwargs(boxes) -> dict:
    return {"obstacles": [[[round(float(v), 3) for v in lo], [round(float(v), 3) for v in hi]]
                          for lo, hi in boxes]}


def _draw_boxes(k: int, rng: np.random.Generator, min_gap: float) -> list | None:
    """k boxes (module doc): box 0 straight ahead of the start, box 1 straight in front of the
    target, the rest uniform; every pair, the start and the target at least ``min_gap`` apart."""
    side_max = float(np.clip(1.8 / np.sqrt(k), 0.4, 0.9))
    x0 = np.asarray(DEFAULT_INITIAL_STATE[:2])
    target = (np.asarray(DEFAULT_TARGET[0]), np.asarray(DEFAULT_TARGET[1]))
    start = (x0 - 0.15, x0 + 0.15)
    boxes: list = []
    for i in range(k):
        for _ in range(2000):
            side = rng.uniform(0.2, side_max, 2)
            if i == 0:
                c = np.array([rng.uniform(-1.0, 0.6), rng.uniform(-0.2, 0.2)])
            elif i == 1:
                side[0] = min(side[0], 0.4)
                c = np.array([target[0][0] - min_gap - side[0] / 2, rng.uniform(-0.2, 0.2)])
            else:
                c = rng.uniform(STATE_LOW[:2] + 0.1 + side / 2, STATE_HIGH[:2] - 0.1 - side / 2)
            box = (c - side / 2, c + side / 2)
            if all(_box_gap(box, o) >= min_gap for o in [start, target, *boxes]):
                boxes.append(box)
                break
        else:
            return None
    return boxes


def _draw_maze(rng: np.random.Generator, walls: int = 3, thickness: float = 0.2,
               gap: float = 1.0) -> list:
    """``walls`` vertical walls between start and target, each with one gap, alternating sides."""
    boxes = []
    xs = np.linspace(-1.3, 0.9, walls)
    side = rng.choice([-1.0, 1.0])
    for j, x in enumerate(xs):
        c = side * (-1) ** j * rng.uniform(0.8, 1.4)
        lo_gap, hi_gap = c - gap / 2, c + gap / 2
        boxes.append(((x, STATE_LOW[1]), (x + thickness, lo_gap)))
        boxes.append(((x, hi_gap), (x + thickness, STATE_HIGH[1])))
    return [(np.asarray(a, float), np.asarray(b, float)) for a, b in boxes]


def vehicle_layout(k: int, seed: int = 0, *, min_gap: float = 0.6, check: bool = True,
                   max_attempts: int = 30) -> dict:
    """``Vehicle-v0`` kwargs with ``k`` >= 1 seeded boxes (module doc), kinematically feasible
    when ``check``. Returns ``{"obstacles": ..., "attempt": n, "check": kinematic_search(...)}``
    minus the last two keys for the env: use :func:`env_kwargs`."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"number of boxes k must be an int >= 1, got {k!r}")
    if min_gap <= 0:
        raise ValueError(f"min_gap must be > 0, got {min_gap!r}")
    return _feasible(lambda rng: _draw_boxes(int(k), rng, min_gap), seed, check, max_attempts,
                     f"{k} boxes")


def maze_layout(seed: int = 0, *, walls: int = 3, check: bool = True, max_attempts: int = 30) -> dict:
    """``Vehicle-v0`` kwargs of a maze: ``walls`` walls with one 1 m gap each (module doc)."""
    if not isinstance(walls, (int, np.integer)) or walls < 1:
        raise ValueError(f"walls must be an int >= 1, got {walls!r}")
    return _feasible(lambda rng: _draw_maze(rng, int(walls)), seed, check, max_attempts, "maze")


def _feasible(draw, seed: int, check: bool, max_attempts: int, what: str) -> dict:
    for attempt in range(max_attempts):
        boxes = draw(np.random.default_rng([int(seed), attempt]))
        if boxes is None:
            continue
        out = _as_kwargs(boxes)
        if not check:
            return {**out, "attempt": attempt, "check": None}
        result = kinematic_search(out["obstacles"])
        if result["feasible"]:
            return {**out, "attempt": attempt, "check": result}
    raise ValueError(f"no feasible {what} layout for seed {seed} in {max_attempts} draws")


def env_kwargs(layout: dict) -> dict:
    """The ``Vehicle-v0`` keyword arguments of a layout (its ``obstacles``)."""
    return {"obstacles": layout["obstacles"]}


def kinematic_search(obstacles, *, initial_state=DEFAULT_INITIAL_STATE, target=DEFAULT_TARGET,
                     resolution: float = 0.05, headings: int = 36, hold: int = 3,
                     margin: float = 0.0, max_levels: int = 400) -> dict:
    """Breadth-first search with the true kinematics (eq. 53) on an (x, y, theta) grid.

    Nodes are grid cells of size ``resolution`` x ``resolution`` x (pi / ``headings``), each keeping
    the first continuous state that reached it; an edge holds one primitive (v, w) for ``hold``
    steps of dt, every sampled state inside the domain X and outside every obstacle (closed boxes
    over (x, y), inflated by ``margin``). Returns ``feasible``, ``steps`` (env steps of the path),
    ``inputs`` (the input sequence, one per step), ``nodes`` (grid cells reached), ``seconds``.
    """
    t0 = time.perf_counter()
    obs = np.array([[*lo[:2], *hi[:2]] for lo, hi in obstacles], float).reshape(-1, 4)
    obs[:, :2] -= margin
    obs[:, 2:] += margin
    tlo, thi = np.asarray(target[0], float)[:2], np.asarray(target[1], float)[:2]
    prims = np.array([(v, w) for v in (1.0, -1.0) for w in (-1.0, -0.5, 0.0, 0.5, 1.0)])
    shape = (int(np.ceil((STATE_HIGH[0] - STATE_LOW[0]) / resolution)),
             int(np.ceil((STATE_HIGH[1] - STATE_LOW[1]) / resolution)), headings)
    scale = np.array([resolution, resolution, np.pi / headings])
    seen = np.zeros(shape, bool)

    def index(s):
        i = np.floor((s - STATE_LOW) / scale).astype(int)
        return np.minimum(np.maximum(i, 0), np.array(shape) - 1)

    def ok(s):
        inside = np.all((s >= STATE_LOW) & (s <= STATE_HIGH), axis=1)
        hit = np.zeros(len(s), bool)
        for b in obs:
            hit |= (s[:, 0] >= b[0]) & (s[:, 0] <= b[2]) & (s[:, 1] >= b[1]) & (s[:, 1] <= b[3])
        return inside & ~hit

    def in_target(s):
        return np.all((s[:, :2] >= tlo) & (s[:, :2] <= thi), axis=1)

    x0 = np.asarray(initial_state, float)[None]
    seen[tuple(index(x0).T)] = True
    states, parents = [x0], [np.array([-1])]
    prim_of = [np.array([-1])]
    frontier = x0
    for level in range(max_levels):
        n = len(frontier)
        s = np.repeat(frontier, len(prims), axis=0)
        u = np.tile(prims, (n, 1))
        alive = np.ones(len(s), bool)
        reached = np.full(len(s), -1)
        for step in range(hold):
            s = _vehicle_batch(s, u)
            alive &= ok(s)
            hit = alive & in_target(s) & (reached < 0)
            reached[hit] = step + 1
        done = np.flatnonzero(reached > 0)
        if done.size:
            j = int(done[0])
            inputs = [prims[j % len(prims)].tolist()] * int(reached[j])
            node, lev = j // len(prims), level
            while lev > 0:
                inputs = [prims[prim_of[lev][node]].tolist()] * hold + inputs
                node, lev = parents[lev][node], lev - 1
            return {"feasible": True, "steps": len(inputs), "inputs": inputs,
                    "nodes": int(seen.sum()), "seconds": time.perf_counter() - t0}
        idx = index(s)
        keep = alive & ~seen[tuple(idx.T)]
        cand = np.flatnonzero(keep)
        flat = np.ravel_multi_index(tuple(idx[cand].T), shape)
        _, first = np.unique(flat, return_index=True)
        cand = cand[first]
        if cand.size == 0:
            break
        seen[tuple(idx[cand].T)] = True
        frontier = s[cand]
        states.append(frontier)
        parents.append(cand // len(prims))
        prim_of.append(cand % len(prims))
    return {"feasible": False, "steps": None, "inputs": None, "nodes": int(seen.sum()),
            "seconds": time.perf_counter() - t0}


def _vehicle_batch(s: np.ndarray, u: np.ndarray, dt: float = DT) -> np.ndarray:
    """:func:`~na_envs.vehicle.vehicle_step` on rows (same formula, vectorised)."""
    phi = np.arctan(np.tan(u[:, 1]) / 2.0)
    out = np.empty_like(s)
    out[:, 0] = s[:, 0] + dt * u[:, 0] * np.cos(s[:, 2] + phi) / np.cos(phi)
    out[:, 1] = s[:, 1] + dt * u[:, 0] * np.sin(s[:, 2] + phi) / np.cos(phi)
    out[:, 2] = s[:, 2] + dt * u[:, 0] * np.tan(u[:, 1])
    return out


def replay(inputs, obstacles, *, initial_state=DEFAULT_INITIAL_STATE, target=DEFAULT_TARGET) -> bool:
    """Whether ``inputs`` drive eq. (53) from the initial state into the target without a
    violation (the check :func:`kinematic_search`'s answer must pass; uses ``vehicle_step``)."""
    x = np.asarray(initial_state, float)
    tlo, thi = np.asarray(target[0], float)[:2], np.asarray(target[1], float)[:2]
    for u in inputs:
        x = vehicle_step(x, np.asarray(u, float))
        if np.any(x < STATE_LOW) or np.any(x > STATE_HIGH):
            return False
        if any(np.all(x[:2] >= np.asarray(lo)[:2]) and np.all(x[:2] <= np.asarray(hi)[:2])
               for lo, hi in obstacles):
            return False
        if np.all(x[:2] >= tlo) and np.all(x[:2] <= thi):
            return True
    return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="print Vehicle-v0 env kwargs of a seeded layout")
    ap.add_argument("boxes", help="number of boxes (>= 1) or 'maze'")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    layout = maze_layout(args.seed) if args.boxes == "maze" else vehicle_layout(int(args.boxes), args.seed)
    print(json.dumps(env_kwargs(layout)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
