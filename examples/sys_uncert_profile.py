"""The truth-profile diagnostic (:func:`jaxcab.fit.checks.truth_profile.truth_profile`) on the
mocks of a calibration row: refit each (the row's settings), then refit with the flux ratios
pinned to the truth; ``delta_loss > 0``: the CAB likelihood itself prefers the biased
prediction (model error), ``< 0``: the free fit missed a better optimum (fitter error).

    python examples/sys_uncert_profile.py campaigns/sys_uncert/c2.0-baseline \
        --worst 8 --random 4 --out examples/results/sys_uncert/profile_c2.0-baseline.csv

``--worst N``: the N mocks with the largest max |S|; ``--random M``: M others (seeded).
Writes a CSV row per mock as it finishes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--out", required=True)
    ap.add_argument("--worst", type=int, default=8)
    ap.add_argument("--random", type=int, default=4)
    args = ap.parse_args()
    from _calibration_rows import csv_rows, load_row, task_mock_and_images

    from jaxcab.fit import fit_cab
    from jaxcab.fit.checks.truth_profile import truth_profile
    from jaxcab.fit.optimise import BFGSOptions

    results, cal, tasks = load_row(args.store)
    worst = np.argsort(-np.nan_to_num(np.abs(cal.errors).max(axis=1), nan=np.inf))
    pick = list(worst[: args.worst])
    rest = [i for i in range(len(results)) if i not in pick]
    rng = np.random.default_rng(0)
    pick += list(rng.choice(rest, size=min(args.random, len(rest)), replace=False))
    keys = ["id", "seed", "picked", "max_abs_S", "certified", "loss_free", "loss_pinned",
            "delta_loss", "pin_rms", "pinned_converged", "verdict", "time_s"]
    with csv_rows(args.out, keys) as write:
        for n, i in enumerate(pick):
            t0 = time.perf_counter()
            r = results[i]
            mock, images, fit = task_mock_and_images(tasks[r["id"]])
            res = fit_cab(mock, images=images, cab=fit["cab_deflector"],
                          solver=BFGSOptions(max_steps=fit["max_steps"]))
            prof = truth_profile(mock, res, images)
            write({"id": r["id"], "seed": r["seed"],
                   "picked": "worst" if n < args.worst else "random",
                   "max_abs_S": float(np.max(np.abs(prof.errors_free))),
                   "certified": bool(cal.certified[i]), "loss_free": prof.loss_free,
                   "loss_pinned": prof.loss_pinned, "delta_loss": prof.delta_loss,
                   "pin_rms": prof.pin_rms, "pinned_converged": prof.converged,
                   "verdict": prof.verdict, "time_s": time.perf_counter() - t0})

if __name__ == "__main__":
    main()
