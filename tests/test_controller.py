"""HybridController (eqs. 31, 52): tube containment, constraint satisfaction, cell transitions."""
import numpy as np
import pytest

from agents.abstraction.control.controller import HybridController
from agents.abstraction.control.minimax import robust_gain
from agents.abstraction.control.tube import affine_map
from agents.abstraction.control.tube_mpc import TubeMPC, terminal_box, terminal_from_mode
from tests._control_fixtures import Mode, box, double_integrator

EPS = np.array([0.004, 0.004])


def make(c=(0.0, 0.0), tube="stagewise", N=6):
    A, B, cc = double_integrator(c=c)
    H, h = box([-1.0, -0.8, -1.0], [1.0, 0.8, 1.0])
    H = np.vstack([H, [[1.0, 1.0, 0.0]]]); h = np.append(h, 1.2)   # a slanted facet
    mode = Mode(A, B, cc, H, h, "m")
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    mpc = TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=N, x_low=[-1.0, -0.8], x_high=[1.0, 0.8],
                  u_low=[-1.0], u_high=[1.0], w_bound=EPS, gain=K, tube=tube)
    return mode, mpc


@pytest.mark.parametrize("affine,disturbance,tube", [(False, "uniform", "stagewise"),
                                                     (True, "vertex", "fixed")])
def test_tube_containment_and_no_violation(affine, disturbance, tube):
    c = (0.001, -0.002) if affine else (0.0, 0.0)
    mode, mpc = make(c, tube)
    ctrl = HybridController(mpc)
    x_ref = np.array([0.5, 0.0])
    u_ref = -np.linalg.lstsq(mode.B, (mode.A - np.eye(2)) @ x_ref + mode.c, rcond=None)[0]
    # hold input for x_ref exists only approximately for the affine drift: only used as reference
    for seed in range(50):
        rng = np.random.default_rng(seed)
        x = rng.uniform([-0.6, -0.3], [0.0, 0.3])
        ctrl.reset()
        ctrl.set_transition(modes=[mode], x_ref=x_ref, u_ref=u_ref)
        for k in range(200):
            u, info = ctrl.step(x)
            assert info.status in ("optimal", "relaxed"), info.status
            assert not info.saturated
            if k > 0:
                assert not info.reinitialised
            e = x - info.x_bar
            assert np.all(np.abs(e) <= info.tube_halfwidth + 1e-9)      # inside the tube
            z = np.concatenate([x, u])
            assert mode.contains(z, tol=1e-9)                             # no constraint violated
            if disturbance == "uniform":
                w = rng.uniform(-EPS, EPS)
            else:
                w = EPS * rng.choice([-1.0, 1.0], size=2)
            x = mode.A @ x + mode.B @ u + mode.c + w
        assert ctrl.saturations == 0
    assert np.linalg.norm(x - x_ref) < 0.1


def two_cells(horizon):
    """A double integrator on two cells x1 <= 0 ("a") and x1 >= 0 ("b"), its gain, W and MPC."""
    A, B, c = double_integrator()
    H1, h1 = box([-1, -1, -1], [0, 1, 1]); H2, h2 = box([0, -1, -1], [1, 1, 1])
    m1, m2 = Mode(A, B, c, H1, h1, "a"), Mode(A, B, c, H2, h2, "b")
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    eps = np.array([0.002, 0.002])
    mpc = TubeMPC(np.eye(2), 0.1 * np.eye(1), horizon=horizon, x_low=[-1, -1], x_high=[1, 1],
                  u_low=[-1], u_high=[1], w_bound=eps, gain=K)
    return (A, B, c), m1, m2, K, eps, mpc


