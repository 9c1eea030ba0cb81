"""BCO, Algorithm 1 of the paper: the greedy binary-combinatorial walk over cell patterns."""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from .moves import as_predicate, candidate_cells, resolve_cell
from .plan import STATUS_BUDGET, STATUS_REACHED, STATUS_STALLED, Plan, _check_start, _Meter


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


