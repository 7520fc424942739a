"""The paper's mock quads (§3.1, Appendices A-C), reproducible from a seed.

:func:`make_mock` draws, in this order from ``numpy.random.default_rng(seed)``:

1. the smooth lens (Table tab:mock_params; :mod:`jaxcab.mocks.lens_sampling`);
2. a source position inside the tangential caustic with four images, of the requested
   configuration (:func:`~jaxcab.mocks.configuration.sample_source_in_caustic`);
3. for ``case="subhalo"``, an NFW subhalo in the theta_10 disk of one image
   (:func:`~jaxcab.mocks.subhalo.sample_subhalo`);
4. the host galaxy: a real AEGIS F814W galaxy (interpolated stamp) by default, or an elliptical
   Sérsic drawn from the COSMOS fits (``source="sersic"``, the high-SNR runs of Appendix C),
   centred on the source position; the quasar is a point source at the host centre;
5. the noise, from a JAX key derived from the seed.

The image positions are those of the smooth lens (a subhalo moves them by < 0.1 mas, paper
§3.1.2); the quasar image fluxes are ``quasar_flux`` x the finite-source |mu| with the
subhalo (5 pc FWHM Gaussian at z_source). The host amplitude is tuned so that P_min
(Appendix A) hits ``p_min`` within 5%.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxcab.cosmology import arcsec_per_kpc
from jaxcab.imaging.cutouts import make_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.imaging.simulate import simulate_image
from jaxcab.lensing import curved_arc_quantities, finite_source_magnification, magnification
from jaxcab.light.point_source import PointSources
from jaxcab.mocks.configuration import CONFIGURATIONS, sample_source_in_caustic
from jaxcab.mocks.information import (
    ArcCutout,
    amplitude_for_p_min,
    p_tot,
    reference_precision,
    snr_arc,
)
from jaxcab.mocks.lens_sampling import sample_lens_params
from jaxcab.mocks.mock import Mock, Truth
from jaxcab.mocks.sources import draw_cosmos_sersic, draw_real_galaxy
from jaxcab.mocks.subhalo import Z_LENS, Z_SOURCE, sample_subhalo
from jaxcab.stats import log_flux_ratios

CASES = ("baseline", "multipoles", "multipoles_physical", "subhalo")
SOURCE_FWHM_PC = 5.0
"""FWHM of the quasar's warm-dust region (pc) used for the true magnifications (§3.1.2)."""

DEFAULTS = dict(
    theta_E=3.0,
    n_pix=200,
    pixel_scale=0.05,
    psf_sigma=0.08,
    sigma_bkg=0.0058,
    t_exp=1428.0,
    cutout_size=40,
    supersampling=3,
    quasar_flux=1.0,
    source_size_scale=1.0,
)
"""Instrument and set-up defaults (HST-like, paper §3.1.3). ``quasar_flux`` (counts/s in
the source plane) is this library's choice: the paper does not state it."""


def _source_fwhm_arcsec(z_source: float) -> float:
    return SOURCE_FWHM_PC * 1e-3 * float(arcsec_per_kpc(z_source))


def _arc_cutouts(sim, cutouts, frame, x_img, y_img, cab) -> list[ArcCutout]:
    out = []
    for k, c in enumerate(cutouts):
        gx, gy = c.grid(frame).coordinates()
        cab_k = type(cab)(*(np.asarray(v)[k] for v in cab))
        out.append(ArcCutout(
            x=np.asarray(gx), y=np.asarray(gy),
            s_arc=np.asarray(c.extract(sim.arc_model)),
            s_fixed=np.asarray(c.extract(sim.point_source_model)),
            cab=cab_k, image_xy=(float(x_img[k]), float(y_img[k])),
        ))
    return out


