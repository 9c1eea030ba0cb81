"""From per-seed outputs to results: rates, failures, gains, the diagnosis and the tables.

``evaluate.py`` runs the units (learn + episodes per seed); what they return is plain data
(JSON-able), and this module turns it into a benchmark's ``results.json`` entries
(``summarise``), its per-step rates (``_step_rates``: model validity, tube containment,
certified / uncertified / best-effort / fallback steps), the real-minus-nominal error statistics
(Tables 1-2), every failed episode with its step, state and reason, and the Markdown/CSV tables.
"""
from __future__ import annotations

import csv

import numpy as np

from agents.abstraction.control.status import CERTIFIED, UNCERTIFIED
from agents.abstraction.model.error_bound import coverage


def _step_rates(logs):
    steps = [s for log in logs for s in log]
    if not steps:
        return {}
    tube = [s["in_tube"] for s in steps if s["in_tube"] is not None]
    return {
        "steps": len(steps),
        "model_validity_rate": float(np.mean([s["model_valid"] for s in steps])),
        "tube_containment_rate": float(np.mean(tube)) if tube else None,
        "saturation_rate": float(np.mean([s["saturated"] for s in steps])),
        "qp_fallback_rate": float(np.mean([s["status"].startswith("fallback") for s in steps])),
        # per-step certification (agents.abstraction.control.status): solved as posed with the
        # scheme's tube / a nominal that is not certified / best effort (part of uncertified)
        "certified_step_rate": float(np.mean([s.get("certified", s["status"] in CERTIFIED)
                                              for s in steps])),
        "uncertified_step_rate": float(np.mean([s["status"] in UNCERTIFIED for s in steps])),
        "best_effort_rate": float(np.mean([s["status"] == "best_effort" for s in steps])),
        "reinit_rate": float(np.mean([s["reinitialised"] for s in steps])),
        "control_step_ms_median": float(np.median([s["solve_ms"] for s in steps])),
        "control_step_ms_p99": float(np.percentile([s["solve_ms"] for s in steps], 99)),
    }


def _hold_rates(episodes) -> dict:
    """``hold_rate``: the episodes' ``hold_rate`` (``agents.evaluation``) averaged over the
    episodes that reached the target; ``episodes_leaving_target``: how many of them had the
    state outside the target at some step after reaching it. Empty for reach tasks."""
    rates = [e["hold_rate"] for e in episodes if e.get("hold_rate") is not None]
    return {"hold_rate": float(np.mean(rates)),
            "episodes_leaving_target": int(sum(r < 1.0 for r in rates))} if rates else {}


def _start_times(episodes) -> dict:
    """The planning before an episode's first step (``AbstractionAgent.start_episode``, with the
    system at rest in its initial state), median and max over the episodes in ms; none where
    the agent plans nothing then (it is then part of the first step)."""
    ms = [e["start_ms"] for e in episodes if e.get("start_ms") is not None]
    return {"episode_start_ms_median": float(np.median(ms)),
            "episode_start_ms_max": float(np.max(ms))} if ms else {}


def _errors(logs, transform=None):
    """Real minus nominal per step: x_k - x_bar_k, where x_bar_k is the nominal state the
    controller predicted for step k at step k-1 (before any re-initialisation; the first step of
    an episode has none). Optionally mapped, e.g. to joint angles."""
    rows = []
    for log in logs:
        for s in log:
            if s.get("x_pred") is None:
                continue
            x, xb = np.asarray(s["x"]), np.asarray(s["x_pred"])
            rows.append(transform(x) - transform(xb) if transform else x - xb)
    return np.array(rows)


def _error_stats(err, names, scale=1.0):
    if err.size == 0:
        return {}
    return {n: {"max": float(np.abs(err[:, i]).max() * scale), "var": float(np.var(err[:, i] * scale)),
                "mean": float(np.abs(err[:, i]).mean() * scale)} for i, n in enumerate(names)}


def _closed_loop_error(agent, records):
    """eps's coverage on the transitions the closed loop visited: per step, whether the real next
    state lay within eps of the network's prediction at the applied (x, u) in every dimension,
    and the largest error per dimension (DESIGN.md: the closed loop does not visit the sampling
    law, so the held-out statement need not hold there)."""
    X = [r.states[:-1] for r in records if len(r.actions)]
    if not X:
        return {"n": 0, "coverage": None, "max": None}
    X = np.vstack(X)
    U = np.vstack([r.actions for r in records if len(r.actions)])
    Xn = np.vstack([r.states[1:] for r in records if len(r.actions)])
    cov, worst = coverage(agent.network, agent.epsilon, X, U, Xn)
    return {"n": int(np.all(np.isfinite(Xn), axis=1).sum()), "coverage": cov,
            "max": None if worst is None else worst.tolist()}


