"""The long-horizon nominal trajectory (sequential QP with line search) and its tracker, on a
torque-limited piecewise-affine pendulum that must swing back before it can go up."""
import numpy as np
import pytest

from agents.abstraction.control.minimax import robust_gain
from agents.abstraction.control.trajectory import (TrajectoryTracker, optimise_multistart, optimise_trajectory,
                                           repair_first_inputs, rollout_cost, sampled_starts)
from agents.abstraction.control.tube_mpc import TubeMPC
from tests._control_fixtures import Mode, box

DT, GRAVITY, TORQUE = 0.05, 10.0, 4.0     # |u| <= 0.9: 36 % of the gravity torque
GOAL = np.array([np.pi, 0.0])


def pendulum_cells(width=np.pi / 6):
    """theta from hanging (upright = pi), theta_ddot = -g sin(theta) - 0.2 theta_dot + 4 u with sin
    interpolated linearly on each theta cell (a continuous PWA model, Euler step DT)."""
    edges = np.arange(-np.pi, 1.5 * np.pi + 1e-9, width)
    cells = []
    for j, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        slope = (np.sin(hi) - np.sin(lo)) / (hi - lo)
        A = np.array([[1.0, DT], [-DT * GRAVITY * slope, 1.0 - 0.2 * DT]])
        c = np.array([0.0, -DT * GRAVITY * (np.sin(lo) - slope * lo)])
        H, h = box([lo, -10, -1], [hi, 10, 1])
        cells.append(Mode(A, np.array([[0.0], [DT * TORQUE]]), c, H, h, f"c{j}"))
    return cells


CELLS = pendulum_cells()


def locate(z):
    for md in CELLS:
        if md.contains(z, tol=1e-12):
            return md
    return None


def make_mpc(horizon=80, tighten_all=False, tube="stagewise"):
    Q = np.diag([1 / 7.85 ** 2, 0.01 / 400])

    def gain(md):
        return robust_gain(md.A, md.B, np.diag([10.0, 0.1]), 0.01 * np.eye(1), 0.99).K

    def tighten(md):        # the theta_dot walls (domain rows) only, as tighten="safety" does
        return np.abs(md.H[:, 1]) > 0

    return TubeMPC(Q, 2.5e-3 * np.eye(1), horizon=horizon, x_low=[-np.pi, -10],
                   x_high=[1.5 * np.pi, 10], u_low=[-0.9], u_high=[0.9], w_bound=[1e-4, 1e-4],
                   gain=gain, P=1e4 * Q, tighten_rows=None if tighten_all else tighten,
                   tighten_inputs=False, tube=tube)


def step(x, u):
    md = locate(np.concatenate([x, u]))
    return md.A @ x + md.B @ u + md.c


@pytest.fixture(scope="module")
def swing():
    mpc = make_mpc()
    return mpc, optimise_trajectory(mpc, np.zeros(2), locate, x_ref=GOAL, u_ref=[0.0])


def test_the_trajectory_swings_up_through_its_own_cells(swing):
    mpc, s = swing
    assert s.status == "optimal" and s.horizon == 80
    assert abs(s.x_bar[-1, 0] - np.pi) < 0.1 and abs(s.x_bar[-1, 1]) < 1.0
    assert s.x_bar[:, 0].min() < -0.3            # it swung back first: not a direct lift
    assert np.all(np.abs(s.u_bar) <= 0.9 + 1e-9)
    for i, md in enumerate(s.modes):              # each step in its cell, with that cell's map
        z = np.concatenate([s.x_bar[i], s.u_bar[i]])
        assert md.contains(z, tol=1e-7)
        np.testing.assert_allclose(s.x_bar[i + 1], md.A @ s.x_bar[i] + md.B @ s.u_bar[i] + md.c,
                                   atol=1e-9)
    # its inputs rolled out through the model give back the same modes and the reported cost
    J, modes, states, violation = rollout_cost(mpc, np.zeros(2), s.u_bar, locate, None, GOAL, np.zeros(1))
    assert [m.key for m in modes] == [m.key for m in s.modes]
    np.testing.assert_allclose(states, s.x_bar, atol=1e-9)
    assert J == pytest.approx(s.cost, rel=1e-6)


