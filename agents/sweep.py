"""Sweeps of independent work units: local processes (joblib's loky pool) or a Dask cluster,
each finished unit written to its own file at once, so that a run can be resumed.

A *unit* is one piece of work that needs nothing from the others (``evaluate.py``: learn one agent
for one (benchmark, agent, preset, seed) and run its episodes). What it is given is a small
JSON-able *spec*; what it returns is a JSON-able *result* plus, optionally, a few files (seed 0's
saved agent) that travel back as bytes. Heavy objects never ride in a pickled closure: a worker
imports the runner by name (``"module:function"``) and rebuilds what it needs from the spec.

Unit file (``Unit.path``, JSON; written to a temp file beside it, then renamed over it)::

    {"format": "na-control-unit/1",
     "unit": {...},                 # what the unit is (benchmark, agent, preset, seed)
     "config_hash": "<sha256>",     # of the canonical JSON of ``config`` below
     "config": {...},               # everything the result depends on, code version included
     "files": {"name": "<sha256>"}, # artefacts written into Unit.artefact_dir, with their digests
     "result_sha256": "<sha256>",   # of the result's JSON text (compact, keys in their order)
     "wall_s": ..., "host": ..., "pid": ..., "finished": "<UTC ISO time>",
     "result": {...}}

A file is trusted only when it parses, its format, unit and config hash are the expected ones, the
result's digest matches, and every listed artefact exists with its digest; otherwise it is
reported (corrupt, or made with another configuration) and the unit is computed again.

*Code version* (part of every unit's config): the package version, the SHA-256 over the source
files that compute a unit (``code_version``), the library versions the numbers depend on and the
Python version. A git commit is recorded for information only (a worker's copy may have no .git
or uncommitted edits; the source digest catches both). A worker checks that its own code version
is the client's before it runs a unit, so a cluster with mixed installs fails loudly instead of
mixing results.

(Over 500 lines: the unit files, their hashing, the two back-ends and the signal handling share
the one state of a run -- units done, running, failed, lost -- and are tested together.)
"""
from __future__ import annotations

import hashlib
import importlib
import json
import os
import platform
import shutil
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

FORMAT = "na-control-unit/1"
BACKENDS = ("local", "dask")

#: distributions whose versions are part of the code version (the numbers depend on them)
LIBRARIES = ("numpy", "scipy", "torch", "stable-baselines3", "gymnasium", "mujoco", "osqp",
             "qpsolvers", "daqp", "highspy", "highway-env", "networkx")


# ------------------------------------------------------------------ hashing, code version

def canonical(obj) -> str:
    """JSON with sorted keys and no spaces: the text a config hash is taken of."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_plain)


def digest(text_or_bytes) -> str:
    b = text_or_bytes.encode() if isinstance(text_or_bytes, str) else text_or_bytes
    return hashlib.sha256(b).hexdigest()


def _plain(obj):
    """JSON fallback for numpy values and paths (exact: float64 values print round-trip)."""
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-able: {type(obj).__name__}")


def dumps_result(obj) -> str:
    """A result's JSON text: compact, keys in their order, NaN/inf allowed. ``json.loads`` then
    ``dumps_result`` gives the same text back, which is what the result digest relies on."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=True, default=_plain)


_CODE_VERSION: dict = {}


