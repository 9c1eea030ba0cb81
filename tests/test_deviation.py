"""The network-deviation bound of the sound tube (agents.abstraction.model.deviation): it bounds
|f(z) - f_sigma(z)| over a cell enlarged by a tube, checked against sampled worst cases."""
import numpy as np
import pytest

from agents.abstraction.cells.partition import CellComplex
from agents.abstraction.model.deviation import NetworkDeviation
from agents.abstraction.model.network import ReLUNetwork


def _net(hidden, n=2, m=1, seed=0, target="delta"):
    rng = np.random.default_rng(seed)
    sizes = [n + m, *hidden, n]
    W = [rng.normal(size=(o, i)) / np.sqrt(i) for i, o in zip(sizes[:-1], sizes[1:])]
    B = [rng.normal(size=o) * 0.3 for o in sizes[1:]]
    return ReLUNetwork(W, B, n, m, target)


def _sampled_deviation(net, cell, J, rng, k=4000):
    """Largest |f(z) - f_sigma(z)| over sampled z = z_bar + J xi, z_bar in the cell, xi in the
    unit box's vertices and interior."""
    lo, hi = cell.polytope.bounding_box()
    Z = rng.uniform(lo, hi, size=(20 * k, lo.size))
    Z = Z[cell.polytope.contains(Z)][:k]
    xi = rng.choice([-1.0, 1.0], size=(Z.shape[0], J.shape[1]))
    xi[::2] *= rng.uniform(0, 1, size=xi[::2].shape)
    Zr = Z + xi @ J.T
    A, B, c = cell.A, cell.B, cell.c
    n = net.n_state
    aff = Zr[:, :n] @ A.T + Zr[:, n:] @ B.T + c
    return np.abs(net.forward(Zr) - aff).max(0)


@pytest.mark.parametrize("hidden", [(12,), (8, 6)])
def test_bound_covers_sampled_deviation_and_vanishes_without_a_tube(hidden):
    net = _net(hidden)
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    dev = NetworkDeviation(net)
    rng = np.random.default_rng(1)
    cells = cx.enumerate()[:12]
    assert len(cells) >= 6
    hit = 0
    for cell in cells:
        for scale in (0.05, 0.2):
            J = scale * rng.normal(size=(3, 4))
            bound = dev.bound(cell, J)
            sampled = _sampled_deviation(net, cell, J, rng)
            assert np.all(sampled <= bound + 1e-9), (cell.key, sampled, bound)
            hit += bool(sampled.max() > 1e-6)
        assert np.allclose(dev.bound(cell, np.zeros((3, 0))), 0.0)
        assert np.allclose(dev.bound(cell, np.zeros((3, 2))), 0.0)
    assert hit > 0          # the tubes do reach other cells: the check is not vacuous


@pytest.mark.parametrize("hidden", [(12,), (8, 6)])
def test_the_closed_loop_form_is_the_bound_of_the_joint_tube(hidden):
    """The tube-MPC's form (G_x - G_u K cached per mode, then from_support) equals bound() on the
    joint tube [E; -K E] of the error set E under u = u_bar - K e."""
    net = _net(hidden)
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    dev = NetworkDeviation(net)
    rng = np.random.default_rng(3)
    n = net.n_state
    K = rng.normal(size=(3 - n, n))
    reached = 0
    for cell in cx.enumerate()[:8]:
        E = 0.2 * rng.normal(size=(n, 5))
        GK, active, m = dev.closed_loop_rows(cell, K)
        fast = dev.from_support(active, m, np.abs(GK @ E) @ np.ones(E.shape[1]))
        assert np.allclose(fast, dev.bound(cell, np.vstack([E, -K @ E])), rtol=1e-12, atol=1e-14)
        reached += bool(fast.max() > 0)
    assert reached > 0              # some tubes reach another neuron: the comparison is not 0 = 0


