"""QP solver choice: every installed solver through ``agents.abstraction.control.qp`` gives
DAQP's solution on a transition QP, reports an infeasible QP as infeasible, and an unknown name
raises naming the installed solvers; the lifted (sparse) form of ``benchmarks/control.py
--solvers`` has the condensed form's solution, and its verdict flags inputs beyond 1e-6 of the
input range or a status that differs from DAQP's."""
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from agents.abstraction.control.qp import DenseQP, installed_solvers, solve_qp
from agents.abstraction.control.tube_mpc import TubeMPC, terminal_from_mode

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

OTHERS = [s for s in installed_solvers() if s != "daqp"]


def transition(solver, N=8):
    """The 3-state, 2-input vehicle cell of benchmarks/control.py: its TubeMPC, current and next
    cell (the current one's half-width in x1 is 0.25)."""
    from control import joint_box, vehicle_cell

    A, B, c = vehicle_cell()
    H1, h1 = joint_box([-0.5, -0.5, -0.6, -1, -1], [0.0, 0.5, 0.6, 1, 1])
    H2, h2 = joint_box([0.0, -0.5, -0.6, -1, -1], [0.5, 0.5, 0.6, 1, 1])
    cur = SimpleNamespace(A=A, B=B, c=c, H=H1, h=h1, key="cur")
    nxt = SimpleNamespace(A=A, B=B, c=c, H=H2, h=h2, key="next")
    mpc = TubeMPC(np.diag([10.0, 10.0, 1.0]), 0.1 * np.eye(2), horizon=N, x_low=[-2.5, -2.5, -1.57],
                  x_high=[2.5, 2.5, 1.57], u_low=[-1, -1], u_high=[1, 1], w_bound=np.full(3, 1e-3),
                  gain=np.zeros((2, 3)), solver=solver)
    return mpc, cur, nxt


def test_the_issue_solvers_are_installed():
    # the test extra installs them; without them the tests below would silently cover less
    assert {"osqp", "proxqp", "clarabel", "piqp", "highs"} <= set(installed_solvers())


