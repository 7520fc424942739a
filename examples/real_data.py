"""From FITS files to CAB flux ratios, as for real data.

1. simulate an HST-like mock quad (0.05" pixels, pixelated non-Gaussian "hst_like" PSF,
   supersampled 3x, the deflector's light: one elliptical Sérsic) and write it as a FITS
   file (SCI in counts/s with a TAN WCS centred on the lens, EXPTIME, BKG_RMS, a PSF
   extension; a table of the quasar image positions, as an astrometric catalogue would give
   them);
2. read it back as a user would (:func:`jaxcab.io.fits.read_observation`): the WCS gives the
   arcsec grid around the lens, the PSF extension a PixelPSF; the quasar images are also found
   automatically from the peaks, to show the labelling rule;
3. fit the EPL + shear macromodel with one lens-light Sérsic (generic initial shape, solved
   linearly), then CAB models (inheriting the fitted lens light) on ``N_s`` data sets
   resampled from the residuals of the macromodel fit (the truth is not used anywhere);
4. print the flux ratios against the truth, check that fitting the mock directly gives the
   same numbers, and export the macromodel fit to COOLEST.

    python examples/real_data.py [--small] [--no-lens-light] [--n-realizations 10] [--seed 1]
                                 [--out DIR]

``--small`` (90 x 90 pixels, theta_E = 1.5", 16-pixel cutouts, Sérsic host, no
supersampling) runs in a few minutes on 2 CPU cores; the default, the paper's set-up
(200 x 200 pixels, 40-pixel cutouts, real-galaxy host), takes much longer.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import jaxcab
from jaxcab.io.coolest import export_coolest
from jaxcab.io.fits import read_observation, write_observation
from jaxcab.mocks import make_mock
from jaxcab.observation import find_quasar_images
from jaxcab.stats import PAIR_LABELS

SMALL = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1, source="sersic",
             source_size_scale=0.3)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="a small, fast mock")
    ap.add_argument("--p-min", type=float, default=None, help="lensing information P_min")
    ap.add_argument("--n-realizations", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-lens-light", action="store_true", help="no deflector light")
    ap.add_argument("--out", type=Path, default=Path("real_data_out"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    options = dict(SMALL) if args.small else {}
    p_min = args.p_min or (1e4 if args.small else 900.0)
    t0 = time.perf_counter()
    print(f"simulating an HST-like mock (P_min = {p_min:g}, pixel PSF) ...", flush=True)
    lens_light = None if args.no_lens_light else True
    n_ll = 0 if args.no_lens_light else 1  # what the fits model (a user knows the image)
    mock = make_mock("baseline", "cross", p_min, seed=args.seed, psf="hst_like",
                     lens_light=lens_light, **options)
    path = args.out / "lens.fits"
    write_observation(path, mock, centre_radec=(150.0, 2.0), overwrite=True)
    print(f"  wrote {path} ({time.perf_counter() - t0:.0f} s)")

    # -- as a user: read the file --------------------------------------------------------
    obs = read_observation(path)  # origin at CRPIX (the lens), PSF and image table from file
    print(f"read: {obs.frame.ny}x{obs.frame.nx} px of {obs.frame.pixel_scale}\", PSF "
          f"{type(obs.psf).__name__} {obs.psf.shape if hasattr(obs.psf, 'shape') else ''}, "
          f"t_exp {float(obs.noise.t_exp):g} s, sigma_bkg {float(obs.noise.sigma_bkg):g}")
    x, y = find_quasar_images(obs.data, obs.frame)
    d = np.hypot(x[:, None] - obs.x_images[None], y[:, None] - obs.y_images[None])
    print("automatic images (brightest first, then counter-clockwise): catalogue index "
          f"{np.argmin(d, 1).tolist()}, offsets {np.round(np.min(d, 1) * 1e3, 1).tolist()} mas")

    print(f"fitting EPL + shear{' + lens light' if n_ll else ''} ...", flush=True)
    macro = jaxcab.fit_macromodel(obs, seed=args.seed, lens_light=n_ll)
    print(f"  converged {macro.converged}, loss {macro.loss:.1f} "
          f"({macro.compile_s + macro.run_s:.0f} s)")
    print(f"fitting CAB on {args.n_realizations} residual resamplings ...", flush=True)
    cab = jaxcab.fit_cab(obs, n_realizations=args.n_realizations, init=macro, seed=args.seed)
    print(f"  converged {cab.n_converged}/{cab.converged.size} "
          f"({cab.compile_s + cab.run_s:.0f} s)")

    true = mock.truth.log_flux_ratios
    spread = np.std(cab.per_realization[cab.converged], axis=0)
    print(f"{'':>5} {'true':>8} {'epl_shear':>9} {'CAB':>8} {'CAB scatter':>12}")
    for k, name in enumerate(PAIR_LABELS):
        print(f"{name:>5} {true[k]:8.4f} {macro.log_flux_ratios[k]:9.4f} "
              f"{cab.log_flux_ratios[k]:8.4f} {spread[k]:12.4f}")

    direct = jaxcab.fit_macromodel(mock, seed=args.seed, lens_light=n_ll)
    diff = np.max(np.abs(direct.log_flux_ratios - macro.log_flux_ratios))
    print(f"fitting the mock directly: max |Delta F| = {diff:.2e} vs the FITS round trip")
    out = export_coolest(args.out / "macromodel.json", macro, obs)
    print(f"COOLEST export: {out}  (total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
