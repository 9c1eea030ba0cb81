"""HPolytope and the LP wrapper: emptiness, essential rows vs an exact oracle (pycddlib), queries."""

import numpy as np
import pytest

cdd = pytest.importorskip("cdd")

from agents.abstraction.geometry import lp
from agents.abstraction.geometry.polytope import HPolytope


def cdd_essential(A, b):
    """Indices of irredundant rows (cdd's redundancy includes weakly redundant rows and copies)."""
    m = cdd.matrix_from_array(np.c_[b, -A].tolist(), rep_type=cdd.RepType.INEQUALITY)
    red = cdd.redundant_rows(m)
    return set(range(A.shape[0])) - set(red)


def random_polytope(rng, d, m, kind):
    A = rng.normal(size=(m, d))
    b = rng.uniform(0.5, 1.5, size=m)
    if kind == "thin":                      # a slab of width 2e-3 cut by the random rows
        A = np.vstack([A, np.eye(d)[:1], -np.eye(d)[:1]])
        b = np.r_[b, 1e-3, 1e-3]
    P = HPolytope(A, b)
    c, r = P.chebyshev_ball()
    if kind == "duplicates":                 # exact copies and scaled copies of some rows
        A = np.vstack([A, A[:3], 2.5 * A[3:5]])
        b = np.r_[b, b[:3], 2.5 * b[3:5]]
    if kind == "weak":                      # rows through a vertex of P (touching, not cutting)
        V = P.A[P.essential_indices()]
        # a vertex: solve d essential rows as equalities when they are independent
        idx = P.essential_indices()
        for trial in range(50):
            sel = rng.choice(idx, size=d, replace=False)
            M = P.A[sel]
            if abs(np.linalg.det(M)) > 1e-3:
                v = np.linalg.solve(M, P.b[sel])
                # normal in the cone of the active normals: weakly redundant there
                w = rng.uniform(0.2, 1.0, size=d) @ M
                A = np.vstack([A, w])
                b = np.r_[b, w @ v]
                break
    return A, b


@pytest.mark.parametrize("kind", ["plain", "duplicates", "weak", "thin"])
@pytest.mark.parametrize("d", [2, 3, 4])
def test_essential_matches_cdd(kind, d):
    rng = np.random.default_rng(100 * d + len(kind))
    for _ in range(8):
        A, b = random_polytope(rng, d, 12 + 3 * d, kind)
        P = HPolytope(A, b)
        ours = P.essential()
        # compare as sets of normalised (row, rhs) pairs: duplicates map to one row
        truth = cdd_essential(A, b)
        nrm = np.linalg.norm(A, axis=1)
        truth_rows = {tuple(np.round(np.r_[A[i] / nrm[i], b[i] / nrm[i]], 6)) for i in truth}
        our_rows = {tuple(np.round(np.r_[ours.A[i], ours.b[i]], 6)) for i in range(ours.n_rows)}
        if kind in ("duplicates",):
            # cdd marks every copy of a duplicated facet redundant: compare against unique rows
            Pu = HPolytope(A, b)
            truth_rows = {tuple(np.round(np.r_[Pu.A[i], Pu.b[i]], 6))
                          for i in cdd_essential(Pu.A, Pu.b)}
        assert our_rows == truth_rows
        # the essential representation describes the same set
        pts = rng.uniform(-3, 3, size=(2000, d))
        assert np.array_equal(P.contains(pts), ours.contains(pts))


def test_duplicates_and_scaled_rows_removed():
    A = np.array([[1.0, 0], [2, 0], [1, 0], [0, 1], [-1, 0], [0, -1]])
    b = np.array([1.0, 3, 2, 1, 1, 1])      # 2x <= 3 is x <= 1.5, looser than x <= 1
    P = HPolytope(A, b)
    assert P.n_rows == 4
    assert np.isclose(P.b[np.argmax(P.A[:, 0])], 1.0)


def test_chebyshev_backends_agree_and_emptiness():
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(size=(15, 3))
        b = rng.uniform(-0.3, 1.0, size=15)
        P = HPolytope(A, b)
        _, r1 = P.chebyshev_ball()
        _, r2 = P.chebyshev_ball(backend="highs")
        if np.isfinite(r2) and r2 > 0:
            assert abs(r1 - r2) < 1e-6
        else:
            assert r1 <= 1e-9
    box = HPolytope.from_box([0, 0], [1, 1e-9])
    assert box.is_empty(tol=1e-7)
    assert not HPolytope.from_box([0, 0], [1, 1]).is_empty()
    inverted = HPolytope.from_box([0, 0], [-1, 1])
    assert inverted.is_empty()


def test_queries_on_a_box():
    P = HPolytope.from_box([-1, -2], [3, 1])
    lo, hi = P.bounding_box()
    assert np.allclose(lo, [-1, -2]) and np.allclose(hi, [3, 1])
    assert np.allclose(P.support([[1, 1], [-1, 0]]), [4, 1])
    assert np.array_equal(P.contains(np.array([[0, 0], [4, 0], [3, 1]])), [True, False, True])
    Q = P.intersect([[1, 1]], [0])
    assert np.isclose(Q.support([[1, 1]])[0], 0)
    V = P.vertices_2d()
    assert V.shape == (4, 2) and np.isclose(P.volume_2d(), 12.0)


def test_lp_backends_agree():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(20, 4))
    b = rng.uniform(0.5, 1.0, 20)
    c = rng.normal(size=4)
    r1, r2 = lp.linprog(c, A, b), lp.linprog(c, A, b, backend="highs")
    assert r1.status == r2.status == "optimal" and abs(r1.fun - r2.fun) < 1e-7
    assert lp.linprog(c, np.vstack([np.eye(4), -np.eye(4)]), np.r_[np.ones(4), -2 * np.ones(4)]).status == "infeasible"


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        HPolytope(np.ones((3, 2)), np.ones(2))
    with pytest.raises(ValueError, match="NaN"):
        HPolytope(np.array([[np.nan, 1.0]]), [1.0])
    with pytest.raises(ValueError, match="backend"):
        lp.linprog([1.0], [[1.0]], [1.0], backend="nope")
    with pytest.raises(ValueError, match="dim=3"):
        HPolytope.from_box([0, 0, 0], [1, 1, 1]).vertices_2d()
