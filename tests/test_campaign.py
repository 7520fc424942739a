"""Tests of jaxcab.campaign: specs and ids, the store, the Dask runner (failures, a lost
worker, an interrupted run and its resume), a real 2-worker campaign on tiny mocks, reports.

The failure-injection tests use a cheap task function (no JAX) so that they test the runner,
not the fits; the real campaign uses the preamble's tiny mock and a few optimiser steps."""

import csv
import functools
import json
import os
import time
import warnings
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

from jaxcab.campaign import Store, load_spec, parse_spec, run_campaign
from jaxcab.campaign.cli import add_campaign_parser
from jaxcab.campaign.report import (
    TEN_PERCENT,
    false_positive_table,
    prediction_table,
    systematics_table,
    true_positive_table,
    write_report,
)
from jaxcab.stats import systematic_covariance
from jaxcab.vocabulary import JaxcabDeprecationWarning

cloudpickle.register_pickle_by_value(__import__(__name__))

TINY = """
name = "tiny"
[mock]
theta_E = 1.5
n_pix = 90
cutout_size = 16
supersampling = 1
source_size_scale = 0.3
[fit]
methods = ["epl_shear", "cab"]
n_realizations = 2
max_steps = 40
macro_starts = 1
[[group]]
label = "a"
suite = "high_snr"
n = {n}
case = "baseline"
"""


# --------------------------------------------------------------------------- spec, store
def test_spec_ids_are_deterministic_and_follow_the_options():
    a, b = parse_spec(TINY.format(n=3)), parse_spec(TINY.format(n=3))
    assert [t.id for t in a.tasks] == [t.id for t in b.tasks]
    assert len({t.id for t in a.tasks}) == 3
    c = parse_spec(TINY.format(n=3).replace("max_steps = 40", "max_steps = 41"))
    assert not {t.id for t in a.tasks} & {t.id for t in c.tasks}
    t = a.tasks[1]
    assert type(t).from_dict(json.loads(json.dumps(t.to_dict()))) == t
    assert dict(t.mock.overrides)["cutout_size"] == 16 and t.fit["n_realizations"] == 2
    lap = parse_spec(TINY.format(n=1).replace("macro_starts = 1",
                                              'macro_starts = 1\nsample = "laplace"'))
    assert lap.tasks[0].fit["sample"] == "laplace" and lap.tasks[0].id != t.id
    # an option added later keeps the ids of specs without it (at its default) ...
    same = parse_spec(TINY.format(n=1).replace("macro_starts = 1",
                                               'macro_starts = 1\ncab_exclude = "none"'))
    plain = parse_spec(TINY.format(n=1)).tasks[0]
    assert same.tasks[0].id == plain.id
    far = parse_spec(TINY.format(n=1).replace("macro_starts = 1",
                                              'macro_starts = 1\ncab_exclude = "far_side"'))
    assert far.tasks[0].id != plain.id  # ... and changes them otherwise


@pytest.mark.parametrize("edit, match", [
    (("max_steps = 40", "max_stepz = 40"), "unknown key"),
    (('methods = ["epl_shear", "cab"]', 'methods = ["sie"]'), "fit.methods"),
    (('methods = ["epl_shear", "cab"]', 'methods = ["cab"]\ncab_init = "epl_shear"'),
     "needs that macromodel"),
    (('case = "baseline"', 'case = "fancy"'), "case must be"),
    (("n_realizations = 2", "n_realizations = 0"), "n_realizations"),
    (('name = "tiny"', 'name = "a b"'), "name must be"),
    (("macro_starts = 1", 'macro_starts = 1\nsample = "nuts"'), "fit.sample must be"),
    (("macro_starts = 1", 'macro_starts = 1\ncab_exclude = "all"'), "fit.cab_exclude must be"),
    (("macro_starts = 1", 'macro_starts = 1\n[fit.sample_options]\nnum_warmup = 0'),
     r"fit.sample_options: NUTSOptions.num_warmup must be >= 1"),
    (("macro_starts = 1", 'macro_starts = 1\n[fit.sample_options]\nwarmup = 10'),
     r"fit.sample_options: .*unknown NUTS option\(s\) \['warmup'\]"),
    (("macro_starts = 1", 'macro_starts = 1\nsample_options = {num_samples = "500"}'),
     "NUTSOptions.num_samples must be an integer"),
])
def test_bad_specs_raise(edit, match):
    with pytest.raises(ValueError, match=match):
        parse_spec(TINY.format(n=1).replace(*edit))
    with pytest.raises(ValueError, match="at least one"):
        parse_spec('name = "x"\n')


