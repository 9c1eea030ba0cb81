"""The abstraction agent end to end (pendulum, small preset) and its pure helpers."""

import gymnasium
import numpy as np
import pytest

import na_envs  # noqa: F401
from agents.abstraction.agent import AbstractionAgent, equilibrium_input
from agents.abstraction.config import preset
from agents.abstraction.model.network import ReLUNetwork
from agents.evaluation import run_episode


def _affine_net(A, B, c):
    """A one-layer ReLU net that is exactly x+ = A x + B u + c on the region where all neurons are
    active (pre-activations z + 10 > 0 on the test's domain)."""
    n, m = B.shape
    d = n + m
    W1, b1 = np.eye(d), np.full(d, 10.0)
    W2 = np.hstack([A, B])
    b2 = c - W2 @ b1
    return ReLUNetwork([W1, W2], [b1, b2], n, m, "next_state")


def test_equilibrium_input_solves_the_affine_hold():
    A = np.array([[1.0, 0.01], [0.5, 0.8]])
    B = np.array([[0.0], [2.0]])
    c = np.array([0.0, 0.1])
    net = _affine_net(A, B, c)
    x_ref = np.array([0.7, 0.0])
    u, residual = equilibrium_input(net, x_ref, [-1.0], [1.0])
    # A x + B u + c = x  =>  0.5*0.7 + 2u + 0.1 = 0
    assert u[0] == pytest.approx(-(0.5 * 0.7 + 0.1) / 2, abs=1e-9)
    assert residual < 1e-9


def test_equilibrium_input_respects_the_input_box():
    A, B, c = np.eye(1), np.array([[1.0]]), np.array([5.0])
    u, residual = equilibrium_input(_affine_net(A, B, c), np.zeros(1), [-1.0], [1.0])
    assert u[0] == pytest.approx(-1.0)
    assert residual == pytest.approx(4.0)


@pytest.mark.parametrize("bad, match", [(dict(tracking="waypoint"), "tracking 'waypoint'"),
                                        (dict(planner="astar"), "planner 'astar'"),
                                        (dict(planner="none", tracking="waypoints"), "waypoints"),
                                        (dict(waypoint_step=0.0), "waypoint_step"),
                                        (dict(waypoint_reach=-1.0), "waypoint_reach")])
def test_unknown_or_inconsistent_tracking_and_planner_raise(bad, match):
    env = gymnasium.make("na_envs/InvertedPendulum-v0")
    with pytest.raises(ValueError, match=match):
        AbstractionAgent(env, preset("pendulum", "quick", **bad))


@pytest.fixture(scope="module")
def pendulum_agent(tmp_path_factory):
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=120)
    agent = AbstractionAgent(env, preset("pendulum", "quick")).learn(seed=0)
    path = tmp_path_factory.mktemp("agent")
    agent.save(path)
    return env, agent, path


def test_agent_reaches_and_holds_the_pendulum_target(pendulum_agent):
    env, agent, _ = pendulum_agent
    rec = run_episode(env, agent, seed=3, success_kind="reach_and_hold")
    log = agent.episode_log()
    assert rec.reached and rec.final_in_target and not rec.violation
    assert len(log) == rec.steps
    # soundness invariant: every real (x, u) lay in the cell its prediction used
    assert np.mean([s["model_valid"] for s in log]) == 1.0
    assert all(s["in_tube"] in (True, None) for s in log)
    assert agent.report["plan"]["exact"]["status"] == "reached"


def test_agent_predict_rejects_bad_observations(pendulum_agent):
    _, agent, _ = pendulum_agent
    with pytest.raises(ValueError, match="nan"):
        agent.predict(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="length 2"):
        agent.predict(np.zeros(3))


def test_agent_save_load_gives_the_same_actions(pendulum_agent):
    env, agent, path = pendulum_agent
    again = AbstractionAgent.load(path, env)
    np.testing.assert_allclose(again.epsilon, agent.epsilon)
    # the loss curve travels too: parallel evaluate.py runs draw seed 0's figures from the saved agent
    assert again.loss_history == agent.loss_history and again.loss_history
    for x in (np.zeros(2), np.array([0.3, 0.5])):
        a1, _ = agent.predict(x, episode_start=True)
        a2, _ = again.predict(x, episode_start=True)
        np.testing.assert_allclose(a1, a2, atol=1e-9)


