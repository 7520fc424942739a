"""Tests of jaxcab.fit.sample: the NUTS kernels (blackjax), the diagnostics, the uncertainty
budgets of the macromodel and CAB results, and (slow) NUTS on a small CAB mock."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit.sample import Posterior, log_density, run_nuts, split_diagnostics
from jaxcab.fit.uncertainty import (
    DEFAULT_PCC,
    DEFAULT_SIGMA_S,
    cab_uncertainty,
    macro_uncertainty,
)
from jaxcab.stats import ETA


# ------------------------------------------------------------------------------ kernels
def test_nuts_recovers_correlated_gaussian():
    mean = jnp.array([1.0, -2.0])
    cov = jnp.array([[2.0, 0.9], [0.9, 1.0]])
    prec = jnp.linalg.inv(cov)
    chain, params, _ = run_nuts(lambda x: -0.5 * (x - mean) @ prec @ (x - mean),
                                jax.random.PRNGKey(1), jnp.zeros(2), num_warmup=300,
                                num_samples=2000, chunk_size=1000, progress=False)
    x = chain.position
    assert x.shape == (2000, 2) and chain.logdensity.shape == (2000,)
    ess, rhat = split_diagnostics(x)
    assert np.all(ess > 300) and np.all(rhat < 1.05)
    # Monte-Carlo tolerance: 4 standard errors with the measured ESS
    se_mean = np.sqrt(np.diag(cov) / ess)
    np.testing.assert_array_less(np.abs(x.mean(0) - mean), 4 * se_mean)
    # covariance entries: relative se ~ sqrt(2 / ESS) ~ 0.08 at ESS = 300
    np.testing.assert_allclose(np.cov(x, rowvar=False), cov, rtol=0.25, atol=0.1)
    assert int(chain.is_divergent.sum()) == 0
    assert 0.6 < float(chain.acceptance_rate.mean()) < 0.99
    assert float(params["step_size"]) > 0.1  # adapted to the unit-scale target


def test_split_diagnostics_detect_a_drifting_chain():
    rng = np.random.default_rng(0)
    iid = rng.normal(size=(1000, 3))
    ess, rhat = split_diagnostics(iid)
    assert np.all(ess > 500) and np.all(np.abs(rhat - 1) < 0.02)
    drift = iid + np.linspace(0.0, 5.0, 1000)[:, None]
    ess_d, rhat_d = split_diagnostics(drift)
    assert np.all(rhat_d > 1.5) and np.all(ess_d < 100)


def test_run_nuts_rejects_bad_start_and_settings():
    with pytest.raises(ValueError, match="not finite"):
        run_nuts(lambda x: jnp.log(x[0]), jax.random.PRNGKey(0), jnp.array([-1.0]),
                 progress=False)
    with pytest.raises(ValueError, match="num_samples"):
        run_nuts(lambda x: -x @ x, jax.random.PRNGKey(0), jnp.zeros(1), num_samples=1)


# ---------------------------------------------------------------------------- budgets
def _posterior_with_draws(fr):
    n = fr.shape[0]
    z = np.zeros(n)
    return Posterior({}, np.zeros((n, 1)), np.ones((n, 4)), fr, z, 0.8, 0, z.astype(bool),
                     z.astype(int), 0.1, np.ones(6), np.ones(6), np.ones(1), np.ones(1), 0.0,
                     0.0)


def test_macro_uncertainty_is_cov_half_width_50_and_std():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-3 + np.eye(6) * 1e-4
    fr = rng.multivariate_normal(np.zeros(6), cov, size=20000)
    post = _posterior_with_draws(fr)
    c, sigma, std = macro_uncertainty(post)
    np.testing.assert_allclose(c, np.cov(fr, rowvar=False), rtol=1e-12)
    q25, q75 = np.percentile(fr, [25, 75], axis=0)
    np.testing.assert_allclose(sigma, (q75 - q25) / 2, rtol=1e-12)
    # for Gaussian draws the 50% half-width is 0.6745 sigma (MC error ~1% at n = 20000)
    np.testing.assert_allclose(sigma / np.sqrt(np.diag(cov)), 0.6745, rtol=0.03)
    np.testing.assert_allclose(std, np.sqrt(np.diag(cov)), rtol=0.03)


def test_cab_uncertainty_follows_appendix_c():
    rng = np.random.default_rng(3)
    n_s = 30
    sig1 = np.array([0.10, 0.12, 0.08, 0.15, 0.11, 0.09])  # sigma_ij^[1] of one realisation
    corr = 0.3 * np.ones((6, 6)) + 0.7 * np.eye(6)
    mcmc = corr * np.outer(sig1, sig1)
    per = rng.multivariate_normal(np.zeros(6), mcmc, size=n_s)  # consistent realisations
    b = cab_uncertainty(per, mcmc)
    assert b.stat_kind == "mcmc"
    c = np.sqrt(DEFAULT_PCC) * DEFAULT_SIGMA_S
    assert b.sigma_s == DEFAULT_SIGMA_S and np.isclose(b.c, c)
    sys = DEFAULT_SIGMA_S**2 * np.eye(6) + c**2 * ETA
    np.testing.assert_allclose(b.sigma_stat, mcmc / n_s, rtol=1e-12)
    np.testing.assert_allclose(b.sigma_sys, sys, rtol=1e-12)
    np.testing.assert_allclose(b.covariance, mcmc / n_s + sys, rtol=1e-12)
    # sigma_ij² = (sigma_ij^[1])² / N_s + sigma_s²  (paper, end of Appendix C)
    np.testing.assert_allclose(b.sigma**2, sig1**2 / n_s + DEFAULT_SIGMA_S**2, rtol=1e-12)
    # the sign pattern of Sigma_sys: F01-F02 share +M0, F01-F12 share M1 with opposite signs
    assert b.sigma_sys[0, 1] > 0 and b.sigma_sys[0, 3] < 0 and b.sigma_sys[0, 5] == 0
    # realisations that scatter far beyond the posterior: the empirical fallback
    wide = cab_uncertainty(per * 10.0, mcmc, sigma_s=0.05, c=0.02)
    assert wide.stat_kind == "empirical"
    np.testing.assert_allclose(wide.sigma_stat, np.cov(per * 10.0, rowvar=False), rtol=1e-12)
    np.testing.assert_allclose(wide.covariance - wide.sigma_stat,
                               0.05**2 * np.eye(6) + 0.02**2 * ETA, rtol=1e-12)
    # one realisation: Sigma_MCMC itself (N_s = 1)
    one = cab_uncertainty(per[:1], mcmc)
    assert one.stat_kind == "mcmc"
    np.testing.assert_allclose(one.sigma_stat, mcmc, rtol=1e-12)
    with pytest.raises(ValueError, match="sigma_s"):
        cab_uncertainty(per, mcmc, sigma_s=-0.1)
    # no Sigma_MCMC (e.g. a singular Fisher matrix): the empirical covariance
    none = cab_uncertainty(per, None)
    assert none.stat_kind == "empirical"
    np.testing.assert_allclose(none.sigma_stat, np.cov(per, rowvar=False), rtol=1e-12)
    with pytest.raises(ValueError, match="N_s >= 2"):
        cab_uncertainty(per[:1], None)


def test_fit_cab_laplace_budget_is_the_fisher_covariance_at_one_best_fit():
    """sample="laplace": Appendix C's budget with the Fisher covariance at the best fit of the
    first converged realisation in place of Sigma_MCMC (no draws)."""
    from jaxcab.fit import fit_cab
    from jaxcab.fit.fisher import fisher_forecast
    from jaxcab.likelihood import make_data, make_problem
    from jaxcab.mocks import make_mock

    mock = make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=1, source="sersic", source_size_scale=0.3)
    r = fit_cab(mock, 3, "truth", seed=1, max_steps=300, sample="laplace")
    assert r.posterior is None and r.n_converged >= 2, r.converged
    k = r.sampled_realization
    assert k == int(np.flatnonzero(r.converged)[0])
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    images = np.asarray(mock.noise_realizations(3, jax.random.PRNGKey(1)))
    fc = fisher_forecast((problem, make_data(problem, images[k], mock.noise)),
                         (r.model, {n: v[k] for n, v in r.params.items()}), "cab")
    ref = cab_uncertainty(r.per_realization[r.converged], fc.log_flux_ratio_covariance)
    assert r.stat_kind == {"mcmc": "laplace", "empirical": "empirical"}[ref.stat_kind]
    np.testing.assert_allclose(r.sigma_stat, ref.sigma_stat, rtol=1e-6)
    np.testing.assert_allclose(r.covariance, r.sigma_stat + r.sigma_sys, rtol=1e-12)
    np.testing.assert_allclose(r.sigma, np.sqrt(np.diag(r.covariance)), rtol=1e-12)
    with pytest.raises(ValueError, match="sample must be"):
        fit_cab(mock, 3, "truth", sample="nuts")


# ----------------------------------------------------------------- CAB mock (slow)
@pytest.fixture(scope="module")
def cab_setup():
    from jaxcab.fit import fit_cab
    from jaxcab.likelihood import make_data, make_problem
    from jaxcab.mocks import make_mock

    # the small, well-constrained mock of tests/test_fit.py
    mock = make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=1, source="sersic", source_size_scale=0.3)
    fit = fit_cab(mock, init="truth", images=mock.data, max_steps=300)
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    data = make_data(problem, mock.data, mock.noise)
    return mock, fit, problem, data


@pytest.mark.slow
def test_cab_nuts_sigma_near_inverse_hessian(cab_setup):
    from jaxcab.fit.optimise import fd_hessian, loss_function, whitening
    from jaxcab.fit.sample import sample_posterior
    from jaxcab.likelihood import log_likelihood

    mock, fit, problem, data = cab_setup
    setup, space = fit.model, fit.model.space
    params = {k: jnp.asarray(v[0]) for k, v in fit.params.items()}
    u_ref = space.to_unconstrained(fit.init)
    u = space.to_unconstrained(params)
    # the log density is its documented sum (one evaluation, exact up to rounding): the
    # optimiser's loss with the transforms' Jacobian, profiled or marginalised amplitudes
    loss = loss_function(setup, problem, u_ref=u_ref, prior_width=1.0)(u, data)
    ll_plain = log_likelihood(problem, data, *setup.build(params)).log_likelihood
    lp = log_density(setup, problem, data, u_ref=u_ref, prior_width=1.0)(u)
    np.testing.assert_allclose(lp, space.log_det_jacobian(u) - loss, rtol=1e-10)
    lp_m = log_density(setup, problem, data, u_ref=u_ref, prior_width=1.0, marginalize=True)(u)
    ll = log_likelihood(problem, data, *setup.build(params), marginalize=True).log_likelihood
    np.testing.assert_allclose(lp_m, ll + space.log_det_jacobian(u) - (loss + ll_plain),
                               rtol=1e-10)
    assert abs(float(lp_m - lp)) > 1.0  # the log det term is there
    # inverse-Hessian (Laplace) sigma of F at the best fit
    _, hess = fd_hessian(loss_function(setup, problem, u_ref=u_ref, prior_width=1.0), data, u)
    whiten = whitening(hess, 1.0)
    jac = jax.jacfwd(lambda v: setup.log_flux_ratios(space.to_constrained(v)))(u)
    sigma_laplace = np.sqrt(np.diag(jac @ whiten[0] @ whiten[0].T @ jac.T))
    post = sample_posterior(setup, problem, data, params, u_ref=u_ref, whiten=whiten,
                            prior_width=1.0,
                            num_warmup=150, num_samples=200, max_num_doublings=6,
                            progress=False)
    assert post.log_flux_ratios.shape == (200, 6) and post.samples["lambda_tan"].shape == (200, 4)
    sigma = post.std
    assert np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    # measured 0.92-1.18; factor 2 leaves room for the MC error of 200 draws (ESS ~ 30-240)
    np.testing.assert_array_less(0.5, sigma / sigma_laplace)
    assert post.n_divergent < 10 and np.all(post.rhat_F < 1.1)
    np.testing.assert_array_less(sigma / sigma_laplace, 2.0)
    np.testing.assert_allclose(post.log_flux_ratios.mean(0), fit.per_realization[0],
                               atol=3 * sigma_laplace.max())


def test_bad_input_of_the_log_density():
    with pytest.raises(TypeError, match="MacroModel or CABModel"):
        log_density(object(), None, None)


# ------------------------------------------------------------------------- NUTSOptions
def test_nuts_options_are_validated():
    import dataclasses

    from jaxcab.fit.sample import NUTSOptions

    o = NUTSOptions()
    assert (o.num_warmup, o.num_samples, o.prior_width, o.progress) == (300, 500, 1.0, True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.num_warmup = 10
    for name, bad in (("num_warmup", 1.5), ("num_samples", "500"), ("chunk_size", True),
                      ("max_num_doublings", None), ("prior_width", "1"),
                      ("hessian_step", True), ("initial_step_size", [0.5]),
                      ("target_acceptance_rate", None), ("marginalize", 1),
                      ("progress", "yes")):
        with pytest.raises(TypeError, match=f"NUTSOptions.{name}"):
            NUTSOptions(**{name: bad})
    for name, bad in (("num_warmup", 0), ("num_samples", 1), ("chunk_size", 0),
                      ("max_num_doublings", 0), ("prior_width", 0.0),
                      ("hessian_step", float("nan")), ("initial_step_size", -0.1),
                      ("target_acceptance_rate", 1.0), ("target_acceptance_rate", 0.0)):
        with pytest.raises(ValueError, match=f"NUTSOptions.{name}"):
            NUTSOptions(**{name: bad})
    assert NUTSOptions(num_warmup=np.int64(5), prior_width=np.float64(2.0)).num_warmup == 5
    # one door for a fit's sample_options: an object, a table of its fields or None
    assert NUTSOptions.of(None) == o and NUTSOptions.of(o) is o
    assert NUTSOptions.of({"num_samples": 20}) == NUTSOptions(num_samples=20)
    with pytest.raises(TypeError, match=r"unknown NUTS option\(s\) \['warmup'\]"):
        NUTSOptions.of({"warmup": 20})
    with pytest.raises(TypeError, match="sample_options must be a NUTSOptions"):
        NUTSOptions.of([("num_samples", 20)], what="sample_options")


def test_sample_posterior_checks_its_options_first():
    from jaxcab.fit.sample import NUTSOptions, sample_posterior

    # nothing is built before the options are checked (no set-up, problem or data here)
    with pytest.raises(ValueError, match="num_samples"):
        sample_posterior(None, None, None, None, num_samples=1)
    with pytest.raises(TypeError, match="options must be a NUTSOptions"):
        sample_posterior(None, None, None, None, options={"num_samples": 10})
    with pytest.raises(TypeError, match="num_warmpu"):
        sample_posterior(None, None, None, None, num_warmpu=10)
    with pytest.raises(ValueError, match="chunk_size"):  # fields replace those of options
        sample_posterior(None, None, None, None, options=NUTSOptions(), chunk_size=0)


def test_the_fits_hand_their_sample_options_to_the_sampler_as_one_object():
    from jaxcab.fit import MacroModel
    from jaxcab.fit.macro import _sample_kwargs
    from jaxcab.fit.sample import NUTSOptions

    kw = _sample_kwargs(MacroModel(), {}, 0, {"num_warmup": 7, "progress": False})
    assert set(kw) == {"key", "options"}  # the macromodel: u_ref = the best fit
    assert kw["options"] == NUTSOptions(num_warmup=7, progress=False)
    assert _sample_kwargs(MacroModel(), {}, 0, None)["options"] == NUTSOptions()
    with pytest.raises(TypeError, match="sample_options"):
        _sample_kwargs(MacroModel(), {}, 0, {"key": 1})
