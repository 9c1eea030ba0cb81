"""Tube-MPC (eqs. 33-34) over mode sequences: QP cross-check, tube, PWA mode-sequence iteration."""
import numpy as np
import pytest

from agents.abstraction.control.qp import DenseQP, solve_qp

from agents.abstraction.control.minimax import robust_gain
from agents.abstraction.control.tube_mpc import (TubeMPC, joint_polytope, mrpi_outer, terminal_box,
                                         terminal_from_mode)
from tests._control_fixtures import Mode, box, double_integrator, pwa_cells


def make_mpc(A, B, N=10, eps=0.002, tube="stagewise", solver="daqp", x_box=2.0):
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    return TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=N, x_low=[-x_box, -1.5],
                   x_high=[x_box, 1.5], u_low=[-1.0], u_high=[1.0], w_bound=[eps, eps], gain=K,
                   tube=tube, solver=solver)


@pytest.mark.parametrize("seed", range(12))
def test_qp_matches_osqp_on_random_instances(seed):
    rng = np.random.default_rng(seed)
    A, B, c = double_integrator(c=rng.uniform(-0.02, 0.02, 2))
    lo = rng.uniform(-1.5, -0.5, 3)
    hi = rng.uniform(0.5, 1.5, 3)
    H, h = box(lo, hi)
    extra = rng.standard_normal((3, 3))
    H = np.vstack([H, extra]); h = np.concatenate([h, np.abs(extra).sum(1) * 0.8])
    mode = Mode(A, B, c, H, h, "m")
    tube = ["stagewise", "fixed"][seed % 2]
    x0 = rng.uniform(lo[:2] * 0.5, hi[:2] * 0.5)
    term = terminal_box(rng.uniform(-0.3, 0, 2), rng.uniform(0, 0.3, 2)) if seed % 3 else None
    sols = [make_mpc(A, B, N=8, tube=tube, solver=s).solve(x0, [mode] * 8, term, x_ref=[0.1, 0],
                                                            terminal_soft=True) for s in ("daqp", "osqp")]
    assert sols[0].status == sols[1].status
    if sols[0].ok:
        assert np.abs(sols[0].u_bar - sols[1].u_bar).max() < 1e-5
        assert sols[0].cost == pytest.approx(sols[1].cost, rel=1e-6, abs=1e-8)


def test_dense_qp_workspace_matches_one_shot_solves():
    """DenseQP (one DAQP workspace, vectors updated) gives the one-shot solution on a sequence of
    right-hand sides, and still reports an infeasible one after feasible solves."""
    rng = np.random.default_rng(3)
    M = rng.standard_normal((6, 6)); H = M @ M.T + np.eye(6)
    A = rng.standard_normal((10, 6))
    qp = DenseQP(H, A)
    lb, ub = -np.ones(6), np.ones(6)
    for _ in range(5):
        f, b = rng.standard_normal(6), rng.uniform(0.1, 1.0, 10)
        r1, r2 = qp.solve(f, b, lb, ub), solve_qp(H, f, A, b, lb, ub)
        assert r1.status == r2.status == "optimal"
        assert np.allclose(r1.x, r2.x, atol=1e-10) and r1.objective == pytest.approx(r2.objective)
    A_inf = A.copy(); A_inf[1] = -A[0]
    b_bad = np.full(10, 5.0); b_bad[1] = -np.abs(A[0]).sum() - 1.0  # a0 v >= |a0|_1 + 1, |v| <= 1
    qp2 = DenseQP(H, A_inf)
    assert qp2.solve(np.zeros(6), np.full(10, 5.0), lb, ub).status == "optimal"
    assert qp2.solve(np.zeros(6), b_bad, lb, ub).status == "infeasible"
    assert solve_qp(H, np.zeros(6), A_inf, b_bad, lb, ub).status == "infeasible"


def test_infeasible_is_reported_not_raised():
    A, B, c = double_integrator()
    H, h = box([-1, -1, -1], [1, 1, 1])
    mode = Mode(A, B, c, H, h, "m")
    far = terminal_box([5.0, 0.0], [6.0, 0.1])  # outside the domain
    s = make_mpc(A, B).solve([0.0, 0.0], [mode] * 10, far)
    assert s.status == "infeasible" and s.x_bar is None and not s.ok


def test_mrpi_outer_is_robust_invariant():
    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    AK = A - B @ K
    eps = np.array([0.01, 0.02])
    G, a, s = mrpi_outer(AK, eps)
    assert 0 <= a < 1 and s >= 1
    rng = np.random.default_rng(0)
    for c in rng.standard_normal((200, 2)):
        # h_{A_K Z + W}(c) <= h_Z(c)  for all directions  <=>  A_K Z + W within Z
        lhs = np.abs(c @ AK @ G).sum() + np.abs(c) @ eps
        assert lhs <= np.abs(c @ G).sum() + 1e-12


def test_stagewise_tightening_is_support_of_error_set():
    """Row tightening of step i equals sum_{k<i} h_W((A_K^k)' c) for a single mode."""
    A, B, c = double_integrator()
    H, h = box([-1, -1, -1], [1, 1, 1])
    mode = Mode(A, B, c, H, h, "m")
    mpc = make_mpc(A, B, N=6, eps=0.01)
    s = mpc.solve([0.0, 0.0], [mode] * 6)
    K = mpc.gain(mode)
    AK = A - B @ K
    Hx, Hu = H[:, :2], H[:, 2:]
    Crow = Hx - Hu @ K
    rows0 = np.where(s.row_step == 3)[0][:H.shape[0]]  # the cell rows come first at each step
    expect = sum(np.abs(Crow @ np.linalg.matrix_power(AK, k)) @ mpc.eps for k in range(3))
    assert np.allclose(s.tightening[rows0], expect)
    hw = sum(np.abs(np.linalg.matrix_power(AK, k)) @ mpc.eps for k in range(3))
    assert np.allclose(s.tube_halfwidth[3], hw)


