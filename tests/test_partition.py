"""CellComplex: eager BSP == lazy flood == independent oracles; exact affine maps; neighbours;
region refinement; volumes; save/load; bad input."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _nets import random_net, unit_domain  # noqa: E402

from agents.abstraction.model.network import ReLUNetwork  # noqa: E402
from agents.abstraction.cells.keys import key_pattern, pattern_key
from agents.abstraction.cells.partition import CellComplex  # noqa: E402


def f32_net(d, hidden, seed, target="delta", dt=None):
    """A random net with float32-exact weights (so regioncam sees the very same net)."""
    n = random_net(d, hidden, seed=seed, target=target, dt=dt)
    W = [w.astype(np.float32).astype(float) for w in n.weights]
    B = [b.astype(np.float32).astype(float) for b in n.biases]
    return ReLUNetwork(W, B, n.n_state, n.n_input, target, dt=dt)


def points_in_cell(cell, n, rng):
    """Random points of the cell's Chebyshev ball (all strictly inside the cell)."""
    u = rng.normal(size=(n, cell.centre.size))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rad = 0.999 * cell.radius * rng.random(n) ** (1 / cell.centre.size)
    return cell.centre + rad[:, None] * u


@pytest.mark.parametrize("hidden", [(12,), (8, 8)])
def test_2d_counts_match_regioncam(hidden):
    regioncam = pytest.importorskip("regioncam")
    for seed in range(3):
        net = f32_net(2, hidden, seed)
        cells = CellComplex(net, *unit_domain(2)).enumerate()
        rc = regioncam.Regioncam(size=1.0)
        for w, b in zip(net.weights[:-1], net.biases[:-1]):
            rc.linear(w.T.astype(np.float32), b.astype(np.float32))
            rc.relu()
        assert len(cells) == rc.num_faces
        # 2-D volumes add up exactly to the domain's
        vol = sum(c.polytope.volume_2d() for c in cells)
        assert abs(vol - 4.0) < 1e-9


@pytest.mark.parametrize("d,hidden", [(3, (10,)), (3, (6, 6)), (4, (9,))])
def test_eager_equals_flood_and_sampling_oracle(d, hidden):
    rng = np.random.default_rng(d)
    net = random_net(d, hidden, seed=d)
    lo, hi = unit_domain(d)
    cx = CellComplex(net, lo, hi)
    eager = {c.key for c in cx.enumerate()}
    flood = {c.key for c in CellComplex(net, lo, hi).flood()}
    assert eager == flood
    Z = lo + (hi - lo) * rng.random((40000, d))
    sampled = {pattern_key(p) for p in cx.bits_at(Z)}
    assert sampled <= eager                          # every pattern met by sampling is a cell
    for key in eager:                                # every cell's centre has its own pattern
        c = cx.cell(key_pattern(key))
        assert pattern_key(cx.bits_at(c.centre)) == key
        assert pattern_key(cx.bits_at(c.interior_point)) == key
    # Monte Carlo volume: the cells' membership counts partition the samples
    cells = cx.enumerate()
    hits = sum(int(np.sum(c.polytope.contains(Z, tol=0.0))) for c in cells)
    assert abs(hits - Z.shape[0]) <= 0.002 * Z.shape[0]   # boundary points counted twice, measure zero


@pytest.mark.parametrize("target", ["next_state", "delta", "acceleration"])
@pytest.mark.parametrize("hidden", [(8,), (6, 5)])
def test_affine_equals_forward_inside_every_cell(target, hidden):
    rng = np.random.default_rng(7)
    d = 4
    net = random_net(d, hidden, n_state=2, seed=11, target=target, dt=0.1 if target == "acceleration" else None)
    cx = CellComplex(net, *unit_domain(d))
    for cell in cx.enumerate():
        Z = points_in_cell(cell, 20, rng)
        pred = Z[:, :2] @ cell.A.T + Z[:, 2:] @ cell.B.T + cell.c
        assert np.max(np.abs(pred - net.forward(Z))) < 1e-9
        assert np.all(cell.polytope.contains(Z))


