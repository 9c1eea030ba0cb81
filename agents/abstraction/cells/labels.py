"""Labelling of cells: initial, target and barrier cells (Problems 1-2, Fig. 12).

Regions (target, obstacles) are H-polytopes {x : H x <= h} in *state* coordinates: anything with
``as_polytope()`` (``na_envs.task.Box`` / ``Polytope``) or an ``(H, h)`` tuple. Rows with an
infinite offset (unrestricted coordinates) are dropped. A cell lives in the joint domain
D = X x U; its *footprint* is its projection onto X.

Rules
-----
* **Refined complex** (the region was given to ``CellComplex(regions=...)``, so every cell is
  entirely inside or entirely outside it): a cell is a *barrier* iff it lies inside an obstacle and
  a *target* iff it lies inside the target region (all the region's bits 0) — exact.
* **Unrefined complex** (region not among the complex's regions): *barrier* iff the footprint
  meets the obstacle's interior (the intersection has Chebyshev radius > tol) — conservative, a
  cell that merely touches an obstacle is free; *target* iff the footprint lies inside the target
  region (``target_rule="inside"``, default: every point of the cell is a goal point) or meets it
  (``target_rule="meets"``, optimistic). One LP per cell and row group, cached per key.
* A cell that is both is a barrier, never a target.
* **Initial cell**: the cell holding z0 = (x0, u0), with x0 the task's initial state and u0 the
  input the caller passes (default: the centre of the input box of the complex's domain).

Errors (``LabellingError``, a ``ValueError``): the target region (within the state domain) inside
an obstacle (``TargetInObstacleError``), the initial state inside an obstacle or in a barrier cell
(``InitialInObstacleError``); messages name both.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from agents.abstraction.geometry.polytope import HPolytope

LABEL_INITIAL, LABEL_TARGET, LABEL_BARRIER = "initial", "target", "barrier"
TARGET_RULES = ("inside", "meets")


class LabellingError(ValueError):
    """Inconsistent task regions for labelling."""


class TargetInObstacleError(LabellingError):
    """The target region lies inside an obstacle."""


class InitialInObstacleError(LabellingError):
    """The initial state lies inside an obstacle or in a barrier cell."""


def region_hh(region: Any, n_state: int, what: str = "region") -> tuple[np.ndarray, np.ndarray]:
    """(H, h) of a region (``as_polytope()`` or an (H, h) tuple), rows with infinite h dropped."""
    if hasattr(region, "as_polytope"):
        region = region.as_polytope()
    try:
        H, h = region
    except (TypeError, ValueError):
        raise ValueError(f"{what} must have as_polytope() or be an (H, h) tuple, got {region!r}") from None
    H = np.atleast_2d(np.asarray(H, dtype=float))
    h = np.asarray(h, dtype=float).reshape(-1)
    if H.shape != (h.size, n_state):
        raise ValueError(f"{what}: H must have shape (k, {n_state}) matching h of length k, "
                         f"got H {H.shape}, h {h.shape}")
    keep = np.isfinite(h)
    if np.isnan(H).any() or (np.isneginf(h)).any():
        raise ValueError(f"{what}: H/h contain NaN or -inf")
    return H[keep], h[keep]


def _same_region(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    """Equal as sets of rows up to positive scaling (order-insensitive)."""
    def canon(H, h):
        n = np.linalg.norm(H, axis=1)
        rows = np.c_[H / n[:, None], h / n]
        return rows[np.lexsort(rows.T[::-1])]
    (Ha, ha), (Hb, hb) = a, b
    if Ha.shape != Hb.shape:
        return False
    return bool(np.allclose(canon(Ha, ha), canon(Hb, hb), atol=1e-9))


def _fmt(H: np.ndarray, h: np.ndarray) -> str:
    return f"{{x : H x <= h}} with H={np.round(H, 4).tolist()}, h={np.round(h, 4).tolist()}"


@dataclass
class CellLabels:
    """Labels of the cells of a complex (see module doc for the rules).

    Use ``is_target`` / ``is_barrier`` as the planners' ``targets`` / ``barrier`` predicates.
    ``target_index`` / ``obstacle_index``: the complex's region number of each region, or None
    where the complex was not refined by it (then the unrefined rule applies).
    """

    complex: Any
    initial: Any
    initial_point: np.ndarray
    target: tuple[np.ndarray, np.ndarray]
    obstacles: list[tuple[np.ndarray, np.ndarray]]
    target_index: int | None
    obstacle_index: list[int | None]
    target_rule: str = "inside"
    tol: float = 1e-7
    _barrier: dict = field(default_factory=dict, repr=False)
    _target: dict = field(default_factory=dict, repr=False)

    # ---------------------------------------------------------------- geometry of one cell
    def _lift(self, H: np.ndarray) -> np.ndarray:
        """State-space rows -> z-space rows (zeros on the input coordinates)."""
        Hz = np.zeros((H.shape[0], self.complex.dim))
        Hz[:, : H.shape[1]] = H
        return Hz

    def _poly(self, cell: Any) -> HPolytope:
        p = cell.polytope
        return p if isinstance(p, HPolytope) else HPolytope(p.A, p.b)

    def _meets(self, cell: Any, H: np.ndarray, h: np.ndarray) -> bool:
        meets = getattr(self.complex, "cell_meets", None)
        if meets is not None:
            return bool(meets(cell, H, h))
        return not self._poly(cell).intersect(self._lift(H), h).is_empty(self.tol)

    def _inside(self, cell: Any, H: np.ndarray, h: np.ndarray) -> bool:
        if H.shape[0] == 0:
            return True
        return bool(np.all(self._poly(cell).support(self._lift(H)) <= h + self.tol))

    def _in_region(self, cell: Any, index: int | None, H, h, rule: str) -> bool:
        if index is not None:
            return bool(self.complex.cell_inside_region(cell, index))
        return self._inside(cell, H, h) if rule == "inside" else self._meets(cell, H, h)

    # ---------------------------------------------------------------- public predicates
    def barrier_reason(self, cell: Any) -> int | None:
        """Index of the (first) obstacle that makes ``cell`` a barrier, or None."""
        if cell.key not in self._barrier:
            hit = None
            for i, ((H, h), idx) in enumerate(zip(self.obstacles, self.obstacle_index)):
                if self._in_region(cell, idx, H, h, "meets"):
                    hit = i
                    break
            self._barrier[cell.key] = hit
        return self._barrier[cell.key]

    def is_barrier(self, cell: Any) -> bool:
        return self.barrier_reason(cell) is not None

    def barrier_key(self) -> Callable[[str], bool] | None:
        """``is_barrier`` as a predicate on pattern keys, where the key alone decides it (every
        obstacle refined into the complex: a cell is a barrier iff all its bits of some obstacle
        say "inside"); else None. The planners use it to skip building barrier cells."""
        if not self.obstacles or any(i is None for i in self.obstacle_index):
            return None
        spans = []
        for i in self.obstacle_index:
            bits = self.complex.region_bits[i]
            if bits.size == 0:       # an obstacle with no face inside D covers D: all barrier
                return lambda key: True
            spans.append((int(bits[0]), int(bits[-1]) + 1))    # a region's bits are contiguous

        def is_barrier_key(key: str) -> bool:
            return any("1" not in key[a:b] for a, b in spans)
        return is_barrier_key

    def segment_free(self, a: Any, b: Any) -> bool:
        """Certificate of a multi-bit move (section 4.3 with N_max >= 2): whether the segment
        between the state parts of two cells' centres (or of two points) avoids the interior of
        every obstacle. On a refined complex the barrier cells tile the obstacles, so a free
        segment passes through free cells only; a move that jumps over an obstacle corner is
        refused."""
        zb = np.asarray(getattr(b, "centre", b), float)
        return bool(self.segments_free(a, zb[None, : self.complex.n_state])[0])

    def _grown(self, clearance) -> list:
        """Per obstacle (H, h, g): rows H z <= h + t g grow it by t times the box |d_j| <=
        ``clearance``_j (g = |H| clearance, each face pushed out by its support)."""
        c = np.broadcast_to(np.asarray(clearance, float), (self.complex.n_state,))
        return [(H, h, np.abs(H) @ c) for H, h in self.obstacles]

    def segments_free(self, a: Any, points, clearance=0.0) -> np.ndarray:
        """Per row p of ``points`` (states), whether the segment from the state part of ``a`` (a
        cell's centre or a point) to p avoids the interior of every obstacle, each first grown by
        the box |d_j| <= ``clearance``_j (per state coordinate, or one number) -- or by the
        largest fraction of it that leaves the start outside: a segment may go on as close to an
        obstacle as its start already is, no closer."""
        n = self.complex.n_state
        za = np.asarray(getattr(a, "centre", a), float)[:n]
        d = np.atleast_2d(np.asarray(points, float))[:, :n] - za
        free = np.ones(len(d), bool)
        for H, h, g in self._grown(clearance):
            excess = H @ za - h                     # > 0 on the rows the start lies beyond
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(g > 0, excess / g, np.where(excess > 0, np.inf, -np.inf))
            grow = float(np.clip(0.999 * t.max(), 0.0, 1.0)) * g
            # s in [0, 1] with H (za + s d) < h + grow - tol on every row: the interior is met
            slope, gap = d @ H.T, h + grow - self.tol - H @ za
            flat = np.abs(slope) < 1e-15
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.where(flat, 0.0, gap / slope)
            lo = np.max(np.where(~flat & (slope < 0), s, 0.0), axis=1, initial=0.0)
            hi = np.min(np.where(~flat & (slope > 0), s, 1.0), axis=1, initial=1.0)
            outside = np.any(flat & (gap <= 0), axis=1)        # parallel to a row, beyond it
            free &= ~((lo < hi) & ~outside)
        return free

    def push_out(self, points, clearance) -> np.ndarray:
        """``points`` (states, rows) moved to the clearance from every obstacle, where there is
        room: for an obstacle that is a box in the coordinates with ``clearance`` > 0, to the
        distance 1 from it measured in units of the clearance (straight out from its nearest
        point, so the points round its corners); for another polytope, out through the nearest
        face of it grown as in :meth:`segments_free`. Obstacle by obstacle, in turn; a point not
        freed so within the state domain, in as many moves as there are obstacles, stays."""
        P = np.array(np.atleast_2d(points), float)
        n = self.complex.n_state
        c = np.broadcast_to(np.asarray(clearance, float), (n,))
        lo, hi = self.complex.lower[:n], self.complex.upper[:n]
        for i, p in enumerate(P):
            q = p[:n].copy()
            for _ in range(len(self.obstacles) + 1):
                moved = [m for m in (_away(q, H, h, c) for H, h in self.obstacles) if m is not None]
                if not moved:
                    P[i, :n] = q
                    break
                q = moved[0]
                if np.any(q < lo) or np.any(q > hi):
                    break
        return P

    def is_target(self, cell: Any) -> bool:
        if cell.key not in self._target:
            H, h = self.target
            self._target[cell.key] = (not self.is_barrier(cell)) and self._in_region(
                cell, self.target_index, H, h, self.target_rule)
        return self._target[cell.key]

    def is_initial(self, cell: Any) -> bool:
        return cell.key == self.initial.key

    def labels_of(self, cell: Any) -> list[str]:
        """Sorted label names of a cell (``"initial"``, ``"target"``, ``"barrier"``)."""
        out = []
        if self.is_barrier(cell):
            out.append(LABEL_BARRIER)
        if self.is_initial(cell):
            out.append(LABEL_INITIAL)
        if self.is_target(cell):
            out.append(LABEL_TARGET)
        return sorted(out)

    __call__ = labels_of

    def describe(self) -> dict:
        """JSON-able summary of how the labels were made."""
        return {"initial_key": self.initial.key, "initial_point": self.initial_point.tolist(),
                "target_rule": self.target_rule if self.target_index is None else "refined",
                "barrier_rule": ["refined" if i is not None else "meets" for i in self.obstacle_index],
                "target_index": self.target_index, "obstacle_index": list(self.obstacle_index)}


def _region_index(complex_: Any, region: tuple, given: int | None) -> int | None:
    if given is not None:
        n = len(getattr(complex_, "region_bits", []))
        if not 0 <= given < n:
            raise ValueError(f"region index {given} out of range: the complex has {n} regions")
        return int(given)
    for i, reg in enumerate(getattr(complex_, "regions", None) or []):
        try:
            if _same_region(region_hh(reg, complex_.n_state), region):
                return i
        except ValueError:
            continue
    return None


def _state_domain(complex_: Any) -> tuple[np.ndarray, np.ndarray] | None:
    lo, hi = getattr(complex_, "lower", None), getattr(complex_, "upper", None)
    if lo is None or hi is None:
        return None
    n = complex_.n_state
    return np.asarray(lo, float)[:n], np.asarray(hi, float)[:n]


def _away(q: np.ndarray, H: np.ndarray, h: np.ndarray, c: np.ndarray):
    """q moved to the clearance ``c`` from the obstacle H z <= h (``CellLabels.push_out``), or
    None where it is that far already."""
    on = c > 0
    rows = np.abs(H[:, on]) > 0
    slack = h - H[:, ~on] @ q[~on]                  # the obstacle's section at q's other coordinates
    if np.any(slack[~rows.any(axis=1)] < 0):        # beyond a row of the other coordinates
        return None
    if np.all(rows.sum(axis=1) <= 1):               # a box in the clearance coordinates
        Hon, b = H[rows.any(axis=1)][:, on], slack[rows.any(axis=1)]
        j = np.argmax(np.abs(Hon), axis=1)
        a = Hon[np.arange(len(j)), j]
        low = np.full(on.sum(), -np.inf)
        high = np.full(on.sum(), np.inf)
        np.maximum.at(low, j[a < 0], b[a < 0] / a[a < 0])
        np.minimum.at(high, j[a > 0], b[a > 0] / a[a > 0])
        near = np.clip(q[on], low, high)
        s = (q[on] - near) / c[on]
        d = float(np.linalg.norm(s))
        if d >= 1.0:
            return None
        if d > 1e-12:
            out = q.copy()
            out[on] = near + (1 + 1e-9) * s / d * c[on]
            return out
    g = np.abs(H) @ c                               # inside: out through the nearest grown face
    if not np.all(H @ q < h + g):
        return None
    norm = np.linalg.norm(H, axis=1)
    depth = (h + g - H @ q) / norm
    r = int(np.argmin(depth))
    return q + (depth[r] + 1e-9) * H[r] / norm[r]


def label_cells(
    complex_: Any,
    task: Any = None,
    *,
    initial_state: Sequence[float] | None = None,
    initial_input: Sequence[float] | None = None,
    target: Any = None,
    obstacles: Sequence[Any] | None = None,
    target_rule: str = "inside",
    target_index: int | None = None,
    obstacle_index: Sequence[int | None] | None = None,
    tol: float = 1e-7,
) -> CellLabels:
    """Label initial / target / barrier cells of ``complex_`` for a task (rules: module doc).

    ``task``: anything with ``initial_state``, ``target`` and ``obstacles`` (``na_envs.task.Task``);
    the keyword arguments override its fields. ``target_index`` / ``obstacle_index``: the
    complex's region numbers of these regions; by default found by matching (H, h) against
    ``complex_.regions`` when the complex has that attribute, else the unrefined rules apply.
    """
    if target_rule not in TARGET_RULES:
        raise ValueError(f"target_rule must be one of {TARGET_RULES}, got {target_rule!r}")
    n = complex_.n_state
    x0 = initial_state if initial_state is not None else getattr(task, "initial_state", None)
    tgt = target if target is not None else getattr(task, "target", None)
    obs = obstacles if obstacles is not None else getattr(task, "obstacles", ())
    if x0 is None or tgt is None:
        raise ValueError("label_cells needs an initial state and a target (from task or keywords)")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != n:
        raise ValueError(f"initial state must have {n} entries, got {x0.size}: {x0}")
    T = region_hh(tgt, n, "target")
    O = [region_hh(o, n, f"obstacle {i}") for i, o in enumerate(obs)]
    t_idx = _region_index(complex_, T, target_index)
    if obstacle_index is not None and len(obstacle_index) != len(O):
        raise ValueError(f"obstacle_index has {len(obstacle_index)} entries for {len(O)} obstacles")
    o_idx = [_region_index(complex_, o, None if obstacle_index is None else obstacle_index[i])
             for i, o in enumerate(O)]

    # the target region (within the state domain) must not lie inside an obstacle
    TH, Th = T
    dom = _state_domain(complex_)
    if dom is not None:
        TH, Th = np.vstack([TH, np.eye(n), -np.eye(n)]), np.r_[Th, dom[1], -dom[0]]
    tpoly = HPolytope(TH, Th)
    if tpoly.is_empty(tol):
        raise LabellingError(f"target region {_fmt(*T)} has no interior inside the state domain")
    for i, (H, h) in enumerate(O):
        if np.all(tpoly.support(H) <= h + tol):
            raise TargetInObstacleError(f"target region {_fmt(*T)} lies inside obstacle {i} {_fmt(H, h)}")

    for i, (H, h) in enumerate(O):
        if np.all(H @ x0 <= h):
            raise InitialInObstacleError(f"initial state x0={x0.tolist()} lies inside obstacle {i} {_fmt(H, h)}")
    if initial_input is None:
        lo, hi = getattr(complex_, "lower", None), getattr(complex_, "upper", None)
        if lo is None or hi is None:
            raise ValueError("complex has no lower/upper domain: pass initial_input")
        u0 = 0.5 * (np.asarray(lo, float)[n:] + np.asarray(hi, float)[n:])
    else:
        u0 = np.asarray(initial_input, dtype=float).reshape(-1)
    if u0.size != complex_.n_input:
        raise ValueError(f"initial input must have {complex_.n_input} entries, got {u0.size}: {u0}")
    z0 = np.r_[x0, u0]
    initial = complex_.cell_at(z0)
    labels = CellLabels(complex_, initial, z0, T, O, t_idx, o_idx, target_rule, tol)
    hit = labels.barrier_reason(initial)
    if hit is not None:
        raise InitialInObstacleError(
            f"initial state x0={x0.tolist()} (with u0={u0.tolist()}) lies in barrier cell {initial.key}, "
            f"which meets obstacle {hit} {_fmt(*O[hit])}")
    return labels
