"""How often does the macromodel fit reach the global optimum? jaxcab's default fit vs a
lenstronomy 1.14.2 particle swarm (PSO) on the same data, model and likelihood.

For each mock (configurations x seeds; theta_E = 1.5", 90 x 90 pixels, 20-pixel cutouts,
supersampling 1, the real-galaxy host by default):

- ``jaxcab``: ``fit_macromodel(mock)`` (init "generic": the global search of
  :mod:`jaxcab.fit.global_search`, ``--starts`` starts, then the polish);
- ``truth``: ``fit_macromodel(mock, init="truth")`` (the reference basin);
- ``pso``: lenstronomy's ``FittingSequence`` with ``["PSO", {n_particles, n_iterations}]``
  (``--particles``, ``--iterations``) on the full frame with the cutouts as the likelihood
  mask: EPL + SHEAR, SERSIC_ELLIPSE + SHAPELETS (n_max = 5, centres joined), LENSED_POSITION
  point sources, ``source_position_likelihood`` with sigma = 4 mas (jaxcab's image-position
  term), seeded from the same data-only guess the old default used (lens at the image
  centroid, theta_E = their mean distance, round, no shear; source at the mean ray-shot
  image position);
- ``pso+bfgs``: jaxcab's BFGS (the polish step: preconditioner at the PSO optimum) from the
  PSO result, to tell "in the right basin, not yet converged" from "wrong basin".

Every result is scored with the same function, jaxcab's ``-log L`` (imaging + image
positions, no prior) at its parameters. The global optimum of a mock is the lowest score of
any method; a method "reaches" it when its score is within ``--dloss`` (default 1). Also
printed: max |Delta F_ij| of each method's log flux ratios from those of the optimum, and
wall times (compile included for jaxcab: each mock has new cutouts, hence a new compile).
Results are appended to ``--out`` (JSON lines) as each mock finishes.

    python benchmarks/bench_macro_global.py [--seeds 1 2] [--configs cross cusp fold]
        [--particles 50] [--iterations 150] [--source real|sersic] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import MacroModel, fit_macromodel, minimise
from jaxcab.fit.optimise import Objective, value_and_grad
from jaxcab.imaging.cutouts import cutout_mask
from jaxcab.lensing import magnification, ray_shoot
from jaxcab.likelihood import ImagePositions, make_data, make_problem
from jaxcab.mass.epl import EPL
from jaxcab.mocks import make_mock
from jaxcab.stats import log_flux_ratios

SIGMA_ASTRO = 0.004
FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))


def neg_log_l(setup, problem, data, positions, params) -> float:
    """jaxcab's -log L (no prior: u_ref = u) at constrained ``params``."""
    u = setup.space.to_unconstrained(params)
    loss, _ = value_and_grad(Objective(setup, problem, positions, u), u, data)
    return float(loss)


def flux_ratios(setup, params) -> np.ndarray:
    mu = magnification(setup.lens(params), params["ps_x"], params["ps_y"])
    return np.asarray(log_flux_ratios(jnp.abs(mu)))