def test_shortest_horizon_terminal_in_next_cell():
    A, B, c = double_integrator()
    H1, h1 = box([-1, -1, -1], [0, 1, 1]); H2, h2 = box([0, -1, -1], [1, 1, 1])
    m1, m2 = Mode(A, B, c, H1, h1, "a"), Mode(A, B, c, H2, h2, "b")
    mpc = make_mpc(A, B, N=30, eps=0.001)
    s = mpc.solve_transition([-0.3, 0.0], m1, terminal_from_mode(m2), x_ref=[0.5, 0])
    assert s.status == "optimal" and s.terminal_reached and s.horizon < 30
    zN = np.concatenate([s.x_bar[-1], s.u_terminal])
    assert m2.contains(zN)
    for i in range(s.horizon):
        assert m1.contains(np.concatenate([s.x_bar[i], s.u_bar[i]]))
    # one step shorter cannot meet the terminal constraint exactly
    s2 = mpc.solve([-0.3, 0.0], [m1] * (s.horizon - 1), terminal_from_mode(m2), x_ref=[0.5, 0],
                   terminal_soft=True)
    assert s2.status != "optimal"
    # next cell out of reach within N: relaxed, but progress towards it
    far = make_mpc(A, B, N=3, eps=0.001, x_box=3.0)
    r = far.solve_transition([-0.9, 0.0], m1, terminal_from_mode(m2), x_ref=[0.5, 0])
    assert r.status == "relaxed" and r.x_bar[-1, 0] > -0.9


@pytest.mark.parametrize("hint", [None, 30, 20, 5])
def test_long_horizon_is_shortened_when_the_tube_outgrows_the_terminal_step(hint):
    """Regression (benchmark at N = 40): with a barely contracting closed loop (here K = 0) the
    stage-wise tube grows with the step index, so at long horizons the terminal constraint is only
    met with slack although shorter horizons meet it exactly; the horizon search must then shorten
    instead of returning "relaxed"."""
    A, B, c = double_integrator()
    H1, h1 = box([-1, -1, -1], [0, 1, 1]); H2, h2 = box([0, -1, -1], [1, 1, 1])
    m1, m2 = Mode(A, B, c, H1, h1, "a"), Mode(A, B, c, H2, h2, "b")
    mpc = TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=30, x_low=[-2, -1.5], x_high=[2, 1.5],
                  u_low=[-1], u_high=[1], w_bound=[0.002, 0.002], gain=np.zeros((1, 2)))
    x0, term = [-0.3, 0.0], terminal_from_mode(m2)

    def exact(k):
        return mpc.solve(x0, [m1] * k, term, x_ref=[0.5, 0], terminal_soft=True).status == "optimal"

    assert not exact(30)                      # the failure mode: relaxed at the full horizon
    s = mpc.solve_transition(x0, m1, term, x_ref=[0.5, 0], horizon_hint=hint)
    assert s.status == "optimal" and s.terminal_reached
    assert exact(s.horizon) and not any(exact(k) for k in range(1, s.horizon))  # the shortest
    assert m2.contains(np.concatenate([s.x_bar[-1], s.u_terminal]))


def test_known_inexact_horizons_are_not_probed():
    """``min_exact``: horizons below it are taken as inexact without a QP; the result is still an
    exact solution (terminal met) even when the bound is wrong (too high)."""
    A, B, c = double_integrator()
    H1, h1 = box([-1, -1, -1], [0, 1, 1]); H2, h2 = box([0, -1, -1], [1, 1, 1])
    m1, m2 = Mode(A, B, c, H1, h1, "a"), Mode(A, B, c, H2, h2, "b")
    mpc = make_mpc(A, B, N=30, eps=0.001)
    x0, term = [-0.3, 0.0], terminal_from_mode(m2)
    s = mpc.solve_transition(x0, m1, term, x_ref=[0.5, 0])
    assert s.status == "optimal" and s.qp_solves > 1
    k = s.horizon
    s1 = mpc.solve_transition(x0, m1, term, x_ref=[0.5, 0], horizon_hint=k, min_exact=k)
    assert s1.qp_solves == 1 and s1.horizon == k and np.allclose(s1.u_bar, s.u_bar)
    s2 = mpc.solve_transition(x0, m1, term, x_ref=[0.5, 0], horizon_hint=k, min_exact=k - 2)
    assert s2.horizon == k and s2.qp_solves == 2          # probes k - 1 only
    wrong = mpc.solve_transition(x0, m1, term, x_ref=[0.5, 0], horizon_hint=k + 3, min_exact=k + 3)
    assert wrong.status == "optimal" and wrong.horizon == k + 3 and wrong.terminal_reached
    assert m2.contains(np.concatenate([wrong.x_bar[-1], wrong.u_terminal]))


def test_pwa_mode_sequence_reaches_goal_several_cells_away():
    cells = pwa_cells()
    lookup = {m.key: m for m in cells}

    def locate(z):
        for m in cells:
            if m.contains(z, tol=1e-9):
                return m
        return None

    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    mpc = TubeMPC(np.diag([10.0, 1.0]), 0.1 * np.eye(1), P=np.diag([50.0, 5.0]), horizon=25,
                  x_low=[-2, -1.5], x_high=[2, 1.5], u_low=[-1], u_high=[1], w_bound=[1e-4, 1e-4],
                  gain=K)
    x = np.array([-1.7, 0.0])
    goal = np.array([1.5, 0.0])
    term = terminal_box(goal - 0.05, goal + 0.05)
    visited = set()
    u_init = None
    for step in range(120):
        s = mpc.solve_sequence(x, locate, terminal=term, x_ref=goal, u_init=u_init)
        assert s.ok, s.status
        for i in range(s.horizon):
            z = np.concatenate([s.x_bar[i], s.u_bar[i]])
            assert s.modes[i].contains(z, tol=1e-7)
            # the nominal map of each step is its own cell's map
            Ai, Bi, ci = lookup[s.modes[i].key].A, lookup[s.modes[i].key].B, lookup[s.modes[i].key].c
            assert np.allclose(s.x_bar[i + 1], Ai @ s.x_bar[i] + Bi @ s.u_bar[i] + ci)
        visited.add(s.modes[0].key)
        md = locate(np.concatenate([x, s.u_bar[0]]))
        x = md.A @ x + md.B @ s.u_bar[0] + md.c
        u_init = s.u_bar[1:]
        if np.all(np.abs(x - goal) <= 0.05):
            break
    assert np.all(np.abs(x - goal) <= 0.05)
    assert {"cell0", "cell1", "cell2", "cell3"} <= visited


