"""evaluate.py: bad configuration fails fast; a tiny pendulum run writes the results schema."""
import json
import subprocess
import sys

import numpy as np
import pytest

import evaluate


@pytest.mark.parametrize("argv, message", [
    (["--benchmark", "moon"], "unknown benchmark"),
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--agent", "dqn"], "unknown agent"),
    (["--benchmark", "swingup", "--preset", "paper"], "no 'paper' agent preset for ['swingup']"),
    (["--env-kwargs", '{"initial_state": '], "--env-kwargs must be a JSON object"),
    (["--env-kwargs", "[1, 2]"], "--env-kwargs must be a JSON object, got [1, 2]"),
    (["--benchmark", "vehicle", "--env-kwargs", '{"intial_state": [0, 0, 0]}'],
     "do not fit vehicle"),
    (["--benchmark", "vehicle", "--env-kwargs", '{"initial_state": [9, 0, 0]}'],
     "do not fit vehicle"),
])
def test_bad_configuration_fails_fast(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.parse_args(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--out", str(f)])
    assert "not a folder" in capsys.readouterr().err


def test_help_explains_every_flag():
    out = subprocess.run([sys.executable, "evaluate.py", "--help"], capture_output=True, text=True,
                         check=True).stdout
    for flag in ("--benchmark", "--preset", "--seeds", "--episodes", "--out", "--jobs", "--agent",
                 "--backend", "--address", "--resume"):
        assert flag in out


REQUIRED = ("benchmark", "preset", "seeds", "episodes", "success_rate", "violation_rate",
            "tube_containment_rate", "model_validity_rate", "saturation_rate", "samples", "epsilon",
            "cells", "plan", "timing", "paper", "levels")


def test_pendulum_quick_run_writes_the_schema_and_reaches(tmp_path, monkeypatch):
    # one disturbance level and kind keeps the test short; the full quick preset runs all six
    import agents.suite as suite
    monkeypatch.setattr(suite, "PENDULUM_LEVELS", (0.05,))
    monkeypatch.setattr(suite, "PENDULUM_DISTURBANCES", ("bang_bang",))
    monkeypatch.setitem(suite.BENCHMARKS, "pendulum", suite.Benchmark(
        "pendulum", "na_envs/InvertedPendulum-v0", {"max_episode_steps": 120}, "reach_and_hold",
        suite.PAPER_TABLE_3))
    assert evaluate.main(["--benchmark", "pendulum", "--preset", "quick", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "pendulum" / "results.json").read_text())
    for key in REQUIRED:
        assert key in res, key
    for key in ("data_s", "train_s", "partition_s", "plan_s", "control_step_ms_median",
                "control_step_ms_p99", "total_s"):
        assert key in res["timing"], key
    assert res["success_rate"] == 1.0
    assert res["model_validity_rate"] == 1.0
    # each episode's certified rate, weighted by its steps, is the benchmark's
    eps = res["per_episode"]
    steps = sum(e["steps"] for e in eps)
    assert sum(e["certified_step_rate"] * e["steps"] for e in eps) / steps == \
        pytest.approx(res["certified_step_rate"])
    assert (tmp_path / "pendulum" / "table.md").read_text().startswith("### Table 3")
    for fig in ("fig17_theta_tube.png", "fig18_phase.png", "partition.png", "loss.png"):
        assert (tmp_path / "pendulum" / fig).stat().st_size > 1000, fig


def _seed_out(seed, status, reason, success):
    plan = {"status": status, "reason": reason, "cost": 1.0, "cells": 3, "expanded": 5, "seconds": 0.1}
    timing = {k: 0.0 for k in ("data_s", "train_s", "partition_s", "plan_s", "offline_s")}
    episode = {"seed": 1000 * seed, "success": success, "violation": False, "reached": success,
               "final_in_target": success, "steps": 50, "violation_kinds": [],
               "first_violation_step": None, "first_violation_state": None}
    return {"seed": seed, "episodes": [episode], "logs": [],
            "report": {"timing": timing, "samples": 10, "epsilon": [0.1], "epsilon_bound": "b",
                       "error_heldout": {"max": [0.1]}, "plan": {"planner": "exact", "exact": plan, "bco": None}},
            "cells_built": 4, "plan_cells": 3, "gains": {}}


def test_the_comparison_counts_the_closed_loop_refinement_as_env_samples():
    """The RL comparison's "env samples" of the abstraction agent: its training data and the
    refinement's closed-loop episodes (report["env_samples"]), not the training data alone."""
    out = _seed_out(0, "reached", None, True)
    assert evaluate._comparison_data([out])["samples"] == 10           # no refinement recorded
    out["report"]["env_samples"] = 25
    assert evaluate._comparison_data([out])["samples"] == 25


def test_unreachable_plan_and_learning_errors_are_reported_as_failures_with_reasons():
    seeds = [_seed_out(0, "reached", "ok", True),
             _seed_out(1, "unreachable", "every reachable cell explored", False),
             {"seed": 2, "failed": "TargetInObstacleError: target inside obstacle 0", "variants": {}}]
    res = evaluate.summarise("vehicle", seeds, "quick")
    reasons = [(f["seed"], f["reason"]) for f in res["failures"]]
    assert (1, "exact plan unreachable: every reachable cell explored") in reasons
    assert (1, "target not reached within 50 steps") in reasons       # its episode, too
    assert [r for k, r in reasons if k == 2][0].startswith("TargetInObstacleError")
    assert res["episodes"] == 3 and res["success_rate"] == pytest.approx(1 / 3)
    assert res["plan"]["cost"] == [1.0, None]       # a failed plan has no path cost


def test_the_planning_before_an_episode_is_reported_apart_from_the_control_steps():
    """Episodes with start_ms (the agent's start_episode): its median and max in the timing,
    not in the control step's percentiles; no such entry where no episode has one."""
    outs = [_seed_out(0, "reached", "ok", True), _seed_out(1, "reached", "ok", True)]
    for out, ms in zip(outs, (400.0, 900.0)):
        out["episodes"][0]["start_ms"] = ms
        out["logs"] = [[{"solve_ms": 5.0, "in_tube": True, "model_valid": True, "saturated": False,
                         "status": "optimal", "certified": True, "reinitialised": True}]]
    res = evaluate.summarise("vehicle", outs, "quick")
    t = res["timing"]
    assert t["episode_start_ms_median"] == 650.0 and t["episode_start_ms_max"] == 900.0
    assert t["control_step_ms_p99"] == 5.0
    rows = dict((r[0], r[1]) for r in evaluate._rates_rows(res))
    assert rows["episode_start_ms_max"] == 900.0
    assert "episode_start_ms_max" not in evaluate.summarise(
        "vehicle", [_seed_out(0, "reached", "ok", True)], "quick")["timing"]


def test_failed_bco_is_reported_as_failed_not_as_a_cost():
    """planner="bco" whose Alg. 1 walk stalls: a failure with its reason, no cost, status shown in
    the table, though the exact plan reached."""
    out = _seed_out(0, "reached", "ok", True)
    stalled = {"status": "stalled", "reason": "stalled at 0101", "cost": float("inf"), "cells": 7,
               "expanded": 6, "seconds": 0.1}
    out["report"]["plan"].update(planner="bco", bco=stalled, active=stalled)
    res = evaluate.summarise("vehicle", [out], "quick")
    assert res["failures"] == [{"seed": 0, "reason": "bco plan stalled: stalled at 0101"}]
    assert res["plan"]["status"] == ["stalled"] and res["plan"]["cost"] == [None]
    assert res["plan"]["bco_cost"] == [None] and res["plan"]["exact_cost"] == [1.0]
    rows = dict((r[0], r[1]) for r in evaluate._rates_rows(res))
    assert rows["plan BCO Alg. 1 (cost; status) [active]"] == "no path (stalled)"


def test_no_plan_is_no_failure():
    """planner="none" (tracking that follows no cell path): not a plan failure, status "not planned"."""
    unplanned = _seed_out(1, "reached", "", True)
    unplanned["report"]["plan"] = {"planner": "none", "exact": None, "bco": None}
    unplanned["plan_cells"] = None
    res = evaluate.summarise("parking", [unplanned, _seed_out(2, "budget exhausted", "no target", True)],
                             "quick")
    assert [f["seed"] for f in res["failures"]] == [2]
    assert res["plan"]["status"] == ["not planned", "budget exhausted"]
    # no plan, and a budget-exhausted plan: neither has a path cost
    assert res["plan"]["cost"] == [None, None] and res["cells"]["on_plan"] == 3.0


def test_env_kwargs_reach_every_environment_and_the_results(tmp_path):
    """--env-kwargs: the episodes start where the override says, and results.json records it;
    the RL baselines get them in their config (so their own cached models)."""
    start = [-2.0, 0.5, 0.2]
    kw = json.dumps({"initial_state": start})
    assert evaluate.main(["--benchmark", "vehicle", "--preset", "quick", "--no-figures", "--jobs",
                          "1", "--out", str(tmp_path), "--env-kwargs", kw]) == 0
    res = json.loads((tmp_path / "vehicle" / "results.json").read_text())
    assert res["env_kwargs"] == {"initial_state": start}
    assert res["per_episode"][0]["initial_state"] == start
    assert evaluate.benchmark_of("vehicle", {"initial_state": start}).env_kwargs["initial_state"] == start
    assert evaluate._baseline_budget("vehicle", "sac", "default", 0, {}) == "default"
    config = evaluate._baseline_budget("vehicle", "sac", "default", 0, {"initial_state": start})
    from agents.baselines import baseline_config
    plain = baseline_config("vehicle", "sac", "default", 0)
    assert config.env_kwargs["initial_state"] == start and config.hash != plain.hash


def test_every_failed_episode_is_in_failures_with_when_and_where():
    ok = _seed_out(0, "reached", "ok", True)
    crash = _seed_out(1, "reached", "ok", False)
    crash["episodes"][0].update(violation=True, violation_kinds=["out_of_domain"], steps=31,
                                first_violation_step=31, first_violation_state=[2.6, 0.1, 0.2])
    hold = _seed_out(2, "reached", "ok", False)
    hold["episodes"][0].update(reached=True, final_in_target=False)
    res = evaluate.summarise("vehicle", [ok, crash, hold], "quick")
    by_seed = {f["seed"]: f for f in res["failures"]}
    assert set(by_seed) == {1, 2}
    assert by_seed[1]["step"] == 31 and by_seed[1]["state"] == [2.6, 0.1, 0.2]
    assert "out_of_domain" in by_seed[1]["reason"] and "step 31" in by_seed[1]["reason"]
    assert by_seed[1]["episode_seed"] == 1000
    assert "not in it at the end" in by_seed[2]["reason"]


def test_uncertified_and_fallback_steps_are_not_counted_as_certified():
    statuses = ["optimal", "short_horizon", "relaxed", "uncertified", "best_effort",
                "fallback_shifted", "fallback_gain", "fallback_hold"]
    log = [{"status": st, "in_tube": True, "model_valid": True, "saturated": False,
            "reinitialised": False, "solve_ms": 1.0} for st in statuses]
    rates = evaluate._step_rates([log])
    assert rates["certified_step_rate"] == pytest.approx(1 / 8)
    assert rates["uncertified_step_rate"] == pytest.approx(4 / 8)
    assert rates["best_effort_rate"] == pytest.approx(1 / 8)
    assert rates["qp_fallback_rate"] == pytest.approx(3 / 8)


def test_agent_config_overrides_reach_the_units_and_bad_keys_are_named(capsys):
    import evaluate

    args = evaluate.parse_args(["--benchmark", "vehicle", "--agent-config",
                                '{"control": {"tighten": "safety", "horizon": 20}}'])
    control = evaluate.sweep_units(args)[0].config["agent_config"]["control"]
    assert control["tighten"] == "safety" and control["horizon"] == 20
    for bad in ('{"control": {"horizn": 3}}', '[1, 2]', '{oops'):
        with pytest.raises(SystemExit):
            evaluate.parse_args(["--benchmark", "vehicle", "--agent-config", bad])
    assert "horizn" in capsys.readouterr().err


def test_a_hold_that_leaves_the_target_and_returns_succeeds_but_its_hold_rate_says_so():
    """Success of a hold task looks at the last step; ``hold_rate`` counts the steps in the
    target after it was first reached (the reaching step excluded), and ``summarise`` reports
    its mean and the episodes that left the target after reaching it."""
    from types import SimpleNamespace

    from agents.evaluation import run_episode

    inside = [False, False, True, True, False, True, True]

    class Scripted:
        unwrapped = SimpleNamespace(task=SimpleNamespace(dt=0.1))

        def reset(self, seed=None, options=None):
            self.t = 0
            return np.zeros(1), {}

        def step(self, action):
            self.t += 1
            return np.zeros(1), 0.0, False, self.t == len(inside), {"is_success": inside[self.t - 1]}

    agent = SimpleNamespace(predict=lambda obs, **kw: (np.zeros(1), None))
    hold = run_episode(Scripted(), agent, seed=0, success_kind="reach_and_hold")
    assert hold.success and hold.time_to_target_s == pytest.approx(0.3)
    assert hold.hold_rate == pytest.approx(3 / 4) and hold.summary()["hold_rate"] == hold.hold_rate
    assert run_episode(Scripted(), agent, seed=0, success_kind="reach").hold_rate is None
    kept, left = _seed_out(0, "reached", "ok", True), _seed_out(1, "reached", "ok", True)
    kept["episodes"][0]["hold_rate"], left["episodes"][0]["hold_rate"] = 1.0, 0.5
    res = evaluate.summarise("leg", [kept, left], "quick")
    assert res["hold_rate"] == pytest.approx(0.75) and res["episodes_leaving_target"] == 1
    assert "hold_rate" not in evaluate.summarise("vehicle", [_seed_out(0, "reached", "ok", True)],
                                                 "quick")
