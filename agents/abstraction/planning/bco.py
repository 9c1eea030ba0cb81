"""BCO, Algorithm 1 of the paper: the greedy binary-combinatorial walk over cell patterns."""
from __future__ import annotations

import math
from typing import Any, Callable, Iterable

import numpy as np

from .search import cost_to_go
from .moves import as_predicate, candidate_cells, resolve_cell
from .plan import (STATUS_BUDGET, STATUS_REACHED, STATUS_STALLED, STATUS_UNREACHABLE, Plan, _check_start,
                   _Meter)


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
    certify: Callable[[Any, Any], bool] | None = None,
    method: str | None = None,
    tie_break: Callable[[Any], float] | None = None,
) -> Plan:
    """Binary combinatorial optimisation, Algorithm 1: greedy cheapest transition until a target.

    From the current pattern S_m, every candidate S_n with 1..``n_max`` flipped bits that is
    non-empty and not a barrier is weighed by Q_c = cost(S_m, S_n); the walk moves to the cheapest
    (ties: smaller key) and repeats until S_m is a target cell. Guards the paper leaves out: a cell
    is never revisited (so the walk cannot cycle), infinite costs are skipped, and at most
    ``max_steps`` moves are made. Failures: "stalled" (no admissible unvisited candidate) and
    "budget exhausted"; the partial walk is returned in ``keys``, its summed cost in the reason
    and ``total_cost`` is inf (a failed walk has no path cost).
    ``certify``: the certificate of multi-bit moves (:func:`.moves.candidate_cells`), e.g.
    :meth:`CellLabels.segment_free`; without it a 2-bit flip may jump an obstacle's corner.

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
    method = method or ("bco" if heuristic is None else "bco+heuristic")
    expanded = 0

    def done(status: str, reason: str) -> Plan:
        walked = float(sum(edge_costs))
        total = walked if status == STATUS_REACHED else math.inf
        if status != STATUS_REACHED:
            reason += f"; the partial walk of {len(edge_costs)} moves cost {walked:.4g} (not a path cost)"
        plan = Plan([c.key for c in cells], edge_costs, total, status, reason,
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
        for nb in candidate_cells(complex_, current, n_max, candidates, free, memo, barrier_key, certify):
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
            if best is not None and abs(q - best_q) <= 1e-12 * max(1.0, abs(q)):
                tb = (0.0, 0.0) if tie_break is None else (tie_break(nb), tie_break(best))
                if tb[0] < tb[1] or (tb[0] == tb[1] and nb.key < best.key):
                    best, best_q, best_c = nb, min(q, best_q), c
            elif q < best_q:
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




def guided_bco_plan(
    complex_: Any,
    start: Any,
    targets: Any,
    barrier: Any = None,
    cost: Callable | None = None,
    n_max: int = 1,
    *,
    target_cells: Iterable[Any],
    start_heuristic: Callable[[Any, Any], float] | None = None,
    candidates: str = "auto",
    barrier_key: Callable[[str], bool] | None = None,
    certify: Callable[[Any, Any], bool] | None = None,
    max_cells: int | None = None,
) -> Plan:
    """Guided BCO: Alg. 1's greedy step with Q_c = d(S_m, S_n) + V(S_n), V the exact cost-to-go.

    V comes from :func:`.search.cost_to_go` run backwards from the target cells (``target_cells``:
    some target cells; the connected target cells around them are added by a facet flood) until
    every cell of an optimal path from ``start`` is settled (backward A* with
    ``start_heuristic(cell, start)``, a consistent lower bound on the cost between them; None:
    Dijkstra). V satisfies Bellman's equation V(S_m) = min_n d(S_m, S_n) + V(S_n), so the greedy
    walk of Alg. 1 follows an optimal path (ties, e.g. zero-cost moves between cells whose centres
    differ only in coordinates the cost ignores, go to the fewest remaining moves, so the walk
    cannot wander on a plateau): it reaches a target whenever one is reachable, at the
    optimal cost of Def. 15 -- the guarantee section 4.4.2 states for BCO, which the printed rule
    (d alone) does not have. Unsettled cells count as V = inf (they lie on no optimal path). The
    walk's cost evaluations, LPs and time include the backward search's. Status "unreachable"
    when the backward search never settles the start.
    """
    if cost is None:
        raise ValueError("guided_bco_plan needs a transition cost cost(from_cell, to_cell)")
    meter = _Meter(complex_, cost)
    is_target = as_predicate(targets, "targets")
    start_cell = resolve_cell(complex_, start)
    seeds = [resolve_cell(complex_, c) for c in target_cells]
    seeds = _flood(complex_, [c for c in seeds if is_target(c)], is_target, barrier_key)
    heuristic = None if start_heuristic is None else (lambda c: start_heuristic(c, start_cell))
    v = cost_to_go(complex_, targets, barrier, cost, n_max, seeds=seeds, candidates=candidates,
                   until=start_cell, heuristic=heuristic, barrier_key=barrier_key, certify=certify,
                   max_cells=max_cells)
    if start_cell.key not in v:
        return meter.fill(Plan([start_cell.key], [], math.inf, STATUS_UNREACHABLE,
                               f"no target reachable from {start_cell.key}: the backward search from "
                               f"{len(seeds)} target cells settled {len(v.value)} cells",
                               expanded=v.expanded, method="bco+cost-to-go", n_max=n_max,
                               cells=[start_cell]))
    value = v.value
    plan = bco_plan(complex_, start_cell, targets, barrier, cost, n_max=n_max,
                    max_steps=len(v.value) + 1, heuristic=lambda c: value.get(c.key, math.inf),
                    tie_break=lambda c: v.hops.get(c.key, math.inf),
                    candidates=_mode(candidates, n_max), barrier_key=barrier_key, certify=certify,
                    method="bco+cost-to-go")
    plan.expanded += v.expanded
    plan.reason += f"; V from a backward search over {len(value)} cells (V(S_0) = {value[start_cell.key]:.4g})"
    return meter.fill(plan)


def _mode(candidates: str, n_max: int) -> str:
    return ("facets" if n_max == 1 else "flips") if candidates == "auto" else candidates


def _flood(complex_: Any, seeds: list, is_target: Callable, barrier_key) -> list:
    """The target cells connected to ``seeds`` through facets of target cells."""
    out = {c.key: c for c in seeds}
    stack = list(seeds)
    while stack:
        c = stack.pop()
        nbs = complex_.neighbours(c) if barrier_key is None else complex_.neighbours(c, skip_key=barrier_key)
        for nb in nbs:
            if nb.key not in out and is_target(nb):
                out[nb.key] = nb
                stack.append(nb)
    return list(out.values())
