"""Waypoints along a plan (``tracking="waypoints"``): the free regions a cell path passes through.

The cells of a complex cut along the obstacle faces carry, besides their neuron bits, one bit per
obstacle face; cells with the same obstacle-face bits lie in the same free region between the
obstacles (on the same side of every face's hyperplane). A plan's cells S_0 ... S_k (the path of
Def. 15), grouped by those bits in order, say on which side of each obstacle to go: the route's
regions R_0 ... R_L. Its waypoints c_1 ... c_L are the regions' centres (of the bounding box of
the plan's cells in them, in the position coordinates; the other coordinates keep the goal's),
then the goal. With box obstacles the faces' hyperplanes cut the plane into a grid of rectangles;
two consecutive regions of a facet path share a whole edge, and their union is a rectangle, free
and convex: a state in R_k may always head straight for c_(k+1).

That next centre alone is a poor reference, though. A thin region between two nearby face lines
has its centre a few centimetres from the region before, and a car that cannot move sideways
parks next to it, still outside (the QP's optimum is a fixed point: the tracking error left costs
less than a manoeuvre); and a shortest plan runs along the obstacles' faces, where the tube-MPC's
tightened rows leave no room. So ``WaypointRoute.reference(x)`` is a pursuit point. For a state in
region R_k, the polyline c_(k+1), ..., c_L, goal is sampled every ``step``, and each sample moved
out of the obstacles grown by ``clearance`` where there is room. The reference is the farthest
sample that x sees with half that clearance (the segment from x misses every obstacle grown so, or
comes no closer to one than x already is: the samples beyond a bend at a grown corner come in
sight before the corner is reached) and that lies within ``reach`` of x; the first sample in
sight where none lies within reach; else c_(k+1) (the goal from the last region). The reach keeps
the point on the route near the state: a quadratic tracking cost pulls the state towards a far
point's lateral offset at once, off the route and into the obstacles' shadow.

A state that has left the route on such a shortcut keeps the polyline after the last route region
it was in; one off the route with nothing ahead in sight re-plans from its cell
(``replan(cell) -> Plan``). Every episode starts again from the learned plan (``restart``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ..cells.keys import key_pattern, pattern_key


class WaypointRoute:
    """The route of a plan through the free regions, and the reference it gives per state.

    ``complex_``: the ``CellComplex`` the plans are made on; ``obstacle_bits``: the obstacle-face
    bits (int array); ``x_goal``, ``u_ref``: the goal and its holding input; ``goal_dims``: the
    state coordinates a waypoint leaves at the goal's value (those that are no positions);
    ``replan(cell)``: a plan from a cell (ValueError if none can start there); ``obstacles``:
    the obstacle geometry (``CellLabels``: ``segments_free(x, points, clearance)`` and
    ``push_out(points, clearance)``); ``step``: the polyline's sampling step per state coordinate
    (> 0 on the positions); ``clearance`` and ``reach``: per state coordinate; ``obstacles=None``:
    no pursuit point, always c_(k+1).
    """

    def __init__(self, complex_, obstacle_bits, x_goal, u_ref, goal_dims, replan: Callable,
                 obstacles=None, step=None, clearance=0.0, reach=np.inf):
        self.complex = complex_
        self.obstacle_bits = np.asarray(obstacle_bits, int)
        self.x_goal, self.u_ref = np.asarray(x_goal, float), np.asarray(u_ref, float)
        self.goal_dims = np.asarray(goal_dims, int)
        self.replan = replan
        if obstacles is not None and (step is None or not np.any(np.asarray(step) > 0)):
            raise ValueError(f"a pursuit point needs a sampling step > 0 on some coordinate, got {step!r}")
        self.obstacles = obstacles
        self.step = None if step is None else np.asarray(step, float)
        self.clearance = np.asarray(clearance, float)
        self.reach = np.broadcast_to(np.asarray(reach, float), self.x_goal.shape)
        self.regions: list[str] = []           # obstacle-face signatures, in the plan's order
        self.boxes: list = []                  # per region, the state bounding box [lo, hi]
        self.replans = 0
        self.progress = 0                      # index of the last route region the state was in
        self.samples = np.zeros((0, self.x_goal.size))   # the sampled polyline c_1, ..., goal
        self.first: list[int] = []             # per region j >= 1, the index of c_j's sample
        self._learned: tuple = ()              # the learned plan's route

    def signature(self, pattern) -> str:
        """The obstacle-face bits of a pattern, as a key: which free region it lies in."""
        return pattern_key(np.asarray(pattern)[self.obstacle_bits])

    def set_plan(self, plan) -> None:
        """Follow ``plan`` from now on and start every episode from it (``restart``)."""
        self._follow(plan)
        self._learned = (self.regions, self.boxes, self.samples, self.first)
        self.restart()

    def restart(self) -> None:
        """Back to the plan given to ``set_plan``, no re-plans counted: an episode's start."""
        regions, boxes, self.samples, first = self._learned
        self.regions, self.boxes, self.first = list(regions), list(boxes), list(first)
        self.replans = self.progress = 0

    def _follow(self, plan) -> None:
        """Group the plan's cells by obstacle-face bits: the free regions it passes, in order;
        with a pursuit point, sample the polyline through their centres."""
        self.regions, self.boxes, self.progress = [], [], 0
        self.samples, self.first = np.zeros((0, self.x_goal.size)), []
        if plan is None or not plan.reached:
            return
        n = self.x_goal.size
        for key in plan.keys:
            cell = self.complex.cell(key_pattern(key))
            sig = self.signature(cell.pattern)
            lo, hi = cell.polytope.bounding_box()
            lo, hi = lo[:n], hi[:n]
            if not self.regions or self.regions[-1] != sig:
                self.regions.append(sig)
                self.boxes.append((lo, hi))
            else:
                box = self.boxes[-1]
                self.boxes[-1] = (np.minimum(box[0], lo), np.maximum(box[1], hi))
        if self.obstacles is not None:
            self._sample()

    def waypoint(self, j: int) -> np.ndarray:
        """c_j, the centre of region j (j >= 1); the goal after the last region."""
        if j >= len(self.regions):
            return self.x_goal
        lo, hi = self.boxes[j]
        w = (lo + hi) / 2
        w[self.goal_dims] = self.x_goal[self.goal_dims]
        return w

    def _sample(self) -> None:
        """The polyline c_1, ..., c_L, goal sampled every ``step`` and moved out of the grown
        obstacles (``samples``, in order; ``first[j - 1]``: the sample of c_j)."""
        corners = [self.waypoint(j) for j in range(1, len(self.regions) + 1)]
        pts, on = [corners[0]], self.step > 0
        self.first = [0]
        for p, q in zip(corners, corners[1:]):
            n = max(1, int(np.ceil(np.max(np.abs(q - p)[on] / self.step[on]))))
            pts += [p + t * (q - p) for t in np.arange(1, n + 1) / n]
            self.first.append(len(pts) - 1)
        self.samples = self.obstacles.push_out(np.array(pts), self.clearance)

    def _z(self, x):
        """The joint point (x, u_ref), clipped to the complex's domain."""
        return np.clip(np.concatenate([x, self.u_ref]), self.complex.lower, self.complex.upper)

    def _region_index(self, x):
        """Index of x's region on the route (its last occurrence), or None off the route."""
        sig = self.signature(self.complex.bits_at(self._z(x)))
        if sig not in self.regions:
            return None
        return len(self.regions) - 1 - self.regions[::-1].index(sig)

    def _ahead(self, x):
        """The pursuit point on the polyline after region ``progress`` (module docstring), or
        None where no sample is in sight."""
        if self.obstacles is None:
            return None
        pts = self.samples[self.first[self.progress]:]    # from c_(progress + 1) on
        seen = np.flatnonzero(self.obstacles.segments_free(x, pts, self.clearance / 2))
        if not seen.size:
            return None
        on = self.step > 0                          # the positions
        near = seen[np.all(np.abs(pts[seen] - x)[:, on] <= self.reach[on], axis=1)]
        return pts[near[-1] if near.size else seen[0]]

    def reference(self, x):
        """(x_ref, u_ref) for the measured state x (module docstring)."""
        if not self.regions:
            return self.x_goal, self.u_ref
        x = np.asarray(x, float)
        k = self._region_index(x)
        if k is not None:
            self.progress = k
        w = self._ahead(x)
        if w is None and k is None:         # off the route, nothing ahead in sight: re-plan
            try:
                self._follow(self.replan(self.complex.cell_at(self._z(x))))
                self.replans += 1
            except ValueError:              # no plan from here: the old route is kept
                pass
            k = self._region_index(x)
            if k is None:
                return self.x_goal, self.u_ref
            self.progress = k
            w = self._ahead(x)
        return (self.waypoint(self.progress + 1) if w is None else w), self.u_ref
