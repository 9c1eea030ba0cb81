"""The cell complex of a ReLU network over the joint state-input box D = X x U (section 3.2).

(Over 500 lines: the lazy complex and its fast path for one hidden layer -- the row table, the
row layouts, duplicate-row groups and facet decisions -- share the complex's caches; the eager
BSP is in ``enumerate``, the keys in ``keys``.)

A cell is an activation pattern (eq. 12) whose polytope {z in D : every bit has its sign} has a
Chebyshev radius > tol; on it the net is affine, x_next = A x + B u + c (eq. 14).

Bits: the n_neurons neurons first (network order), then one bit per face of each task region.
Bit k has a hyperplane s_k(z) = a_k.z + beta_k (for neurons of layer l it depends on the bits of
layers < l, eq. 19); bit k is 1 iff s_k(z) >= 0.  For a region {x : H x <= h} given in STATE
coordinates, face r has s_r(z) = H_r x - h_r (zeros for the input columns), so bit 1 means
"outside that face" and a cell lies inside the region iff all the region's bits are 0.
A face that does not cut D (its slab within D is thinner than 2 tol, e.g. a box face lying on a
domain wall, or a face outside D) keeps its bit, constant on D; it never splits a cell.

Coincident faces: faces of several regions (or a face and a first-layer neuron) may lie on one
hyperplane (two boxes sharing a face plane, an obstacle face flush with the target's, heading
slices sharing an edge).  Each face keeps its own bit (so `region_bits` and region membership are
unchanged), and such bits form a plane group (:meth:`CellComplex._plane_data`): crossing the plane
flips every bit of the group at once, so a neighbour (Def. 11) flips its facet bit's
:meth:`CellComplex.flip_set`, and the planners count a group as one flip
(:meth:`CellComplex.plane_distance`).  With no coincident faces every flip set is one bit.

Two ways to get cells, the same :class:`Cell` objects:

* eager, :meth:`CellComplex.enumerate`: the BSP of Fig. 6, bit by bit (layer by layer for deep
  nets), breadth-first and vectorised.  Known interior points ("witnesses": random points of D
  and every Chebyshev centre found so far) decide most splits without an LP: a child holding a
  witness with slack > tol is non-empty.  Only a side with no witness costs one Chebyshev LP.
* lazy, :meth:`cell_at`, :meth:`cell`, :meth:`neighbours` (Def. 11), cached.

One hidden layer (fixed hyperplanes, the planner's hot path): a cell's rows are sign flips of a
precomputed table; a neighbour is built from its parent's Chebyshev-form rows with one row negated
(duplicate merging redone only within that row's group of parallel rows), and the facets of a
cell are decided by DAQP's minrep (redundant rows) and the flipped cells themselves (a non-empty
flip proves the facet), so a neighbour query costs one minrep and one Chebyshev LP per new cell.
"""

from __future__ import annotations

import json
import time
from collections import deque
from pathlib import Path
from typing import Callable

import numpy as np

from ..geometry import lp
from ..model.network import ReLUNetwork
from ..geometry.polytope import ZERO_ROW, HPolytope, normalise_rows
from .keys import flipped_key, key_pattern, pattern_key
from ..compiled import kernel_array
from .network_rollout import network_rollout


class Cell:
    """One cell: pattern, key, affine map (A, B, c), and (computed on first use) its polytope with
    essential rows only, `facet_bits` (per polytope row: the bit it comes from, -1 for a domain
    wall), Chebyshev `centre`/`radius`, and per facet a relative-interior point (`facet_points`)."""

    def __init__(self, complex_: "CellComplex", pattern: np.ndarray, interior_point: np.ndarray,
                 full: HPolytope | None = None, bits: np.ndarray | None = None, ball=None,
                 key: str | None = None):
        self._cx = complex_
        self.pattern = pattern
        self.key = pattern_key(pattern) if key is None else key
        self.interior_point = interior_point    # a point strictly inside (slack > tol)
        self._full, self._bits = full, bits     # all rows (normalised, deduplicated) and their bits
        self._ball = ball
        self._ess = None
        self._affine = None
        # fixed hyperplanes: table row signs, the rows kept (_Layout) and the Chebyshev form
        self._signs = self._layout = self._form = None

    def __repr__(self) -> str:
        return f"Cell({self.key})"

    @property
    def full_polytope(self) -> HPolytope:
        """All rows (walls and every bit), normalised and deduplicated; see `full_bits`."""
        if self._full is None:
            self._full, self._bits = self._cx.cell_polytope(self.pattern)
        return self._full

    @property
    def full_bits(self) -> np.ndarray:
        self.full_polytope
        return self._bits

    # affine map ----------------------------------------------------------
    def _aff(self):
        if self._affine is None:
            self._affine = self._cx.network.affine(self.pattern)
        return self._affine

    @property
    def A(self) -> np.ndarray:
        return self._aff()[0]

    @property
    def B(self) -> np.ndarray:
        return self._aff()[1]

    @property
    def c(self) -> np.ndarray:
        return self._aff()[2]

    # geometry ---------------------------------------------------------------
    def _ballc(self):
        if self._ball is None:
            self._ball = self.full_polytope.chebyshev_ball()
        return self._ball

    @property
    def centre(self) -> np.ndarray:
        return self._ballc()[0]

    @property
    def radius(self) -> float:
        return self._ballc()[1]

    def _essential(self):
        if self._ess is None:
            full = self.full_polytope
            full._ball = self._ballc()
            idx, pts, rad = full.facets(self._cx.tol, candidates=self._crossings)
            poly = full.essential(self._cx.tol)
            self._ess = (poly, self._bits[idx], pts, rad)
        return self._ess

    def _crossings(self, rows) -> np.ndarray:
        """Facet candidates for `rows` of the full polytope (see HPolytope.facets): for a bit row,
        where the segment from this cell's Chebyshev centre to that of the cell with the bit
        flipped (built and cached here, as neighbours() would) crosses the row's hyperplane.
        The flipped cell keeps every other row, so the hull of both balls meets the hyperplane in a
        facet ball of radius >= min(both radii) > tol.  NaN where the flipped pattern is empty."""
        full, bits = self._full, self._bits
        c = self.centre
        X = np.full((len(rows), c.size), np.nan)
        for k, i in enumerate(rows):
            bit = bits[i]
            if bit < 0:
                continue
            nb = self._cx._flip(self, self._cx.flip_set(int(bit)))
            if nb is None:
                continue
            w = nb.centre - c
            den = float(full.A[i] @ w)
            if den > 0:
                X[k] = c + ((full.b[i] - full.A[i] @ c) / den) * w
        return X

    @property
    def polytope(self) -> HPolytope:
        return self._essential()[0]

    @property
    def facet_bits(self) -> np.ndarray:
        return self._essential()[1]

    @property
    def facet_points(self) -> np.ndarray:
        return self._essential()[2]

    @property
    def facet_radii(self) -> np.ndarray:
        return self._essential()[3]

    @property
    def state_input_box(self):
        return self.polytope.bounding_box()


