"""Exact planning on the lazy cell graph: Dijkstra / A* (the optimum of Def. 15) and the
backward cost-to-go (a feedback plan, DESIGN.md "Planning")."""
from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Collection, Iterable


from .moves import as_predicate, candidate_cells, resolve_cell
from .plan import (STATUS_BUDGET, STATUS_REACHED, STATUS_UNREACHABLE, Plan, _check_start, _decode_float,
                   _encode_float, _Meter)


def _search(complex_, cost, targets, barrier, candidates, n_max):
    """What both searches start from: the candidate mode, the cost meter, the target and barrier
    predicates, "free" (multi-bit moves only via free cells) and the neighbour memo."""
    is_barrier = as_predicate(barrier, "barrier")
    return (_default_mode(candidates, n_max), _Meter(complex_, cost), as_predicate(targets, "targets"),
            is_barrier, lambda c: not is_barrier(c), {})


def _default_mode(candidates: str, n_max: int) -> str:
    if candidates == "auto":
        return "facets" if n_max == 1 else "flips"
    return candidates


def shortest_path(
    complex_: Any,
    start: Any,
    targets: Any,
    barrier: Any = None,
    cost: Callable | None = None,
    n_max: int = 1,
    heuristic: Callable[[Any], float] | None = None,
    *,
    max_expansions: int | None = None,
    candidates: str = "auto",
    barrier_key: Callable[[str], bool] | None = None,
    certify: Callable[[Any, Any], bool] | None = None,
) -> Plan:
    """Dijkstra (A* with ``heuristic``) over the lazily built cell graph: the optimum of Def. 15.

    Edges S_m -> S_n are the candidates BCO weighs (non-empty, non-barrier, within ``n_max``
    flipped bits, finite cost). ``candidates="auto"`` uses facet neighbours for ``n_max`` = 1 and
    all flips otherwise (see module doc). ``heuristic(cell)`` must be admissible (a lower bound on
    the cost-to-go) for the result to be optimal; consistent to expand each cell once. A target is
    recognised when it is popped, so the returned cost is the minimum. Statuses: "reached",
    "unreachable" (every reachable cell explored), "budget exhausted" (``max_expansions`` hit).
    ``barrier_key``: as in :func:`bco_plan` (saves building barrier cells; same plan).
    ``certify``: the certificate of multi-bit moves (:func:`.moves.candidate_cells`); pass the
    same ``candidates`` and ``certify`` as to :func:`bco_plan` to compare like with like. Among
    equal f = g + h the deeper cell (larger g) is expanded first: with a tight heuristic that
    avoids expanding a whole plateau of ties.
    """
    if cost is None:
        raise ValueError("shortest_path needs a transition cost cost(from_cell, to_cell)")
    if max_expansions is not None and max_expansions < 1:
        raise ValueError(f"max_expansions must be >= 1 or None, got {max_expansions!r}")
    mode, meter, is_target, is_barrier, free, memo = _search(complex_, cost, targets, barrier,
                                                             candidates, n_max)
    start_cell = resolve_cell(complex_, start)
    _check_start(start_cell, is_barrier)
    h = (lambda c: 0.0) if heuristic is None else (lambda c: float(heuristic(c)))
    method = "dijkstra" if heuristic is None else "astar"

    g = {start_cell.key: 0.0}
    parent: dict[str, tuple[str, float] | None] = {start_cell.key: None}
    cells = {start_cell.key: start_cell}
    closed: set[str] = set()
    tie = itertools.count()
    heap = [(h(start_cell), 0.0, next(tie), start_cell.key)]
    expanded = 0
    while heap:
        _, _, _, key = heapq.heappop(heap)
        if key in closed:
            continue
        closed.add(key)
        cell = cells[key]
        if is_target(cell):
            keys, costs = [], []
            k: str | None = key
            while k is not None:
                keys.append(k)
                step = parent[k]
                if step is not None:
                    costs.append(step[1])
                k = None if step is None else step[0]
            keys.reverse()
            costs.reverse()
            plan = Plan(keys, costs, float(g[key]), STATUS_REACHED,
                        f"optimal path of {len(costs)} moves; {expanded} cells expanded",
                        expanded=expanded, method=method, n_max=n_max, cells=[cells[k] for k in keys])
            return meter.fill(plan)
        if max_expansions is not None and expanded >= max_expansions:
            return meter.fill(Plan([start_cell.key], [], math.inf, STATUS_BUDGET,
                                   f"no target within max_expansions={max_expansions}",
                                   expanded=expanded, method=method, n_max=n_max, cells=[start_cell]))
        expanded += 1
        for nb in candidate_cells(complex_, cell, n_max, mode, free, memo, barrier_key, certify):
            if nb.key in closed or is_barrier(nb):
                continue
            c = meter(cell, nb)
            if not math.isfinite(c):
                continue
            new_g = g[key] + c
            if new_g < g.get(nb.key, math.inf):
                g[nb.key] = new_g
                parent[nb.key] = (key, c)
                cells[nb.key] = nb
                heapq.heappush(heap, (new_g + h(nb), -new_g, next(tie), nb.key))
    return meter.fill(Plan([start_cell.key], [], math.inf, STATUS_UNREACHABLE,
                           f"no target reachable: all {expanded} cells reachable from {start_cell.key} "
                           f"within {n_max} flipped bits avoiding barriers were explored",
                           expanded=expanded, method=method, n_max=n_max, cells=[start_cell]))