def _pwa_setup(horizon):
    """``locate`` over the four PWA cells and a tube-MPC for them (the goal at x = 1.5)."""
    cells = pwa_cells()

    def locate(z):
        return next((m for m in cells if m.contains(z, tol=1e-9)), None)

    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    mpc = TubeMPC(np.diag([10.0, 1.0]), 0.1 * np.eye(1), P=np.diag([50.0, 5.0]), horizon=horizon,
                  x_low=[-2, -1.5], x_high=[2, 1.5], u_low=[-1], u_high=[1], w_bound=[1e-4, 1e-4],
                  gain=K)
    return locate, mpc


def test_longest_feasible_prefix_search_with_and_without_a_hint():
    """The repair's search for the longest feasible prefix finds the boundary of a monotone
    predicate from any hint, and in at most 2 probes from the last answer or one more."""
    from agents.abstraction.control.tube_mpc import _longest_true
    for n in range(2, 26):
        for b in range(n):                          # ok(k) for k <= b
            for hint in [None] + list(range(-1, n + 2)):
                probes = []
                k = _longest_true(lambda k: probes.append(k) or k <= b, n, hint)
                assert k == b, (n, b, hint)
                assert all(1 <= p < n for p in probes)
                if hint is not None and b >= 1 and hint in (b, b + 1):
                    assert len(probes) <= 2, (n, b, hint, probes)


def test_mode_iterations_bound_the_iteration_qps():
    """solve_sequence(max_iter=k) runs at most k QPs of the mode-sequence iteration, and the
    controller's ``mode_iterations`` is what it passes."""
    from agents.abstraction.control.controller import HybridController

    locate, mpc = _pwa_setup(horizon=25)
    x, goal = np.array([-1.7, 0.0]), np.array([1.5, 0.0])
    term = terminal_box(goal - 0.05, goal + 0.05)
    full = mpc.solve_sequence(x, locate, terminal=term, x_ref=goal, shortcut=False)
    assert full.ok and full.mode_iterations > 1        # the modes change at least once
    one = mpc.solve_sequence(x, locate, terminal=term, x_ref=goal, shortcut=False, max_iter=1)
    assert one.mode_iterations == 1 and one.ok
    ctrl = HybridController(mpc, mode_iterations=1)
    ctrl.set_transition(locate=locate, terminal=term, x_ref=goal)
    assert ctrl.step(x)[1].solution.mode_iterations == 1
    with pytest.raises(ValueError, match="mode_iterations"):
        HybridController(mpc, mode_iterations=0)



@pytest.mark.parametrize("with_terminal", [True, False])
def test_mode_sequence_shortcut_gives_the_iterations_result(with_terminal):
    """solve_sequence's shortcut (the final QP of the initial modes, accepted when no cell or
    added terminal row is active and its rollout keeps the modes) returns what the iteration
    returns, with fewer QPs."""
    locate, mpc = _pwa_setup(horizon=20)
    goal = np.array([1.5, 0.0])
    term = terminal_box(goal - 0.05, goal + 0.05) if with_terminal else None
    x, u_init, taken = np.array([-1.7, 0.0]), None, 0
    E = np.diag([1e-4, 1e-4])
    for step in range(40):
        s = mpc.solve_sequence(x, locate, terminal=term, x_ref=goal, u_init=u_init, error_set=E)
        r = mpc.solve_sequence(x, locate, terminal=term, x_ref=goal, u_init=u_init, error_set=E,
                               shortcut=False)
        assert s.status == r.status and s.horizon == r.horizon
        assert [m.key for m in s.modes] == [m.key for m in r.modes]
        assert np.allclose(s.u_bar, r.u_bar, atol=1e-8) and np.allclose(s.x_bar, r.x_bar, atol=1e-8)
        assert np.allclose(s.tube_halfwidth, r.tube_halfwidth)
        if s.info.get("shortcut"):
            taken += 1
            assert s.qp_solves == 1 < r.qp_solves
        md = locate(np.concatenate([x, s.u_bar[0]]))
        x = md.A @ x + md.B @ s.u_bar[0] + md.c
        u_init = s.u_bar[1:]
    assert taken > 0


def test_duplicate_rows_are_merged_without_changing_the_feasible_set():
    """Rows equal in (G, Gx) (a cell's state bound on a domain wall) are merged into one QP row
    with the least right-hand side: same feasible set as all rows."""
    A, B, c = double_integrator()
    H, h = box([-2, -1, -1], [0.5, 1.5, 1])       # x1 >= -2 and x2 <= 1.5 lie on domain walls
    md = Mode(A, B, c, H, h, "a")
    mpc = make_mpc(A, B, N=6, eps=0.01)
    term = terminal_box([0.2, -0.2], [0.4, 0.2])
    prob = mpc._problem([md] * 6, term, True, True)
    assert prob.row_order is not None and prob.qp.A.shape[0] < prob.G.shape[0]
    x0 = np.array([-0.5, 0.2])
    GG = np.hstack([prob.G, prob.Gx])
    b_full = prob.g - prob.t0 - prob.Gx @ x0
    b_qp = np.minimum.reduceat(b_full[prob.row_order], prob.row_starts)
    GG_qp = GG[prob.row_order[prob.row_starts]]
    assert np.allclose(GG_qp[:, :prob.nv], prob.qp.A, rtol=0, atol=0)
    assert np.unique(GG_qp, axis=0).shape[0] == GG_qp.shape[0]      # no duplicate left
    for i in range(GG.shape[0]):
        # each full row is a QP row with the same coefficients and no larger right-hand side
        j = np.flatnonzero(np.all(GG_qp == GG[i], axis=1))
        assert j.size == 1 and b_qp[j[0]] <= b_full[i]
    for j in range(GG_qp.shape[0]):
        # each QP row is the tightest of its full rows
        rows = np.flatnonzero(np.all(GG == GG_qp[j], axis=1))
        assert b_qp[j] == b_full[rows].min()


