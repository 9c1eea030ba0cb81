"""The moves of the cell planners: which cells a pattern can move to (section 4.3).

All planners work on the *lazy* complex (``complex.cell(pattern)``, ``complex.neighbours(pattern)``)
and see cells only through ``cell.key`` / ``cell.pattern``. The graph is the one section 4.3
defines: from pattern S_m the candidate successors are the non-empty, non-barrier patterns S_n
with 1 <= |S_m xor S_n| <= N_max, weighted by the caller's transition cost d(S_m, S_n)
(``inf`` = no edge). Two ways to enumerate the candidates:

* ``"flips"`` — Alg. 1 as written: every pattern with 1..N_max flipped bits, one ``complex.cell``
  (an LP, cached by the complex) per pattern; sum_{i<=N_max} C(N, i) per expansion (section 4.4.1).
* ``"facets"`` — walk facet neighbours (Def. 11) monotonically away from S_m: flip-by-flip chains
  of ``complex.neighbours`` that increase the Hamming distance by one each step. For a net with one
  hidden layer (plus region-face bits) the cells form a hyperplane arrangement and this finds
  exactly the non-empty patterns within N_max flips (a generic segment between two cells crosses
  only the hyperplanes they differ in, once each), with far fewer LPs. For deeper nets it is a
  subset. With N_max = 1 it is the facet-neighbour graph. The planners let the walk pass only
  through non-barrier cells, so a multi-bit move is offered only when a chain of adjacent free
  cells realises it; ``"flips"`` cannot tell and may cut across a barrier's corner.

Coincident faces: when faces of several regions (or a face and a first-layer neuron) lie on one
hyperplane, crossing it flips all their bits at once (``complex.plane_groups``); such a group counts
as one flip everywhere here ("flipped bits" below means flipped hyperplanes, :func:`move_distance`),
so the crossing is a facet move for N_max = 1. Without coincident faces nothing changes.

``targets`` and ``barrier`` are either predicates ``cell -> bool`` or collections of cell keys.
``start`` is a Cell, a pattern (bool array) or a key string.
"""
from __future__ import annotations

import itertools
from typing import Any, Callable, Iterator

import numpy as np

from ..cells.keys import as_pattern, hamming, pattern_key

CANDIDATE_MODES = ("flips", "facets")


def resolve_cell(complex_: Any, start: Any) -> Any:
    """A Cell from a Cell, a pattern or a key; ValueError if the pattern is empty or malformed."""
    if hasattr(start, "key") and hasattr(start, "pattern"):
        return start
    pat = as_pattern(start)
    if pat.ndim != 1 or pat.size != complex_.n_bits:
        raise ValueError(f"start pattern must have {complex_.n_bits} bits, got shape {pat.shape}")
    cell = complex_.cell(pat)
    if cell is None:
        raise ValueError(f"start pattern {pattern_key(pat)} is an empty cell")
    return cell


def as_predicate(spec: Any, what: str) -> Callable[[Any], bool]:
    """``spec`` as a predicate on cells: a callable, a collection of keys, or None (never)."""
    if spec is None:
        return lambda cell: False
    if callable(spec):
        return lambda cell: bool(spec(cell))
    if isinstance(spec, (str, bytes)):
        raise ValueError(f"{what} must be a predicate or a collection of keys, got the string {spec!r}")
    keys = frozenset(getattr(c, "key", c) if not isinstance(c, str) else c for c in spec)
    return lambda cell: cell.key in keys


def _flip_units(complex_: Any, n_bits: int) -> list[tuple]:
    """The units a move flips: with coincident faces (the complex's ``plane_groups``, bits on one
    hyperplane that change together) a unit is a whole group, else one bit; in order of their
    first bit."""
    groups = getattr(complex_, "plane_groups", None) or []
    unit_of = [(k,) for k in range(n_bits)]
    for g in groups:
        t = tuple(int(k) for k in g)
        for k in t:
            unit_of[k] = t
    return [u for k, u in enumerate(unit_of) if u[0] == k]


def _unit_mask(complex_: Any, n_bits: int) -> int | None:
    """Int mask (key-integer bit positions) of the first bit of each unit, so that |S_m xor S_n|
    in hyperplanes is popcount(xor & mask); None when every unit is one bit."""
    groups = getattr(complex_, "plane_groups", None) or []
    if not groups:
        return None
    mask = (1 << n_bits) - 1
    for g in groups:
        for k in g[1:]:
            mask &= ~(1 << (n_bits - 1 - int(k)))
    return mask


