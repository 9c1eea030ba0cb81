"""Task data shared by the environments and the agents (docs/interfaces.md, "Task data").

Plain numpy data: the state domain box X, the input box U, the sampling time, the initial state
(or set), the target region and the obstacle regions. Regions are always over the full state
(a box that does not restrict a dimension uses the domain bounds there), either axis-aligned
boxes (:class:`Box`) or H-polytopes ``{x : A x <= b}`` (:class:`Polytope`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _frozen_array(value, name: str, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric, got {value!r}") from err
    if arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}: {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``{x : low <= x <= high}`` (closed; infinite bounds allowed)."""

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self):
        low = _frozen_array(self.low, "Box.low", 1)
        high = _frozen_array(self.high, "Box.high", 1)
        if low.shape != high.shape:
            raise ValueError(f"Box.low {low} and Box.high {high} have different shapes")
        if np.any(np.isnan(low)) or np.any(np.isnan(high)):
            raise ValueError(f"Box bounds contain NaN: low={low}, high={high}")
        if np.any(low > high):
            raise ValueError(f"Box.low {low} exceeds Box.high {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "_bounded", bool(np.isfinite(low).all() and np.isfinite(high).all()))

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.low + self.high)

    def contains(self, x, tol: float = 0.0):
        """True where ``low - tol <= x <= high + tol``; x of shape (n,) or (N, n)."""
        x = np.asarray(x, dtype=np.float64)
        low, high = (self.low, self.high) if tol == 0 else (self.low - tol, self.high + tol)
        if x.ndim == 1:
            return bool((x >= low).all() and (x <= high).all())
        return ((x >= low) & (x <= high)).all(axis=-1)

    def as_polytope(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, h) with ``H x <= h`` equal to the box; rows of infinite bounds are left out."""
        eye = np.eye(self.dim)
        H = np.vstack([eye, -eye])
        h = np.concatenate([self.high, -self.low])
        keep = np.isfinite(h)
        return H[keep], h[keep]

    def sample(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform sample(s) from a bounded box with ``rng``."""
        if not self._bounded:
            raise ValueError(f"cannot sample uniformly from an unbounded box {self}")
        size = self.dim if n is None else (n, self.dim)
        return rng.uniform(self.low, self.high, size=size)