def test_every_accepted_step_lowers_the_rollout_cost(swing):
    mpc, s = swing
    J0, _, _, _ = rollout_cost(mpc, np.zeros(2), np.zeros((80, 1)), locate, None, GOAL, np.zeros(1))
    costs = s.info["rollout_costs"]
    assert costs[0] == pytest.approx(J0) and len(costs) == s.info["iterations"] + 1 >= 2
    assert np.all(np.diff(costs) < 0)
    assert all(0 < a <= 1 for a in s.info["line_search"])


def test_warm_start_from_the_solution_keeps_it(swing):
    mpc, s = swing
    again = optimise_trajectory(mpc, np.zeros(2), locate, x_ref=GOAL, u_ref=[0.0], u_init=s.u_bar)
    assert again.status == "optimal" and again.cost <= s.cost * (1 + 1e-9)


def test_infeasible_tightening_keeps_the_rollout_as_uncertified():
    """Every cell face tightened by the tube: the nominal's pairs near a face have no room, the
    final QP fails, and the accepted inputs with their own rollout are returned."""
    mpc = make_mpc(tighten_all=True)
    s = optimise_trajectory(mpc, np.zeros(2), locate, x_ref=GOAL, u_ref=[0.0])
    assert s.status == "uncertified" and s.ok
    J, modes, states, violation = rollout_cost(mpc, np.zeros(2), s.u_bar, locate, None, GOAL, np.zeros(1))
    np.testing.assert_allclose(states, s.x_bar, atol=1e-12)
    assert [m.key for m in modes] == [m.key for m in s.modes] and J == s.cost and violation == 0
    assert s.tube_halfwidth.shape == s.x_bar.shape


def test_a_trajectory_never_enters_a_barrier_cell():
    """The cells above 2.5 rad are barriers, the goal (upright) inside them. From hanging the
    optimised swing stops short of them, every step in an allowed cell; from a start whose
    inputs already run into them (3 rad/s, pushing on) the sequential QP, whose QPs carry no
    barrier rows, cannot get out, and the result says "infeasible" instead of returning it."""
    mpc = make_mpc()
    barrier = {md.key for md in CELLS if md.h[0] > 2.5 + 1e-9}     # theta upper edge > 2.5 rad

    def allowed(md):
        return md.key not in barrier

    s = optimise_trajectory(mpc, np.zeros(2), locate, allowed, x_ref=GOAL, u_ref=[0.0])
    assert s.ok and s.x_bar[:, 0].max() > 1.5                     # it still swings
    for i in range(s.horizon):
        md = locate(np.concatenate([s.x_bar[i], s.u_bar[i]]))
        assert md is not None and allowed(md) and allowed(s.modes[i])
    x0, U0 = np.array([2.0, 3.0]), np.full((80, 1), 0.9)
    assert rollout_cost(mpc, x0, U0, locate, allowed, GOAL, np.zeros(1))[3] > 0
    stuck = optimise_trajectory(mpc, x0, locate, allowed, x_ref=GOAL, u_ref=[0.0], u_init=U0)
    assert stuck.status == "infeasible" and not stuck.ok


def _track(tracker, x0, solution=None, kick_at=None, kick=None, steps=80, seed=0):
    rng = np.random.default_rng(seed)
    x, in_tube = np.asarray(x0, float), []
    tracker.start(x, solution=solution)
    for t in range(steps):
        if t == kick_at:
            x = x + kick
        out = tracker.step(x)
        assert out is not None
        u, info = out
        in_tube.append(tracker.last_in_tube)
        x = step(x, u) + rng.uniform(-1e-4, 1e-4, 2)     # |w| <= eps: the tube's W
    return x, in_tube, tracker.step(x)


def test_tracker_stays_in_the_tube_and_hands_over_at_the_end(swing):
    mpc, s = swing
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0])
    x, in_tube, after = _track(tracker, np.zeros(2), solution=s)
    assert all(in_tube) and tracker.reoptimisations == 0
    assert after is None                          # used up: the caller's controller takes over
    assert abs(x[0] - np.pi) < 0.1 and abs(x[1]) < 1.0


