"""A plan: a cell sequence S_0 ... S_k with its cost and how it was found (eq. 23, Def. 15).

Shared by the planners (:mod:`.bco`, :mod:`.search`): the plan record, its JSON form, and the
meter that counts a planner call's cost evaluations, LPs and time.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable


from .moves import _lps

STATUS_REACHED = "reached"
STATUS_UNREACHABLE = "unreachable"
STATUS_BUDGET = "budget exhausted"
STATUS_STALLED = "stalled"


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

    def fill(self, plan):
        """Write the call's cost evaluations, LPs and seconds into ``plan`` (a Plan or CostToGo)."""
        ev = getattr(self.cost, "evaluations", None)
        plan.cost_evaluations = self.calls if self._ev0 is None or ev is None else int(ev - self._ev0)
        plan.lps = _lps(self.complex) - self._lp0
        plan.seconds = time.perf_counter() - self._t0
        return plan


def _check_start(start: Any, is_barrier: Callable) -> None:
    if is_barrier(start):
        raise ValueError(f"start cell {start.key} is a barrier cell")