def test_store_writes_whole_files_and_keeps_results(tmp_path):
    spec = parse_spec(TINY.format(n=3))
    store = Store.create(tmp_path / "c", spec)
    ids = [t.id for t in spec.tasks]
    store.write_failure(ids[0], "RuntimeError: x", "tb")
    assert store.failed_ids() == {ids[0]} and len(store.pending()) == 3
    store.write_result(ids[0], {"id": ids[0], "v": float("nan")})
    assert store.failed_ids() == set() and store.result(ids[0])["v"] is None
    store.write_failure(ids[0], "late", "tb")  # never shadows a result
    assert store.failed_ids() == set()
    assert [t.id for t in store.pending()] == ids[1:]
    assert not list((tmp_path / "c").rglob(".*.tmp*"))  # the atomic writes' temporary names
    # a writer killed before its rename leaves a hidden temporary file: not a result, not bad
    (tmp_path / "c" / "results" / f".{ids[1]}.json.0badf00d.tmp.json").write_text('{"id": 1}')
    (tmp_path / "c" / "failures" / f".{ids[2]}.json.0badf00d.tmp.json").write_text("{")
    again = Store.create(tmp_path / "c", spec)  # reopening keeps everything
    assert again.done_ids() == {ids[0]} and [t.id for t in again.tasks] == ids
    assert not again.bad_results() and again.failed_ids() == set()
    assert again.status() == {"total": 3, "done": 1, "failed": 0, "pending": 2}
    assert not list((tmp_path / "c").rglob(".*.tmp*"))  # and clears the killed writes' litter
    with pytest.raises(ValueError, match="not a campaign folder"):
        Store(tmp_path / "nothing")


# ------------------------------------------------------------------- runner with faults
def fake_task(task: dict, log_dir: str, raise_ids=(), die_once_ids=(), die_ids=()) -> dict:
    """Cheap stand-in for run_task: logs each execution; raises, or kills its worker process
    (once, or every time) for the given ids."""
    tid = task["id"]
    log = Path(log_dir)
    with open(log / f"{tid}.{os.getpid()}.{time.time_ns()}.run", "w"):
        pass
    if tid in raise_ids:
        raise RuntimeError(f"injected failure in {tid}")
    marker = log / f"{tid}.died"
    if tid in die_ids or (tid in die_once_ids and not marker.exists()):
        marker.touch()
        os._exit(3)
    time.sleep(0.2)
    return {"id": tid, "value": float(task["mock"]["seed"]), "timings": {"total_s": 0.2}}


def _runs(log: Path, tid: str) -> int:
    return len(list(log.glob(f"{tid}.*.run")))


def test_campaign_survives_failures_lost_workers_and_interruption(tmp_path):
    spec = parse_spec(TINY.format(n=7))
    ids = [t.id for t in spec.tasks]
    log = tmp_path / "log"
    log.mkdir()
    out = tmp_path / "camp"
    fn = functools.partial(fake_task, log_dir=str(log), raise_ids=(ids[1],),
                           die_once_ids=(ids[2],), die_ids=(ids[3],))

    def stop_after_two(task, result, error):
        if len(Store(out).done_ids()) >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, out, n_workers=2, task_fn=fn, progress=False,
                     on_result=stop_after_two)
    store = Store(out)
    first = {tid: (out / "results" / f"{tid}.json").read_bytes() for tid in store.done_ids()}
    assert len(first) == 2
    # (a result held by a worker that died is recomputed by Dask: count runs from here on)
    runs_before = {tid: _runs(log, tid) for tid in ids}

    s = run_campaign(spec, out, n_workers=2, task_fn=fn, progress=False)
    store = Store(out)
    good = set(ids) - {ids[1], ids[3]}
    assert store.done_ids() == good and store.failed_ids() == {ids[1], ids[3]}
    for tid, text in first.items():  # finished results intact, not recomputed
        assert (out / "results" / f"{tid}.json").read_bytes() == text
        assert _runs(log, tid) == runs_before[tid]
    for tid in good:
        assert store.result(tid)["id"] == tid
        assert store.result(tid)["value"] == next(t.mock.seed for t in spec.tasks
                                                  if t.id == tid)
    # the task that killed its worker (once, in this run or the first) was retried and finished
    assert (out / "results" / f"{ids[2]}.json").exists() and (log / f"{ids[2]}.died").exists()
    assert _runs(log, ids[3]) == runs_before[ids[3]] + 2  # killed its worker twice: given up
    assert "injected failure" in store.failure(ids[1])["traceback"]
    assert "KilledWorker" in store.failure(ids[3])["error"]
    assert s.done == len(good) - 2 and s.failed == 2
    assert sorted(p.stem for p in (out / "results").iterdir()) == sorted(good)

    s = run_campaign(spec, out, n_workers=1, task_fn=fn, progress=False, retry_failed=False)
    assert s.submitted == 0 and s.skipped == 7