def move_distance(complex_: Any, a: Any, b: Any) -> int:
    """Hyperplanes crossed between two cells: |S_a xor S_b| with each group of coincident faces
    counted once (``complex.plane_distance``); the Hamming distance on complexes without it."""
    dist = getattr(complex_, "plane_distance", None)
    return int(dist(as_pattern(a), as_pattern(b))) if dist is not None else hamming(a, b)


def _lps(complex_: Any) -> int:
    stats = getattr(complex_, "stats", None)
    return int(stats.get("lps", 0)) if isinstance(stats, dict) else 0


# --------------------------------------------------------------------------- candidates
def candidate_cells(complex_: Any, cell: Any, n_max: int = 1, mode: str = "flips",
                    through: Callable[[Any], bool] | None = None,
                    memo: dict | None = None,
                    skip_key: Callable[[str], bool] | None = None,
                    certify: Callable[[Any, Any], bool] | None = None) -> Iterator[Any]:
    """Non-empty cells S_n with 1 <= |S_m xor S_n| <= n_max from ``cell`` = S_m (see module doc).

    Yielded in order of the number of flipped bits, each cell once. Barrier filtering is left to
    the caller. ``through`` (``"facets"`` mode only): a predicate on cells; the walk does not
    continue from cells where it is False, so a multi-bit move is offered only if a chain of
    adjacent admissible cells realises it (pass "not a barrier" to forbid cutting an obstacle's
    corner; ``"flips"`` mode, as Alg. 1, cannot tell and may jump across barrier cells).
    ``memo``: a dict the caller keeps for one search, caching ``complex.neighbours`` per key.
    ``skip_key``: a predicate on pattern keys (e.g. "is a barrier", decided from the key); cells
    it accepts are not yielded and, where possible, not built (``complex.neighbours(skip_key=)``).

    ``certify(S_m, S_n)``: the certificate of a move across more than one hyperplane (such cells
    share no facet): only moves it accepts are yielded, in both modes (e.g.
    :meth:`CellLabels.segment_free`: the segment between the centres avoids every obstacle).
    The planners pass the same ``mode`` and ``certify`` to BCO and to the exact search, so both
    search one move set. Single-hyperplane moves need none: for one hidden layer the segment
    between two cells one flip apart crosses that hyperplane only.

    Coincident faces (``complex.plane_groups``: bits of several regions or neurons on one
    hyperplane, which a crossing flips together) count as ONE flip: ``"flips"`` flips whole groups
    and ``"facets"`` measures |S_m xor S_n| in hyperplanes (:func:`move_distance`); without such
    groups both are exactly the bitwise rules.
    """
    if not isinstance(n_max, (int, np.integer)) or n_max < 1:
        raise ValueError(f"n_max must be an int >= 1, got {n_max!r}")
    if mode not in CANDIDATE_MODES:
        raise ValueError(f"candidate mode must be one of {CANDIDATE_MODES}, got {mode!r}")
    if certify is not None and n_max > 1:
        for other in candidate_cells(complex_, cell, n_max, mode, through, memo, skip_key):
            if move_distance(complex_, cell, other) <= 1 or certify(cell, other):
                yield other
        return
    base = np.asarray(cell.pattern, dtype=bool)
    if mode == "flips":
        units = _flip_units(complex_, base.size)
        n_max = min(int(n_max), len(units))
        for i in range(1, n_max + 1):
            for combo in itertools.combinations(units, i):
                pat = base.copy()
                pat[[k for u in combo for k in u]] ^= True
                if skip_key is not None and skip_key(pattern_key(pat)):
                    continue
                other = complex_.cell(pat)
                if other is not None:
                    yield other
        return
    mask = _unit_mask(complex_, base.size)
    n_max = min(int(n_max), base.size)
    seen = {cell.key}
    frontier = [cell]
    base_bits = int(cell.key, 2)      # |S_m xor S_n| = popcount of the xor of the keys (bit strings)
    for level in range(1, n_max + 1):
        nxt = []
        for c in frontier:
            nbs = None if memo is None else memo.get(c.key)
            if nbs is None:
                nbs = complex_.neighbours(c) if skip_key is None else complex_.neighbours(c, skip_key=skip_key)
                if memo is not None:
                    memo[c.key] = nbs
            for nb in nbs:
                if nb.key in seen:
                    continue
                # monotone: one more differing bit than its predecessor
                x = int(nb.key, 2) ^ base_bits
                if (x if mask is None else x & mask).bit_count() == level:
                    seen.add(nb.key)
                    nxt.append(nb)
        nxt.sort(key=lambda c: c.key)
        yield from nxt
        if level < n_max:
            frontier = nxt if through is None else [c for c in nxt if through(c)]


