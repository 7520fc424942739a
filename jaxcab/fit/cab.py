"""The CAB fit: :func:`fit_cab` -> :class:`~jaxcab.fit.results.CABResult` (paper §3.2.3):
``|lambda_rad lambda_tan|`` of each cutout's model at theta0 (paper Eq. mag_CAB), per noise
realisation, all realisations in one compiled call; the estimator is the 6-D geometric median
over the *converged* realisations (paper Eq. log_FR_estimator); the failed ones stay in
``per_realization`` and ``converged``. On an :class:`~jaxcab.observation.Observation` the
realisations resample the residuals of the ``init`` fit (:mod:`jaxcab.fit.resample`).

Uncertainties: ``sample=True``: NUTS on one realisation gives Sigma_MCMC, ``sigma_stat`` =
Sigma_stat (Sigma_MCMC / N_s or the empirical fallback,
:func:`jaxcab.stats.statistical_covariance`), ``sigma_sys`` = Sigma_sys from ``(sigma_s, c)``,
``covariance`` = their sum, ``sigma`` = sqrt of its diagonal; ``sample="laplace"``: the same
budget with the Laplace (Fisher) covariance of the flux ratios at that realisation's best fit
in place of Sigma_MCMC; ``sample=False`` (default): None (nothing is faked).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcab.fit._init import _start_lens, cab_init
from jaxcab.fit._inputs import check_source, fit_inputs, realisation
from jaxcab.fit.certify import certify as certify_fit
from jaxcab.fit.far_side import far_side_mask
from jaxcab.fit.macro import _np, _sample_kwargs
from jaxcab.fit.optimise import max_steps_option, minimise
from jaxcab.fit.resample import residual_realizations
from jaxcab.fit.results import CABResult, FitResult, NotConvergedError
from jaxcab.fit.sample import sample_posterior
from jaxcab.fit.setups import core_option
from jaxcab.fit.uncertainty import DEFAULT_SIGMA_S, cab_laplace, cab_uncertainty
from jaxcab.observation import Observation
from jaxcab.stats import geometric_median
from jaxcab.vocabulary import CAB_DEFLECTORS, CAB_RESAMPLE


def fit_cab(
    mock_or_data,
    n_realizations: int = 30,
    init="truth",
    seed: int = 0,
    *,
    n_starts: int = 1,
    max_steps: int | None = None,
    images=None,
    sample: bool | str = False,
    sample_options: dict | None = None,
    sigma_s: float = DEFAULT_SIGMA_S,
    c: float | None = None,
    lens_light="auto",
    exclude=None,
    n_max: int | None = None,
    cab: str | None = None,
    sersic_core: float | str | None = None,
    certify: bool = False,
    resample: str = "cab",
    **minimise_options: Any,
) -> CABResult:
    """CAB fits of ``n_realizations`` noise realisations of the mock's noiseless model
    (paper §3.2.3), all realisations (and starts) in one vmapped, compiled BFGS call.

    ``init``: see :func:`cab_init`. ``images``: the realisations to fit ``(N_s, ny, nx)``
    instead of new ones (e.g. the noiseless model, for tests); by default
    ``mock.noise_realizations(n_realizations, key)`` with a key from ``seed``. ``sample``:
    NUTS (``sample_options``: :func:`~jaxcab.fit.sample.sample_posterior`) on the first
    converged realisation for Sigma_MCMC, then the budget of
    :func:`~jaxcab.fit.uncertainty.cab_uncertainty` with ``sigma_s`` and ``c``;
    ``sample="laplace"``: the Fisher covariance of the flux ratios at that realisation's best
    fit instead of Sigma_MCMC (:func:`~jaxcab.fit.fisher.fisher_forecast`; seconds, not
    minutes; where the Fisher matrix cannot be inverted, the empirical fallback). ``sigma_s``
    and ``c`` default to jaxcab's own calibration of the default set-up
    (:data:`~jaxcab.stats.DEFAULT_SIGMA_S`, c = sqrt(DEFAULT_PCC) sigma_s; the paper's 0.030
    is :data:`~jaxcab.stats.PAPER_SIGMA_S`); calibrate your own set-up with
    :func:`~jaxcab.campaign.calibrate.calibrate_systematics` and pass its ``sigma_s``, ``c``.
    ``lens_light``: see :func:`cab_init` (one global lens light, evaluated in
    every cutout). ``exclude``: pixels left out of the likelihood, None (all cutout pixels,
    the paper's), a boolean frame mask, or ``"far_side"``: in each cutout the pixels beyond a
    critical curve of the lens the CAB starts from (the truth's smooth lens, or the
    macromodel of a :class:`FitResult`; :mod:`jaxcab.fit.far_side`). ``excluded_pixels`` of
    the result counts them. ``n_max``: the source's shapelet order, None for the start's (the
    macromodel fit's, else the paper's 5; a higher order is one of the variants of
    :func:`~jaxcab.fit.checks.robustness.cab_robustness_check`). ``cab``: the CAB deflector,
    ``"sie"`` (SIE + MST, paper Eq. CAB_SIE+MST), ``"sis"`` (SIS + MST: dtan_lambda_tan =
    0) or ``"tan3"`` (SIE + MST with free 2nd and 3rd tangential derivatives of lambda_tan,
    :class:`~jaxcab.mass.curved_arc_tan3.CurvedArcTan3`); None (default): the init's (a
    ``(CABModel, params)`` start keeps its own, any other start is ``"sie"``).
    ``sersic_core``: the soft core of the source's (and lens light's) Sérsic, arcsec, or
    ``"auto"`` (:func:`~jaxcab.fit.setups.sample_core`: a quarter of a sample, which keeps the
    source centre from locking onto a traced ray; on images of SNR_arc ~ 1e4 it is itself a
    model error, ``examples/results/README.md`` §15); None (default): the init's (a
    :class:`FitResult`'s or a ``(CABModel, params)`` pair's own; the truth: no core). ``certify``:
    certify each realisation's best fit (:func:`~jaxcab.fit.certify.certify`: gradient and
    Hessian, n Hessian-vector products each);
    ``converged`` then also needs a positive-definite Hessian. ``resample`` (an Observation
    without ``images``): whose residuals the realisations resample, ``"cab"`` (default: a CAB
    fit of the observed image from ``init`` first, then ``n_realizations`` fits of its model
    plus resampled residuals, each started from it) or ``"macro"`` (the ``init`` macromodel's
    model plus its residuals: the realisations then carry the macromodel's arcs, so the CAB's
    ratios follow the macromodel's, biased where it is). Other keywords go to
    :func:`~jaxcab.fit.optimise.minimise` (``solver=``, or the fields of
    :class:`~jaxcab.fit.optimise.BFGSOptions`, ``whiten``, ``prior_width``; e.g.
    ``warm_start=True``: the other realisations start from the first's fit). ``TypeError``
    unless ``mock_or_data`` is a Mock or an Observation; ``ValueError`` for blank or
    constant images; :class:`~jaxcab.fit.results.NotConvergedError` when sampling is asked
    for and no realisation converged.
    """
    if sample not in (False, True, "laplace"):
        raise ValueError(f"sample must be False, True (NUTS) or 'laplace', got {sample!r}")
    check_source(mock_or_data)
    if cab is not None and cab not in CAB_DEFLECTORS:
        raise ValueError(f"cab must be one of {CAB_DEFLECTORS}, got {cab!r}")
    if resample not in CAB_RESAMPLE:
        raise ValueError(f"resample must be one of {CAB_RESAMPLE}, got {resample!r}")
    if images is None:
        if n_realizations < 1:
            raise ValueError(f"n_realizations must be >= 1, got {n_realizations}")
        if isinstance(mock_or_data, Observation):
            # real data (paper §3.2.3 footnote): resample the residuals of an acceptable fit
            if not isinstance(init, FitResult):
                raise ValueError(
                    "fit_cab on an Observation draws its noise realisations from the "
                    "residuals of an acceptable fit: pass init=<FitResult of fit_macromodel> "
                    "or the data sets as images="
                )
            fitted, mask = (init.model, init.params), None
            if resample == "cab":
                if isinstance(exclude, str):  # placed with the macromodel, the start of both
                    exclude = _excluded(mock_or_data, init, exclude)
                mask = exclude
                fitted = init = _fit_of_the_image(
                    mock_or_data, init, seed, dict(
                        n_starts=n_starts, max_steps=max_steps, lens_light=lens_light,
                        exclude=exclude, n_max=n_max, cab=cab, sersic_core=sersic_core,
                        certify=certify, **minimise_options))
            observed = fit_inputs(mock_or_data, exclude=mask)
            images = residual_realizations(jax.random.PRNGKey(seed), observed.problem,
                                           observed.data, *fitted, n_realizations).images
        else:
            images = mock_or_data.noise_realizations(n_realizations, jax.random.PRNGKey(seed))
    images = np.asarray(images, dtype=float)
    if images.ndim == 2:
        images = images[None]
    mask = None if exclude is None else _excluded(mock_or_data, init, exclude)
    inp = fit_inputs(mock_or_data, images=images, exclude=mask)
    mock, problem, data, n_excluded = inp.source, inp.problem, inp.data, inp.n_excluded
    setup, params0 = cab_init(mock, init, lens_light)
    if n_max is not None:
        setup = dataclasses.replace(setup, n_max=n_max)
    if cab is not None and cab != setup.deflector:
        setup, params0 = setup.with_deflector(cab, params0)
    if sersic_core is not None:
        setup = dataclasses.replace(setup, sersic_core=core_option(sersic_core, problem))
    opt = minimise(setup, problem, data, params0, n_starts=n_starts,
                   key=jax.random.PRNGKey(seed),
                   **max_steps_option(max_steps, minimise_options, 300), **minimise_options)
    params = jax.vmap(setup.space.to_constrained)(jnp.asarray(opt.u_best))
    per = np.asarray(jax.vmap(setup.log_flux_ratios)(params))
    ok = opt.converged_best & np.all(np.isfinite(per), axis=1)
    hess = None
    if certify:
        hess = _certificates(data, opt)
        ok = ok & hess[2]
    est = geometric_median(per[ok]) if np.any(ok) else np.full(6, np.nan)
    result = CABResult(
        model=setup, init=_np(params0), params=_np(params), per_realization=per,
        log_flux_ratios=np.asarray(est), converged=ok, losses=opt.loss, steps=opt.num_steps,
        best=opt.best, loss_start=opt.loss_start, compile_s=opt.compile_s, run_s=opt.run_s,
        whiten=opt.whiten, excluded_pixels=n_excluded, grad_norm=opt.grad_norm_best,
        **({} if hess is None
           else dict(zip(("hess_min", "hess_max", "certified"), hess, strict=True))),
    )
    if not sample:
        return result
    if not np.any(ok):
        raise NotConvergedError("no realisation converged: nothing to sample from (see "
                                "converged)")
    k = int(np.flatnonzero(ok)[0])
    data_k = realisation(data, k)
    params_k = {name: v[k] for name, v in result.params.items()}
    post = None
    if sample == "laplace":
        budget = cab_laplace(problem, data_k, setup, params_k, per[ok], sigma_s, c)
    else:
        post = sample_posterior(setup, problem, data_k, params_k,
                                **_sample_kwargs(setup, params0, seed, sample_options))
        budget = cab_uncertainty(per[ok], post.covariance, sigma_s=sigma_s, c=c)
    return dataclasses.replace(
        result, covariance=budget.covariance, sigma=budget.sigma, sigma_stat=budget.sigma_stat,
        sigma_sys=budget.sigma_sys, stat_kind=budget.stat_kind, sigma_s=budget.sigma_s,
        c=budget.c, posterior=post, sampled_realization=k)


def _fit_of_the_image(obs: Observation, init: FitResult, seed: int, kw: dict):
    """``(CABModel, params)``: the CAB fit of the observed image from ``init``
    (``NotConvergedError`` if it did not converge: its residuals would not be noise)."""
    first = fit_cab(obs, init=init, seed=seed, images=np.asarray(obs.data), **kw)
    if not bool(first.converged[0]):
        raise NotConvergedError("the CAB fit of the observed image did not converge: its "
                                "residuals cannot stand for the noise (resample='macro' "
                                "resamples the macromodel's)")
    return first.model, {k: v[0] for k, v in first.params.items()}


def _certificates(data, opt):
    """``(hess_min, hess_max, certified)`` (N_s,) of each realisation's best fit."""
    certs = [certify_fit(opt.objective, realisation(data, k), u, opt.whiten[0], gtol=opt.gtol)
             for k, u in enumerate(opt.u_best)]
    return (np.array([c.hess_min for c in certs]), np.array([c.hess_max for c in certs]),
            np.array([c.certified for c in certs]))


def _excluded(mock, init, exclude) -> np.ndarray:
    """The frame mask of ``fit_cab(exclude=...)``."""
    if isinstance(exclude, str):
        check_source(mock)
        if exclude != "far_side":
            raise ValueError(f"exclude must be None, 'far_side' or a boolean frame mask, got "
                             f"{exclude!r}")
        start = _start_lens(mock, init)
        if start is None:
            raise ValueError("exclude='far_side' places the critical curves with the lens the "
                             "CAB starts from: init='truth' or a FitResult (or pass the mask)")
        return far_side_mask(mock.frame, mock.cutouts, *start)
    return np.asarray(exclude)