def test_tracker_reoptimises_after_a_kick_out_of_the_tube():
    mpc = make_mpc()
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0])
    x, in_tube, _ = _track(tracker, np.zeros(2), kick_at=20, kick=np.array([0.0, 0.5]))
    assert in_tube[20] is False and tracker.reoptimisations >= 1
    assert all(in_tube[21:])
    assert abs(x[0] - np.pi) < 0.1 and abs(x[1]) < 1.0


def test_sampled_starts_are_the_best_piecewise_constant_rollouts_and_reproducible():
    mpc = make_mpc(horizon=40)
    kw = dict(samples=60, pieces=3, keep=5)
    starts = sampled_starts(mpc, np.zeros(2), locate, None, GOAL, [0.0], rng=np.random.default_rng(3), **kw)
    again = sampled_starts(mpc, np.zeros(2), locate, None, GOAL, [0.0], rng=np.random.default_rng(3), **kw)
    assert len(starts) == 5 and all(np.array_equal(a, b) for a, b in zip(starts, again))
    costs = [rollout_cost(mpc, np.zeros(2), U, locate, None, GOAL, np.zeros(1))[0] for U in starts]
    assert costs == sorted(costs)
    for U in starts:
        assert U.shape == (40, 1) and len(np.unique(U)) <= 3
        assert np.all(U >= -0.9 - 1e-12) and np.all(U <= 0.9 + 1e-12)
    # the 60 sampled costs: the kept five are the five lowest
    rng = np.random.default_rng(3)
    everything = sampled_starts(mpc, np.zeros(2), locate, None, GOAL, [0.0], rng=rng,
                                samples=60, pieces=3, keep=60)
    all_costs = sorted(rollout_cost(mpc, np.zeros(2), U, locate, None, GOAL, np.zeros(1))[0]
                       for U in everything)
    np.testing.assert_allclose(costs, all_costs[:5])


def test_multistart_returns_the_best_of_its_starts():
    mpc = make_mpc(horizon=40)
    single = optimise_trajectory(mpc, np.zeros(2), locate, x_ref=GOAL, u_ref=[0.0])
    multi = optimise_multistart(mpc, np.zeros(2), locate, x_ref=GOAL, u_ref=[0.0], samples=40,
                                pieces=4, keep=3, rng=np.random.default_rng(0))
    def rank(s):        # optimise_multistart's order: ok, certified, then rollout cost
        return (not s.ok, s.status != "optimal")

    assert multi.info["starts"] == 4 and multi.ok
    # u_ref held (the single run) is one of its starts (cached QPs: equal costs to rounding)
    assert rank(multi) <= rank(single)
    if rank(multi) == rank(single):
        assert multi.info["rollout_cost"] <= single.info["rollout_cost"] * (1 + 1e-9)


def test_one_step_tracker_reoptimises_every_step_until_the_last_ones():
    """With the one-step tube the nominal is re-solved from the measured state at every step (its
    tube holds one step only), until fewer than min_horizon steps are left."""
    mpc = make_mpc(tube="one_step")
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], min_horizon=20)
    x, in_tube, after = _track(tracker, np.zeros(2))
    assert tracker.reoptimisations == 80 - 20 + 1
    assert after is None and abs(x[0] - np.pi) < 0.15


def test_one_step_tracker_re_solves_its_own_cells_inside_the_tube_and_re_optimises_outside():
    """Inside the tube the routine re-solve is one QP over the warm start's cells (certified, no
    line search); after a kick out of the tube the sequential QP runs (more than one QP)."""
    mpc = make_mpc(tube="one_step")
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], min_horizon=20)
    x, rng = np.zeros(2), np.random.default_rng(1)
    tracker.start(x)
    seen = []
    for t in range(12):
        if t == 10:
            x = x + np.array([0.0, 0.3])
        u, info = tracker.step(x)
        seen.append((tracker.last_in_tube, tracker.solution.qp_solves, info.certified))
        x = step(x, u) + rng.uniform(-1e-4, 1e-4, 2)
    assert seen[1:10] == [(True, 1, True)] * 9
    assert seen[10][0] is False and seen[10][1] > 1


