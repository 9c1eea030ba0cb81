"""The weighted automaton over polyhedral cells (Def. 14), built from what the planner explored.

States are cells (key = activation pattern), each with labels ("initial", "target", "barrier")
and optionally its geometry (polytope P = {z : A z <= b}, Chebyshev centre/radius) and affine map
x+ = A x + B u + c (the cell's dynamics F_i). Transitions X_i -> X_j carry the weight d(S_i, S_j)
the planner evaluated (``math.inf`` = infeasible) and, once control exists, the transition
controller's data U_i (any JSON-able dict; numpy arrays allowed).

Serialisation: ``to_json`` / ``from_json`` round-trip losslessly (floats via repr, arrays with
dtype and shape, non-finite numbers as strings); ``to_networkx`` gives a ``networkx.DiGraph``
with edge attribute ``weight``. No pickle.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from ..cells.keys import key_pattern

FORMAT = "na-control/weighted-automaton"
VERSION = 1


# --------------------------------------------------------------------------- JSON encoding
def _enc_float(v: float) -> Any:
    v = float(v)
    return v if math.isfinite(v) else {"__float__": repr(v)}


def encode(obj: Any) -> Any:
    """JSON-able form of numbers, arrays, dicts, lists (inverse: :func:`decode`)."""
    if isinstance(obj, np.ndarray):
        flat = obj.ravel().tolist()
        if obj.dtype.kind == "f":
            flat = [x if math.isfinite(x) else repr(x) for x in flat]
        return {"__ndarray__": flat, "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _enc_float(obj)
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise ValueError(f"automaton data dicts need string keys, got {list(obj)!r}")
        return {k: encode(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return {"__tuple__": [encode(v) for v in obj]}
    if isinstance(obj, list):
        return [encode(v) for v in obj]
    if obj is None or isinstance(obj, str):
        return obj
    raise ValueError(f"cannot store {type(obj).__name__} {obj!r} in the automaton JSON")


def decode(obj: Any) -> Any:
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            dt = np.dtype(obj["dtype"])
            data = [float(x) if isinstance(x, str) else x for x in obj["__ndarray__"]]
            return np.array(data, dtype=dt).reshape(obj["shape"])
        if "__float__" in obj:
            return float(obj["__float__"])
        if "__tuple__" in obj:
            return tuple(decode(v) for v in obj["__tuple__"])
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    return obj


def _eq(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_eq(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_eq(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


# --------------------------------------------------------------------------- automaton
@dataclass
class AutomatonCell:
    """One cell X_i: labels and (optional) geometry ``data`` (polytope_A/b, centre, radius, A, B, c)."""

    key: str
    labels: list[str] = field(default_factory=list)
    data: dict = field(default_factory=dict)


@dataclass
class Transition:
    """X_i --U_i--> X_j with weight d(S_i, S_j) and the controller's data U_i (or None)."""

    source: str
    target: str
    weight: float
    controller: dict | None = None


def cell_geometry(cell: Any) -> dict:
    """Geometry/dynamics summary of a complex cell for the automaton."""
    data: dict = {}
    poly = getattr(cell, "polytope", None)
    if poly is not None:
        data["polytope_A"] = np.asarray(poly.A, dtype=float)
        data["polytope_b"] = np.asarray(poly.b, dtype=float)
    for name in ("centre", "A", "B", "c"):
        v = getattr(cell, name, None)
        if v is not None:
            data[name] = np.asarray(v, dtype=float)
    r = getattr(cell, "radius", None)
    if r is not None:
        data["radius"] = float(r)
    return data


