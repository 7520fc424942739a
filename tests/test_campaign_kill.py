"""A campaign killed with SIGKILL resumes to the same results: nothing lost, nothing
duplicated, nothing hung (issue 21).

The campaign runs in a subprocess (its own session, so the kill takes its Dask cluster too)
under a hard timeout, with a cheap task function (no JAX: the test is of the runner and the
store, not of the fits). First the client is killed after its first results; then, in the
resumed run, its only worker and the nanny's restart window are outrun (no worker left for
longer than ``no_worker_timeout_s``): the client must stop with ``CampaignStalled`` rather
than block; a third run finishes the rest."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jaxcab.campaign import Store, parse_spec

SPEC = """
name = "kill"
[mock]
n_pix = 90
[fit]
methods = ["cab"]
[[group]]
label = "k"
suite = "high_snr"
n = 6
"""

SCRIPT = '''
import os, sys, time
from pathlib import Path


def slow_task(task):
    tid = task["id"]
    (Path(os.environ["KILL_LOG"]) / f"{tid}.{os.getpid()}.{time.time_ns()}.run").touch()
    time.sleep(float(os.environ["KILL_SLEEP"]))
    return {"id": tid, "value": float(task["mock"]["seed"]) ** 2 + 0.5,
            "timings": {"total_s": 0.0}}


if __name__ == "__main__":
    from jaxcab.campaign import load_spec, run_campaign
    from jaxcab.campaign.runner import CampaignStalled

    try:
        s = run_campaign(load_spec(sys.argv[1]), sys.argv[2], n_workers=1, task_fn=slow_task,
                         progress=False, poll_s=0.1, no_worker_timeout_s=float(sys.argv[3]))
    except CampaignStalled as err:
        print("STALLED", err, flush=True)
        sys.exit(3)
    print("DONE", s.done, s.failed, s.skipped, flush=True)
'''

HARD_TIMEOUT = 60.0


def _start(tmp: Path, no_worker_timeout: float, sleep: float) -> subprocess.Popen:
    env = {**os.environ, "KILL_LOG": str(tmp / "log"), "KILL_SLEEP": str(sleep),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1]),
                                          os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen(
        [sys.executable, str(tmp / "camp.py"), str(tmp / "spec.toml"), str(tmp / "out"),
         str(no_worker_timeout)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True)


def _wait_for(cond, proc: subprocess.Popen, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"the campaign ended before {what}: {proc.stdout.read()}")
        if time.monotonic() - t0 > HARD_TIMEOUT:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        out, _ = proc.communicate(timeout=HARD_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("the campaign hung (killed after the hard timeout)")
    with_children_gone(proc)
    return proc.returncode, out


def with_children_gone(proc: subprocess.Popen) -> None:
    try:  # the cluster's processes are in the session: none may linger
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _runs(log: Path) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for p in log.glob("*.run"):
        out.setdefault(p.name.split(".")[0], []).append(p)
    return out


def test_sigkill_of_client_then_worker_resumes_to_the_same_results(tmp_path):
    spec = parse_spec(SPEC)
    ids = [t.id for t in spec.tasks]
    expected = {t.id: float(t.mock.seed) ** 2 + 0.5 for t in spec.tasks}
    (tmp_path / "camp.py").write_text(SCRIPT)
    (tmp_path / "spec.toml").write_text(SPEC)
    (tmp_path / "log").mkdir()
    results = tmp_path / "out" / "results"

    # 1. the client (with its cluster) is killed once two results are stored
    proc = _start(tmp_path, 30.0, 0.3)
    _wait_for(lambda: results.is_dir() and len(list(results.glob("*.json"))) >= 2, proc,
              "two results")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=HARD_TIMEOUT)
    first = {p.stem: p.read_bytes() for p in results.glob("*.json")}
    assert 2 <= len(first) < len(ids)
    runs_first = {k: len(v) for k, v in _runs(tmp_path / "log").items()}

    # 2. resumed; its only worker is killed mid-task: no worker for > 0.3 s -> a clear stop
    # (tasks of 8 s: on a loaded machine the kill must still land inside one)
    proc = _start(tmp_path, 0.3, 8.0)
    n_runs = sum(runs_first.values())
    _wait_for(lambda: sum(len(v) for v in _runs(tmp_path / "log").values()) > n_runs, proc,
              "a task to start")
    newest = max((p for v in _runs(tmp_path / "log").values() for p in v),
                 key=lambda p: int(p.name.split(".")[2]))
    os.kill(int(newest.name.split(".")[1]), signal.SIGKILL)
    code, out = _finish(proc)
    assert code == 3 and "STALLED no Dask worker alive" in out and "rerun to resume" in out
    assert newest.name.split(".")[0] in out  # the unfinished task is named

    # 3. a third run finishes the rest
    code, out = _finish(_start(tmp_path, 30.0, 0.05))
    assert code == 0 and "DONE" in out, out
    store = Store(tmp_path / "out")
    assert store.done_ids() == set(ids) and not store.bad_results()
    assert sorted(p.name for p in results.iterdir()) == sorted(f"{i}.json" for i in ids)
    for tid in ids:
        assert store.result(tid) == {"id": tid, "value": expected[tid],
                                     "timings": {"total_s": 0.0}}
    for tid, text in first.items():  # results from before the kill: kept, never redone
        assert (results / f"{tid}.json").read_bytes() == text
        assert len(_runs(tmp_path / "log")[tid]) == runs_first[tid]
    assert not [p for p in (tmp_path / "out").rglob("*") if p.name.startswith(".")]
    assert json.loads((tmp_path / "out" / "tasks.json").read_text())["name"] == "kill"
