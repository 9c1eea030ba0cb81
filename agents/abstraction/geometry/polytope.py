"""H-polytopes {z : A z <= b} with normalised, duplicate-free rows (Def. 2) and LP-based queries.

Emptiness is decided by the Chebyshev ball (radius <= tol: empty or not full-dimensional), not by
the paper's LP (3), which is inconclusive at eps* = 0 (DESIGN.md).  Essential rows follow LP (A.2),
with a cheap certificate and DAQP's `minrep` as fast filters first (see :meth:`HPolytope.essential`).
"""

from __future__ import annotations

import numpy as np

from . import lp

ZERO_ROW = 1e-12     # rows with a smaller norm are constants 0 <= b
DUP_DECIMALS = 10    # rows whose normalised normals agree to this many decimals are duplicates


def normalise_rows(A, b) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Unit-norm rows, constant rows dropped, duplicates (also scaled copies) merged to the tightest.

    Returns (A, b, source, infeasible): `source[i]` is the index of the input row that row i came
    from; `infeasible` is True when a constant row reads 0 <= b with b < 0.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1)
    if A.ndim != 2 or A.shape[0] != b.shape[0]:
        raise ValueError(f"A of shape {A.shape} does not match b of shape {b.shape}")
    if not (np.all(np.isfinite(A)) and np.all(~np.isnan(b))):
        raise ValueError("A and b must not contain NaN (A must be finite)")
    nrm = np.linalg.norm(A, axis=1)
    const = nrm <= ZERO_ROW
    infeasible = bool(np.any(b[const] < 0))
    keep = np.flatnonzero(~const & np.isfinite(b))          # b = +inf rows are always satisfied
    infeasible |= bool(np.any(b[~const] == -np.inf))
    An, bn = A[keep] / nrm[keep, None], b[keep] / nrm[keep]
    m = An.shape[0]
    if 1 < m <= 400:
        # duplicates: unit normals with a.a' ~ 1; keep the tightest (first on ties)
        dup = (An @ An.T) > 1.0 - 1e-14
        idx = np.arange(m)
        beats = dup & ((bn[None, :] < bn[:, None]) | ((bn[None, :] == bn[:, None]) & (idx[None, :] < idx[:, None])))
        sel = ~beats.any(axis=1)
        An, bn, keep = An[sel], bn[sel], keep[sel]
    elif m > 400:
        rounded = np.round(An, DUP_DECIMALS) + 0.0
        order = np.lexsort(np.column_stack([bn, rounded]).T[::-1])     # equal normals, tightest b first
        r = rounded[order]
        first = np.concatenate([[True], np.any(r[1:] != r[:-1], axis=1)])
        sel = np.sort(order[first])
        An, bn, keep = An[sel], bn[sel], keep[sel]
    return An, bn, keep, infeasible