# ---------------------------------------------------------------- a real tiny campaign
@pytest.mark.slow
def test_real_campaign_on_a_tiny_mock_and_its_report(tmp_path, capsys):
    # one worker, one task: every compile is paid once (the 2-worker runs are tested above)
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(TINY.format(n=1).replace("max_steps = 40", "max_steps = 20"))
    out = tmp_path / "camp"
    s = run_campaign(spec_path, out, n_workers=1, progress=False)
    assert s.done == 1 and s.failed == 0, s.errors
    store = Store(out)
    spec = load_spec(spec_path)
    for task in spec.tasks:
        r = store.result(task.id)
        assert r["case"] == "baseline" and r["seed"] == task.mock.seed
        assert r["settings"]["cutout_size"] == 16 and len(r["F_true"]) == 6
        cab, macro = r["fits"]["cab"], r["fits"]["epl_shear"]
        assert cab["n_realizations"] == 2 and len(cab["per_realization"]) == 2
        assert np.all(np.isfinite(macro["F_pred"]))
        assert macro["sigma_kind"] == "fisher" or macro["sigma_kind"].startswith("none")
        assert r["p_min"] > 1e5  # high-SNR suite
    report = write_report(out)
    rows = list(_csv(report.parent / "results.csv"))
    assert len(rows) == 1 * 2 * 6
    for row in rows:
        assert float(row["delta_F"]) == pytest.approx(
            float(row["F_pred"]) - float(row["F_true"]), nan_ok=True)
        if row["method"] == "epl_shear":
            assert np.isfinite(float(row["delta_F"]))
    assert (report.parent / "prediction_errors.png").stat().st_size > 0
    parser = __import__("argparse").ArgumentParser()
    add_campaign_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["campaign", "status", str(out)])
    assert args.func(args) == 0
    assert "1/1 done" in capsys.readouterr().out


def _csv(path):
    import csv

    with open(path) as fh:
        yield from csv.DictReader(fh)


# ----------------------------------------------------------------------- report numbers
def _fake_result(k, case, f_true, pred, sigma, group="g", f_obs=None):
    settings = dict(cutout_size=40, pixel_scale=0.05, psf_sigma=0.08, supersampling=1)
    fit = lambda p, s: {"F_pred": list(p), "sigma": None if s is None else list(s),  # noqa: E731
                        "converged": True, "sigma_kind": "test"}
    return {"id": f"{case}{k}", "group": group, "case": case, "configuration": "cross",
            "p_min": 1e3, "snr_arc": 50.0, "t": 1.0 + 0.1 * k, "a4": None,
            "settings": settings, "F_true": list(f_true),
            "F_obs": list(f_true if f_obs is None else f_obs),
            "fits": {m: fit(p, s) for m, p, s in zip(("epl_shear", "cab"), pred, sigma,
                                                      strict=True)}}


def test_report_tables_count_and_estimate_what_they_say():
    rng = np.random.default_rng(1)
    res = []
    for k in range(5):
        f = rng.normal(0, 0.5, 6)
        macro = f.copy()
        macro[0] += 0.2 if k < 2 else 0.0       # 2 mocks with a 20% error
        macro[1] += 0.07 if k == 0 else 0.0     # 7%: < 10% but 3.5 sigma at sigma = 0
        cab = f + rng.normal(0, 0.03, 6)
        res.append(_fake_result(k, "multipoles", f, (macro, cab), (np.zeros(6), None)))
    rows = prediction_table(res)
    fp = {r["method"]: r for r in false_positive_table(rows)}
    m = fp["EPL+shear"]
    assert (m["mocks_10pct"], m["ratios_10pct"]) == (2, 2)
    # sigma = 0: delta F = Delta F / 0.02 -> 0.2 -> 10 sigma, 0.07 -> 3.5 sigma
    assert (m["mocks_3sigma"], m["ratios_3sigma"], m["mocks_5sigma"]) == (2, 3, 2)
    assert fp["CAB"]["n_nan"] == 30 and fp["CAB"]["mocks_3sigma"] == 0
    assert TEN_PERCENT == pytest.approx(np.log(1.1))
    (row,) = systematics_table(res, n_boot=50)
    s = np.array([np.asarray(r["F_true"]) - np.asarray(r["fits"]["cab"]["F_pred"]) for r in res])
    sig, c = systematic_covariance(s)
    assert row["sigma_s"] == pytest.approx(sig) and row["n_mocks"] == 5
    assert row["pcc"] == pytest.approx(np.sign(c) * c**2 / sig**2)
    assert row["cutout_arcsec"] == 2.0 and row["psf_sigma_mas"] == 80
    assert np.isnan(row["paper_sigma_s"])  # case "multipoles" is not a Table sys_uncert row


