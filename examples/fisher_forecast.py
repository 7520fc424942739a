"""Fisher forecast curves of the CAB (or macromodel) flux-ratio errors on a paper-size mock:
sigma(F_ij) against the host brightness (as arc SNR and P_min), the cutout size, the PSF
width, the pixel size and the shapelet order n_max, each at the true parameters (no fit).

    python examples/fisher_forecast.py [--method cab] [--quick] [--out examples/results]

Paper-size: 200 x 200 pixels of 0.05", theta_E = 3", 40-pixel cutouts, 80 mas PSF,
supersampling 3, a Sérsic host (the real-galaxy host works too: ``--source real``).
``--quick``: the small test mock (90 pixels, 16-pixel cutouts, supersampling 1) and fewer
points, for a smoke run. Each new shape compiles once (about 20 s on a free CPU core at
paper size, much more on a loaded machine); the brightness scan is one compile. Writes one
PNG per scan and ``fisher_forecast.png`` (all panels) to ``--out``; every point is logged.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import numpy as np

from jaxcab.fit.forecast_scan import scan_brightness, scan_setting
from jaxcab.mocks import make_mock


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="cab", choices=["cab", "epl_shear",
                                                        "epl_shear_multipoles"])
    ap.add_argument("--source", default="sersic", choices=["sersic", "real"])
    ap.add_argument("--p-min", type=float, default=900.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", nargs="*", default=None,
                    help="scans to run: brightness cutout_size psf_sigma pixel_scale n_max")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s] %(message)s",
                        datefmt="%H:%M:%S")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxcab.plots.forecast import plot_scan, plot_scans

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    make = dict(case="baseline", configuration="cross", p_min=args.p_min, seed=args.seed,
                source=args.source)
    if args.quick:
        inst = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1,
                    source_size_scale=0.3)
        grids = dict(brightness=[0.3, 1.0, 3.0], cutout_size=[10, 16, 22],
                     psf_sigma=[0.06, 0.1], pixel_scale=[0.04, 0.05], n_max=[2, 5])
    else:
        inst = {}
        # pixel_scale with n_pix and cutout_size in arcsec fixed (10" frame, 2" cutouts)
        grids = dict(brightness=[0.1, 0.3, 1.0, 3.0, 10.0], cutout_size=[24, 32, 40, 56],
                     psf_sigma=[0.04, 0.06, 0.08, 0.12], pixel_scale=[0.04, 0.05, 0.08],
                     n_max=[0, 2, 5, 8])
    wanted = args.only or list(grids)
    t0 = time.perf_counter()
    scans, axes = [], []
    for name in wanted:
        if name == "brightness":
            mock = make_mock(make["case"], make["configuration"], make["p_min"],
                             seed=make["seed"], source=args.source, **inst)
            scan = scan_brightness(mock, grids[name], args.method)
            x = "snr_arc"
        elif name == "pixel_scale":
            vals = grids[name]
            base = inst.get("pixel_scale", 0.05)
            n_pix0, cut0 = inst.get("n_pix", 200), inst.get("cutout_size", 40)
            points, amp = [], None
            # n_pix and cutout_size follow the pixel size (fixed field of view): one scan
            # per value, merged
            for ps in vals:
                kw = {**inst, "n_pix": int(round(n_pix0 * base / ps)),
                      "cutout_size": int(round(cut0 * base / ps))}
                points.append(scan_setting(name, [ps], args.method,
                                           mock_kwargs={**make, **kw}, amplitude=amp))
                if amp is None:  # the host brightness of the first pixel size for all
                    amp = float(make_mock(**make, **kw).truth.source.amp)
            scan = _merge(points)
            x = "value"
        else:
            kw = {k: v for k, v in inst.items() if k != name}
            scan = scan_setting(name, grids[name], args.method, mock_kwargs={**make, **kw})
            x = "value"
        scans.append(scan)
        axes.append(x)
        fig, ax = plt.subplots(figsize=(5, 3.8))
        plot_scan(scan, ax, x=x)
        fig.tight_layout()
        fig.savefig(out / f"fisher_{args.method}_{name}.png", dpi=110)
        plt.close(fig)
        print(f"{name}: values {scan.values.tolist()}\n  sigma(F_ij) rows:\n"
              f"{np.array2string(scan.sigma, precision=4)}\n  SNR_arc "
              f"{np.round(scan.snr_arc).tolist()}, P_min {np.round(scan.p_min).tolist()}",
              flush=True)
    fig = plot_scans(scans, x=axes)
    fig.savefig(out / f"fisher_forecast_{args.method}.png", dpi=110)
    print(f"done in {time.perf_counter() - t0:.0f} s; figures in {out}")


def _merge(scans):
    import dataclasses

    first = scans[0]
    return dataclasses.replace(
        first,
        values=np.concatenate([s.values for s in scans]),
        sigma=np.concatenate([s.sigma for s in scans]),
        snr_arc=np.concatenate([s.snr_arc for s in scans]),
        p_min=np.concatenate([s.p_min for s in scans]),
        forecasts=sum((s.forecasts for s in scans), ()),
        wall_s=np.concatenate([s.wall_s for s in scans]),
        complete=all(s.complete for s in scans),
    )


if __name__ == "__main__":
    main()