def test_one_layer_bound_is_the_per_neuron_formula():
    net = _net((10,))
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    cell = cx.enumerate()[3]
    J = 0.3 * np.random.default_rng(2).normal(size=(3, 3))
    dev = NetworkDeviation(net)
    G, active, m = dev.margins(cell)
    W1, b1 = net.weights[0], net.biases[0]
    assert np.allclose(G, W1)
    # a neuron whose hyperplane bounds the cell has margin 0; interior points have positive slack
    s = np.where(active, 1.0, -1.0)
    assert np.all(s * (cell.interior_point @ W1.T + b1) >= m - 1e-9)
    facet_neurons = cell.facet_bits[(cell.facet_bits >= 0) & (cell.facet_bits < net.n_neurons)]
    assert np.allclose(m[facet_neurons], 0.0, atol=1e-7)
    F = net.output_map[1]
    c = np.maximum(np.abs(W1 @ J).sum(1) - m, 0.0)
    assert np.allclose(dev.bound(cell, J), np.abs(F @ net.weights[1]) @ c)


# ---------------------------------------------------------------- the sound tube over a horizon
def _tube_mpc(net, cx, eps, K, deviation, N=12):
    from agents.abstraction.control.tube_mpc import TubeMPC

    n, m = net.n_state, net.n_input
    walls = lambda cell: np.asarray(cell.facet_bits) < 0        # domain walls only, no neuron facet
    return TubeMPC(np.eye(n), 0.1 * np.eye(m), horizon=N, x_low=cx.lower[:n], x_high=cx.upper[:n],
                   u_low=cx.lower[n:], u_high=cx.upper[n:], w_bound=eps, gain=K,
                   tighten_rows=walls, deviation=NetworkDeviation(net) if deviation else None)


def _disturbance_sequences(sol, K, eps, rng, runs=20):
    """Random vertices of W, and per step k and state i the sequence that drives the linear error
    dynamics of the nominal's cells to the tube's bound in i at k:
    w_j = eps sign(e_i' Phi(k, j + 1)) for j < k."""
    n, N = sol.x_bar.shape[1], len(sol.u_bar)
    AK = [md.A - md.B @ K for md in sol.modes]
    seqs = [eps * rng.choice([-1.0, 1.0], size=(N, n)) for _ in range(runs)]
    for k in range(1, N + 1):
        for i in range(n):
            for sign in (1.0, -1.0):
                row, w = sign * np.eye(n)[i], np.zeros((N, n))
                for j in range(k - 1, -1, -1):
                    w[j] = eps * np.sign(row)
                    row = row @ AK[j]
                seqs.append(w)
    return seqs


def _worst_escape(net, sol, K, eps, rng, feedback=True, runs=100):
    """Largest (|x_k - x_bar_k| - tube half-width) over closed loops of the network itself plus
    a disturbance |w| <= eps (``_disturbance_sequences``), under u = u_bar_k - K (x - x_bar_k)
    (``feedback=False``: u = u_bar_k)."""
    N = len(sol.u_bar)
    seqs = _disturbance_sequences(sol, K, eps, rng, runs)
    worst = -np.inf
    for w in seqs:
        x = sol.x_bar[0].copy()
        for k in range(N):
            e = x - sol.x_bar[k]
            worst = max(worst, float(np.max(np.abs(e) - sol.tube_halfwidth[k])))
            u = sol.u_bar[k] - (K @ e if feedback else 0.0)
            x = net.forward(np.concatenate([x, u])) + w[k]
        worst = max(worst, float(np.max(np.abs(x - sol.x_bar[-1]) - sol.tube_halfwidth[-1])))
    return worst


def _kink_case(s=0.5):
    """A double integrator with a kink, as a delta net on D = [-1, 1]^3 (x1, x2, u):
    x1+ = x1 + 0.1 x2,  x2+ = x2 + 0.1 u + s relu(x1 - 0.5)  (two always-active neurons carry the
    linear part); a nominal driven to x1 = 0.5 has its tube across the kink."""
    W1 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    b1 = np.array([2.0, 2.0, -0.5])
    W2 = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, s]])
    b2 = np.array([-0.2, -0.2])
    net = ReLUNetwork([W1, W2], [b1, b2], 2, 1, "delta")
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    A, B, _ = net.affine(net.pattern(np.zeros(3)))
    from agents.abstraction.control.minimax import discounted_lqr
    K, _ = discounted_lqr(A, B, np.eye(2), 0.1 * np.eye(1))
    return net, cx, K


