"""Did the source centre lock onto a traced ray where the soft core moved a calibration fit?
For chosen mocks of a calibration row: the CAB fit as in the row (from the true CAB
quantities, BFGS, 1000 steps, certified) in ``--variants``: ``none``, ``core``
(``sersic_core="auto"``), ``mask`` (no core, the pixels within ``--mask-radius`` arcsec of
each true quasar image left out of the likelihood: a diagnostic, placed with the truth);
max |S|, the certificate and the source centre's distance from the nearest traced ray
(:func:`jaxcab.fit.checks.sample_distances`) of each.

    python examples/sys_uncert_lock_on.py --seeds 8,11,15,20,24,22,0 \\
        --out examples/results/sys_uncert/core/lock_on.csv
    python examples/sys_uncert_lock_on.py --seeds 8,11,15,20,24,22,0 --mask-radius 0.15 \\
        --variants mask --out examples/results/sys_uncert/core/centre_mask.csv

Writes one CSV row per fit as it finishes (an interrupted run keeps them).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="8,11,15,20,24,22,0")
    ap.add_argument("--case", default="baseline")
    ap.add_argument("--mask-radius", type=float, default=0.15)
    ap.add_argument("--variants", default="none,core", help="of none, core, mask")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    from _calibration_rows import csv_rows, task_mock_and_images

    from jaxcab.campaign.calibrate import calibration_spec
    from jaxcab.campaign.spec import parse_spec
    from jaxcab.fit import fit_cab
    from jaxcab.fit._inputs import fit_inputs
    from jaxcab.fit.checks import sample_distances
    from jaxcab.fit.optimise import BFGSOptions

    seeds = [int(s) for s in args.seeds.split(",")]
    tasks = parse_spec(calibration_spec(args.case, max(seeds) + 1, polish="none")).tasks
    keys = ["seed", "variant", "sersic_core", "max_abs_S", "loss", "grad_norm", "hess_min",
            "certified", "source_to_ray", "max_mu_fit", "excluded_pixels", "time_s"]
    with csv_rows(args.out, keys) as write:
        for seed in seeds:
            mock, images, fit = task_mock_and_images(tasks[seed])
            problem = fit_inputs(mock, images=images).problem
            f_true = np.asarray(mock.truth.log_flux_ratios)
            xs, ys = (np.asarray(a) for a in mock.frame.coordinates())
            near = np.zeros(xs.shape, bool)
            for xi, yi in zip(mock.truth.x_images, mock.truth.y_images, strict=True):
                near |= np.hypot(xs - float(xi), ys - float(yi)) < args.mask_radius
            for variant in args.variants.split(","):
                t0 = time.perf_counter()
                r = fit_cab(mock, images=images, certify=True,
                            sersic_core="auto" if variant == "core" else 0.0,
                            exclude=near if variant == "mask" else None,
                            solver=BFGSOptions(max_steps=fit["max_steps"]))
                params = {k: v[0] for k, v in r.params.items()}
                s = f_true - r.per_realization[0]
                write({"seed": seed, "variant": variant, "sersic_core": r.model.sersic_core,
                       "max_abs_S": float(np.max(np.abs(s))), "loss": float(r.losses.min()),
                       "grad_norm": float(r.grad_norm[0]), "hess_min": float(r.hess_min[0]),
                       "certified": bool(r.certified[0]),
                       "source_to_ray": sample_distances(r.model, problem, params).source,
                       "max_mu_fit": float(np.max(r.model.magnifications(params))),
                       "excluded_pixels": r.excluded_pixels,
                       "time_s": time.perf_counter() - t0})


if __name__ == "__main__":
    main()
