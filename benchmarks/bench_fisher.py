"""Time of one Fisher forecast of a full-size quad, compile apart from run, CAB and macro.

    .venv/bin/python benchmarks/bench_fisher.py [--p-min 700] [--seed 0] [--supersampling 3]
        [--source real|sersic] [--repeat 3] [--method cab macro]

Set-up: ``make_mock("baseline", "cross", p_min, seed)`` at the paper defaults (200 x 200
pixels of 0.05", theta_E = 3", 40 x 40 cutouts, supersampling 3, real AEGIS host), the
forecast at the truth (:func:`jaxcab.fisher_forecast`). The first call traces and compiles
:func:`~jaxcab.fit.fisher.fisher_information` (its wall time minus a warm call's is the
compile); the next ``--repeat`` calls, on new data of the same shapes (the host light
scaled by 0.5 ... 2: what a brightness scan does), must not retrace (the trace count is
printed) and give the run time (the median; the numpy algebra after the derivatives is
included). Prints the machine load: the 2-core VM is shared, report it with the numbers.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit.fisher import TRACE_COUNT, _setup_and_params, fisher_forecast
from jaxcab.likelihood import make_data, make_problem
from jaxcab.mocks import make_mock


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--supersampling", type=int, default=3)
    ap.add_argument("--source", choices=("real", "sersic"), default="real")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--method", nargs="+", choices=("cab", "epl_shear", "epl_shear_multipoles"),
                    default=["cab", "epl_shear"])
    args = ap.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}, cpus {os.cpu_count()}, "
          f"load average {os.getloadavg()}")
    t0 = time.perf_counter()
    mock = make_mock("baseline", "cross", args.p_min, seed=args.seed,
                     supersampling=args.supersampling, source=args.source)
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    print(f"mock: {time.perf_counter() - t0:.1f} s, P_min {mock.p_min:.0f}, SNR_arc "
          f"{mock.snr_arc:.0f}, cutouts {mock.cutouts[0].ny}x{mock.cutouts[0].nx}, "
          f"supersampling {mock.supersampling}, {problem.n_pixels} pixels")
    scales = np.geomspace(0.5, 2.0, max(args.repeat, 1))
    for method in args.method:
        setup_params = _setup_and_params(mock, "truth", method, None)
        name = type(setup_params[0]).__name__
        data = make_data(problem, mock.model, mock.noise)
        before = TRACE_COUNT[name]
        t0 = time.perf_counter()
        fc = fisher_forecast((problem, data), setup_params, method)
        first = time.perf_counter() - t0
        runs = []
        for a in scales:
            img = np.asarray(mock.point_source_model) + a * np.asarray(mock.arc_model)
            d = make_data(problem, img, mock.noise)
            t0 = time.perf_counter()
            fisher_forecast((problem, d), setup_params, method)
            runs.append(time.perf_counter() - t0)
        run = float(np.median(runs))
        print(f"{method}: {len(fc.parameter_names)} parameters, first call {first:.1f} s "
              f"(compile ~{first - run:.1f} s), run {run:.2f} s (median of {len(runs)}: "
              f"{np.round(runs, 2).tolist()}), traces {TRACE_COUNT[name] - before}, "
              f"sigma(F_ij) {np.round(fc.sigma, 4).tolist()}, cond {fc.condition_number:.2g}")
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
