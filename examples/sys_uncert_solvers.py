"""BFGS against least-squares solvers (Levenberg-Marquardt, dogleg) on the same high-SNR CAB
fits: loss reached, whitened gradient, steps, wall time, S = F_true - F_hat.

    python examples/sys_uncert_solvers.py --mocks 0,1 \
        --out examples/results/sys_uncert/solvers.csv

Mocks: ``suite_specs("high_snr", 0, ..., case="baseline", cutout_size=40, supersampling=1)``
(the c2.0-baseline calibration row), one noise realisation each (the row's), from the true CAB
quantities. Times include compilation (one process: the first mock pays it).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocks", default="0,1")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    import jax

    from jaxcab.fit import fit_cab
    from jaxcab.fit.optimise import BFGSOptions, LeastSquaresOptions
    from jaxcab.mocks.suites import suite_specs

    ks = [int(k) for k in args.mocks.split(",")]
    specs = suite_specs("high_snr", 0, max(ks) + 1, case="baseline", cutout_size=40,
                        supersampling=1)
    solvers = {"bfgs": BFGSOptions(max_steps=1000),
               "levenberg_marquardt": LeastSquaresOptions(max_steps=300),
               "dogleg": LeastSquaresOptions(method="dogleg", max_steps=300)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = ["mock", "solver", "loss", "grad_norm", "steps", "converged", "time_s",
            "max_abs_S", *[f"S{i}" for i in range(6)]]
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for k in ks:
            mock = specs[k].build()
            img = np.asarray(mock.noise_realizations(1, jax.random.PRNGKey(specs[k].seed)))
            f_true = np.asarray(mock.truth.log_flux_ratios)
            for name, solver in solvers.items():
                t0 = time.perf_counter()
                r = fit_cab(mock, images=img, solver=solver)
                s = f_true - r.per_realization[0]
                row = {"mock": k, "solver": name, "loss": float(r.losses.min()),
                       "grad_norm": float(r.grad_norm[0]), "steps": int(r.steps.ravel()[0]),
                       "converged": bool(r.converged[0]),
                       "time_s": time.perf_counter() - t0,
                       "max_abs_S": float(np.max(np.abs(s))),
                       **{f"S{i}": float(v) for i, v in enumerate(s)}}
                w.writerow(row)
                fh.flush()
                print(row, flush=True)


if __name__ == "__main__":
    main()