# ------------------------------------------------------------------------- lenstronomy
def lenstronomy_pso(mock, n_particles: int, n_iterations: int, seed: int):
    """``(params, wall_s, logL)``: the best-fit jaxcab parameter dict of a lenstronomy PSO on
    the mock, its wall time and lenstronomy's own log-likelihood there."""
    import lenstronomy.Util.simulation_util as sim_util
    from lenstronomy.Workflow.fitting_sequence import FittingSequence

    frame = mock.frame
    if frame.origin != (0.0, 0.0) or frame.nx != frame.ny:
        raise ValueError("the lenstronomy set-up here assumes a square frame centred on 0")
    # the same pixel grid as PixelGrid (tests/test_likelihood.py: equal to 1e-9)
    kwargs_data = sim_util.data_configure_simple(frame.nx, frame.pixel_scale,
                                                 float(mock.noise.t_exp),
                                                 float(mock.noise.sigma_bkg))
    kwargs_data["image_data"] = np.asarray(mock.data)
    kwargs_psf = dict(psf_type="GAUSSIAN", fwhm=float(mock.psf.sigma) * FWHM)
    kwargs_numerics = dict(supersampling_factor=mock.supersampling,
                           point_source_supersampling_factor=11)
    mask = cutout_mask(frame, mock.cutouts).astype(float)
    x, y = np.asarray(mock.truth.x_images), np.asarray(mock.truth.y_images)
    cx, cy = float(np.mean(x)), float(np.mean(y))
    th = float(np.mean(np.hypot(x - cx, y - cy)))
    # source start: the mean ray-shot image position through that round SIS-like guess
    bx, by = ray_shoot(EPL(th, 1.0, 1.0, 0.0, cx, cy), x, y)
    sx, sy = float(np.mean(bx)), float(np.mean(by))
    lens = [[dict(theta_E=th, gamma=2.0, e1=0.0, e2=0.0, center_x=cx, center_y=cy),
             dict(gamma1=0.0, gamma2=0.0)],
            [dict(theta_E=0.1, gamma=0.1, e1=0.2, e2=0.2, center_x=0.05, center_y=0.05),
             dict(gamma1=0.05, gamma2=0.05)],
            [{}, dict(ra_0=0.0, dec_0=0.0)],
            [dict(theta_E=0.5 * th, gamma=1.2, e1=-0.5, e2=-0.5, center_x=cx - 0.3,
                  center_y=cy - 0.3), dict(gamma1=-0.3, gamma2=-0.3)],
            [dict(theta_E=2.0 * th, gamma=2.8, e1=0.5, e2=0.5, center_x=cx + 0.3,
                  center_y=cy + 0.3), dict(gamma1=0.3, gamma2=0.3)]]
    r_s = 0.13 * th
    source = [[dict(R_sersic=r_s, n_sersic=1.0, e1=0.0, e2=0.0, center_x=sx, center_y=sy),
               dict(n_max=5, beta=0.5 * r_s, center_x=sx, center_y=sy)],
              [dict(R_sersic=0.1, n_sersic=1.0, e1=0.2, e2=0.2, center_x=0.1, center_y=0.1),
               dict(beta=0.05, center_x=0.1, center_y=0.1)],
              [{}, dict(n_max=5)],
              [dict(R_sersic=0.005, n_sersic=0.5, e1=-0.6, e2=-0.6, center_x=sx - 0.5,
                    center_y=sy - 0.5), dict(beta=0.003, center_x=sx - 0.5, center_y=sy - 0.5)],
              [dict(R_sersic=1.5, n_sersic=8.0, e1=0.6, e2=0.6, center_x=sx + 0.5,
                    center_y=sy + 0.5), dict(beta=1.0, center_x=sx + 0.5, center_y=sy + 0.5)]]
    ps = [[dict(ra_image=x, dec_image=y)], [dict(ra_image=np.full(4, SIGMA_ASTRO),
                                                 dec_image=np.full(4, SIGMA_ASTRO))], [{}],
          [dict(ra_image=x - 0.05, dec_image=y - 0.05)],
          [dict(ra_image=x + 0.05, dec_image=y + 0.05)]]
    kwargs_params = dict(lens_model=lens, source_model=source, point_source_model=ps)
    kwargs_model = dict(lens_model_list=["EPL", "SHEAR"],
                        source_light_model_list=["SERSIC_ELLIPSE", "SHAPELETS"],
                        point_source_model_list=["LENSED_POSITION"])
    kwargs_constraints = dict(joint_source_with_source=[[0, 1, ["center_x", "center_y"]]],
                              num_point_source_list=[4])
    kwargs_likelihood = dict(source_position_likelihood=True,
                             source_position_sigma=SIGMA_ASTRO,
                             image_likelihood_mask_list=[mask], check_bounds=True)
    joint = dict(multi_band_list=[[kwargs_data, kwargs_psf, kwargs_numerics]],
                 multi_band_type="single-band")
    np.random.seed(seed)
    fs = FittingSequence(joint, kwargs_model, kwargs_constraints, kwargs_likelihood,
                         kwargs_params)
    t0 = time.perf_counter()
    fs.fit_sequence([["PSO", dict(sigma_scale=1.0, n_particles=n_particles,
                                  n_iterations=n_iterations)]])
    wall = time.perf_counter() - t0
    kw = fs.best_fit()
    log_l = float(fs.best_fit_likelihood())
    le, sh = kw["kwargs_lens"]
    se, shp = kw["kwargs_source"]
    pk = kw["kwargs_ps"][0]
    params = {
        "theta_E": jnp.asarray(le["theta_E"]),
        "t": jnp.asarray(np.clip(le["gamma"] - 1.0, 0.11, 1.89)),
        "e_lens": jnp.asarray([le["e1"], le["e2"]]),
        "center_lens": jnp.asarray([le["center_x"], le["center_y"]]),
        "gamma_ext": jnp.asarray([sh["gamma1"], sh["gamma2"]]),
        "source_center": jnp.asarray([se["center_x"], se["center_y"]]),
        "R_sersic": jnp.asarray(se["R_sersic"]),
        "n_sersic": jnp.asarray(np.clip(se["n_sersic"], 0.51, 7.99)),
        "e_source": jnp.asarray([se["e1"], se["e2"]]),
        "beta_shapelets": jnp.asarray(shp["beta"]),
        "ps_x": jnp.asarray(pk["ra_image"]),
        "ps_y": jnp.asarray(pk["dec_image"]),
    }
    return params, wall, log_l


