"""Waypoints along a plan (``tracking="waypoints"``): the free regions a cell path passes through.

The cells of a complex cut along the obstacle faces carry, besides their neuron bits, one bit per
obstacle face; cells with the same obstacle-face bits lie in the same free region between the
obstacles (on the same side of every face). A plan's cells, grouped by those bits in order, say on
which side of each obstacle to go: the route. ``WaypointRoute.reference(x)`` gives the tube-MPC
the next region's centre (in the position coordinates; the other coordinates keep the goal's) as
its reference, and the goal once the route's last two regions are reached. A state off the route
re-plans from its cell (``replan(cell) -> Plan``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ..cells.keys import key_pattern, pattern_key


class WaypointRoute:
    """The route of a plan through the free regions, and the reference it gives per state.

    ``complex_``: the ``CellComplex``; ``obstacle_bits``: the obstacle-face bits (int array);
    ``x_goal``, ``u_ref``: the goal and its holding input; ``goal_dims``: the state coordinates a
    waypoint leaves at the goal's value (those that are no positions); ``replan(cell)``: a plan from
    a cell (ValueError if none can start there).
    """

    def __init__(self, complex_, obstacle_bits, x_goal, u_ref, goal_dims, replan: Callable):
        self.complex = complex_
        self.obstacle_bits = np.asarray(obstacle_bits, int)
        self.x_goal, self.u_ref = np.asarray(x_goal, float), np.asarray(u_ref, float)
        self.goal_dims = np.asarray(goal_dims, int)
        self.replan = replan
        self.regions: list[str] = []           # obstacle-face signatures, in the plan's order
        self.boxes: list = []                  # per region, the state bounding box [lo, hi]
        self.replans = 0

    def signature(self, pattern) -> str:
        """The obstacle-face bits of a pattern, as a key: which free region it lies in."""
        return pattern_key(np.asarray(pattern)[self.obstacle_bits])

    def set_plan(self, plan) -> None:
        """Group the plan's cells by obstacle-face bits: the free regions it passes, in order."""
        self.regions, self.boxes = [], []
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
                self.boxes.append([lo, hi])
            else:
                box = self.boxes[-1]
                box[0], box[1] = np.minimum(box[0], lo), np.maximum(box[1], hi)

    def reference(self, x):
        """(x_ref, u_ref) for the measured state x (module docstring)."""
        if len(self.regions) <= 1:
            return self.x_goal, self.u_ref
        cx = self.complex
        z = np.clip(np.concatenate([x, self.u_ref]), cx.lower, cx.upper)
        sig = self.signature(cx.bits_at(z))
        if sig not in self.regions:
            try:
                self.set_plan(self.replan(cx.cell_at(z)))
                self.replans += 1
            except ValueError:
                pass
            if sig not in self.regions:
                return self.x_goal, self.u_ref
        k = len(self.regions) - 1 - self.regions[::-1].index(sig)
        if k >= len(self.regions) - 2:
            return self.x_goal, self.u_ref
        lo, hi = self.boxes[k + 1]
        x_ref = self.x_goal.copy()
        x_ref[: len(lo)] = (lo + hi) / 2
        x_ref[self.goal_dims] = self.x_goal[self.goal_dims]
        return x_ref, self.u_ref
