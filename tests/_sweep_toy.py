"""Toy units for tests/test_sweep.py: cheap, and able to fail, kill their worker or signal the
client on purpose (imported by name on the workers, as evaluate.run_unit is)."""
import os
import signal
import time
from pathlib import Path


def unit(spec):
    x = spec["x"]
    marker = spec.get("marker")
    first_try = marker is not None and not Path(marker).exists()
    if first_try:
        Path(marker).write_text(str(os.getpid()))
    if spec.get("fail"):
        raise ValueError(f"unit {x} fails on purpose")
    if spec.get("kill_worker") and first_try:
        os.kill(os.getpid(), signal.SIGKILL)      # the worker dies mid-unit, once
    after = spec.get("after") or []
    for path in [after] if isinstance(after, str) else after:     # other units' files first
        while not Path(path).exists():
            time.sleep(0.05)
    if spec.get("signal_client"):                 # the client is this process or its parent
        os.kill(spec["signal_client"], signal.SIGTERM)
        time.sleep(spec.get("sleep", 0))
    time.sleep(spec.get("sleep", 0))
    files = {"blob.bin": bytes([x % 256]) * 10} if spec.get("files") else {}
    return {"result": {"x": x, "square": x * x, "nan": float("nan"), "pid": None}, "files": files}
