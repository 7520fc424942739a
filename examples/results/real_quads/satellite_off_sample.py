"""The test of the diagnosis in ``satellite_probe.txt``: PSJ1606's macromodel refitted exactly as
``examples/real_quads.py PSJ1606-2333 --starts 3 --polish --sky`` does, except that the
satellite's *start* is moved 0.01" in x and y off the published position (a pixel centre, where
its SIS and Sérsic are singular). The priors are unchanged (centred on the published position,
sigma 0.05"). Prints the fit's certificate, the satellite centre's distance from the nearest
likelihood sample and the flux ratios; saves the fit to ``OUT/macro.npz``.

Usage: ``python examples/results/real_quads/satellite_off_sample.py OUT > satellite_off_sample.txt``
"""

import sys
import time
from pathlib import Path

import numpy as np

import jaxcab
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.storage import save_result
from jaxcab.io.real_quads import find_real_quads, load_real_quad

SHIFT = 0.01  # arcsec, in x and in y
SIGMA_ASTRO = 0.005  # as examples/real_quads.py


def main(out: Path) -> None:
    q = load_real_quad(find_real_quads(Path(__file__).parents[2] / "real_quads.py")
                       / "PSJ1606-2333")
    sat = dict(q.satellite())
    sat["center_x"] += SHIFT
    sat["center_y"] += SHIFT
    t0 = time.time()
    macro = jaxcab.fit_macromodel(
        q.observation, "epl_shear_multipoles", init=q.start_params(multipoles=True),
        lens_light=q.lens_light_components(), satellite=sat, priors=q.priors(multipoles=True),
        sigma_astro=SIGMA_ASTRO, n_starts=3, max_steps=500, polish=True, sample="laplace",
        sky=True, certify=True)
    wall = time.time() - t0
    out.mkdir(parents=True, exist_ok=True)
    save_result(out / "macro.npz", macro, info={"lens": q.name, "wall_s": wall})
    inp = fit_inputs(q.observation)
    xs, ys = np.asarray(inp.problem.x).ravel(), np.asarray(inp.problem.y).ravel()
    c = np.asarray(macro.params["satellite_center"])
    print(f"satellite start shifted by ({SHIFT}, {SHIFT}) arcsec; wall {wall:.0f} s")
    print(f"loss {macro.loss:.2f}, converged {macro.converged}, whitened |grad| "
          f"{macro.grad_norm:.3g}, Hessian eigenvalues [{macro.hess_min:.3g}, "
          f"{macro.hess_max:.3g}], certified {macro.certified}")
    print(f"satellite centre ({c[0]:.6f}, {c[1]:.6f}); nearest likelihood sample "
          f"{np.hypot(xs - c[0], ys - c[1]).min():.2e} arcsec away; theta_E "
          f"{float(macro.params['satellite_theta_E']):.4f}")
    f_obs, _ = q.log_flux_ratios()
    print("F (fit) ", np.round(macro.log_flux_ratios, 3).tolist())
    print("F (MIRI)", np.round(f_obs, 3).tolist())
    print("sigma   ", None if macro.sigma is None else np.round(macro.sigma, 3).tolist(),
          (macro.search or {}).get("laplace_error", "")[:200])


if __name__ == "__main__":
    main(Path(sys.argv[1]))
