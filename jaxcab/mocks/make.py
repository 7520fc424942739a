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

Options, off by default (existing mocks are unchanged): ``psf`` ("gaussian", "hst_like", a
2-D kernel or a PSF object) and ``lens_light`` (True or a list of Sérsic parameter dicts), see
:func:`make_mock`. Random lens-light parameters come from their own generator
(``default_rng([seed, LENS_LIGHT_STREAM])``), so adding lens light does not change any other
draw of the mock.

The image positions are those of the smooth lens (a subhalo moves them by < 0.1 mas, paper
§3.1.2); the quasar image fluxes are ``quasar_flux`` x the finite-source |mu| with the
subhalo (5 pc FWHM Gaussian at z_source). The host amplitude is tuned so that P_min
(Appendix A) hits ``p_min`` within 5%.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxcab._checks import is_int
from jaxcab.cosmology import arcsec_per_kpc
from jaxcab.imaging.cutouts import make_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.imaging.psf_kernels import hst_like_psf
from jaxcab.lensing import curved_arc_quantities, finite_source_magnification, magnification
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood.simulate import render_arc, simulate_image
from jaxcab.mocks.configuration import CONFIGURATIONS, sample_source_in_caustic
from jaxcab.mocks.information import (
    ArcCutout,
    amplitude_for_p_min,
    p_tot,
    reference_precision,
    snr_arc,
)
from jaxcab.mocks.lens_sampling import (
    EPL_SHEAR_PRIORS,
    MULTIPOLE_PRIORS_PHYSICAL,
    merge_priors,
    sample_lens_params,
)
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


_INT_SETTINGS = ("n_pix", "cutout_size", "supersampling")


def check_mock_options(case: str, overrides: dict, *, max_draws: int = 50) -> None:
    """Raise ``ValueError``/``TypeError`` unless ``overrides`` are valid options of
    :func:`make_mock` for ``case``: names of :data:`DEFAULTS` (positive finite numbers;
    ``n_pix``, ``cutout_size``, ``supersampling`` integers >= 1) or of the lens priors of
    that case, and ``max_draws`` an integer >= 1. Cheap (builds nothing): campaign specs call
    it when they are read, not inside the workers."""
    if not is_int(max_draws) or max_draws < 1:
        raise ValueError(f"make_mock: max_draws must be an integer >= 1, got {max_draws!r}")
    for key in set(overrides) & set(DEFAULTS):
        v = overrides[key]
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise TypeError(f"make_mock: {key} must be a number, got {v!r}")
        if key in _INT_SETTINGS and not (is_int(v) and v >= 1):
            raise ValueError(f"make_mock: {key} must be an integer >= 1, got {v!r}")
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"make_mock: {key} must be finite and > 0, got {v!r}")
    lens = {k: v for k, v in overrides.items() if k not in DEFAULTS}
    lens_case = "baseline" if case == "subhalo" else case
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    priors = dict(EPL_SHEAR_PRIORS)
    if lens_case in ("multipoles", "multipoles_physical"):
        priors.update(MULTIPOLE_PRIORS_PHYSICAL)
    try:
        merge_priors(priors, lens)
    except ValueError as err:
        raise ValueError(f"make_mock (case {case!r}): {err} (or one of {sorted(DEFAULTS)})") \
            from err


LENS_LIGHT_STREAM = 1108
"""Second seed word of the lens-light parameters' own random generator."""
HST_LIKE_SUPERSAMPLING = 3
HST_LIKE_RADIUS = 10
"""The ``psf="hst_like"`` stamp: 3x supersampled, 10 pixels (0.5" at 0.05"/pix) in radius."""
_LENS_LIGHT_KEYS = ("R_sersic", "n_sersic", "q", "phi")
_LENS_LIGHT_OPTIONAL = ("amp", "arc_ratio", "center_x", "center_y")


def _source_fwhm_arcsec(z_source: float) -> float:
    return SOURCE_FWHM_PC * 1e-3 * float(arcsec_per_kpc(z_source))


def _arc_cutouts(sim, cutouts, frame, x_img, y_img, cab, extra_fixed=None) -> list[ArcCutout]:
    fixed = np.asarray(sim.point_source_model)
    if extra_fixed is not None:
        fixed = fixed + np.asarray(extra_fixed)
    out = []
    for k, c in enumerate(cutouts):
        gx, gy = c.grid(frame).coordinates()
        cab_k = type(cab)(*(np.asarray(v)[k] for v in cab))
        out.append(ArcCutout(
            x=np.asarray(gx), y=np.asarray(gy),
            s_arc=np.asarray(c.extract(sim.arc_model)),
            s_fixed=np.asarray(c.extract(fixed)),
            cab=cab_k, image_xy=(float(x_img[k]), float(y_img[k])),
        ))
    return out


