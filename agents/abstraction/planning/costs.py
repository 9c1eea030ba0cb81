"""Transition costs d(S_i, S_{i+1}) between cells (section 4.3) and their edge cache.

A *transition cost* is any callable ``cost(from_cell, to_cell) -> float``; ``math.inf`` marks an
infeasible transition (the planners drop such edges). Here live the geometric baseline, the optimal
value of the paper's transition QP (:class:`TransitionQPCost`, through the tube-MPC), and the cache
that turns every evaluated edge into a weight of the weighted automaton (Def. 14).
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Protocol, Sequence, runtime_checkable

import numpy as np

from ..control.tube_mpc import TubeMPC, terminal_from_mode


@runtime_checkable
class TransitionCost(Protocol):
    """Cost of moving from one cell to the next (``d`` of Def. 15 / ``Q_c`` of Alg. 1).

    Must return a float >= 0, or ``math.inf`` when the transition is infeasible.
    """

    def __call__(self, from_cell: Any, to_cell: Any) -> float: ...


class CachedCost:
    """Memoise a :class:`TransitionCost` per directed edge ``(from_key, to_key)``.

    Costs may be asymmetric: ``(a, b)`` and ``(b, a)`` are cached separately. ``evaluations``
    counts calls of the wrapped cost, ``hits`` the calls answered from the cache. ``weights()``
    exports the cache: the edge weights of the weighted automaton (Def. 14).
    """

    def __init__(self, cost: TransitionCost):
        if not callable(cost):
            raise ValueError(f"cost must be callable cost(from_cell, to_cell), got {cost!r}")
        self.cost = cost
        self._cache: dict[tuple[str, str], float] = {}
        self.evaluations = 0
        self.hits = 0

    def __call__(self, from_cell: Any, to_cell: Any) -> float:
        edge = (from_cell.key, to_cell.key)
        value = self._cache.get(edge)
        if value is not None:
            self.hits += 1
            return value
        value = float(self.cost(from_cell, to_cell))
        if math.isnan(value) or value < 0:
            raise ValueError(f"transition cost {edge[0]} -> {edge[1]} must be >= 0 or inf, got {value}")
        self.evaluations += 1
        self._cache[edge] = value
        return value

    def __contains__(self, edge: tuple[str, str]) -> bool:
        return edge in self._cache

    def __len__(self) -> int:
        return len(self._cache)

    def get(self, from_key: str, to_key: str) -> float | None:
        """Cached weight of edge ``from_key -> to_key`` or None if never evaluated."""
        return self._cache.get((from_key, to_key))

    def weights(self) -> dict[tuple[str, str], float]:
        """All evaluated edges ``{(from_key, to_key): weight}`` (a copy; inf = infeasible)."""
        return dict(self._cache)

    def keys(self) -> set[str]:
        """Every cell key that appears on an evaluated edge."""
        out: set[str] = set()
        for a, b in self._cache:
            out.add(a)
            out.add(b)
        return out

    def stats(self) -> dict[str, int]:
        return {"evaluations": self.evaluations, "hits": self.hits, "edges": len(self._cache)}


def _dims_of(n_state: Any, dims: Sequence[int] | None, joint: bool) -> np.ndarray | None:
    if dims is not None:
        idx = np.asarray(dims, dtype=int)
        if idx.ndim != 1 or idx.size == 0 or (idx < 0).any():
            raise ValueError(f"dims must be a non-empty list of coordinate indices, got {dims!r}")
        return idx
    if joint:
        return None
    n = getattr(n_state, "n_state", n_state)  # a CellComplex or an int
    if not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n_state must be a positive int (or a complex with .n_state), got {n_state!r}")
    return np.arange(int(n))


class GeometricCost:
    """Euclidean distance between Chebyshev centres of two cells (a baseline; ignores dynamics).

    ``GeometricCost(n_state)`` measures in state coordinates (the first ``n_state`` entries of
    z = [x, u]); ``joint=True`` in the joint space D = X x U; ``dims`` picks coordinates
    explicitly (e.g. ``dims=(0, 1)`` for the vehicle's position). ``n_state`` may be a complex.
    """

    def __init__(self, n_state: Any = None, *, joint: bool = False, dims: Sequence[int] | None = None):
        self.dims = _dims_of(n_state, dims, joint)
        # leading coordinates 0..k-1: a slice (a view) picks the same values as the index array
        d = self.dims
        self._pick = (slice(None) if d is None else slice(0, d.size)
                      if np.array_equal(d, np.arange(d.size)) else d)

    def project(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        return z[self._pick]

    def __call__(self, from_cell: Any, to_cell: Any) -> float:
        d = self.project(to_cell.centre) - self.project(from_cell.centre)
        return math.sqrt(d.dot(d))     # == np.linalg.norm(d) (numpy computes sqrt(d.d)), faster


class BoxDistanceHeuristic:
    """A* heuristic for :class:`GeometricCost`: distance from a cell's centre to a target box.

    Admissible and consistent whenever every target cell's centre lies in the box (true for
    target cells labelled "inside the target region"): the distance to a convex set is
    1-Lipschitz, so h(a) <= d(a, b) + h(b). ``low``/``high`` are in the coordinates the cost
    measures (infinite bounds allowed for unrestricted coordinates).
    """

    def __init__(self, cost: GeometricCost, low: Iterable[float], high: Iterable[float]):
        self.cost = cost
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        if self.low.shape != self.high.shape or (self.low > self.high).any():
            raise ValueError(f"box bounds invalid: low={self.low}, high={self.high}")

    def __call__(self, cell: Any) -> float:
        p = self.cost.project(cell.centre)
        if p.shape != self.low.shape:
            raise ValueError(f"box has {self.low.size} coordinates, the cost measures {p.size}")
        q = p - np.minimum(np.maximum(p, self.low), self.high)      # p - clip(p, low, high)
        return math.sqrt(q.dot(q))


class TransitionQPCost:
    """Edge cost = optimal value of the paper's one-cell transition QP (33)-(34).

    From the state part of the current cell's Chebyshev centre, stay in the current cell and end
    with (x_N, u) in the next cell (shortest horizon up to N); inf when no horizon is feasible.
    A relaxed solution (the next cell farther than N steps) counts with its penalised cost.
    """

    def __init__(self, mpc: TubeMPC, u_ref):
        self.mpc, self.u_ref = mpc, np.asarray(u_ref, float)

    def __call__(self, from_cell, to_cell) -> float:
        n = self.mpc.n
        x0 = from_cell.centre[:n]
        x_ref = to_cell.centre[:n]
        sol = self.mpc.solve_transition(x0, from_cell, terminal_from_mode(to_cell, self.mpc.gain(to_cell)),
                                        x_ref, self.u_ref)
        return float(sol.cost) if sol.ok and np.isfinite(sol.cost) else float("inf")