class Locator:
    """``CellComplex.locate`` as the controllers take it (a callable of z), with the complex's
    batch ``rollout``, which ``TubeMPC.rollout_modes`` uses where it is offered."""

    __slots__ = ("locate", "rollout")

    def __init__(self, complex_: "CellComplex"):
        self.locate, self.rollout = complex_.locate, complex_.rollout

    def __call__(self, z):
        return self.locate(z)


class CellComplex:
    """Cells of `network` over the box D = [lower, upper] (z-space), optionally refined by regions.

    regions : list of (H, h) pairs in STATE coordinates (H has n_state columns), or objects with
        `as_polytope() -> (H, h)` (na_envs.task Box/Polytope).  Each finite row is one extra bit;
        rows with h = +inf are dropped (no bit).
    tol : Chebyshev radius at or below which a set counts as empty (also the facet threshold).
    """

    def __init__(self, network: ReLUNetwork, lower, upper, regions=None, tol: float = 1e-7,
                 n_witness: int | None = None, seed: int = 0):
        if not isinstance(network, ReLUNetwork):
            raise ValueError(f"network must be a ReLUNetwork, got {type(network).__name__}")
        self.network = network
        d = network.dim
        lower = np.asarray(lower, dtype=float).reshape(-1)
        upper = np.asarray(upper, dtype=float).reshape(-1)
        if lower.size != d or upper.size != d:
            raise ValueError(f"domain bounds must have length d={d}, got lower {lower.size}, upper {upper.size}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ValueError(f"domain bounds must be finite, got lower={lower}, upper={upper}")
        if np.any(upper - lower <= 2 * tol):
            raise ValueError(f"empty or inverted domain: lower={lower}, upper={upper}")
        if not (tol > 0 and np.isfinite(tol)):
            raise ValueError(f"tol must be positive, got {tol!r}")
        self.lower, self.upper, self.tol = lower, upper, float(tol)
        self.n_state, self.n_input, self.dim = network.n_state, network.n_input, d
        self.n_neurons = network.n_neurons
        self.seed = int(seed)
        self.n_witness = n_witness
        # region faces -> rows s(z) = R z + r0 (bit 1 iff >= 0)
        self.regions = []
        R, r0, self.region_bits = [], [], []
        k = self.n_neurons
        for i, reg in enumerate(regions or []):
            H, h = reg.as_polytope() if hasattr(reg, "as_polytope") else reg
            H = np.atleast_2d(np.asarray(H, dtype=float))
            h = np.asarray(h, dtype=float).reshape(-1)
            if H.shape[1] != self.n_state or H.shape[0] != h.size:
                raise ValueError(f"region {i}: H of shape {H.shape} and h of shape {h.shape} must be (k, n_state={self.n_state}) and (k,)")
            if np.any(np.isnan(H)) or np.any(np.isnan(h)) or np.any(h == -np.inf):
                raise ValueError(f"region {i}: H/h contain NaN or h = -inf: h={h}")
            fin = np.isfinite(h)
            H, h = H[fin], h[fin]
            self.regions.append((H, h))
            R.append(np.hstack([H, np.zeros((H.shape[0], self.n_input))]))
            r0.append(-h)
            self.region_bits.append(np.arange(k, k + H.shape[0]))
            k += H.shape[0]
        self._R = np.vstack(R) if R else np.zeros((0, d))
        self._r0 = np.concatenate(r0) if r0 else np.zeros(0)
        self.n_bits = k
        self._hidden = list(zip(network.weights[:-1], network.biases[:-1]))
        # locate's first matmul: the first layer and the region faces stacked
        self._first = (np.vstack([self._hidden[0][0], self._R]),
                       np.concatenate([self._hidden[0][1], self._r0]), len(self._hidden[0][1]))
        self._cell_by_bits: dict[bytes, Cell] = {}     # locate's cache, keyed by the bits' bytes
        self._exact_by_bits: dict[bytes, Cell] = {}    # rollout's: cells of that very pattern
        W, b = network.weights, network.biases
        E, F = network.output_map
        flat = lambda arrays: np.concatenate([np.ravel(a) for a in arrays] or [np.zeros(0)])
        offsets = lambda arrays: np.cumsum([0] + [np.size(a) for a in arrays], dtype=np.int64)
        layers = (flat(W[1:-1]), offsets(W[1:-1]), flat(b[1:-1]), offsets(b[1:-1]),
                  np.array([len(bi) for bi in b[:-1]], np.int64), W[-1], b[-1], E, F)
        self._rollout_args = tuple(kernel_array(a, np.asarray(a).dtype) for a in (
            lower, upper, *self._first[:2], *layers))
        # the network alone: no clipping to D, no region faces (``feedback_rollout``)
        self._network_args = tuple(kernel_array(a, np.asarray(a).dtype) for a in (
            np.full(d, -np.inf), np.full(d, np.inf), W[0], b[0], *layers))
        n, m = self.n_state, self.n_input
        self._no_feedback = (np.zeros((0, m, n)), np.zeros((0, n)), np.zeros(m), np.zeros(m))
        self.locator = Locator(self)
        # region faces that do not cut D (e.g. a box face on a domain wall) have a constant bit
        # on D: they are never used to split (and never make a vertex degenerate)
        self._bit_const = np.full(k, -1, dtype=np.int8)
        if self._R.shape[0]:
            Rn = np.linalg.norm(self._R, axis=1)
            smax = np.maximum(self._R * upper, self._R * lower).sum(axis=1) + self._r0
            smin = np.minimum(self._R * upper, self._R * lower).sum(axis=1) + self._r0
            const = np.where(smax <= 2 * tol * Rn, 0, np.where(smin >= -2 * tol * Rn, 1, -1))
            self._bit_const[self.n_neurons:] = const
        self._cache: dict[str, Cell | None] = {}
        self.stats = {"lps": 0, "seconds": 0.0, "cells_built": 0, "cache_hits": 0, "empty": 0}
        wall_A = np.vstack([np.eye(d), -np.eye(d)])
        self._walls = (wall_A, np.r_[upper, -lower])
        self._row_bits = np.r_[np.full(2 * d, -1), np.arange(self.n_bits)]
        self._table = False     # fixed-hyperplane row data, built on first use (_row_table)
        self._layouts: dict[tuple, _Layout] = {}
        self._kept_memo: dict[tuple, tuple] = {}   # (id(parent layout), group signs) -> rows kept
        self._planes = None     # coincident-plane groups, built on first use (_plane_data)

    # ------------------------------------------------------------------ bits and hyperplanes
    def bit_hyperplanes(self, pattern) -> tuple[np.ndarray, np.ndarray]:
        """(S, s0): bit k of a point z of this pattern's cell is [S_k z + s0_k >= 0]."""
        G, g = self.network.preactivation_affine(pattern)
        if self._R.shape[0] == 0:
            return G, g
        return np.vstack([G, self._R]), np.concatenate([g, self._r0])

    # ------------------------------------------------------------------ coincident planes
    @property
    def plane_groups(self) -> list[np.ndarray]:
        """Groups (sorted bit arrays, >= 2 bits each) of bits on one hyperplane (see
        :meth:`_plane_data`); empty when no two faces coincide."""
        return self._plane_data()[0]

    def flip_set(self, bit: int) -> tuple:
        """The bits that change together when a cell crosses `bit`'s hyperplane: its plane group,
        or (bit,) alone."""
        if not 0 <= bit < self.n_bits:
            raise ValueError(f"bit={bit} out of range (0..{self.n_bits - 1})")
        return self._plane_data()[1][bit]

    def plane_distance(self, a, b) -> int:
        """Hyperplanes separating two cells (patterns, keys or cells): the number of plane groups
        (singletons included) whose bits differ; the Hamming distance when no faces coincide."""
        pa, pb = (np.asarray(key_pattern(x) if isinstance(x, str) else getattr(x, "pattern", x), dtype=bool)
                  for x in (a, b))
        if pa.shape != pb.shape or pa.size != self.n_bits:
            raise ValueError(f"patterns must have n_bits={self.n_bits} bits, got {pa.size} and {pb.size}")
        return int(np.count_nonzero((pa ^ pb)[self._plane_data()[2]]))

    def _plane_data(self):
        """(groups, flip set of each bit, representative mask).  Bits whose hyperplanes are fixed
        (first-layer neurons, eq. 19 with no earlier layer, and region faces) coincide when their
        normalised rows (a, beta)/||a|| agree up to a sign sigma = +-1 within 2 tol over all of D:
        max_D |(a_i - sigma a_j).z + beta_i - sigma beta_j| <= 2 tol, so no cell (Chebyshev radius >
        tol) fits between them.  Groups are the connected components of coincident pairs.  Every
        bit of a group is a function of the side of the common plane (sigma = -1: the complement),
        so on non-empty cells the group's bits are all equal or all complementary, and crossing
        the plane flips every one of them; one bit per group (the first) represents it.  Faces
        constant on D (on a domain wall or outside D) and dead rows are left out.  Deeper-layer
        neurons (pattern-dependent hyperplanes) stay singletons."""
        if self._planes is not None:
            return self._planes
        n1 = self.network.layer_sizes[0] if len(self.network.layer_sizes) > 1 else self.n_neurons
        S, s0 = self.bit_hyperplanes(np.zeros(self.n_bits, dtype=bool))
        fixed = np.r_[np.arange(n1), np.arange(self.n_neurons, self.n_bits)].astype(np.int64)
        nrm = np.linalg.norm(S[fixed], axis=1)
        fixed = fixed[(nrm > 1e-12) & (self._bit_const[fixed] < 0)]
        parent = list(range(self.n_bits))

        def root(x):
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        if fixed.size > 1:
            nr = np.linalg.norm(S[fixed], axis=1)
            N, beta = S[fixed] / nr[:, None], s0[fixed] / nr
            G = N @ N.T
            mid, half = 0.5 * (self.upper + self.lower), 0.5 * (self.upper - self.lower)
            for i, j in zip(*np.nonzero(np.triu(np.abs(G) > 1.0 - 1e-6, 1))):
                sig = 1.0 if G[i, j] > 0 else -1.0
                c, e = N[i] - sig * N[j], beta[i] - sig * beta[j]
                if abs(c @ mid + e) + np.abs(c) @ half <= 2 * self.tol:
                    parent[root(int(fixed[i]))] = root(int(fixed[j]))
        comp: dict[int, list] = {}
        for k in range(self.n_bits):
            comp.setdefault(root(k), []).append(k)
        groups = [np.array(g, dtype=np.int64) for g in comp.values() if len(g) > 1]
        flip = [(k,) for k in range(self.n_bits)]
        rep = np.ones(self.n_bits, dtype=bool)
        for g in groups:
            t = tuple(g.tolist())
            for k in t:
                flip[k] = t
            rep[g[1:]] = False
        self._planes = (groups, flip, rep)
        return self._planes

    def _point_bits(self, z: np.ndarray) -> np.ndarray:
        """Pattern of one point z (1-D): the layers' pre-activations, then the region faces (one
        matmul for the first layer and the faces: the hot path of ``locate``)."""
        F, f, h1 = self._first
        y = F @ z + f
        if len(self._hidden) == 1:
            return y >= 0.0
        bits, o = [y[:h1] >= 0.0], np.maximum(y[:h1], 0.0)
        for W, b in self._hidden[1:]:
            yl = W @ o + b
            bits.append(yl >= 0.0)
            o = np.maximum(yl, 0.0)
        bits.append(y[h1:] >= 0.0)
        return np.concatenate(bits)

    def locate(self, z) -> Cell | None:
        """The cell holding z (clipped to D), or None where none is found: the hot path of the
        mode-sequence rollouts. The pattern is looked up in a dict keyed by its bytes;
        :meth:`cell_at` is asked only for a pattern not seen yet (it also resolves points on a
        boundary between cells)."""
        z = np.minimum(np.maximum(z, self.lower), self.upper)
        key = self._point_bits(z).tobytes()
        cell = self._cell_by_bits.get(key)
        if cell is None:
            try:
                cell = self.cell_at(z)
            except (ValueError, RuntimeError):
                return None
            self._cell_by_bits[key] = cell
        return cell

    def rollout(self, x0, U) -> tuple[np.ndarray, list]:
        """The network's own rollout of the inputs U (N x m) from x0, with the cell of each step
        (``network_rollout``): (states x_0 .. x_k, cells of steps 0 .. k-1), k = N unless a step's
        pattern names no cell of that very pattern (``locate`` finds none, or gives a point on a
        boundary a neighbour's cell); there it stops, at k, so that every state returned is its
        predecessor's cell map applied (``TubeMPC.rollout_modes`` goes on step by step)."""
        U = kernel_array(U)
        xs, bits = network_rollout(kernel_array(x0), U, *self._no_feedback, *self._rollout_args)
        get, n = self._exact_by_bits.get, self.n_neurons
        cells = []
        for k in range(U.shape[0]):
            key = bits[k].tobytes()
            cell = get(key)
            if cell is None:
                cell = self.locate(np.concatenate([xs[k], U[k]]))
                if cell is None or not np.array_equal(np.asarray(cell.pattern[:n], bool),
                                                      bits[k, :n]):
                    return xs[:k + 1], cells
                self._exact_by_bits[key] = cell
            cells.append(cell)
        return xs, cells

    def feedback_rollout(self, x0, u_bar, x_bar, K, u_low, u_high) -> np.ndarray:
        """The inputs u_k = clip(u_bar_k - K_k (x_k - x_bar_k), u_low, u_high) of the network's own
        rollout x_{k+1} = NN(x_k, u_k) from x0 under the error feedback along the nominal
        (x_bar, u_bar) with the gains K (N, m, n) (eq. 31; ``network_rollout``, one call)."""
        U = np.array(u_bar, float)          # a copy: the kernel writes the inputs into it
        network_rollout(kernel_array(x0), U, kernel_array(K), kernel_array(x_bar),
                        kernel_array(u_low), kernel_array(u_high), *self._network_args)
        return U

    def bits_at(self, z) -> np.ndarray:
        """Pattern (neurons then region faces) of point(s) z."""
        z = np.asarray(z, dtype=float)
        nb = self.network.pattern(z)
        rb = (np.atleast_2d(z) @ self._R.T + self._r0) >= 0
        if z.ndim == 1:
            return np.r_[nb, rb[0]]
        return np.hstack([nb, rb])

    def _check_pattern(self, pattern) -> np.ndarray:
        p = np.asarray(pattern)
        if p.ndim != 1 or p.shape[0] != self.n_bits:
            raise ValueError(f"pattern must have length n_bits={self.n_bits}, got shape {p.shape}")
        if p.dtype != bool:
            if not np.all((p == 0) | (p == 1)):
                raise ValueError(f"pattern must be 0/1, got values {np.unique(p)}")
            p = p.astype(bool)
        return p

    def cell_polytope(self, pattern) -> tuple[HPolytope, np.ndarray]:
        """All rows of the cell of `pattern` (walls first, then bits), normalised and deduplicated,
        with the bit each row comes from (-1: domain wall)."""
        p = self._check_pattern(pattern)
        table = self._row_table()
        if table is not None:
            return self._fixed_cell_polytope(p, table)
        S, s0 = self.bit_hyperplanes(p)
        sign = np.where(p, -1.0, 1.0)
        A = np.vstack([self._walls[0], sign[:, None] * S])
        b = np.concatenate([self._walls[1], -sign * s0])
        bits = self._row_bits
        An, bn, src, infeasible = normalise_rows(A, b)
        # a bit whose hyperplane is constant (dead earlier layer) is 1 iff its constant is >= 0
        const = np.linalg.norm(S, axis=1) <= 1e-12
        infeasible |= bool(np.any(p[const] != (s0[const] >= 0)))
        return HPolytope(An, bn, normalised=True, infeasible=infeasible), bits[src]

    def _row_table(self):
        """Pattern-independent row data, or None.  With one hidden layer every bit's hyperplane
        S_k z + s0_k is fixed (eq. 19 has no earlier layer), so a cell's rows are the fixed unit
        rows [walls; S/||S||] with signs flipped by its pattern: normalising, the Gram matrix and
        the projected norms are computed once here (normalise_rows of a sign-flipped row set gives
        the sign-flipped rows, exactly: negation commutes with every floating-point operation
        used).  Only duplicate merging (which depends on the relative signs) is left per pattern."""
        if self._table is not False:
            return self._table
        self._table = None
        d = self.dim
        if len(self.network.layer_sizes) != 1 or 2 * d + self.n_bits > 400:
            return None
        S, s0 = self.bit_hyperplanes(np.zeros(self.n_bits, dtype=bool))
        A0 = np.vstack([self._walls[0], S])
        b0 = np.concatenate([self._walls[1], -s0])
        nrm = np.linalg.norm(A0, axis=1)
        if not np.all(np.isfinite(b0)):
            return None
        keep = np.flatnonzero(nrm > ZERO_ROW)
        N = A0[keep] / nrm[keep, None]
        nb = b0[keep] / nrm[keep]
        G = N @ N.T
        iu, ju = np.nonzero(np.triu(np.abs(G) > 1.0 - 1e-14, 1))   # rows that may be duplicates
        const_bits = np.flatnonzero(np.linalg.norm(S, axis=1) <= 1e-12)
        rb = self._row_bits[keep]
        row_of_bit = np.full(self.n_bits, -1, dtype=np.int64)     # table row of each bit (-1: constant)
        row_of_bit[rb[rb >= 0]] = np.flatnonzero(rb >= 0)
        self._table = dict(N=N, nb=nb, bits=rb, bit_rows=np.flatnonzero(rb >= 0), row_bit=rb[rb >= 0],
                           norms=np.linalg.norm(N, axis=1), pn=np.sqrt(np.maximum(1.0 - G ** 2, 0.0)),
                           dup_i=iu, dup_j=ju, dup_g=G[iu, ju], const_bits=const_bits,
                           const_s0=s0[const_bits], all_rows=np.arange(keep.size), row_of_bit=row_of_bit,
                           in_dup=np.isin(np.arange(keep.size), np.r_[iu, ju]),
                           dup_groups=_dup_groups(iu, ju, G[iu, ju], nb))
        self._table["row_of_bit_list"] = row_of_bit.tolist()
        self._table["in_dup_list"] = self._table["in_dup"].tolist()
        return self._table

    def _signs(self, p: np.ndarray, t: dict) -> np.ndarray:
        """Row signs of pattern p in the table (+1: walls and bits 0, -1: bits 1)."""
        sg = np.ones(t["nb"].size)
        sg[t["bit_rows"]] = np.where(p[t["row_bit"]], -1.0, 1.0)
        return sg

    def _fixed_cell_polytope(self, p: np.ndarray, t: dict) -> tuple[HPolytope, np.ndarray]:
        """cell_polytope for fixed hyperplanes (see :meth:`_row_table`): same rows, same order."""
        poly, layout, _ = self._fixed_rows(p, t, self._signs(p, t))
        return poly, layout.bits

    def _fixed_rows(self, p: np.ndarray, t: dict, sg: np.ndarray):
        """(polytope, row layout, Chebyshev form) of pattern p with table row signs sg; the
        polytope's rows are views into the Chebyshev form [A, ||a||; 0, 1], [b, r_max]."""
        A = t["N"] * sg[:, None]
        b = t["nb"] * sg
        sel = t["all_rows"]
        if t["dup_i"].size:     # normalise_rows' rule: of duplicate rows keep the tightest (first on ties)
            i, j = t["dup_i"], t["dup_j"]
            dup = sg[i] * sg[j] * t["dup_g"] > 1.0 - 1e-14
            if dup.any():
                i, j = i[dup], j[dup]
                lose = np.where(b[j] < b[i], i, j)      # i < j: on a tie j loses
                drop = np.zeros(sel.size, dtype=bool)
                drop[lose] = True
                sel = np.flatnonzero(~drop)
                A, b = A[sel], b[sel]
        infeasible = False
        cb = t["const_bits"]
        if cb.size:             # constant bit: 0 <= -+s0 must hold, and bit 1 iff s0 >= 0
            pc, s0 = p[cb], t["const_s0"]
            infeasible = bool(np.any(np.where(pc, s0 < 0, s0 > 0)) or np.any(pc != (s0 >= 0)))
        layout = self._layout(tuple(sel.tolist()))
        form = lp.chebyshev_form(A, b, norms=layout.norms)
        return layout.polytope(form, infeasible), layout, form

    def _layout(self, rows: tuple) -> "_Layout":
        """The shared row layout of the table rows `rows` (sorted), made on first use."""
        layout = self._layouts.get(rows)
        if layout is None:
            layout = self._layouts[rows] = _Layout(self._table, np.array(rows, dtype=np.int64))
        return layout

    # ------------------------------------------------------------------ lazy queries
    def cell(self, pattern) -> Cell | None:
        """The cell of `pattern`, or None if empty (Chebyshev radius <= tol).  Cached."""
        p = self._check_pattern(pattern)
        key = pattern_key(p)
        if key in self._cache:
            self.stats["cache_hits"] += 1
            return self._cache[key]
        t0, l0 = time.perf_counter(), lp.COUNTER["lps"]
        cell = self._build(p.copy(), key)
        self.stats["lps"] += lp.COUNTER["lps"] - l0
        self.stats["seconds"] += time.perf_counter() - t0
        return cell

    def _build(self, p: np.ndarray, key: str, sg: np.ndarray | None = None, rowdata=None) -> Cell | None:
        """Build, count and cache the cell of a checked pattern p (owned by the cell) not in the
        cache.  Fixed hyperplanes: `sg` its table row signs, `rowdata` its (polytope, layout,
        Chebyshev form), when already known."""
        t = self._row_table()
        layout = form = None
        if rowdata is not None:
            poly, layout, form = rowdata
        elif t is not None:
            sg = self._signs(p, t) if sg is None else sg
            poly, layout, form = self._fixed_rows(p, t, sg)
        else:
            poly, bits = self.cell_polytope(p)
        if form is not None:
            bits = layout.bits
            ball = (None, -np.inf) if poly._infeasible else lp.chebyshev_ball_form(*form)
            poly._ball = ball
        else:
            ball = poly.chebyshev_ball()
        cell = None
        if ball[1] > self.tol:
            cell = Cell(self, p, ball[0], poly, bits, ball, key=key)
            cell._signs, cell._layout, cell._form = sg, layout, form
            self.stats["cells_built"] += 1
        else:
            self.stats["empty"] += 1
        self._cache[key] = cell
        return cell

    def _flip(self, cell: Cell, bits) -> Cell | None:
        """The cell of `cell`'s pattern with `bits` (an int or a tuple, e.g. a :meth:`flip_set`)
        flipped (cached; built if new)."""
        if isinstance(bits, (int, np.integer)):
            bits = (int(bits),)
        key = flipped_key(cell.key, bits)
        bit = bits[0]
        if key in self._cache:
            self.stats["cache_hits"] += 1
            return self._cache[key]
        q = cell.pattern.copy()
        sg = rowdata = None
        if len(bits) == 1:
            q[bit] = not q[bit]
        else:
            q[list(bits)] ^= True
        if cell._form is not None:
            t = self._table
            sg = cell._signs.copy()
            rbit = t["row_of_bit_list"]
            rows = [rbit[bit] for bit in bits if rbit[bit] >= 0]
            if rows:
                for r in rows:
                    sg[r] = -sg[r]
                layout = cell._layout
                infeasible = cell._full._infeasible        # constant bits are not flipped here
                in_dup = t["in_dup_list"]
                dup = [r for r in rows if in_dup[r]]
                if not dup:
                    # the same rows are kept and only the flipped rows change sign (negation is
                    # exact: these are the arrays _fixed_rows would give)
                    Ac, bc = cell._form[0].copy(), cell._form[1].copy()
                    for r in rows:
                        pos = layout.pos[r]
                        Ac[pos, :-1] = -Ac[pos, :-1]
                        bc[pos] = -bc[pos]
                    rowdata = (layout.polytope((Ac, bc), infeasible), layout, (Ac, bc))
                else:
                    # duplicate merging redone within the flipped rows' groups of parallel rows only
                    done = set()
                    for r in dup:
                        group = t["dup_groups"][r]
                        if id(group) in done:
                            continue
                        done.add(id(group))
                        memo = (id(layout), id(group), tuple(sg[group[0]].tolist()))  # group signs decide
                        kept = self._kept_memo.get(memo)
                        if kept is None:
                            kept = self._kept_memo[memo] = _kept_rows(group, sg, layout.pos)
                        layout = self._layout(kept)
                    kept = layout.rows
                    form = lp.chebyshev_form(t["N"][kept] * sg[kept, None], t["nb"][kept] * sg[kept],
                                             norms=layout.norms)
                    rowdata = (layout.polytope(form, infeasible), layout, form)
        return self._build(q, key, sg, rowdata)

    def in_domain(self, z, tol: float = 1e-9) -> bool:
        z = np.asarray(z, dtype=float)
        return bool(np.all(z >= self.lower - tol) and np.all(z <= self.upper + tol))

    def cell_at(self, z) -> Cell:
        """The cell holding z = [x, u]; raises ValueError outside D.  On a boundary between cells
        (a lower-dimensional pattern) the cell of a nearby point is returned."""
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.size != self.dim:
            raise ValueError(f"z must have length d={self.dim}, got {z.size}")
        if not self.in_domain(z):
            raise ValueError(f"z={z} lies outside the domain [{self.lower}, {self.upper}]")
        c = self.cell(self.bits_at(z))
        if c is not None:
            return c
        rng = np.random.default_rng(0)
        scale = 1e-6 * (self.upper - self.lower)
        for _ in range(100):
            zz = np.clip(z + scale * rng.uniform(-1, 1, self.dim), self.lower, self.upper)
            c = self.cell(self.bits_at(zz))
            if c is not None:
                return c
            scale *= 2
        raise RuntimeError(f"no full-dimensional cell found near z={z}")

    def cell_of(self, x, u) -> Cell:
        return self.cell_at(np.r_[np.asarray(x, float).reshape(-1), np.asarray(u, float).reshape(-1)])

    def neighbours(self, pattern, skip_key: Callable[[str], bool] | None = None) -> list[Cell]:
        """Def. 11: cells sharing an (n-1)-dimensional facet; one per essential bit facet, found by
        flipping that bit's flip set (the bit, or every bit on its hyperplane where faces coincide)
        and, if that set is empty, by stepping across the facet.

        ``skip_key``: a predicate on pattern keys; neighbours it accepts are left out. On the
        one-hidden-layer path they are not even built: every hyperplane is fixed and coincident
        ones are grouped, so a real facet's neighbour is exactly the flip of its plane group and
        its key is known before any LP. The planners pass "is a barrier" where the labels decide
        it from the key (:meth:`CellLabels.barrier_key`), which saves those cells' LPs."""
        cell = pattern if isinstance(pattern, Cell) else self.cell(pattern)
        if cell is None:
            return []
        t0, l0 = time.perf_counter(), lp.COUNTER["lps"]
        lps0, sec0 = self.stats["lps"], self.stats["seconds"]      # nested cell() calls are included once
        try:
            return self._neighbours(cell, skip_key)
        finally:
            self.stats["lps"] = lps0 + lp.COUNTER["lps"] - l0
            self.stats["seconds"] = sec0 + time.perf_counter() - t0

    def _neighbours(self, cell: Cell, skip_key=None) -> list[Cell]:
        if self._row_table() is not None:
            facets = self._bit_facets(cell, skip_key)
            A = cell._full.A
        else:
            poly = cell.polytope
            A, bits = poly.A, cell.facet_bits
            facets = [(row, self._flip(cell, self.flip_set(int(bits[row]))), cell.facet_points[row],
                       cell.facet_radii[row])
                      for row in np.flatnonzero(bits >= 0).tolist()]
        out, seen = [], set()
        for row, nb, point, radius in facets:
            if nb is None:   # degenerate: several bits share this facet; step across it
                step = min(1e-6 * float(np.max(self.upper - self.lower)), 0.5 * float(radius))
                z = point + step * A[row]
                if not self.in_domain(z):
                    continue
                nb = self.cell(self.bits_at(z))
            if nb is not None and skip_key is not None and skip_key(nb.key):
                continue
            if nb is not None and nb.key not in seen and nb.key != cell.key:
                seen.add(nb.key)
                out.append(nb)
        return out

    def _bit_facets(self, cell: Cell, skip_key=None) -> list:
        """Essential bit rows of `cell` for fixed hyperplanes, in row order: (row of the full
        polytope, flipped cell, facet point, facet radius); the point/radius (a relative-interior
        point of the facet, its in-hyperplane Chebyshev radius) only where the flipped cell is
        empty (None), as the facet LP gives them.

        Exact decisions, one LP-free proof each way for almost every row: DAQP's minrep proves the
        (strongly) redundant rows; for the others a non-empty flipped cell (a candidate neighbour,
        needed anyway) proves the facet: it keeps every other row, so the hull of both cells'
        Chebyshev balls lies in the cell without row i and meets hyperplane i in a ball of radius
        >= min(both radii) > tol.  A row flips its bit's flip set (all bits on a shared plane
        together, see :meth:`_plane_data`).  Only a row with an empty flip (weakly redundant, or a
        degenerate facet) costs the facet LP.  Domain walls give no neighbour: not tested."""
        t = self._table
        if cell._form is None:          # a cell from enumerate()/load(): attach its table rows
            sg = self._signs(cell.pattern, t)
            poly, layout, form = self._fixed_rows(cell.pattern, t, sg)
            poly._ball = cell._ballc()
            cell._full, cell._bits = poly, layout.bits
            cell._signs, cell._layout, cell._form = sg, layout, form
        L, full = cell._layout, cell._full
        if L.brows.size == 0:
            return []
        red = lp.redundant_rows(full.A, full.b)
        out = []
        flip = self._plane_data()[1]
        for i in L.brows[~red[L.brows]].tolist():
            if skip_key is not None and skip_key(flipped_key(cell.key, flip[L.bit_of[i]])):
                continue
            nb = self._flip(cell, flip[L.bit_of[i]])
            if nb is not None:
                out.append((i, nb, None, None))
                continue
            p, r = full.facet_radius(i)                           # the exact facet LP
            if r > self.tol:
                out.append((i, None, p, r))
        return out

    def flood(self, start=None, progress: bool = False, max_cells: int | None = None) -> list[Cell]:
        """All cells reachable from `start` (a point z, a pattern or None = centre of D) through
        neighbours (the lazy flood)."""
        if start is None:
            first = self.cell_at(0.5 * (self.lower + self.upper))
        elif isinstance(start, Cell):
            first = start
        else:
            s = np.asarray(start)
            first = self.cell(s) if s.dtype == bool else self.cell_at(s)
        seen = {first.key: first}
        queue = deque([first])
        bar = _bar(progress, "flood")
        while queue:
            c = queue.popleft()
            for nb in self.neighbours(c):
                if nb.key not in seen:
                    seen[nb.key] = nb
                    queue.append(nb)
                    if bar is not None:
                        bar.update(1)
            if max_cells is not None and len(seen) >= max_cells:
                break
        if bar is not None:
            bar.close()
        return list(seen.values())

    # ------------------------------------------------------------------ eager BSP (Fig. 6)
    def enumerate(self, progress: bool = False) -> list[Cell]:
        """All cells by the BSP of Fig. 6 (``cells.enumerate.enumerate_cells``), cached."""
        from .enumerate import enumerate_cells   # the eager BSP needs this module's Cell

        return enumerate_cells(self, progress)

    def cell_inside_region(self, cell: Cell, r: int) -> bool:
        """True iff `cell` lies inside region r (all of region r's bits are 0; refined complexes)."""
        if not 0 <= r < len(self.region_bits):
            raise ValueError(f"region index r={r} out of range (0..{len(self.region_bits) - 1})")
        bits = self.region_bits[r]
        if bits.size == 0:
            return True
        return "1" not in cell.key[bits[0]: bits[-1] + 1]     # a region's bits are contiguous

    def cell_meets(self, cell: Cell, region_H, region_h) -> bool:
        """True iff the cell's state footprint meets {x : H x <= h} in a full-dimensional set."""
        H = np.atleast_2d(np.asarray(region_H, dtype=float))
        if H.shape[1] != self.n_state:
            raise ValueError(f"region H must have n_state={self.n_state} columns, got shape {H.shape}")
        Hz = np.hstack([H, np.zeros((H.shape[0], self.n_input))])
        h = np.asarray(region_h, dtype=float).reshape(-1)
        if np.all(cell.polytope.contains(cell.centre[None, :])) and np.all(Hz @ cell.centre <= h - self.tol):
            return True
        return not cell.polytope.intersect(Hz, h).is_empty(self.tol)

    def cells_meeting(self, region_H, region_h, cells=None) -> list[Cell]:
        """Cells (default: all, by :meth:`enumerate`) whose state footprint meets the region (for
        unrefined complexes; in a refined one use :meth:`cell_inside_region`)."""
        cells = self.enumerate() if cells is None else cells
        return [c for c in cells if self.cell_meets(c, region_H, region_h)]

    # ------------------------------------------------------------------ save / load
    def save(self, path) -> None:
        """npz: the network, domain, regions and every cached non-empty pattern (JSON metadata)."""
        path = Path(path)
        keys = [k for k, c in self._cache.items() if c is not None]
        pats = np.array([key_pattern(k) for k in keys]).reshape(len(keys), self.n_bits)
        pts = np.array([self._cache[k].interior_point for k in keys]).reshape(len(keys), self.dim)
        net = self.network
        arrays = {f"W{i}": w for i, w in enumerate(net.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(net.biases)})
        arrays.update(E=net.output_map[0], F=net.output_map[1], lower=self.lower, upper=self.upper,
                      patterns=pats, interior_points=pts)
        for i, (H, h) in enumerate(self.regions):
            arrays[f"region{i}_H"], arrays[f"region{i}_h"] = H, h
        meta = dict(n_state=net.n_state, n_input=net.n_input, target=net.target, dt=net.dt,
                    n_layers=len(net.weights), n_regions=len(self.regions), tol=self.tol,
                    seed=self.seed, n_bits=self.n_bits)
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(path, **arrays)

    @classmethod
    def load(cls, path) -> "CellComplex":
        with np.load(Path(path), allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            k = meta["n_layers"]
            net = ReLUNetwork([f[f"W{i}"] for i in range(k)], [f[f"b{i}"] for i in range(k)],
                              meta["n_state"], meta["n_input"], meta["target"], (f["E"], f["F"]), meta["dt"])
            regions = [(f[f"region{i}_H"], f[f"region{i}_h"]) for i in range(meta["n_regions"])]
            cx = cls(net, f["lower"], f["upper"], regions=regions, tol=meta["tol"], seed=meta["seed"])
            for p, z in zip(f["patterns"], f["interior_points"]):
                cx._cache[pattern_key(p)] = Cell(cx, p.astype(bool), z)
        return cx

    def cells(self) -> list[Cell]:
        """The non-empty cells built so far (cache)."""
        return [c for c in self._cache.values() if c is not None]


class _Layout:
    """The table rows a cell keeps (fixed hyperplanes; shared by every cell keeping the same rows,
    which depends on its pattern only through duplicate merging): their bits, norms, projected
    norms pn[i, j] = ||a_j - (a_i.a_j) a_i|| (sign-independent), the bit rows and the position
    of each table row."""

    __slots__ = ("rows", "bits", "bit_of", "norms", "pn", "brows", "pos")

    def __init__(self, t: dict, rows: np.ndarray):
        self.rows = rows
        self.bits = t["bits"][rows]
        self.bit_of = self.bits.tolist()
        self.norms = t["norms"][rows]
        self.pn = t["pn"][np.ix_(rows, rows)]
        self.brows = np.flatnonzero(self.bits >= 0)
        self.pos = {int(r): i for i, r in enumerate(rows.tolist())}

    def polytope(self, form, infeasible: bool) -> HPolytope:
        """The cell's full polytope from its Chebyshev form (rows are views into it)."""
        Ac, bc = form
        poly = HPolytope(Ac[:-1, :-1], bc[:-1], normalised=True, infeasible=infeasible)
        return poly.with_row_data(self.norms, self.pn)


def _dup_groups(iu, ju, g, nb) -> dict:
    """Per table row that has duplicates: (rows of its group, [(i, j, G_ij, nb_i, nb_j)] of the
    group's duplicate pairs), groups being the connected components of the pairs."""
    parent = {}

    def root(x):
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    for i, j in zip(iu.tolist(), ju.tolist()):
        parent[root(i)] = root(j)
    groups: dict[int, tuple[list, list]] = {}
    for i, j, gij in zip(iu.tolist(), ju.tolist(), g.tolist()):
        groups.setdefault(root(i), ([], []))[1].append((i, j, gij, float(nb[i]), float(nb[j])))
    for x in list(parent):
        groups[root(x)][0].append(x)
    return {x: groups[root(x)] for x in parent}


def _kept_rows(group, sg: np.ndarray, kept: dict) -> tuple:
    """The table rows a pattern keeps (sorted) when only the signs of `group`'s rows may have
    changed from a pattern keeping `kept`: the rule of _fixed_rows (of duplicate rows keep the
    tightest, the first on ties) applied to the group's pairs."""
    rows, pairs = group
    lose = set()
    for i, j, gij, bi, bj in pairs:
        si, sj = float(sg[i]), float(sg[j])
        if si * sj * gij > 1.0 - 1e-14:
            lose.add(i if bj * sj < bi * si else j)
    inside = set(rows)
    return tuple(sorted([x for x in kept if x not in inside] + [x for x in rows if x not in lose]))


def _bar(progress: bool, desc: str, total=None):
    if not progress:
        return None
    from tqdm.auto import tqdm
    return tqdm(total=total, desc=desc, leave=False)
