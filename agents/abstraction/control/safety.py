"""The safety policy of the tube-MPC: which rows of a cell the tube tightens, and which obstacle
faces guard every QP.

A cell (``Cell``: ``pattern``, ``polytope.A`` with per-row ``facet_bits``; -1 for a domain wall)
of a complex cut along the obstacle faces is outside each obstacle by at least one face (bit 1 of
that face). Where a cell is outside an obstacle by a *single* face, that face is what keeps the
nominal out of the obstacle, and the tube must be kept on its far side:

* ``tighten_rows(cell)`` -- the rows the tube tightens (``TubeMPC(tighten_rows=...)``): the
  domain walls (with ``tighten="safety"`` the state walls only: the input walls then bind the
  nominal's inputs only, ``tighten_inputs=False``), the cell's rows on those single obstacle faces,
  and with ``tighten="all"`` also every neuron facet (so the real pair stays in the nominal's
  cell); ``tighten="tube"`` tightens the domain walls (state and input: ``tighten_inputs``) and
  the obstacle faces but no neuron facet, and the tube instead carries the network's departure
  from the nominal cell's map (``needs_deviation``, ``model.deviation``). Faces between free cells (target faces, obstacle faces the cell is not bounded by alone)
  are not tightened: the union of free cells is free, and tightening them would forbid crossing.
* ``guards(cell)`` -- those single faces as half-spaces ``-S_b z <= s_b`` (``TubeMPC(guards=...)``),
  kept and tightened in every QP, also where a face is no facet of the cell (a neuron facet lies
  between the cell and the obstacle) and so would not be tightened as a cell row.

What it does not cover: a cell outside an obstacle by two or more faces (near a box corner) gets no
guard, so a nominal's tube may clip that corner; and under ``tighten="safety"`` the neuron facets
are not tightened, so only the next step of a nominal re-solved every step is certified (under
``tighten="tube"`` the deviation bound covers the later steps).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

TIGHTEN_MODES = ("all", "safety", "tube")


class SafetyPolicy:
    """Tightened rows and obstacle guards of a cell complex's cells (module docstring).

    ``n_state``: state dimension (the first columns of a cell's joint polytope); ``n_neurons``: the
    neuron bits (region-face bits follow); ``obstacle_bits``: per obstacle, the bits of its faces;
    ``flip_set(bit)``: the bits on the same hyperplane as ``bit`` (``CellComplex.flip_set``);
    ``faces``: (S, s) of the region-face bits, bit b of z being [S_b z + s_b >= 0];
    ``tighten``: "all" | "safety"; ``guard``: whether ``guards`` is offered (``guard_fn``).
    """

    def __init__(self, n_state: int, n_neurons: int, obstacle_bits: Sequence, flip_set: Callable,
                 faces: tuple, tighten: str = "all", guard: bool = True):
        if tighten not in TIGHTEN_MODES:
            raise ValueError(f"unknown tighten {tighten!r}; expected one of {TIGHTEN_MODES}")
        self.n_state, self.n_neurons = int(n_state), int(n_neurons)
        self.obstacle_bits = [np.asarray(g, int) for g in obstacle_bits]
        self.flip_set = flip_set
        self.S_faces, self.s_faces = faces
        self.tighten = tighten
        self.guard = bool(guard)

    @classmethod
    def for_complex(cls, complex_, n_state: int, n_obstacles: int, tighten: str = "all",
                    guard: bool = True) -> "SafetyPolicy":
        """The policy of a ``CellComplex`` whose regions are [target, obstacle_1, ...] (the
        agent's order); ``n_obstacles=0`` for a complex not cut along the regions."""
        n_neurons = complex_.network.n_neurons
        groups = [complex_.region_bits[i] for i in range(1, 1 + n_obstacles)]
        S, s0 = complex_.bit_hyperplanes(np.zeros(complex_.n_bits, bool))
        return cls(n_state, n_neurons, groups, complex_.flip_set, (S[n_neurons:], s0[n_neurons:]),
                   tighten, guard)

    def single_faces(self, cell) -> list[int]:
        """Per obstacle the cell is outside of by one face only, that face's bit."""
        pattern = np.asarray(cell.pattern)
        return [int(group[pattern[group]][0]) for group in self.obstacle_bits
                if pattern[group].sum() == 1]

    def obstacle_face_rows(self, cell) -> np.ndarray:
        """Per row of the cell's polytope, whether it lies on one of those faces (a row may carry
        another bit of the face's plane group)."""
        bits = np.asarray(cell.facet_bits)
        mask = np.zeros(bits.size, bool)
        for b in self.single_faces(cell):
            mask |= np.isin(bits, self.flip_set(b))
        return mask

    def tighten_rows(self, cell) -> np.ndarray:
        """Per row of the cell's polytope, whether the tube tightens it (module docstring)."""
        bits = np.asarray(cell.facet_bits)
        mask = bits < 0
        if self.tighten == "safety":    # input walls bind the nominal only (tighten_inputs=False)
            mask &= np.abs(cell.polytope.A[:, :self.n_state]).sum(1) > 0
        if self.tighten == "all":
            mask |= (bits >= 0) & (bits < self.n_neurons)
        return mask | self.obstacle_face_rows(cell)

    def guards(self, cell) -> tuple[np.ndarray, np.ndarray]:
        """The single faces as half-spaces (H, h), H [x; u] <= h, holding on the cell."""
        faces = [b - self.n_neurons for b in self.single_faces(cell)]
        return -self.S_faces[faces], self.s_faces[faces]

    @property
    def tighten_inputs(self) -> bool:
        """Whether the input box is tightened by K E_i (``tighten="all"`` or ``"tube"``)."""
        return self.tighten in ("all", "tube")

    @property
    def needs_deviation(self) -> bool:
        """Whether the tube must carry the network-deviation bound (``tighten="tube"``: the neuron
        facets are not tightened, so the real pair may leave the nominal's cell)."""
        return self.tighten == "tube"

    @property
    def guard_fn(self) -> Callable | None:
        """``guards`` for ``TubeMPC(guards=...)``, or None without obstacles or with guards off."""
        return self.guards if self.obstacle_bits and self.guard else None