class WeightedAutomaton:
    """Def. 14's hybrid automaton with weighted transitions (see module doc)."""

    def __init__(self, meta: dict | None = None):
        self.cells: dict[str, AutomatonCell] = {}
        self.transitions: dict[tuple[str, str], Transition] = {}
        self.meta: dict = dict(meta or {})

    # ---------------------------------------------------------------- building
    def add_cell(self, key: str, labels: Iterable[str] = (), data: dict | None = None) -> AutomatonCell:
        key_pattern(key)  # validates the key
        cell = self.cells.get(key)
        if cell is None:
            cell = self.cells[key] = AutomatonCell(key)
        cell.labels = sorted(set(cell.labels) | set(labels))
        if data:
            cell.data.update(data)
        return cell

    def add_transition(self, source: str, target: str, weight: float,
                       controller: dict | None = None) -> Transition:
        w = float(weight)
        if math.isnan(w) or w < 0:
            raise ValueError(f"transition {source} -> {target}: weight must be >= 0 or inf, got {weight}")
        for k in (source, target):
            if k not in self.cells:
                self.add_cell(k)
        t = Transition(source, target, w, controller)
        self.transitions[(source, target)] = t
        return t

    def set_controller(self, source: str, target: str, controller: dict) -> None:
        """Attach the transition controller's data U_i to an existing transition."""
        if (source, target) not in self.transitions:
            raise ValueError(f"no transition {source} -> {target} in the automaton")
        self.transitions[(source, target)].controller = controller

    @classmethod
    def from_exploration(cls, complex_: Any, cached_cost: Any,
                         labels: Callable[[Any], Iterable[str]] | None = None, *,
                         geometry: bool = True, include_infeasible: bool = False,
                         extra_keys: Iterable[str] = (), meta: dict | None = None) -> "WeightedAutomaton":
        """Automaton of every edge the planner weighed: ``cached_cost`` is a ``CachedCost`` (its
        ``weights()``) or a dict ``{(from_key, to_key): weight}``. ``labels(cell)`` gives each cell's
        labels (e.g. a ``CellLabels``); ``extra_keys`` adds cells without edges (e.g. the start)."""
        weights = cached_cost.weights() if hasattr(cached_cost, "weights") else dict(cached_cost)
        aut = cls(meta)
        keys = {k for e in weights for k in e} | set(extra_keys)
        for key in sorted(keys):
            cell = complex_.cell(key_pattern(key))
            if cell is None:
                raise ValueError(f"cell {key} of the explored graph is empty in the complex")
            aut.add_cell(key, labels(cell) if labels is not None else (),
                         cell_geometry(cell) if geometry else None)
        for (a, b), w in sorted(weights.items()):
            if math.isfinite(w) or include_infeasible:
                aut.add_transition(a, b, w)
        return aut

    # ---------------------------------------------------------------- queries
    def keys_with(self, label: str) -> list[str]:
        return sorted(k for k, c in self.cells.items() if label in c.labels)

    def successors(self, key: str) -> list[Transition]:
        return [t for (a, _), t in self.transitions.items() if a == key]

    def __len__(self) -> int:
        return len(self.cells)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, WeightedAutomaton):
            return NotImplemented
        return (self.cells.keys() == other.cells.keys()
                and all(a.labels == other.cells[k].labels and _eq(a.data, other.cells[k].data)
                        for k, a in self.cells.items())
                and self.transitions.keys() == other.transitions.keys()
                and all(_eq(t.weight, other.transitions[e].weight)
                        and _eq(t.controller, other.transitions[e].controller)
                        for e, t in self.transitions.items())
                and _eq(self.meta, other.meta))

    # ---------------------------------------------------------------- export / load
    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "version": VERSION, "meta": encode(self.meta),
            "cells": [{"key": c.key, "labels": list(c.labels), "data": encode(c.data)}
                      for c in self.cells.values()],
            "transitions": [{"source": t.source, "target": t.target, "weight": _enc_float(t.weight),
                             "controller": encode(t.controller)} for t in self.transitions.values()],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "WeightedAutomaton":
        if d.get("format") != FORMAT:
            raise ValueError(f"not a weighted automaton document (format={d.get('format')!r})")
        if d.get("version") != VERSION:
            raise ValueError(f"unsupported weighted automaton version {d.get('version')!r}")
        aut = cls(decode(d.get("meta", {})))
        for c in d["cells"]:
            cell = aut.add_cell(c["key"], c["labels"])
            cell.data = decode(c["data"])
        for t in d["transitions"]:
            aut.add_transition(t["source"], t["target"], decode(t["weight"]), decode(t["controller"]))
        return aut

    def to_json(self, path: str | Path | None = None) -> str:
        """The automaton as a JSON string; also written to ``path`` when given."""
        text = json.dumps(self.to_dict(), allow_nan=False)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, source: str | Path) -> "WeightedAutomaton":
        """Load from a JSON string or a path to a JSON file."""
        text = str(source)
        if isinstance(source, Path) or not text.lstrip().startswith("{"):
            text = Path(source).read_text()
        return cls.from_dict(json.loads(text))

    def to_networkx(self):
        """``networkx.DiGraph``: node attributes ``labels`` and the geometry data, edge attributes
        ``weight`` and ``controller``."""
        import networkx as nx

        g = nx.DiGraph(**self.meta)
        for k, c in self.cells.items():
            g.add_node(k, labels=list(c.labels), **c.data)
        for (a, b), t in self.transitions.items():
            g.add_edge(a, b, weight=t.weight, controller=t.controller)
        return g
