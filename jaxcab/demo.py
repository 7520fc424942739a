"""The README's main job: the flux-ratio demo (:func:`run_demo`) and the lens overview
(:func:`run_lens_demo`).

:func:`run_demo` simulates one small mock of each case (baseline, multipoles, subhalo), fits
each by EPL + shear (multi-start BFGS, then NUTS for sigma) and by CAB models on ``N_s``
noise realisations (one vmapped BFGS, then NUTS on one realisation for Sigma_stat), prints
the table of predicted vs true flux ratios with sigma and delta F, and writes the fit panels
and flux-ratio corner plots (:mod:`jaxcab.report`). Every step is stored as soon as it is
done (``<out>/<case>/mock.npz``, ``fit_epl_shear.npz``, ``fit_cab.npz``); ``resume=True``
reuses them (also the ``fit_macro.npz`` of older runs), so an interrupted run loses nothing
finished.

Sizes (:data:`SIZES`): ``"tiny"`` (tests), ``"quick"`` (the README's command; the sigmas
from the Fisher matrix at the best fits instead of NUTS), ``"standard"`` (the default:
minutes on 2 cores), ``"full"`` (the paper's set-up: 200 x 200 pixels, 40-pixel cutouts,
real AEGIS hosts, supersampling 3, 30 realisations; tens of minutes to hours on 2 cores).
A size's ``sigma`` (default ``"nuts"``, the paper's) goes to
:func:`~jaxcab.report.run_fit` as ``macro_sigma`` and ``cab_sigma``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxcab._atomic import save_figure
from jaxcab.lensing import curved_arc_quantities, magnification
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear
from jaxcab.solve import critical_curves_and_caustics, point_in_caustic, solve_lens_equation
from jaxcab.vocabulary import macro_init_name

#: How the macromodel is started (:data:`jaxcab.vocabulary.MACRO_INITS`): "truth" (the mock's
#: true lens) while the data-only guess ("generic") can fail on small mocks (on the quick
#: multipole mock it ends 3.8 above the truth start's loss: examples/results/demo_init/); set
#: it to "generic" to start from the data only.
MACRO_INIT: str = "truth"

#: the three cases, with the configuration and seed of each demo mock
CASES = (("baseline", "cross", 1), ("multipoles", "cusp", 2), ("subhalo", "fold", 3))

_SMALL = dict(theta_E=1.5, n_pix=90, supersampling=1, source="sersic", source_size_scale=0.3)
SIZES: dict[str, dict] = {
    "tiny": dict(mock=dict(_SMALL, n_pix=80, cutout_size=12), p_min=2000.0, n_realizations=2,
                 n_starts=1, max_steps=150, nuts=dict(num_warmup=10, num_samples=10,
                                                     chunk_size=10)),
    "quick": dict(mock=dict(_SMALL, cutout_size=16), p_min=1000.0, n_realizations=10,
                  n_starts=2, max_steps=300, sigma="laplace",
                  nuts=dict(num_warmup=100, num_samples=100, chunk_size=50)),
    "standard": dict(mock=dict(_SMALL, cutout_size=18), p_min=1000.0, n_realizations=30,
                     n_starts=4, max_steps=300, nuts=dict(num_warmup=150, num_samples=200,
                                                          chunk_size=100)),
    "full": dict(mock=dict(source="real"), p_min=700.0, n_realizations=30, n_starts=8,
                 max_steps=500, nuts=dict(num_warmup=300, num_samples=500, chunk_size=100)),
}


def demo_mock(case: str, configuration: str, seed: int, size: str = "standard"):
    """The demo's mock of ``case`` at ``size`` (see :data:`SIZES`)."""
    from jaxcab.mocks import make_mock

    if size not in SIZES:
        raise ValueError(f"size must be one of {tuple(SIZES)}, got {size!r}")
    s = SIZES[size]
    return make_mock(case, configuration, s["p_min"], seed=seed, **s["mock"])