# ------------------------------------------------------------------------------- main
def run_one(config: str, seed: int, args) -> dict:
    kw = dict(source="sersic", source_size_scale=0.3) if args.source == "sersic" else {}
    mock = make_mock("baseline", config, args.p_min, seed=seed, theta_E=1.5, n_pix=90,
                     cutout_size=args.cutout, supersampling=1, **kw)
    setup = MacroModel()
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    data = make_data(problem, mock.data, mock.noise)
    positions = ImagePositions(SIGMA_ASTRO)
    out = dict(config=config, seed=seed)
    res = {}
    for name, init in (("jaxcab", "generic"), ("truth", "truth")):
        t0 = time.perf_counter()
        r = fit_macromodel(mock, init=init, n_starts=args.starts, max_steps=args.max_steps,
                           seed=seed)
        p = {k: jnp.asarray(v) for k, v in r.params.items()}
        res[name] = dict(nll=neg_log_l(setup, problem, data, positions, p),
                         F=flux_ratios(setup, p), wall=time.perf_counter() - t0,
                         converged=r.converged)
        print(f"  {config} seed {seed} {name}: -logL {res[name]['nll']:.2f} "
              f"({res[name]['wall']:.0f} s)", flush=True)
    p_pso, wall, log_l = lenstronomy_pso(mock, args.particles, args.iterations, seed)
    res["pso"] = dict(nll=neg_log_l(setup, problem, data, positions, p_pso),
                      F=flux_ratios(setup, p_pso), wall=wall, converged=None)
    # the two likelihoods agree to the rendering differences (tests/test_likelihood.py)
    print(f"  {config} seed {seed} pso: -logL {res['pso']['nll']:.2f} (lenstronomy's "
          f"{-log_l:.2f}; {wall:.0f} s)", flush=True)
    out["pso_lenstronomy_nll"] = -log_l
    t0 = time.perf_counter()
    opt = minimise(setup, problem, data, p_pso, positions=positions, n_starts=args.starts,
                   key=jax.random.PRNGKey(seed), jitter=0.5, scale_range=(1.0, 1.0),
                   max_steps=args.max_steps)
    p = setup.space.to_constrained(jnp.asarray(opt.u_best[0]))
    res["pso+bfgs"] = dict(nll=neg_log_l(setup, problem, data, positions, p),
                           F=flux_ratios(setup, p), wall=wall + time.perf_counter() - t0,
                           converged=bool(opt.converged_best[0]))
    best = min(res, key=lambda k: res[k]["nll"])
    for name, r in res.items():
        out[name] = dict(dloss=r["nll"] - res[best]["nll"], wall=r["wall"],
                         max_dF=float(np.max(np.abs(r["F"] - res[best]["F"]))),
                         max_dF_truth=float(np.max(np.abs(
                             r["F"] - np.asarray(mock.truth.log_flux_ratios)))),
                         converged=r["converged"])
    out["best"] = best
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["cross", "cusp", "fold"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--source", choices=("real", "sersic"), default="real")
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--cutout", type=int, default=20)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--particles", type=int, default=50)
    ap.add_argument("--iterations", type=int, default=150)
    ap.add_argument("--dloss", type=float, default=1.0)
    ap.add_argument("--out", default="bench_macro_global.jsonl")
    args = ap.parse_args(argv)
    rows = []
    for seed in args.seeds:
        for config in args.configs:
            print(f"mock {config} seed {seed}", flush=True)
            row = run_one(config, seed, args)
            rows.append(row)
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")
    methods = ("jaxcab", "truth", "pso", "pso+bfgs")
    print(f"\nPSO budget: {args.particles} particles x {args.iterations} iterations; "
          f"global optimum = lowest -log L of any method; reached = within {args.dloss}")
    print(f"{'mock':>12} " + " ".join(f"{m:>22}" for m in methods))
    for r in rows:
        cells = [f"{r[m]['dloss']:8.2f} dF{r[m]['max_dF']:5.2f} {r[m]['wall']:4.0f}s"
                 for m in methods]
        print(f"{r['config']:>7} s{r['seed']:<3} " + " ".join(f"{c:>22}" for c in cells))
    for m in methods:
        n_ok = sum(r[m]["dloss"] < args.dloss for r in rows)
        wall = np.median([r[m]["wall"] for r in rows])
        print(f"{m:>9}: reached the global optimum in {n_ok}/{len(rows)}; median wall "
              f"{wall:.0f} s")


if __name__ == "__main__":
    main()