def test_the_deviation_tube_holds_over_the_horizon_and_fails_without_the_bound_or_the_gain():
    net, cx, K = _kink_case()
    eps = np.array([0.005, 0.005])
    x0 = np.array([0.48, 0.0])
    sound = _tube_mpc(net, cx, eps, K, deviation=True)
    sol = sound.solve_sequence(x0, cx.locate, x_ref=np.array([0.5, 0.0]))
    assert sol.ok and len(sol.u_bar) == 12
    assert np.any(sol.tube_halfwidth[-1] > eps)            # the tube grows over the horizon
    rng = np.random.default_rng(0)
    assert _worst_escape(net, sol, K, eps, rng) <= 1e-9
    # the same nominal without the deviation bound in W: the real state leaves that tube
    plain = _tube_mpc(net, cx, eps, K, deviation=False)
    sol0 = plain.solve(x0, sol.modes, x_ref=np.array([0.5, 0.0]))
    assert sol0.ok
    assert np.all(sol0.tube_halfwidth <= sol.tube_halfwidth + 1e-12)
    assert _worst_escape(net, sol0, K, eps, rng) > 1e-6
    # the sound tube without the error feedback: the real state leaves it too
    assert _worst_escape(net, sol, K, eps, rng, feedback=False) > 1e-6


def test_the_controller_keeps_a_failed_resolve_on_the_certified_plan_with_the_gain_acting():
    """reinit='always' with the deviation tube: when the re-solve fails, the previous plan goes on
    under u = u_bar_k - K_e (x - x_bar_k) and its tube holds; those steps count as certified while
    x is in the tube, and not once a disturbance beyond eps has pushed x out."""
    from agents.abstraction.control.controller import HybridController
    from agents.abstraction.control.status import Status
    from agents.abstraction.control.tube_mpc import MPCSolution
    from agents.results import _step_rates

    net, cx, K = _kink_case()
    eps = np.array([0.005, 0.005])
    x0, x_ref = np.array([0.48, 0.0]), np.array([0.5, 0.0])
    mpc = _tube_mpc(net, cx, eps, K, deviation=True)
    with pytest.raises(ValueError, match="reinit='always'"):
        HybridController(mpc, reinit="tube_exit")
    ctrl = HybridController(mpc, reinit="always")
    ctrl.set_transition(locate=cx.locate, x_ref=x_ref)
    first = mpc.solve_sequence(x0, cx.locate, x_ref=x_ref)
    failed = MPCSolution(Status.INFEASIBLE, None, None, [], mpc.N)
    solve, calls = mpc.solve_sequence, []

    def solve_once(*args, **kwargs):    # every re-solve after an episode's first one fails
        calls.append(1)
        return solve(*args, **kwargs) if len(calls) == 1 else failed

    mpc.solve_sequence = solve_once
    for w_seq in _disturbance_sequences(first, K, eps, np.random.default_rng(1)):
        ctrl.reset()
        calls.clear()
        x, log = x0.copy(), []
        for k in range(len(first.u_bar)):
            inside = ctrl.contains(x)
            u, info = ctrl.step(x)
            log.append({"status": info.status, "certified": info.certified, "in_tube": inside,
                        "model_valid": True, "saturated": info.saturated,
                        "reinitialised": info.reinitialised, "solve_ms": 0.0})
            if k == 0:
                assert info.status == Status.OPTIMAL and info.certified
            else:                    # the plan of step 0 goes on, with K_e acting
                assert info.status == Status.FALLBACK_SHIFTED
                assert np.allclose(u, info.u_bar - K @ (x - info.x_bar))
            x = net.forward(np.concatenate([x, u])) + w_seq[k]
        assert all(s["in_tube"] in (None, True) for s in log)
        assert _step_rates([log])["certified_step_rate"] == 1.0
    # a disturbance beyond eps pushes x out of the plan's tube: that step is not certified
    ctrl.reset()
    calls.clear()
    u, info = ctrl.step(x0)
    x = net.forward(np.concatenate([x0, u])) + 10 * eps
    assert not ctrl.contains(x)
    u, info = ctrl.step(x)
    assert info.status == Status.FALLBACK_SHIFTED and not info.certified