class HPolytope:
    """{z : A z <= b} in R^dim, rows normalised and duplicates removed on construction."""

    def __init__(self, A, b, *, normalised: bool = False, infeasible: bool = False):
        if normalised:
            self.A = np.asarray(A, dtype=float)
            self.b = np.asarray(b, dtype=float)
            self.source = np.arange(self.A.shape[0])
            self._infeasible = infeasible
        else:
            A = np.asarray(A, dtype=float)
            if A.ndim != 2:
                raise ValueError(f"A must be a 2-D array, got shape {A.shape}")
            self.A, self.b, self.source, self._infeasible = normalise_rows(A, b)
            self._infeasible |= infeasible
        self.dim = self.A.shape[1]
        self._ball = None
        self._facets = None      # (essential indices, facet points, facet radii)
        # optional precomputed row data (set by CellComplex for fixed hyperplanes, see
        # `with_row_data`): row norms ||a_i|| and pn[i, j] = ||a_j - (a_j.a_i) a_i||
        self._norms = None
        self._pn = None

    def with_row_data(self, norms=None, pn=None) -> "HPolytope":
        """Attach precomputed row norms (Chebyshev form) and projected norms pn (facet tests).

        They must equal what this class would compute from A (np.linalg.norm(A, axis=1) and
        sqrt(max(1 - (A A^T)^2, 0))); the caller vouches for that.  `pn` may be a zero-argument
        function (evaluated only if the facets are asked for)."""
        self._norms, self._pn = norms, pn
        return self

    @classmethod
    def from_box(cls, lower, upper) -> "HPolytope":
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        d = lower.size
        return cls(np.vstack([np.eye(d), -np.eye(d)]), np.r_[upper, -lower])

    def __repr__(self) -> str:
        return f"HPolytope(dim={self.dim}, rows={self.A.shape[0]})"

    @property
    def n_rows(self) -> int:
        return self.A.shape[0]

    # ------------------------------------------------------------------ LP queries
    def chebyshev_ball(self, backend: str = "daqp") -> tuple[np.ndarray | None, float]:
        """(centre, radius) of the largest inscribed ball; radius -inf when infeasible."""
        if backend != "daqp":
            if self._infeasible:
                return None, -np.inf
            return lp.chebyshev_ball(self.A, self.b, backend=backend)
        if self._ball is None:
            if self._infeasible:
                self._ball = (None, -np.inf)
            elif self.n_rows == 0:
                self._ball = (np.zeros(self.dim), np.inf)
            else:
                self._ball = lp.chebyshev_ball_form(*lp.chebyshev_form(self.A, self.b, norms=self._norms))
        return self._ball

    def is_empty(self, tol: float = 1e-7) -> bool:
        """True iff the Chebyshev radius is <= tol (empty or not full-dimensional)."""
        return self.chebyshev_ball()[1] <= tol

    def support(self, directions) -> np.ndarray:
        """h(w) = max_{z in P} w.z for each row w of `directions` (inf if unbounded, -inf if empty)."""
        W = np.atleast_2d(np.asarray(directions, dtype=float))
        if W.shape[1] != self.dim:
            raise ValueError(f"directions must have {self.dim} columns, got shape {W.shape}")
        out = np.empty(W.shape[0])
        for i, w in enumerate(W):
            if self._infeasible:
                out[i] = -np.inf
                continue
            res = lp.linprog(-w, self.A, self.b)
            out[i] = -res.fun if res.status == "optimal" else (-np.inf if res.status == "infeasible" else np.inf)
        return out

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(self.dim)
        return -self.support(-eye), self.support(eye)

    # ------------------------------------------------------------------ set operations
    def contains(self, points, tol: float = 1e-9) -> np.ndarray | bool:
        """Vectorised membership A z <= b + tol (no LP)."""
        P = np.asarray(points, dtype=float)
        if P.shape[-1] != self.dim:
            raise ValueError(f"points must have {self.dim} coordinates, got shape {P.shape}")
        if self._infeasible:
            return np.zeros(P.shape[:-1], bool) if P.ndim > 1 else False
        ok = np.all(np.atleast_2d(P) @ self.A.T <= self.b + tol, axis=1)
        return ok if P.ndim > 1 else bool(ok[0])

    def intersect(self, A2, b2) -> "HPolytope":
        A2 = np.atleast_2d(np.asarray(A2, dtype=float))
        if A2.shape[1] != self.dim:
            raise ValueError(f"A2 must have {self.dim} columns, got shape {A2.shape}")
        return HPolytope(np.vstack([self.A, A2]), np.r_[self.b, np.asarray(b2, float).reshape(-1)],
                         infeasible=self._infeasible)

    # ------------------------------------------------------------------ essential rows (LP A.2)
    def facet_radius(self, i: int) -> tuple[np.ndarray | None, float]:
        """Chebyshev ball of facet i inside its hyperplane: max r s.t. a_i z = b_i and
        a_j z + r ||a_j - (a_j.a_i) a_i|| <= b_j (j != i).  Radius > tol iff row i is a facet."""
        a = self.A[i]
        others = np.arange(self.n_rows) != i
        Ao = self.A[others]
        proj = np.linalg.norm(Ao - np.outer(Ao @ a, a), axis=1)
        return lp.chebyshev_ball_eq(Ao, self.b[others], proj, a, self.b[i])

    def facets(self, tol: float = 1e-7, candidates=None):
        """(indices, points, radii) of the essential rows, each with a point of its facet's relative
        interior and the facet's in-hyperplane Chebyshev radius (> tol).  Cached.

        Row i is essential iff its facet LP (:meth:`facet_radius`, LP (A.2) made exact) has radius
        > tol.  Cheap exact filters decide most rows first:

        1. certificate: a point X on hyperplane i with in-hyperplane slack
           rho = min_{j != i} (b_j - a_j X) / ||a_j - (a_j.a_i) a_i|| > tol proves row i essential
           (the ball of radius rho around X in the hyperplane lies in the polytope, so the LP's
           radius is >= rho).  First candidate: the Chebyshev centre's projection onto hyperplane i;
        2. DAQP's `minrep` for (strongly) redundant rows;
        3. `candidates(rows) -> X` (optional, from the caller): one candidate point per open row
           (NaN: none), moved onto its hyperplane and checked as in 1 (CellComplex passes the
           crossing of the segment between this cell's and the flipped cell's Chebyshev centres:
           it lies on a facet ball of radius >= the smaller of the two radii);
        4. the facet LP for what is left (it alone can say "not a facet").
        """
        if self._facets is not None:
            return self._facets
        m, d = self.A.shape
        centre, radius = self.chebyshev_ball()
        if radius <= tol or m == 0:
            self._facets = (np.arange(m), np.zeros((m, d)), np.zeros(m))   # empty: nothing is decided
            return self._facets
        A, b = self.A, self.b
        pn = self._pn() if callable(self._pn) else self._pn
        if pn is None:
            G = A @ A.T
            pn = np.sqrt(np.maximum(1.0 - G ** 2, 0.0))       # ||a_j - (a_j.a_i) a_i||
        s = b - A @ centre                                # slack of the centre, >= radius
        P = centre[None, :] + s[:, None] * A              # projections, row i on hyperplane i
        rho = _in_facet_radius(A, b, pn, P, np.arange(m))
        certain = rho > tol
        pts, rad = P, rho
        # (2) DAQP minrep drops strongly redundant rows
        open_ = np.flatnonzero(~certain)
        if open_.size:
            redundant = lp.redundant_rows(A, b) & ~certain
            open_ = np.flatnonzero(~certain & ~redundant)
        if open_.size and candidates is not None:         # (3) the caller's candidate points
            X = np.asarray(candidates(open_), dtype=float).reshape(open_.size, d)
            has = ~np.isnan(X).any(axis=1)
            if np.any(has):
                rows = open_[has]
                X = X[has]
                X -= ((np.einsum("ij,ij->i", X, A[rows]) - b[rows]))[:, None] * A[rows]   # onto hyperplane
                r = _in_facet_radius(A, b, pn, X, rows)
                ok = r > tol
                pts, rad = pts.copy(), rad.copy()
                pts[rows[ok]], rad[rows[ok]] = X[ok], r[ok]
                certain[rows[ok]] = True
                open_ = np.flatnonzero(~certain & ~redundant)
        ess = certain.copy()
        for i in open_:                                   # (3) exact facet LP
            p, r = self.facet_radius(int(i))
            if r > tol:
                ess[i] = True
                if pts is P:
                    pts, rad = pts.copy(), rad.copy()
                pts[i], rad[i] = p, r
        idx = np.flatnonzero(ess)
        self._facets = (idx, pts[idx], rad[idx])
        return self._facets

    def essential_indices(self, tol: float = 1e-7) -> np.ndarray:
        return self.facets(tol)[0]

    def essential(self, tol: float = 1e-7) -> "HPolytope":
        """The minimal H-representation: only rows whose facet has in-hyperplane radius > tol
        (LP (A.2) made exact for weakly redundant rows).  An empty polytope is returned as is."""
        idx = self.essential_indices(tol)
        out = HPolytope(self.A[idx], self.b[idx], normalised=True, infeasible=self._infeasible)
        out.source = self.source[idx]
        out._ball = self._ball
        return out

    # ------------------------------------------------------------------ plotting
    def vertices_2d(self, tol: float = 1e-9) -> np.ndarray:
        """Vertices of a 2-D polytope in counter-clockwise order, shape (k, 2)."""
        if self.dim != 2:
            raise ValueError(f"vertices_2d needs a 2-D polytope, got dim={self.dim}")
        if self.is_empty(0.0):
            return np.zeros((0, 2))
        A, b = self.A, self.b
        i, j = np.triu_indices(A.shape[0], 1)
        det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
        ok = np.abs(det) > 1e-12
        i, j, det = i[ok], j[ok], det[ok]
        x = (b[i] * A[j, 1] - b[j] * A[i, 1]) / det
        y = (A[i, 0] * b[j] - A[j, 0] * b[i]) / det
        V = np.c_[x, y]
        V = V[np.all(V @ A.T <= b + tol * (1 + np.abs(b)), axis=1)]
        if V.shape[0] == 0:
            return V
        V = np.unique(np.round(V, 12), axis=0)
        c = V.mean(axis=0)
        return V[np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]))]

    def volume_2d(self) -> float:
        V = self.vertices_2d()
        if V.shape[0] < 3:
            return 0.0
        x, y = V[:, 0], V[:, 1]
        return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _in_facet_radius(A, b, pn, X, rows) -> np.ndarray:
    """In-hyperplane Chebyshev slack of points X[k] on hyperplane rows[k]:
    min_{j != rows[k]} (b_j - a_j X_k) / pn[rows[k], j] (+-inf where pn vanishes)."""
    slack = b[None, :] - X @ A.T
    p = pn[rows]
    flat = p <= 1e-12                                     # parallel rows: a sign test only
    r = slack / np.where(flat, 1.0, p)
    r[flat] = np.where(slack[flat] >= -1e-12, np.inf, -np.inf)
    r[np.arange(rows.size), rows] = np.inf
    return r.min(axis=1)