@pytest.mark.parametrize("solver", OTHERS)
def test_solver_agrees_with_daqp_on_a_transition_qp(solver):
    x0 = np.array([-0.2, 0.1, 0.05])
    sols = []
    for s in ("daqp", solver):
        mpc, cur, nxt = transition(s)
        sols.append(mpc.solve(x0, [cur] * 8, terminal_from_mode(nxt), x_ref=[0.25, 0, 0],
                              terminal_soft=True))
    assert [s.qp_status for s in sols] == ["optimal", "optimal"]
    # the issue's criterion: max |du| <= 1e-6 of the input range (2)
    assert np.max(np.abs(sols[1].u_bar - sols[0].u_bar)) <= 2e-6
    assert sols[1].cost == pytest.approx(sols[0].cost, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("solver", installed_solvers())
def test_infeasible_qp_is_reported_infeasible(solver):
    # the next cell held as a hard terminal set after one step from deep inside the current cell:
    # one step moves x1 by at most dt * (v + |u|) ~ 0.09 < 0.4, so no input reaches it
    mpc, cur, nxt = transition(solver)
    sol = mpc.solve([-0.4, 0.0, 0.0], [cur], terminal_from_mode(nxt))
    assert sol.qp_status == "infeasible"
    # and a plain QP whose rows contradict (v1 + v2 <= -1, v1 + v2 >= 1), one-shot and cached
    H, f, A, b = np.eye(2), np.ones(2), np.array([[1.0, 1.0], [-1.0, -1.0]]), np.array([-1.0, -1.0])
    lb, ub = np.array([-5.0, -np.inf]), np.array([5.0, np.inf])
    assert solve_qp(H, f, A, b, lb, ub, solver=solver).status == "infeasible"
    assert DenseQP(H, A, solver=solver).solve(f, b, lb, ub).status == "infeasible"
    # with -1 <= v1 + v2 <= 1 instead (and a third row without bound) it is feasible: the status
    # is not "infeasible" always; the unconstrained minimiser (-1, -1) is cut off at v1 + v2 = -1
    res = solve_qp(H, f, np.vstack([A, [[1.0, 0.0]]]), np.array([1.0, 1.0, np.inf]), lb, ub,
                   solver=solver)
    assert res.status == "optimal"
    np.testing.assert_allclose(res.x, [-0.5, -0.5], atol=1e-6)


def test_the_least_distance_form_has_daqps_solution_on_the_qp_as_posed():
    # DenseQP hands DAQP [I; A] L^{-T} (H = L L') and maps y back to v: on random strictly convex
    # QPs with finite, half-infinite and infinite bounds it must give the one-shot DAQP solve of
    # the original (H, f, A) -- the point, the objective 0.5 v'Hv + f'v, the status -- and keep
    # doing so when re-solved with new vectors (a wrong shift of b, lb, ub by [I; A] L^{-T} g,
    # or a dropped -0.5 |g|^2, fails here)
    rng = np.random.default_rng(3)
    for _ in range(20):
        nv, nr = 6, 15
        F = rng.standard_normal((nv, nv))
        H = F @ F.T + 0.5 * np.eye(nv)
        A = rng.standard_normal((nr, nv))
        qp = DenseQP(H, A)
        for _solve in range(2):
            f, b = rng.standard_normal(nv) * 3, rng.uniform(-0.5, 2.0, nr)
            b[0] = np.inf
            lb, ub = np.full(nv, -0.8), np.full(nv, 0.8)
            lb[1], ub[2] = -np.inf, np.inf
            mine, ref = qp.solve(f, b, lb, ub), solve_qp(H, f, A, b, lb, ub, solver="daqp")
            assert mine.status == ref.status
            if ref.ok:
                np.testing.assert_allclose(mine.x, ref.x, atol=1e-7)
                assert mine.objective == pytest.approx(0.5 * ref.x @ H @ ref.x + f @ ref.x,
                                                       rel=1e-8, abs=1e-10)
    statuses = {DenseQP(np.eye(2), [[1.0, 1.0]]).solve(np.zeros(2), np.array([b]), -np.ones(2),
                                                       np.ones(2)).status for b in (-3.0, 0.5)}
    assert statuses == {"infeasible", "optimal"}


def test_unknown_solver_names_the_installed_ones():
    for make in (lambda: solve_qp(np.eye(1), np.zeros(1), solver="no-such-solver"),
                 lambda: DenseQP(np.eye(1), None, solver="no-such-solver"),
                 lambda: transition("no-such-solver")):
        with pytest.raises(ValueError, match="no-such-solver") as err:
            make()
        assert all(name in str(err.value) for name in installed_solvers())


def test_evaluate_rejects_an_unknown_qp_solver(capsys):
    import evaluate

    with pytest.raises(SystemExit):
        evaluate.parse_args(["--benchmark", "pendulum", "--qp-solver", "no-such-solver"])
    assert "daqp" in capsys.readouterr().err
    assert evaluate.parse_args(["--benchmark", "pendulum", "--qp-solver", OTHERS[0]]).qp_solver == OTHERS[0]


def test_lifted_form_has_the_condensed_solution():
    from control import QPRecorder, lifted_qp

    mpc, cur, nxt = transition("daqp")
    with QPRecorder() as rec:
        mpc.solve([-0.2, 0.1, 0.05], [cur] * 8, terminal_from_mode(nxt), x_ref=[0.25, 0, 0],
                  terminal_soft=True)
        mpc.solve([-0.3, -0.1, 0.0], [cur] * 5 + [nxt] * 3, None, x_ref=[0.25, 0, 0])
    assert [r["result"].status for r in rec.records] == ["optimal", "infeasible"]
    for r in rec.records:
        H, f, A, b, lb, ub, Aeq, beq = lifted_qp(r)
        res = solve_qp(H, f, A, b, lb, ub, solver="highs", Aeq=Aeq, beq=beq)
        assert res.status == r["result"].status
        if res.ok:
            nu = r["prob"].nu
            np.testing.assert_allclose(res.x[:nu], r["result"].x[:nu], atol=2e-6)   # HiGHS: ~3e-7


def test_benchmark_verdict_flags_inputs_beyond_the_bar():
    # the --solvers replay against a recorded DAQP solution: the same QP re-solved agrees; with
    # the recorded inputs moved by 4e-6 (2e-6 of the input range 2) it is reported as disagreeing
    import dataclasses

    from control import QPRecorder, replay, verdict

    mpc, cur, nxt = transition("daqp")
    with QPRecorder() as rec:
        mpc.solve([-0.2, 0.1, 0.05], [cur] * 8, terminal_from_mode(nxt), x_ref=[0.25, 0, 0],
                  terminal_soft=True)
    row = replay(rec.records, "daqp")
    assert row["verdict"] == "agrees" and row["max_du_rel"] <= 1e-12 and row["obj_gap_rel"] <= 1e-12
    r = rec.records[0]
    moved = r["result"].x.copy()
    moved[0] += 4e-6
    r["result"] = dataclasses.replace(r["result"], x=moved)
    row = replay(rec.records, "daqp")
    assert row["max_du_rel"] == pytest.approx(2e-6, rel=1e-3)
    assert row["verdict"].startswith("DISAGREES") and "max|du|=2.0e-06" in row["verdict"]
    # a status that differs from DAQP's is a disagreement whatever |du| is
    assert verdict(dict(row, max_du_rel=0.0, status_mismatches=3, qps=4,
                        statuses={"optimal": 1, "max_iter": 3})).startswith("DISAGREES: 3 of 4")
    assert verdict(dict(row, max_du_rel=9e-7, status_mismatches=0)) == "agrees"
