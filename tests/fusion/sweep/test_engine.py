"""The sweep engine: outcomes in plan order, failures reported not fatal, the JSON streamed and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.fusion.sweep.engine import final_document, run_sweep
from vtloc.fusion.sweep.trial import Trial


def square(x: int) -> dict:
    if x == 3:
        raise ValueError("three is refused")
    return {"x": x, "square": np.int64(x * x), "noise": np.random.default_rng(x).normal(size=2)}


def plan(n: int = 5) -> list[Trial]:
    return [Trial(f"x{i}", square, {"x": i}, seed=i) for i in range(n)]


def without_run(doc: dict) -> dict:
    return {**doc, "sweep": {k: v for k, v in doc["sweep"].items() if k != "run"}}


def test_outcomes_come_in_plan_order_and_a_failure_is_one_of_them(tmp_path):
    result = run_sweep(plan(), json_path=tmp_path / "s.json", plan_args={"n": 5}, progress=False)
    assert [o.key for o in result.outcomes] == ["x0", "x1", "x2", "x3", "x4"]
    (failed,) = result.failures
    assert failed.seed == 3 and failed.cause == "ValueError: three is refused"
    assert result.results[2] == {"x": 2, "square": 4, "noise": np.random.default_rng(2).normal(size=2).tolist()}
    doc = json.loads((tmp_path / "s.json").read_text())        # streamed: every outcome is on disk
    assert doc["sweep"]["finished"] == 5 and doc["sweep"]["failed"] == 1 and not doc["sweep"]["complete"]


def test_resume_skips_the_finished_and_reruns_the_failed(tmp_path, monkeypatch):
    path = tmp_path / "s.json"
    first = run_sweep(plan(3), json_path=path, plan_args={"n": 5}, progress=False)
    calls = []
    monkeypatch.setattr(sys.modules[__name__], "square", lambda x: calls.append(x) or {"x": x})
    trials = [Trial(f"x{i}", sys.modules[__name__].square, {"x": i}, seed=i) for i in range(5)]
    resumed = run_sweep(trials, json_path=path, plan_args={"n": 5}, resume=True, progress=False)
    assert calls == [3, 4]                                      # x3 had failed; x4 was never run
    assert resumed.resumed == 3 and [o.result for o in resumed.outcomes[:3]] == [o.result for o in first.outcomes]
    with pytest.raises(InputError, match="n=5"):
        run_sweep(trials, json_path=path, plan_args={"n": 6}, resume=True, progress=False)


def test_resume_without_a_file_runs_everything(tmp_path):
    result = run_sweep(plan(2), json_path=tmp_path / "none.json", plan_args={}, resume=True, progress=False)
    assert result.resumed == 0 and len(result.outcomes) == 2


SCRIPT = """
import sys, time
from vtloc.fusion.sweep.engine import final_document, run_sweep
from vtloc.fusion.sweep.document import write_document
from vtloc.fusion.sweep.trial import Trial

def slow(x, delay):
    time.sleep(delay)
    return {{"x": x, "cube": x ** 3}}

delay = float(sys.argv[2])
trials = [Trial(f"t{{i}}", slow, {{"x": i, "delay": delay}}, seed=i) for i in range(6)]
result = run_sweep(trials, json_path=sys.argv[1], plan_args={{"n": 6}}, resume="--resume" in sys.argv,
                   progress=False, document=lambda outs: {{"cubes": [o.result["cube"] for o in outs]}})
write_document(sys.argv[1], final_document(result, {{"cubes": [r["cube"] for r in result.results]}}, {{"n": 6}}, 6))
"""


def test_a_sweep_killed_halfway_and_resumed_writes_what_an_uninterrupted_one_does(tmp_path):
    script = tmp_path / "sweep.py"
    script.write_text(textwrap.dedent(SCRIPT.format()))
    whole, cut = tmp_path / "whole.json", tmp_path / "cut.json"
    subprocess.run([sys.executable, str(script), str(whole), "0"], check=True)
    proc = subprocess.Popen([sys.executable, str(script), str(cut), "0.5"])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if json.loads(cut.read_text())["sweep"]["finished"] >= 3:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = json.loads(cut.read_text())
    assert not partial["sweep"]["complete"] and 3 <= partial["sweep"]["finished"] < 6
    subprocess.run([sys.executable, str(script), str(cut), "0", "--resume"], check=True)
    resumed = json.loads(cut.read_text())
    assert resumed["sweep"]["run"]["resumed"] == partial["sweep"]["finished"]
    assert without_run(resumed) == without_run(json.loads(whole.read_text()))


def test_the_final_document_holds_the_figures_and_the_complete_sweep():
    result = run_sweep(plan(2), plan_args={"n": 2}, progress=False)
    doc = final_document(result, {"answer": 42}, {"n": 2}, 2)
    assert doc["answer"] == 42 and doc["sweep"]["complete"] and doc["sweep"]["planned"] == 2
    assert set(doc["sweep"]["run"]["timings"]) == {"x0", "x1"}


def test_workers_without_ray_say_how_to_install_it(monkeypatch):
    from vtloc.frontends.core.errors import ConfigError
    from vtloc.fusion.sweep.options import SweepOptions

    monkeypatch.setitem(sys.modules, "ray", None)              # as if Ray were not installed
    with pytest.raises(ConfigError, match=r"pip install -e \".\[cluster\]\""):
        SweepOptions(workers=2).check(None)
    with pytest.raises(ConfigError, match="--resume needs --json"):
        SweepOptions(resume=True).check("-")


def crash(x: int) -> dict:
    if x == 1:
        os._exit(3)                                            # the worker process dies
    return {"x": x}


def test_on_ray_the_outcomes_match_the_serial_run_and_a_lost_worker_is_a_failure():
    ray = pytest.importorskip("ray", reason="Ray is the cluster extra: pip install -e '.[cluster]'")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])   # workers cannot import test modules
    serial = run_sweep(plan(), plan_args={}, progress=False)
    on_ray = run_sweep(plan(), workers=2, plan_args={}, progress=False)
    assert on_ray.backend == "ray" and [o.to_json() for o in on_ray.outcomes] == [o.to_json() for o in serial.outcomes]
    lost = run_sweep([Trial(f"c{i}", crash, {"x": i}, seed=i) for i in range(3)], workers=2, plan_args={},
                     progress=False)
    assert [o.ok for o in lost.outcomes] == [True, False, True]
    assert lost.outcomes[1].seed == 1 and lost.outcomes[1].cause


def blas_threads() -> dict:
    from threadpoolctl import threadpool_info

    return {"threads": sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})}


def test_a_serial_trial_runs_its_blas_on_one_thread_as_a_ray_worker_does():
    """A threaded BLAS sums in another order, so serial and Ray trials would differ in the last digits."""
    from threadpoolctl import threadpool_info

    outside = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    if not outside or max(outside) <= 1:
        pytest.skip("BLAS runs on one thread here anyway: the limit cannot be seen")
    (outcome,) = run_sweep([Trial("t", blas_threads, {}, seed=0)], plan_args={}, progress=False).outcomes
    assert outcome.ok and outcome.result == {"threads": [1]}