def make_mock(
    case: str = "baseline",
    configuration: str | None = None,
    p_min: float = 700.0,
    seed: int = 0,
    *,
    source: str = "real",
    **overrides,
) -> Mock:
    """One mock quad of ``case`` ("baseline", "multipoles", "multipoles_physical" (Appendix C's
    a4 ~ N(0, 0.01)), "subhalo"), of ``configuration`` ("cross", "cusp", "fold" or None for any),
    with the host amplitude tuned to the lensing information ``p_min``.

    ``overrides``: any of :data:`DEFAULTS` (instrument, cutout size, theta_E, quasar flux,
    ``source_size_scale``) and any lens-prior parameter of Table tab:mock_params (e.g.
    ``gamma_ext=0.05``). Fully determined by ``seed`` and the arguments.
    """
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    if configuration is not None and configuration not in CONFIGURATIONS:
        raise ValueError(f"configuration must be one of {CONFIGURATIONS} or None, "
                         f"got {configuration!r}")
    if source not in ("real", "sersic"):
        raise ValueError(f"source must be 'real' or 'sersic', got {source!r}")
    if not (np.isfinite(p_min) and p_min > 0):
        raise ValueError(f"p_min must be finite and > 0, got {p_min!r}")
    settings = dict(DEFAULTS)
    lens_overrides = {k: v for k, v in overrides.items() if k not in DEFAULTS}
    settings.update({k: v for k, v in overrides.items() if k in DEFAULTS})
    lens_overrides["theta_E"] = settings["theta_E"]
    rng = np.random.default_rng(seed)

    lens_case = "baseline" if case == "subhalo" else case
    lens_params = sample_lens_params(rng, lens_case, **lens_overrides)
    smooth = lens_params.lens()
    sample = sample_source_in_caustic(smooth, rng, configuration)
    x_img, y_img = np.asarray(sample.images.x), np.asarray(sample.images.y)
    beta = np.array([sample.beta_x, sample.beta_y])

    subhalo = None
    lens = smooth
    if case == "subhalo":
        subhalo = sample_subhalo(rng, smooth, x_img, y_img)
        lens = smooth + subhalo.lens()

    if source == "real":
        host = draw_real_galaxy(rng, amp=1.0, center_x=beta[0], center_y=beta[1],
                                size_scale=settings["source_size_scale"])
    else:
        host = draw_cosmos_sersic(rng, amp=1.0, center_x=beta[0], center_y=beta[1],
                                  size_scale=settings["source_size_scale"])

    fwhm = _source_fwhm_arcsec(Z_SOURCE)
    mu_point = np.asarray(magnification(smooth, x_img, y_img))
    mu_smooth = np.asarray(finite_source_magnification(smooth, x_img, y_img, fwhm))
    mu_obs = (np.asarray(finite_source_magnification(lens, x_img, y_img, fwhm))
              if subhalo is not None else mu_smooth)
    cab = curved_arc_quantities(smooth, x_img, y_img)
    cab = type(cab)(*(np.asarray(v) for v in cab))

    frame = PixelGrid(settings["n_pix"], settings["n_pix"], settings["pixel_scale"])
    psf = GaussianPSF(settings["psf_sigma"])
    noise = NoiseModel(settings["sigma_bkg"], settings["t_exp"])
    cutouts = make_cutouts(frame, x_img, y_img, size=settings["cutout_size"])
    ps_amp = settings["quasar_flux"] * mu_obs
    quasars = PointSources(x_img, y_img, ps_amp)
    key = jax.random.PRNGKey(seed)
    sim_kw = dict(key=key, supersampling=settings["supersampling"])

    unit = simulate_image(lens, host.light(), quasars, frame, psf, noise, **sim_kw)
    delta_ref = reference_precision(frame.pixel_scale, settings["psf_sigma"])
    arcs = _arc_cutouts(unit, cutouts, frame, x_img, y_img, cab)
    amp = amplitude_for_p_min(p_min, arcs, delta_ref, noise)
    host = dataclasses.replace(host, amp=host.amp * amp)
    sim = simulate_image(lens, host.light(), quasars, frame, psf, noise, **sim_kw)

    arcs = _arc_cutouts(sim, cutouts, frame, x_img, y_img, cab)
    p_tots = np.array([float(p_tot(a.x, a.y, a.s_arc, a.s_arc + a.s_fixed, a.cab, a.image_xy,
                                   delta_ref, noise)) for a in arcs])
    arc_model, model = np.asarray(sim.arc_model), np.asarray(sim.model)
    snr = float(snr_arc(arc_model, model, noise))  # over the whole frame, as in Appendix A

    truth = Truth(
        lens_params=lens_params, subhalo=subhalo, source=host,
        quasar_flux=float(settings["quasar_flux"]), beta=beta, x_images=x_img, y_images=y_img,
        point_magnification=mu_point, magnification=mu_smooth, observed_magnification=mu_obs,
        log_flux_ratios=np.asarray(log_flux_ratios(mu_smooth)),
        observed_log_flux_ratios=np.asarray(log_flux_ratios(mu_obs)),
        curved_arc=cab, point_source_amp=np.asarray(ps_amp),
        configuration=sample.configuration, p_tot=p_tots,
    )
    settings.update(source=source, z_lens=Z_LENS, z_source=Z_SOURCE, source_fwhm_arcsec=fwhm,
                    p_min_target=float(p_min), requested_configuration=configuration)
    return Mock(
        data=np.asarray(sim.data), model=model, arc_model=arc_model,
        point_source_model=np.asarray(sim.point_source_model),
        noise_map=np.asarray(sim.noise_map), frame=frame, psf=psf, noise=noise,
        supersampling=settings["supersampling"], cutouts=tuple(cutouts), truth=truth,
        case=case, seed=int(seed), p_min=float(np.min(p_tots)), snr_arc=snr, settings=settings,
    )
