"""Planning on the cell complex: BCO (Alg. 1), an exact shortest path, and a cost-to-go.

All planners work on the *lazy* complex (``complex.cell(pattern)``, ``complex.neighbours(pattern)``)
and see cells only through ``cell.key`` / ``cell.pattern``. The graph is the one section 4.3
defines: from pattern S_m the candidate successors are the non-empty, non-barrier patterns S_n
with 1 <= |S_m xor S_n| <= N_max, weighted by the caller's transition cost d(S_m, S_n)
(``inf`` = no edge). Two ways to enumerate the candidates:

* ``"flips"`` — Alg. 1 as written: every pattern with 1..N_max flipped bits, one ``complex.cell``
  (an LP, cached by the complex) per pattern; sum_{i<=N_max} C(N, i) per expansion (section 4.4.1).
* ``"facets"`` — walk facet neighbours (Def. 11) monotonically away from S_m: flip-by-flip chains
  of ``complex.neighbours`` that increase the Hamming distance by one each step. For a net with one
  hidden layer (plus region-face bits) the cells form a hyperplane arrangement and this finds
  exactly the non-empty patterns within N_max flips (a generic segment between two cells crosses
  only the hyperplanes they differ in, once each), with far fewer LPs. For deeper nets it is a
  subset. With N_max = 1 it is the facet-neighbour graph. The planners let the walk pass only
  through non-barrier cells, so a multi-bit move is offered only when a chain of adjacent free
  cells realises it; ``"flips"`` cannot tell and may cut across a barrier's corner.

Coincident faces: when faces of several regions (or a face and a first-layer neuron) lie on one
hyperplane, crossing it flips all their bits at once (``complex.plane_groups``); such a group counts
as one flip everywhere here ("flipped bits" below means flipped hyperplanes, :func:`move_distance`),
so the crossing is a facet move for N_max = 1. Without coincident faces nothing changes.

``targets`` and ``barrier`` are either predicates ``cell -> bool`` or collections of cell keys.
``start`` is a Cell, a pattern (bool array) or a key string.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Collection, Iterable, Iterator

import numpy as np

from ..cells.partition import pattern_key

STATUS_REACHED = "reached"
STATUS_UNREACHABLE = "unreachable"
STATUS_BUDGET = "budget exhausted"
STATUS_STALLED = "stalled"
CANDIDATE_MODES = ("flips", "facets")


# --------------------------------------------------------------------------- patterns and keys
def key_of(pattern: Any) -> str:
    """Bit-string key of an activation pattern ("0100111001": 1 = active, section 4.3)."""
    return "".join("1" if b else "0" for b in np.asarray(pattern, dtype=bool).ravel())


def pattern_of(key: str) -> np.ndarray:
    """Inverse of :func:`key_of`."""
    if not isinstance(key, str) or set(key) - {"0", "1"}:
        raise ValueError(f"a cell key is a string of 0/1, got {key!r}")
    return np.frombuffer(key.encode(), dtype=np.uint8) == ord("1")


def hamming(a: Any, b: Any) -> int:
    """|S_a xor S_b| for two patterns, keys or cells."""
    pa = np.asarray(_pattern(a), dtype=bool)
    pb = np.asarray(_pattern(b), dtype=bool)
    if pa.shape != pb.shape:
        raise ValueError(f"patterns of different lengths {pa.size} and {pb.size}")
    return int(np.count_nonzero(pa ^ pb))


def _pattern(x: Any) -> np.ndarray:
    if isinstance(x, str):
        return pattern_of(x)
    pat = getattr(x, "pattern", x)
    return np.asarray(pat, dtype=bool)


def resolve_cell(complex_: Any, start: Any) -> Any:
    """A Cell from a Cell, a pattern or a key; ValueError if the pattern is empty or malformed."""
    if hasattr(start, "key") and hasattr(start, "pattern"):
        return start
    pat = _pattern(start)
    if pat.ndim != 1 or pat.size != complex_.n_bits:
        raise ValueError(f"start pattern must have {complex_.n_bits} bits, got shape {pat.shape}")
    cell = complex_.cell(pat)
    if cell is None:
        raise ValueError(f"start pattern {key_of(pat)} is an empty cell")
    return cell


def as_predicate(spec: Any, what: str) -> Callable[[Any], bool]:
    """``spec`` as a predicate on cells: a callable, a collection of keys, or None (never)."""
    if spec is None:
        return lambda cell: False
    if callable(spec):
        return lambda cell: bool(spec(cell))
    if isinstance(spec, (str, bytes)):
        raise ValueError(f"{what} must be a predicate or a collection of keys, got the string {spec!r}")
    keys = frozenset(getattr(c, "key", c) if not isinstance(c, str) else c for c in spec)
    return lambda cell: cell.key in keys


def _flip_units(complex_: Any, n_bits: int) -> list[tuple]:
    """The units a move flips: with coincident faces (the complex's ``plane_groups``, bits on one
    hyperplane that change together) a unit is a whole group, else one bit; in order of their
    first bit."""
    groups = getattr(complex_, "plane_groups", None) or []
    unit_of = [(k,) for k in range(n_bits)]
    for g in groups:
        t = tuple(int(k) for k in g)
        for k in t:
            unit_of[k] = t
    return [u for k, u in enumerate(unit_of) if u[0] == k]


def _unit_mask(complex_: Any, n_bits: int) -> int | None:
    """Int mask (key-integer bit positions) of the first bit of each unit, so that |S_m xor S_n|
    in hyperplanes is popcount(xor & mask); None when every unit is one bit."""
    groups = getattr(complex_, "plane_groups", None) or []
    if not groups:
        return None
    mask = (1 << n_bits) - 1
    for g in groups:
        for k in g[1:]:
            mask &= ~(1 << (n_bits - 1 - int(k)))
    return mask


def move_distance(complex_: Any, a: Any, b: Any) -> int:
    """Hyperplanes crossed between two cells: |S_a xor S_b| with each group of coincident faces
    counted once (``complex.plane_distance``); the Hamming distance on complexes without it."""
    dist = getattr(complex_, "plane_distance", None)
    return int(dist(_pattern(a), _pattern(b))) if dist is not None else hamming(a, b)


def _lps(complex_: Any) -> int:
    stats = getattr(complex_, "stats", None)
    return int(stats.get("lps", 0)) if isinstance(stats, dict) else 0


# --------------------------------------------------------------------------- candidates
def candidate_cells(complex_: Any, cell: Any, n_max: int = 1, mode: str = "flips",
                    through: Callable[[Any], bool] | None = None,
                    memo: dict | None = None,
                    skip_key: Callable[[str], bool] | None = None) -> Iterator[Any]:
    """Non-empty cells S_n with 1 <= |S_m xor S_n| <= n_max from ``cell`` = S_m (see module doc).

    Yielded in order of the number of flipped bits, each cell once. Barrier filtering is left to
    the caller. ``through`` (``"facets"`` mode only): a predicate on cells; the walk does not
    continue from cells where it is False, so a multi-bit move is offered only if a chain of
    adjacent admissible cells realises it (pass "not a barrier" to forbid cutting an obstacle's
    corner; ``"flips"`` mode, as Alg. 1, cannot tell and may jump across barrier cells).
    ``memo``: a dict the caller keeps for one search, caching ``complex.neighbours`` per key.
    ``skip_key``: a predicate on pattern keys (e.g. "is a barrier", decided from the key); cells
    it accepts are not yielded and, where possible, not built (``complex.neighbours(skip_key=)``).

    Coincident faces (``complex.plane_groups``: bits of several regions or neurons on one
    hyperplane, which a crossing flips together) count as ONE flip: ``"flips"`` flips whole groups
    and ``"facets"`` measures |S_m xor S_n| in hyperplanes (:func:`move_distance`); without such
    groups both are exactly the bitwise rules.
    """
    if not isinstance(n_max, (int, np.integer)) or n_max < 1:
        raise ValueError(f"n_max must be an int >= 1, got {n_max!r}")
    if mode not in CANDIDATE_MODES:
        raise ValueError(f"candidate mode must be one of {CANDIDATE_MODES}, got {mode!r}")
    base = np.asarray(cell.pattern, dtype=bool)
    if mode == "flips":
        units = _flip_units(complex_, base.size)
        n_max = min(int(n_max), len(units))
        for i in range(1, n_max + 1):
            for combo in itertools.combinations(units, i):
                pat = base.copy()
                pat[[k for u in combo for k in u]] ^= True
                if skip_key is not None and skip_key(pattern_key(pat)):
                    continue
                other = complex_.cell(pat)
                if other is not None:
                    yield other
        return
    mask = _unit_mask(complex_, base.size)
    n_max = min(int(n_max), base.size)
    seen = {cell.key}
    frontier = [cell]
    base_bits = int(cell.key, 2)      # |S_m xor S_n| = popcount of the xor of the keys (bit strings)
    for level in range(1, n_max + 1):
        nxt = []
        for c in frontier:
            nbs = None if memo is None else memo.get(c.key)
            if nbs is None:
                nbs = complex_.neighbours(c) if skip_key is None else complex_.neighbours(c, skip_key=skip_key)
                if memo is not None:
                    memo[c.key] = nbs
            for nb in nbs:
                if nb.key in seen:
                    continue
                # monotone: one more differing bit than its predecessor
                x = int(nb.key, 2) ^ base_bits
                if (x if mask is None else x & mask).bit_count() == level:
                    seen.add(nb.key)
                    nxt.append(nb)
        nxt.sort(key=lambda c: c.key)
        yield from nxt
        if level < n_max:
            frontier = nxt if through is None else [c for c in nxt if through(c)]


# --------------------------------------------------------------------------- plan
def _encode_float(v: float) -> float | str:
    return v if math.isfinite(v) else repr(float(v))


def _decode_float(v: float | str) -> float:
    return float(v)


@dataclass
class Plan:
    """A cell sequence S_0 ... S_k with its cost (eq. 23 / Def. 15's objective G).

    ``status`` is one of "reached", "unreachable", "budget exhausted", "stalled"; ``reason`` says
    why in words. ``keys`` is the path found (for a failure, the partial path of the greedy walk
    or just the start). ``expanded``: cells whose candidates were enumerated; ``cost_evaluations``:
    calls of the transition cost that were not cache hits; ``lps``: LPs the complex solved during
    planning (from ``complex.stats["lps"]``).
    """

    keys: list[str]
    edge_costs: list[float]
    total_cost: float
    status: str
    reason: str = ""
    expanded: int = 0
    cost_evaluations: int = 0
    lps: int = 0
    seconds: float = 0.0
    method: str = ""
    n_max: int = 1
    cells: list | None = field(default=None, repr=False, compare=False)

    @property
    def reached(self) -> bool:
        return self.status == STATUS_REACHED

    def __len__(self) -> int:
        return len(self.keys)

    def to_dict(self) -> dict:
        """JSON-able dict (cells are not stored; non-finite floats as strings)."""
        return {
            "keys": list(self.keys),
            "edge_costs": [_encode_float(c) for c in self.edge_costs],
            "total_cost": _encode_float(self.total_cost),
            "status": self.status,
            "reason": self.reason,
            "expanded": int(self.expanded),
            "cost_evaluations": int(self.cost_evaluations),
            "lps": int(self.lps),
            "seconds": float(self.seconds),
            "method": self.method,
            "n_max": int(self.n_max),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        return cls(
            keys=list(d["keys"]),
            edge_costs=[_decode_float(c) for c in d["edge_costs"]],
            total_cost=_decode_float(d["total_cost"]),
            status=d["status"],
            reason=d.get("reason", ""),
            expanded=int(d.get("expanded", 0)),
            cost_evaluations=int(d.get("cost_evaluations", 0)),
            lps=int(d.get("lps", 0)),
            seconds=float(d.get("seconds", 0.0)),
            method=d.get("method", ""),
            n_max=int(d.get("n_max", 1)),
        )


class _Meter:
    """Counts cost evaluations (cache-aware), LPs and time for one planner call."""

    def __init__(self, complex_: Any, cost: Callable):
        if not callable(cost):
            raise ValueError(f"cost must be callable cost(from_cell, to_cell), got {cost!r}")
        self.complex = complex_
        self.cost = cost
        self.calls = 0
        self._ev0 = getattr(cost, "evaluations", None)
        self._lp0 = _lps(complex_)
        self._t0 = time.perf_counter()

    def __call__(self, a: Any, b: Any) -> float:
        self.calls += 1
        value = float(self.cost(a, b))
        if math.isnan(value) or value < 0:
            raise ValueError(f"transition cost {a.key} -> {b.key} must be >= 0 or inf, got {value}")
        return value

    def fill(self, plan: Plan) -> Plan:
        ev = getattr(self.cost, "evaluations", None)
        plan.cost_evaluations = self.calls if self._ev0 is None or ev is None else int(ev - self._ev0)
        plan.lps = _lps(self.complex) - self._lp0
        plan.seconds = time.perf_counter() - self._t0
        return plan


def _check_start(start: Any, is_barrier: Callable) -> None:
    if is_barrier(start):
        raise ValueError(f"start cell {start.key} is a barrier cell")


# --------------------------------------------------------------------------- BCO (Alg. 1)
def bco_plan(
    complex_: Any,
    start: Any,
    targets: Any,
    barrier: Any = None,
    cost: Callable | None = None,
    n_max: int = 1,
    max_steps: int = 1000,
    *,
    heuristic: Callable[[Any], float] | None = None,
    candidates: str = "flips",
    barrier_key: Callable[[str], bool] | None = None,
) -> Plan:
    """Binary combinatorial optimisation, Algorithm 1: greedy cheapest transition until a target.

    From the current pattern S_m, every candidate S_n with 1..``n_max`` flipped bits that is
    non-empty and not a barrier is weighed by Q_c = cost(S_m, S_n); the walk moves to the cheapest
    (ties: smaller key) and repeats until S_m is a target cell. Guards the paper leaves out: a cell
    is never revisited (so the walk cannot cycle), infinite costs are skipped, and at most
    ``max_steps`` moves are made. Failures: "stalled" (no admissible unvisited candidate) and
    "budget exhausted"; the partial walk is returned in ``keys``.

    ``heuristic`` (not in the paper, off by default): move by Q_c + heuristic(S_n) instead — with a
    geometric cost the plain greedy rule ignores where the target is. ``barrier_key``: optional,
    the barrier predicate on pattern keys (:meth:`CellLabels.barrier_key`); it must agree with
    ``barrier`` and only saves building barrier cells.
    """
    if cost is None:
        raise ValueError("bco_plan needs a transition cost cost(from_cell, to_cell)")
    if not isinstance(max_steps, (int, np.integer)) or max_steps < 0:
        raise ValueError(f"max_steps must be an int >= 0, got {max_steps!r}")
    meter = _Meter(complex_, cost)
    is_target = as_predicate(targets, "targets")
    is_barrier = as_predicate(barrier, "barrier")
    free = lambda c: not is_barrier(c)  # noqa: E731  (multi-bit moves only via free cells)
    memo: dict = {}
    current = resolve_cell(complex_, start)
    _check_start(current, is_barrier)
    cells, edge_costs = [current], []
    visited = {current.key}
    method = "bco" if heuristic is None else "bco+heuristic"
    expanded = 0

    def done(status: str, reason: str) -> Plan:
        plan = Plan([c.key for c in cells], edge_costs, float(sum(edge_costs)), status, reason,
                    expanded=expanded, method=method, n_max=n_max,
                    cells=list(cells))
        return meter.fill(plan)

    for _ in range(max_steps + 1):
        if is_target(current):
            return done(STATUS_REACHED, f"target cell {current.key} reached in {len(edge_costs)} moves")
        if len(edge_costs) >= max_steps:
            break
        expanded += 1
        best, best_q, best_c = None, math.inf, math.inf
        n_seen = n_visited = n_barrier = n_inf = 0
        for nb in candidate_cells(complex_, current, n_max, candidates, free, memo, barrier_key):
            n_seen += 1
            if nb.key in visited:
                n_visited += 1
                continue
            if is_barrier(nb):
                n_barrier += 1
                continue
            c = meter(current, nb)
            if not math.isfinite(c):
                n_inf += 1
                continue
            q = c + (float(heuristic(nb)) if heuristic is not None else 0.0)
            if q < best_q or (q == best_q and best is not None and nb.key < best.key):
                best, best_q, best_c = nb, q, c
        if best is None:
            return done(STATUS_STALLED,
                        f"stalled at {current.key} after {len(edge_costs)} moves: of {n_seen} non-empty "
                        f"cells within {n_max} flipped bits, {n_visited} already visited, "
                        f"{n_barrier} barrier, {n_inf} infeasible (infinite cost)")
        cells.append(best)
        edge_costs.append(best_c)
        visited.add(best.key)
        current = best
    return done(STATUS_BUDGET, f"no target after max_steps={max_steps} moves (last cell {current.key})")


# --------------------------------------------------------------------------- exact planner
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
) -> Plan:
    """Dijkstra (A* with ``heuristic``) over the lazily built cell graph: the optimum of Def. 15.

    Edges S_m -> S_n are the candidates BCO weighs (non-empty, non-barrier, within ``n_max``
    flipped bits, finite cost). ``candidates="auto"`` uses facet neighbours for ``n_max`` = 1 and
    all flips otherwise (see module doc). ``heuristic(cell)`` must be admissible (a lower bound on
    the cost-to-go) for the result to be optimal; consistent to expand each cell once. A target is
    recognised when it is popped, so the returned cost is the minimum. Statuses: "reached",
    "unreachable" (every reachable cell explored), "budget exhausted" (``max_expansions`` hit).
    ``barrier_key``: as in :func:`bco_plan` (saves building barrier cells; same plan).
    """
    if cost is None:
        raise ValueError("shortest_path needs a transition cost cost(from_cell, to_cell)")
    if max_expansions is not None and max_expansions < 1:
        raise ValueError(f"max_expansions must be >= 1 or None, got {max_expansions!r}")
    mode = _default_mode(candidates, n_max)
    meter = _Meter(complex_, cost)
    is_target = as_predicate(targets, "targets")
    is_barrier = as_predicate(barrier, "barrier")
    free = lambda c: not is_barrier(c)  # noqa: E731  (multi-bit moves only via free cells)
    memo: dict = {}
    start_cell = resolve_cell(complex_, start)
    _check_start(start_cell, is_barrier)
    h = (lambda c: 0.0) if heuristic is None else (lambda c: float(heuristic(c)))
    method = "dijkstra" if heuristic is None else "astar"

    g = {start_cell.key: 0.0}
    parent: dict[str, tuple[str, float] | None] = {start_cell.key: None}
    cells = {start_cell.key: start_cell}
    closed: set[str] = set()
    tie = itertools.count()
    heap = [(h(start_cell), next(tie), start_cell.key)]
    expanded = 0
    while heap:
        _, _, key = heapq.heappop(heap)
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
        for nb in candidate_cells(complex_, cell, n_max, mode, free, memo, barrier_key):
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
                heapq.heappush(heap, (new_g + h(nb), next(tie), nb.key))
    return meter.fill(Plan([start_cell.key], [], math.inf, STATUS_UNREACHABLE,
                           f"no target reachable: all {expanded} cells reachable from {start_cell.key} "
                           f"within {n_max} flipped bits avoiding barriers were explored",
                           expanded=expanded, method=method, n_max=n_max, cells=[start_cell]))


# --------------------------------------------------------------------------- feedback plan
@dataclass
class CostToGo:
    """A feedback plan: for each explored cell its cost-to-go V and the next cell on an optimal
    path to a target (``next_key[k]`` is None for target cells). Built by :func:`cost_to_go`."""

    value: dict[str, float]
    next_key: dict[str, str | None]
    edge_cost: dict[str, float]
    n_max: int = 1
    expanded: int = 0
    cost_evaluations: int = 0
    lps: int = 0
    seconds: float = 0.0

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
                "cost_evaluations": self.cost_evaluations, "lps": self.lps, "seconds": self.seconds}

    @classmethod
    def from_dict(cls, d: dict) -> "CostToGo":
        return cls({k: _decode_float(v) for k, v in d["value"].items()}, dict(d["next_key"]),
                   {k: _decode_float(v) for k, v in d["edge_cost"].items()}, int(d.get("n_max", 1)),
                   int(d.get("expanded", 0)), int(d.get("cost_evaluations", 0)), int(d.get("lps", 0)),
                   float(d.get("seconds", 0.0)))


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
) -> CostToGo:
    """Dijkstra run backwards from the target cells: V(S) = min over paths S -> target (DESIGN.md).

    The candidate relation is symmetric (Hamming distance, non-emptiness, facet adjacency), so the
    predecessors of S_n are its candidates S_m; the edge S_m -> S_n is weighed by cost(S_m, S_n)
    (costs may be asymmetric). ``seeds``: the target cells to start from (cells, patterns or keys;
    non-target ones are ignored); default: the target cells among ``within``. ``within``: restrict
    the graph to these keys (e.g. the cells a forward search explored, ``CachedCost.keys()``);
    None grows over the lazy complex until exhausted or ``max_cells`` cells are settled. Barrier
    cells never get a value.
    """
    if cost is None:
        raise ValueError("cost_to_go needs a transition cost cost(from_cell, to_cell)")
    mode = _default_mode(candidates, n_max)
    meter = _Meter(complex_, cost)
    is_target = as_predicate(targets, "targets")
    is_barrier = as_predicate(barrier, "barrier")
    free = lambda c: not is_barrier(c)  # noqa: E731  (multi-bit moves only via free cells)
    memo: dict = {}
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
    best = {c.key: 0.0 for c in seed_cells}
    succ: dict[str, tuple[str | None, float]] = {c.key: (None, 0.0) for c in seed_cells}
    cells = {c.key: c for c in seed_cells}
    tie = itertools.count()
    heap = [(0.0, next(tie), c.key) for c in seed_cells]
    heapq.heapify(heap)
    expanded = 0
    while heap:
        v, _, key = heapq.heappop(heap)
        if key in value:
            continue
        value[key] = v
        next_key[key], ec = succ[key]
        if next_key[key] is not None:
            edge_cost[key] = ec
        if max_cells is not None and len(value) >= max_cells:
            break
        expanded += 1
        cell = cells[key]
        for pred in candidate_cells(complex_, cell, n_max, mode, free, memo):
            if pred.key in value or is_barrier(pred) or (allowed is not None and pred.key not in allowed):
                continue
            c = meter(pred, cell)  # the edge pred -> cell, in the forward direction
            if not math.isfinite(c):
                continue
            if v + c < best.get(pred.key, math.inf):
                best[pred.key] = v + c
                succ[pred.key] = (key, c)
                cells[pred.key] = pred
                heapq.heappush(heap, (v + c, next(tie), pred.key))
    out = CostToGo(value, next_key, edge_cost, n_max=n_max, expanded=expanded)
    ev = getattr(meter.cost, "evaluations", None)
    out.cost_evaluations = meter.calls if meter._ev0 is None or ev is None else int(ev - meter._ev0)
    out.lps = _lps(complex_) - meter._lp0
    out.seconds = time.perf_counter() - meter._t0
    return out