def test_a_steps_time_is_the_whole_predict_call(pendulum_agent, monkeypatch):
    """solve_ms is the wall time of the whole predict call, not only its QP: work after the
    controller's solve (here the model-validity check, made to take 5 s on a fake clock) counts."""
    import agents.abstraction.agent as agent_module

    env, agent, _ = pendulum_agent
    clock = [0.0]

    class FakeTime:
        @staticmethod
        def perf_counter():
            clock[0] += 1e-6
            return clock[0]

    monkeypatch.setattr(agent_module, "time", FakeTime)
    in_cell = agent._in_cell
    monkeypatch.setattr(agent, "_in_cell", lambda *a: clock.__setitem__(0, clock[0] + 5.0) or in_cell(*a))
    obs, _ = env.reset(seed=0)
    agent.predict(obs, episode_start=True)
    assert agent.episode_log()[-1]["solve_ms"] >= 5000.0


def test_untrained_agent_says_so():
    env = gymnasium.make("na_envs/InvertedPendulum-v0")
    with pytest.raises(ValueError, match="learn"):
        AbstractionAgent(env).predict(np.zeros(2))


def test_transition_qp_edge_cost_is_a_valid_weight(pendulum_agent):
    """The dynamics-based edge cost (DESIGN.md, Planning) is >= 0 or inf, and finite for at least
    one facet neighbour of the initial cell (the pendulum can leave any cell)."""
    from agents.abstraction.planning.costs import TransitionQPCost

    _, agent, _ = pendulum_agent
    cost = TransitionQPCost(agent.mpc, agent.u_ref)
    start = agent.labels.initial
    values = [cost(start, nb) for nb in agent.complex.neighbours(start.pattern)]
    assert values and all(v >= 0 for v in values)
    assert any(np.isfinite(v) for v in values)


def test_trajectory_tracking_follows_the_offline_nominal_and_survives_save_load(tmp_path):
    """tracking="trajectory": the first N_T steps track the nominal optimised at learn time (from
    the task's initial state), the tube-MPC takes over after; a saved agent acts the same. With
    planner="none" no cell path is made (this tracking uses none)."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=100)
    cfg = preset("pendulum", "quick", tracking="trajectory", trajectory_horizon=40, planner="none")
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    assert agent.plan is None and agent.report["plan"]["exact"] is None
    assert "plan_s" in agent.report["timing"]
    s = agent.trajectory
    assert agent.report["trajectory"]["status"] == s.status and s.ok and s.horizon == 40
    x0 = np.asarray(env.unwrapped.task.initial_state, float)
    np.testing.assert_array_equal(s.x_bar[0], x0)
    rec = run_episode(env, agent, seed=3, initial_state=x0, success_kind="reach_and_hold")
    log = agent.episode_log()
    assert rec.success
    assert agent._tracker.reoptimisations == 0       # the real state stayed in the tube
    np.testing.assert_allclose([e["x_bar"] for e in log[:40]], s.x_bar[:40])
    assert all(e["in_tube"] for e in log[:40])
    assert [e["nominal"] for e in log] == ["trajectory"] * 40 + ["mpc"] * (len(log) - 40)
    agent.save(tmp_path)
    again = AbstractionAgent.load(tmp_path, env)
    assert again.plan is None
    np.testing.assert_array_equal(again.trajectory.u_bar, s.u_bar)
    rec2 = run_episode(env, again, seed=3, initial_state=x0, success_kind="reach_and_hold")
    np.testing.assert_allclose(rec2.actions, rec.actions, atol=1e-9)


def test_disturbed_warm_up_runs_with_trajectory_tracking_keep_the_trajectory_and_actions():
    """With trajectory tracking the warm-up's disturbed runs re-solve the trajectory from the
    disturbed states (the one-step tube re-solves every step): they meet cells the plain run does
    not, and leave the offline trajectory and every later action as they were."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=60)
    cfg = preset("pendulum", "quick", tracking="trajectory", trajectory_horizon=30,
                 trajectory_tube="one_step", planner="none", hidden=(32,))
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    x0 = np.asarray(env.unwrapped.task.initial_state, float)
    u_bar = agent.trajectory.u_bar.copy()
    known, actions = {}, {}
    for runs in (0, 2):
        agent.config = cfg.replace(control={"warm_up_runs": runs})
        agent._gains.clear()
        agent._build_controller()
        out = agent.warm_up()
        assert out["disturbed_runs"] == runs and len(out["steps"]) == 1 + runs
        known[runs] = set(agent._gains)
        np.testing.assert_array_equal(agent.trajectory.u_bar, u_bar)
        actions[runs] = np.asarray(run_episode(env, agent, seed=3, initial_state=x0).actions)
    assert known[0] < known[2]                  # the disturbed re-solves met more cells
    np.testing.assert_array_equal(actions[0], actions[2])


