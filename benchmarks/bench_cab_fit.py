"""The 30-realisation CAB analysis of one full-size quad, timed end to end (compile apart), and
lenstronomy's PSO on the same CAB set-up.

    .venv/bin/python benchmarks/bench_cab_fit.py [--n-real 30] [--init truth|macro]
        [--seed 0] [--max-steps 300] [--p-min 700] [--supersampling 3] [--cutout-size 40]
        [--mock PATH] [--pso-particles 100] [--pso-iterations 200] [--pso-test 20x3]
        [--batch-size B] [--no-lenstronomy] [--tiny]

Set-up (paper §3.1-3.2): ``make_mock("baseline", "cross", p_min, seed)`` at the defaults
(200 x 200 frame at 0.05"/pix, theta_E = 3", 40 x 40 cutouts, real AEGIS host, supersampling
3; ``--mock`` caches it as npz); the CAB set-up (four CurvedArcSIE, shared Sérsic + n_max = 5
shapelets source, free point sources), initialised from the truth (``--init truth``) or from
an EPL + shear fit (``--init epl_shear``: that fit is timed too), then ``fit_cab``: the N_s noise
realisations fitted by BFGS in one compiled call (a ``lax.map`` over them, ``--batch-size``
vmapped together per iteration: default that of ``jaxcab.fit.optimise.default_batch_size``,
1 on CPU; 0 vmaps all 30).

Prints: compile and run seconds (the run is the target, <= 60 s on 2 cores), per-realisation
steps (one loss value_and_grad each), converged count, max |F_hat - F_true| (per realisation
and of the geometric median), the useful share of a fully vmapped loop (sum of steps over
n_real x max steps: a vmapped while loop runs every member until the slowest stops, which is
why the default on CPU maps over the realisations one by one), and the machine load (the
2-core VM is shared: report it).

lenstronomy (1.14.2) on the same set-up: one ``JointLinear`` likelihood with the four cutouts
as four "bands" (``index_lens_model_list``: cutout k sees only ``CURVED_ARC_TAN_DIFF`` k and
its ``SHIFT`` = alpha0_k), the shared ``SERSIC_ELLIPSE`` + ``SHAPELETS`` source and four
``UNLENSED`` point sources solved jointly (``joint-linear``), GAUSSIAN PSF, supersampling as
jaxcab (``supersampling_convolution=False``). Its 35 non-linear parameters are the CAB
set-up's (per image: the five arc quantities and the image position, which is also the arc
centre and fixes the shift; the source's seven). Timed: one likelihood call, and a PSO
(lenstronomy's ``ParticleSwarmOptimizer``) on the reduced budget ``--pso-test`` (particles x
iterations) started around the truth, on realisation 0. Extrapolated: a PSO of
``--pso-particles x --pso-iterations`` per realisation, for ``n_real`` realisations, costs
that many likelihood calls (the PSO's own overhead measured on the reduced run is included
per call); the assumption is stated in the output, as are the chi² reached by the reduced
PSO, lenstronomy's chi² at jaxcab's best fit, and jaxcab's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _lenstronomy_cab import LenstronomyCAB  # benchmarks/, the script's folder

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.fit._inputs import _problem_and_data
from jaxcab.fit.optimise import default_batch_size
from jaxcab.likelihood import log_likelihood
from jaxcab.likelihood.problem import CutoutData
from jaxcab.mocks import Mock, make_mock


def load_mock(args) -> Mock:
    if args.mock and Path(args.mock).exists():
        return Mock.load(args.mock)
    extra = {}
    if args.tiny:  # the tests' tiny mock (a smoke run of this script, not a benchmark)
        extra = dict(theta_E=1.5, n_pix=90, source="sersic", source_size_scale=0.3)
    mock = make_mock("baseline", "cross", args.p_min, seed=args.seed,
                     supersampling=args.supersampling, cutout_size=args.cutout_size, **extra)
    if args.mock:
        mock.save(args.mock)
    return mock


# ------------------------------------------------------------------------- lenstronomy
def run_lenstronomy(args, mock, images, res, t_jax_eval: float) -> None:
    from lenstronomy.Sampling.Samplers.pso import ParticleSwarmOptimizer

    params0 = {k: jnp.asarray(v) for k, v in res.init.items()}
    _, problem, data = _problem_and_data(mock, images[:1])
    d0 = np.asarray(data.data[0])
    lt = LenstronomyCAB(mock, problem, d0, res.model, params0)
    logl0 = lt.log_likelihood(lt.v0)
    ts = []
    for _ in range(args.lt_repeat):
        t0 = time.perf_counter()
        lt.log_likelihood(lt.v0)
        ts.append(time.perf_counter() - t0)
    t_like = statistics.median(ts)
    # jaxcab's chi² at the initial guess and at its best fit of realisation 0, and
    # lenstronomy's chi² at the same parameters
    one = CutoutData(data.data[0], data.solve_variance[0], data.noise, None)
    chi2_j0 = float(log_likelihood(problem, one, *res.model.build(params0)).chi2)
    best0 = {k: jnp.asarray(v[0]) for k, v in res.params.items()}
    chi2_jb = float(log_likelihood(problem, one, *res.model.build(best0)).chi2)
    lt_best = LenstronomyCAB(mock, problem, d0, res.model, best0)
    chi2_lb = -2.0 * lt_best.log_likelihood(lt_best.v0)
    print(f"\nlenstronomy JointLinear, 4 cutouts as bands, supersampling "
          f"{problem.supersampling}: one likelihood {1e3 * t_like:.1f} ms (median of "
          f"{args.lt_repeat}); jaxcab one loss value_and_grad {1e3 * t_jax_eval:.1f} ms "
          f"(= run time / steps run)")
    print(f"chi² at the guess: lenstronomy {-2 * logl0:.1f}, jaxcab {chi2_j0:.1f}; at jaxcab's "
          f"best fit of realisation 0: lenstronomy {chi2_lb:.1f}, jaxcab {chi2_jb:.1f} "
          f"({problem.n_pixels} pixels; the same likelihood: jaxcab's PSF margin, its exact-b_n "
          f"Sérsic mapped onto lenstronomy's; they differ only by lenstronomy's point-source "
          f"rendering, see benchmarks/_lenstronomy_cab.py)")

    n_part, n_iter = (int(v) for v in args.pso_test.split("x"))
    sigma = np.maximum(0.05 * np.abs(lt.v0), 0.01)
    rng = np.random.default_rng(args.seed)
    centre = lt.v0 + 0.5 * sigma * rng.standard_normal(lt.v0.size)
    pso = ParticleSwarmOptimizer(lt.log_likelihood, centre - sigma, centre + sigma, n_part)
    t0 = time.perf_counter()
    best, (chi_hist, _, _) = pso.optimize(max_iter=n_iter, verbose=False)
    t_pso = time.perf_counter() - t0
    n_eval = n_part * (n_iter + 1)  # the initial swarm is evaluated too
    per_eval = t_pso / n_eval
    chi2_pso = -2.0 * lt.log_likelihood(best)
    print(f"reduced PSO {n_part} particles x {n_iter} iterations ({n_eval} likelihood calls) "
          f"from a perturbed truth: {t_pso:.1f} s ({1e3 * per_eval:.1f} ms per call), chi² "
          f"reached {chi2_pso:.1f} (vs jaxcab's BFGS {chi2_jb:.1f})")
    full_eval = args.pso_particles * (args.pso_iterations + 1)
    t_full = full_eval * per_eval * args.n_real
    print(f"extrapolated (assumption: a PSO of {args.pso_particles} x {args.pso_iterations} per "
          f"realisation, cost = calls x measured per-call cost, serial on these cores; whether "
          f"it reaches BFGS's chi² is not shown here): {args.n_real} realisations x "
          f"{full_eval} calls = {t_full:.0f} s = {t_full / 3600:.2f} h; ratio to jaxcab's run "
          f"{t_full / res.run_s:.0f}x (to jaxcab run + compile "
          f"{t_full / (res.run_s + res.compile_s):.0f}x); per likelihood call "
          f"{per_eval / t_jax_eval:.2f}x jaxcab's value_and_grad")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-real", type=int, default=30)
    ap.add_argument("--init", choices=("truth", "epl_shear"), default="truth")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--supersampling", type=int, default=3)
    ap.add_argument("--cutout-size", type=int, default=40)
    ap.add_argument("--mock", default=None, help="npz cache of the mock (Mock.save/load)")
    ap.add_argument("--pso-particles", type=int, default=100)
    ap.add_argument("--pso-iterations", type=int, default=200)
    ap.add_argument("--pso-test", default="20x3", help="reduced PSO run, particles x iterations")
    ap.add_argument("--lt-repeat", type=int, default=5)
    ap.add_argument("--no-lenstronomy", action="store_true")
    ap.add_argument("--batch-size", type=int, default=None,
                    help="realisations vmapped together (0: all; default: 1 on CPU)")
    ap.add_argument("--tiny", action="store_true", help="tiny mock, to check the script runs")
    args = ap.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}, cpus {os.cpu_count()}, "
          f"load average {os.getloadavg()}")

    t0 = time.perf_counter()
    mock = load_mock(args)
    print(f"mock: {time.perf_counter() - t0:.1f} s, P_min {mock.p_min:.0f}, "
          f"SNR_arc {mock.snr_arc:.0f}, cutouts {mock.cutouts[0].ny}x{mock.cutouts[0].nx}, "
          f"supersampling {mock.supersampling}")

    init = "truth"
    if args.init == "epl_shear":
        macro = fit_macromodel(mock, init="truth", n_starts=4, max_steps=args.max_steps,
                               seed=args.seed)
        print(f"macromodel fit: compile {macro.compile_s:.1f} s, run {macro.run_s:.1f} s, "
              f"converged {macro.start_converged.tolist()}, losses "
              f"{np.round(macro.start_losses, 2).tolist()}")
        init = macro

    images = np.asarray(mock.noise_realizations(args.n_real, jax.random.PRNGKey(args.seed)))
    t0 = time.perf_counter()
    res = fit_cab(mock, args.n_real, init=init, seed=args.seed, max_steps=args.max_steps,
                  images=images, batch_size=args.batch_size)
    total = time.perf_counter() - t0
    steps = np.asarray(res.steps)[np.arange(args.n_real), res.best]
    bs = default_batch_size() if args.batch_size is None else args.batch_size
    print(f"\nCAB, {args.n_real} realisations in one compiled call, {bs or args.n_real} "
          f"vmapped together: compile {res.compile_s:.1f} s"
          f" (incl. the finite-difference Hessian), run {res.run_s:.1f} s "
          f"({res.run_s / args.n_real:.2f} s per realisation), fit_cab total {total:.1f} s")
    print(f"converged {res.n_converged}/{args.n_real}; steps per realisation {steps.tolist()}")
    useful = steps.sum() / (args.n_real * steps.max())
    print(f"steps min/median/max {steps.min()}/{int(np.median(steps))}/{steps.max()}; useful "
          f"share of a fully vmapped loop {useful:.2f} (sum / (n_real x max))")
    print(f"losses (best start): start {res.loss_start:.2f}, "
          f"median {np.median(res.losses.min(axis=1)):.2f}")
    truth = np.asarray(mock.truth.log_flux_ratios)
    per = res.per_realization
    d_f = np.abs(per - truth[None])
    d_hat = res.log_flux_ratios - truth
    conv = res.converged
    print(f"max |F_k - F_true|: all realisations {np.nanmax(d_f):.4f}, converged "
          f"{np.nanmax(d_f[conv]) if conv.any() else float('nan'):.4f}; "
          f"geometric median: max |F_hat - F_true| {np.max(np.abs(d_hat)):.4f}, "
          f"{np.round(d_hat, 4).tolist()}")
    spread = np.std(per[conv], axis=0) if conv.any() else np.full(per.shape[1], np.nan)
    print(f"std over converged realisations: {np.round(spread, 4).tolist()}")
    print(f"load average after the jaxcab fit {os.getloadavg()}")
    if not args.no_lenstronomy:
        evals = steps.sum() if bs == 1 else args.n_real * max(int(steps.max()), 1)
        t_eval = res.run_s / evals
        run_lenstronomy(args, mock, images, res, t_eval)
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