def test_a_warm_start_whose_first_cell_leaves_no_way_back_is_repaired_in_its_first_input():
    """x+ = x + 0.1 u, cells slabs 0.1 wide in u, the wall x <= 1 tightened by eps = 0.05: from
    x0 = 0.97 (a measured state just beyond the tightened wall) the warm start's cells (u in
    [0, 0.1]) admit no certified trajectory; its first input repaired (the QP without cell rows
    brakes) and re-solved over the cells of the rollout is certified and inside the wall."""
    slabs = []
    for k in range(-10, 10):
        H, h = box([-2.0, k / 10], [2.0, (k + 1) / 10])
        slabs.append(Mode(np.eye(1), np.array([[0.1]]), np.zeros(1), H, h, f"u{k}"))

    def in_slab(z):
        return next((md for md in slabs if md.contains(z, tol=1e-12)), None)

    mpc = TubeMPC(np.eye(1), 0.01 * np.eye(1), horizon=5, x_low=[-2.0], x_high=[1.0],
                  u_low=[-1.0], u_high=[1.0], w_bound=[0.05], gain=np.zeros((1, 1)),
                  tube="one_step")
    x0, U = np.array([0.97]), np.full((5, 1), 0.05)
    args = (mpc, x0, in_slab, None, [0.9], [0.0])
    kept = optimise_trajectory(*args, u_init=U, max_iter=0)
    assert kept.status == "uncertified" and kept.qp_solves == 2   # the final QP, then the kept one
    bare = optimise_trajectory(*args, u_init=U, max_iter=0, keep_uncertified=False)
    assert not bare.ok and bare.qp_solves == 1 and bare.status == "infeasible"
    rep = repair_first_inputs(*args, U)
    assert rep is not None and rep.status == "optimal" and rep.info["repaired_inputs"] == 1
    assert rep.u_bar[0, 0] <= -0.2 + 1e-9 and np.all(rep.u_bar[1:] >= 0.0 - 1e-9)
    assert np.all(rep.x_bar[1:, 0] <= 0.95 + 1e-9)


def _certified_steps(tracker, s, steps, rng, check=None):
    """Track s from its start for ``steps`` steps with |w| <= eps; each step's ``certified``
    (``check(k, NN(x, u), info)`` after step k - 1)."""
    tracker.start(np.zeros(2), solution=s)
    x, certified = np.zeros(2), []
    for _ in range(steps):
        u, info = tracker.step(x)
        certified.append(info.certified)
        xn = step(x, u)
        if check is not None:
            check(len(certified), xn, info)
        x = xn + rng.uniform(-1e-4, 1e-4, 2)
    return certified


def test_tracked_steps_count_as_certified_only_where_the_tube_holds_along_the_trajectory(swing):
    """A step k > 0 of an OPTIMAL trajectory is certified only with a sound tube (every neuron
    facet tightened, or the deviation bound) and while x is in its tube; a step just optimised
    from x is certified either way."""
    mpc, s = swing
    assert s.status == "optimal" and mpc.tube == "stagewise"
    rng = np.random.default_rng(0)
    for sound in (False, True):
        tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], sound_tube=sound)
        assert _certified_steps(tracker, s, 10, rng) == [True] + [sound] * 9
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], sound_tube=True)
    tracker.start(np.zeros(2), solution=s)
    tracker.step(np.zeros(2))
    tracker.min_horizon = 10 ** 6                  # no re-optimisation: the step stays on s
    u, info = tracker.step(s.x_bar[1] + 10 * mpc.eps)   # outside the tube
    assert not tracker.last_in_tube and not info.certified


def test_a_tracked_step_is_certified_where_the_model_keeps_it_in_the_next_tube_section(swing):
    """Without a sound tube, a tracked step is certified one step ahead where NN(x, u) + W lies in
    the tube's next cross-section (``predict``, the model): along the tracked trajectory with
    |w| <= eps every step is; after a kick inside the tube's current section but toward its edge,
    the prediction leaves the next one and that step is not certified."""
    mpc, s = swing
    rng = np.random.default_rng(0)
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], predict=step)

    def check(k, xn, info):         # the certificate is the check of the next section
        assert info.certified == bool(np.all(np.abs(xn - s.x_bar[k]) + mpc.eps
                                             <= s.tube_halfwidth[k] + 1e-9))

    certified = _certified_steps(tracker, s, 30, rng, check)
    assert all(certified)
    k = len(certified)
    tracker.min_horizon = 10 ** 6                  # no re-optimisation: the step stays on s
    edge = s.x_bar[k] + s.tube_halfwidth[k]        # the corner of its section: still in the tube
    u, info = tracker.step(edge)
    assert tracker.last_in_tube and not info.certified