def test_an_episode_start_collects_cyclic_garbage_and_freezes_the_live_objects(pendulum_agent):
    """With control.gc_freeze (the default) an episode's start collects the cyclic garbage, the
    objects frozen at the last start included, and freezes the live ones (so no step's collection
    traverses the cell complex and the caches); without it the collector is left alone. The
    actions are the same either way."""
    import gc
    import weakref

    env, agent, _ = pendulum_agent

    class Node:
        pass

    def garbage_cycle():
        a, b = Node(), Node()
        a.other, b.other = b, a
        return weakref.ref(a)

    x0 = np.asarray(env.unwrapped.task.initial_state, float)
    gc.unfreeze()
    frozen_cycle = garbage_cycle()
    gc.freeze()                                  # a cycle frozen before the start, then dropped
    new_cycle = garbage_cycle()
    gc.disable()                                 # no automatic collection meanwhile
    try:
        agent.start_episode(x0)
        assert frozen_cycle() is None and new_cycle() is None
        assert gc.get_freeze_count() > 0
        u_frozen = [agent.predict(x0 + d, episode_start=d == 0)[0] for d in (0.0, 0.01, 0.02)]
        gc.unfreeze()
        agent.config = agent.config.replace(gc_freeze=False)
        kept = garbage_cycle()
        agent.start_episode(x0)
        assert gc.get_freeze_count() == 0 and kept() is not None
        u_plain = [agent.predict(x0 + d, episode_start=d == 0)[0] for d in (0.0, 0.01, 0.02)]
    finally:
        agent.config = agent.config.replace(gc_freeze=True)
        gc.enable()
        gc.unfreeze()
        gc.collect()
    np.testing.assert_array_equal(u_frozen, u_plain)


def test_start_episode_plans_before_the_first_step_and_changes_no_action():
    """start_episode(x0) optimises the trajectory from x0 before the first step; predict at x0
    with episode_start then goes on from it (no second start), at another state it plans anew.
    run_episode calls it and reports its time apart (start_ms); the actions are those of an
    episode whose first step plans."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=60)
    cfg = preset("pendulum", "quick", tracking="trajectory", trajectory_horizon=30, planner="none")
    agent = AbstractionAgent(env, cfg).learn(seed=0)
    starts = []
    start = agent._tracker.start
    agent._tracker.start = lambda x0, *a, **k: starts.append(np.array(x0)) or start(x0, *a, **k)
    x1 = np.asarray(env.unwrapped.task.initial_state, float) + np.array([0.05, 0.0])
    assert agent.start_episode(x1) >= 0.0 and len(starts) == 1
    agent.predict(x1, episode_start=True)
    assert len(starts) == 1 and len(agent.episode_log()) == 1
    agent.start_episode(x1)
    agent.predict(x1 + 0.01, episode_start=True)       # not the prepared state: plans at the step
    assert len(starts) == 3 and np.array_equal(starts[-1], x1 + 0.01)
    rec = run_episode(env, agent, seed=3, initial_state=x1, success_kind="reach_and_hold")
    assert rec.start_ms is not None and rec.summary()["start_ms"] == rec.start_ms
    obs, _ = env.reset(seed=3, options={"state": x1})
    actions = []
    for t in range(rec.steps):          # the same episode, planned at its first step
        a, _ = agent.predict(obs, episode_start=t == 0)
        actions.append(a)
        obs, *_ = env.step(a)
    np.testing.assert_allclose(actions, rec.actions, atol=1e-12)


def test_trajectory_restart_replaces_a_nominal_that_runs_out_outside_the_target():
    """trajectory_restart: a 20-step nominal ends short of the 45-degree target (the pendulum
    needs longer); with the restart a new trajectory is optimised from the state whenever the
    current one has fewer than ``horizon`` steps left outside the target, so the tube-MPC takes
    over only in the target; without it the tube-MPC takes over when the nominal is used up."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=100)
    task = env.unwrapped.task
    x0 = np.asarray(task.initial_state, float)
    runs = {}
    for restart in (False, True):
        cfg = preset("pendulum", "quick", tracking="trajectory", trajectory_horizon=20,
                     trajectory_restart=restart, planner="none")
        agent = AbstractionAgent(env, cfg).learn(seed=0)
        rec = run_episode(env, agent, seed=3, initial_state=x0, success_kind="reach_and_hold")
        runs[restart] = (agent.episode_log(), agent.restarts, rec)
    plain, plain_restarts, _ = runs[False]
    assert plain_restarts == 0 and not any(e["restarted"] for e in plain)
    first = [e["nominal"] for e in plain].index("mpc")
    assert first == 20 and not task.target.contains(np.asarray(plain[first]["x"]))
    log, restarts, rec = runs[True]
    steps = [i for i, e in enumerate(log) if e["restarted"]]
    assert restarts == len(steps) >= 1 and steps[0] == 20 - cfg.control.horizon + 1
    assert not any(task.target.contains(np.asarray(log[i]["x"])) for i in steps)
    handover = [e["nominal"] for e in log].index("mpc") if any(e["nominal"] == "mpc" for e in log) \
        else len(log)
    assert handover > first and all(e["nominal"] == "trajectory" for e in log[:handover])
    assert rec.success