def test_barrier_cell_is_avoided():
    cells = pwa_cells()
    barrier = "cell2"

    def locate(z):
        return next((m for m in cells if m.contains(z, tol=1e-9)), None)

    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    mpc = TubeMPC(np.eye(2), np.eye(1), horizon=15, x_low=[-2, -1.5], x_high=[2, 1.5],
                  u_low=[-1], u_high=[1], w_bound=[1e-4, 1e-4], gain=K)
    s = mpc.solve_sequence([-0.5, 0.5], locate, allowed=lambda m: m.key != barrier, x_ref=[1.5, 0])
    assert s.ok
    assert all(m.key != barrier for m in s.modes)
    assert np.all(s.x_bar[:, 0] <= 1.0 + 1e-7)   # the nominal never enters x1 > 0 via cell2


@pytest.mark.parametrize("eps", [1e-4, 0.01])
def test_guards_keep_the_iteration_off_an_obstacle_it_would_roll_through(eps):
    """cell2 (0 <= x1 <= 1) is an obstacle, cell3 beyond it free, the goal beyond it and the
    state running at it: with the guard x1 <= 0 of cells 0-1 (x1 >= 1 of cell3) and the last
    allowed mode held past the barrier, the iteration brakes in front of the obstacle, its
    nominal and tube left of the face at every step."""
    cells = pwa_cells()

    def locate(z):
        return next((m for m in cells if m.contains(z, tol=1e-9)), None)

    def guards(md):
        if md.key in ("cell0", "cell1"):
            return np.array([[1.0, 0.0, 0.0]]), np.array([0.0])
        if md.key == "cell3":
            return np.array([[-1.0, 0.0, 0.0]]), np.array([-1.0])
        return np.zeros((0, 3)), np.zeros(0)

    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K

    def solve(g):
        mpc = TubeMPC(np.eye(2), 0.01 * np.eye(1), horizon=20, x_low=[-2, -1.5], x_high=[2, 1.5],
                      u_low=[-1], u_high=[1], w_bound=[eps, eps], gain=K, guards=g)
        return mpc.solve_sequence([-1.2, 0.9], locate, allowed=lambda m: m.key != "cell2",
                                  x_ref=[1.5, 0])

    guarded = solve(guards)
    assert guarded.status == "optimal" and guarded.horizon == 20
    assert all(m.key in ("cell0", "cell1") for m in guarded.modes)
    # the guard is tightened like a safety row: x_bar_1 + tube stays left of the face
    assert np.all(guarded.x_bar[:, 0] + guarded.tube_halfwidth[:, 0] <= 1e-7)


def test_rollout_holds_the_last_allowed_mode_past_a_barrier_only_with_guards():
    cells = pwa_cells()

    def locate(z):
        return next((m for m in cells if m.contains(z, tol=1e-9)), None)

    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    U = np.zeros((25, 1))
    keys = {}
    for g in (None, lambda md: (np.zeros((0, 3)), np.zeros(0))):
        mpc = TubeMPC(np.eye(2), np.eye(1), horizon=25, x_low=[-2, -1.5], x_high=[2, 1.5],
                      u_low=[-1], u_high=[1], w_bound=[1e-4, 1e-4], gain=K, guards=g)
        modes, _ = mpc.rollout_modes([-0.5, 1.0], U, locate, allowed=lambda m: m.key != "cell2")
        keys[g is None] = [m.key for m in modes]
    plain, held = keys[True], keys[False]
    assert "cell3" in plain and "cell2" not in plain          # replaced step by step, then cell3
    j = next(i for i, (p, h) in enumerate(zip(plain, held)) if p != h)   # the first barrier step
    assert plain[:j] == held[:j] and set(held[j - 1:]) == {"cell1"}      # held past the barrier


def test_guards_are_tightened_in_the_cell_constrained_qp_where_they_are_no_facet():
    """The obstacle x1 >= 1 lies beyond an untightened facet x1 <= 1 - eps/2 of the cell (a
    neuron facet between cell and obstacle): as a cell row the face is redundant, so the nominal
    could stop eps/2 short of the obstacle with a tube of eps; as a guard it is kept a tube-width
    off in the final, cell-constrained QP too."""
    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    eps = 0.04
    cell = Mode(A, B, np.zeros(2), *box([-2, -1.5, -1], [1 - eps / 2, 1.5, 1]), "cell")

    def solve(guards):
        mpc = TubeMPC(np.eye(2), 0.01 * np.eye(1), horizon=15, x_low=[-2, -1.5], x_high=[2, 1.5],
                      u_low=[-1], u_high=[1], w_bound=[eps, eps], gain=K, tube="one_step",
                      tighten_rows=lambda md: np.zeros(6, bool), guards=guards)
        return mpc.solve([0.6, 0.5], [cell] * 15, x_ref=[1.5, 0])

    plain = solve(None)
    guarded = solve(lambda md: (np.array([[1.0, 0.0, 0.0]]), np.array([1.0])))
    assert plain.status == guarded.status == "optimal"
    # steps 1..N-1 (x_N is in no cell: only the domain and a terminal set bind it)
    assert plain.x_bar[1:-1, 0].max() > 1 - eps + 1e-3      # the untightened facet binds: too close
    assert np.all(guarded.x_bar[1:-1, 0] + guarded.tube_halfwidth[1:-1, 0] <= 1 + 1e-7)


def test_one_step_tube_tightens_by_w_at_every_step():
    """tube="one_step": E_i = W for i >= 1 (the error of one step from a nominal re-solved at the
    measured state): the cross-section is eps at every step, where the stage-wise one grows."""
    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    eps = np.array([0.01, 0.02])
    sols = {}
    for tube in ("one_step", "stagewise"):
        mpc = TubeMPC(np.eye(2), np.eye(1), horizon=12, x_low=[-2, -1.5], x_high=[2, 1.5],
                      u_low=[-1], u_high=[1], w_bound=eps, gain=K, tube=tube)
        sols[tube] = mpc.solve([0.5, 0.2], [Mode(A, B, np.zeros(2), *box([-2, -1.5, -1], [2, 1.5, 1]),
                                                 "all")] * 12, x_ref=[1.9, 0])
    one, stage = sols["one_step"], sols["stagewise"]
    assert one.ok and stage.ok
    np.testing.assert_allclose(one.tube_halfwidth[1:], np.tile(eps, (12, 1)))
    assert np.all(stage.tube_halfwidth[-1] > eps + 1e-6)
    assert np.all(one.x_bar[1:, 0] <= 2 - eps[0] + 1e-9)          # the domain wall tightened by eps


