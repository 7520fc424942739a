"""Record the fits' numbers on tiny fixed mocks: ``tests/data/same_numbers.json``.

Run from the repository root, ``python tests/data/make_same_numbers.py``; the test
``tests/test_fit_same_numbers.py`` recomputes every entry with :func:`compute` and compares.
The cases (one each, cheap: 16-px cutouts, few steps): ``fit_macromodel`` from the truth,
``fit_cab`` on 3 realisations, ``fisher_forecast`` (CAB and macromodel at the truth) and one
campaign task (:func:`jaxcab.campaign.worker.run_task`: EPL + shear and CAB).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

PATH = Path(__file__).with_name("same_numbers.json")

MOCK = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1, source="sersic",
            source_size_scale=0.3)

SPEC = """
name = "same-numbers"
[mock]
theta_E = 1.5
n_pix = 90
cutout_size = 16
supersampling = 1
source_size_scale = 0.3
[fit]
methods = ["epl_shear", "cab"]
n_realizations = 2
max_steps = 30
macro_starts = 1
sigma_s = 0.03  # the budget the fixture was made with (the defaults moved since)
pcc = 0.24
[[group]]
label = "a"
suite = "high_snr"
n = 1
case = "baseline"
"""


def mock():
    from jaxcab.mocks import make_mock

    return make_mock("baseline", "cross", 1e4, seed=3, **MOCK)


def macro(m) -> dict:
    from jaxcab.fit import fit_macromodel

    r = fit_macromodel(m, init="truth", n_starts=1, max_steps=40, polish=False)
    return {"log_flux_ratios": r.log_flux_ratios.tolist(), "loss": float(r.loss)}


def cab_fit(m):
    from jaxcab.fit import fit_cab

    return fit_cab(m, 3, "truth", 0, max_steps=40)


def cab(m, r=None) -> dict:
    r = cab_fit(m) if r is None else r
    return {"per_realization": r.per_realization.tolist(),
            "log_flux_ratios": r.log_flux_ratios.tolist(),
            "losses": r.losses.tolist()}


def fisher(m) -> dict:
    from jaxcab.fit.fisher import fisher_forecast

    out = {}
    for key, method in (("cab", "cab"), ("macro", "epl_shear")):  # keys: those recorded
        fc = fisher_forecast(m, "truth", method)
        out[key] = {"log_flux_ratios": fc.log_flux_ratios.tolist(),
                       "log_flux_ratio_covariance": fc.log_flux_ratio_covariance.tolist()}
    return out


def campaign() -> dict:
    from jaxcab.campaign.spec import parse_spec
    from jaxcab.campaign.worker import run_task

    task = parse_spec(SPEC).tasks[0].to_dict()
    rec = run_task(task)
    return {name: {"F_pred": f["F_pred"], "cov": f["cov"],
                   **({"per_realization": f["per_realization"]} if "per_realization" in f
                      else {})}
            for name, f in rec["fits"].items()}


CASES = {"macro": macro, "cab": cab, "fisher": fisher, "campaign": campaign}


def compute(name: str, m=None):
    """The numbers of case ``name`` (``m``: the mock, made if None)."""
    fn = CASES[name]
    if name == "campaign":
        return fn()
    return fn(mock() if m is None else m)


if __name__ == "__main__":
    import time

    m = mock()
    out = {}
    for name in CASES:
        t0 = time.perf_counter()
        out[name] = compute(name, m)
        print(f"{name}: {time.perf_counter() - t0:.1f} s")
    PATH.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {PATH}")
