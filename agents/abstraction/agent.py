"""The neural-abstraction agent: learn a ReLU model, build cells, plan, drive cell to cell.

(Over 500 lines: it wires every stage -- data, model, error bound, cells, labels, plans, gains,
controller, trajectory, the pre-flight diagnosis -- and keeps the online step and save/load; the
stages themselves live in model/, cells/, planning/ and control/.)

Pipeline of ``learn(seed)`` (DESIGN.md "Data flow"):

1. **data** -- transitions (x, u, x+): given to ``learn(data=...)`` (arrays, an .npz file or a
   Minari dataset, ``agents.abstraction.data``), or from the env: uniform samples through
   ``reset(options)`` (``na_envs.data.sample_transitions``), exploration from the env's own resets
   where the state cannot be set (``na_envs.data.explore_transitions``) or, for the leg, the
   paper's chirp experiment; their coverage of D goes into ``report["data"]``;
2. **model** -- ``ReLUModel`` trained on the training split, exported to a numpy ``ReLUNetwork``;
3. **error bound** -- per state dimension, the maximum one-step error on the held-out split,
   times ``safety_factor`` (paper: 1.5), plus the task's declared disturbance bound: this is the
   disturbance box W = {|w_j| <= eps_j} of the tube (eq. 25: omega = model error + disturbance);
4. **cells** -- a lazy ``CellComplex`` over D = X x U, refined by the target and obstacle faces;
5. **labels** -- initial / target / barrier cells;
6. **plan** -- exact shortest path (or BCO, Alg. 1) from the initial to a target cell
   (``planner="none"``: none, for the tracking modes that do not follow one, "target" and
   "trajectory"; ``plan`` is then None);
7. **control** -- ``HybridController``: tube-MPC over a mode sequence (every predicted step uses
   the affine map of its own cell and stays in it; barrier cells are never used) plus the per-cell
   minimax error gain, u = u_bar - K_e (x - x_bar) (eqs. 31, 45). Two schemes (``config``):
   ``reinit="tube_exit"`` or ``"cheaper"``, ``tighten="all"`` (pendulum): the nominal is
   propagated (re-initialised on tube exit, and with "cheaper" where the plan from the measured
   state costs less), the real state is kept in its tube by K_e, and every cell row is
   tightened, so the real (x, u) stays in the nominal's cell; ``reinit="always",
   tighten="safety"`` (vehicle, Chisci et al. 2001): the nominal restarts at the measured state
   each step, so the applied pair is the nominal's step-0 pair (in its cell by construction), and
   only safety rows (domain walls, bordering obstacle faces) are tightened -- needed where the
   one-step model error is a large part of a cell.

Tracking (``config.tracking``): "target" tracks the target region's centre with the model's
holding input; "waypoints" tracks, in turn, the free regions the plan passes through (cells
grouped by their obstacle-face bits: the plan says on which side of each obstacle to go) and the
target centre: a pursuit point on the polyline through their centres, the farthest in sight within
reach (``planning.waypoint_step`` / ``_clearance`` / ``_reach``, planning/route.py). Leaving the
route with nothing ahead in sight re-plans from the cell the state is in; every episode starts
from the learned plan. "trajectory" (``agents.abstraction.control.trajectory``) optimises one
long nominal motion
(``trajectory_horizon`` steps) on the piecewise-affine model at learn time, from the task's
initial state (re-optimised from another start, warm-started), tracks it with the per-cell minimax
gains, re-optimises when the state leaves its tube, and hands over to the tube-MPC above (target
tracking) when it is used up: for motions a short horizon cannot see, like a torque-limited
swing-up that must pump energy for hundreds of steps. With ``trajectory_restart`` a nominal
with fewer steps left than the tracker re-optimises over (``horizon``), while the state is still
outside the target, is replaced by a new one optimised from the state (sampled starts included):
the tube-MPC then takes over in the target only (parking: a car that has not made it into the
spot when its 60 steps run out tries a new manoeuvre instead of the short-horizon MPC's).
"auto" chooses after learning (``agents.abstraction.identify``): the pursuit of the plan
("waypoints", with a planner) or target tracking (without one) where that reaches the target on
the model, else a long nominal with its horizon found; ``learn`` replaces the config by the
choice.

``predict`` has stable-baselines3's signature, so SB3's ``evaluate_policy`` and our evaluation
loop both run it. Per step it records the cell used for prediction, whether the real (x, u) lay in
that cell (model validity), the nominal state predicted for this step at the previous one
(``x_pred``) and the nominal used now (``x_bar``), whether x lay in the predicted tube, the tube
cross-section, QP status and saturation, and which nominal was tracked ("trajectory" along the
optimised nominal of ``tracking="trajectory"``, else "mpc") and whether a new trajectory was
optimised at this step (``restarted``, ``trajectory_restart``).
"""
from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear
from scipy.linalg import solve_discrete_are

from .config import AgentConfig
from . import identify
from .data import as_transitions, coverage
from .control.controller import HybridController
from .control.diagnosis import Diagnosis, diagnose
from .planning.costs import BoxDistanceHeuristic, CachedCost, GeometricCost, TransitionQPCost
from .cells.batch import BatchModel
from .cells.labels import label_cells
from .control.minimax import robust_gain
from .control.safety import SafetyPolicy
from .model.deviation import NetworkDeviation
from .model.error_bound import coverage as epsilon_coverage, heldout_errors
from .model.network import ReLUNetwork
from .cells.keys import key_pattern
from .cells.partition import CellComplex
from .planning.bco import bco_plan, guided_bco_plan
from .planning.geodesic import GeodesicHeuristic, plane_boxes
from .planning.plan import Plan
from .planning.route import WaypointRoute
from .planning.search import shortest_path
from .control.trajectory import TrajectoryTracker
from .threads import one_blas_thread
from .collector import collect_and_freeze
from .control.tube_mpc import MPCSolution, TubeMPC

PLANNERS = ("exact", "bco", "bco_guided", "none")
#: the sampling law of each data source, as the error-bound statement names it
DATA_LAWS = {
    "uniform": "x uniform in the domain, u uniform in the input box, one step from each x",
    "explore": "trajectories from the env's own resets under random piecewise-constant inputs; "
               "consecutive steps are not exchangeable, so the statement is optimistic",
    "chirp": "the chirp experiment's trajectory; consecutive steps are not exchangeable, so the "
             "statement is optimistic",
}


def equilibrium_input(network: ReLUNetwork, x_ref, u_low, u_high, iterations: int = 20):
    """An input u in the box with NN(x_ref, u) ~ x_ref: the holding input of the reference.

    Bounded least squares on the affine map of the cell holding (x_ref, u), repeated until the
    cell no longer changes (eq. 14 gives the map). Returns (u, residual norm).
    """
    x_ref = np.asarray(x_ref, float)
    u = (np.asarray(u_low, float) + np.asarray(u_high, float)) / 2
    residual = np.inf
    for _ in range(iterations):
        z = np.concatenate([x_ref, u])
        A, B, c = network.affine(network.pattern(z))
        sol = lsq_linear(B, x_ref - A @ x_ref - c, bounds=(u_low, u_high))
        u_new = sol.x
        residual = float(np.linalg.norm(network.forward(np.concatenate([x_ref, u_new])) - x_ref))
        if np.allclose(u_new, u, atol=1e-10):
            break
        u = u_new
    return u_new, residual


BEST_EFFORT_MARGINS = (1.0, 0.5, 0.25, 0.0)
"""Fractions of W kept as the best-effort QP's one-step margin on the domain and the guards, tried
in turn: the largest the model can meet (a poor model near a wall may meet none but a smaller one)."""

