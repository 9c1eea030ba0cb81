"""The comparison table (one row per agent) and the learning-curve figure of the RL baselines.

Every agent is evaluated by the shared loop ``agents.evaluation.run_episode`` on the same
initial states and seeds; this module only aggregates the episode records. Columns (issue 7):

=========================  ===================================================================
``success_rate``           fraction of episodes with ``success`` (task-kind definition)
``failure_rate``           fraction of episodes with any constraint violation
``violation_steps``        mean number of violating steps per episode
``time_to_target_s``       mean over *successful* episodes of the first entry time; undefined
                           (``None``, "n/a" in the table) when no episode succeeded
``control_effort``         mean over episodes of sum_k ||u_k||^2 (applied inputs)
``return_mean/std``        mean and std over seeds of the per-seed mean return (std over
                           episodes when all episodes share one seed)
``controller_ms``          median controller time per step (ms), pooled over all steps
``offline_s``              offline time: training (RL) or abstraction build (s)
``samples``                environment samples (transitions) used offline
=========================  ===================================================================

Rows hold ``None`` only where a value is undefined; the Markdown and CSV writers render it as
"n/a", the JSON writer as ``null``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

COLUMNS = ("agent", "episodes", "success_rate", "failure_rate", "violation_steps",
           "time_to_target_s", "control_effort", "return_mean", "return_std", "controller_ms",
           "offline_s", "samples")

HEADERS = {
    "agent": "agent", "episodes": "episodes", "success_rate": "success rate",
    "failure_rate": "failure rate", "violation_steps": "violation steps / episode",
    "time_to_target_s": "time to target (s)", "control_effort": "control effort (sum u^2)",
    "return": "return (mean ± std over seeds)", "controller_ms": "controller ms / step (median)",
    "offline_s": "offline time (s)", "samples": "env samples",
}


def _as_summary(record) -> tuple[dict, list | None]:
    """(summary dict, per-step controller ms or None) of an EpisodeRecord or its summary()."""
    if hasattr(record, "summary"):
        return record.summary(), list(getattr(record, "controller_ms", []) or [])
    if isinstance(record, dict):
        return record, record.get("controller_ms") if isinstance(record.get("controller_ms"), list) else None
    raise ValueError(f"expected an EpisodeRecord or its summary() dict, got {type(record).__name__}")


def _required(summary: dict, key: str, agent: str):
    if key not in summary:
        raise ValueError(f"episode summary of agent {agent!r} lacks {key!r}")
    return summary[key]


def comparison_row(agent: str, records, offline_s: float, samples: int) -> dict:
    """One row of the table from the agent's episode records (or their summaries)."""
    if not records:
        raise ValueError(f"agent {agent!r} has no episode records")
    if offline_s is None or samples is None:
        raise ValueError(f"agent {agent!r} needs an offline time and a sample count, got "
                         f"offline={offline_s!r}, samples={samples!r}")
    summaries, step_ms, episode_ms = [], [], []
    for r in records:
        s, ms = _as_summary(r)
        summaries.append(s)
        if ms:
            step_ms.extend(float(v) for v in ms)
        elif s.get("controller_ms_median") is not None:
            episode_ms.append(float(s["controller_ms_median"]))
    success = np.array([bool(_required(s, "success", agent)) for s in summaries])
    violation = np.array([bool(_required(s, "violation", agent)) for s in summaries])
    vsteps = np.array([float(_required(s, "violation_steps", agent)) for s in summaries])
    effort = np.array([float(_required(s, "control_effort", agent)) for s in summaries])
    returns = np.array([float(_required(s, "return", agent)) for s in summaries])
    seeds = [s.get("seed") for s in summaries]
    ttt = [s.get("time_to_target_s") for s, ok in zip(summaries, success) if ok]
    ttt = [float(t) for t in ttt if t is not None]
    by_seed = {}
    for sd, ret in zip(seeds, returns):
        by_seed.setdefault(sd, []).append(ret)
    seed_means = np.array([np.mean(v) for v in by_seed.values()])
    ret_std = float(np.std(seed_means)) if len(seed_means) > 1 else float(np.std(returns))
    if step_ms:
        ctrl = float(np.median(step_ms))
    elif episode_ms:
        ctrl = float(np.median(episode_ms))
    else:
        raise ValueError(f"agent {agent!r}: no controller timings in its records")
    return {
        "agent": str(agent), "episodes": int(len(summaries)),
        "success_rate": float(success.mean()), "failure_rate": float(violation.mean()),
        "violation_steps": float(vsteps.mean()),
        "time_to_target_s": float(np.mean(ttt)) if ttt else None,
        "control_effort": float(effort.mean()),
        "return_mean": float(seed_means.mean()), "return_std": ret_std,
        "controller_ms": ctrl, "offline_s": float(offline_s), "samples": int(samples),
    }


