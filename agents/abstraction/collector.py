"""The cyclic garbage collector kept off the long-lived objects during an episode's steps.

CPython's collector runs when allocations pass a threshold, in whatever call makes them. A
collection of the oldest generation traverses every tracked object: after learning, the cell
complex, the gains and the cached condensed QPs, ~110 000 objects on the vehicle, 69 ms in one
control step (measured on a saved vehicle agent, second episode). At each episode start the
agent (``AbstractionAgent._reset_episode``, ``control.gc_freeze``) collects everything and then
moves the live objects to the permanent generation (``gc.freeze``): a collection during the
steps traverses only the objects made since. The frozen ones are unfrozen and collected again
at the next episode start, so cyclic garbage among them is freed then and nothing accumulates.
That full collection is part of the episode's start, timed apart from its steps
(``AbstractionAgent.start_episode``). It changes no result, only when memory is reclaimed.
"""
from __future__ import annotations

import gc


def collect_and_freeze() -> None:
    """Collect all cyclic garbage (the frozen objects included), then freeze the live objects."""
    gc.unfreeze()
    gc.collect()
    gc.freeze()