# --------------------------------------------------------------------------- feedback plan
@dataclass
class CostToGo:
    """A feedback plan: for each explored cell its cost-to-go V and the next cell on an optimal
    path to a target (``next_key[k]`` is None for target cells), and ``hops[k]``, the moves of
    that path (among paths of equal cost, the fewest). Built by :func:`cost_to_go`."""

    value: dict[str, float]
    next_key: dict[str, str | None]
    edge_cost: dict[str, float]
    n_max: int = 1
    expanded: int = 0
    cost_evaluations: int = 0
    lps: int = 0
    seconds: float = 0.0
    hops: dict = field(default_factory=dict)

    def __contains__(self, key: str) -> bool:
        return key in self.value

    def next_cell(self, cell_or_key: Any) -> str | None:
        """Key of the next cell from a cell/key; KeyError if the cell was never explored."""
        key = cell_or_key if isinstance(cell_or_key, str) else cell_or_key.key
        return self.next_key[key]

    def plan_from(self, cell_or_key: Any) -> Plan:
        """The optimal plan from an explored cell, read off the feedback plan (no search)."""
        key = cell_or_key if isinstance(cell_or_key, str) else cell_or_key.key
        if key not in self.value:
            return Plan([key], [], math.inf, STATUS_UNREACHABLE,
                        f"cell {key} not in the cost-to-go (unexplored or cannot reach a target)",
                        method="cost-to-go", n_max=self.n_max)
        keys, costs = [key], []
        while self.next_key[keys[-1]] is not None:
            costs.append(self.edge_cost[keys[-1]])
            keys.append(self.next_key[keys[-1]])
        return Plan(keys, costs, float(self.value[key]), STATUS_REACHED,
                    f"read from the cost-to-go: {len(costs)} moves", method="cost-to-go", n_max=self.n_max)

    def to_dict(self) -> dict:
        return {"value": {k: _encode_float(v) for k, v in self.value.items()},
                "next_key": dict(self.next_key),
                "edge_cost": {k: _encode_float(v) for k, v in self.edge_cost.items()},
                "n_max": self.n_max, "expanded": self.expanded,
                "cost_evaluations": self.cost_evaluations, "lps": self.lps, "seconds": self.seconds,
                "hops": dict(self.hops)}

    @classmethod
    def from_dict(cls, d: dict) -> "CostToGo":
        return cls({k: _decode_float(v) for k, v in d["value"].items()}, dict(d["next_key"]),
                   {k: _decode_float(v) for k, v in d["edge_cost"].items()}, int(d.get("n_max", 1)),
                   int(d.get("expanded", 0)), int(d.get("cost_evaluations", 0)), int(d.get("lps", 0)),
                   float(d.get("seconds", 0.0)), dict(d.get("hops", {})))