def test_leaves_cell_into_next_by_terminal_design():
    (A, B, c), m1, m2, K, eps, mpc = two_cells(horizon=20)
    for seed in range(10):
        rng = np.random.default_rng(seed)
        ctrl = HybridController(mpc)
        ctrl.set_transition(mode=m1, terminal=terminal_from_mode(m2), x_ref=[0.5, 0.0])
        x = np.array([rng.uniform(-0.6, -0.3), 0.0])
        done = False
        for k in range(60):
            u, info = ctrl.step(x)
            assert info.status in ("optimal",), info.status
            assert m1.contains(np.concatenate([x, u]), tol=1e-9)       # still in the current cell
            sol = info.solution
            x = A @ x + B @ u + c + rng.uniform(-eps, eps)
            if info.terminal_reached:
                # the real pair (x, u_N - K e) lies in the next cell
                e = x - sol.x_bar[1]
                u_next = sol.u_terminal - K @ e
                assert m2.contains(np.concatenate([x, u_next]), tol=1e-9)
                done = True
                break
        assert done


def test_shifted_horizon_search_matches_full_search():
    """The controller skips the probes below the previous exact horizon - 1 (the shift argument
    of ``solve_transition(min_exact=...)``); the horizon and plan must equal a full search from the
    same nominal, error set and horizon hint, with one QP per step once the transition is under
    way."""
    (A, B, c), m1, m2, K, eps, mpc = two_cells(horizon=25)
    term = terminal_from_mode(m2)
    single = 0
    for seed in range(5):
        rng = np.random.default_rng(seed)
        ctrl = HybridController(mpc)
        ctrl.set_transition(mode=m1, terminal=term, x_ref=[0.5, 0.0])
        x = np.array([rng.uniform(-0.8, -0.3), rng.uniform(-0.2, 0.2)])
        hint = None
        for k in range(60):
            x_bar, E = (None, None) if ctrl.x_bar is None else (ctrl.x_bar.copy(), ctrl.E.copy())
            u, info = ctrl.step(x)
            assert info.status == "optimal"
            if not info.reinitialised:
                full = mpc.solve_transition(x_bar, m1, term, x_ref=[0.5, 0.0], error_set=E,
                                            horizon_hint=hint)
                assert full.status == "optimal" and full.horizon == info.horizon
                assert np.allclose(full.u_bar, info.solution.u_bar, atol=1e-7)
                single += info.solution.qp_solves == 1
            x = A @ x + B @ u + c + rng.uniform(-eps, eps)
            hint = max(info.horizon - 1, 1)
            if info.terminal_reached:
                break
        assert info.terminal_reached
    assert single > 0


def test_fallback_on_infeasible_never_raises():
    mode, mpc = make()
    ctrl = HybridController(mpc)
    ctrl.set_transition(modes=[mode], terminal=terminal_box([0.4, -0.05], [0.6, 0.05]),
                        x_ref=[0.5, 0.0])
    u, info = ctrl.step(np.array([-0.5, 0.0]))
    assert info.status in ("optimal", "relaxed")
    # a state far outside the cell: QP infeasible -> shifted previous plan, then hold
    u2, info2 = ctrl.step(np.array([5.0, 3.0]))
    assert info2.status == "fallback_shifted" and np.all(np.abs(u2) <= 1.0)
    assert np.allclose(info2.u_bar, info.solution.u_bar[1])
    statuses = [ctrl.step(np.array([5.0, 3.0]))[1].status for _ in range(8)]
    assert statuses[-1] == "fallback_hold"
    assert ctrl.fallbacks == 9


def test_saturation_is_counted():
    mode, mpc = make()
    K = 500 * np.ones((1, 2))  # a gain far stronger than the tube assumes
    ctrl = HybridController(mpc, gain=K)
    ctrl.set_transition(modes=[mode], x_ref=[0.5, 0.0])
    ctrl.step(np.array([0.0, 0.0]))
    u, info = ctrl.step(np.array([0.0 + 0.05, 0.0]))   # outside the tube -> reinit, e = 0
    assert not info.saturated and info.reinitialised
    ctrl2 = HybridController(mpc, gain=K)
    ctrl2.set_transition(modes=[mode], x_ref=[0.5, 0.0])
    ctrl2.step(np.array([0.0, 0.0]))
    hw = ctrl2._error_box()
    u, info = ctrl2.step(ctrl2.x_bar + 0.99 * hw)     # inside the tube, big K -> saturates
    assert info.saturated and ctrl2.saturations == 1 and abs(u[0]) == 1.0