def test_joint_polytope_adapter():
    class Poly:
        A = np.eye(3); b = np.ones(3)

    class WithPoly:
        polytope = Poly()

    H, h = joint_polytope(WithPoly())
    assert np.array_equal(H, np.eye(3)) and np.array_equal(h, np.ones(3))
    with pytest.raises(ValueError):
        joint_polytope(object())


@pytest.mark.parametrize("bad", [dict(Q=-np.eye(2)), dict(R=np.zeros((1, 1))), dict(horizon=0),
                                 dict(w_bound=[-1.0, 0.0]), dict(gain=np.ones((2, 2))),
                                 dict(Q=np.full((2, 2), np.nan)), dict(tube="bogus"),
                                 dict(u_low=[2.0])])
def test_bad_input_raises(bad):
    kw = dict(Q=np.eye(2), R=np.eye(1), horizon=5, x_low=[-1, -1], x_high=[1, 1], u_low=[-1],
              u_high=[1], w_bound=[0.01, 0.01], gain=np.zeros((1, 2)))
    kw.update(bad)
    with pytest.raises(ValueError):
        TubeMPC(**kw)


def test_infeasible_rollout_is_repaired_by_holding_the_feasible_prefixs_cell():
    """The rollout enters cell b (x1 >= 0, x2 <= 0) at a speed the tightened QP cannot meet: b
    admits no forward speed, and one step of the input cannot brake from a speed that crosses the
    tube's band around x1 = 0.  The full sequence is infeasible; its longest feasible prefix, held
    in cell a, gives a full-horizon plan (status optimal, every step in its cell), not the
    shortened horizon of before."""
    A, B, c = double_integrator()
    a = Mode(A, B, c, *box([-2, -1.5, -1], [0, 1.5, 1]), "a")
    b = Mode(A, B, c, *box([0, -1.5, -1], [2, 0.0, 1]), "b")

    def locate(z):
        return a if z[0] <= 0 else b

    mpc = make_mpc(A, B, N=20, eps=0.01)
    x0 = np.array([-0.3, 0.6])
    U = np.zeros((20, 1))
    modes, _ = mpc.rollout_modes(x0, U, locate)
    assert [m.key for m in modes].count("b") > 0          # the iteration's start crosses
    full = mpc.solve(x0, modes, terminal_from_mode(modes[-1]), x_ref=[0.5, 0])
    assert full.status == "infeasible"
    s = mpc.solve_sequence(x0, locate, x_ref=[0.5, 0.0], u_init=U)
    assert s.status == "optimal" and s.horizon == 20
    assert s.info.get("held_tail", 0) > 0
    for i in range(s.horizon):
        z = np.concatenate([s.x_bar[i], s.u_bar[i]])
        assert s.modes[i].contains(z, tol=1e-7) and locate(z) is s.modes[i]


def _go_rest():
    """(locate, mpc) on x+ = x + 0.1 u, x in [0, 1]: cell "go" has u >= 0.5, cell "rest" u <= 0.5;
    a 20-step tube-MPC with a fixed gain."""
    A, B, c = np.eye(1), 0.1 * np.eye(1), np.zeros(1)
    go = Mode(A, B, c, *box([0, 0.5], [1, 1]), "go")
    rest = Mode(A, B, c, *box([0, -1], [1, 0.5]), "rest")

    def locate(z):
        return go if z[1] >= 0.5 else rest

    mpc = TubeMPC(np.eye(1), 0.01 * np.eye(1), horizon=20, x_low=[0.0], x_high=[1.0],
                  u_low=[-1.0], u_high=[1.0], w_bound=[0.01], gain=np.array([[5.0]]))
    return locate, mpc


def test_where_the_held_cell_keeps_moving_the_prefix_comes_to_rest_in_the_cells_of_u_ref():
    """A cell is one of (x, u): on x+ = x + 0.1 u, cell "go" has u >= 0.5, cell "rest" u <= 0.5.
    Rolled out with u = 1 the sequence is all "go" and leaves the domain x <= 1; its longest
    feasible prefix, held in "go" for the rest, leaves it too (the held cell keeps the car
    moving).  With ``reference_tail``, the prefix followed by the cells of u_ref = 0 held from its
    end (rest) is a full-horizon plan solved as posed, every step in its cell; without it, the
    shortened prefix."""
    locate, mpc = _go_rest()
    x0, U = np.array([0.5]), np.ones((20, 1))
    assert [m.key for m in mpc.rollout_modes(x0, U, locate)[0]] == ["go"] * 20
    args = dict(x_ref=[1.0], u_ref=[0.0], u_init=U, max_iter=0)
    assert mpc.solve_sequence(x0, locate, **args).status == "short_horizon"   # without the tail
    s = mpc.solve_sequence(x0, locate, reference_tail=True, **args)
    assert s.status == "optimal" and s.horizon == 20
    lo = 20 - s.info["reference_tail"]
    assert 0 < lo < 20 and "held_tail" not in s.info
    assert [m.key for m in s.modes] == ["go"] * lo + ["rest"] * (20 - lo)
    for i in range(s.horizon):
        z = np.concatenate([s.x_bar[i], s.u_bar[i]])
        assert s.modes[i].contains(z, tol=1e-7)
    assert np.all(s.x_bar[:, 0] <= 1.0 + 1e-9)