@dataclass(frozen=True, eq=False)
class Polytope:
    """H-polytope ``{x : A x <= b}`` in state coordinates."""

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        A = _frozen_array(self.A, "Polytope.A", 2)
        b = _frozen_array(self.b, "Polytope.b", 1)
        if A.shape[0] != b.shape[0]:
            raise ValueError(f"Polytope.A has {A.shape[0]} rows but b has {b.shape[0]} entries")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ValueError(f"Polytope data must be finite: A={A}, b={b}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @property
    def dim(self) -> int:
        return int(self.A.shape[1])

    def contains(self, x, tol: float = 0.0):
        """True where ``A x <= b + tol``; x of shape (n,) or (N, n)."""
        x = np.asarray(x, dtype=np.float64)
        inside = (x @ self.A.T <= self.b + tol).all(axis=-1)
        return bool(inside) if np.ndim(inside) == 0 else inside

    def as_polytope(self) -> tuple[np.ndarray, np.ndarray]:
        return self.A.copy(), self.b.copy()


Region = Box | Polytope


@dataclass(frozen=True, eq=False)
class Task:
    """What an agent may know about a benchmark: domains, timing and regions (no dynamics)."""

    name: str
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    dt: float
    initial_state: np.ndarray
    initial_box: Box | None
    target: Region
    obstacles: tuple[Region, ...] = ()
    state_names: tuple[str, ...] = field(default=())
    action_names: tuple[str, ...] = field(default=())
    # Declared bound on the additive disturbance's effect on one control step, per state dim
    # (|x+ - f(x, u)| <= disturbance_bound componentwise), or None when the task has none.
    disturbance_bound: np.ndarray | None = None

    def __post_init__(self):
        for name, ndim in (("state_low", 1), ("state_high", 1), ("action_low", 1),
                           ("action_high", 1), ("initial_state", 1)):
            object.__setattr__(self, name, _frozen_array(getattr(self, name), f"Task.{name}", ndim))
        n, m = self.state_low.shape[0], self.action_low.shape[0]
        if self.state_high.shape != (n,) or self.initial_state.shape != (n,):
            raise ValueError(f"Task {self.name!r}: state_high/initial_state must have length {n}")
        if self.action_high.shape != (m,):
            raise ValueError(f"Task {self.name!r}: action_high must have length {m}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"Task {self.name!r}: dt must be positive, got {self.dt!r}")
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for region in (self.target, self.initial_box, *self.obstacles):
            if region is not None and region.dim != n:
                raise ValueError(f"Task {self.name!r}: region {region} is not over all {n} states")
        if self.disturbance_bound is not None:
            bound = _frozen_array(self.disturbance_bound, f"Task.disturbance_bound", 1)
            if bound.shape != (n,) or np.any(bound < 0):
                raise ValueError(f"Task {self.name!r}: disturbance_bound must be {n} numbers >= 0, got {bound}")
            object.__setattr__(self, "disturbance_bound", bound)
        if self.state_names and len(self.state_names) != n:
            raise ValueError(f"Task {self.name!r}: {len(self.state_names)} state names for {n} states")
        if self.action_names and len(self.action_names) != m:
            raise ValueError(f"Task {self.name!r}: {len(self.action_names)} action names for {m} inputs")

    @property
    def n_state(self) -> int:
        return int(self.state_low.shape[0])

    @property
    def n_action(self) -> int:
        return int(self.action_low.shape[0])

    @property
    def state_box(self) -> Box:
        return Box(self.state_low, self.state_high)

    @property
    def action_box(self) -> Box:
        return Box(self.action_low, self.action_high)


def as_region(spec, state_low, state_high, name: str = "region") -> Region:
    """A full-state region from a user specification.

    ``spec`` is a :class:`Box` or :class:`Polytope` (over all n states, or over the first k < n
    states: a box is completed with the domain bounds, a polytope with zero columns), or a pair
    ``(low, high)`` of length-k sequences (k <= n), read as a box over the first k states.
    """
    state_low = np.asarray(state_low, dtype=np.float64)
    state_high = np.asarray(state_high, dtype=np.float64)
    n = state_low.shape[0]
    if isinstance(spec, Polytope):
        k = spec.dim
        if k > n:
            raise ValueError(f"{name} polytope has {k} columns, more than the {n} states")
        return spec if k == n else Polytope(np.hstack([spec.A, np.zeros((spec.A.shape[0], n - k))]), spec.b)
    if isinstance(spec, Box):
        low, high = spec.low, spec.high
    else:
        try:
            low, high = spec
            low = np.asarray(low, dtype=np.float64).reshape(-1)
            high = np.asarray(high, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name} must be a Box, a Polytope or a (low, high) pair, got {spec!r}") from err
    k = low.shape[0]
    if high.shape[0] != k or k == 0 or k > n:
        raise ValueError(f"{name} bounds {low}, {high} must have equal length between 1 and {n}")
    return Box(np.concatenate([low, state_low[k:]]), np.concatenate([high, state_high[k:]]))


def region_centre_and_weights(region: Region, state_low, state_high) -> tuple[np.ndarray, np.ndarray]:
    """Centre of a region and per-dimension weights for a normalised distance to it.

    A box's centre is its midpoint; only the dimensions the box restricts (finite and narrower
    than the domain) get weight ``1 / domain width``, the others 0. A polytope's centre is its
    Chebyshev centre (clipped to the domain), with weight ``1 / domain width`` on every dimension.
    """
    state_low = np.asarray(state_low, dtype=np.float64)
    state_high = np.asarray(state_high, dtype=np.float64)
    width = state_high - state_low
    if isinstance(region, Box):
        restricted = (np.isfinite(region.low) & np.isfinite(region.high)
                      & ((region.high - region.low) < width - 1e-12))
        centre = np.where(restricted, region.centre, 0.5 * (state_low + state_high))
        return centre, np.where(restricted, 1.0 / width, 0.0)
    from scipy.optimize import linprog

    A, b = region.as_polytope()
    norms = np.linalg.norm(A, axis=1)
    n = A.shape[1]
    res = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.hstack([A, norms[:, None]]), b_ub=b,
                  bounds=[*zip(state_low, state_high), (0, None)], method="highs")
    if res.status != 0:
        raise ValueError(f"polytope region {region} has no point inside the domain")
    return res.x[:n], 1.0 / width