def test_a_warm_started_start_samples_only_where_the_warm_start_is_not_certified(swing):
    """``start`` from a state near the solution's start, warm-started with its inputs, optimises
    from them alone when that is certified (no sampled start is optimised); without a warm start
    it optimises the sampled starts as well."""
    mpc, s = swing
    assert s.status == "optimal"
    sampling = dict(samples=20, pieces=3, keep=2, seed=0)
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-1.0], [1.0], sampling=sampling)
    warm = tracker.start(np.array([0.02, 0.0]), u_init=s.u_bar)
    assert warm.status == "optimal" and warm.info["starts"] == 1
    cold = tracker.start(np.array([0.02, 0.0]))
    assert cold.info["starts"] == 1 + sampling["keep"]


def test_a_warm_start_that_is_not_certified_gives_way_to_a_cold_start():
    """``reoptimise`` from another state: where the warm start's trajectory is not certified, a
    cold start (u_ref held, as the offline trajectory started, and any sampled starts) is
    optimised too, and the better of the two by (solved, certified, rollout cost) is kept; a
    certified warm start is kept without one (even with no sampled starts configured)."""
    from agents.abstraction.control.status import Status
    from agents.abstraction.control.tube_mpc import MPCSolution

    def sol(status, cost):
        return MPCSolution(Status(status), None, None, [], 5, info={"rollout_cost": cost})

    class Scripted(TrajectoryTracker):
        def __init__(self, warm, cold):
            super().__init__(make_mpc(horizon=5), locate, None, GOAL, [0.0], [-1.0], [1.0])
            self.results, self.calls = {"warm": warm, "cold": cold}, []

        def optimise(self, x0, u_init=None, horizon=None, sample=True, max_iter=None,
                     keep_uncertified=True):
            kind = "cold" if u_init is None else "qp" if max_iter == 0 else "warm"
            self.calls.append((kind, sample))
            return self.results[kind]

        def repair(self, x0, u_init, horizon=None):
            self.calls.append(("repair", False))
            return self.results.get("repair")

    U = np.zeros((5, 1))
    for warm, cold, kept, calls in [
            (sol("optimal", 9.0), sol("optimal", 1.0), "warm", [("warm", False)]),
            (sol("infeasible", np.inf), sol("uncertified", 3.0), "cold", [("warm", False), ("cold", True)]),
            (sol("uncertified", 2.0), sol("optimal", 5.0), "cold", [("warm", False), ("cold", True)]),
            (sol("uncertified", 2.0), sol("uncertified", 5.0), "warm", [("warm", False), ("cold", True)])]:
        tracker = Scripted(warm, cold)
        assert tracker.reoptimise(np.zeros(2), U) is tracker.results[kept]
        assert tracker.calls == calls
    # inside the tube the warm start's own cells are re-solved first (one QP, no line search),
    # then its first inputs repaired; the sequential QP and the cold start follow only where
    # neither is certified
    for qp, repair, kept, calls in [
            (sol("optimal", 9.0), None, "qp", [("qp", False)]),
            (sol("uncertified", 2.0), sol("optimal", 4.0), "repair", [("qp", False), ("repair", False)]),
            (sol("uncertified", 2.0), None, "warm", [("qp", False), ("repair", False), ("warm", False)])]:
        tracker = Scripted(sol("optimal", 9.0), sol("optimal", 1.0))
        tracker.results.update(qp=qp, repair=repair)
        assert tracker.reoptimise(np.zeros(2), U, in_tube=True) is tracker.results[kept]
        assert tracker.calls == calls