def test_bad_input():
    mode, mpc = make()
    with pytest.raises(ValueError):
        HybridController(mpc, gain=np.ones((2, 2)))
    with pytest.raises(ValueError):
        HybridController(mpc, reinit="sometimes")
    ctrl = HybridController(mpc)
    ctrl.set_transition(modes=[mode])
    with pytest.raises(ValueError):
        ctrl.step(np.array([np.nan, 0.0]))


def _best_effort_setup(eps):
    """The double integrator with a tube too wide for any certified step (the stage-wise tube of
    ``eps`` empties the domain within the horizon), its best-effort MPC (no tube), one cell."""
    A, B, c = double_integrator()
    H, h = box([-1.0, -0.8, -1.0], [1.0, 0.8, 1.0])
    mode = Mode(A, B, c, H, h, "m")
    K = robust_gain(A, B, 10 * np.eye(2), np.eye(1), 1.0).K
    kw = dict(horizon=8, x_low=[-1.0, -0.8], x_high=[1.0, 0.8], u_low=[-1.0], u_high=[1.0],
              gain=K)
    mpc = TubeMPC(np.eye(2), 0.1 * np.eye(1), w_bound=eps, **kw)
    relaxed = TubeMPC(np.eye(2), 0.1 * np.eye(1), w_bound=np.zeros(2), tighten_inputs=False, **kw)
    lo, hi = np.array([-1.0, -0.8, -1.0]), np.array([1.0, 0.8, 1.0])
    locate = lambda z: mode if np.all(H @ np.clip(z, lo, hi) <= h + 1e-9) else None  # noqa: E731
    return mode, mpc, relaxed, locate


def _closed_loop(ctrl, x, steps=40):
    A, B, c = double_integrator()
    statuses, xs, us = [], [x], []
    for _ in range(steps):
        u, info = ctrl.step(x)
        statuses.append(info.status)
        us.append(u)
        x = A @ x + B @ u + c
        xs.append(x)
    return statuses, np.array(xs), np.array(us)


def test_best_effort_keeps_the_domain_where_no_certified_step_exists():
    from agents.abstraction.control.status import CERTIFIED, Status
    mode, mpc, relaxed, locate = _best_effort_setup(np.array([0.2, 0.2]))
    x0 = np.array([0.5, 0.5])                       # moving towards the wall x1 = 1
    ctrl = HybridController(mpc, reinit="always", best_effort=relaxed)
    ctrl.set_transition(locate=locate, x_ref=[1.5, 0.0])     # a reference beyond the wall
    statuses, xs, us = _closed_loop(ctrl, x0)
    assert set(statuses) == {Status.BEST_EFFORT}
    assert not CERTIFIED & set(statuses)
    assert np.all(np.abs(us) <= 1.0)
    assert np.all(xs[:, 0] <= 1.0 + 1e-6) and np.all(np.abs(xs[:, 1]) <= 0.8 + 1e-6)   # QP tolerance
    # the blind hold of the same step drives through the wall
    hold = HybridController(mpc, reinit="always")
    hold.set_transition(locate=locate, x_ref=[1.5, 0.0])
    statuses, xs, _ = _closed_loop(hold, x0)
    assert statuses[0] == Status.FALLBACK_HOLD and xs[:, 0].max() > 1.0


def test_gain_fallback_where_no_best_effort_qp_exists():
    from agents.abstraction.control.status import Status
    mode, mpc, relaxed, locate = _best_effort_setup(np.array([0.2, 0.2]))
    ctrl = HybridController(mpc, reinit="always", best_effort=relaxed)
    ctrl.set_transition(locate=locate, x_ref=[0.0, 0.0])
    x = np.array([0.99, 0.8])         # too fast to stop before the wall: no feasible nominal
    u, info = ctrl.step(x)
    K = mpc.gain(mode)
    assert info.status == Status.FALLBACK_GAIN
    assert np.allclose(u, np.clip(-K @ x, -1.0, 1.0)) and abs(u[0]) <= 1.0