def test_where_the_iterated_modes_give_only_a_shortened_plan_the_initial_modes_full_plan_wins():
    """Rolled out from u = 0 the modes are all "rest"; one iteration moves them to "go" first.
    Where the iterated modes admit no full-horizon plan (the solver is made to say so for every
    full-horizon QP with a "go" step) and their repair leaves a shortened one, the initial modes'
    full-horizon plan, solved as posed, is the solution (``info["initial_modes"]``); it is not
    tried where the repair gives a full-horizon plan."""
    from agents.abstraction.control.status import Status
    from agents.abstraction.control.tube_mpc import MPCSolution
    locate, mpc = _go_rest()
    solve = mpc.solve

    def no_full_go_plan(x0, modes, *args, cell_constraints=True, **kw):
        if cell_constraints and len(modes) == 20 and any(m.key == "go" for m in modes):
            return MPCSolution(Status.INFEASIBLE, None, None, list(modes), 20)
        return solve(x0, modes, *args, cell_constraints=cell_constraints, **kw)

    x0 = np.array([0.5])
    args = dict(x_ref=[1.0], u_ref=[0.0], u_init=np.zeros((20, 1)), max_iter=1, shortcut=False)
    assert {m.key for m in mpc.rollout_modes(x0, np.zeros((20, 1)), locate)[0]} == {"rest"}
    mpc.solve = no_full_go_plan
    s = mpc.solve_sequence(x0, locate, **args)
    assert s.status == "optimal" and s.horizon == 20 and s.info.get("initial_modes")
    assert [m.key for m in s.modes] == ["rest"] * 20
    for i in range(s.horizon):
        assert s.modes[i].contains(np.concatenate([s.x_bar[i], s.u_bar[i]]), tol=1e-7)
    mpc.solve = solve                        # the iterated modes' plan exists: it is taken
    s = mpc.solve_sequence(x0, locate, **args)
    assert s.status == "optimal" and "initial_modes" not in s.info
    assert "go" in {m.key for m in s.modes}


def test_iteration_runs_over_the_steps_before_the_tube_empties_the_input_box():
    """With a gain whose closed loop diverges, the stage-wise tube empties the tightened input box
    before step N, so no QP over N steps exists: the mode-sequence iteration then runs over the
    steps before that, and its plan moves on through the cells toward the goal instead of keeping
    the initial modes (those of u_ref held: the start cell)."""
    cells = pwa_cells()

    def locate(z):
        return next((m for m in cells if m.contains(z, tol=1e-9)), None)

    mpc = TubeMPC(np.diag([10.0, 1.0]), 0.1 * np.eye(1), P=np.diag([50.0, 5.0]), horizon=25,
                  x_low=[-2, -1.5], x_high=[2, 1.5], u_low=[-1], u_high=[1], w_bound=[1e-3, 1e-3],
                  gain=np.array([[-2.0, -2.0]]))
    x, goal = np.array([-1.7, 0.0]), np.array([1.5, 0.0])
    prob = mpc._problem([cells[0]] * 25, None, False, False)
    assert (prob.lb0 > prob.ub0).any()                  # no 25-step QP: the input box empties
    sol = mpc.solve_sequence(x, locate, x_ref=goal, shortcut=False)
    assert sol.ok and sol.mode_iterations > 1          # (the iteration stopped at its first QP)
    assert sol.u_bar[0, 0] > 0.5                        # it drives toward the goal
    assert sol.modes[-1].key != "cell0"                 # and plans into the next cell


def test_the_qp_cache_keeps_the_recently_used_within_its_memory():
    """The condensed QPs kept for re-use: least recently used out, within cache_mb."""
    cells = pwa_cells()
    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    kw = dict(horizon=6, x_low=[-2, -1.5], x_high=[2, 1.5], u_low=[-1], u_high=[1],
              w_bound=[1e-4, 1e-4], gain=K)
    size = TubeMPC(np.eye(2), np.eye(1), **kw)._problem([cells[0]] * 6, None, True, False).nbytes
    mpc = TubeMPC(np.eye(2), np.eye(1), cache_mb=2.5 * size / 2 ** 20, **kw)   # two fit
    a, b, c = ([cells[j]] * 6 for j in range(3))
    pa = mpc._problem(a, None, True, False)
    mpc._problem(b, None, True, False)
    assert mpc._problem(a, None, True, False) is pa          # a hit, and now the most recent
    mpc._problem(c, None, True, False)                        # b is the least recently used
    kept = {key[0][0] for key in mpc._cache}
    assert kept == {"cell0", "cell2"}
    assert mpc._cache_bytes == sum(p.nbytes for p in mpc._cache.values()) <= 2.5 * size
    with pytest.raises(ValueError, match="cache_mb"):
        TubeMPC(np.eye(2), np.eye(1), cache_mb=0, **kw)


def test_the_damped_iteration_settles_where_the_undamped_one_alternates():
    """On random starts, goals and initial inputs of the 4-cell PWA fixture, where the undamped
    iteration (each QP's inputs rolled out as they are) alternates between two sequences, the
    iteration of solve_sequence damped by 1/2 settles within the same number of QPs."""
    locate, mpc = _pwa_setup(horizon=25)
    rng = np.random.default_rng(0)
    alternating = 0
    for _ in range(200):
        x = rng.uniform([-1.9, -1.2], [1.9, 1.2])
        goal = rng.uniform([-1.9, -0.5], [1.9, 0.5])
        u0 = rng.uniform(-1, 1, (25, 1))
        modes, _ = mpc.rollout_modes(x, u0, locate)
        before, cycles = None, False
        for _ in range(8):                              # undamped
            s = mpc.solve(x, modes, None, goal, None, cell_constraints=False)
            if not s.ok:
                break
            new, _ = mpc.rollout_modes(x, s.u_bar, locate)
            keys = [m.key for m in new]
            if keys == [m.key for m in modes]:
                break
            if keys == before:
                cycles = True
                break
            before, modes = [m.key for m in modes], new
        if cycles:
            alternating += 1
            sol = mpc.solve_sequence(x, locate, x_ref=goal, u_init=u0, shortcut=False, max_iter=8,
                                     damping=0.5)
            assert sol.ok and sol.mode_iterations < 8
            undamped = mpc.solve_sequence(x, locate, x_ref=goal, u_init=u0, shortcut=False,
                                          max_iter=8)
            assert undamped.mode_iterations == 8        # it does not settle
            # the cycle skipped (shortcuts on) ends where the full iteration does, either parity
            for k in (7, 8):
                full = mpc.solve_sequence(x, locate, x_ref=goal, u_init=u0, shortcut=False,
                                          max_iter=k)
                fast = mpc.solve_sequence(x, locate, x_ref=goal, u_init=u0, max_iter=k)
                assert [m.key for m in fast.modes] == [m.key for m in full.modes]
                assert fast.status == full.status and np.array_equal(fast.u_bar, full.u_bar)
                assert fast.qp_solves < full.qp_solves
    with pytest.raises(ValueError, match="damping"):
        mpc.solve_sequence(x, locate, x_ref=goal, damping=0.0)
    from agents.abstraction.control.controller import HybridController
    with pytest.raises(ValueError, match="iteration_damping"):
        HybridController(mpc, iteration_damping=1.5)
    ctrl = HybridController(mpc, iteration_damping=0.5)     # what the controller passes on
    ctrl.set_transition(locate=locate, x_ref=goal)
    seen = []
    solve = mpc.solve_sequence
    mpc.solve_sequence = lambda *a, **k: seen.append(k["damping"]) or solve(*a, **k)
    ctrl.step(np.array([-1.5, 0.0]))
    assert seen == [0.5]
    assert alternating >= 3