def test_neighbours_share_a_facet_and_differ_in_one_bit():
    net = random_net(3, (10,), seed=4)
    cx = CellComplex(net, *unit_domain(3))
    cells = cx.enumerate()
    n_checked = 0
    for cell in cells[:40]:
        for nb in cx.neighbours(cell.pattern):
            assert np.sum(cell.pattern != nb.pattern) == 1
            k = int(np.flatnonzero(cell.pattern != nb.pattern)[0])
            row = int(np.flatnonzero(cell.facet_bits == k)[0])
            a = cell.polytope.A[row]
            both = cell.polytope.intersect(nb.polytope.A, nb.polytope.b)
            idx = int(np.argmax(both.A @ a))                  # the shared hyperplane, cell's side
            assert np.allclose(both.A[idx], a)
            # (n-1)-dim facet: Chebyshev radius inside the hyperplane > tol
            _, r = both.facet_radius(idx)
            assert r > cx.tol
            n_checked += 1
    assert n_checked > 40
    # walls are marked -1; every row is a wall or a neuron bit
    assert all(np.all(c.facet_bits >= -1) for c in cells)
    assert any(np.any(c.facet_bits == -1) for c in cells)


def test_region_refinement_cells_inside_or_outside():
    rng = np.random.default_rng(2)
    net = random_net(4, (8,), n_state=2, seed=5)
    lo, hi = unit_domain(4)
    obstacle = (np.vstack([np.eye(2), -np.eye(2)]), np.array([0.5, 0.4, 0.1, 0.3]))   # [-0.1,0.5]x[-0.3,0.4]
    target = (np.array([[1.0, 1.0]]), np.array([-0.8]))                               # x + y <= -0.8
    outside = (np.array([[1.0, 0.0]]), np.array([5.0]))                               # does not cut D
    cx = CellComplex(net, lo, hi, regions=[obstacle, target, outside])
    assert cx.n_bits == 8 + 4 + 1 + 1
    cells = cx.enumerate()
    assert {c.key for c in cells} == {c.key for c in CellComplex(net, lo, hi, regions=[obstacle, target, outside]).flood()}
    for cell in cells:
        Z = points_in_cell(cell, 30, rng)
        for r, (H, h) in enumerate([obstacle, target, outside]):
            inside = np.all(Z[:, :2] @ H.T <= h, axis=1)
            assert np.all(inside == cx.cell_inside_region(cell, r))
    n_in = sum(cx.cell_inside_region(c, 0) for c in cells)
    assert 0 < n_in < len(cells)
    # unrefined complex: footprint-meets labels are a superset of the refined inside labels
    cx0 = CellComplex(net, lo, hi)
    meet = cx0.cells_meeting(*obstacle)
    assert 0 < len(meet) <= len(cx0.enumerate())


@pytest.mark.parametrize("case", ["shared_faces", "zero_bias_deep"])
def test_degenerate_arrangements(case):
    """Faces on domain walls, duplicated and shared region faces; hyperplanes all through one point."""
    d = 4 if case == "shared_faces" else 3
    lo, hi = unit_domain(d)
    regions = None
    if case == "shared_faces":
        net = random_net(4, (10,), n_state=2, seed=9)
        H = np.vstack([np.eye(2), -np.eye(2)])
        regions = [(H, np.array([1.0, 0.5, 0.0, 0.5])), (H, np.array([0.0, 0.5, 1.0, 0.5])),
                   (H, np.array([0.5, 0.5, 0.5, 0.5])), (np.array([[1.0, 0], [1.0, 0]]), np.array([0.2, 0.2]))]
    else:
        n = random_net(3, (5, 5), seed=2)
        net = ReLUNetwork(n.weights, [np.zeros(5), np.zeros(5), n.biases[-1]], n.n_state, n.n_input)
    cx = CellComplex(net, lo, hi, regions=regions)
    eager = {c.key for c in cx.enumerate()}
    assert eager == {c.key for c in CellComplex(net, lo, hi, regions=regions).flood()}
    Z = lo + (hi - lo) * np.random.default_rng(0).random((30000, d))
    assert {pattern_key(p) for p in cx.bits_at(Z)} <= eager
    for key in eager:
        assert pattern_key(cx.bits_at(cx.cell(key_pattern(key)).centre)) == key