def test_waypoint_route_survives_a_resized_tube(pendulum_agent):
    """set_disturbance_bound rebuilds the controller, not the route along the plan."""
    _, agent, _ = pendulum_agent
    route, regions = agent.route, list(agent.route.regions)
    agent.set_disturbance_bound(np.asarray(agent.report["disturbance_bound"], float))
    assert agent.route is route and route.regions == regions and regions


def test_every_episode_starts_from_the_learned_route(pendulum_agent):
    """A re-plan in one episode (here: the route emptied, as a failed re-plan leaves it) is not
    carried into the next: the first step restores the learned plan's regions."""
    env, agent, _ = pendulum_agent
    regions = list(agent.route.regions)
    obs, _ = env.reset(seed=0)
    agent.predict(obs, episode_start=True)
    agent.route._follow(None)
    agent.route.replans = 3
    agent.predict(obs, episode_start=False)          # mid-episode: the route is left as it is
    assert agent.route.regions == [] and agent.route.replans == 3
    agent.predict(obs, episode_start=True)
    assert agent.route.regions == regions and agent.route.replans == 0 and regions


def test_warm_up_pays_the_first_use_of_cells_offline(pendulum_agent):
    """warm_up runs the controller on the model from the initial set: the gains it needs are
    computed then, so the same closed loop afterwards computes none, and the log is left empty."""
    from agents.abstraction import identify
    _, agent, _ = pendulum_agent
    assert agent.report["warm_up"]["starts"] >= 1
    agent._gains.clear()
    agent._build_controller()                 # fresh caches: nothing known about any cell
    out = agent.warm_up()
    assert out["steps"] and all(k >= 1 for k in out["steps"]) and agent.episode_log() == []
    known = dict(agent._gains)
    assert known                              # the warm-up computed the gains it met
    identify.model_reaches(agent, identify.episode_budget(agent.env))
    assert agent._gains == known              # the same closed loop needs no new one


def test_the_gains_no_control_step_asks_are_reported_after_the_episode(pendulum_agent):
    """Under the one-step tube with the safety rows tightened (the leg's scheme) no control step
    needs a cell's gain (u = u_bar_0 on a nominal re-solved at the measured state): an episode
    asks none, and ``gain_summaries`` (results.json's "gains") then gives every cell the QPs used
    its minimax gain, robust_gain's for that cell -- also after the controller was rebuilt."""
    from agents.abstraction.control.minimax import robust_gain
    env, agent, _ = pendulum_agent
    config = agent.config
    try:
        agent.config = config.replace(control={"tube": "one_step", "reinit": "always",
                                               "tighten": "safety"})
        agent._gains.clear()
        agent._build_controller()
        before = set(agent._gains)
        run_episode(env, agent, seed=5)
        assert set(agent._gains) == before                 # no step asked a gain
        n, ctl = agent.network.n_neurons, agent.config.control
        used = {md.key[:n]: md for md in agent.mpc.modes_used().values()}
        assert set(used) - before
        agent._build_controller()           # replaced, as for another tube size: cells kept
        summaries = agent.gain_summaries()
        assert set(used) | before <= set(summaries)
        Qg, Rg = np.diag(ctl.gain_q), np.diag(ctl.gain_r)
        for key in list(set(used) - before)[:3]:
            direct = robust_gain(used[key].A, used[key].B, Qg, Rg, ctl.alpha, ctl.gamma)
            assert summaries[key] == direct.summary()
    finally:
        agent.config = config
        agent._gains.clear()
        agent._build_controller()


