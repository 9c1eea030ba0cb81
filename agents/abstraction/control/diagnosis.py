"""Pre-flight diagnosis after learning: can a certified tube exist with this eps?

Three checks, each with the reason it gives when it fails:

* **Input authority** (per state dimension j): what the inputs can change in one step at a cell,
  a_j = sum_k |B_jk| (u_high_k - u_low_k) / 2 (eq. 14's B of the cells holding the initial state
  and the goal, each with the goal's holding input), against eps_j. A ratio eps_j / a_j >= 1 in an
  actuated dimension means one step of model error can undo all the input can do in that step:
  the tube cannot be steered there. This is the explanation; the verdict rests on the next two.
* **Tightened input box** (only where the tube tightens the inputs, ``tighten="all"``): the input
  bounds of step i shrink by h_{E_i}(K rows), E_i = sum_{k<i} A_K^k W with A_K = A - B K of the
  initial cell; the first step at which that exceeds half the input range is reported.
* **First step**: the controller's first QP from the initial state (and from up to four seeded
  points of the initial set) solved as posed (status OPTIMAL), or, for a tracked trajectory, the
  trajectory's own status.

``certifiable`` is True when the last two pass. It certifies nothing by itself: it says whether the
scheme's certificate can hold at the start, under the assumption |w| <= eps.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


def input_authority(B, u_low, u_high) -> np.ndarray:
    """a_j = sum_k |B_jk| (u_high_k - u_low_k) / 2: how far the inputs move state j in one step."""
    half = (np.asarray(u_high, float) - np.asarray(u_low, float)) / 2
    return np.abs(np.asarray(B, float)) @ half


def input_box_empty_at(A, B, K, eps, u_low, u_high, horizon: int) -> int | None:
    """The first step i <= horizon whose stage-wise tightened input box is empty, else None."""
    A, B, K = (np.asarray(M, float) for M in (A, B, K))
    half = (np.asarray(u_high, float) - np.asarray(u_low, float)) / 2
    AK = A - B @ K
    W = np.diag(np.asarray(eps, float))
    M, t = np.eye(A.shape[0]), np.zeros(K.shape[0])
    for i in range(1, horizon + 1):
        t = t + np.abs(K @ M @ W).sum(1)             # h_{E_i}(K rows), E_i = sum_{k<i} A_K^k W
        if np.any(t >= half):
            return i
        M = AK @ M
    return None


@dataclass
class Diagnosis:
    certifiable: bool
    reasons: list = field(default_factory=list)       # why not (empty when certifiable)
    epsilon: list = field(default_factory=list)
    authority: list = field(default_factory=list)     # per state dim, min over the cells checked
    epsilon_ratio: list = field(default_factory=list)  # eps / authority (inf where unactuated)
    input_box_empty_at: int | None = None
    first_step: list = field(default_factory=list)    # per start checked: its status

    def to_dict(self) -> dict:
        d = asdict(self)
        d["epsilon_ratio"] = [r if np.isfinite(r) else None for r in self.epsilon_ratio]
        return d

    @property
    def summary(self) -> str:
        return "certifiable" if self.certifiable else "not certifiable: " + "; ".join(self.reasons)


def diagnose(epsilon, cells, u_low, u_high, first_step: list, names=None, K=None,
             horizon: int = 0, tighten_inputs: bool = False) -> Diagnosis:
    """The diagnosis (module docstring). ``cells``: the cells to measure the authority on (with
    ``A``, ``B``), the first the initial one (its A, B and the gain ``K`` give the input-box check
    when ``tighten_inputs``); ``first_step``: the statuses of the first steps; ``names``: state
    names for the reasons."""
    eps = np.asarray(epsilon, float)
    n = eps.size
    names = list(names) if names is not None else [f"x{j}" for j in range(n)]
    auth = np.min([input_authority(c.B, u_low, u_high) for c in cells], axis=0) if cells \
        else np.zeros(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(auth > 0, eps / np.where(auth > 0, auth, 1.0), np.inf)
    reasons = []
    empty_at = None
    if tighten_inputs and cells and K is not None:
        empty_at = input_box_empty_at(cells[0].A, cells[0].B, K, eps, u_low, u_high, horizon)
        if empty_at is not None:
            reasons.append(f"the tube's input margin K E_i empties the input box at step {empty_at} "
                           f"of {horizon}")
    bad = [s for s in first_step if str(s) != "optimal"]
    if bad:
        reasons.append(f"the first step is not certified from {len(bad)} of {len(first_step)} "
                       f"starts (status {', '.join(sorted(set(map(str, bad))))})")
    over = [j for j in range(n) if np.isfinite(ratio[j]) and ratio[j] >= 1]
    if reasons and over:
        reasons.append("eps exceeds the one-step input authority in "
                       + ", ".join(f"{names[j]} (eps/authority {ratio[j]:.2g})" for j in over))
    return Diagnosis(not reasons, reasons, eps.tolist(), auth.tolist(), ratio.tolist(), empty_at,
                     [str(s) for s in first_step])