def test_one_step_tube_tightens_every_later_step_by_w_alone():
    """The one-step tube: E_0 = {0} and E_i = W for i >= 1, so a row of step i >= 1 with
    tightening direction c is tightened by |c|' eps, an input bound by |K row|' eps, and the
    tube's half-widths are eps; checked over a long horizon (the condensed build keeps only
    W's generator columns for this tube)."""
    A, B, c = double_integrator()
    H, h = box([-2, -1.5, -1], [2, 1.5, 1])
    md = Mode(A, B, c, H, h, "a")
    eps = np.array([0.01, 0.03])
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    mpc = TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=40, x_low=[-2, -1.5], x_high=[2, 1.5],
                  u_low=[-1.0], u_high=[1.0], w_bound=eps, gain=K, tube="one_step")
    prob = mpc._problem([md] * 40, None, True, False)
    later = prob.rstep > 0
    C = prob.Hx_rows - prob.Hu_rows @ K
    assert np.allclose(prob.t0[later], np.abs(C[later]) @ eps, rtol=0, atol=1e-12)
    assert np.all(prob.t0[~later] == 0.0)
    ti = np.r_[0.0, np.full(39, (np.abs(K) @ eps).item())]
    assert np.allclose(prob.lb0, -1.0 + ti) and np.allclose(prob.ub0, 1.0 - ti)
    assert np.allclose(prob.box0[1:], eps) and np.all(prob.box0[0] == 0.0)


def test_the_one_step_tube_asks_a_cells_gain_only_where_it_enters_the_qp():
    """With the one-step tube (E_0 = {0}) and an untightened input box, a step's gain enters the QP
    only through a tightened row with an input part: with the state rows alone tightened, no gain
    is asked, neither by the QP nor by a controller step from the measured state (u = u_bar_0);
    tightening the rows with an input part, or the input box, asks it, and the tightenings are
    those of the constant gain. An E_0 other than {0} is refused."""
    from agents.abstraction.control.controller import HybridController
    A, B, _ = double_integrator()
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    H, h = box([-2, -1.5, -1], [2, 1.5, 1])
    H, h = np.vstack([H, [[1.0, 0.0, 1.0]]]), np.r_[h, 2.5]        # a row coupling x and u
    md = Mode(A, B, np.zeros(2), H, h, "a")
    state_rows = ~np.any(H[:, 2:] != 0, axis=1)
    asked = []

    def gain(mode):
        asked.append(mode.key)
        return K

    def mpc_with(g, mask, tighten_inputs):
        return TubeMPC(np.eye(2), np.eye(1), horizon=6, x_low=[-2, -1.5], x_high=[2, 1.5],
                       u_low=[-1], u_high=[1], w_bound=[0.01, 0.02], gain=g, tube="one_step",
                       tighten_rows=lambda mode: mask, tighten_inputs=tighten_inputs)

    x0, x_ref = np.array([0.5, 0.2]), np.array([1.5, 0.0])
    every_row = np.ones(len(h), bool)
    for mask, tighten_inputs, asks in ((state_rows, False, False), (every_row, False, True),
                                       (state_rows, True, True)):
        asked.clear()
        lazy, ref = mpc_with(gain, mask, tighten_inputs), mpc_with(K, mask, tighten_inputs)
        p, q = lazy._problem([md] * 6, None, True, False), ref._problem([md] * 6, None, True, False)
        assert bool(asked) == asks
        for name in ("t0", "lb0", "ub0"):
            np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
        if asks:
            assert np.any(q.t0 != np.abs(q.Hx_rows) @ lazy.eps) or np.any(q.lb0 != -1.0)
        np.testing.assert_array_equal(lazy.solve(x0, [md] * 6, x_ref=x_ref).u_bar,
                                      ref.solve(x0, [md] * 6, x_ref=x_ref).u_bar)
    asked.clear()
    lazy = mpc_with(gain, state_rows, False)
    ctrl = HybridController(lazy, reinit="always")
    ctrl.set_transition(modes=[md] * 6, x_ref=x_ref)
    u, info = ctrl.step(x0)
    assert asked == [] and np.array_equal(u, info.u_bar)
    with pytest.raises(ValueError, match="one-step tube starts from E_0"):
        lazy.solve(x0, [md] * 6, error_set=0.01 * np.eye(2))
    with pytest.raises(ValueError, match="one-step tube starts from E_0"):
        HybridController(lazy, reinit="tube_exit")


