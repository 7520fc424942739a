"""Acceptance of the Fisher forecasts (issue 6): Fisher sigma(F_ij) against the NUTS posterior
std and the scatter of best fits to independent noise realisations, CAB and macromodel.

One small, high-SNR mock where the posterior is near-Gaussian (theta_E = 1.5", 90 x 90
pixels of 0.05", 16 x 16 cutouts, compact Sérsic host so that the macromodel is exact,
P_min = 1e4, supersampling 1: the mock of tests/test_fit.py). For each set-up:

- Fisher sigma at the truth and at the best fit of one data set (the one NUTS samples);
- NUTS: the posterior std (not the 50% half-width) of each F_ij, on that data set
  (CAB: ``fit_cab(..., sample=True)``, the first realisation; macro:
  ``fit_macromodel(..., sample=True, init="truth")`` on the mock's data);
- the std (ddof = 1) of the best fits to N = 30 noise realisations (CAB: ``per_realization``;
  macro: one vmapped BFGS over the 30 data sets with the fit's image-position term),
  against the Fisher prediction of that scatter, ``Forecast.sigma_fit_scatter`` =
  sqrt(diag G F^-1 F_pix F^-1 G^T): the macromodel's image-position term constrains without
  noise of its own, so its best fits scatter less than its posterior is wide (for CAB,
  which has no such term, it equals the Fisher sigma).

Expected agreement: the std of 30 fits has a relative sampling error of 1/sqrt(2 x 29) =
13%; that of the NUTS std 1/sqrt(2 ESS) (ESS printed). Writes
``examples/results/fisher_vs_nuts.md`` (the table) and ``.json`` (all numbers); finished
stages are kept in the json and skipped on a rerun (``--fresh`` to redo).

    python examples/fisher_vs_nuts.py [--n-realizations 30] [--num-samples 600]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab
from jaxcab import fisher_forecast
from jaxcab.fit import MacroModel, NUTSOptions
from jaxcab.fit._init import _truth_source
from jaxcab.fit.fisher import TRACE_COUNT
from jaxcab.fit.optimise import minimise
from jaxcab.fit.setups import macro_params
from jaxcab.lensing import magnification
from jaxcab.likelihood import ImagePositions, make_data, make_problem
from jaxcab.mocks import make_mock
from jaxcab.stats import PAIR_LABELS, log_flux_ratios

OUT = Path(__file__).parent / "results"
MOCK_KW = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1, source="sersic",
               source_size_scale=0.3)


def _log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _stage(store, path, name, fn):
    if name in store:
        _log(f"{name}: done before, kept")
        return store[name]
    t0 = time.perf_counter()
    out = fn()
    out["wall_s"] = time.perf_counter() - t0
    store[name] = out
    path.write_text(json.dumps(store, indent=1))
    _log(f"{name}: {out['wall_s']:.0f} s")
    return out


def _arr(x):
    return [float(v) for v in np.asarray(x)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-realizations", type=int, default=30)
    ap.add_argument("--num-warmup", type=int, default=300)
    ap.add_argument("--num-samples", type=int, default=600)
    ap.add_argument("--p-min", type=float, default=1e4)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--only", choices=["cab", "epl_shear"], default=None)
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--no-nuts", action="store_true", help="skip the NUTS stages")
    ap.add_argument("--atol", type=float, default=1e-5,
                    help="BFGS atol (sigma units) of the macro realisation fits")
    ap.add_argument("--store", default=str(OUT / "fisher_vs_nuts.json"))
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    path = Path(args.store)
    store = {} if args.fresh or not path.exists() else json.loads(path.read_text())
    t_start = time.perf_counter()

    mock = make_mock("baseline", "cross", args.p_min, seed=args.seed, **MOCK_KW)
    _log(f"mock: SNR_arc {mock.snr_arc:.0f}, P_min {mock.p_min:.0f}, "
         f"{mock.truth.configuration}")
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    n = args.n_realizations
    images = np.asarray(mock.noise_realizations(n, jax.random.PRNGKey(args.seed + 100)))
    nuts_opts = NUTSOptions(num_warmup=args.num_warmup, num_samples=args.num_samples)

    if args.only in (None, "cab"):
        def cab_fisher_truth():
            return {"sigma": _arr(fisher_forecast(mock, "truth", "cab").sigma)}

        _stage(store, path, "cab_fisher_truth", cab_fisher_truth)

        def cab_fits():
            r = jaxcab.fit_cab(mock, init="truth", images=images, sample=True,
                               sample_options=nuts_opts, seed=args.seed)
            k = r.sampled_realization
            ok = r.converged
            data_k = make_data(problem, images[k], mock.noise)
            params_k = {name: v[k] for name, v in r.params.items()}
            fc = fisher_forecast((problem, data_k), (r.model, params_k), "cab")
            post = r.posterior
            return {"scatter": _arr(np.std(r.per_realization[ok], axis=0, ddof=1)),
                    "n_converged": int(ok.sum()), "nuts_std": _arr(post.std),
                    "nuts_ess": _arr(post.ess_F), "nuts_divergent": post.n_divergent,
                    "fisher_best": _arr(fc.sigma), "fit_compile_s": r.compile_s,
                    "fit_run_s": r.run_s, "nuts_s": post.warmup_s + post.sample_s}

        _stage(store, path, "cab_fits", cab_fits)

    if args.only in (None, "epl_shear"):  # the stages stored under "macro_*"
        setup = MacroModel()
        t = mock.truth
        truth = macro_params(t.lens_params, _truth_source(mock), t.x_images, t.y_images,
                             multipoles=False)

        def macro_fisher_truth():
            fc = fisher_forecast(mock, "truth", "epl_shear")
            return {"sigma": _arr(fc.sigma), "sigma_fit_scatter": _arr(fc.sigma_fit_scatter)}

        _stage(store, path, "macro_fisher_truth", macro_fisher_truth)

        def macro_scatter():
            data = make_data(problem, images, mock.noise)
            opt = minimise(setup, problem, data, truth, positions=ImagePositions(),
                           max_steps=2000, atol=args.atol, rtol=1e-10)
            params = jax.vmap(setup.space.to_constrained)(jnp.asarray(opt.u_best))
            mu = jax.vmap(lambda p: magnification(setup.lens(p), p["ps_x"], p["ps_y"]))(params)
            per = np.asarray(log_flux_ratios(jnp.abs(mu)))
            ok = opt.converged_best & np.all(np.isfinite(per), axis=1)
            return {"scatter": _arr(np.std(per[ok], axis=0, ddof=1)),
                    "n_converged": int(ok.sum()), "fit_compile_s": opt.compile_s,
                    "fit_run_s": opt.run_s, "atol": args.atol,
                    "mean_steps": float(np.mean(opt.num_steps)),
                    # gain over the truth on realisation 0: ~ chi2_k / 2, mean k / 2
                    "loss_gain_0": float(opt.loss_start - opt.loss_best[0])}

        _stage(store, path, "macro_scatter", macro_scatter)

        def macro_nuts():
            r = jaxcab.fit_macromodel(mock, init="truth", sample=True, n_starts=1,
                                      sample_options=nuts_opts, seed=args.seed)
            data = make_data(problem, mock.data, mock.noise)
            fc = fisher_forecast((problem, data), r, "epl_shear")
            post = r.posterior
            return {"nuts_std": _arr(post.std), "nuts_ess": _arr(post.ess_F),
                    "nuts_divergent": post.n_divergent, "fisher_best": _arr(fc.sigma),
                    "converged": bool(r.converged), "nuts_s": post.warmup_s + post.sample_s}

        if not args.no_nuts:
            _stage(store, path, "macro_nuts", macro_nuts)

    store["traces"] = dict(TRACE_COUNT)
    store["total_s_this_run"] = time.perf_counter() - t_start
    path.write_text(json.dumps(store, indent=1))
    table = _table(store, mock, n)
    path.with_suffix(".md").write_text(table)
    print(table)


def _table(store, mock, n) -> str:
    lines = [
        "# Fisher sigma(F_ij) vs NUTS posterior std vs scatter of best fits",
        "",
        f"Mock: baseline cross, seed 3, {MOCK_KW}, P_min {mock.p_min:.0f}, SNR_arc "
        f"{mock.snr_arc:.0f}. Scatter: std (ddof 1) of the best fits to {n} noise "
        "realisations (relative sampling error ~13%). NUTS: posterior std of one data set.",
        "Generated by examples/fisher_vs_nuts.py.",
        "",
    ]
    for method in ("cab", "macro"):
        ft = store.get(f"{method}_fisher_truth")
        fits = store.get("cab_fits") if method == "cab" else {
            **store.get("macro_scatter", {}), **store.get("macro_nuts", {})}
        if ft is None or not fits:
            continue
        f_t = np.array(ft["sigma"])
        # predicted scatter of best fits: F^-1 F_pix F^-1 (= sigma without positions/priors)
        f_s = np.array(ft.get("sigma_fit_scatter", ft["sigma"]))
        lines += [f"## {method}", "",
                  "| F_ij | Fisher (truth) | Fisher (best fit) | NUTS std | Fisher/NUTS | "
                  "scatter | predicted scatter | predicted/scatter |",
                  "|---|---|---|---|---|---|---|---|"]
        f_b = np.array(fits.get("fisher_best", [np.nan] * 6))
        nuts = np.array(fits.get("nuts_std", [np.nan] * 6))
        sc = np.array(fits.get("scatter", [np.nan] * 6))
        for k, lab in enumerate(PAIR_LABELS):
            lines.append(f"| {lab} | {f_t[k]:.4f} | {f_b[k]:.4f} | {nuts[k]:.4f} | "
                         f"{f_b[k] / nuts[k]:.2f} | {sc[k]:.4f} | {f_s[k]:.4f} | "
                         f"{f_s[k] / sc[k]:.2f} |")
        extra = {k: v for k, v in fits.items()
                 if k in ("n_converged", "nuts_divergent", "nuts_s", "wall_s", "converged")}
        ess = fits.get("nuts_ess")
        lines += ["", f"{extra}; NUTS ESS(F): {np.round(ess).astype(int).tolist() if ess else '-'}",
                  ""]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