def cost_to_go(
    complex_: Any,
    targets: Any,
    barrier: Any = None,
    cost: Callable | None = None,
    n_max: int = 1,
    *,
    seeds: Iterable[Any] | None = None,
    within: Collection[str] | None = None,
    max_cells: int | None = None,
    candidates: str = "auto",
    until: Any = None,
    heuristic: Callable[[Any], float] | None = None,
    barrier_key: Callable[[str], bool] | None = None,
    certify: Callable[[Any, Any], bool] | None = None,
) -> CostToGo:
    """Dijkstra run backwards from the target cells: V(S) = min over paths S -> target (DESIGN.md).

    The candidate relation is symmetric (Hamming distance, non-emptiness, facet adjacency), so the
    predecessors of S_n are its candidates S_m; the edge S_m -> S_n is weighed by cost(S_m, S_n)
    (costs may be asymmetric). ``seeds``: the target cells to start from (cells, patterns or keys;
    non-target ones are ignored); default: the target cells among ``within``. ``within``: restrict
    the graph to these keys (e.g. the cells a forward search explored, ``CachedCost.keys()``);
    None grows over the lazy complex until exhausted or ``max_cells`` cells are settled. Barrier
    cells never get a value.

    ``until``: a start cell; the search then stops once every cell that can lie on an optimal
    path from it is settled (the smallest open key exceeds V(start)): backward A* with
    ``heuristic(cell)``, a consistent lower bound on the cost from ``until`` to the cell (e.g. the
    geometric distance to its centre). Settled values are exact; cells left open get none, and
    every cell of every optimal path from ``until`` is settled. ``barrier_key``, ``certify``: as
    in :func:`shortest_path`.
    """
    if cost is None:
        raise ValueError("cost_to_go needs a transition cost cost(from_cell, to_cell)")
    mode, meter, is_target, is_barrier, free, memo = _search(complex_, cost, targets, barrier,
                                                             candidates, n_max)
    allowed = None if within is None else set(within)
    if seeds is None:
        if allowed is None:
            raise ValueError("cost_to_go needs seeds (target cells) or within (keys to search)")
        seeds = sorted(allowed)
    seed_cells = []
    for s in seeds:
        try:
            c = resolve_cell(complex_, s)
        except ValueError:
            continue
        if is_target(c) and not is_barrier(c) and (allowed is None or c.key in allowed):
            seed_cells.append(c)
    value: dict[str, float] = {}
    next_key: dict[str, str | None] = {}
    edge_cost: dict[str, float] = {}
    best = {c.key: (0.0, 0) for c in seed_cells}       # (cost, moves): fewest moves among ties
    hops: dict[str, int] = {}
    succ: dict[str, tuple[str | None, float]] = {c.key: (None, 0.0) for c in seed_cells}
    cells = {c.key: c for c in seed_cells}
    tie = itertools.count()
    h = (lambda c: 0.0) if heuristic is None else (lambda c: float(heuristic(c)))
    goal = None if until is None else resolve_cell(complex_, until).key
    tol = 1e-9
    heap = [(h(c), 0.0, 0, next(tie), c.key) for c in seed_cells]
    heapq.heapify(heap)
    expanded = 0
    while heap:
        f, v, nh, _, key = heapq.heappop(heap)
        if key in value:
            continue
        if goal is not None and goal in value and f > value[goal] * (1 + tol) + tol:
            break
        value[key], hops[key] = v, nh
        next_key[key], ec = succ[key]
        if next_key[key] is not None:
            edge_cost[key] = ec
        if max_cells is not None and len(value) >= max_cells:
            break
        expanded += 1
        cell = cells[key]
        for pred in candidate_cells(complex_, cell, n_max, mode, free, memo, barrier_key, certify):
            if pred.key in value or is_barrier(pred) or (allowed is not None and pred.key not in allowed):
                continue
            c = meter(pred, cell)  # the edge pred -> cell, in the forward direction
            if not math.isfinite(c):
                continue
            if (v + c, nh + 1) < best.get(pred.key, (math.inf, 0)):
                best[pred.key] = (v + c, nh + 1)
                succ[pred.key] = (key, c)
                cells[pred.key] = pred
                heapq.heappush(heap, (v + c + h(pred), v + c, nh + 1, next(tie), pred.key))
    return meter.fill(CostToGo(value, next_key, edge_cost, n_max=n_max, expanded=expanded, hops=hops))