def test_best_effort_prefers_an_input_the_model_keeps_inside_the_domain():
    """With the model at hand, a relaxed solution whose one-step prediction would come within W
    of a wall gives way to one (or to an input of the box grid) that keeps the margin."""
    from types import SimpleNamespace

    A, B, c = double_integrator()
    mode, mpc, relaxed, locate = _best_effort_setup(np.array([0.02, 0.02]))
    ctrl = HybridController(mpc, best_effort=relaxed, predict=lambda x, u: A @ x + B @ u + c)
    x = np.array([0.5, 0.79])                       # the velocity at its wall, 0.8
    towards = SimpleNamespace(u_bar=np.array([[1.0]]), modes=[mode], info={"consistent": True})
    away = SimpleNamespace(u_bar=np.array([[-1.0]]), modes=[mode], info={"consistent": False})
    assert ctrl._safety_margin(x, np.array([1.0])) < 1 <= ctrl._safety_margin(x, np.array([-1.0]))
    u, md = ctrl._safest(x, [towards, away])
    assert u[0] == -1.0 and md is mode
    u, md = ctrl._safest(x, [towards])              # none keeps it: the box grid's best input
    assert u[0] == -1.0 and md is None
    no_model = HybridController(mpc, best_effort=relaxed)
    assert no_model._safest(x, [towards, away])[0][0] == 1.0      # consistent first, unchecked


def test_best_effort_keeps_its_prediction_out_of_the_obstacles():
    """An obstacle ahead counts like a wall: the input whose one-step prediction enters it (or
    comes within W of it) gives way to one that keeps the margin, and to the box grid's input
    with the most margin where no solution keeps it."""
    from types import SimpleNamespace

    A, B, c = double_integrator()
    mode, mpc, relaxed, locate = _best_effort_setup(np.array([0.02, 0.02]))
    # a state-space obstacle: velocities in [0.35, 0.5] (any position), just above x's 0.3
    obstacle = (np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([0.5, -0.35]))
    ctrl = HybridController(mpc, best_effort=relaxed, predict=lambda x, u: A @ x + B @ u + c,
                            obstacles=[obstacle])
    x = np.array([0.0, 0.3])
    towards = SimpleNamespace(u_bar=np.array([[1.0]]), modes=[mode], info={"consistent": True})
    away = SimpleNamespace(u_bar=np.array([[-1.0]]), modes=[mode], info={"consistent": True})
    x_in = A @ x + B @ np.array([1.0]) + c
    assert 0.35 <= x_in[1] <= 0.5                   # full throttle lands inside the obstacle
    assert ctrl._safety_margin(x, np.array([1.0])) < 0 < 1 <= ctrl._safety_margin(x, np.array([-1.0]))
    assert ctrl._safest(x, [towards, away])[0][0] == -1.0
    blind = HybridController(mpc, best_effort=relaxed, predict=lambda x, u: A @ x + B @ u + c)
    assert blind._safest(x, [towards, away])[0][0] == 1.0     # the domain alone: no objection
    with pytest.raises(ValueError, match="obstacle"):
        HybridController(mpc, obstacles=[(np.eye(3), np.ones(3))])


def test_a_propagated_nominal_not_solved_as_posed_is_re_solved_from_the_measured_state():
    """With a propagated nominal (reinit="tube_exit") whose error set has grown so that its
    problem is only solved relaxed, the controller re-solves from the measured state with
    E_0 = {0}, and takes that solution where it is solved as posed (certified); where it is not,
    the propagated nominal and its solution are kept."""
    mode, mpc = make(N=12)
    term = terminal_box([0.4, -0.05], [0.6, 0.05])
    x = np.array([0.3, 0.0])
    ctrl = HybridController(mpc)
    ctrl.set_transition(modes=[mode], terminal=term, x_ref=[0.5, 0.0])
    _, first = ctrl.step(x)
    assert first.status == "optimal" and first.certified
    # the same nominal, a tube wide enough that the terminal box is out of reach from it
    wide = np.diag([0.02, 0.02])
    assert mpc.solve(x, [mode] * 12, term, x_ref=[0.5, 0.0], error_set=wide,
                     terminal_soft=True).status != "optimal"
    ctrl.x_bar, ctrl.E = x.copy(), wide
    _, info = ctrl.step(x)
    assert info.status == "optimal" and info.certified and info.reinitialised
    assert np.allclose(info.x_bar, x)
    # a goal no state reaches: the re-solve is no better, the propagated nominal stays
    ctrl.set_transition(modes=[mode], terminal=terminal_box([5.0, -0.05], [5.2, 0.05]),
                        x_ref=[5.1, 0.0])
    x_bar_before = ctrl.x_bar.copy()
    _, info = ctrl.step(ctrl.x_bar.copy())
    assert info.status == "relaxed" and not info.certified and not info.reinitialised
    assert np.allclose(info.x_bar, x_bar_before)


