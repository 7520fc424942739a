"""Real quads: HST F814W data + JWST MIRI flux ratios through what jaxcab's public API fits today.

For each lens folder of the shared ``real_quads`` data set (``jaxcab.io.real_quads``): the
observation (HST frame kept exactly, RA to the left; pixel PSF with samana's PSF variance
map), the macromodel ``fit_macromodel(obs, "epl_shear")`` (one Sérsic lens light, as the
fit layer's ``lens_light="auto"`` gives) and, with ``--cab N``, ``fit_cab(obs, init=macro,
n_realizations=N)``; then the fitted theta_E / slope / shear beside the published start values
and the predicted F_ij = ln(f_i/f_j) against MIRI with delta F = (F_pred - F_MIRI) / sigma_MIRI.

NOT the published model: the real lenses need features the fit layer does not have yet
(several lens-light Sérsics, PSJ1606's satellite SIS with its priors, m = 1, 3, 4
multipoles, the 5 mas image-position prior); disagreements here are model failures first.

Usage: ``python examples/real_quads.py [LENS ...] [--root DIR] [--cab N] [--fast]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import jaxcab
from jaxcab.io.real_quads import SHARED_LENSES, find_real_quads, load_real_quad
from jaxcab.stats import PAIR_LABELS


def default_root() -> Path:
    root = find_real_quads(__file__)
    if root is None:
        raise SystemExit("real_quads folder not found: pass --root or set JAXCAB_REAL_QUADS")
    return root


def report(lens: str, q, macro, cab, wall: float) -> str:
    f_obs, c_obs = q.log_flux_ratios()
    s_obs = np.sqrt(np.diag(c_obs))
    s = q.start
    d = macro.derived
    n_pix = sum(c.ny * c.nx for c in q.observation.cutouts)
    lines = [
        f"== {lens}  (wall {wall:.0f} s on this machine, compile included)",
        f"macromodel: theta_E {float(macro.params['theta_E']):.4f} (start {s['theta_E']:.4f}), "
        f"gamma {float(macro.params['t']) + 1:.3f} (start {s['gamma']:.3f}), gamma_ext "
        f"{d['gamma_ext']:.3f} (start {np.hypot(s['gamma1'], s['gamma2']):.3f}); "
        f"converged {macro.converged}; 2 loss / n_pix = {2 * macro.loss / n_pix:.2f} "
        "(imaging chi2_red plus the position and prior terms)",
        f"{'':4} {'MIRI':>14} {'epl_shear':>9} {'dF':>6}"
        + (f" {'CAB':>14} {'dF':>6}" if cab else ""),
    ]
    for k, name in enumerate(PAIR_LABELS):
        fm = float(macro.log_flux_ratios[k])
        dfm = (fm - f_obs[k]) / s_obs[k]
        row = f"{name:4} {f_obs[k]:7.3f}+-{s_obs[k]:.3f} {fm:9.3f} {dfm:6.1f}"
        if cab is not None:
            fc = float(np.nanmedian(cab.log_flux_ratios[:, k]))
            sc = float(cab.sigma[k]) if cab.sigma is not None else float(
                np.nanstd(cab.log_flux_ratios[:, k]))
            tot = np.hypot(s_obs[k], sc)
            row += f" {fc:7.3f}+-{sc:.3f} {(fc - f_obs[k]) / tot:6.1f}"
        lines.append(row)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("lenses", nargs="*", default=list(SHARED_LENSES))
    ap.add_argument("--root", type=Path, default=None)
    ap.add_argument("--cab", type=int, default=0, help="CAB noise realisations (0: none)")
    ap.add_argument("--fast", action="store_true", help="fewer starts (a smoke run)")
    args = ap.parse_args()
    root = args.root or default_root()
    opts = dict(n_starts=4, n_candidates=32, max_steps=300, polish=False) if args.fast else {}
    for lens in args.lenses:
        t0 = time.time()
        q = load_real_quad(root / lens)
        macro = jaxcab.fit_macromodel(q.observation, "epl_shear", **opts)
        cab = (jaxcab.fit_cab(q.observation, init=macro, n_realizations=args.cab)
               if args.cab else None)
        print(report(lens, q, macro, cab, time.time() - t0), flush=True)


if __name__ == "__main__":
    main()
