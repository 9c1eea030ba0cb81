"""What the compiled kernels (numba: ``control.condensed_kernels``, ``cells.network_rollout``)
share: the one form of array they are called with."""
from __future__ import annotations

import numpy as np


def kernel_array(a, dtype=float) -> np.ndarray:
    """``a`` as the kernels take it: C-contiguous and writable (numba compiles a kernel once per
    argument layout and read-only flag, a few seconds each, so every call passes the same)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()
