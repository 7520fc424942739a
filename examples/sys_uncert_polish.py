"""The uncertified fits of a calibration row, refitted with a least-squares polish: BFGS as
in the row (same start, same steps), then Levenberg-Marquardt from where it stopped
(``BFGSOptions(polish=LeastSquaresOptions())``), certified; S before and after.

    python examples/sys_uncert_polish.py campaigns/sys_uncert/c2.0-baseline \
        --out examples/results/sys_uncert/polish_c2.0-baseline.csv

Writes one CSV row per refitted mock as it finishes (an interrupted run keeps them).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max", type=int, default=1000, help="at most this many mocks")
    args = ap.parse_args()
    from _calibration_rows import csv_rows, load_row, task_mock_and_images

    from jaxcab.fit import fit_cab
    from jaxcab.fit.optimise import BFGSOptions, LeastSquaresOptions

    results, cal, tasks = load_row(args.store)
    todo = [r for r, used in zip(results, cal.used, strict=True) if not used][: args.max]
    print(f"{len(todo)} uncertified fits of {len(results)}", flush=True)
    keys = ["id", "seed", "grad_norm_before", "max_abs_S_before", "loss_before",
            "grad_norm_after", "hess_min_after", "certified_after", "max_abs_S_after",
            "loss_after", "n_polished", "time_s"]
    with csv_rows(args.out, keys) as write:
        for r in todo:
            t0 = time.perf_counter()
            mock, images, fit = task_mock_and_images(tasks[r["id"]])
            solver = BFGSOptions(max_steps=fit["max_steps"], polish=LeastSquaresOptions())
            res = fit_cab(mock, images=images, certify=True, solver=solver,
                          cab=fit["cab_deflector"])
            cab = r["fits"]["cab"]
            f_true = np.asarray(r["F_true"])
            s_before = f_true - np.asarray(cab["per_realization"][0], float)
            s_after = f_true - res.per_realization[0]
            write({"id": r["id"], "seed": r["seed"], "grad_norm_before": cab["grad_norm"][0],
                   "max_abs_S_before": float(np.max(np.abs(s_before))),
                   "loss_before": cab["loss"][0], "grad_norm_after": float(res.grad_norm[0]),
                   "hess_min_after": float(res.hess_min[0]),
                   "certified_after": bool(res.certified[0]),
                   "max_abs_S_after": float(np.max(np.abs(s_after))),
                   "loss_after": float(res.losses.min()), "n_polished": 1,
                   "time_s": time.perf_counter() - t0})

if __name__ == "__main__":
    main()
