"""The state-space cost-to-go of the obstacle map: an exact, consistent A* heuristic (DESIGN.md
"Planning", "Scale").

The obstacle map is known before any cell is built. For the geometric edge cost measured on two
position coordinates (:class:`~.costs.GeometricCost` with ``dims`` of size 2), the cost of a cell
path is the length of the polyline through its cells' centres. Each segment of that polyline is
obstacle-free (facet moves, N_max = 1: two adjacent free cells lie on the outside of a common face
of every obstacle, a convex half-plane; multi-bit moves: certified by :func:`segment_free`), and
the polyline ends in the target box. So the length of the shortest obstacle-free path from a
cell's centre to the target box -- the *geodesic distance* V_X -- is a lower bound on the cell
cost-to-go (admissible), and V_X(a) <= |a - b| + V_X(b) for every free segment (consistent).

A cost measuring more coordinates (a heading beside x, y; the plane is the first two measured,
the obstacles' boxes span the others): with the plane part V_X and the distance r of the other
coordinates to the target box, h = sqrt(V_X^2 + r^2). It is still a lower bound, since a path's
summed steps |(a_i, b_i)| are at least |(sum |a_i|, sum |b_i|)| (Minkowski), and still consistent,
since both parts are (|(g + c, t + d)| <= |(g, t)| + |(c, d)|).

Among polygonal obstacles in the plane that distance is exact on the *visibility graph*: the
shortest path bends only at obstacle corners (Lozano-Perez & Wesley 1979). Here: box obstacles
over the two coordinates; corners are Dijkstra-labelled with their distance to the target once
(``O(V^2 B)`` segment tests, V corners, B boxes); a query point takes the best visible corner or the
target directly. Relaxations keep it admissible and consistent: obstacles that are not boxes over
the two coordinates spanning the others, or that meet the target box, are left out (fewer
obstacles, shorter paths); boxes touching the domain's border are extended beyond it (no path along
a zero-width strip outside the domain).
"""
from __future__ import annotations

import heapq
import math
from typing import Any, Sequence

import numpy as np

_TOL = 1e-9