def test_inside_the_tube_a_re_solve_that_gives_up_the_route_is_not_kept():
    """route_cost (the current nominal's remaining J): inside the tube a repaired or
    re-optimised candidate costing over route_cost_factor times it is not kept; where every
    candidate does, reoptimise's result is not ok, so the tracker goes on along its nominal.
    The QP over the warm start's own cells is kept whatever it costs."""
    from agents.abstraction.control.status import Status
    from agents.abstraction.control.tube_mpc import MPCSolution

    def sol(status, cost):      # the rollout cost rides in the inputs (Scripted._rollout_cost)
        return MPCSolution(Status(status), None, np.full((5, 1), cost), [], 5,
                           info={"rollout_cost": cost})

    class Scripted(TrajectoryTracker):
        def __init__(self, results):
            super().__init__(make_mpc(horizon=5), locate, None, GOAL, [0.0], [-1.0], [1.0],
                             route_cost_factor=2.0)
            self.results = results

        def optimise(self, x0, u_init=None, horizon=None, sample=True, max_iter=None,
                     keep_uncertified=True):
            return self.results["cold" if u_init is None else "qp" if max_iter == 0 else "warm"]

        def repair(self, x0, u_init, horizon=None):
            return self.results["repair"]

        def _rollout_cost(self, x0, U):
            return float(U[0, 0])

    U, route = np.zeros((5, 1)), 10.0
    high = 2.0 * route + 1.0
    cases = [  # (qp, repair, warm, cold) -> kept
        ((sol("optimal", 1e3), sol("optimal", 5.0), sol("optimal", 5.0), sol("optimal", 5.0)), "qp"),
        ((sol("uncertified", 5.0), sol("optimal", 15.0), sol("optimal", 5.0), sol("optimal", 5.0)), "repair"),
        ((sol("uncertified", 5.0), sol("optimal", high), sol("optimal", 5.0), sol("optimal", 5.0)), "warm"),
        ((sol("uncertified", 5.0), sol("optimal", high), sol("uncertified", high), sol("optimal", high)), None)]
    for (qp, repair, warm, cold), kept in cases:
        tracker = Scripted(dict(qp=qp, repair=repair, warm=warm, cold=cold))
        out = tracker.reoptimise(np.zeros(2), U, in_tube=True, route_cost=route)
        if kept is None:
            assert not out.ok
        else:
            assert out is tracker.results[kept]
    # outside the tube the route cost does not apply
    tracker = Scripted(dict(qp=None, repair=None, warm=sol("optimal", high), cold=None))
    assert tracker.reoptimise(np.zeros(2), U, route_cost=route) is tracker.results["warm"]


def test_a_re_solve_is_warm_started_with_the_shifted_candidate_under_feedback(swing):
    """The warm start of a one-step re-solve at step k is the nominal's inputs with the error
    feedback, rolled out on the model from the measured x (u_j = sat(u_bar_j - K_j (x_j -
    x_bar_j))): on the nominal it is the nominal's own inputs; off it, its first input is the
    feedback law's, and step() passes it to reoptimise."""
    mpc, s = swing
    tracker = TrajectoryTracker(mpc, locate, None, GOAL, [0.0], [-0.9], [0.9], predict=step)
    k = 10
    np.testing.assert_allclose(tracker.shifted_inputs(s.x_bar[k], s, k), s.u_bar[k:], atol=1e-9)
    x = s.x_bar[k] + np.array([0.02, -0.05])
    shifted = tracker.shifted_inputs(x, s, k)
    K = mpc.gain(s.modes[k])
    expected = np.clip(s.u_bar[k] - K @ (x - s.x_bar[k]), -0.9, 0.9)
    np.testing.assert_allclose(shifted[0], expected, atol=1e-12)
    assert shifted.shape == s.u_bar[k:].shape and not np.allclose(shifted, s.u_bar[k:])
    one_step = TrajectoryTracker(make_mpc(tube="one_step"), locate, None, GOAL, [0.0], [-0.9],
                                 [0.9], predict=step)
    one_step.start(np.zeros(2), solution=s)
    seen = []
    one_step.reoptimise = lambda x0, u_init, **kw: seen.append(np.array(u_init)) or s
    x0 = np.array([0.003, -0.004])
    one_step.step(x0)
    np.testing.assert_allclose(seen[0], one_step.shifted_inputs(x0, s, 0), atol=1e-12)
