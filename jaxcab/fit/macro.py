"""The macromodel fit: :func:`fit_macromodel` -> :class:`~jaxcab.fit.results.FitResult`
(paper §3.2): EPL + external shear (+ multipoles), |mu| of the fitted lens at the fitted image
positions. Uncertainties: ``sample=True`` (NUTS, :mod:`jaxcab.fit.sample`): ``covariance``
= the 6 x 6 covariance of the flux-ratio draws, ``sigma`` = the half-width of their central
50% credible interval (the paper's choice, §4), ``sigma_std`` their std; ``sample="laplace"``:
the same from the Fisher (Laplace) covariance at the best fit
(:func:`~jaxcab.fit.uncertainty.macro_laplace`); ``sample=False`` (default): None.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcab._checks import check_bool, check_core
from jaxcab.fit._init import _truth_source, lens_light_components
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.certify import certify as certify_fit
from jaxcab.fit.global_search import check_image_positions, search_starts
from jaxcab.fit.optimise import (
    DEFAULT_PRIOR_WIDTH,
    SOLVER_FIELDS,
    Optimisation,
    max_steps_option,
    minimise,
    resolve_solver,
)
from jaxcab.fit.results import FitResult
from jaxcab.fit.sample import NUTSOptions, sample_posterior
from jaxcab.fit.setups import (
    CABModel,
    MacroModel,
    core_option,
    lens_light_params,
    macro_params,
    sample_core,
)
from jaxcab.fit.transforms import amplitude_angle, q_phi_from_ellipticity
from jaxcab.fit.uncertainty import macro_laplace
from jaxcab.likelihood.positions import DEFAULT_SIGMA_ASTRO, ImagePositions
from jaxcab.stats import log_flux_ratios
from jaxcab.vocabulary import MACRO_INITS, MACRO_METHODS, macro_init_name, method_name

#: the set-ups of ``fit_macromodel(model=...)`` (:data:`jaxcab.vocabulary.MACRO_METHODS`)
MODELS = MACRO_METHODS
#: the factors over which the polish spreads the best start's source scales
POLISH_SCALE_RANGE = (0.25, 4.0)
#: the names of ``fit_macromodel(init=...)``'s starts that are not a parameter dict
INITS = MACRO_INITS
#: the default screen of the starts (:class:`~jaxcab.fit.optimise.BFGSOptions`
#: ``screen_steps``, ``keep``; why these: ``examples/results/README.md`` §16)
SCREEN = {"screen_steps": 40, "keep": 3}


def _np(params) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in params.items()}


def _derived_macro(model: MacroModel, params) -> dict[str, float]:
    q, phi = q_phi_from_ellipticity(params["e_lens"])
    g, phi_ext = amplitude_angle(params["gamma_ext"], 2)
    out = {"q": float(q), "phi": float(phi), "gamma_ext": float(g), "phi_ext": float(phi_ext)}
    if model.multipoles:
        for m in (1, 3, 4):
            a, ph = amplitude_angle(params[f"multipole_{m}"], m)
            out[f"a{m}"], out[f"phi{m}"] = float(a), float(ph)
    if model.satellite:
        c = params["satellite_center"]
        out.update(satellite_theta_E=float(params["satellite_theta_E"]),
                   satellite_x=float(c[0]), satellite_y=float(c[1]))
    return out


def satellite_params(satellite) -> tuple[dict, bool, float | None]:
    """``(entries, with_light, core)``: the satellite's start entries from a dict ``theta_E``,
    ``center_x``, ``center_y`` (arcsec), for its light ``R_sersic`` (arcsec) and
    ``n_sersic``, and optionally ``core`` (arcsec, >= 0; None when absent).
    ``ValueError`` / ``TypeError`` for a malformed one."""
    if not isinstance(satellite, dict):
        raise TypeError(f"satellite must be a dict (theta_E, center_x, center_y[, R_sersic, "
                        f"n_sersic][, core]) or None, got {type(satellite).__name__}")
    need, light = ("theta_E", "center_x", "center_y"), ("R_sersic", "n_sersic")
    missing = [k for k in need if k not in satellite]
    unknown = sorted(set(satellite) - set(need) - set(light) - {"core"})
    if missing or unknown:
        raise ValueError(f"satellite needs {need} (and for its light {light}; optional "
                         f"'core'); missing {missing}, unknown {unknown}")
    with_light = any(k in satellite for k in light)
    if with_light and not all(k in satellite for k in light):
        raise ValueError(f"satellite light needs both {light}, got {sorted(satellite)}")
    core = satellite.get("core")
    if core is not None:
        check_core("satellite", core)
        core = float(core)
    v = {k: float(satellite[k]) for k in (*need, *light) if k in satellite}
    out = {"satellite_theta_E": jnp.asarray(v["theta_E"], jnp.float64),
           "satellite_center": jnp.array([v["center_x"], v["center_y"]], jnp.float64)}
    if with_light:
        out.update(satellite_light_R_sersic=jnp.asarray(v["R_sersic"], jnp.float64),
                   satellite_light_n_sersic=jnp.asarray(v["n_sersic"], jnp.float64))
    return out, with_light, core


def fit_macromodel(
    mock_or_data,
    model: str = "epl_shear",
    seed: int = 0,
    *,
    init: str | dict = "generic",
    n_starts: int = 8,
    max_steps: int | None = None,
    jitter: float = 1.0,
    sigma_astro: float = DEFAULT_SIGMA_ASTRO,
    image_positions=None,
    n_candidates: int = 64,
    polish: bool = True,
    sample: bool | str = False,
    sample_options: NUTSOptions | dict | None = None,
    lens_light="auto",
    n_max: int = 5,
    satellite: dict | None = None,
    priors=(),
    sky: bool = False,
    certify: bool = False,
    sersic_core: float | str = 0.0,
    **minimise_options: Any,
) -> FitResult:
    """Best-fit macromodel (EPL + shear [+ multipoles]) of the four cutouts.

    ``model``: ``"epl_shear"`` or ``"epl_shear_multipoles"`` (:mod:`jaxcab.vocabulary`).
    ``init``: ``"generic"`` (the global search of
    :mod:`jaxcab.fit.global_search`: ``n_candidates`` SIE + shear lenses fitted to the
    measured image positions, the distinct ones ranked by the full loss, the best
    ``n_starts`` of them with the source scales spread),
    ``"truth"`` (the mock's true lens and source: for tests), or a parameter dict (``n_starts``
    starts around it: source scales spread and ``jitter``, see :mod:`jaxcab.fit.optimise`).
    The starts run vmapped in one compiled call; every start is reported. With ``polish``
    (default) the best start is restarted (``n_starts`` starts, the preconditioner
    recomputed at it, ``jitter`` / 2, the source scales spread again over
    ``POLISH_SCALE_RANGE`` around the best ones: the shapelet ``beta`` has nearby optima a
    few units of loss apart; the same compiled call) and the better of the two stages is
    kept. ``image_positions``: the measured ``(x, y)`` of the four
    images (arcsec; default the mock's): they seed the point sources and the search.
    ``sigma_astro``: rms of the image-position term (arcsec). ``sample``: NUTS from the
    best fit (:func:`~jaxcab.fit.sample.sample_posterior`, options ``sample_options``: a
    :class:`~jaxcab.fit.sample.NUTSOptions` or a dict of its fields) fills
    ``covariance``, ``sigma``, ``sigma_std``, ``posterior``; ``sample="laplace"``: the same
    three from the Fisher covariance at the best fit (no draws; where it cannot be inverted
    they stay None and ``search["laplace_error"]`` says why). ``lens_light``: the deflector's
    light, elliptical Sérsics solved linearly with the other amplitudes (see
    :func:`lens_light_components`; default ``"auto"``: modelled on a mock made with it, its
    true shapes as the initial guess for every ``init``). ``n_max``: the shapelet order of
    the source (the paper's 5). ``satellite``: a satellite SIS (a dict ``theta_E``,
    ``center_x``, ``center_y``: its start; with ``R_sersic``, ``n_sersic`` also its light, a
    circular Sérsic tied to its centre; ``core``: the core of both, arcsec, default
    :data:`~jaxcab.fit.setups.CORE_SAMPLES` sample spacings). ``priors``:
    :class:`~jaxcab.fit.priors.GaussianPrior` s (or their field tuples / dicts) on physical
    quantities (e.g. a published model's
    ``GaussianPrior("gamma", 2.1, 0.1)``). ``sky``: a flat background level, one more linear
    amplitude (:class:`~jaxcab.light.uniform.Uniform`; real images). ``certify``: the
    best fit's :class:`~jaxcab.fit.certify.Certificate` (whitened gradient and Hessian) in
    ``hess_min``, ``hess_max``, ``certified``. ``sersic_core``: a soft core (arcsec, or
    ``"auto"``: :data:`~jaxcab.fit.setups.CORE_SAMPLES` sample spacings) of the source's and
    the lens light's Sérsics (default 0: lenstronomy's profile; a fit whose Sérsic centre
    locks onto a sample point, a traced ray for the source, needs one). Other keywords go to
    :func:`~jaxcab.fit.optimise.minimise`; without a ``solver`` object both stages screen
    their starts by :data:`SCREEN` (every start 40 BFGS steps, then the best 3 to the end;
    ``screen_steps=None``: every start to the end).
    ``TypeError`` for arguments of the wrong type (``init=None``, the old spelling of
    ``"generic"``, is read with a deprecation warning).
    """
    model = method_name(model, MODELS, what="model", stacklevel=2)
    if init is None:
        init = macro_init_name(init, what="init", stacklevel=2)
    if not isinstance(sample, bool | str):
        raise TypeError(f"sample must be False, True (NUTS) or 'laplace', got "
                        f"{type(sample).__name__}")
    nuts_options = NUTSOptions.of(sample_options, what="sample_options")
    sky, certify = check_bool(sky, "sky"), check_bool(certify, "certify")
    inp = fit_inputs(mock_or_data)
    mock, problem, data = inp.source, inp.problem, inp.data
    sat0, sat_light, sat_core = (satellite_params(satellite) if satellite is not None
                                 else ({}, False, 0.0))
    if sat_core is None:
        sat_core = sample_core(problem)
    setup = MacroModel(multipoles=model == "epl_shear_multipoles", n_max=n_max,
                       satellite=satellite is not None, satellite_light=sat_light,
                       satellite_core=sat_core, sersic_core=core_option(sersic_core, problem),
                       priors=priors, sky=sky)
    x_obs, y_obs = check_image_positions(
        *((inp.x_images, inp.y_images) if image_positions is None else image_positions))
    comps = lens_light_components(mock, lens_light, (x_obs, y_obs))
    ll0 = {} if comps is None else lens_light_params(comps)  # the lens-light guess
    extra = {**ll0, **sat0}  # every guess not of the lens or the source
    if comps is not None:
        setup = dataclasses.replace(setup, n_lens_light=len(comps))
    positions = ImagePositions(sigma_astro)
    key = jax.random.PRNGKey(seed)
    info, u_starts = None, None
    if sample not in (False, True, "laplace"):
        raise ValueError(f"sample must be False, True (NUTS) or 'laplace', got {sample!r}")
    if isinstance(init, str) and init == "generic":
        params0, u_starts, info = search_starts(
            setup, problem, data, positions, x_obs, y_obs, n_starts=n_starts,
            n_candidates=n_candidates, seed=seed,
            prior_width=minimise_options.get("prior_width", DEFAULT_PRIOR_WIDTH),
            extra=extra, solver=resolve_solver(
                minimise_options.get("solver"),
                **{k: v for k, v in minimise_options.items() if k in SOLVER_FIELDS}))
    elif isinstance(init, str):
        if init != "truth":
            raise ValueError(f"init must be 'generic', 'truth' or a parameter dict, got "
                             f"{init!r}")
        t = mock.truth
        # the truth's lens and source with the measured image positions
        params0 = macro_params(t.lens_params, _truth_source(mock), x_obs, y_obs,
                               multipoles=setup.multipoles)
        params0.update(extra)
    elif isinstance(init, dict):
        params0 = dict(init)
        if not any(k.startswith("lens_light_") for k in params0):
            params0.update(ll0)
        for k, v in sat0.items():
            params0.setdefault(k, v)
        setup.space.validate(params0)  # names, shapes, domains, finite: ValueError
    else:
        raise TypeError(f"init must be 'generic', 'truth' or a parameter dict, got "
                        f"{type(init).__name__}")
    u_ref = setup.space.to_unconstrained(params0)
    if minimise_options.get("solver") is None:
        minimise_options = {**SCREEN, **minimise_options}
    opt = minimise(setup, problem, data, params0, positions=positions, n_starts=n_starts,
                   key=key, jitter=jitter, u_starts=u_starts, u_ref=u_ref,
                   **max_steps_option(max_steps, minimise_options, 500), **minimise_options)
    search = {"info": info, "best_stage": "starts", "screened": opt.screened[0]}
    final, stages = opt, [opt]
    if polish:
        best = setup.space.to_constrained(jnp.asarray(opt.u_best[0]))
        opt2 = minimise(setup, problem, data, best, positions=positions, n_starts=n_starts,
                        key=jax.random.fold_in(key, 2), jitter=0.5 * jitter,
                        scale_range=POLISH_SCALE_RANGE, u_ref=u_ref,
                        **max_steps_option(max_steps, minimise_options, 500),
                        **minimise_options)
        stages.append(opt2)
        search.update(polish_losses=opt2.loss[0], polish_converged=opt2.converged[0],
                      polish_steps=opt2.num_steps[0], polish_screened=opt2.screened[0])
        if _better(opt2, opt):
            search["best_stage"] = "polish"
            final = opt2
    result = dataclasses.replace(_macro_result(setup, opt, final), search=search,
                                 compile_s=sum(o.compile_s for o in stages),
                                 run_s=sum(o.run_s for o in stages))
    if certify:
        cert = certify_fit(final.objective, data, final.u_best[0], final.whiten[0],
                           gtol=final.gtol)
        result = dataclasses.replace(result, hess_min=cert.hess_min, hess_max=cert.hess_max,
                                     certified=cert.certified)
    if not sample:
        return result
    if sample == "laplace":
        try:
            cov, sigma, std = macro_laplace(mock_or_data, result)
        except (ValueError, np.linalg.LinAlgError) as err:  # say why, keep the fit
            return dataclasses.replace(result, search={
                **search, "laplace_error": f"{type(err).__name__}: {err}"})
        return dataclasses.replace(result, covariance=cov, sigma=sigma, sigma_std=std)
    post = sample_posterior(setup, problem, data, result.params, positions=positions,
                            **_sample_kwargs(setup, params0, seed, nuts_options))
    return dataclasses.replace(result, covariance=post.covariance, sigma=post.half_width_50,
                               sigma_std=post.std, posterior=post)


#: losses closer than this (-log L units) are a tie, which a converged fit wins
LOSS_TIE = 1e-6


def _better(a: Optimisation, b: Optimisation) -> bool:
    """Whether ``a``'s best start has a lower (finite) loss than ``b``'s by more than
    :data:`LOSS_TIE`, or ties with it converged where ``b``'s is not (a polish that crawls on
    at the optimum until its step budget runs out does not replace a converged fit)."""
    la, lb = float(a.loss_best[0]), float(b.loss_best[0])
    if not np.isfinite(la):
        return False
    if not np.isfinite(lb) or la < lb - LOSS_TIE:
        return True
    return bool(la <= lb + LOSS_TIE and a.converged_best[0] and not b.converged_best[0])


def _sample_kwargs(setup, params0, seed, sample_options) -> dict[str, Any]:
    """The keywords of :func:`~jaxcab.fit.sample.sample_posterior`: a key from ``seed``, the
    regulariser's centre ``u_ref`` and ``options``, the :class:`NUTSOptions` of
    ``sample_options`` (one, a dict of its fields or None: the sampler's own defaults,
    prior_width 1, profiled amplitudes; the preconditioner from the Hessian at the best fit).

    ``u_ref``: for CAB the optimiser's (the init, which fixes the flat mass-sheet-like
    direction the same way as the fit); for the macromodel the best fit itself -- its guess
    may be far from the optimum (the global search starts from the image positions alone),
    and a width-1 Gaussian around it would pull the posterior off the likelihood's mode.
    (Why these defaults: ``examples/results/README.md`` §12.)"""
    kw: dict[str, Any] = dict(key=jax.random.fold_in(jax.random.PRNGKey(seed), 1))
    if isinstance(setup, CABModel):
        kw["u_ref"] = setup.space.to_unconstrained(params0)
    kw["options"] = NUTSOptions.of(sample_options, what="sample_options")
    return kw


def _macro_result(setup: MacroModel, opt: Optimisation,
                  final: Optimisation | None = None) -> FitResult:
    """The result of the multi-start stage ``opt`` (``start_*``, ``loss_start``) with the
    best fit of ``final`` (default ``opt``; e.g. the polish); times summed."""
    stages = [opt] if final is None or final is opt else [opt, final]
    final = stages[-1]
    params = setup.space.to_constrained(jnp.asarray(final.u_best[0]))
    mu = np.asarray(setup.magnifications(params))
    return FitResult(
        model=setup, params=_np(params), derived=_derived_macro(setup, params),
        magnifications=mu, log_flux_ratios=np.asarray(log_flux_ratios(mu)),
        loss=float(final.loss_best[0]), converged=bool(final.converged_best[0]),
        start_losses=opt.loss[0], start_converged=opt.converged[0],
        start_steps=opt.num_steps[0], loss_start=opt.loss_start,
        compile_s=sum(o.compile_s for o in stages), run_s=sum(o.run_s for o in stages),
        grad_norm=float(final.grad_norm_best[0]),
    )
