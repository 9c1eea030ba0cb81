"""The statuses of QP solves, tube-MPC solutions and control steps, as one enum.

Members compare equal to their string values (``Status.OPTIMAL == "optimal"``) and are written
to JSON as those strings, so logs and results files read as plain words.

QP (``qp.QPResult.status``): OPTIMAL, INFEASIBLE, UNBOUNDED, MAX_ITER, INACCURATE, ERROR.
Tube-MPC solution (``tube_mpc.MPCSolution.status``; ``ok`` for the first four):

* OPTIMAL -- the QP was solved as posed (terminal set met exactly where there is one);
* SHORT_HORIZON -- solved over a shortened horizon (the full one was infeasible);
* RELAXED -- solved with the terminal constraint softened and slack > 0 (only a cost then);
* UNCERTIFIED -- a trajectory whose inputs and rollout are kept although the cell-constrained QP
  failed (consistent with the model, but not kept in its cells with the tube's margins);
* a QP failure (INFEASIBLE, ...).

* BEST_EFFORT -- the best-effort QP (``TubeMPC.solve_relaxed`` of a tube-free MPC): the nominal
  keeps the domain, the input box and the obstacle guards as hard rows, its cell rows dropped;
  no tube, so nothing is certified.

Control step (``controller.StepInfo.status``): a solution's status, or, when no solution exists,
FALLBACK_SHIFTED (the previous plan shifted by one step), FALLBACK_GAIN (a stabilising gain
toward the reference: u = u_ref - K (x - x_ref), clipped) or FALLBACK_HOLD (the reference input,
or the last action, held: only without a best-effort MPC, or where no cell holds the state).

Certification of a step (``CERTIFIED``, and per step ``StepInfo.certified``): the QP with the
scheme's tube was solved as posed (OPTIMAL); with the network-deviation tube also a step that goes
on along such a plan while the state is in its tube (``controller``); along a tracked trajectory
also a step whose model prediction at the applied input, widened by W, lies in the tube's next
cross-section (``trajectory.TrajectoryTracker``). What that certifies depends on the scheme
(README, "What is and is not guaranteed").
"""
from __future__ import annotations

from enum import Enum


class Status(str, Enum):
    OPTIMAL = "optimal"
    SHORT_HORIZON = "short_horizon"
    RELAXED = "relaxed"
    UNCERTIFIED = "uncertified"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    INACCURATE = "inaccurate"
    ERROR = "error"
    BEST_EFFORT = "best_effort"
    FALLBACK_SHIFTED = "fallback_shifted"
    FALLBACK_GAIN = "fallback_gain"
    FALLBACK_HOLD = "fallback_hold"

    def __str__(self) -> str:       # the value, as for enum.StrEnum (Python >= 3.11)
        return self.value


SOLVED = frozenset({Status.OPTIMAL, Status.SHORT_HORIZON, Status.RELAXED, Status.UNCERTIFIED})
"""Solution statuses with a usable nominal (``MPCSolution.ok``)."""

CERTIFIED = frozenset({Status.OPTIMAL})
"""Step statuses that count as certified: solved as posed with the scheme's tube."""
UNCERTIFIED = frozenset({Status.SHORT_HORIZON, Status.RELAXED, Status.UNCERTIFIED, Status.BEST_EFFORT})
"""Step statuses with a nominal that is not certified; the FALLBACK_* statuses have none."""