def test_the_condensed_arrays_give_the_prediction_the_cost_and_the_tightenings_of_each_step():
    """``condensed.condense`` (compiled, ``condensed_kernels``) against each quantity computed
    directly for random cells, x0, v and references: x_bar_i = S_i x0 + T_i v + d_i is the rollout
    of the cells' maps (eq. 25); 0.5 v'Hv + f'v + the part free of v is J (33); each row's
    tightening for E_0 = {0} is the support of E_i (stage-wise tube) along its direction, each
    input bound is U shrunk by |K E_i|, and |Mall G0| adds E_0's share."""
    rng = np.random.default_rng(7)
    modes = pwa_cells()
    N = 9
    seq = [modes[k] for k in rng.integers(0, len(modes), N)]
    K = robust_gain(modes[0].A, modes[0].B, 10 * np.eye(2), np.eye(1), 1.0).K
    eps = np.array([0.01, 0.02])
    Q, R, P = np.diag([1.0, 0.3]), np.array([[0.2]]), np.diag([2.0, 0.5])
    mpc = TubeMPC(Q, R, P=P, horizon=N, x_low=[-2, -1.5], x_high=[2, 1.5], u_low=[-1.0],
                  u_high=[1.0], w_bound=eps, gain=K)
    prob = mpc._problem(seq, None, True, False)
    n, m = 2, 1

    def rollout(x0, v):         # the cells' maps (eq. 25) under the inputs of v
        xs = [x0]
        for i, md in enumerate(seq):
            xs.append(md.A @ xs[-1] + md.B @ v[i * m:(i + 1) * m] + md.c)
        return np.array(xs)

    x0, v = rng.normal(size=n), rng.normal(size=prob.nv)
    x_ref, u_ref = rng.normal(size=n), rng.normal(size=m)
    xs = rollout(x0, v)
    pred = (prob.S2 @ x0 + prob.T2 @ v + prob.d2).reshape(N + 1, n)
    assert np.allclose(pred, xs, rtol=1e-12, atol=1e-12)
    J = sum((xs[i] - x_ref) @ (P if i == N else Q) @ (xs[i] - x_ref) for i in range(1, N + 1))
    J += sum((v[i * m:(i + 1) * m] - u_ref) @ R @ (v[i * m:(i + 1) * m] - u_ref) for i in range(N))
    f = prob.Fxr @ np.r_[x0, x_ref] + prob.Fu @ u_ref + prob.fc
    z = np.r_[x0, x_ref, u_ref]
    assert np.isclose(0.5 * v @ prob.qp.H @ v + f @ v + z @ prob.Cz @ z + prob.cz @ z + prob.dd, J,
                      rtol=1e-10)
    E, Es = np.zeros((n, 0)), []
    for md in seq:
        Es.append(E)
        E = np.hstack([(md.A - md.B @ K) @ E, np.diag(eps)])
    Es.append(E)
    C = prob.Hx_rows - prob.Hu_rows @ K
    support = np.array([np.abs(C[r] @ Es[prob.rstep[r]]).sum() for r in range(prob.nrows)])
    assert np.allclose(prob.t0, support, rtol=1e-12, atol=1e-14)
    ti = np.array([np.abs(K @ Es[i]).sum() for i in range(N)])
    assert np.allclose(prob.lb0, -1.0 + ti) and np.allclose(prob.ub0, 1.0 - ti)
    # each row h_x x_i + h_u u_i <= h condensed: G v + Gx x0 - g - (h_x x_i + h_u u_i) = -h,
    # the same for any (x0, v)
    def gap(x0, v, xs):
        us = np.vstack([v[:N * m].reshape(N, m), np.zeros((1, m))])
        own = (prob.Hx_rows * xs[prob.rstep]).sum(1) + (prob.Hu_rows * us[prob.rstep]).sum(1)
        return prob.G @ v + prob.Gx @ x0 - prob.g - own
    x1, v1 = rng.normal(size=n), rng.normal(size=prob.nv)
    assert np.allclose(gap(x0, v, xs), gap(x1, v1, rollout(x1, v1)), rtol=0, atol=1e-10)
    # E_0 != {0}: E_i gains Phi_i G0, so a row's tightening gains |c Phi_i G0|_1
    G0 = 0.1 * rng.normal(size=(n, 3))
    extra = np.abs(prob.Mall @ G0).sum(1)[:prob.nrows]
    Phi = np.eye(n)
    want = np.zeros(prob.nrows)
    for i in range(N + 1):
        rows = prob.rstep == i
        want[rows] = np.abs(C[rows] @ Phi @ G0).sum(1)
        if i < N:
            Phi = (seq[i].A - seq[i].B @ K) @ Phi
    assert np.allclose(extra, want, rtol=1e-12, atol=1e-14)


def test_a_solve_depends_on_its_qp_alone_not_on_what_was_built_or_solved_before():
    """Reproducibility under caching: (1) a DAQP workspace's solve equals a fresh workspace's
    first solve bit for bit, whatever it solved before; (2) a sequence's condensed QP built after
    a longer sequence it prefixes (its recursion sliced from the cache) equals the one built
    from an empty cache bit for bit (a matrix product's rounding depends on its width)."""
    rng = np.random.default_rng(3)
    L = rng.standard_normal((8, 8))
    H, A = L @ L.T + 8 * np.eye(8), rng.standard_normal((30, 8))
    f1, f2, b = rng.standard_normal(8), rng.standard_normal(8), rng.uniform(0.5, 2.0, 30)
    lb, ub = -3 * np.ones(8), 3 * np.ones(8)
    first = DenseQP(H, A).solve(f1, b, lb, ub)
    used = DenseQP(H, A)
    used.solve(f2, 0.9 * b, lb, ub)
    assert first.status == "optimal" and np.array_equal(used.solve(f1, b, lb, ub).x, first.x)

    modes = pwa_cells()
    seq = [modes[k] for k in rng.integers(0, len(modes), 12)]
    K = robust_gain(modes[0].A, modes[0].B, 10 * np.eye(2), np.eye(1), 1.0).K

    def mpc():
        return TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=12, x_low=[-2, -1.5], x_high=[2, 1.5],
                       u_low=[-1.0], u_high=[1.0], w_bound=[0.01, 0.02], gain=K)

    fresh = mpc()._problem(seq[:5], None, True, False)
    cached = mpc()
    cached._problem(seq, None, True, False)
    again = cached._problem(seq[:5], None, True, False)
    for name in ("S2", "T2", "d2", "G", "Gx", "g_t0", "Mall", "lb0", "ub0", "box0"):
        assert np.array_equal(getattr(again, name), getattr(fresh, name)), name
    assert np.array_equal(again.qp.H, fresh.qp.H)
