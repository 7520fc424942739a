"""The 30-realisation CAB analysis of one full-size quad, timed end to end (compile apart).

    .venv/bin/python benchmarks/bench_cab_fit.py [--n-real 30] [--init truth|macro]
        [--seed 0] [--max-steps 300] [--p-min 700] [--supersampling 3]

Set-up (paper §3.1-3.2): ``make_mock("baseline", "cross", p_min, seed)`` at the defaults
(200 x 200 frame at 0.05"/pix, theta_E = 3", 40 x 40 cutouts, real AEGIS host, supersampling
3); the CAB set-up (four CurvedArcSIE, shared Sérsic + n_max = 5 shapelets source, free point
sources), initialised from the truth (``--init truth``) or from an EPL + shear fit
(``--init macro``: that fit is timed too), then ``fit_cab``: the N_s noise realisations
fitted by BFGS in one vmapped, compiled call.

Prints: mock time, compile and run seconds (the run is the target, <= 60 s on 2 cores), the
per-realisation convergence, steps and losses, the geometric-median log flux ratios and
their difference from the truth, and the machine load (the 2-core VM is shared: report it).
The lenstronomy PSO comparison of the issue is not here yet.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.mocks import make_mock


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-real", type=int, default=30)
    ap.add_argument("--init", choices=("truth", "macro"), default="truth")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--supersampling", type=int, default=3)
    args = ap.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}, cpus {os.cpu_count()}, "
          f"load average {os.getloadavg()}")

    t0 = time.perf_counter()
    mock = make_mock("baseline", "cross", args.p_min, seed=args.seed,
                     supersampling=args.supersampling)
    print(f"mock: {time.perf_counter() - t0:.1f} s, P_min {mock.p_min:.0f}, "
          f"SNR_arc {mock.snr_arc:.0f}, cutouts {mock.cutouts[0].ny}x{mock.cutouts[0].nx}, "
          f"supersampling {mock.supersampling}")

    init = "truth"
    if args.init == "macro":
        macro = fit_macromodel(mock, init="truth", n_starts=4, max_steps=args.max_steps,
                               seed=args.seed)
        print(f"macromodel fit: compile {macro.compile_s:.1f} s, run {macro.run_s:.1f} s, "
              f"converged {macro.start_converged.tolist()}, losses "
              f"{np.round(macro.start_losses, 2).tolist()}")
        init = macro

    t0 = time.perf_counter()
    res = fit_cab(mock, args.n_real, init=init, seed=args.seed, max_steps=args.max_steps)
    total = time.perf_counter() - t0
    print(f"\nCAB, {args.n_real} realisations in one vmapped call: compile {res.compile_s:.1f} s"
          f" (incl. the finite-difference Hessian), run {res.run_s:.1f} s "
          f"({res.run_s / args.n_real:.2f} s per realisation), fit_cab total {total:.1f} s")
    print(f"converged {res.n_converged}/{args.n_real}; steps min/median/max "
          f"{res.steps.min()}/{int(np.median(res.steps))}/{res.steps.max()}")
    print(f"losses (best start): start {res.loss_start:.2f}, "
          f"median {np.median(res.losses.min(axis=1)):.2f}")
    truth = mock.truth.log_flux_ratios
    print(f"F_hat - F_true: {np.round(res.log_flux_ratios - truth, 4).tolist()}")
    spread = np.std(res.per_realization[res.converged], axis=0)
    print(f"std over converged realisations: {np.round(spread, 4).tolist()}")
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