def _make_psf(psf, settings):
    """The mock's PSF and its label for ``settings["psf"]``."""
    if psf is None or (isinstance(psf, str) and psf == "gaussian"):
        return GaussianPSF(settings["psf_sigma"]), "gaussian"
    if isinstance(psf, str):
        if psf != "hst_like":
            raise ValueError(f"psf must be 'gaussian', 'hst_like', a 2-D kernel or a PSF, "
                             f"got {psf!r}")
        fwhm = float(GaussianPSF(settings["psf_sigma"]).fwhm)
        return hst_like_psf(fwhm, settings["pixel_scale"], HST_LIKE_SUPERSAMPLING,
                            HST_LIKE_RADIUS), "hst_like"
    if isinstance(psf, GaussianPSF):
        return psf, "gaussian"
    if isinstance(psf, PixelPSF):
        return psf, "pixel"
    kernel = np.asarray(psf, dtype=float)
    if kernel.ndim != 2:
        raise ValueError(f"a psf kernel must be a 2-D array, got shape {kernel.shape}")
    return PixelPSF(kernel), "pixel"


def _lens_light_specs(lens_light, lens_params, theta_e, seed) -> list[dict] | None:
    """Lens-light component dicts (``_LENS_LIGHT_KEYS`` + centre + ``amp`` or ``arc_ratio``)."""
    if lens_light is None or lens_light is False:
        return None
    m = lens_params.macro
    if lens_light is True:
        rng = np.random.default_rng([int(seed), LENS_LIGHT_STREAM])
        return [dict(R_sersic=float(rng.uniform(0.4, 0.7) * theta_e),
                     n_sersic=float(rng.uniform(3.0, 5.0)),
                     q=float(np.clip(m.q + rng.normal(0.0, 0.05), 0.5, 1.0)),
                     phi=float(m.phi + rng.normal(0.0, 0.1)),
                     center_x=float(m.center_x), center_y=float(m.center_y), arc_ratio=1.0)]
    if isinstance(lens_light, dict) or not hasattr(lens_light, "__len__") or not lens_light:
        raise ValueError("lens_light must be None, True or a non-empty list of dicts")
    specs = []
    for spec in lens_light:
        if not isinstance(spec, dict):
            raise ValueError(f"lens_light components must be dicts, got {type(spec).__name__}")
        missing = [k for k in _LENS_LIGHT_KEYS if k not in spec]
        unknown = [k for k in spec if k not in _LENS_LIGHT_KEYS + _LENS_LIGHT_OPTIONAL]
        if missing or unknown:
            raise ValueError(f"lens_light component {spec}: missing {missing}, unknown "
                             f"{unknown}; needs {_LENS_LIGHT_KEYS}, optional "
                             f"{_LENS_LIGHT_OPTIONAL}")
        if "amp" in spec and "arc_ratio" in spec:
            raise ValueError("a lens_light component takes 'amp' or 'arc_ratio', not both")
        out = {k: float(v) for k, v in spec.items()}
        out.setdefault("center_x", float(m.center_x))
        out.setdefault("center_y", float(m.center_y))
        if "amp" not in out:
            out.setdefault("arc_ratio", 1.0 / len(lens_light))
        specs.append(out)
    return specs


def _lens_light_profile(specs: list[dict], amps) -> Sersic:
    comps = [Sersic(a, sp["R_sersic"], sp["n_sersic"], sp["q"], sp["phi"], sp["center_x"],
                    sp["center_y"]) for sp, a in zip(specs, amps, strict=True)]
    light = comps[0]
    for c in comps[1:]:
        light = light + c
    return light


def _lens_light_amplitudes(specs, cutouts, frame, psf, s, margin, arc_model):
    """Absolute amplitudes: ``amp`` as given, or such that the component's mean flux per
    pixel over the cutouts is ``arc_ratio`` x that of the arc."""
    arc_mean = np.mean(np.concatenate([np.ravel(c.extract(arc_model)) for c in cutouts]))
    amps = []
    for sp in specs:
        if "amp" in sp:
            amps.append(sp["amp"])
            continue
        unit = render_arc(None, _lens_light_profile([sp], [1.0]), frame, psf, s, margin)
        mean = np.mean(np.concatenate([np.ravel(c.extract(unit)) for c in cutouts]))
        amps.append(float(sp["arc_ratio"] * arc_mean / mean))
    return amps