def test_a_resolve_not_solved_as_posed_gives_way_to_the_certified_plan():
    """With the deviation tube a shortened re-solve is not certified, the previous OPTIMAL plan's
    next step is while x is in its tube: the controller takes that step (certified, K_e acting);
    without a plan step left, or out of its tube, it takes the shortened plan (uncertified)."""
    from agents.abstraction.control.controller import HybridController
    from agents.abstraction.control.status import Status

    net, cx, K = _kink_case()
    eps = np.array([0.005, 0.005])
    x0, x_ref = np.array([0.48, 0.0]), np.array([0.5, 0.0])
    mpc = _tube_mpc(net, cx, eps, K, deviation=True)
    ctrl = HybridController(mpc, reinit="always")
    ctrl.set_transition(locate=cx.locate, x_ref=x_ref)
    solve, calls = mpc.solve_sequence, []

    def shortened_after_the_first(*args, **kwargs):
        calls.append(1)
        sol = solve(*args, **kwargs)
        if len(calls) > 1:
            sol.status = Status.SHORT_HORIZON
        return sol

    mpc.solve_sequence = shortened_after_the_first
    u, info = ctrl.step(x0)
    assert info.status == Status.OPTIMAL and info.certified
    plan = info.solution
    x = net.forward(np.concatenate([x0, u]))
    u, info = ctrl.step(x)
    assert info.status == Status.FALLBACK_SHIFTED and info.certified
    assert np.allclose(info.x_bar, plan.x_bar[1]) and np.allclose(u, plan.u_bar[1] - K @ (x - plan.x_bar[1]))
    # out of the plan's tube: the shortened plan is taken, and not counted as certified
    far = plan.x_bar[2] + 2 * plan.tube_halfwidth[2] + 1e-3
    _, info = ctrl.step(far)
    assert info.status == Status.SHORT_HORIZON and not info.certified


@pytest.mark.parametrize("hidden", [(10,), (7, 5)])
def test_the_compiled_recursion_adds_the_bound_of_each_steps_tube_to_w(hidden):
    """``condensed_kernels.recursion_steps`` (the stage-wise tube with the deviation bound):
    D_i = bound(sigma_i, [E_i; -K E_i]) with E_{i+1} = [A_K,i E_i, diag(eps + D_i)], E_0 = {0},
    recomputed here step by step with ``NetworkDeviation.bound``; the tubes reach other neurons
    (some D_i > 0), so the comparison is not 0 = 0."""
    net = _net(hidden, seed=4)
    cx = CellComplex(net, -np.ones(3), np.ones(3))
    rng = np.random.default_rng(5)
    n = net.n_state
    K = rng.normal(size=(1, n))
    eps = np.array([0.05, 0.08])
    mpc = _tube_mpc(net, cx, eps, K, deviation=True, N=8)
    cells = cx.enumerate()
    seq = [cells[k] for k in rng.integers(0, len(cells), 8)]
    prob = mpc._problem(seq, None, False, False)
    dev, E = NetworkDeviation(net), np.zeros((n, 0))
    want = []
    for i, md in enumerate(seq):
        d = dev.bound(md, np.vstack([E, -K @ E])) if i > 0 else np.zeros(n)
        want.append(d)
        E = np.hstack([(md.A - md.B @ K) @ E, np.diag(eps + d)])
    assert np.allclose(prob.deviation, want, rtol=1e-12, atol=1e-14)
    assert np.allclose(prob.box0[-1], np.abs(E).sum(1), rtol=1e-12, atol=1e-14)
    assert prob.deviation.max() > 0