def run_demo(out_dir: str | Path = "jaxcab_demo", *, size: str = "standard",
             cases=CASES, resume: bool = False, macro_init: str | None = None,
             log: Callable[[str], None] = print) -> dict:
    """The three-case flux-ratio demo (see the module docstring). ``cases``: ``(case,
    configuration, seed)`` triples; ``macro_init``: ``"truth"`` or ``"generic"``, None for
    :data:`MACRO_INIT`. Returns
    ``{"rows": table rows, "folders": per-case folders, "wall_s": seconds}``."""
    from jaxcab.mocks import Mock
    from jaxcab.report import find_fit_file, load_fit, run_fit, save_fit, write_report

    if size not in SIZES:
        raise ValueError(f"size must be one of {tuple(SIZES)}, got {size!r}")
    macro_init = macro_init_name(MACRO_INIT if macro_init is None else macro_init)
    s = SIZES[size]
    sigma = s.get("sigma", "nuts")
    out = Path(out_dir)
    t0 = time.perf_counter()
    n_steps = 3 * len(cases) + 1
    step = iter(range(1, n_steps + 1))
    say = lambda msg: log(f"[{next(step)}/{n_steps}] {msg}  ({time.perf_counter() - t0:.0f} s)")  # noqa: E731
    how = (f"NUTS {s['nuts']['num_warmup']} + {s['nuts']['num_samples']} steps"
           if sigma == "nuts" else "Laplace sigmas")
    plus_nuts = " + NUTS" if sigma == "nuts" else ""
    log(f"jaxcab flux-ratio demo, size {size!r}: {len(cases)} mocks, EPL + shear and CAB "
        f"({s['n_realizations']} noise realisations), {how}")
    if macro_init == "truth":
        log("NOTE: the macromodel fits start at the TRUE lens (init='truth'; set "
            "jaxcab.demo.MACRO_INIT = 'generic' or --macro-init generic to start from the "
            "data)")
    if sigma == "nuts":
        log("NOTE: macromodel sigma = 50% half-width of its NUTS posterior (the paper's); CAB "
            "Sigma_stat from NUTS on one realisation + Sigma_sys")
    else:
        log("NOTE: macromodel sigma = 50% half-width of the Laplace (Fisher) Gaussian at the "
            "best fit; CAB Sigma_stat from the Fisher matrix of one realisation + Sigma_sys "
            "(the paper's NUTS: plain `jaxcab demo`)")
    folders = []
    for case, conf, seed in cases:
        folder = out / case
        folders.append(folder)
        say(f"{case}: simulating a {conf} mock (seed {seed})")
        if resume and (folder / "mock.npz").is_file():
            mock = Mock.load(folder / "mock.npz")
            log("      reused mock.npz")
        else:
            mock = demo_mock(case, conf, seed, size)
            mock.save(folder / "mock.npz")
        log(f"      {mock.truth.configuration}, SNR_arc = {mock.snr_arc:.0f}, P_min = "
            f"{mock.p_min:.0f}, cutouts {[c.ny for c in mock.cutouts]} px")
        common = dict(seed=seed, macro_init=macro_init, nuts=s["nuts"], n_starts=s["n_starts"],
                      max_steps=s["max_steps"], macro_sigma=sigma, cab_sigma=sigma, log=log)
        say(f"{case}: EPL + shear fit{plus_nuts}")
        macro_file = find_fit_file(folder, "epl_shear") if resume else None
        if macro_file is not None:
            macro = load_fit(macro_file)[0]
            log(f"      reused {macro_file.name}")
        else:
            macro, view, info = run_fit(mock, "epl_shear", **common)
            save_fit(folder, "epl_shear", macro, view, info)
        say(f"{case}: CAB fits of {s['n_realizations']} realisations{plus_nuts}")
        if not (resume and (folder / "fit_cab.npz").is_file()):
            cab, view, info = run_fit(mock, "cab", cab_init=macro,
                                      n_realizations=s["n_realizations"], **common)
            save_fit(folder, "cab", cab, view, info)
        else:
            log("      reused fit_cab.npz")
    say("table and figures")
    rows = write_report(folders, log=log, table_path=out / "flux_ratios.txt")
    wall = time.perf_counter() - t0
    log(f"wrote {out}/flux_ratios.txt and per case fit_epl_shear.png, fit_cab.png, "
        f"flux_ratio_corner.png; total {wall:.0f} s")
    return {"rows": rows, "folders": folders, "wall_s": wall}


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
    save_figure(fig, path, dpi=120)
    log(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return {"lens": lens, "images": images, "cab": cab, "figure": path}
