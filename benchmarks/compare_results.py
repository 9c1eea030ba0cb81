#!/usr/bin/env python
"""Compare two ``evaluate.py`` output folders: every value of every ``results.json`` equal, except
wall-clock fields (keys containing _ms, _s, ms_, seconds, timing, wall); floats to 1e-12 relative.

    python benchmarks/compare_results.py results_before/ results_after/

Prints, per results.json, the number of episodes and of differences (the first 20 of them), and
the total. Used to show that a change leaves behaviour unchanged (docs/experiments.md).
"""
import json
import math
import sys
from pathlib import Path

TIMING = ("_ms", "_s", "ms_", "seconds", "timing", "wall")


def _is_timing(key: str) -> bool:
    return any(t in key for t in TIMING)


def compare(a, b, path: str, out: list) -> None:
    """Append to ``out`` one line per difference between ``a`` and ``b`` below ``path``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if _is_timing(str(k)):
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'the second' if k in b else 'the first'}")
            else:
                compare(a[k], b[k], f"{path}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} vs {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            compare(x, y, f"{path}[{i}]", out)
    elif isinstance(a, float) or isinstance(b, float):
        same = a is not None and b is not None and (
            a == b or (math.isfinite(a) and abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))))
        if not same:
            out.append(f"{path}: {a!r} vs {b!r}")
    elif a != b:
        out.append(f"{path}: {a!r} vs {b!r}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__)
        return 2
    first, second = Path(argv[0]), Path(argv[1])
    total = 0
    for f in sorted(first.rglob("results.json")):
        g = second / f.relative_to(first)
        if not g.exists():
            print(f"{f.relative_to(first)}: missing in {second}")
            total += 1
            continue
        a, out = json.loads(f.read_text()), []
        compare(a, json.loads(g.read_text()), "", out)
        print(f"{f.relative_to(first)}: {len(a.get('per_episode', []))} episodes, {len(out)} differences")
        for line in out[:20]:
            print("   ", line)
        total += len(out)
    print("differences in all:", total)
    return 0 if total == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
