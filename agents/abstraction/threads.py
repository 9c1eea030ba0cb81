"""One BLAS thread while the agent computes: its matrices are small (a state of 2-6 dimensions,
QPs of a few hundred variables), where a multi-threaded BLAS only adds synchronisation. Measured
on the leg (seed 1, 2 episodes, 2 cores, OpenBLAS's default 2 threads against 1): a control
step's p99 46 ms against 15 ms; under cProfile a Riccati equation of the minimax gain took 16 ms
against 1 ms.

``evaluate.py`` sets ``OPENBLAS_NUM_THREADS=1`` before numpy is imported; a user's own script
usually imports numpy first, so the agent's ``learn``, ``start_episode`` and ``predict`` limit
the BLAS libraries to one thread for their duration (threadpoolctl; the limit is restored on
return, ~20 us a call). Torch's own threads (its OpenMP pool, training the network) are left
as they are.
"""
from __future__ import annotations

from functools import wraps

from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None


def one_blas_thread(method):
    """``method`` run with every loaded BLAS library limited to one thread."""

    @wraps(method)
    def limited(*args, **kwargs):
        global _controller
        if _controller is None:         # made at the first call: the BLAS libraries are loaded
            _controller = ThreadpoolController()
        with _controller.limit(limits=1, user_api="blas"):
            return method(*args, **kwargs)

    return limited