#: trajectory.wall_margin of a transcribed nominal (``_transcribed_nominal``): it is tracked with
#: the one-step tube, which budgets one step of error, and re-solved near walls the cells' gains
#: may not hold it off (a cart-pole's rail: with none, the re-solved nominal ran along x = 1.5 - eps
#: and its shifted candidate left the domain by 0.35 m)
TRANSCRIBED_WALL_MARGIN = 0.02
#: trajectory.route_cost_factor of a transcribed nominal: a re-solve inside the tube costing more
#: than this times its remaining J gives up the route (a cart-pole's repairs that ended with the
#: pole hanging cost 60-95 times it). Not for other nominals: parking's repairs, which brake at the
#: speed wall and park, cost 1-28 times theirs; refused at 2, the cold starts that followed took
#: parking's p99 over 20 seeds to 1.4 s, and at 50 one cart-pole episode in six was given up
TRANSCRIBED_ROUTE_COST_FACTOR = 2.0


class AbstractionAgent:
    """Neural-abstraction agent with the SB3 interface (``learn``/``predict``/``save``/``load``)."""

    def __init__(self, env, config: AgentConfig | None = None):
        self.env = env
        self.task = env.unwrapped.task
        self.config = cfg = config or AgentConfig()
        if cfg.control.tracking not in ("waypoints", "target", "trajectory", "auto"):
            raise ValueError(f"unknown tracking {cfg.control.tracking!r}; expected 'waypoints', 'target', "
                             "'trajectory' or 'auto'")
        if cfg.model.grow_rounds < 0:
            raise ValueError(f"model.grow_rounds must be >= 0, got {cfg.model.grow_rounds!r}")
        if cfg.planning.planner not in PLANNERS:
            raise ValueError(f"unknown planner {cfg.planning.planner!r}; expected one of {PLANNERS}")
        if cfg.planning.slice not in ("input", "joint"):
            raise ValueError(f"unknown planning slice {cfg.planning.slice!r}; expected 'input' or 'joint'")
        if not 0 < cfg.planning.slice_width <= 1:
            raise ValueError(f"planning.slice_width must be in (0, 1], got {cfg.planning.slice_width!r}")
        pl = cfg.planning
        if (pl.waypoint_step is not None and pl.waypoint_step <= 0) or pl.waypoint_clearance < 0 \
                or pl.waypoint_reach <= 0:
            raise ValueError("planning.waypoint_step must be > 0 or None, waypoint_clearance >= 0 and "
                             f"waypoint_reach > 0; got {pl.waypoint_step!r}, "
                             f"{pl.waypoint_clearance!r}, {pl.waypoint_reach!r}")
        if cfg.planning.heuristic not in ("geodesic", "box"):
            raise ValueError(f"unknown planning heuristic {cfg.planning.heuristic!r}; expected 'geodesic' or 'box'")
        if cfg.control.terminal_cost not in ("scaled", "lqr"):
            raise ValueError(f"unknown control.terminal_cost {cfg.control.terminal_cost!r}; "
                             "expected 'scaled' or 'lqr'")
        if cfg.control.tube not in ("stagewise", "one_step"):
            raise ValueError(f"unknown control.tube {cfg.control.tube!r}; expected 'stagewise' or 'one_step'")
        if cfg.control.tube == "one_step" and cfg.control.reinit != "always":
            raise ValueError("control.tube='one_step' certifies the next step of a nominal re-solved "
                             "from the measured state: it needs reinit='always', got "
                             f"{cfg.control.reinit!r}")
        if cfg.planning.planner == "none" and cfg.control.tracking == "waypoints":
            raise ValueError("tracking='waypoints' follows the plan's free regions: it needs "
                             "planner 'exact', 'bco' or 'bco_guided', not 'none'")
        self.report: dict = {}
        self.network: ReLUNetwork | None = None
        self._log: list = []
        self._controller = None
        self._tracker = None
        self._prepared = None       # the state start_episode prepared an episode from
        self.trajectory = None
        self.seed = 0                   # learn's seed (seeds the sampled trajectory starts)
        self.route = None               # WaypointRoute, built with the controller
        self.plan = self.bco = self.guided = None
        self.restarts = 0               # per episode: new trajectories (trajectory.restart)
        self._refining = False          # inside refine_error_bound's re-learning (no warm-up)
        self._env_samples = 0           # the system's transitions used offline (report["env_samples"])

    # ------------------------------------------------------------------ offline
    @one_blas_thread
    def learn(self, seed: int = 0, progress: bool = False, data=None,
              data_source: str | None = None) -> "AbstractionAgent":
        """Run the offline pipeline (module docstring, steps 1-6) for ``seed``; with ``data``
        ((X, U, X_next), a dict or .npz path with those keys, or a Minari dataset) the model learns
        from those transitions and the env is not sampled (``data_source`` names their sampling
        law in the error-bound statement).  Then the identification (``agents.abstraction.
        identify``): with ``model.grow_rounds`` > 0 and no ``data``, learn again with a larger
        model while eps exceeds the input authority; with ``control.tracking="auto"``, choose
        target tracking or a long nominal with its horizon found (the config is replaced by the
        choice).  With ``error_bound.closed_loop_rounds`` > 0 and no ``data``, eps is then refined
        on the closed loop (:meth:`refine_error_bound`)."""
        if not self._refining:
            self._env_samples = 0
        auto = self.config.control.tracking == "auto"
        if auto:
            self.config = self.config.replace(tracking=self._first_tracking())
        rounds = self.config.model.grow_rounds if data is None else 0
        record = {"models": []} if rounds or auto else None
        for r in range(rounds + 1):
            self._learn_once(seed, progress, data, data_source)
            coarse = identify.too_coarse(self.report["diagnosis"])
            if record is not None:
                record["models"].append({
                    "samples": self.samples, "hidden": list(self.config.model.hidden),
                    "authority_ratio": identify.authority_ratio(self.report["diagnosis"]),
                    "too_coarse": coarse})
            bigger = identify.grown(self.config) if coarse and r < rounds else None
            if bigger is None:
                break
            self.config = bigger.replace(tracking=self.config.control.tracking)
        if auto:
            self._choose_tracking(record)
        refined = data is None and self.config.error_bound.closed_loop_rounds > 0
        if refined:                                  # warms up at its end
            self.refine_error_bound(self.config.error_bound.closed_loop_rounds,
                                    self.config.error_bound.closed_loop_episodes, progress=progress)
        if record is not None:
            self.report["identification"] = record
        self.report["env_samples"] = self._env_samples
        if not (refined or self._refining):
            self.warm_up()
        return self

    def warm_up(self) -> dict:
        """Offline, what a cell costs on its first use in the controller -- its polytope, its
        minimax gain (35)-(49) and its network-deviation margins (one LP per neuron) -- instead of
        in a control step: the controller runs in closed loop on the network
        (``identify.model_reaches``) from the task's initial state and, with target or waypoint
        tracking, the low and high corners of its initial box, each for the episode's step budget
        or until the target; then ``control.warm_up_runs`` times more from each start with a
        disturbance drawn uniformly in the tube's W at every step, x+ = NN(x, u) + w (seeded by
        the agent's seed), so that the cells next to the model's own path -- those the real loop,
        whose error is bounded by W, visits -- are met too (with trajectory tracking: the cells
        of the re-solves from the disturbed states). The cells, gains and margins are kept (they
        do not depend on eps); the nominal, the tube and the log are reset, and each episode
        starts its trajectory afresh from the offline one (``_start_trajectory``).
        ``control.warm_up=False`` skips it. Returns, and keeps in ``report["warm_up"]``: starts,
        disturbed runs, steps, seconds."""
        control = self.config.control
        if not control.warm_up:
            return {}
        if int(control.warm_up_runs) != control.warm_up_runs or control.warm_up_runs < 0:
            raise ValueError(f"control.warm_up_runs must be a non-negative integer, got "
                             f"{control.warm_up_runs!r}")
        t0 = time.perf_counter()
        task = self.task
        starts = [np.asarray(task.initial_state, float)]
        box = getattr(task, "initial_box", None)
        if box is not None and self._tracker is None:    # (a trajectory is re-optimised per start)
            starts += [np.asarray(box.low, float), np.asarray(box.high, float)]
        budget = identify.episode_budget(self.env)
        steps = [identify.model_reaches(self, budget, x0)[1] for x0 in starts]
        runs = int(control.warm_up_runs)
        rng, w = np.random.default_rng(self.seed), np.asarray(self.epsilon, float)
        for _ in range(runs):
            steps += [identify.model_reaches(self, budget, x0, lambda t: rng.uniform(-w, w))[1]
                      for x0 in starts]
        self._controller.reset()
        self._log = []
        out = {"starts": len(starts), "disturbed_runs": runs, "steps": steps,
               "seconds": time.perf_counter() - t0}
        self.report["warm_up"] = out
        return out

    def _transcribed_nominal(self, x0, record: dict):
        """``_choose_tracking``'s last try where no long nominal from u_ref held ends in the
        target: for each of ``identify.horizons``, shortest first, a seed by direct
        transcription on the network (``control.transcription``), re-optimised by the tracker
        over its cells with the configured tube and, where that tube is stage-wise and no
        re-optimised seed ends in the target with it, with the one-step tube (the stage-wise
        tube can outgrow the domain over a long horizon: a cart whose position the cells' gains
        do not hold); the seed and the trajectory keep TRANSCRIBED_WALL_MARGIN of each range
        off the walls, and its re-solves refuse a route given up (TRANSCRIBED_ROUTE_COST_FACTOR).
        Returns (N, gap, solution, trajectory settings) of the first that ends
        in the target, or None; each try is in ``record["transcription"]``."""
        from .control.transcription import transcribe

        task, tries = self.task, record.setdefault("transcription", [])
        budget = identify.episode_budget(self.env)
        tubes = [self.config.trajectory.tube] + \
            (["one_step"] if self.config.trajectory.tube == "stagewise" else [])
        margin = max(self.config.trajectory.wall_margin, TRANSCRIBED_WALL_MARGIN)
        for N in identify.horizons(budget, self.config.control.horizon):
            self.config = self.config.replace(tracking="trajectory", trajectory={
                "horizon": N, "tube": tubes[0], "wall_margin": margin,
                "route_cost_factor": TRANSCRIBED_ROUTE_COST_FACTOR})
            self._build_controller()
            mpc = self._tracker.mpc
            for seed in transcribe(self.network, x0, N, task.state_low, task.state_high,
                                   task.target.low, task.target.high, mpc.u_low, mpc.u_high,
                                   self.u_ref,
                                   margin=np.maximum(self._wall_margin(), self.epsilon)):
                entry = {"horizon": N, **seed.summary(), "refined": []}
                tries.append(entry)
                if seed.inputs is None:
                    continue
                for tube in tubes:
                    if tube != self.config.trajectory.tube:
                        self.config = self.config.replace(trajectory={"tube": tube})
                        self._build_controller()
                    t = time.perf_counter()
                    s = self._tracker.optimise(x0, u_init=seed.inputs, sample=False)
                    ends = bool(s.ok and s.x_bar is not None and task.target.contains(s.x_bar[-1]))
                    entry["refined"].append({"tube": tube, "status": str(s.status),
                                             "ends_in_target": ends,
                                             "seconds": time.perf_counter() - t})
                    if ends:
                        end = s.x_bar[-1] - self.x_goal
                        return N, float(np.sqrt(end @ self.Q @ end)), s, {
                            "tube": tube, "wall_margin": margin,
                            "route_cost_factor": TRANSCRIBED_ROUTE_COST_FACTOR}
                if self.config.trajectory.tube != tubes[0]:
                    self.config = self.config.replace(trajectory={"tube": tubes[0]})
                    self._build_controller()
        return None

    def _wall_margin(self) -> np.ndarray:
        """How far inside the domain walls the trajectory keeps: ``trajectory.wall_margin`` of
        each state's range (``_build_tracker``), and a transcribed seed at least eps."""
        frac = self.config.trajectory.wall_margin
        if not 0 <= frac < 0.5:
            raise ValueError(f"trajectory.wall_margin must be in [0, 0.5), got {frac!r}")
        task = self.task
        return frac * (np.asarray(task.state_high, float) - np.asarray(task.state_low, float))

    def _first_tracking(self) -> str:
        """``tracking="auto"``'s first choice: the pursuit of the plan where there is a planner,
        else target tracking."""
        return "target" if self.config.planning.planner == "none" else "waypoints"

    def _choose_tracking(self, record: dict) -> None:
        """``tracking="auto"`` (``identify``): keep the first choice (``_first_tracking``) where it
        reaches the target on the model, else a long nominal, the shortest of
        ``identify.horizons`` ending in the target; where none does and the task has no
        obstacles, the first whose seed by direct transcription ends in the target once
        re-optimised (``_transcribed_nominal``); else the one ending nearest it, in the stage
        cost's Q-norm; where none is optimised at all, the first choice again."""
        first = self._first_tracking()
        budget = identify.episode_budget(self.env)
        reached, steps = identify.model_reaches(self, budget)
        record["first_tracking_on_model"] = {"tracking": first, "reached": reached,
                                             "steps": steps, "budget": budget}
        if reached:
            record["tracking"] = first
            return
        tried = record["trajectory_horizons"] = []
        x0 = np.asarray(self.task.initial_state, float)
        tube0 = self.config.trajectory.tube
        settings0 = {"tube": tube0, "wall_margin": self.config.trajectory.wall_margin,
                     "route_cost_factor": self.config.trajectory.route_cost_factor}
        best = None
        for N in identify.horizons(budget, self.config.control.horizon):
            self.config = self.config.replace(tracking="trajectory", trajectory={"horizon": N})
            self._build_controller()
            t = time.perf_counter()
            s = self._tracker.optimise(x0)
            end = None if s.x_bar is None else s.x_bar[-1]
            ends = bool(end is not None and s.ok and self.task.target.contains(end))
            gap = np.inf if end is None or not s.ok else \
                float(np.sqrt((end - self.x_goal) @ self.Q @ (end - self.x_goal)))
            tried.append({"horizon": N, "status": str(s.status), "ends_in_target": ends,
                          "end_distance": gap, "seconds": time.perf_counter() - t})
            if best is None or ends or gap < best[1]:
                best = (N, gap, s, settings0)
            if ends:
                break
        if not tried[-1]["ends_in_target"] and not self.task.obstacles:
            best = self._transcribed_nominal(x0, record) or best
        N, gap, s, settings = best
        if not np.isfinite(gap):        # no trajectory was optimised: back to the first choice
            self.config = self.config.replace(tracking=first, trajectory=settings)
            self._build_controller()
            self.trajectory = None
            record["tracking"] = f"{first} (no long nominal found)"
            left = steps < budget
            warnings.warn(
                f"{self.task.name}: no route to the target: on the model, the {first}-tracking MPC "
                + (f"left the domain at step {steps}" if left else f"did not reach it in {budget} steps")
                + f", and no long nominal of {[t['horizon'] for t in tried]} steps was optimised; "
                f"the agent tracks with {first!r} anyway, and the episodes will probably fail",
                RuntimeWarning, stacklevel=3)
        else:
            settings = {"horizon": N, **settings}
            if any(getattr(self.config.trajectory, k) != v for k, v in settings.items()):
                self.config = self.config.replace(trajectory=settings)
                self._build_controller()
            self.trajectory = s
            record["tracking"] = f"trajectory ({N} steps" + \
                (f", {settings['tube']} tube)" if settings["tube"] != tube0 else ")")
        self.report["trajectory"] = self._trajectory_summary()
        self.report["plan"] = self._plan_summary()
        self._report_diagnosis()

    def _learn_once(self, seed, progress, data, data_source) -> None:
        """One pass of the offline pipeline (steps 1-6), with the diagnosis."""
        from .model.training import ReLUModel  # the only torch module: imported where it is needed

        cfg, task, timing = self.config, self.task, {}
        self.seed = int(seed)
        t = time.perf_counter()
        if data is None:
            X, U, Xn, source = self._collect(seed, progress)
        else:
            X, U, Xn, source = as_transitions(data, task.n_state, task.n_action)
            source = data_source or source
        if not self._refining:          # (a refit's data holds what was counted already)
            self._env_samples += int(len(X))
        self._data = (X, U, Xn, source)
        timing["data_s"] = time.perf_counter() - t
        n_val = max(1, int(round(cfg.data.validation_fraction * len(X))))
        perm = np.random.default_rng(seed).permutation(len(X))
        val, tr = perm[:n_val], perm[n_val:]

        t = time.perf_counter()
        model = ReLUModel(task.n_state, task.n_action, hidden=cfg.model.hidden, target=cfg.model.target,
                          dt=task.dt, preset=cfg.model.train_preset, seed=seed, **cfg.model.train_options)
        model.fit(X[tr], U[tr], Xn[tr], X[val], U[val], Xn[val], progress=progress)
        self.network = model.export()
        self.loss_history = {k: list(v) for k, v in model.history.items()}
        timing["train_s"] = time.perf_counter() - t

        heldout = heldout_errors(self.network, X[val], U[val], Xn[val], quantiles=(0.99,))
        err_max = heldout["heldout_max"]
        stats = {"max": err_max.tolist(), "q99": heldout["heldout_q99"].tolist(),
                 "mean": heldout["heldout_mean"].tolist(),
                 # per state dim, the (x, u) of its largest held-out error: where eps comes from
                 "max_at": heldout.details["max_at"].tolist()}
        disturbance = np.zeros(task.n_state)
        if getattr(task, "disturbance_bound", None) is not None:
            disturbance = np.asarray(task.disturbance_bound, float)
        if cfg.error_bound.kind != "heldout_max":
            raise ValueError(f"unknown error_bound {cfg.error_bound.kind!r} (only 'heldout_max' is built in)")
        self.epsilon = cfg.error_bound.safety_factor * err_max + disturbance
        self.samples = int(len(X))

        t = time.perf_counter()
        self._build_abstraction()
        timing["partition_s"] = time.perf_counter() - t
        t = time.perf_counter()
        self.plan = self.bco = self.guided = None
        if cfg.planning.planner != "none":
            chosen, every = cfg.planning.planner, cfg.planning.compare
            self.plan = self._plan(self.labels.initial)     # also the route's re-planner
            if every or chosen == "bco":
                self.bco = self._plan(self.labels.initial, "bco")
            if every or chosen == "bco_guided":
                self.guided = self._plan(self.labels.initial, "bco_guided")
        timing["plan_s"] = time.perf_counter() - t
        active = self.active_plan
        if active is not None and not active.reached:
            warnings.warn(f"the {cfg.planning.planner} plan did not reach a target ({active.status}: "
                          f"{active.reason}); the controller tracks the target without a path")
        self.route.set_plan(self.active_plan)
        t = time.perf_counter()
        self._precompute_gains(self.active_plan)
        timing["gains_s"] = time.perf_counter() - t
        self.trajectory = None
        if self._tracker is not None:
            t = time.perf_counter()
            self.trajectory = self._tracker.optimise(np.asarray(task.initial_state, float))
            timing["trajectory_s"] = time.perf_counter() - t
        self.report = {
            "samples": self.samples, "error_heldout": stats,
            "epsilon": self.epsilon.tolist(), "epsilon_bound": f"{cfg.error_bound.safety_factor} x heldout_max"
            + (" + disturbance bound" if disturbance.any() else ""),
            "disturbance_bound": disturbance.tolist(),
            "u_ref": self.u_ref.tolist(), "u_ref_residual": self.u_ref_residual,
            "terminal_cost": self._terminal_note,
            "timing": timing, "plan": self._plan_summary(),
            "trajectory": self._trajectory_summary(), "seed": self.seed,
            "error_bound": self._error_bound_statement(len(val), len(tr), source),
            "data": {"source": source, "samples": self.samples,
                     "coverage": coverage(X, U, np.r_[task.state_low, task.action_low],
                                          np.r_[task.state_high, task.action_high],
                                          bins=cfg.data.coverage_bins,
                                          min_samples=cfg.data.coverage_min_samples,
                                          state_names=task.state_names,
                                          action_names=task.action_names)},
        }
        self._report_diagnosis()

    def refine_error_bound(self, rounds: int, episodes: int = 4, level: float | None = None,
                           progress: bool = False) -> list[dict]:
        """Close the gap between the sampling law and the closed loop (DESIGN.md, "eps"): per
        round, run ``episodes`` closed-loop episodes from fresh starts (uniform in the task's
        initial box, not its default start, which the evaluation uses; a task without an initial
        box has only the default start), measure eps's coverage on their
        transitions, and while it is below ``level`` (default N/(N+1), the held-out statement's)
        add them to the data, re-learn (model, eps, cells, plan) and measure again.  The
        statement of the final eps is then about the mixture of both laws.  Returns, and keeps in
        ``report["closed_loop_refinement"]``, per round: samples, the transitions measured, their
        coverage, eps."""
        if rounds < 1 or episodes < 1:
            raise ValueError(f"refine_error_bound needs rounds >= 1 and episodes >= 1, got "
                             f"{rounds}, {episodes}")
        base_source = self._data[3]
        history = []
        self._refining = True                 # the re-learning below warms up once, at the end
        try:
            self._refine_rounds(rounds, episodes, level, progress, base_source, history)
        finally:
            self._refining = False
        self.report["closed_loop_refinement"] = history
        self.report["env_samples"] = self._env_samples
        self.warm_up()
        return history

    def _refine_rounds(self, rounds, episodes, level, progress, base_source, history) -> None:
        """The rounds of :meth:`refine_error_bound`, appended to ``history``."""
        from agents.evaluation import initial_states, run_episode

        for r in range(rounds + 1):           # the last round measures only
            starts = initial_states(self.env, episodes + 1, seed=10_000 * (self.seed + 1) + r)[1:]
            recs = [run_episode(self.env, self, seed=10_000 * (self.seed + 1) + 100 * r + k,
                                initial_state=x0) for k, x0 in enumerate(starts)]
            recs = [rec for rec in recs if len(rec.actions)]
            Xc = np.vstack([rec.states[:-1] for rec in recs])
            Uc = np.vstack([rec.actions for rec in recs])
            Xnc = np.vstack([rec.states[1:] for rec in recs])
            self._env_samples += int(len(Xc))      # measured, whether or not they are refit on
            n_heldout = self.report["error_bound"]["n_heldout"]
            target = n_heldout / (n_heldout + 1) if level is None else level
            cov, _ = epsilon_coverage(self.network, self.epsilon, Xc, Uc, Xnc)
            history.append({"round": r, "samples": self.samples, "transitions": int(len(Xc)),
                            "coverage": cov, "level": target, "epsilon": self.epsilon.tolist()})
            if cov is None or cov >= target or r == rounds:
                break
            keep = np.all(np.isfinite(Xnc), axis=1)
            X, U, Xn, _ = self._data
            self.learn(self.seed, progress, data=(np.vstack([X, Xc[keep]]), np.vstack([U, Uc[keep]]),
                                                  np.vstack([Xn, Xnc[keep]])),
                       data_source=f"{base_source} + closed-loop transitions")

    def _error_bound_statement(self, n_heldout: int, n_training: int, source: str) -> dict:
        """What eps means (DESIGN.md, "eps"): per state dimension the largest error on N held-out
        transitions. For a fresh transition drawn from the same sampling law (exchangeable with
        the held-out ones), P(|error_j| <= held-out max_j) >= N/(N+1); with confidence 1 - beta the
        probability of exceeding it is at most ln(1/beta)/N. eps is that max times the safety
        factor plus the declared disturbance bound, so the statement holds for eps a fortiori; it
        says nothing about the states the closed loop visits (evaluate.py measures that). The
        sampling law is the data's (``source``): trajectory data (exploration, chirp, most given
        data) are not exchangeable -- held-out steps sit next to training steps -- and the
        statement is then optimistic."""
        beta = self.config.error_bound.confidence_beta
        law = DATA_LAWS.get(source, f"the transitions given to learn ({source}); if they are "
                                    "consecutive steps of trajectories they are not exchangeable "
                                    "and the statement is optimistic")
        return {"kind": self.config.error_bound.kind, "n_heldout": int(n_heldout),
                "n_training": int(n_training), "data": source, "sampling_law": law, "beta": beta,
                "coverage_at_least": n_heldout / (n_heldout + 1),
                "violation_probability_at_most": float(np.log(1 / beta) / n_heldout),
                "statement": f"for a fresh transition of the sampling law ({law}), "
                             f"P(|error_j| <= eps_j) >= N/(N+1) = {n_heldout / (n_heldout + 1):.4f} "
                             f"per state dimension; with confidence {1 - beta:g}, P(|error_j| > eps_j) "
                             f"<= ln(1/beta)/N = {np.log(1 / beta) / n_heldout:.3g} (N = {n_heldout} "
                             f"held-out of {n_heldout + n_training} transitions, drawn at random); "
                             "not a statement about the closed loop's states"}

    # ------------------------------------------------------------------ pre-flight diagnosis
    def diagnose(self, starts: int = 5) -> Diagnosis:
        """Can a certified tube exist with this eps (``control.diagnosis``)? Checked at the
        task's initial state and ``starts - 1`` seeded points of its initial set: the input
        authority of the initial and goal cells against eps, the tightened input box over the
        horizon, and whether the first step is certified (for ``tracking="trajectory"``: the
        optimised trajectory's status)."""
        task = self.task
        x0 = np.asarray(task.initial_state, float)
        box, rng = getattr(task, "initial_box", None), np.random.default_rng(self.seed)
        points = [x0] + ([rng.uniform(box.low, box.high) for _ in range(starts - 1)]
                         if box is not None else [])
        if self.config.control.tracking == "trajectory":
            first = [self.trajectory.status if self.trajectory is not None else "none"]
        else:
            first = [self._first_step_status(x) for x in points]
        z0 = np.concatenate([np.asarray(task.initial_state, float), self.u_ref])
        cells = [c for c in (self.complex.locate(z0),
                             self.complex.locate(np.concatenate([self.x_goal, self.u_ref])))
                 if c is not None]
        K = self._gain(cells[0]) if cells else None
        return diagnose(self.epsilon, cells, task.action_low, task.action_high, first,
                        names=task.state_names or None, K=K, horizon=self.config.control.horizon,
                        tighten_inputs=self.safety.tighten_inputs)

    def _first_step_status(self, x0):
        """Status of the controller's first step from x0 (a fresh controller; the waypoint route
        restarted afterwards: a start off the route would re-plan it)."""
        x_ref, u_ref = self._reference(x0)
        self.route.restart()
        ctrl = HybridController(self.mpc, reinit=self.config.control.reinit,
                                mode_iterations=self.config.control.mode_iterations,
                                iteration_damping=self.config.control.iteration_damping)
        ctrl.set_transition(locate=self.complex.locator, allowed=self._allowed, x_ref=x_ref,
                            u_ref=u_ref)
        info = ctrl.step(x0)[1]
        return info.status if info.solution is None else info.solution.status   # the QP's own

    def _report_diagnosis(self) -> None:
        """The diagnosis into ``report["diagnosis"]``, with a warning when it fails."""
        d = self.diagnose()
        self.report["diagnosis"] = d.to_dict()
        if not d.certifiable:
            warnings.warn(f"{self.task.name}: no certified tube at the start ({d.summary}); steps "
                          "that cannot be certified run uncertified (shortened or relaxed QPs) or "
                          "in the best-effort mode", RuntimeWarning, stacklevel=3)

    def _precompute_gains(self, plan) -> None:
        """Minimax gains (35)-(49) of the plan's cells, offline: each costs a gamma bisection and
        a GARE solve (~15 ms), which would otherwise land on the first control step in that cell.
        Cells off the plan that the mode sequence enters still get theirs on first use."""
        if plan is None:
            return
        for key in plan.keys:
            self._gain(self.complex.cell(key_pattern(key)))

    def gain_summaries(self) -> dict:
        """The minimax gain (35)-(51) of every cell the controller's QPs have used, by neuron
        pattern (``RobustGain.summary``: source, gamma, rho, margins). A QP whose tube the gain
        does not enter (``TubeMPC.gain_in_tube``: the one-step tube with an untightened input
        box) leaves its cells' gains unasked in the control steps; they are computed here, off
        the control loop; also those of the controllers this one replaced (another tube size,
        another configuration tried on the same network)."""
        met = dict(self._modes_met)
        for mpc in self._controller_mpcs():
            met.update(mpc.modes_used())
        for mode in met.values():
            self._gain(mode)
        return {k: g.summary() for k, g in self._gains.items()}

    def _controller_mpcs(self) -> list:
        """The current controller's TubeMPCs: its own, the best-effort ones, the tracker's."""
        if self._controller is None:
            return []
        tracker = [self._tracker.mpc] if self._tracker is not None else []
        return [self._controller.mpc, *(self._controller.best_effort or []), *tracker]

    def _collect(self, seed, progress):
        """(X, U, X_next, source) from the env by ``data.source``; "uniform" explores instead on
        an env whose state cannot be set (``can_set_state`` False, e.g. ``na_envs.wrap`` without
        set_state)."""
        from na_envs.data import chirp_experiment, explore_transitions, sample_transitions

        cfg = self.config
        source = cfg.data.source
        if source == "uniform" and not getattr(self.env.unwrapped, "can_set_state", True):
            source = "explore"
        if source == "uniform":
            return (*sample_transitions(self.env, cfg.data.samples, seed, progress=progress), source)
        if source == "explore":
            return (*explore_transitions(self.env, cfg.data.samples, seed, hold=cfg.data.explore_hold,
                                         progress=progress), source)
        if source == "chirp":
            duration = cfg.data.samples * self.task.dt
            d = chirp_experiment(self.env, duration_s=duration, seed=seed)
            n = cfg.data.samples
            return d["X"][:n], d["U"][:n], d["X_next"][:n], source
        raise ValueError(f"unknown data source {cfg.data.source!r}; expected 'uniform', 'explore' or 'chirp'")

    def _build_abstraction(self):
        """Cells, labels, references, gains and the controller for the trained network."""
        cfg, task = self.config, self.task
        n = task.n_state
        regions = [task.target.as_polytope()] + [o.as_polytope() for o in task.obstacles]
        lower = np.concatenate([task.state_low, task.action_low])
        upper = np.concatenate([task.state_high, task.action_high])
        self.complex = CellComplex(self.network, lower, upper,
                                   regions=regions if cfg.cells.refine_regions else None)
        self.x_goal = self._target_centre()
        self.u_ref, self.u_ref_residual = equilibrium_input(self.network, self.x_goal,
                                                            task.action_low, task.action_high)
        self.labels = label_cells(self.complex, task, initial_input=self.u_ref)
        self.plan_complex, self.plan_labels = self.complex, self.labels
        if cfg.planning.slice == "input":
            half = cfg.planning.slice_width * (upper[n:] - lower[n:]) / 2
            lo_u = np.clip(self.u_ref - half, lower[n:], upper[n:] - 2 * half)
            self.plan_complex = CellComplex(self.network, np.r_[lower[:n], lo_u],
                                            np.r_[upper[:n], lo_u + 2 * half],
                                            regions=regions if cfg.cells.refine_regions else None)
            self.plan_labels = label_cells(self.plan_complex, task, initial_input=self.u_ref)
        self._gains: dict = {}          # per neuron pattern; kept when the tube is re-sized
        self._modes_met: dict = {}      # the cells the replaced controllers met (gain_summaries)
        self._controller = self._tracker = None         # (those of another network)
        self._build_controller()
        # the waypoints along the plan: built once, kept when the tube is re-sized
        ratio = cfg.planning.position_weight_ratio
        obstacle_bits = np.concatenate(self.safety.obstacle_bits).astype(int) \
            if self.safety.obstacle_bits else np.zeros(0, int)
        goal_dims = np.flatnonzero(np.diag(self.Q) < ratio * np.diag(self.Q).max())
        # the pursuit point's step, clearance and reach: fractions of each position's range
        pl, span = cfg.planning, np.where(np.isin(np.arange(n), goal_dims), 0.0, upper[:n] - lower[:n])
        pursuit = pl.waypoint_step is not None
        self.route = WaypointRoute(self.complex, obstacle_bits, self.x_goal, self.u_ref, goal_dims,
                                   self._plan, obstacles=self.labels if pursuit else None,
                                   step=pl.waypoint_step * span if pursuit else None,
                                   clearance=pl.waypoint_clearance * span,
                                   reach=pl.waypoint_reach * span)

    def set_disturbance_bound(self, bound) -> None:
        """Re-size the tube for another disturbance level (Table 3's small/medium/large tubes):
        eps = safety_factor x held-out max error + ``bound``; the cells and the plan are kept."""
        bound = np.zeros(self.task.n_state) if bound is None else np.asarray(bound, float)
        if bound.shape != (self.task.n_state,) or np.any(bound < 0) or not np.all(np.isfinite(bound)):
            raise ValueError(f"disturbance bound must be {self.task.n_state} finite numbers >= 0, got {bound}")
        err = np.asarray(self.report["error_heldout"]["max"], float)
        epsilon = self.config.error_bound.safety_factor * err + bound
        same = self._controller is not None and np.array_equal(epsilon, self.epsilon)
        self.epsilon = epsilon
        self.report["epsilon"], self.report["disturbance_bound"] = self.epsilon.tolist(), bound.tolist()
        if same:                                            # the tube is already this size
            return
        self._build_controller()
        if self.trajectory is not None and self.trajectory.ok:   # its tube was for the old eps
            s = self.trajectory
            self.trajectory = self._tracker.optimise(s.x_bar[0], u_init=s.u_bar)
            self.report["trajectory"] = self._trajectory_summary()
        self._report_diagnosis()
        self.warm_up()

    def _build_controller(self):
        """Weights, per-cell minimax gains, the safety policy, the tube-MPC and the hybrid
        controller for eps; the edge cost (and heuristic) of the planner."""
        for mpc in self._controller_mpcs():     # the cells the replaced controller met
            self._modes_met.update(mpc.modes_used())
        cfg, task = self.config, self.task
        ctl = cfg.control
        n, m = task.n_state, task.n_action
        x_range = np.asarray(task.state_high, float) - np.asarray(task.state_low, float)
        u_range = np.asarray(task.action_high, float) - np.asarray(task.action_low, float)
        q = np.asarray(ctl.q_weights or np.ones(n), float)
        r = np.asarray(ctl.r_weights or np.ones(m), float)
        self.Q = np.diag(q / x_range ** 2)
        self.R = np.diag(r / u_range ** 2) * ctl.input_weight_scale
        Qg = np.diag(ctl.gain_q) if ctl.gain_q else self.Q
        Rg = np.diag(ctl.gain_r) if ctl.gain_r else self.R

        def gain(mode):
            key = mode.key[: self.network.n_neurons]      # the affine map depends on neuron bits only
            g = self._gains.get(key)
            if g is None:
                g = robust_gain(mode.A, mode.B, Qg, Rg, ctl.alpha, ctl.gamma)
                self._gains[key] = g
            return g.K

        self._gain = gain
        n_obstacles = len(task.obstacles) if cfg.cells.refine_regions else 0
        self.safety = SafetyPolicy.for_complex(self.complex, n, n_obstacles, tighten=ctl.tighten,
                                               guard=ctl.guard_obstacles)
        self.mpc = TubeMPC(self.Q, self.R, horizon=ctl.horizon, x_low=task.state_low,
                           x_high=task.state_high, u_low=task.action_low, u_high=task.action_high,
                           w_bound=self.epsilon, gain=gain, P=self._terminal_weight(),
                           tighten_rows=self.safety.tighten_rows,
                           tighten_inputs=self.safety.tighten_inputs, guards=self.safety.guard_fn,
                           solver=ctl.qp_solver, deviation=self._deviation(), tube=ctl.tube)
        # best effort: the domain and obstacle guards kept with the largest one-step margin
        # (W, W/2, W/4, none) that the model can meet; cell rows dropped (HybridController,
        # "Fallback")
        best_effort = [TubeMPC(self.Q, self.R, horizon=ctl.horizon, x_low=task.state_low,
                               x_high=task.state_high, u_low=task.action_low,
                               u_high=task.action_high, w_bound=w, gain=gain,
                               P=self.mpc.P, tighten_inputs=False, tube="one_step",
                               guards=self.safety.guard_fn, solver=ctl.qp_solver)
                       for w in (f * self.epsilon for f in BEST_EFFORT_MARGINS)] \
            if ctl.best_effort else None
        self._controller = HybridController(
            self.mpc, reinit=ctl.reinit, best_effort=best_effort,
            predict=self._predict,
            sound_plan=ctl.tube == "stagewise" and self.safety.tighten in ("all", "tube"),
            mode_iterations=ctl.mode_iterations, iteration_damping=ctl.iteration_damping,
            obstacles=[o.as_polytope() for o in task.obstacles])
        self._tracker = self._build_tracker(gain) if ctl.tracking == "trajectory" else None
        self.heuristic = None
        ratio = cfg.planning.position_weight_ratio
        if cfg.planning.edge_cost == "geometric":
            dims = np.flatnonzero(q > ratio * q.max())
            geometric = GeometricCost(n, dims=dims)
            self.cost = CachedCost(geometric)
            if hasattr(task.target, "low"):         # A*: admissible and consistent
                low, high = task.target.low[dims], task.target.high[dims]
                if cfg.planning.heuristic == "geodesic" and dims.size >= 2:
                    boxes = plane_boxes(task.obstacles if cfg.cells.refine_regions else (), dims[:2],
                                        task.state_low, task.state_high, low, high)
                    self.heuristic = GeodesicHeuristic(geometric, low, high, boxes)
                else:
                    self.heuristic = BoxDistanceHeuristic(geometric, low, high)
        elif cfg.planning.edge_cost == "qp":
            self.cost = CachedCost(TransitionQPCost(self.mpc, self.u_ref))
        else:
            raise ValueError(f"unknown edge_cost {cfg.planning.edge_cost!r}; expected 'geometric' or 'qp'")

    def _terminal_weight(self) -> np.ndarray:
        """P of the MPC's terminal cost: ``control.terminal_cost="scaled"`` terminal_factor x Q;
        "lqr" the infinite-horizon LQR cost-to-go of the target cell, P = DARE(A, B, Q, R) of the
        affine map of the cell at (x_goal, u_ref), so that a short horizon still sees the slow
        modes (a cart drifting while its pole is held). Where that cell is not found or its DARE
        has no stabilising solution, the scaled weight, and ``report["terminal_cost"]`` says so."""
        ctl = self.config.control
        scaled = ctl.terminal_factor * self.Q
        if ctl.terminal_cost == "scaled":
            self._terminal_note = "terminal_factor x Q"
            return scaled
        cell = self.complex.locate(np.r_[self.x_goal, self.u_ref])
        if cell is None:
            self._terminal_note = "terminal_factor x Q: no cell at (x_goal, u_ref)"
            return scaled
        try:
            P = solve_discrete_are(cell.A, cell.B, self.Q, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            self._terminal_note = f"terminal_factor x Q: the target cell's DARE failed ({exc})"
            return scaled
        self._terminal_note = f"LQR cost-to-go of cell {cell.key}"
        return 0.5 * (P + P.T)

    def _deviation(self) -> NetworkDeviation | None:
        """The network-deviation bound of the sound tube (``tighten="tube"``), one per agent."""
        if not self.safety.needs_deviation:
            return None
        if self.config.control.reinit != "always":
            raise ValueError("control.tighten='tube' re-solves from the measured state: it needs "
                             f"control.reinit='always', got {self.config.control.reinit!r}")
        dev = getattr(self, "_network_deviation", None)
        if dev is None or dev.network is not self.network:
            dev = self._network_deviation = NetworkDeviation(self.network)
        return dev

    def _build_tracker(self, gain) -> TrajectoryTracker:
        """The long-horizon nominal of ``tracking="trajectory"`` (agents.abstraction.control.trajectory):
        horizon N_T, P_T = trajectory.terminal_factor x Q, the nominal's input box shrunk towards
        its centre by trajectory.input_margin (the rest is left to the error feedback), its
        state box trajectory.wall_margin of each range inside the domain walls."""
        cfg, task, tr = self.config, self.task, self.config.trajectory
        if tr.horizon < 1:
            raise ValueError(f"tracking='trajectory' needs trajectory.horizon >= 1, got {tr.horizon}")
        if not 0 <= tr.input_margin < 1:
            raise ValueError(f"trajectory.input_margin must be in [0, 1), got {tr.input_margin}")
        lo, hi = np.asarray(task.action_low, float), np.asarray(task.action_high, float)
        mid, half = (lo + hi) / 2, (1 - tr.input_margin) * (hi - lo) / 2
        margin = self._wall_margin()
        mpc = TubeMPC(self.Q, self.R, horizon=tr.horizon, x_low=task.state_low + margin,
                      x_high=task.state_high - margin, u_low=mid - half, u_high=mid + half,
                      w_bound=self.epsilon, gain=gain, P=tr.terminal_factor * self.Q,
                      tighten_rows=self.safety.tighten_rows,
                      tighten_inputs=self.safety.tighten_inputs, guards=self.safety.guard_fn,
                      tube=tr.tube, solver=cfg.control.qp_solver, deviation=self._deviation())
        # the sampled starts are scored all at once, without building their cells (cells.batch)
        sampling = dict(samples=tr.samples, pieces=tr.pieces, keep=tr.keep, seed=self.seed,
                        batch=BatchModel.for_complex(self.complex, self.labels)) \
            if tr.samples else None
        return TrajectoryTracker(mpc, self.complex.locator, self._allowed, self.x_goal, self.u_ref,
                                 lo, hi, max_iter=tr.iterations, min_horizon=cfg.control.horizon,
                                 sampling=sampling, sound_tube=self.safety.tighten in ("all", "tube"),
                                 predict=self._predict, route_cost_factor=tr.route_cost_factor,
                                 feedback_rollout=self.complex.feedback_rollout)

    def _trajectory_summary(self) -> dict | None:
        s = self.trajectory
        if s is None:
            return None
        return {"status": s.status, "horizon": s.horizon, "cost": s.cost,
                "iterations": s.info.get("iterations"), "qp_solves": s.qp_solves,
                "x_start": None if s.x_bar is None else s.x_bar[0].tolist(),
                "x_end": None if s.x_bar is None else s.x_bar[-1].tolist(), "seconds": s.solve_time}

    def _target_centre(self):
        """Centre of the target region within the state domain: the box centre for a box, else
        the Chebyshev centre of the target polytope intersected with the domain."""
        from .geometry.polytope import HPolytope

        task, n = self.task, self.task.n_state
        low, high = np.asarray(task.state_low, float), np.asarray(task.state_high, float)
        if hasattr(task.target, "low"):
            return (np.maximum(task.target.low, low) + np.minimum(task.target.high, high)) / 2
        H, h = task.target.as_polytope()
        keep = np.isfinite(h)
        box = HPolytope(np.vstack([H[keep], np.eye(n), -np.eye(n)]), np.concatenate([h[keep], high, -low]))
        return np.asarray(box.chebyshev_ball()[0], float)

    def _plan(self, start, planner: str = "exact") -> Plan:
        """A plan from ``start`` (a cell of the agent's complex) by ``planner``: "exact" (A*),
        "bco" (Alg. 1 as printed) or "bco_guided" (:func:`guided_bco_plan`). All search one move
        set (``planning.candidates``, multi-bit moves certified by ``segment_free``) over the
        planning complex: with ``planning.slice="input"`` the joint cells meeting the input slab
        at u_ref (same keys as the agent's complex: a cell meeting the slab is a non-empty joint
        cell, facets met by the slab are joint facets); ValueError if ``start`` does not meet it."""
        cfg, pc, lab = self.config.planning, self.plan_complex, self.plan_labels
        cell = start if pc is self.complex else pc.cell(np.asarray(start.pattern, bool))
        if cell is None:
            raise ValueError(f"cell {start.key} does not meet the planning slice at u_ref={self.u_ref}")
        kw = dict(barrier_key=lab.barrier_key(), certify=lab.segment_free)
        if planner == "exact":
            return shortest_path(pc, cell, lab.is_target, lab.is_barrier, self.cost, n_max=cfg.n_max,
                                 heuristic=self.heuristic, max_expansions=cfg.max_expansions,
                                 candidates=cfg.candidates, **kw)
        mode = ("facets" if cfg.n_max == 1 else "flips") if cfg.candidates == "auto" else cfg.candidates
        if planner == "bco":
            return bco_plan(pc, cell, lab.is_target, lab.is_barrier, self.cost, n_max=cfg.n_max,
                            max_steps=cfg.bco_max_steps, candidates=mode, **kw)
        if planner == "bco_guided":
            t = self._target_centre()
            seed = pc.cell_at(np.r_[t, self.u_ref])
            back = None
            if isinstance(self.cost.cost, GeometricCost):      # consistent: a metric of centres
                back = self.cost.cost
            return guided_bco_plan(pc, cell, lab.is_target, lab.is_barrier, self.cost, n_max=cfg.n_max,
                                   target_cells=[seed], start_heuristic=back, candidates=cfg.candidates,
                                   max_cells=cfg.max_expansions, **kw)
        raise ValueError(f"unknown planner {planner!r}; expected 'exact', 'bco' or 'bco_guided'")

    @property
    def active_plan(self) -> Plan | None:
        """The plan of ``planning.planner`` (None with "none"), reached or not: a failed plan is
        never swapped for another; the route then has no regions and the report says so."""
        return {"exact": self.plan, "bco": self.bco,
                "bco_guided": getattr(self, "guided", None)}.get(self.config.planning.planner)

    def _plan_summary(self) -> dict:
        def one(p):
            return None if p is None else {"status": p.status, "reason": p.reason,
                                           "cost": p.total_cost, "cells": len(p.keys),
                                           "expanded": p.expanded, "seconds": p.seconds,
                                           "method": p.method}
        active = self.active_plan
        tracking = self.config.control.tracking
        if active is not None and not active.reached and tracking == "waypoints":
            tracking = f"target (the {self.config.planning.planner} plan {active.status})"
        return {"planner": self.config.planning.planner, "exact": one(self.plan), "bco": one(self.bco),
                "bco_guided": one(getattr(self, "guided", None)), "active": one(active),
                "tracking": tracking, "slice": self.config.planning.slice,
                "heuristic": type(getattr(self, "heuristic", None)).__name__
                if getattr(self, "heuristic", None) is not None else None,
                "planning_cells_built": len(self.plan_complex.cells()),
                "cells_built": len(self.complex.cells()) if hasattr(self.complex, "cells") else None}

    def _reference(self, x):
        """(x_ref, u_ref) for the measured state x (module docstring, "Tracking")."""
        if self.config.control.tracking in ("target", "trajectory"):
            return self.x_goal, self.u_ref
        return self.route.reference(x)

    @property
    def replans(self) -> int:
        """Re-plans of this episode (``tracking="waypoints"``: the state left the route)."""
        return 0 if self.route is None else self.route.replans

    # ------------------------------------------------------------------ online
    def _predict(self, x, u) -> np.ndarray:
        """The model's next state x+ = NN(x, u)."""
        return self.network.forward(np.concatenate([x, u]))

    def _allowed(self, cell) -> bool:
        return not self.labels.is_barrier(cell)

    @one_blas_thread
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """One control action for observation ``obs`` (SB3 signature; ``state`` is passed through).

        Pass ``episode_start=True`` at the first step of each episode (SB3's ``evaluate_policy``
        and ``agents.evaluation.run_episode`` do): it resets the nominal, the tube and the log.
        The policy is deterministic; ``deterministic`` is accepted for the signature.
        The step's log entry has its wall time, this whole call, as ``solve_ms`` (an episode
        start not prepared by ``start_episode`` and a trajectory restart included)."""
        t_call = time.perf_counter()
        x = self._state(obs)
        if not self._log or (episode_start is not None and bool(np.any(episode_start))):
            prepared, self._prepared = self._prepared, None
            if self._log or prepared is None or not np.array_equal(prepared, x):
                self._reset_episode(x)
        restarted = bool(self._log) and self._restart_trajectory(x)   # not right after a start
        if restarted:
            self._tracker.start(x)
            self.restarts += 1
        out = None if self._tracker is None else self._tracker.step(x)
        if out is not None:         # along the optimised trajectory (tracking="trajectory")
            u, info = out
            x_ref, in_tube, x_pred = self.x_goal, self._tracker.last_in_tube, self._tracker.last_x_pred
        else:
            x_ref, u_ref = self._reference(x)
            self._controller.set_transition(locate=self.complex.locator, allowed=self._allowed,
                                            x_ref=x_ref, u_ref=u_ref)
            in_tube = self._controller.contains(x)
            x_pred = None if self._controller.x_bar is None else self._controller.x_bar.tolist()
            u, info = self._controller.step(x)
        z = np.concatenate([x, u])
        used = info.mode
        in_cell = used is not None and self._in_cell(used, z)
        self._log.append({
            "cell": used, "model_valid": bool(in_cell), "x_bar": info.x_bar.tolist(),
            "u_bar": info.u_bar.tolist(), "tube": info.tube_halfwidth.tolist(),
            "status": info.status, "certified": bool(info.certified), "saturated": info.saturated,
            "reinitialised": info.reinitialised,
            "x": x.tolist(), "u": u.tolist(), "in_tube": in_tube, "x_pred": x_pred, "x_ref": np.asarray(x_ref).tolist(),
            "nominal": "mpc" if out is None else "trajectory", "restarted": restarted,
        })
        action = u.astype(self.env.action_space.dtype)
        self._log[-1]["solve_ms"] = 1e3 * (time.perf_counter() - t_call)
        return action, state

    @one_blas_thread
    def start_episode(self, obs) -> float:
        """Prepare an episode that starts at state ``obs``, before its first step (the system at
        rest there): reset the nominal, the tube and the log and, with ``tracking="trajectory"``,
        optimise the trajectory from it (``_start_trajectory``).  Returns the time it took, in
        ms.  The next ``predict`` at that state with ``episode_start`` goes on from it, so that
        time is no control step's; without this call, ``predict`` does the same at the
        episode's first step and counts it in that step's ``solve_ms``
        (``agents.evaluation.run_episode`` calls it and reports the time apart)."""
        x = self._state(obs)
        t0 = time.perf_counter()
        self._reset_episode(x)
        self._prepared = x.copy()
        return 1e3 * (time.perf_counter() - t0)

    def _state(self, obs) -> np.ndarray:
        """The observation as the state vector, checked (finite, of the task's dimension)."""
        if self._controller is None:
            raise ValueError("the agent has not learned yet: call learn(seed) or load(dir)")
        x = np.asarray(obs, float).ravel()
        if x.size != self.task.n_state or not np.all(np.isfinite(x)):
            raise ValueError(f"observation must be a finite vector of length {self.task.n_state}, got {obs!r}")
        return x

    def _reset_episode(self, x) -> None:
        """A new episode from x: the nominal, the tube, the log, the route and, with
        ``tracking="trajectory"``, the trajectory tracked from x."""
        self._controller.reset()
        self._log = []
        self.route.restart()
        self.restarts = 0
        if self._tracker is not None:
            self._start_trajectory(x)
        if self.config.control.gc_freeze:
            collect_and_freeze()

    def _restart_trajectory(self, x) -> bool:
        """Whether to optimise a new trajectory from x (``trajectory_restart``): the current one
        (not failed) has fewer steps left than the tracker re-optimises over, with x outside the
        target."""
        tr = self._tracker
        if not self.config.trajectory.restart or tr is None or tr.solution is None \
                or not tr.solution.ok:
            return False
        return tr.remaining < tr.min_horizon and not self.task.target.contains(x)

    def _start_trajectory(self, x0) -> None:
        """Start tracking from x0: the offline trajectory when it starts at x0, else one
        re-optimised from x0, warm-started with the offline trajectory's shifted candidate from
        x0 (its inputs under the error feedback, rolled out on the model:
        ``TrajectoryTracker.shifted_inputs``; the sampled starts only where that is not
        certified: ``TrajectoryTracker.reoptimise``)."""
        s = self.trajectory
        if s is not None and s.ok and np.array_equal(s.x_bar[0], x0):
            self._tracker.start(x0, solution=s)
        elif s is None or not s.ok:
            self._tracker.start(x0)
        else:
            self._tracker.start(x0, u_init=self._tracker.shifted_inputs(x0, s, 0))

    def _in_cell(self, key: str, z, tol: float = 1e-7) -> bool:
        """Whether z lies in the affine region of cell ``key``: its (closed) polytope's rows from
        neurons and domain walls, the model-validity check of one step. A region face (target,
        obstacle) splits cells without changing the network's affine map, so crossing one keeps
        the model valid."""
        cell = self.complex.cell(key_pattern(key))
        if cell is None:
            return False
        P, bits = cell.polytope, np.asarray(cell.facet_bits)
        rows = bits < self.network.n_neurons                  # neurons; -1: the domain walls
        return bool(np.all(P.A[rows] @ np.asarray(z, float) <= P.b[rows] + tol))

    def episode_log(self) -> list:
        """The per-step record of the current episode (see module docstring)."""
        return list(self._log)

    # ------------------------------------------------------------------ persistence
    def save(self, directory) -> None:
        """Model, complex, plan and config as npz/JSON (no pickle)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.network.save(d / "network.npz")
        self.complex.save(d / "complex")
        np.savez(d / "abstraction.npz", epsilon=self.epsilon)
        (d / "config.json").write_text(self.config.to_json())
        (d / "plan.json").write_text(json.dumps({
            "plan": None if self.plan is None else self.plan.to_dict(),
            "bco": None if self.bco is None else self.bco.to_dict(),
            "bco_guided": None if self.guided is None else self.guided.to_dict()}))
        (d / "report.json").write_text(json.dumps(self.report, indent=2, default=float))
        (d / "loss.json").write_text(json.dumps(getattr(self, "loss_history", {})))
        s = self.trajectory
        if s is not None and s.ok:
            np.savez(d / "trajectory.npz", x_bar=s.x_bar, u_bar=s.u_bar, tube=s.tube_halfwidth,
                     modes=np.array([md.key for md in s.modes]))

    @classmethod
    def load(cls, directory, env) -> "AbstractionAgent":
        """An agent restored by :meth:`save` for ``env`` (same task)."""
        d = Path(directory)
        agent = cls(env, AgentConfig.from_dict(json.loads((d / "config.json").read_text())))
        agent.network = ReLUNetwork.load(d / "network.npz")
        agent.epsilon = np.load(d / "abstraction.npz")["epsilon"]
        agent.report = json.loads((d / "report.json").read_text())
        agent.seed = int(agent.report.get("seed", 0))
        agent._build_abstraction()
        plans = json.loads((d / "plan.json").read_text())
        agent.plan = None if plans["plan"] is None else Plan.from_dict(plans["plan"])
        agent.bco = None if plans["bco"] is None else Plan.from_dict(plans["bco"])
        agent.guided = None if plans.get("bco_guided") is None else Plan.from_dict(plans["bco_guided"])
        loss = d / "loss.json"
        agent.loss_history = json.loads(loss.read_text()) if loss.exists() else {}
        agent.route.set_plan(agent.active_plan)
        if (d / "trajectory.npz").exists():
            agent.trajectory = agent._load_trajectory(d / "trajectory.npz")
        agent._precompute_gains(agent.active_plan)
        agent.warm_up()
        return agent

    def _load_trajectory(self, path) -> MPCSolution:
        """The offline trajectory saved by :meth:`save` (its cells rebuilt from their keys)."""
        t, summary = np.load(path), self.report.get("trajectory") or {}
        modes = [self.complex.cell(key_pattern(str(k))) for k in t["modes"]]
        return MPCSolution(summary.get("status", "optimal"), t["x_bar"], t["u_bar"], modes,
                           len(modes), cost=summary.get("cost", np.inf), tube_halfwidth=t["tube"])