def _blocked(p: np.ndarray, q: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Whether segment p[i] -> q[i] meets the open interior of any box (Liang-Barsky clipping).

    ``p``, ``q``: (N, 2); ``boxes``: (B, 4) rows (xlo, ylo, xhi, yhi). Returns (N,) bool."""
    if boxes.size == 0:
        return np.zeros(len(p), bool)
    d = (q - p)[:, None, :]                                   # (N, 1, 2)
    lo = boxes[None, :, :2] + _TOL
    hi = boxes[None, :, 2:] - _TOL
    p3 = p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - p3) / d
        t2 = (hi - p3) / d
    tmin = np.where(d != 0, np.minimum(t1, t2), np.where((p3 > lo) & (p3 < hi), -np.inf, np.inf))
    tmax = np.where(d != 0, np.maximum(t1, t2), np.where((p3 > lo) & (p3 < hi), np.inf, -np.inf))
    enter = np.maximum(tmin.max(axis=2), 0.0)
    leave = np.minimum(tmax.min(axis=2), 1.0)
    return (enter < leave).any(axis=1)


def segment_free(p: Sequence[float], q: Sequence[float], boxes: np.ndarray) -> bool:
    """Whether the segment p -> q (2 coordinates) avoids the open interior of every box."""
    return not bool(_blocked(np.asarray(p, float)[None, :2], np.asarray(q, float)[None, :2],
                             np.asarray(boxes, float).reshape(-1, 4))[0])


def plane_boxes(obstacles: Sequence[Any], dims: Sequence[int], state_low, state_high,
                exclude_low=None, exclude_high=None) -> np.ndarray:
    """(B, 4) boxes over the coordinates ``dims`` of the obstacles that block every point of their
    projection: boxes (``low``/``high``) spanning the state domain in the other coordinates.
    Others (polytopes, partial boxes) and boxes meeting the box ``exclude_low..high`` (the target)
    are left out; faces on the domain's border are pushed out by the domain's width."""
    dims = np.asarray(dims, int)
    lo_d, hi_d = np.asarray(state_low, float), np.asarray(state_high, float)
    other = np.setdiff1d(np.arange(lo_d.size), dims)
    width = (hi_d - lo_d)[dims]
    out = []
    for ob in obstacles:
        if not (hasattr(ob, "low") and hasattr(ob, "high")):
            continue
        low, high = np.asarray(ob.low, float), np.asarray(ob.high, float)
        if np.any(low[other] > lo_d[other] + _TOL) or np.any(high[other] < hi_d[other] - _TOL):
            continue
        low, high = low[dims].copy(), high[dims].copy()
        if exclude_low is not None and np.all(low < np.asarray(exclude_high)) \
                and np.all(high > np.asarray(exclude_low)):
            continue
        low = np.where(low <= lo_d[dims] + _TOL, low - width, low)
        high = np.where(high >= hi_d[dims] - _TOL, high + width, high)
        out.append([*low, *high])
    return np.asarray(out, float).reshape(-1, 4)


class GeodesicHeuristic:
    """V_X(cell): shortest obstacle-free distance from the cell's centre to the target box in the
    plane of the first two coordinates the geometric cost measures, combined with the distance of
    the others to the target box (module doc: admissible and consistent).

    ``cost``: a :class:`~.costs.GeometricCost` measuring at least two coordinates;
    ``low``/``high``: the target box in those coordinates; ``boxes``: obstacle boxes over the plane
    from :func:`plane_boxes`. Values are cached per cell key. ``distance(p)`` evaluates a point of
    the measured coordinates.
    """

    def __init__(self, cost: Any, low: Sequence[float], high: Sequence[float], boxes: np.ndarray):
        dims = getattr(cost, "dims", None)
        if dims is None or len(dims) < 2:
            raise ValueError(f"GeodesicHeuristic needs a cost measuring >= 2 coordinates, got dims={dims!r}")
        self.cost = cost
        low, high = np.asarray(low, float), np.asarray(high, float)
        if low.shape != (len(dims),) or high.shape != low.shape or np.any(low > high):
            raise ValueError(f"target box must be {len(dims)} coordinates with low <= high, "
                             f"got {low!r}, {high!r}")
        self.low, self.high = low[:2], high[:2]
        self.rest_low, self.rest_high = low[2:], high[2:]
        self.boxes = np.asarray(boxes, float).reshape(-1, 4)
        self._cache: dict[str, float] = {}
        corners = np.array([[b[i], b[j]] for b in self.boxes for i, j in ((0, 1), (2, 1), (0, 3), (2, 3))],
                           float).reshape(-1, 2)
        inside = np.zeros(len(corners), bool)
        for b in self.boxes:      # a corner inside another box is never on a shortest path
            inside |= np.all((corners > b[:2] + _TOL) & (corners < b[2:] - _TOL), axis=1)
        self.corners = corners[~inside]
        self.corner_value = self._label_corners()

    def _direct(self, pts: np.ndarray) -> np.ndarray:
        """Distance to the target box where the segment to its nearest point is free, else inf."""
        near = np.clip(pts, self.low, self.high)
        dist = np.linalg.norm(pts - near, axis=1)
        return np.where(_blocked(pts, near, self.boxes), np.inf, dist)

    def _label_corners(self) -> np.ndarray:
        """Dijkstra from the target over the visibility graph of the corners."""
        c = self.corners
        n = len(c)
        value = self._direct(c) if n else np.zeros(0)
        if n == 0:
            return value
        ii, jj = np.triu_indices(n, 1)
        free = ~_blocked(c[ii], c[jj], self.boxes)
        adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        for i, j, ok in zip(ii, jj, free):
            if ok:
                d = float(np.linalg.norm(c[i] - c[j]))
                adj[i].append((j, d))
                adj[j].append((i, d))
        heap = [(v, i) for i, v in enumerate(value) if math.isfinite(v)]
        heapq.heapify(heap)
        done = np.zeros(n, bool)
        while heap:
            v, i = heapq.heappop(heap)
            if done[i]:
                continue
            done[i] = True
            for j, d in adj[i]:
                if v + d < value[j]:
                    value[j] = v + d
                    heapq.heappush(heap, (v + d, j))
        return value

    def distance(self, p: Sequence[float]) -> float:
        """h at a point of the measured coordinates: V_X of its first two (inf where no free path
        reaches the target), with the others' distance to the target box (module doc)."""
        p = np.asarray(p, float).ravel()
        if p.size != 2 + self.rest_low.size:
            raise ValueError(f"point must have {2 + self.rest_low.size} coordinates, got {p.size}")
        plane, rest = p[None, :2], p[2:]
        best = float(self._direct(plane)[0])
        if len(self.corners):
            pts = np.repeat(plane, len(self.corners), axis=0)
            via = np.linalg.norm(self.corners - plane, axis=1) + self.corner_value
            via[_blocked(pts, self.corners, self.boxes)] = np.inf
            best = min(best, float(via.min()))
        r = rest - np.clip(rest, self.rest_low, self.rest_high)
        return math.hypot(best, float(np.linalg.norm(r))) if r.size else best

    def __call__(self, cell: Any) -> float:
        v = self._cache.get(cell.key)
        if v is None:
            v = self._cache[cell.key] = self.distance(self.cost.project(cell.centre))
        return v
