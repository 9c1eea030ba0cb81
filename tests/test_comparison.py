"""The comparison table and the learning-curve figure."""
import csv
import json

import gymnasium as gym
import numpy as np
import pytest

import na_envs  # noqa: F401
from agents.comparison import (COLUMNS, comparison_markdown, comparison_rows,
                               plot_learning_curves, write_comparison)
from agents.evaluation import run_episode
from agents.suite import BENCHMARKS


def summary(seed, success, violation=False, vsteps=0, ttt=None, effort=1.0, ret=0.0, ms=0.5):
    return {"seed": seed, "success": success, "violation": violation, "violation_steps": vsteps,
            "time_to_target_s": ttt, "control_effort": effort, "return": ret,
            "controller_ms_median": ms}


class Hold:
    """A constant-torque agent (SB3 predict signature)."""

    def __init__(self, u):
        self.u = np.asarray(u, float)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.u, state


def test_rows_aggregate_the_episodes():
    results = {
        "a": [summary(0, True, ttt=1.0, effort=2.0, ret=10.0, ms=0.1),
              summary(0, False, True, 3, None, 4.0, 0.0, 0.3),
              summary(1, True, ttt=2.0, effort=6.0, ret=4.0, ms=0.2),
              summary(1, False, True, 1, None, 0.0, 2.0, 0.4)],
        "b": [summary(0, False, ret=-1.0), summary(1, False, ret=-3.0)],
    }
    rows = comparison_rows(results, {"a": 12.5, "b": 3.0}, {"a": 1000, "b": 5000})
    assert [r["agent"] for r in rows] == ["a", "b"]
    a, b = rows
    assert a["episodes"] == 4 and a["success_rate"] == 0.5 and a["failure_rate"] == 0.5
    assert a["violation_steps"] == 1.0
    assert a["time_to_target_s"] == pytest.approx(1.5)     # mean over successful episodes only
    assert a["control_effort"] == pytest.approx(3.0)
    # per-seed mean returns 5 and 3 -> mean 4, std 1 (over seeds, not episodes)
    assert a["return_mean"] == pytest.approx(4.0) and a["return_std"] == pytest.approx(1.0)
    assert a["controller_ms"] == pytest.approx(0.25)
    assert a["offline_s"] == 12.5 and a["samples"] == 1000
    assert b["time_to_target_s"] is None and b["success_rate"] == 0.0
    assert b["return_mean"] == pytest.approx(-2.0) and b["return_std"] == pytest.approx(1.0)


def test_table_from_real_records_has_every_column_filled(tmp_path):
    bench = BENCHMARKS["pendulum"]
    env = gym.make(bench.env_id, **bench.env_kwargs)
    results = {}
    for name, u in (("hold", [-0.17]), ("push", [0.5]), ("zero", [0.0])):
        results[name] = [run_episode(env, Hold(u), seed=s, success_kind=bench.success_kind,
                                     max_steps=30) for s in (0, 1)]
    env.close()
    offline = {"hold": 0.0, "push": 1.0, "zero": 2.0}
    samples = {"hold": 0, "push": 10, "zero": 20}
    rows = comparison_rows(results, offline, samples)
    assert [r["agent"] for r in rows] == list(results)
    for r in rows:
        assert set(r) == set(COLUMNS)
        for c in COLUMNS:
            assert r[c] is not None or (c == "time_to_target_s" and r["success_rate"] == 0)
        assert r["controller_ms"] > 0 and r["episodes"] == 2
    # in 0.3 s the pushed pendulum leaves the domain (violation), the unforced one does not
    by = {r["agent"]: r for r in rows}
    assert by["push"]["failure_rate"] == 1.0 and by["zero"]["failure_rate"] == 0.0
    assert by["push"]["control_effort"] > 0 and by["zero"]["control_effort"] == 0
    # the records and their summaries give the same row (controller time pooled vs median)
    rows2 = comparison_rows({k: [e.summary() for e in v] for k, v in results.items()},
                            offline, samples)
    for r1, r2 in zip(rows, rows2):
        assert {k: v for k, v in r1.items() if k != "controller_ms"} == \
               {k: v for k, v in r2.items() if k != "controller_ms"}

    paths = write_comparison(rows, tmp_path, title="pendulum")
    with open(paths["csv"]) as f:
        table = list(csv.reader(f))
    assert table[0] == list(COLUMNS) and len(table) == 1 + len(results)
    assert all(cell != "" for line in table for cell in line)
    md = open(paths["md"]).read().splitlines()
    body = [ln for ln in md if ln.startswith("| ") and not ln.startswith("| agent")]
    assert len(body) == len(results)
    assert all("|  |" not in ln and "None" not in ln for ln in body)
    payload = json.load(open(paths["json"]))
    assert [r["agent"] for r in payload["rows"]] == list(results)
    assert payload["rows"][0]["samples"] == 0


def test_undefined_time_to_target_is_na():
    rows = comparison_rows({"x": [summary(0, False)]}, {"x": 1.0}, {"x": 1})
    md = comparison_markdown(rows)
    assert "n/a" in md.splitlines()[-1]


@pytest.mark.parametrize("results, offline, samples", [
    ({}, {}, {}),
    ({"x": []}, {"x": 1.0}, {"x": 1}),
    ({"x": [summary(0, True)]}, {}, {"x": 1}),
    ({"x": [summary(0, True)]}, {"x": 1.0}, {}),
    ({"x": [{"seed": 0}]}, {"x": 1.0}, {"x": 1}),
])
def test_bad_input_raises_value_error(results, offline, samples):
    with pytest.raises(ValueError):
        comparison_rows(results, offline, samples)


def test_learning_curve_figure(tmp_path):
    curve = [{"samples": s, "success_rate": min(1.0, s / 4000), "violation_rate": 0.1}
             for s in (500, 1000, 2000, 4000)]
    seeds = [curve, [dict(p, success_rate=0.0) for p in curve]]
    path = plot_learning_curves({"sac": curve, "ppo": seeds}, 1000, tmp_path / "lc.png",
                                abstraction_point={"success_rate": 1.0, "violation_rate": 0.0})
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    with pytest.raises(ValueError):
        plot_learning_curves({}, None, tmp_path / "x.png")