def summarise(benchmark, seeds_out, preset_name, extra=None):
    from agents.suite import get_benchmark

    bench = get_benchmark(benchmark)
    eps = [e for s in seeds_out for e in s.get("episodes", [])]
    logs = [l for s in seeds_out for l in s.get("logs", [])]
    failures = [{"seed": s["seed"], "reason": s["failed"]} for s in seeds_out if "failed" in s]
    ok = [s for s in seeds_out if "failed" not in s]
    # a plan that did not reach a target cell: its episodes run (and fail); the reason is reported
    # (planner="none" makes no plan: nothing to report)
    plans = [s["report"]["plan"] for s in ok]
    on_plan = [s["plan_cells"] for s in ok if s["plan_cells"] is not None]
    failures += [{"seed": s["seed"], "reason": "{planner} plan {status}: {reason}".format(
                      planner=p["planner"], **_active(p))}
                 for s, p in zip(ok, plans) if _active(p) is not None and _active(p)["status"] != "reached"]
    failures += [_episode_failure(s["seed"], e) for s in ok for e in s.get("episodes", [])
                 if not e["success"]]
    diagnoses = [{"seed": s["seed"], **(s.get("diagnosis") or s["report"].get("diagnosis") or {})}
                 for s in ok]
    timing_keys = ("data_s", "train_s", "partition_s", "plan_s", "gains_s", "trajectory_s", "offline_s")
    timing = {k: float(np.mean([s["report"]["timing"].get(k, np.nan) for s in ok]))
              for k in timing_keys if any(k in s["report"]["timing"] for s in ok)}
    rates = _step_rates(logs)
    res = {
        "benchmark": benchmark, "preset": preset_name, "seeds": len(seeds_out),
        "episodes": len(eps) + sum("failed" in s for s in seeds_out),
        "success_rate": float(np.mean([e["success"] for e in eps]
                                      + [False] * sum("failed" in s for s in seeds_out)))
        if eps or failures else 0.0,
        "violation_rate": float(np.mean([e["violation"] for e in eps])) if eps else None,
        # hold tasks: steps in the target after it was first reached, over all such steps, and
        # the episodes that left it after reaching it (success looks at the last step only)
        **_hold_rates(eps),
        "failures": failures,
        **rates,
        "samples": ok[0]["report"]["samples"] if ok else None,
        # the training data and, with the closed-loop refinement, the episodes it measured on
        "env_samples": ok[0]["report"].get("env_samples") if ok else None,
        "epsilon": {"per_state_dim": np.mean([s["report"]["epsilon"] for s in ok], 0).tolist() if ok else None,
                    "bound": ok[0]["report"]["epsilon_bound"] if ok else None},
        "model_error_heldout": {"max": np.max([s["report"]["error_heldout"]["max"] for s in ok], 0).tolist()
                                if ok else None},
        "cells": {"built": float(np.mean([s["cells_built"] for s in ok])) if ok else None,
                  "on_plan": float(np.mean(on_plan)) if on_plan else None},
        # costs of failed plans are None (inf in the agent's report): a failure is no path cost
        "plan": {"planner": plans[0]["planner"] if ok else None,
                 "cost": [_plan_cost(_active(p)) for p in plans],
                 "status": [(_active(p) or {}).get("status", "not planned") for p in plans],
                 **{f"{name}_{what}": [(_plan_cost(p.get(name)) if what == "cost"
                                        else (p.get(name) or {}).get("status", "not planned"))
                                       for p in plans]
                    for name in ("exact", "bco", "bco_guided") for what in ("cost", "status")}},
        "timing": {**timing,
                   "control_step_ms_median": rates.get("control_step_ms_median"),
                   "control_step_ms_p99": rates.get("control_step_ms_p99"),
                   **_start_times(eps)},
        "gain_sources": sorted({g["source"] for s in ok for g in s["gains"].values()}),
        "gains": _gain_report(ok),
        "diagnosis": {"certifiable_seeds": sum(bool(d.get("certifiable")) for d in diagnoses),
                      "seeds": len(diagnoses), "per_seed": diagnoses},
        "error_bound": ok[0]["report"].get("error_bound") if ok else None,
        "epsilon_closed_loop": _coverage([s.get("closed_loop_error") for s in ok]),
        "per_episode": eps,
        "paper": bench.paper_table,
    }
    if extra:
        res.update(extra)
    return res


def _active(p):
    """The report of the plan the controller follows (report["plan"]["active"]; older reports:
    bco, else exact)."""
    return p.get("active") if "active" in p else (p.get("bco") or p.get("exact"))


def _plan_cost(p):
    """A reached plan's cost, else None (a failed plan has no path cost)."""
    if not p or p.get("status") != "reached":
        return None
    c = p.get("cost")
    return float(c) if c is not None and np.isfinite(float(c)) else None