def make_mock(
    case: str = "baseline",
    configuration: str | None = None,
    p_min: float = 700.0,
    seed: int = 0,
    *,
    source: str = "real",
    psf=None,
    lens_light=None,
    snr_arc_range: tuple[float, float] | None = None,
    max_draws: int = 50,
    **overrides,
) -> Mock:
    """One mock quad of ``case`` ("baseline", "multipoles", "multipoles_physical" (Appendix C's
    a4 ~ N(0, 0.01)), "subhalo"), of ``configuration`` ("cross", "cusp", "fold" or None for any),
    with the host amplitude tuned to the lensing information ``p_min``.

    ``overrides``: any of :data:`DEFAULTS` (instrument, cutout size, theta_E, quasar flux,
    ``source_size_scale``) and any lens-prior parameter of Table tab:mock_params (e.g.
    ``gamma_ext=0.05``). Fully determined by ``seed`` and the arguments.

    ``psf``: None or ``"gaussian"`` (``GaussianPSF(psf_sigma)``, the paper's), ``"hst_like"``
    (:func:`~jaxcab.imaging.psf_kernels.hst_like_psf`: Moffat core of the FWHM of
    ``psf_sigma``, ring, diffraction spikes; 3x supersampled, 0.5" radius), a 2-D kernel
    (pixel-scale :class:`~jaxcab.imaging.pixel_psf.PixelPSF`), or a PSF object.

    ``lens_light``: None (none), True (one elliptical Sérsic at the lens centre, R_sersic in
    [0.4, 0.7] theta_E, n in [3, 5], q and phi near the lens's, ``arc_ratio = 1``), or a
    list of dicts with ``R_sersic``, ``n_sersic``, ``q``, ``phi`` and optionally
    ``center_x``, ``center_y`` (default the lens centre) and ``amp`` (absolute, flux /
    arcsec² at R_sersic) or ``arc_ratio`` (default 1 / n_components): its mean flux over the
    cutouts over that of the arc of the same mock *without* lens light (the host is then
    re-tuned to ``p_min`` with the lens light as noise, so the final arc is brighter). The
    lens light is unlensed, in ``model`` and ``data`` (not in ``arc_model``), counts as noise
    in P_min and SNR_arc, and its parameters (absolute ``amp``) are in
    ``settings["lens_light"]``.

    Rejection: a system whose images cannot be given disjoint cutouts (two images a few
    pixels apart, a source on a caustic) is drawn again (lens, source, subhalo, host: the
    random stream goes on), and so is one whose SNR_arc falls outside ``snr_arc_range=(lo,
    hi)`` where given (the paper's suite has 70 < SNR_arc < 200); after ``max_draws``
    draws, ``ValueError``. A mock accepted at the first draw does not depend on these
    options; ``settings["draws"]`` counts the draws.
    """
    if snr_arc_range is not None:
        lo, hi = (float(v) for v in snr_arc_range)
        if not (0 <= lo < hi):
            raise ValueError(f"snr_arc_range must be (lo, hi) with 0 <= lo < hi, got "
                             f"{snr_arc_range!r}")
        snr_arc_range = (lo, hi)
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    if configuration is not None and configuration not in CONFIGURATIONS:
        raise ValueError(f"configuration must be one of {CONFIGURATIONS} or None, "
                         f"got {configuration!r}")
    if source not in ("real", "sersic"):
        raise ValueError(f"source must be 'real' or 'sersic', got {source!r}")
    if not (np.isfinite(p_min) and p_min > 0):
        raise ValueError(f"p_min must be finite and > 0, got {p_min!r}")
    check_mock_options(case, overrides, max_draws=max_draws)
    settings = dict(DEFAULTS)
    lens_overrides = {k: v for k, v in overrides.items() if k not in DEFAULTS}
    settings.update({k: v for k, v in overrides.items() if k in DEFAULTS})
    lens_overrides["theta_E"] = settings["theta_E"]
    psf, psf_kind = _make_psf(psf, settings)
    rng = np.random.default_rng(seed)

    lens_case = "baseline" if case == "subhalo" else case
    frame = PixelGrid(settings["n_pix"], settings["n_pix"], settings["pixel_scale"])
    noise = NoiseModel(settings["sigma_bkg"], settings["t_exp"])
    fwhm = _source_fwhm_arcsec(Z_SOURCE)
    sim_kw = dict(key=jax.random.PRNGKey(seed), supersampling=settings["supersampling"])
    delta_ref = reference_precision(frame.pixel_scale, settings["psf_sigma"])
    rejected: list[str] = []
    for _ in range(max_draws):
        lens_params = sample_lens_params(rng, lens_case, **lens_overrides)
        ll_specs = _lens_light_specs(lens_light, lens_params, settings["theta_E"], seed)
        smooth = lens_params.lens()
        sample = sample_source_in_caustic(smooth, rng, configuration)
        x_img, y_img = np.asarray(sample.images.x), np.asarray(sample.images.y)
        beta = np.array([sample.beta_x, sample.beta_y])
        try:
            cutouts = make_cutouts(frame, x_img, y_img, size=settings["cutout_size"])
        except ValueError as err:  # images too close to separate (a source on the caustic)
            rejected.append(f"cutouts: {err}")
            continue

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

        mu_point = np.asarray(magnification(smooth, x_img, y_img))
        mu_smooth = np.asarray(finite_source_magnification(smooth, x_img, y_img, fwhm))
        mu_obs = (np.asarray(finite_source_magnification(lens, x_img, y_img, fwhm))
                  if subhalo is not None else mu_smooth)
        cab = curved_arc_quantities(smooth, x_img, y_img)
        cab = type(cab)(*(np.asarray(v) for v in cab))

        ps_amp = settings["quasar_flux"] * mu_obs
        quasars = PointSources(x_img, y_img, ps_amp)

        unit = simulate_image(lens, host.light(), quasars, frame, psf, noise, **sim_kw)
        arcs = _arc_cutouts(unit, cutouts, frame, x_img, y_img, cab)
        amp = amplitude_for_p_min(p_min, arcs, delta_ref, noise)
        ll_light = None
        if ll_specs is not None:
            # lens-light amplitudes relative to the arc at this amplitude, then P_min re-tuned
            # with the lens light as noise
            ll_amps = _lens_light_amplitudes(ll_specs, cutouts, frame, psf, unit.supersampling,
                                             unit.margin, amp * np.asarray(unit.arc_model))
            ll_light = _lens_light_profile(ll_specs, ll_amps)
            ll_img = render_arc(None, ll_light, frame, psf, unit.supersampling, unit.margin)
            arcs = _arc_cutouts(unit, cutouts, frame, x_img, y_img, cab, extra_fixed=ll_img)
            amp = amplitude_for_p_min(p_min, arcs, delta_ref, noise, initial=amp)
            ll_specs = [{k: v for k, v in sp.items() if k != "arc_ratio"} | {"amp": float(a)}
                        for sp, a in zip(ll_specs, ll_amps, strict=True)]
        host = dataclasses.replace(host, amp=host.amp * amp)
        sim = simulate_image(lens, host.light(), quasars, frame, psf, noise, lens_light=ll_light,
                             **sim_kw)

        arcs = _arc_cutouts(sim, cutouts, frame, x_img, y_img, cab,
                            extra_fixed=None if ll_light is None else sim.lens_light_model)
        p_tots = np.array([float(p_tot(a.x, a.y, a.s_arc, a.s_arc + a.s_fixed, a.cab, a.image_xy,
                                       delta_ref, noise)) for a in arcs])
        arc_model, model = np.asarray(sim.arc_model), np.asarray(sim.model)
        snr = float(snr_arc(arc_model, model, noise))  # over the whole frame, as in Appendix A
        if snr_arc_range is None or snr_arc_range[0] <= snr <= snr_arc_range[1]:
            break
        rejected.append(f"SNR_arc {snr:.1f} outside {snr_arc_range}")
    else:
        raise ValueError(f"make_mock: no acceptable system in {max_draws} source draws "
                         f"(seed {seed}); last rejection: {rejected[-1]}")

    truth = Truth(
        lens_params=lens_params, subhalo=subhalo, source=host,
        quasar_flux=float(settings["quasar_flux"]), beta=beta, x_images=x_img, y_images=y_img,
        point_magnification=mu_point, magnification=mu_smooth, observed_magnification=mu_obs,
        log_flux_ratios=np.asarray(log_flux_ratios(mu_smooth)),
        observed_log_flux_ratios=np.asarray(log_flux_ratios(mu_obs)),
        curved_arc=cab, point_source_amp=np.asarray(ps_amp),
        configuration=sample.configuration, p_tot=p_tots,
    )
    if psf_kind != "gaussian":
        settings["psf"] = psf_kind
    if ll_specs is not None:
        settings["lens_light"] = ll_specs
    settings.update(source=source, z_lens=Z_LENS, z_source=Z_SOURCE, source_fwhm_arcsec=fwhm,
                    p_min_target=float(p_min), requested_configuration=configuration,
                    snr_arc_range=None if snr_arc_range is None else list(snr_arc_range),
                    draws=len(rejected) + 1)
    return Mock(
        data=np.asarray(sim.data), model=model, arc_model=arc_model,
        point_source_model=np.asarray(sim.point_source_model),
        noise_map=np.asarray(sim.noise_map), frame=frame, psf=psf, noise=noise,
        supersampling=settings["supersampling"], cutouts=tuple(cutouts), truth=truth,
        case=case, seed=int(seed), p_min=float(np.min(p_tots)), snr_arc=snr, settings=settings,
    )