def test_lazy_queries_cache_and_cell_at():
    net = random_net(3, (10,), seed=1)
    cx = CellComplex(net, *unit_domain(3))
    z = np.array([0.1, -0.2, 0.3])
    c = cx.cell_at(z)
    assert c.polytope.contains(z)
    assert cx.cell(c.pattern) is c and cx.stats["cache_hits"] >= 1
    assert cx.cell_of(z[:1], z[1:]) is c
    bad = c.pattern.copy()
    # an all-ones pattern of a random net is usually empty; either way cell() answers consistently
    out = cx.cell(np.ones_like(bad))
    assert out is None or out.radius > cx.tol


def test_save_load_roundtrip(tmp_path):
    net = random_net(3, (8,), seed=3)
    regions = [(np.array([[1.0]]), np.array([0.2]))]
    cx = CellComplex(net, *unit_domain(3), regions=regions)
    keys = {c.key for c in cx.enumerate()}
    cx.save(tmp_path / "cx.npz")
    cx2 = CellComplex.load(tmp_path / "cx.npz")
    assert {c.key for c in cx2.cells()} == keys
    c = cx2.cells()[0]
    assert np.allclose(c.A, cx.cell(c.pattern).A)
    assert cx2.n_bits == cx.n_bits


def test_bad_input_raises_value_error():
    net = random_net(3, (8,), seed=0)
    with pytest.raises(ValueError, match="inverted"):
        CellComplex(net, [0, 0, 0], [1, -1, 1])
    with pytest.raises(ValueError, match="length d=3"):
        CellComplex(net, [0, 0], [1, 1])
    cx = CellComplex(net, *unit_domain(3))
    with pytest.raises(ValueError, match="n_bits=8"):
        cx.cell(np.zeros(5, dtype=bool))
    with pytest.raises(ValueError, match="outside the domain"):
        cx.cell_at([2.0, 0, 0])
    with pytest.raises(ValueError, match="n_state=1"):
        CellComplex(net, *unit_domain(3), regions=[(np.ones((1, 3)), np.ones(1))])
    W = [w.copy() for w in net.weights]
    W[0][0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ReLUNetwork(W, net.biases, 1, 2)


def _generic_complex(net, lo, hi, regions):
    """The same complex with the fixed-hyperplane fast path switched off (general rows)."""
    cx = CellComplex(net, lo, hi, regions=regions)
    cx._table = None
    return cx


@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_hyperplane_rows_equal_general_normalisation(seed):
    """One hidden layer: cell rows from the precomputed table == normalise_rows of the raw rows
    (same rows, order, bits and emptiness), with region faces that duplicate walls and each other."""
    rng = np.random.default_rng(seed)
    net = random_net(4, (10,), n_state=2, seed=9 + seed)
    lo, hi = unit_domain(4)
    H = np.vstack([np.eye(2), -np.eye(2)])
    regions = [(H, np.array([1.0, 0.5, 0.0, 0.5])), (H, np.array([0.0, 0.5, 1.0, 0.5])),
               (np.array([[1.0, 0], [2.0, 0]]), np.array([0.2, 0.4]))]
    fast, slow = CellComplex(net, lo, hi, regions=regions), _generic_complex(net, lo, hi, regions)
    assert fast._row_table() is not None and fast._row_table()["dup_i"].size > 0
    pats = [rng.random(fast.n_bits) < 0.5 for _ in range(200)] + [fast.bits_at(z) for z in
                                                                  lo + (hi - lo) * rng.random((100, 4))]
    for p in pats:
        (P1, b1), (P2, b2) = fast.cell_polytope(p), slow.cell_polytope(p)
        assert np.array_equal(P1.A, P2.A) and np.array_equal(P1.b, P2.b) and np.array_equal(b1, b2)
        assert P1._infeasible == P2._infeasible
        c1, r1 = P1.chebyshev_ball()
        assert np.isclose(r1, P2.chebyshev_ball()[1], atol=1e-12)
    # and the lazy queries built on them agree
    for z in lo + (hi - lo) * rng.random((15, 4)):
        a, b = fast.cell_at(z), slow.cell_at(z)
        assert a.key == b.key and np.array_equal(a.facet_bits, b.facet_bits)
        assert [n.key for n in fast.neighbours(a)] == [n.key for n in slow.neighbours(b)]


def test_essential_rows_equal_facet_lp_decision():
    """The cheap certificates (centre projections, crossings towards flipped cells) and minrep
    decide exactly what the facet LP decides, row by row."""
    net = random_net(4, (12,), n_state=2, seed=3)
    lo, hi = unit_domain(4)
    cx = CellComplex(net, lo, hi, regions=[(np.vstack([np.eye(2), -np.eye(2)]), np.array([0.5, 0.4, 0.1, 0.3]))])
    n_rows = 0
    for cell in cx.enumerate()[:60]:
        full = cell.full_polytope
        ess = set(full.facets(cx.tol, candidates=cell._crossings)[0].tolist())
        for i in range(full.n_rows):
            assert (i in ess) == (full.facet_radius(i)[1] > cx.tol)
            n_rows += 1
        # every facet point lies on its hyperplane and inside the polytope
        idx, pts, rad = full.facets(cx.tol)
        assert np.allclose(np.einsum("ij,ij->i", full.A[idx], pts), full.b[idx], atol=1e-9)
        assert np.all(full.contains(pts, tol=1e-9)) and np.all(rad > cx.tol)
    assert n_rows > 500


def _regions_with_duplicates():
    H = np.vstack([np.eye(2), -np.eye(2)])
    return [(H, np.array([1.0, 0.5, 0.0, 0.5])), (H, np.array([0.0, 0.5, 1.0, 0.5])),
            (np.array([[1.0, 0], [2.0, 0]]), np.array([0.2, 0.4]))]


def test_cells_built_by_flips_equal_fresh_cells():
    """Neighbours are built from their parent's rows (one sign flipped, duplicate merging
    re-checked): rows, bits and Chebyshev ball equal a fresh build of the same pattern, exactly."""
    net = random_net(4, (10,), n_state=2, seed=11)
    lo, hi = unit_domain(4)
    H = np.vstack([np.eye(2), -np.eye(2)])
    regions = [(H, np.array([0.5, 0.6, 0.1, 0.3])), (H, np.array([0.2, 0.1, 0.7, 0.4]))]   # x, y
    cx = CellComplex(net, lo, hi, regions=regions)  # groups of parallel rows of equal sizes
    cells = cx.flood(max_cells=400)
    for key, c in cx._cache.items():              # every flip built on the way, empty ones too
        fresh = CellComplex(net, lo, hi, regions=regions).cell(key_pattern(key))
        assert (c is None) == (fresh is None)
        if c is None:
            continue
        assert np.array_equal(c.full_polytope.A, fresh.full_polytope.A)
        assert np.array_equal(c.full_polytope.b, fresh.full_polytope.b)
        assert np.array_equal(c.full_bits, fresh.full_bits)
        assert np.array_equal(c.centre, fresh.centre) and c.radius == fresh.radius
    region_bits = np.concatenate(cx.region_bits)
    assert any(np.any(c.pattern[region_bits] != nb.pattern[region_bits])
               for c in cells[:40] for nb in cx.neighbours(c))     # flips of duplicated region faces
    assert len(cx._layouts) > 1                                    # duplicate merging differed


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_neighbours_are_the_nonempty_flips_across_facets(seed):
    """One hidden layer: neighbours (minrep + flipped cells, no facet LP in the generic case) are
    exactly the non-empty one-bit flips across rows whose facet LP radius is > tol, and equal
    those of the general path (certificates, crossings, facet LPs)."""
    net = random_net(4, (12,), n_state=2, seed=20 + seed)
    lo, hi = unit_domain(4)
    regions = _regions_with_duplicates() if seed == 0 else None
    cx, slow = CellComplex(net, lo, hi, regions=regions), _generic_complex(net, lo, hi, regions)
    oracle = CellComplex(net, lo, hi, regions=regions)
    n = 0
    for cell in cx.enumerate()[:50]:
        got = [nb.key for nb in cx.neighbours(cell)]
        assert got == [nb.key for nb in slow.neighbours(cell.pattern)]
        full = oracle.cell(cell.pattern).full_polytope
        want = []
        for i in range(full.n_rows):
            bit = int(oracle.cell(cell.pattern).full_bits[i])
            if bit < 0 or full.facet_radius(i)[1] <= cx.tol:
                continue
            q = cell.pattern.copy()
            q[bit] = ~q[bit]
            if oracle.cell(q) is not None:
                want.append(pattern_key(q))
        assert [k for k in got if sum(a != b for a, b in zip(k, cell.key)) == 1] == want
        n += len(want)
    assert n > 100


def _box(xl, xh, yl, yh):
    return np.vstack([np.eye(2), -np.eye(2)]), np.array([xh, yh, -xl, -yl])


def coplanar_scene(shift=0.0):
    """Target [0.6, 1] x [-0.2, 0.2]; obstacles A (y >= 0.3) and B (y <= -0.3) whose right faces
    x = 0.6 are flush with the target's left face (opposite orientation) and whose left faces
    x = -0.3 (+ shift for B) lie on one plane; C, beside A, shares A's bottom and top face planes
    y = 0.3, y = 0.8.  Rows: target 0-3, A 4-7, B 8-11, C 12-15 (x_hi, y_hi, -x_lo, -y_lo)."""
    return [_box(0.6, 1.0, -0.2, 0.2), _box(-0.3, 0.6, 0.3, 0.8), _box(-0.3 + shift, 0.6, -0.8, -0.3),
            _box(-0.9, -0.6, 0.3, 0.8)]


def _expected_groups(cx, regions):
    """Region bits on one plane, from the rows' exact values (normalised, up to sign)."""
    rows = np.vstack([np.c_[H, -h] for H, h in regions])
    bits = np.concatenate(cx.region_bits)
    groups = {}
    for k, r in zip(bits.tolist(), rows):
        if cx._bit_const[k] >= 0:
            continue
        r = r / np.linalg.norm(r[:2])
        r = r if r[np.flatnonzero(r[:2])[0]] > 0 else -r
        groups.setdefault(tuple(np.round(r, 9)), []).append(k)
    return sorted(g for g in groups.values() if len(g) > 1)


@pytest.mark.parametrize("hidden", [(6,), (4, 4)])
def test_coincident_faces_flip_together(hidden):
    """Faces of several regions on one plane (same or opposite orientation) form one plane group;
    a cell's neighbour across that plane flips every bit of the group (the one-bit flip is empty),
    the flood over neighbours reaches every cell, and region membership stays exact."""
    rng = np.random.default_rng(0)
    net = random_net(3, hidden, n_state=2, seed=3)
    lo, hi = unit_domain(3)
    regions = coplanar_scene()
    cx = CellComplex(net, lo, hi, regions=regions)
    groups = sorted(g.tolist() for g in cx.plane_groups)
    assert groups == _expected_groups(cx, regions)
    assert [2, 4, 8] in [[k - cx.n_neurons for k in g] for g in groups]      # flush faces
    cells = cx.enumerate()
    keys = {c.key for c in cells}
    assert keys == {c.key for c in CellComplex(net, lo, hi, regions=regions).flood()}
    across = 0
    for cell in cells:
        nbs = cx.neighbours(cell)
        assert all(nb is not None and nb.radius > cx.tol for nb in nbs)
        for nb in nbs:
            diff = np.flatnonzero(cell.pattern != nb.pattern)
            assert cx.plane_distance(cell, nb) == 1
            assert tuple(diff.tolist()) == cx.flip_set(int(diff[0]))
            if diff.size > 1:
                across += 1
                for k in diff:                         # each single flip is empty
                    q = cell.pattern.copy()
                    q[k] = ~q[k]
                    assert cx.cell(q) is None
        for r in range(len(regions)):
            Z = points_in_cell(cell, 10, rng)
            H, h = regions[r]
            assert np.all(np.all(Z[:, :2] @ H.T <= h, axis=1) == cx.cell_inside_region(cell, r))
    assert across > 0
    if len(hidden) == 1:    # one layer: the neighbours are exactly the cells one hyperplane away
        for cell in cells[:30]:
            want = {k for k in keys if k != cell.key and cx.plane_distance(cell.key, k) == 1}
            assert {nb.key for nb in cx.neighbours(cell)} == want


def test_plane_groups_tolerance_and_generic_case():
    """Faces within 2 tol of each other over D are one plane; 1e-3 apart they are not; a generic
    complex has no groups and every flip set is a single bit."""
    net = random_net(3, (6,), n_state=2, seed=3)
    lo, hi = unit_domain(3)
    near = CellComplex(net, lo, hi, regions=coplanar_scene(shift=0.5e-7))
    far = CellComplex(net, lo, hi, regions=coplanar_scene(shift=1e-3))
    sizes = lambda cx: sorted(len(g) for g in cx.plane_groups)   # noqa: E731
    assert sizes(near) == [2, 2, 2, 3]
    assert sizes(far) == [2, 2, 3]        # B's left face is off A's
    plain = CellComplex(net, lo, hi, regions=[_box(-0.3, 0.6, 0.3, 0.8)])
    assert plain.plane_groups == []
    assert all(plain.flip_set(k) == (k,) for k in range(plain.n_bits))
    a, b = plain.enumerate()[:2]
    assert plain.plane_distance(a, b) == int(np.sum(a.pattern != b.pattern))
    with pytest.raises(ValueError, match="bit"):
        plain.flip_set(plain.n_bits)


@pytest.mark.parametrize("hidden,target", [((10,), "delta"), ((7, 6), "next_state")])
def test_the_compiled_rollout_locates_the_cells_and_applies_their_maps(hidden, target):
    """``CellComplex.rollout`` (``network_rollout``) against the step-by-step rollout through
    ``locate`` and each cell's map (eq. 14), with region faces and states that leave D (their
    patterns are those of the clipped points, their next states the unclipped points' under
    those cells' maps): the same cells, the same states to rounding, and it returns every step
    unless it stopped where ``locate``'s cell has another pattern."""
    rng = np.random.default_rng(11)
    net = random_net(3, hidden, n_state=2, seed=3, target=target)
    lo, hi = unit_domain(3)
    box = (np.vstack([np.eye(2), -np.eye(2)]), np.array([0.3, 0.2, 0.1, 0.4]))
    cx = CellComplex(net, lo, hi, regions=[box])
    full = left = 0
    for _ in range(30):
        x0, U = rng.uniform(-1, 1, 2), rng.uniform(-1.3, 1.3, (12, 1))
        xs, cells = cx.rollout(x0, U)
        assert len(xs) == len(cells) + 1
        x = x0
        for k, cell in enumerate(cells):
            z = np.concatenate([x, U[k]])
            left += bool(np.any(z < lo) or np.any(z > hi))
            assert cell.key == cx.locate(z).key
            x = cell.A @ x + cell.B @ U[k] + cell.c
            assert np.allclose(xs[k + 1], x, rtol=1e-12, atol=1e-12)
        full += len(cells) == len(U)
    assert full >= 28 and left > 0


@pytest.mark.parametrize("hidden", [(10,), (7, 5)])
def test_the_compiled_feedback_rollout_is_the_networks_under_the_error_feedback(hidden):
    """``CellComplex.feedback_rollout`` against the step-by-step loop u_k = clip(u_bar_k - K_k
    (x_k - x_bar_k)), x_{k+1} = NN(x_k, u_k) (``feedback_input``, ``ReLUNetwork.forward``):
    the same inputs to rounding, with inputs clipped and states that leave D (the network there
    is evaluated as it is, not at a clipped point), and the nominal's inputs left as they were."""
    from agents.abstraction.control.controller import feedback_input
    rng = np.random.default_rng(5)
    net = random_net(3, hidden, n_state=2, seed=4, target="delta")
    lo, hi = unit_domain(3)
    cx = CellComplex(net, lo, hi, regions=[(np.eye(2), np.array([0.3, 0.2]))])
    clipped = left = 0
    for _ in range(20):
        N = 15
        x0, u_bar = rng.uniform(-1, 1, 2), rng.uniform(-0.9, 0.9, (N, 1))
        x_bar, K = rng.uniform(-1, 1, (N, 2)), rng.normal(0, 2, (N, 1, 2))
        kept = u_bar.copy()
        U = cx.feedback_rollout(x0, u_bar, x_bar, K, [-0.9], [0.9])
        np.testing.assert_array_equal(u_bar, kept)
        x = x0
        for k in range(N):
            u, sat = feedback_input(u_bar[k], K[k], x, x_bar[k], np.array([-0.9]), np.array([0.9]))
            np.testing.assert_allclose(U[k], u, rtol=1e-12, atol=1e-12)
            clipped += sat
            left += bool(np.any(x < lo[:2]) or np.any(x > hi[:2]))
            x = net.forward(np.concatenate([x, u]))
    assert clipped > 0 and left > 0
