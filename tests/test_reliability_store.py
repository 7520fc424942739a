"""Campaign specs, stores and files that never trust broken input (issue 21): spec values
checked at load, task ids that cannot leave the store, unreadable results rerun and named,
atomic writes with normal modes, one run per store, make_mock / COOLEST / FITS guards."""

import json
import os
import stat
import subprocess
import sys

import pytest

from jaxcab._atomic import atomic_path, write_text_atomic
from jaxcab.campaign import Store, parse_spec, run_campaign
from jaxcab.campaign.report import write_report
from jaxcab.campaign.store import StoreLocked, lock_store
from jaxcab.mocks import make_mock

SPEC = """
name = "rel"
[mock]
theta_E = 1.5
n_pix = 90
cutout_size = 16
supersampling = 1
[fit]
methods = ["cab"]
n_realizations = 2
[[group]]
label = "a"
suite = "high_snr"
n = 3
seed = 0
"""


@pytest.fixture(scope="module")
def client():
    """One in-process Dask client (threads) for the module: these tests are of the store."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as c:
        yield c


def quick_task(task: dict) -> dict:
    return {"id": task["id"], "value": float(task["mock"]["seed"]), "timings": {"total_s": 0.0}}


@pytest.mark.parametrize("edit, match", [
    (("seed = 0", "seed = 1.7"), "seed must be an integer"),
    (("seed = 0", "seed = true"), "seed must be an integer"),
    (("n = 3", "n = 2.5"), "n must be an integer"),
    (("n_realizations = 2", "n_realizations = 2\nsigma_s = inf"), "sigma_s must be a finite"),
    (("n_realizations = 2", "n_realizations = 2\nsigma_s = nan"), "sigma_s must be a finite"),
    (("n_realizations = 2", "n_realizations = 2\npcc = true"), "pcc must be a finite"),
    (("theta_E = 1.5", "theta_E = 1.5\nthetaE = 2.0"), r"unknown parameter\(s\) \['thetaE'\]"),
    (("theta_E = 1.5", "theta_E = -1.5"), "theta_E must be finite and > 0"),
    (("theta_E = 1.5", 'theta_E = "big"'), "theta_E must be a number"),
    (("supersampling = 1", "supersampling = 1.5"), "supersampling must be an integer"),
    (("supersampling = 1", "supersampling = 1\nquasar_flux = -1.0"), "quasar_flux"),
    (("supersampling = 1", "supersampling = 1\nmax_draws = 0"), "max_draws"),
    (('name = "rel"', 'name = ".."'), "name must be"),
    (('name = "rel"', 'name = ".hidden"'), "name must be"),
    (('label = "a"', 'label = ".."'), "label must be"),
])
def test_bad_spec_values_are_refused_at_load(edit, match):
    assert len(parse_spec(SPEC).tasks) == 3
    with pytest.raises(ValueError, match=match):
        parse_spec(SPEC.replace(*edit))


def test_mock_keys_of_another_case_are_refused_at_load():
    multi = SPEC.replace('seed = 0', 'seed = 0\ncase = "multipoles"')
    assert parse_spec(multi.replace("theta_E = 1.5", "theta_E = 1.5\na4 = 0.01")).tasks
    with pytest.raises(ValueError, match="unknown parameter"):
        parse_spec(SPEC.replace("theta_E = 1.5", "theta_E = 1.5\na4 = 0.01"))


def test_make_mock_refuses_bad_options_before_any_work():
    with pytest.raises(ValueError, match="max_draws must be an integer >= 1"):
        make_mock("baseline", None, 400.0, max_draws=0)
    with pytest.raises(ValueError, match="quasar_flux must be finite and > 0"):
        make_mock("baseline", None, 400.0, quasar_flux=-1.0)
    with pytest.raises(TypeError, match="n_pix must be a number"):
        make_mock("baseline", None, 400.0, n_pix="90")
    with pytest.raises(ValueError, match="unknown parameter"):
        make_mock("baseline", None, 400.0, gamma_extt=0.05)


def test_crafted_task_ids_cannot_leave_the_store(tmp_path):
    spec = parse_spec(SPEC)
    store = Store.create(tmp_path / "c", spec)
    for bad in ("../../evil", "/tmp/evil", "..", ".x", "a/b", "", "a" * 201, 3):
        with pytest.raises(ValueError, match="bad task id"):
            store.write_result(bad, {"x": 1})
    meta = json.loads((tmp_path / "c" / "tasks.json").read_text())
    meta["tasks"][0]["id"] = "../../escaped"
    (tmp_path / "c" / "tasks.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="bad task id"):
        Store(tmp_path / "c")
    assert not (tmp_path / "escaped.json").exists()
    (tmp_path / "c" / "tasks.json").write_text('{"format": "jaxcab-campaign", "vers')
    with pytest.raises(ValueError, match="tasks.json: unreadable JSON"):
        Store(tmp_path / "c")


def test_unreadable_results_are_rerun_and_named(tmp_path, capsys, client):
    spec = parse_spec(SPEC)
    out = tmp_path / "c"
    ids = [t.id for t in spec.tasks]
    store = Store.create(out, spec)
    store.write_result(ids[0], quick_task(spec.tasks[0].to_dict()))
    good = (out / "results" / f"{ids[0]}.json").read_bytes()
    (out / "results" / f"{ids[1]}.json").write_bytes(good[: len(good) // 2])  # truncated
    (out / "results" / f"{ids[2]}.json").write_text("[1, 2]")  # JSON, but not a result
    assert store.done_ids() == {ids[0]}
    assert [p.name for p in store.bad_results()] == sorted(f"{i}.json" for i in ids[1:])
    with pytest.raises(ValueError, match=f"{ids[1]}.json: unreadable JSON"):
        store.result(ids[1])
    with pytest.raises(ValueError, match=f"{ids[1]}.json: unreadable JSON result .and 1 more"):
        write_report(out)  # the report names the bad file
    s = run_campaign(spec, out, client=client, task_fn=quick_task, progress=True)
    assert sorted(s.bad_results) == sorted(f"{i}.json" for i in ids[1:])
    assert s.done == 2 and s.skipped == 1
    assert f"UNREADABLE result {ids[1]}.json" in capsys.readouterr().out
    assert Store(out).done_ids() == set(ids) and not Store(out).bad_results()
    assert (out / "results" / f"{ids[0]}.json").read_bytes() == good  # not redone


def test_atomic_writes_have_normal_modes_and_leave_no_temporaries(tmp_path):
    spec = parse_spec(SPEC)
    store = Store.create(tmp_path / "c", spec)
    store.write_result(spec.tasks[0].id, {"v": 1.0})
    store.write_failure(spec.tasks[1].id, "E", "tb")
    umask = os.umask(0o022)
    os.umask(umask)
    want = 0o666 & ~umask
    files = [p for p in (tmp_path / "c").rglob("*") if p.is_file() and p.name != "lock"]
    assert {p.name for p in files} >= {"tasks.json", "spec.toml",
                                       f"{spec.tasks[0].id}.json", f"{spec.tasks[1].id}.json"}
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == want, p
        assert not p.name.startswith(".")
    # an error inside the block leaves the old file and no temporary
    target = tmp_path / "x.txt"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [tmp_path / "c",
                                                                            target]


# another run holding the lock, by the same protocol as lock_store (flock + pid), without
# importing jaxcab (fast)
_HOLD = """
import fcntl, os, sys, time
fd = os.open(os.path.join(sys.argv[1], "lock"), os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.ftruncate(fd, 0)
os.pwrite(fd, str(os.getpid()).encode(), 0)
print("held", flush=True)
time.sleep(60)
"""


def test_one_run_per_store_and_stale_locks_are_taken_over(tmp_path, client):
    spec = parse_spec(SPEC)
    out = tmp_path / "c"
    Store.create(out, spec)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(StoreLocked, match=f"in use by pid {holder.pid}"):
            run_campaign(spec, out, client=client, task_fn=quick_task, progress=False)
    finally:
        holder.kill()
        holder.wait()
    assert (out / "lock").read_text().strip() == str(holder.pid)  # left by a dead process
    with lock_store(out):  # taken over
        assert (out / "lock").read_text() == str(os.getpid())
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / "lock").write_text(dead)
    s = run_campaign(spec, out, client=client, task_fn=quick_task, progress=False)
    assert s.done == 3


def test_cli_says_in_one_line_that_another_run_holds_the_store(tmp_path, capsys):
    from jaxcab.cli import main

    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC)
    out = tmp_path / "c"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["campaign", "run", str(spec_file), "--out", str(out), "--workers", "1"]) == 3
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"pid {holder.pid}" in err[0] and str(out) in err[0]