def test_true_positive_table_counts_detections_of_the_perturbed_pairs():
    rng = np.random.default_rng(2)
    sigma = np.full(6, 0.03)  # with sigma_meas: sqrt(0.03² + 0.02²) = 0.036
    res, true_obs = [], []
    for k, bump in enumerate((0.3, 0.15, 0.08, 0.3)):  # mock 2: 8% < 10%, not perturbed
        f = rng.normal(0, 0.5, 6)
        obs = f.copy()
        obs[[0, 3]] += bump, -0.9 * bump                 # pairs 01 and 12 (image 1 perturbed)
        cab = f.copy()
        cab[0] += 0.25 if k == 3 else 0.0                # mock 3: CAB absorbs it on F01
        macro = obs.copy()                               # the macro reproduces the observation
        res.append(_fake_result(k, "subhalo", f, (macro, cab), (sigma, sigma), f_obs=obs))
        true_obs.append((f, obs))
    res.append(_fake_result(9, "baseline", f, (f, f), (sigma, sigma)))  # not perturbed
    tp = {r["method"]: r for r in true_positive_table(prediction_table(res))}
    assert set(tp) == {"EPL+shear", "CAB"} and all(r["case"] == "subhalo" for r in tp.values())
    c, m = tp["CAB"], tp["EPL+shear"]
    assert (c["n_mocks"], c["mocks_perturbed_10pct"]) == (4, 3)
    # CAB: 0.3 / 0.036 = 8.3 sigma, 0.15 -> 4.2 sigma; mock 3: 0.05 off on F01 (its most
    # perturbed pair: absorbed there) but 0.27 off on F12 -> still detected
    assert (c["mocks_detected_3sigma"], c["mocks_detected_5sigma"]) == (3, 2)
    assert c["mocks_detectable_3sigma"] == 3 and c["mocks_absorbed"] == 1 and c["n_nan"] == 0
    assert (m["mocks_detected_3sigma"], m["mocks_absorbed"]) == (0, 3)


def test_old_method_names_in_a_spec_give_the_tasks_of_the_new_ones():
    new = parse_spec(TINY.format(n=2).replace("macro_starts = 1",
                                              'macro_starts = 1\ncab_init = "epl_shear"'))
    old = TINY.format(n=2).replace('methods = ["epl_shear", "cab"]',
                                   'methods = ["cab", "macro"]\ncab_init = "macro"')
    with pytest.warns(JaxcabDeprecationWarning) as seen:
        spec = parse_spec(old)
    said = [str(w.message) for w in seen]
    assert any("fit.methods entry 'macro'" in m and "'epl_shear'" in m for m in said), said
    assert any("fit.cab_init 'macro'" in m for m in said), said
    assert [t.id for t in spec.tasks] == [t.id for t in new.tasks]
    assert spec.tasks[0].fit == new.tasks[0].fit
    assert spec.tasks[0].fit["methods"] == ["epl_shear", "cab"]


def test_committed_stores_load_with_their_ids():
    """The spec.toml of every committed campaign result parses without a deprecation
    warning (they use today's names) into ids that are those of its results."""
    root = Path(__file__).resolve().parents[1] / "examples" / "results"
    specs = sorted(root.glob("*/spec.toml"))
    assert specs
    with warnings.catch_warnings():
        warnings.simplefilter("error", JaxcabDeprecationWarning)
        for path in specs:
            tasks = load_spec(path).tasks
            ids = {r["id"] for r in csv.DictReader((path.parent / "results.csv").open())}
            assert ids <= {t.id for t in tasks}, path


def test_example_specs_parse_into_the_paper_suites():
    root = Path(__file__).resolve().parents[1] / "examples" / "campaigns"
    p27 = load_spec(root / "paper27.toml")
    assert len(p27.tasks) == 27 and len({t.mock.seed for t in p27.tasks}) == 27
    multi = [t for t in p27.tasks if t.group == "multipoles"]
    assert len(multi) == 9 and {t.mock.case for t in multi} == {"multipoles"}
    assert all("epl_shear_multipoles" in t.fit["methods"] for t in multi)
    assert {t.mock.case for t in p27.tasks if t.group != "multipoles"} == {"baseline", "subhalo"}
    hs = load_spec(root / "high_snr.toml")
    base = [t for t in hs.tasks if t.group.endswith("baseline")]
    assert len(base) >= 100 and all(t.mock.source == "sersic" for t in hs.tasks)
    assert {dict(t.mock.overrides)["cutout_size"] for t in hs.tasks} == {40, 50}
    assert len(load_spec(root / "smoke.toml").tasks) == 2
