"""Cell keys: one place for the encoding of an activation pattern as a string (section 4.3).

A pattern (one bit per neuron, then one per region face; 1 = active / outside the face) is keyed by
its bit string, as the paper writes patterns ("0100111001"). Every module that stores, compares or
saves cells uses these functions.
"""
from __future__ import annotations

from typing import Any

import numpy as np


def pattern_key(pattern) -> str:
    """Bit string of a pattern, as in the paper ("0100111001")."""
    return (np.asarray(pattern, dtype=bool).view(np.uint8) + 48).tobytes().decode("ascii")


def key_pattern(key: str) -> np.ndarray:
    """The pattern (bool array) of a key; ValueError if ``key`` is not a string of 0/1."""
    if not isinstance(key, str) or set(key) - {"0", "1"}:
        raise ValueError(f"a cell key is a string of 0/1, got {key!r}")
    return np.frombuffer(key.encode(), dtype=np.uint8) == ord("1")


def flipped_key(key: str, bits) -> str:
    """``key`` with the characters at ``bits`` (a tuple of indices) flipped."""
    if len(bits) == 1:
        b = bits[0]
        return key[:b] + ("0" if key[b] == "1" else "1") + key[b + 1:]
    ch = list(key)
    for b in bits:
        ch[b] = "0" if ch[b] == "1" else "1"
    return "".join(ch)


def as_pattern(x: Any) -> np.ndarray:
    """The pattern of a key, a cell (``.pattern``) or a pattern."""
    if isinstance(x, str):
        return key_pattern(x)
    return np.asarray(getattr(x, "pattern", x), dtype=bool)


def hamming(a: Any, b: Any) -> int:
    """|S_a xor S_b| for two patterns, keys or cells."""
    pa, pb = as_pattern(a), as_pattern(b)
    if pa.shape != pb.shape:
        raise ValueError(f"patterns of different lengths {pa.size} and {pb.size}")
    return int(np.count_nonzero(pa ^ pb))
