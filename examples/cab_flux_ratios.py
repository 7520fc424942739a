"""Flux ratios of one mock quad by an EPL + shear macromodel and by CAB models.

A full-size mock (200 x 200 pixels at 0.05", 40 x 40 cutouts, real AEGIS host galaxy), the
macromodel fitted first (multi-start BFGS), then the CAB models initialised from it (the
paper's advice for real data) and fitted on N_s noise realisations in one vmapped call.

    python examples/cab_flux_ratios.py [--case subhalo] [--n-realizations 30] [--seed 1]

On 2 CPU cores the 30-realisation CAB step takes several minutes (see benchmarks/).
"""

from __future__ import annotations

import argparse

import numpy as np

import jaxcab
from jaxcab.mocks import make_mock
from jaxcab.stats import PAIR_LABELS


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", default="baseline",
                        choices=["baseline", "multipoles", "subhalo"])
    parser.add_argument("--configuration", default="cross", choices=["cross", "cusp", "fold"])
    parser.add_argument("--p-min", type=float, default=900.0)
    parser.add_argument("--n-realizations", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    print(f"simulating a {args.case} {args.configuration} mock (P_min = {args.p_min:g}) ...")
    mock = make_mock(args.case, args.configuration, args.p_min, seed=args.seed)
    print(f"  SNR_arc = {mock.snr_arc:.0f}, cutouts {[c.ny for c in mock.cutouts]} px")
    print("fitting EPL + shear ...")
    macro = jaxcab.fit_macromodel(mock, "epl_shear", seed=args.seed, init="truth")
    print(f"  converged: {macro.converged}")
    print(f"fitting CAB on {args.n_realizations} noise realisations ...")
    cab = jaxcab.fit_cab(mock, n_realizations=args.n_realizations, init=macro, seed=args.seed)
    print(f"  converged {int(np.sum(cab.converged))}/{cab.converged.size}, "
          f"compile {cab.compile_s:.0f} s, run {cab.run_s:.0f} s")
    true = mock.truth.log_flux_ratios
    spread = np.std(cab.per_realization[cab.converged], axis=0)
    print(f"{'':>5} {'true':>8} {'epl_shear':>9} {'CAB':>8} {'CAB scatter':>12}")
    for k, name in enumerate(PAIR_LABELS):
        print(f"{name:>5} {true[k]:8.4f} {macro.log_flux_ratios[k]:9.4f} "
              f"{cab.log_flux_ratios[k]:8.4f} {spread[k]:12.4f}")


if __name__ == "__main__":
    main()
