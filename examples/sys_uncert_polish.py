"""The uncertified fits of a calibration row, refitted with a least-squares polish: BFGS as
in the row (same start, same steps), then Levenberg-Marquardt from where it stopped
(``BFGSOptions(polish=LeastSquaresOptions())``), certified; S before and after.

    python examples/sys_uncert_polish.py campaigns/sys_uncert/c2.0-baseline \
        --out examples/results/sys_uncert/polish_c2.0-baseline.csv

Writes one CSV row per refitted mock as it finishes (an interrupted run keeps them).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max", type=int, default=1000, help="at most this many mocks")
    args = ap.parse_args()
    from jaxcab.campaign.calibrate import calibration_from_results
    from jaxcab.campaign.spec import Task
    from jaxcab.campaign.store import Store
    from jaxcab.fit import fit_cab
    from jaxcab.fit.optimise import BFGSOptions, LeastSquaresOptions

    store = Store(args.store)
    results = store.results()
    cal = calibration_from_results(results)
    tasks = {t.id: t for t in store.tasks}
    todo = [r for r, used in zip(results, cal.used, strict=True) if not used][: args.max]
    print(f"{len(todo)} uncertified fits of {len(results)}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = ["id", "seed", "grad_norm_before", "max_abs_S_before", "loss_before",
            "grad_norm_after", "hess_min_after", "certified_after", "max_abs_S_after",
            "loss_after", "n_polished", "time_s"]
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in todo:
            t0 = time.perf_counter()
            task = Task.from_dict(tasks[r["id"]].to_dict())
            mock = task.mock.build()
            fit = task.fit
            images = mock.model[None] if fit.get("cab_images") == "noiseless" else None
            solver = BFGSOptions(max_steps=fit["max_steps"], polish=LeastSquaresOptions())
            res = fit_cab(mock, 1, "truth", task.mock.seed, images=images, certify=True,
                          solver=solver, cab=fit.get("cab_deflector", "sie"))
            cab = r["fits"]["cab"]
            f_true = np.asarray(r["F_true"])
            s_before = f_true - np.asarray(cab["per_realization"][0], float)
            s_after = f_true - res.per_realization[0]
            row = {"id": r["id"], "seed": r["seed"], "grad_norm_before": cab["grad_norm"][0],
                   "max_abs_S_before": float(np.max(np.abs(s_before))),
                   "loss_before": cab["loss"][0], "grad_norm_after": float(res.grad_norm[0]),
                   "hess_min_after": float(res.hess_min[0]),
                   "certified_after": bool(res.certified[0]),
                   "max_abs_S_after": float(np.max(np.abs(s_after))),
                   "loss_after": float(res.losses.min()), "n_polished": 1,
                   "time_s": time.perf_counter() - t0}
            w.writerow(row)
            fh.flush()
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()
                   if k != "id"}, flush=True)


if __name__ == "__main__":
    main()