def comparison_rows(results: dict, offline: dict, samples: dict) -> list[dict]:
    """One row per agent (in the order of ``results``): see the module docstring for columns.

    ``results``: agent name -> list of EpisodeRecords or their ``summary()`` dicts;
    ``offline``: agent name -> offline seconds; ``samples``: agent name -> environment samples.
    """
    if not results:
        raise ValueError("results is empty: no agent to compare")
    rows = []
    for name, records in results.items():
        if name not in offline or name not in samples:
            raise ValueError(f"agent {name!r} is missing from offline={sorted(offline)} or "
                             f"samples={sorted(samples)}")
        rows.append(comparison_row(name, records, offline[name], samples[name]))
    return rows


def _fmt(value, digits=3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 10 ** -digits):
            return f"{v:.{digits}g}"
        return f"{v:.{digits}f}"
    return str(value)


def _display(row: dict) -> list[str]:
    """The table cells of a row (return as "mean ± std")."""
    cells = []
    for key in HEADERS:
        if key == "return":
            cells.append(f"{row['return_mean']:.2f} ± {row['return_std']:.2f}")
        elif key in ("offline_s",):
            cells.append(_fmt(row[key], 1))
        else:
            cells.append(_fmt(row[key]))
    return cells


def comparison_markdown(rows: list[dict], title: str | None = None) -> str:
    """The table as Markdown ("n/a" where a value is undefined)."""
    lines = [f"## {title}", ""] if title else []
    lines.append("| " + " | ".join(HEADERS.values()) + " |")
    lines.append("|" + "|".join("---" for _ in HEADERS) + "|")
    for row in rows:
        lines.append("| " + " | ".join(_display(row)) + " |")
    return "\n".join(lines) + "\n"


def write_comparison(rows: list[dict], out_dir, title: str | None = None) -> dict:
    """Write ``comparison.md``, ``comparison.csv`` and ``comparison.json`` into ``out_dir``.

    CSV has one column per entry of :data:`COLUMNS` ("n/a" for undefined values); JSON holds the
    rows as numbers (``null`` for undefined). Returns {"md": path, "csv": path, "json": path}.
    """
    if not rows:
        raise ValueError("no rows to write")
    missing = [(r.get("agent"), c) for r in rows for c in COLUMNS if c not in r]
    if missing:
        raise ValueError(f"rows lack columns: {missing}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "comparison.md", "csv": out / "comparison.csv",
             "json": out / "comparison.json"}
    paths["md"].write_text(comparison_markdown(rows, title))
    with open(paths["csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow(["n/a" if r[c] is None else r[c] for c in COLUMNS])
    payload = {"title": title, "columns": list(COLUMNS),
               "rows": [{c: r[c] for c in COLUMNS} for r in rows]}
    paths["json"].write_text(json.dumps(payload, indent=2))
    return {k: str(v) for k, v in paths.items()}


def plot_learning_curves(curves: dict, abstraction_samples, path, abstraction_point=None,
                         title: str | None = None) -> str:
    """Success and violation rate vs environment samples, one line per RL agent.

    ``curves``: agent name -> list of points {samples, success_rate, violation_rate} (one run) or
    a list of such lists (one per seed; drawn as thin lines with their mean). The abstraction
    agent's sample count is a vertical dashed line (``None``: no line); ``abstraction_point``
    ({success_rate, violation_rate}) optionally marks its result there. Returns the path.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not curves:
        raise ValueError("curves is empty: no learning curve to plot")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    keys = (("success_rate", "success rate"), ("violation_rate", "violation rate"))
    all_x = []
    for i, (name, runs) in enumerate(curves.items()):
        if runs and isinstance(runs[0], dict):
            runs = [runs]
        runs = [r for r in runs if r]
        if not runs:
            raise ValueError(f"agent {name!r} has an empty learning curve")
        colour = f"C{i}"
        for ax, (key, _) in zip(axes, keys):
            for run in runs:
                x = [p["samples"] for p in run]
                y = [p[key] for p in run]
                all_x.extend(x)
                ax.plot(x, y, color=colour, alpha=0.35 if len(runs) > 1 else 1.0,
                        lw=1, marker="o" if len(runs) == 1 else None, ms=3,
                        label=name if len(runs) == 1 else None)
            if len(runs) > 1:
                xs = sorted({p["samples"] for run in runs for p in run})
                mean = [np.mean([np.interp(x, [p["samples"] for p in run], [p[key] for p in run])
                                 for run in runs]) for x in xs]
                ax.plot(xs, mean, color=colour, lw=2, label=f"{name} (mean of {len(runs)})")
    for ax, (key, label) in zip(axes, keys):
        if abstraction_samples is not None:
            ax.axvline(float(abstraction_samples), color="k", ls="--", lw=1,
                       label=f"abstraction agent ({int(abstraction_samples)} samples)")
            if abstraction_point is not None and key in abstraction_point:
                ax.plot([float(abstraction_samples)], [abstraction_point[key]], "k*", ms=10)
        ax.set_ylabel(label)
        ax.set_xlabel("environment samples")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    xs = all_x + ([float(abstraction_samples)] if abstraction_samples is not None else [])
    if xs and min(xs) > 0 and max(xs) / min(xs) > 20:
        for ax in axes:
            ax.set_xscale("log")
    axes[0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)
