"""Sweeps (agents/sweep.py, evaluate.py --backend/--resume): unit files are atomic and checked
before they are trusted; a Dask local cluster gives the same records as local processes; an
interrupted run loses only its units in flight and --resume finishes it with the same tables."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import evaluate
from agents import sweep

ROOT = Path(__file__).resolve().parents[1]
TOY = "_sweep_toy:unit"
TOY_CODE = ("_sweep_toy.py",)


def toy_units(tmp_path, n=3, **spec):
    return [sweep.Unit(key=f"toy/{i}", unit={"i": i}, spec={"x": i, **spec}, config={"x": i, **spec},
                       path=tmp_path / "units" / f"toy-{i}.json",
                       artefact_dir=tmp_path / f"blob{i}" if spec.get("files") else None)
            for i in range(n)]


# ------------------------------------------------------------------ unit files

def test_unit_file_round_trip_and_what_is_not_trusted(tmp_path):
    u, = toy_units(tmp_path, 1, files=True)
    payload = sweep.execute(TOY, u.spec, sweep.code_version(ROOT / "tests", TOY_CODE)["hash"], TOY_CODE)
    sweep.write_unit(u, payload)
    status, data = sweep.read_unit(u)
    assert status == "done" and data["result"]["square"] == 0 and math.isnan(data["result"]["nan"])
    assert data["config_hash"] == u.hash and (u.artefact_dir / "blob.bin").read_bytes() == b"\0" * 10
    assert not [p for p in u.path.parent.iterdir() if p.name.startswith(".")], "temp file left behind"
    good = u.path.read_text()

    u.path.write_text(good[: len(good) // 2])                        # truncated (a crash mid-write)
    assert sweep.read_unit(u)[0] == "corrupt"
    u.path.write_text(good.replace('"square":0', '"square":1'))      # edited result
    assert sweep.read_unit(u) == ("corrupt", "the result does not match its digest")
    u.path.write_text(good)
    (u.artefact_dir / "blob.bin").write_bytes(b"x")                   # its artefact changed
    assert sweep.read_unit(u)[0] == "corrupt"
    (u.artefact_dir / "blob.bin").write_bytes(b"\0" * 10)
    other = sweep.Unit(key=u.key, unit=u.unit, spec=u.spec, config={**u.config, "episodes": 2},
                       path=u.path, artefact_dir=u.artefact_dir)
    status, reason = sweep.read_unit(other)                          # another configuration
    assert status == "stale" and "episodes" in reason
    assert sweep.read_unit(u)[0] == "done"


def test_result_text_is_stable_through_json():
    np = pytest.importorskip("numpy")
    text = sweep.dumps_result({"b": np.float64(0.1) * 3, "a": np.arange(3), "n": [float("inf"), None]})
    assert sweep.dumps_result(json.loads(text)) == text and text.startswith('{"b":')


def test_code_version_changes_with_the_source(tmp_path):
    (tmp_path / "m.py").write_text("x = 1\n")
    a = sweep.code_version(tmp_path, ("m.py",))
    (tmp_path / "m.py").write_text("x = 2\n")
    sweep._CODE_VERSION.clear()
    b = sweep.code_version(tmp_path, ("m.py",))
    assert a["hash"] != b["hash"] and a["libraries"] == b["libraries"]
    with pytest.raises(RuntimeError, match="other code than the client"):
        sweep.execute(TOY, {"x": 1}, a["hash"], TOY_CODE)


# ------------------------------------------------------------------ the sweep loop (toy units)

def test_failures_are_reported_and_resume_skips_what_is_done(tmp_path):
    units = toy_units(tmp_path, 3)
    units[1].spec["fail"] = True
    rep = sweep.run_units(units, TOY, resume=True, code_include=TOY_CODE, progress=False)
    assert rep.done == ["toy/0", "toy/2"] and rep.failed[0][0] == "toy/1" and not rep.complete
    assert "fails on purpose" in rep.failed[0][1] and not units[1].path.exists()
    units[1].spec["fail"] = False
    rep = sweep.run_units(units, TOY, resume=True, code_include=TOY_CODE, progress=False)
    assert rep.done == ["toy/1"] and rep.resumed == ["toy/0", "toy/2"] and rep.complete


def test_a_signal_loses_only_the_unit_in_flight(tmp_path):
    units = toy_units(tmp_path, 3)
    units[1].spec["signal_client"] = os.getpid()         # in process: the unit signals itself
    before = signal.getsignal(signal.SIGTERM)
    rep = sweep.run_units(units, TOY, code_include=TOY_CODE, progress=False)
    assert signal.getsignal(signal.SIGTERM) == before    # the handlers are put back
    assert rep.interrupted == signal.SIGTERM and rep.lost == ["toy/1"] and rep.done == ["toy/0"]
    assert [u.path.exists() for u in units] == [True, False, False]


@pytest.mark.parametrize("backend", ["local", "dask"])
def test_a_pool_interrupted_from_a_worker_loses_the_units_in_flight(tmp_path, backend):
    units = toy_units(tmp_path, 3)
    started = tmp_path / "unit2_started"
    units[2].spec.update(sleep=120, marker=str(started))   # started when unit 0 was done
    # unit 1 signals once unit 0 is done and unit 2 has started: both 1 and 2 are in flight
    units[1].spec.update(after=[str(units[0].path), str(started)], signal_client=os.getpid(),
                         sleep=120)
    t0 = time.perf_counter()
    rep = sweep.run_units(units, TOY, backend=backend, jobs=2, code_include=TOY_CODE, progress=False)
    assert rep.interrupted == signal.SIGTERM and rep.lost == ["toy/1", "toy/2"] and rep.done == ["toy/0"]
    assert time.perf_counter() - t0 < 90, "the pool waited for its units in flight"
    assert [u.path.exists() for u in units] == [True, False, False]


def test_dask_reruns_a_unit_whose_worker_was_killed(tmp_path):
    units = toy_units(tmp_path, 3)
    units[1].spec["marker"] = str(tmp_path / "killed-once")
    units[1].spec["kill_worker"] = True
    rep = sweep.run_units(units, TOY, backend="dask", jobs=2, code_include=TOY_CODE, progress=False)
    assert (tmp_path / "killed-once").exists()          # the first try did kill its worker
    assert rep.complete and sorted(rep.done) == ["toy/0", "toy/1", "toy/2"]
    assert json.loads(units[1].path.read_text())["result"]["square"] == 1


# ------------------------------------------------------------------ evaluate.py end to end

@pytest.mark.parametrize("argv, message", [
    (["--address", "tcp://127.0.0.1:8786"], "--address needs --backend dask"),
    (["--backend", "ray"], "invalid choice"),
])
def test_bad_sweep_options_fail_fast(argv, message, capsys):
    with pytest.raises(SystemExit):
        evaluate.parse_args(argv)
    assert message in capsys.readouterr().err


# the smallest run with both kinds of unit: the leg (cheapest abstraction unit) with 60-step
# episodes, and PPO (cheapest RL unit), one seed each, on the quick preset
SMALL = ["--benchmark", "leg", "--preset", "quick", "--seeds", "1", "--episodes", "1",
         "--agent", "abstraction,ppo", "--no-figures", "--env-kwargs", '{"max_episode_steps": 60}']
WALL_CLOCK = {"timing", "solve_ms", "controller_ms_median", "control_step_ms_median",
              "control_step_ms_p99", "offline_s", "training_seconds", "eval_seconds", "total_s",
              "seconds", "start_ms"}


def _no_clock(obj):
    if isinstance(obj, dict):
        return {k: _no_clock(v) for k, v in obj.items() if k not in WALL_CLOCK}
    if isinstance(obj, list):
        return [_no_clock(v) for v in obj]
    return obj


def _tables(out):
    """Every table of a run (CSV rows and results.json), wall-clock entries left out."""
    rows = {}
    for f in sorted(Path(out).glob("leg/*.csv")):
        table = list(csv.reader(open(f)))
        keep = [i for i, h in enumerate(table[0]) if h not in ("controller_ms", "offline_s")]
        rows[f.name] = [[r[i] for i in keep if i < len(r)] for r in table
                        if not (r and (r[0].endswith("_s") or "_ms_" in r[0]))]
    rows["results.json"] = _no_clock(json.loads((Path(out) / "leg" / "results.json").read_text()))
    return rows


def _units(out):
    return {p.name: _no_clock(json.loads(p.read_text())["result"])
            for p in sorted((Path(out) / "leg" / "units").glob("*.json"))}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    assert evaluate.main(SMALL + ["--backend", "local", "--jobs", "1", "--out", str(out)]) == 0
    return out


def test_dask_local_cluster_gives_the_records_of_local_processes(local_run, tmp_path):
    assert evaluate.main(SMALL + ["--backend", "dask", "--jobs", "2", "--out", str(tmp_path)]) == 0
    a, b = _units(local_run), _units(tmp_path)
    assert sorted(a) == ["abstraction-quick-seed0.json", "ppo-quick-seed0.json"] and a == b
    ra = json.loads((local_run / "leg" / "results.json").read_text())
    rb = json.loads((tmp_path / "leg" / "results.json").read_text())
    assert _no_clock(ra["per_episode"]) == _no_clock(rb["per_episode"]) and ra["per_episode"]
    assert _tables(local_run) == _tables(tmp_path)
    hosts = {json.loads(p.read_text())["pid"] for p in (tmp_path / "leg" / "units").glob("*.json")}
    assert os.getpid() not in hosts                     # computed on the cluster's workers


def test_interrupted_run_resumes_to_the_same_tables_and_a_corrupt_unit_is_recomputed(local_run, tmp_path,
                                                                                   capsys):
    out = tmp_path / "run"
    first = out / "leg" / "units" / "abstraction-quick-seed0.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, str(ROOT / "evaluate.py"), *SMALL, "--jobs", "1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 300
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)                                     # well into the second unit (PPO)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGINT, err[-2000:]
    assert "interrupted by SIGINT: lost the 1 unit(s) in flight: leg/ppo/quick/seed0" in err
    assert first.exists() and not (out / "leg" / "units" / "ppo-quick-seed0.json").exists()
    assert not (out / "leg" / "results.json").exists()
    stamp = first.stat().st_mtime_ns

    capsys.readouterr()
    assert evaluate.main(SMALL + ["--jobs", "1", "--resume", "--out", str(out)]) == 0
    assert "units: 1 computed, 1 taken from their files" in capsys.readouterr().err
    assert first.stat().st_mtime_ns == stamp            # taken from its file, not recomputed
    assert _tables(out) == _tables(local_run) and _units(out) == _units(local_run)

    text = first.read_text()                            # a unit file damaged on disk
    first.write_text(text.replace('"model_valid":true', '"model_valid":false', 1))
    assert evaluate.main(SMALL + ["--jobs", "1", "--resume", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "unit leg/abstraction/quick/seed0: corrupt unit file" in err and "digest" in err
    assert "units: 1 computed, 1 taken from their files" in err
    assert first.stat().st_mtime_ns != stamp and first.with_name(first.name + ".corrupt").exists()
    assert _tables(out) == _tables(local_run) and _units(out) == _units(local_run)
