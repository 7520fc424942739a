"""The README's main job: a lens overview demo (grows into the full flux-ratio demo)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from jaxcab.lensing import curved_arc_quantities, magnification
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear
from jaxcab.solve import critical_curves_and_caustics, point_in_caustic, solve_lens_equation


def demo_lens():
    """The embedded default lens: EPL + shear + elliptical multipoles m = 1, 3, 4."""
    theta_e, q, phi = 1.5, 0.75, 0.35
    return (
        EPL(theta_E=theta_e, t=1.05, q=q, phi=phi)
        + Shear(gamma=0.06, phi=-0.5)
        + EllipticalMultipole(m=1, a_m=0.004, phi_m=0.3, q=q, phi=phi, theta_E=theta_e)
        + EllipticalMultipole(m=3, a_m=0.005, phi_m=0.1, q=q, phi=phi, theta_E=theta_e)
        + EllipticalMultipole(m=4, a_m=0.015, phi_m=0.0, q=q, phi=phi, theta_E=theta_e)
    )


def run_lens_demo(out_dir: str | Path = "jaxcab_demo", *, beta=(0.03, -0.02), log=print) -> dict:
    """Critical curves, caustics, the images of a source inside the tangential caustic and their
    CAB quantities; prints a table and writes ``lens_demo.png``. Returns what it computed."""
    import matplotlib

    matplotlib.use("Agg")
    from jaxcab.plots import plot_lens_overview

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    lens = demo_lens()
    log("[1/4] critical curves and caustics ...")
    crit, caus = critical_curves_and_caustics(lens)
    inside = any(bool(point_in_caustic(c, *beta)) for c in caus.tangential)
    where = "inside" if inside else "OUTSIDE"
    log(f"      source at beta = {beta} is {where} the tangential caustic")
    log("[2/4] solving the lens equation ...")
    images = solve_lens_equation(lens, *beta, min_magnification=0.1)
    log("[3/4] CAB quantities at the images ...")
    cab = curved_arc_quantities(lens, images.x, images.y)
    mu = np.asarray(magnification(lens, images.x, images.y))
    names = ("x", "y", "mu", "l_rad", "l_tan", "phi_tan", "s_tan", "dtan_l_tan")
    log("img " + " ".join(f"{n:>10}" for n in names))
    rows = np.stack([images.x, images.y, mu, *(np.asarray(v) for v in cab)], axis=-1)
    for i, row in enumerate(rows):
        log(f"{i:>3} " + " ".join(f"{v:10.4f}" for v in row))
    check = np.asarray(cab.lambda_rad) * np.asarray(cab.lambda_tan)
    err = np.max(np.abs(check - mu) / np.abs(mu))
    log(f"      max |mu - lambda_rad lambda_tan| / |mu| = {err:.2e}")
    log("[4/4] figure ...")
    fig = plot_lens_overview(lens, beta, images, cab, crit, caus, extent=2.5,
                             title="EPL + shear + multipoles (m = 1, 3, 4)")
    path = out / "lens_demo.png"
    fig.savefig(path, dpi=120)
    log(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return {"lens": lens, "images": images, "cab": cab, "figure": path}