def test_disturbed_warm_up_runs_draw_in_w_reproducibly_and_change_no_action(pendulum_agent,
                                                                           monkeypatch):
    """The warm-up's extra runs add a disturbance drawn in the tube's W (seeded: the same draws
    twice), and what they cache changes no action: an episode after the disturbed warm-up applies
    the inputs of an episode after the plain one."""
    from agents.abstraction import identify
    env, agent, _ = pendulum_agent
    config = agent.config
    run_model = identify.model_reaches
    draws, actions = [], {}

    def recording(agent_, budget, x0=None, disturbance=None):
        if disturbance is None:
            return run_model(agent_, budget, x0)
        drawn = []
        out = run_model(agent_, budget, x0, lambda t: drawn.append(disturbance(t)) or drawn[-1])
        draws.append(np.array(drawn))
        return out

    monkeypatch.setattr(identify, "model_reaches", recording)
    try:
        for runs in (0, 3, 3):
            agent.config = config.replace(control={"warm_up_runs": runs})
            agent._gains.clear()
            agent._build_controller()
            out = agent.warm_up()
            assert out["disturbed_runs"] == runs and len(out["steps"]) == out["starts"] * (1 + runs)
            actions[runs] = np.asarray(run_episode(env, agent, seed=5).actions)
        assert len(draws) == 2 * 3 * out["starts"]
        w = np.vstack(draws)
        assert np.all(np.abs(w) <= agent.epsilon) and np.all(np.abs(w).max(0) > 0.5 * agent.epsilon)
        for first, second in zip(draws[:len(draws) // 2], draws[len(draws) // 2:]):
            np.testing.assert_array_equal(first, second)        # seeded by the agent's seed
        np.testing.assert_array_equal(actions[0], actions[3])
        agent.config = config.replace(control={"warm_up_runs": -1})
        with pytest.raises(ValueError, match="warm_up_runs"):
            agent.warm_up()
    finally:
        agent.config = config
        agent._build_controller()


def test_resizing_to_the_same_tube_keeps_the_controller(pendulum_agent):
    _, agent, _ = pendulum_agent
    bound = np.asarray(agent.report["disturbance_bound"], float)
    ctrl = agent._controller
    agent.set_disturbance_bound(bound)
    assert agent._controller is ctrl
    try:
        agent.set_disturbance_bound(bound + 0.01)
        assert agent._controller is not ctrl
        assert np.allclose(agent.epsilon, agent.config.error_bound.safety_factor
                           * np.asarray(agent.report["error_heldout"]["max"]) + bound + 0.01)
    finally:
        agent.set_disturbance_bound(bound)


def test_preflight_diagnosis_passes_then_fails_when_eps_exceeds_the_input_authority(pendulum_agent):
    from agents.abstraction.control.status import CERTIFIED
    env, agent, _ = pendulum_agent
    d = agent.report["diagnosis"]
    assert d["certifiable"] and d["reasons"] == [] and set(d["first_step"]) == {"optimal"}
    bound = np.asarray(agent.report["disturbance_bound"], float)
    authority = np.asarray(d["authority"])
    try:
        with pytest.warns(RuntimeWarning, match="no certified tube"):
            agent.set_disturbance_bound(np.array([0.0, 1.5 * authority[1]]))
        bad = agent.report["diagnosis"]
        assert not bad["certifiable"] and bad["epsilon_ratio"][1] > 1
        assert any("input authority in theta_dot" in r for r in bad["reasons"])
        # the controller cannot certify a step: best effort, never an input outside the box
        run_episode(env, agent, seed=5, success_kind="reach_and_hold", max_steps=60)
        log = agent.episode_log()
        assert not any(s["status"] in CERTIFIED for s in log)
        u = np.array([s["u"] for s in log])
        assert np.all(u >= env.action_space.low) and np.all(u <= env.action_space.high)
    finally:
        agent.set_disturbance_bound(bound)
    assert agent.report["diagnosis"]["certifiable"]


def test_closed_loop_refinement_adds_the_visited_transitions_and_relearns():
    """refine_error_bound: measured coverage below the level -> the closed loop's transitions join
    the data, eps is recomputed, and the statement names the mixed law; the round's coverage is
    eps's on exactly those transitions."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", max_episode_steps=40)
    agent = AbstractionAgent(env, preset("pendulum", "quick", samples=400)).learn(seed=1)
    before = agent.samples
    assert agent.report["env_samples"] == before == 400
    history = agent.refine_error_bound(rounds=1, episodes=2, level=1.01)   # unreachable: refits
    assert [h["round"] for h in history] == [0, 1]
    assert history[0]["samples"] == before and history[0]["transitions"] > 0
    assert agent.samples == before + history[0]["transitions"]
    # every measured transition counts as a sample of the system, the last round's too (it is
    # measured only, not refit on)
    assert agent.report["env_samples"] == before + sum(h["transitions"] for h in history) \
        > agent.samples
    assert history[1]["epsilon"] == agent.epsilon.tolist() != history[0]["epsilon"]
    assert "closed-loop" in agent.report["error_bound"]["data"]
    assert agent.report["closed_loop_refinement"] == history
    assert 0.0 <= history[1]["coverage"] <= 1.0
    with pytest.raises(ValueError, match="rounds >= 1"):
        agent.refine_error_bound(rounds=0)


def test_model_validity_ignores_region_faces_and_catches_neuron_facets(pendulum_agent):
    """Crossing a target face keeps the network's affine map (a region face splits cells without
    changing the pattern), so the step's model stays valid; crossing a neuron's hyperplane does
    not."""
    _, agent, _ = pendulum_agent
    nn = agent.network.n_neurons
    cell = agent.complex.locate(np.r_[agent.x_goal, agent.u_ref])
    P, bits = cell.polytope, np.asarray(cell.facet_bits)
    z0 = np.asarray(P.chebyshev_ball()[0], float)
    checked = set()
    for r, bit in enumerate(bits):
        a = P.A[r] / np.linalg.norm(P.A[r])
        z = z0 + ((P.b[r] - P.A[r] @ z0) / np.linalg.norm(P.A[r]) + 1e-4) * a    # across row r
        others = np.delete(np.arange(len(bits)), r)
        inside_d = np.all((z >= agent.complex.lower) & (z <= agent.complex.upper))
        if not np.all(P.A[others] @ z <= P.b[others]) or not inside_d:
            continue
        if bit >= nn:
            assert agent._in_cell(cell.key, z) and np.array_equal(
                agent.network.pattern(z), agent.network.pattern(z0))
            checked.add("region")
        elif bit >= 0:
            assert not agent._in_cell(cell.key, z)
            checked.add("neuron")
    assert "neuron" in checked and ("region" in checked or not np.any(bits >= nn))


def test_a_transcribed_seed_becomes_the_long_nominal_where_it_ends_in_the_target():
    """_transcribed_nominal (tracking="auto"'s last try): a seed by direct transcription on the
    network, re-optimised over the cells, is kept where it ends in the target; the agent then
    tracks it with that horizon, and the record says which guess and tube gave it."""
    env = gymnasium.make("na_envs/InvertedPendulum-v0", w_max=0.05, max_episode_steps=200)
    agent = AbstractionAgent(env, preset("pendulum", "quick", planner="none")).learn(seed=0)
    record = {}
    out = agent._transcribed_nominal(np.asarray(agent.task.initial_state, float), record)
    assert out is not None
    N, gap, s, settings = out
    assert s.ok and agent.task.target.contains(s.x_bar[-1]) and np.isfinite(gap)
    last = record["transcription"][-1]
    assert last["horizon"] == N and last["converged"] and last["refined"][-1]["ends_in_target"]
    assert last["refined"][-1]["tube"] == settings["tube"]
    assert agent.config.control.tracking == "trajectory" and agent.config.trajectory.horizon == N