@pytest.mark.parametrize("sound, span", [(True, 12), (False, 12), (False, 3)])
def test_a_sound_plan_goes_on_where_the_new_one_is_not_solved_as_posed(sound, span):
    """Every cell row tightened (``sound_plan=True``): a new solution that is only shortened gives
    way to the previous OPTIMAL plan's next step, certified while x is in its tube, with K_e
    acting; without a sound plan the shortened solution is taken and is not certified -- unless
    it spans fewer steps than are left of the previous plan (3 < 11), which then goes on,
    uncertified."""
    from agents.abstraction.control.status import Status

    mode, mpc = make(N=12)
    term = terminal_box([0.4, -0.05], [0.6, 0.05])
    ctrl = HybridController(mpc, sound_plan=sound)
    ctrl.set_transition(modes=[mode], terminal=term, x_ref=[0.5, 0.0])
    x = np.array([0.3, 0.0])
    u, first = ctrl.step(x)
    assert first.status == "optimal" and first.certified
    plan, solve = first.solution, mpc.solve

    def shortened(*args, **kwargs):
        sol = solve(*args, **kwargs)
        sol.status, sol.horizon = Status.SHORT_HORIZON, span
        return sol

    mpc.solve = shortened
    A, B, c = affine_map(mode)
    x = A @ x + B @ u + c + np.array([0.001, -0.001])      # inside the plan's tube (|w| <= eps)
    u, info = ctrl.step(x)
    if sound or span < 11:
        assert info.status == "fallback_shifted" and info.certified == sound
        assert np.allclose(u, plan.u_bar[1] - ctrl._gain(mode) @ (x - plan.x_bar[1]))
    else:
        assert info.status == "short_horizon" and not info.certified


def test_reinit_cheaper_takes_the_measured_state_plan_only_where_it_costs_less():
    """reinit="cheaper": where the propagated nominal's plan is solved as posed, the plan from the
    measured state (E_0 = {0}) is solved too and taken where its cost J is lower; otherwise the
    propagated nominal goes on (and K_e acts on the error)."""
    mode, mpc = make(N=12)
    ctrl = HybridController(mpc, reinit="cheaper")
    ctrl.set_transition(modes=[mode], x_ref=[0.5, 0.0])
    x = np.array([0.3, 0.0])
    _, first = ctrl.step(x)
    assert first.reinitialised and first.certified
    # measured inside the tube, farther from the reference: its plan costs more, the
    # propagated nominal goes on; nearer to it: its plan costs less and is taken
    for side, taken in ((-1.0, False), (1.0, True)):
        x_bar, E = ctrl.x_bar.copy(), ctrl.E
        x = x_bar + side * np.sign(0.5 - x_bar[0]) * np.array([0.9, 0.0]) * ctrl._error_box()
        prop = mpc.solve(x_bar, [mode] * 12, None, x_ref=[0.5, 0.0], error_set=E)
        fresh = mpc.solve(x, [mode] * 12, None, x_ref=[0.5, 0.0])
        assert prop.status == fresh.status == "optimal" and (fresh.cost < prop.cost) == taken
        _, info = ctrl.step(x)
        assert info.status == "optimal" and info.certified and info.reinitialised == taken
        assert np.allclose(info.x_bar, x if taken else x_bar)
    with pytest.raises(ValueError, match="cheaper"):
        HybridController(mpc, reinit="never")