def _episode_failure(seed, e):
    """A failed episode's record for ``failures``: when, where and what went wrong."""
    out = {"seed": seed, "episode_seed": e["seed"], "step": e.get("first_violation_step"),
           "state": e.get("first_violation_state")}
    if e["violation"]:
        state = ", ".join(f"{v:.4g}" for v in out["state"] or [])
        out["reason"] = (f"violation ({', '.join(e['violation_kinds'])}) at step "
                         f"{out['step']}, state [{state}]")
    elif not e["reached"]:
        out["step"], out["reason"] = e["steps"], f"target not reached within {e['steps']} steps"
    else:
        out["step"], out["reason"] = e["steps"], "reached the target but not in it at the end"
    return out


def _coverage(parts):
    """Closed-loop coverage of eps pooled over seeds (``_closed_loop_error``)."""
    parts = [p for p in parts if p and p["n"]]
    n = sum(p["n"] for p in parts)
    if not n:
        return {"n": 0, "coverage": None, "max": None}
    return {"n": n, "coverage": sum(p["coverage"] * p["n"] for p in parts) / n,
            "max": np.max([p["max"] for p in parts], axis=0).tolist()}


def _gain_report(seeds_ok):
    """Per seed and cell (neuron pattern) the error gain's summary (minimax.RobustGain.summary),
    with the counts per source and the largest rho(A - B K) per source."""
    cells = [g for s in seeds_ok for g in s["gains"].values()]
    sources = sorted({g["source"] for g in cells})
    return {"count": {src: sum(g["source"] == src for g in cells) for src in sources},
            "rho_max": {src: max(g["rho"] for g in cells if g["source"] == src) for src in sources},
            "per_seed": {str(s["seed"]): s["gains"] for s in seeds_ok}}


def _write_table(out_dir, title, header, rows):
    md = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    (out_dir / "table.md").write_text("\n".join(md) + "\n")
    with open(out_dir / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return "\n".join(md)


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _rates_rows(res):
    hold = ("hold_rate", "episodes_leaving_target") if "hold_rate" in res else ()   # hold tasks
    keys = ("success_rate", "violation_rate", *hold, "tube_containment_rate",
            "model_validity_rate", "certified_step_rate", "uncertified_step_rate",
            "best_effort_rate", "saturation_rate", "qp_fallback_rate")
    rows = [[k, res.get(k)] for k in keys]
    d = res["diagnosis"]
    rows += [["pre-flight: certifiable seeds", f"{d['certifiable_seeds']}/{d['seeds']}"]]
    rows += [["eps coverage, closed loop", res["epsilon_closed_loop"]["coverage"]]]
    rows += [["gains (cells per source)", ", ".join(f"{k} {v}" for k, v in res["gains"]["count"].items())]]
    t = res["timing"]
    rows += [[k, t.get(k)] for k in ("data_s", "train_s", "partition_s", "plan_s", "gains_s",
                                     "trajectory_s", "control_step_ms_median", "control_step_ms_p99",
                                     "episode_start_ms_median", "episode_start_ms_max")
             if k in t]
    plan = res.get("plan") or {}
    for name, label in (("exact", "plan A* (cost; status)"), ("bco", "plan BCO Alg. 1 (cost; status)"),
                        ("bco_guided", "plan guided BCO (cost; status)")):
        if plan.get(f"{name}_status") and any(v != "not planned" for v in plan[f"{name}_status"]):
            rows.append([label + (" [active]" if plan.get("planner") == name else ""),
                         "; ".join(f"{_fmt(c) if c is not None else 'no path'} ({st})"
                                   for c, st in zip(plan[f"{name}_cost"], plan[f"{name}_status"]))])
    rows += [["cells built (mean)", res["cells"]["built"]], ["cells on plan (mean)", res["cells"]["on_plan"]],
             ["training samples", res["samples"]],
             ["env samples (training + closed-loop refinement)", res.get("env_samples")],
             ["epsilon", res["epsilon"]["per_state_dim"]]]
    return rows


def _append_rates(out_dir, res):
    rows = _rates_rows(res)
    md = ["| quantity | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in rows]
    reasons = sorted({r for p in res["diagnosis"]["per_seed"] for r in p.get("reasons", [])})
    if reasons:
        md += ["", "Pre-flight diagnosis (not certifiable): " + "; ".join(reasons)]
    if res["failures"]:
        md += ["", "Failures: " + "; ".join(f"seed {f['seed']}: {f['reason']}" for f in res["failures"])]
    with open(out_dir / "table.md", "a") as f:
        f.write("\n" + "\n".join(md) + "\n")
    with open(out_dir / "table.csv", "a", newline="") as f:
        csv.writer(f).writerows(rows)
    return "\n".join(md)