def code_version(root, include=("evaluate.py", "agents", "na_envs", "assets"),
                 package="na-control") -> dict:
    """What "the same code" means for a unit: package version, SHA-256 over the source files
    under ``root`` (``include``: files or folders; ``*.py`` and ``*.xml``, relative paths and
    bytes), library versions and Python version; ``hash`` over all of it. Cached per process."""
    from importlib import metadata

    key = (str(root), tuple(include), package)
    if key in _CODE_VERSION:
        return _CODE_VERSION[key]
    root = Path(root)
    h = hashlib.sha256()
    files = []
    for item in include:
        p = root / item
        if p.is_file():
            files.append(p)
        elif p.is_dir():
            files += [f for f in p.rglob("*") if f.suffix in (".py", ".xml")
                      and "__pycache__" not in f.parts and f.is_file()]
    for f in sorted(files, key=lambda f: f.relative_to(root).as_posix()):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")

    def version(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    out = {"package": version(package), "source_sha256": h.hexdigest(), "source_files": len(files),
           "libraries": {d: version(d) for d in LIBRARIES},
           "python": platform.python_version()}
    out["hash"] = digest(canonical(out))
    _CODE_VERSION[key] = out
    return out


def git_commit(root) -> str | None:
    """``HEAD`` of the checkout at ``root`` (+ "-dirty" with uncommitted changes), for the record."""
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        if not head:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


# ------------------------------------------------------------------ units and unit files

@dataclass
class Unit:
    """One piece of work. ``spec``: what the runner gets; ``config``: what its result depends on
    (hashed; the spec's contents plus the code version); ``path``: its unit file;
    ``artefact_dir``: where the files it returns are written (or None)."""

    key: str
    unit: dict
    spec: dict
    config: dict
    path: Path
    artefact_dir: Path | None = None
    hash: str = field(init=False)

    def __post_init__(self):
        self.path = Path(self.path)
        self.artefact_dir = None if self.artefact_dir is None else Path(self.artefact_dir)
        self.hash = digest(canonical(self.config))


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _write_artefacts(directory: Path, files: dict, stamp: dict) -> dict:
    """``files`` (relative name -> bytes) into ``directory``, replacing it whole: written into a
    temp folder beside it, then swapped in. Returns {name: sha256}."""
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = directory.with_name(f".{directory.name}.tmp-{os.getpid()}")
    old = directory.with_name(f".{directory.name}.old-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    digests = {}
    for name, data in sorted(files.items()):
        p = tmp / name
        if ".." in Path(name).parts or Path(name).is_absolute():
            raise ValueError(f"artefact name {name!r} leaves its folder")
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        digests[name] = digest(data)
    (tmp / "unit.json").write_text(json.dumps(stamp, indent=2))
    if directory.exists():
        os.replace(directory, old)
    os.replace(tmp, directory)
    shutil.rmtree(old, ignore_errors=True)
    return digests


def pack_dir(directory) -> dict:
    """Every file under ``directory`` as {relative posix name: bytes} (what a unit returns)."""
    d = Path(directory)
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def write_unit(unit: Unit, payload: dict, git: str | None = None) -> Path:
    """The unit file of a finished unit (its artefacts first, the file last: it marks the unit
    complete), each write atomic."""
    files = {}
    if payload.get("files"):
        if unit.artefact_dir is None:
            raise ValueError(f"unit {unit.key} returned files but has no artefact folder")
        files = _write_artefacts(unit.artefact_dir, payload["files"],
                                 {"unit": unit.unit, "config_hash": unit.hash})
    text = payload["result_text"]
    meta = {"format": FORMAT, "unit": unit.unit, "config_hash": unit.hash, "config": unit.config,
            "files": files, "result_sha256": digest(text), "wall_s": payload.get("wall_s"),
            "host": payload.get("host"), "pid": payload.get("pid"), "git": git,
            "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    head = json.dumps(meta, indent=1, sort_keys=True, default=_plain)
    _atomic_write(unit.path, head[:-1].rstrip() + ',\n "result": ' + text + "\n}\n")
    return unit.path


def read_unit(unit: Unit):
    """(status, data): ("done", the unit file's content), or ("missing" | "stale" | "corrupt",
    a reason). "stale": a sound file made with another configuration or code version."""
    if not unit.path.exists():
        return "missing", "no unit file"
    try:
        data = json.loads(unit.path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return "corrupt", f"unreadable ({type(err).__name__}: {err})"
    if not isinstance(data, dict) or data.get("format") != FORMAT or "result" not in data:
        return "corrupt", f"not a {FORMAT} file"
    if data.get("unit") != json.loads(canonical(unit.unit)):
        return "corrupt", f"holds another unit ({data.get('unit')})"
    if digest(dumps_result(data["result"])) != data.get("result_sha256"):
        return "corrupt", "the result does not match its digest"
    if data.get("config_hash") != unit.hash:
        changed = sorted(k for k in set(unit.config) | set(data.get("config") or {})
                         if canonical((data.get("config") or {}).get(k)) != canonical(unit.config.get(k)))
        return "stale", f"made with another configuration (differs in: {', '.join(changed) or '?'})"
    for name, sha in (data.get("files") or {}).items():
        p = (unit.artefact_dir or unit.path.parent) / name
        try:
            ok = digest(p.read_bytes()) == sha
        except OSError:
            ok = False
        if not ok:
            return "corrupt", f"artefact {p} is missing or changed"
    return "done", data


# ------------------------------------------------------------------ the worker side

def _import(runner: str):
    module, _, name = runner.partition(":")
    return getattr(importlib.import_module(module), name)


def execute(runner: str, spec: dict, code_hash: str | None = None, code_include=None) -> dict:
    """Run one unit (on a worker): check that this process's code version (of the source beside
    the runner's module) is ``code_hash``, call ``runner(spec)`` (``"module:fn"``, returning
    {"result": ..., "files": {...}}) and return the result as JSON text."""
    fn = _import(runner)
    if code_hash is not None:
        root = Path(sys.modules[runner.partition(":")[0]].__file__).resolve().parent
        mine = code_version(root, tuple(code_include))
        if mine["hash"] != code_hash:
            raise RuntimeError(
                f"this worker ({socket.gethostname()}) runs other code than the client: code version "
                f"{mine['hash'][:12]} (source {mine['source_sha256'][:12]} under {root}, libraries "
                f"{mine['libraries']}) != {code_hash[:12]}; install the same commit and libraries "
                f"on every machine")
    t0 = time.perf_counter()
    out = fn(spec)
    return {"result_text": dumps_result(out["result"]), "files": out.get("files") or {},
            "wall_s": time.perf_counter() - t0, "host": socket.gethostname(), "pid": os.getpid()}


def _execute_in(root, runner, spec, code_hash, code_include):
    """``execute`` in a worker process, with the client's source folder ``root`` first on
    sys.path where it exists there (a local cluster of a checkout that is not installed)."""
    if root is not None and Path(root).is_dir() and str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return execute(runner, spec, code_hash, code_include)


# ------------------------------------------------------------------ backends

class Interrupted(BaseException):
    """SIGINT or SIGTERM reached the client (a BaseException, as KeyboardInterrupt is, so that
    no ``except Exception`` in a unit running in process swallows it)."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _LocalPool:
    """joblib's process pool (loky), ``jobs`` workers."""

    name = "local"

    def __init__(self, jobs):
        self.jobs = jobs
        self._new()

    def _new(self):
        from joblib.externals.loky import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(max_workers=self.jobs)

    def capacity(self):
        return self.jobs

    def describe(self):
        return f"local, {self.jobs} processes"

    def submit(self, unit, call):
        try:
            return self.pool.submit(*call)
        except Exception:           # a broken pool (a worker was killed): start a fresh one
            self.pool.shutdown(wait=False, kill_workers=True)
            self._new()
            return self.pool.submit(*call)

    def wait(self, futures, timeout):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(futures, timeout=timeout, return_when=FIRST_COMPLETED)
        return done

    @staticmethod
    def result(future):
        return future.result()

    @staticmethod
    def lost_worker(err) -> bool:
        from joblib.externals.loky.process_executor import BrokenProcessPool, TerminatedWorkerError

        return isinstance(err, (BrokenProcessPool, TerminatedWorkerError))

    def close(self, now=False):
        self.pool.shutdown(wait=not now, kill_workers=now)


class _DaskPool:
    """A Dask cluster: the one at ``address``, or a local cluster of ``jobs`` one-thread worker
    processes. A worker that dies mid-unit makes the scheduler run the unit again elsewhere (up
    to ``distributed.scheduler.allowed-failures`` times); only then does the unit fail."""

    name = "dask"

    def __init__(self, jobs, address=None):
        import logging

        from distributed import Client, LocalCluster

        self.cluster = None
        if address:
            self.client = Client(address, timeout="60s")
        else:
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        self.client.wait_for_workers(1, timeout=300)
        self.address = self.client.scheduler.address

    def capacity(self):
        return max(1, sum(self.client.nthreads().values()))

    def describe(self):
        where = "local cluster" if self.cluster is not None else self.address
        workers = len(self.client.nthreads())
        return f"dask {where}, {workers} worker{'s' * (workers != 1)}"

    def submit(self, unit, call):
        return self.client.submit(*call, key=f"unit-{unit.key.replace('/', '-')}-{unit.hash[:10]}",
                                  pure=False)

    def wait(self, futures, timeout):
        from distributed import wait
        from distributed.utils import TimeoutError as DaskTimeout

        try:
            return wait(futures, timeout=timeout, return_when="FIRST_COMPLETED").done
        except (DaskTimeout, TimeoutError):
            return set()

    @staticmethod
    def result(future):
        return future.result()

    @staticmethod
    def lost_worker(err) -> bool:
        from distributed.scheduler import KilledWorker

        return isinstance(err, KilledWorker)

    def close(self, now=False):
        try:
            self.client.close(timeout=10 if now else 30)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10 if now else 30)


class _InProcess:
    """Units one after another in this process (``--jobs 1`` or a single unit)."""

    name = "local"

    def capacity(self):
        return 1

    def describe(self):
        return "local, in process"

    def close(self, now=False):
        pass


# ------------------------------------------------------------------ the sweep

@dataclass
class SweepReport:
    done: list = field(default_factory=list)        # unit keys computed in this run
    resumed: list = field(default_factory=list)     # unit keys taken from their files
    failed: list = field(default_factory=list)      # (key, reason)
    lost: list = field(default_factory=list)        # unit keys in flight when interrupted
    interrupted: int | None = None                  # the signal number
    backend: str = ""
    recomputed: list = field(default_factory=list)  # (key, status, reason) of untrusted files

    @property
    def complete(self) -> bool:
        return not self.failed and not self.lost and self.interrupted is None


def _say(msg):
    from tqdm.auto import tqdm

    tqdm.write(msg, file=sys.stderr)


def run_units(units, runner: str, backend="local", jobs=1, address=None, resume=False,
              code_include=None, git=None, progress=True) -> SweepReport:
    """Compute every unit of ``units`` not already done (``resume``: a trusted unit file), each
    written to its file as soon as it finishes. ``code_include``: what :func:`code_version` hashes
    beside the runner's module, for the workers' check (None: no check). Never raises for a failed
    unit or an interruption: see the report."""
    from tqdm.auto import tqdm

    report = SweepReport(backend=backend)
    todo = []
    for u in units:
        status, info = read_unit(u) if resume else ("missing", None)
        if status == "done":
            report.resumed.append(u.key)
            continue
        if status in ("corrupt", "stale"):
            _say(f"unit {u.key}: {status} unit file {u.path} ({info}): computing it again")
            report.recomputed.append((u.key, status, info))
            if status == "corrupt":
                try:
                    os.replace(u.path, u.path.with_name(u.path.name + ".corrupt"))
                except OSError:
                    pass
        todo.append(u)
    if not todo:
        return report

    module = runner.partition(":")[0]
    _import(runner)
    root = Path(sys.modules[module].__file__).resolve().parent
    include = tuple(code_include) if code_include is not None else None
    code_hash = code_version(root, include)["hash"] if include is not None else None
    if backend == "dask":
        pool = _DaskPool(jobs, address)
    elif backend == "local":
        pool = _InProcess() if min(jobs, len(todo)) <= 1 else _LocalPool(min(jobs, len(todo)))
    else:
        raise ValueError(f"unknown backend {backend!r}; choose from {list(BACKENDS)}")
    report.backend = pool.describe()
    bar = tqdm(total=len(units), initial=len(report.resumed), desc=f"units ({pool.describe()})",
               unit="unit", disable=not progress, leave=False, file=sys.stderr)
    running: dict = {}          # future (or the unit key, in process) -> unit

    shown = [None]

    def show():
        text = (f"done {len(report.done) + len(report.resumed)}, running {len(running)}, "
                f"failed {len(report.failed)}" + (f", resumed {len(report.resumed)}" if report.resumed else ""))
        if text != shown[0]:        # redraw on a change only (a log file gets no flood)
            shown[0] = text
            bar.set_postfix_str(text)

    def finished(u, payload):
        write_unit(u, payload, git)
        report.done.append(u.key)
        show()
        bar.update(1)

    def failed(u, err):
        reason = f"{type(err).__name__}: {err}"
        report.failed.append((u.key, reason))
        _say(f"unit {u.key} failed: {reason}")
        show()

    previous = {}

    def on_signal(signum, frame):
        raise Interrupted(signum)

    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            previous[s] = signal.signal(s, on_signal)
    pending = list(todo)
    try:
        show()
        if isinstance(pool, _InProcess):
            while pending:
                u = pending.pop(0)
                running[u.key] = u
                show()
                try:
                    payload = execute(runner, u.spec, code_hash, include)
                except Interrupted:
                    raise
                except Exception as err:  # noqa: BLE001  (a unit's failure is reported, not fatal)
                    running.pop(u.key)
                    failed(u, err)
                    continue
                running.pop(u.key)
                finished(u, payload)
        else:
            while pending or running:
                while pending and len(running) < pool.capacity():
                    u = pending.pop(0)
                    running[pool.submit(u, (_execute_in, root, runner, u.spec, code_hash,
                                            include))] = u
                show()
                for fut in pool.wait(list(running), timeout=1.0):
                    u = running.pop(fut)
                    try:
                        payload = pool.result(fut)
                    except Interrupted:
                        running[fut] = u
                        raise
                    except Exception as err:  # noqa: BLE001
                        if pool.lost_worker(err):
                            err = RuntimeError(f"its worker died ({type(err).__name__}: {err})")
                        failed(u, err)
                        continue
                    finished(u, payload)
    except (Interrupted, KeyboardInterrupt) as exc:
        report.interrupted = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        report.lost = sorted(u.key for u in running.values())
        for s in previous:      # a second signal while shutting down ends the process
            signal.signal(s, signal.SIG_DFL)
        try:
            if not isinstance(pool, _InProcess):
                for fut in running:
                    fut.cancel()
        finally:
            bar.close()
            pool.close(now=True)
            pool = None
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if pool is not None:
            bar.close()
            pool.close()
    return report
