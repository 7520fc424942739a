"""Tests of jaxcab.fit: transforms, the macromodel and CAB set-ups, the vmapped BFGS fits.

One small, high-SNR mock for the module (Sérsic host, so that the source model can be exact):
theta_E = 1.5", 90 x 90 pixels, 16 x 16 cutouts (0.8", about half theta_E as the paper's
2" cutouts at 3"), compact source (source_size_scale = 0.3), P_min = 1e4, supersampling 1.
With 24-pixel cutouts and the full-size source the CAB flux ratios of this small quad are
barely constrained (sigma_F ~ 3 per realisation: the arcs are smooth over a cutout) and the
noiseless CAB optimum sits ~0.1 from the truth; at 16 pixels it is within 0.05 (the CAB
systematic, paper Table tab:sys_uncert: sigma_s = 0.03-0.05).

Compiles: one loss per set-up, one gradient, one BFGS for one realisation (reused by the
noiseless fit, the separate fits and the broken fit: rtol/atol are traced) and one for three.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import (
    CABModel,
    Ellipticity,
    Identity,
    Interval,
    MacroModel,
    ParameterSpace,
    Positive,
    SignedLog,
    cab_init,
    cab_magnifications,
    fit_cab,
    fit_macromodel,
    macro_params,
    q_phi_from_ellipticity,
    source_params,
)
from jaxcab.lensing import magnification
from jaxcab.likelihood import log_likelihood, make_data, make_problem
from jaxcab.mocks import make_mock
from jaxcab.stats import log_flux_ratios
from jaxcab.vocabulary import JaxcabDeprecationWarning

MAX_STEPS = 300


@pytest.fixture(scope="module")
def problem(mock):
    return make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)


def _truth_source(mock):
    s = mock.truth.source
    return source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                         0.5 * s.R_sersic)


# ---------------------------------------------------------------------------- transforms
TRANSFORMS = [Identity(), Positive(), SignedLog((1.0, -1.0, -1.0)), Interval(0.5, 8.0)]


@pytest.mark.parametrize("tr", TRANSFORMS, ids=lambda t: type(t).__name__)
def test_elementwise_round_trip_and_log_det(tr):
    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.normal(0.0, 2.0, 3))
    x = tr.forward(u)
    tr.check("x", np.asarray(x))  # in the domain
    np.testing.assert_allclose(tr.inverse(x), u, rtol=0, atol=1e-12)
    jac = jax.jacfwd(tr.forward)(u)
    # exact formulas vs autodiff of the forward map: rounding only
    np.testing.assert_allclose(tr.log_det_jacobian(u), np.linalg.slogdet(jac)[1], atol=1e-12)


@pytest.mark.parametrize("u", [[0.3, -1.2], [1e-5, 2e-5], [0.0, 0.0], [3.0, 2.0]])
def test_ellipticity_round_trip_log_det_and_finite_at_zero(u):
    tr = Ellipticity()
    u = jnp.asarray(u)
    e = tr.forward(u)
    assert float(jnp.sum(e**2)) < 1.0
    np.testing.assert_allclose(tr.inverse(e), u, rtol=1e-10, atol=1e-13)
    jac = jax.jacfwd(tr.forward)(u)
    np.testing.assert_allclose(tr.log_det_jacobian(u), np.linalg.slogdet(jac)[1], atol=1e-10)
    g = jax.grad(lambda v: tr.log_det_jacobian(v) + jnp.sum(q_phi_from_ellipticity(
        tr.forward(v))[0]))(u)
    assert np.all(np.isfinite(g))


def test_q_phi_conversion_matches_lenstronomy():
    from lenstronomy.Util.param_util import ellipticity2phi_q

    rng = np.random.default_rng(1)
    for _ in range(5):
        e = rng.uniform(-0.6, 0.6, 2)
        q, phi = q_phi_from_ellipticity(jnp.asarray(e))
        phi_l, q_l = ellipticity2phi_q(*e)
        np.testing.assert_allclose([float(q), float(phi)], [q_l, phi_l], atol=1e-12)


def test_parameter_space_round_trip_log_det_and_errors():
    space = ParameterSpace.create(
        {"a": Positive(), "e": Ellipticity(), "n": Interval(0.5, 8.0), "x": Identity()},
        {"a": (), "e": (2,), "n": (), "x": (3,)},
    )
    params = {"a": 0.3, "e": np.array([0.1, -0.2]), "n": 2.0, "x": np.array([1.0, 2.0, -3.0])}
    u = space.to_unconstrained(params)
    assert u.shape == (space.size,) == (7,)
    back = space.to_constrained(u)
    for k, v in params.items():
        np.testing.assert_allclose(back[k], v, rtol=1e-12, atol=1e-14)
    jac = jax.jacfwd(lambda v: jnp.concatenate(
        [jnp.ravel(w) for w in jax.tree.leaves(space.to_constrained(v))]))(u)
    np.testing.assert_allclose(space.log_det_jacobian(u), np.linalg.slogdet(jac)[1],
                               atol=1e-10)
    with pytest.raises(ValueError, match="'a'"):
        space.to_unconstrained({**params, "a": -1.0})
    with pytest.raises(ValueError, match="'n'"):
        space.to_unconstrained({**params, "n": 9.0})
    with pytest.raises(ValueError, match="'e'"):
        space.to_unconstrained({**params, "e": np.array([0.9, 0.9])})
    with pytest.raises(ValueError, match="shape"):
        space.to_unconstrained({**params, "x": np.zeros(2)})
    with pytest.raises(ValueError, match="missing"):
        space.to_unconstrained({k: v for k, v in params.items() if k != "x"})
    with pytest.raises(ValueError, match="finite"):
        space.to_unconstrained({**params, "x": np.array([np.nan, 0.0, 0.0])})


# -------------------------------------------------------------------------------- models
def test_macro_model_at_truth_reproduces_noiseless_mock(mock, problem):
    t = mock.truth
    for multipoles in (False, True):
        setup = MacroModel(multipoles=multipoles)
        params = macro_params(t.lens_params, _truth_source(mock), t.x_images, t.y_images,
                              multipoles=multipoles)
        res = log_likelihood(problem, make_data(problem, mock.model, mock.noise),
                             *setup.build(params))
        # the exact model: chi² = 0 up to rounding (amplitudes solved); with the 1e-3
        # multipole start the model is perturbed, so only the plain one is exact
        if not multipoles:
            assert float(res.chi2) < 1e-10
            np.testing.assert_allclose(res.amplitudes[-4:], t.point_source_amp, rtol=1e-8)
        else:
            assert float(res.chi2) < 0.1 * res.n_pixels
    # the noisy data at the truth: chi² ~ n_pixels
    res = log_likelihood(problem, make_data(problem, mock.data, mock.noise),
                         *MacroModel().build(macro_params(t.lens_params, _truth_source(mock),
                                                          t.x_images, t.y_images,
                                                          multipoles=False)))
    assert abs(float(res.chi2) / res.n_pixels - 1.0) < 0.15


def test_cab_model_from_truth(mock, problem, noiseless_fit):
    t = mock.truth
    setup, params = cab_init(mock, "truth")
    # CAB magnifications at theta0 equal the lens's point magnifications there
    mu = np.abs(np.asarray(magnification(mock.smooth_lens, t.x_images, t.y_images)))
    np.testing.assert_allclose(cab_magnifications(params), mu, rtol=1e-10)
    np.testing.assert_array_equal(setup.sign_lambda_tan, np.sign(t.curved_arc.lambda_tan))
    # every image maps to the fixed quasar source: the lens equation holds exactly
    lens = setup.lens(params)
    for k in range(4):
        bx, by = jaxcab.ray_shoot(lens[k], t.x_images[k], t.y_images[k])
        np.testing.assert_allclose([bx, by], setup.quasar_source, atol=1e-12)
    np.testing.assert_allclose(setup.quasar_source, t.beta, atol=1e-6)
    # the CAB approximation of the true lens fits the noiseless image to well below the noise
    res = log_likelihood(problem, make_data(problem, mock.model, mock.noise),
                         *setup.build(params))
    assert float(res.chi2) < 0.1 * res.n_pixels
    # the optimiser's loss at its guess is -log L (the weak prior is 0 there)
    np.testing.assert_allclose(noiseless_fit.loss_start, -res.log_likelihood, rtol=1e-12)
    with pytest.raises(ValueError, match="sign"):
        CABModel((1.0,) * 4, (0.5,) * 4, (1.0,) * 4)


# ---------------------------------------------------------------------------------- fits
@pytest.fixture(scope="module")
def noiseless_fit(mock):
    return fit_cab(mock, init="truth", images=mock.model, max_steps=MAX_STEPS)


def test_cab_fit_noiseless_recovers_flux_ratios(mock, noiseless_fit):
    r = noiseless_fit
    assert r.converged_all and r.per_realization.shape == (1, 6)
    assert r.losses[0, 0] < r.loss_start
    # the CAB systematic of this set-up (module docstring): 0.05
    np.testing.assert_allclose(r.log_flux_ratios, mock.truth.log_flux_ratios, atol=0.06)
    np.testing.assert_allclose(
        r.per_realization[0],
        log_flux_ratios(np.abs(r.params["lambda_rad"][0] * r.params["lambda_tan"][0])),
        atol=1e-12)
    assert r.covariance is None and r.sigma_stat is None  # not faked


def test_vmapped_fit_equals_separate_fits(mock, noiseless_fit):
    images = np.asarray(mock.noise_realizations(3, jax.random.PRNGKey(7)))
    batch = fit_cab(mock, init="truth", images=images, max_steps=MAX_STEPS)
    assert batch.per_realization.shape == (3, 6) and batch.converged.shape == (3,)
    for k in range(3):
        one = fit_cab(mock, init="truth", images=images[k], max_steps=MAX_STEPS,
                      whiten=batch.whiten)
        # same optimum to the optimiser's tolerance (measured: losses 1e-13 relative, F 5e-8;
        # the step counts may differ by a few: the vmapped kernels round differently)
        assert bool(one.converged[0]) == bool(batch.converged[k])
        np.testing.assert_allclose(one.losses[0], batch.losses[k], rtol=1e-9)
        np.testing.assert_allclose(one.per_realization[0], batch.per_realization[k],
                                   atol=1e-6)
    # noise moves the fits: the realisations differ
    assert np.ptp(batch.per_realization, axis=0).max() > 1e-4


def test_broken_fit_is_reported_not_converged(mock, noiseless_fit):
    # tolerances that cannot be met (the Cauchy test's and the gradient stop's): the fit
    # runs into max_steps and says so
    r = fit_cab(mock, init="truth", images=mock.model, max_steps=MAX_STEPS, rtol=0.0,
                atol=0.0, gstop=0.0)
    assert not r.converged_all and r.n_converged == 0
    assert r.steps[0, 0] == MAX_STEPS
    assert np.all(np.isnan(r.log_flux_ratios))  # no estimator from failed fits


@pytest.mark.slow
def test_fits_one_by_one_equal_the_vmapped_batch(mock):
    """batch_size only changes how the (realisation, start) fits are scheduled in the
    compiled loop (one by one on CPU by default, all vmapped with 0), not their results."""
    images = np.asarray(mock.noise_realizations(2, jax.random.PRNGKey(7)))
    one = fit_cab(mock, 2, "truth", 0, images=images, n_starts=2, max_steps=25, batch_size=1)
    all_ = fit_cab(mock, 2, "truth", 0, images=images, n_starts=2, max_steps=25, batch_size=0)
    assert one.losses.shape == all_.losses.shape == (2, 2)
    np.testing.assert_allclose(one.losses, all_.losses, rtol=1e-9)
    np.testing.assert_array_equal(one.steps, all_.steps)
    np.testing.assert_allclose(one.per_realization, all_.per_realization, atol=1e-9)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="batch_size"):
            fit_cab(mock, 2, "truth", 0, images=images, max_steps=5, batch_size=bad)


def test_bad_input(mock):
    with pytest.raises(TypeError, match="Mock or an Observation"):
        fit_cab(np.zeros((90, 90)), images=np.zeros((90, 90)))
    with pytest.raises(ValueError, match="init"):
        cab_init(mock, "macro")
    with pytest.raises(ValueError, match="model"):
        fit_macromodel(mock, model="sie")
    # wrong types: TypeError (before any compile)
    with pytest.raises(TypeError, match="init"):
        cab_init(mock, 3.0)
    for kw, name in ((dict(model=None), "model"), (dict(sample=1), "sample"),
                     (dict(sample_options=[("num_samples", 5)]), "sample_options"),
                     (dict(sample_options={"num_sample": 5}), "num_sample"),
                     (dict(init=3.0), "init")):
        with pytest.raises(TypeError, match=name):
            fit_macromodel(mock, **kw)
    # the old spellings still work, with a warning (stopped here by the bad sample=)
    with pytest.warns(JaxcabDeprecationWarning, match="init None.*'generic'"), \
            pytest.raises(ValueError, match="sample must be"):
        fit_macromodel(mock, init=None, sample="nuts")
    with pytest.warns(JaxcabDeprecationWarning, match="'macro_multipoles'.*'epl_shear_multi"), \
            pytest.raises(ValueError, match="sample must be"):
        fit_macromodel(mock, "macro_multipoles", sample="nuts")
    setup, params = cab_init(mock, "truth")
    with pytest.raises(ValueError, match="lambda_tan"):
        setup.space.to_unconstrained({**params, "lambda_tan": -params["lambda_tan"]})
    with pytest.raises(ValueError, match="finite"):
        bad = dict(params)
        bad["ps_x"] = bad["ps_x"].at[0].set(jnp.nan)
        setup.space.to_unconstrained(bad)


@pytest.mark.slow
def test_macro_nuts_mixes_when_the_guess_is_far_from_the_optimum(mock):
    """The sampler's regulariser and preconditioner are taken at the best fit, not at the
    (possibly far) guess: a guess with the source scales off by e^2 must not drag the
    posterior off the optimum nor spoil the adaptation (it did: step sizes 1e-3-5e-2 and
    divergences with the optimiser's preconditioner from the guess)."""
    from jaxcab.fit.setups import macro_params

    t = mock.truth
    s = t.source
    far = source_params(2.0 * s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                        4.0 * s.R_sersic)
    guess = macro_params(t.lens_params, far, t.x_images, t.y_images, multipoles=False)
    fit = jaxcab.fit_macromodel(mock, init=guess, n_starts=1, max_steps=MAX_STEPS,
                                sample=True, polish=False,
                                sample_options=dict(num_warmup=150, num_samples=200,
                                                    chunk_size=200, progress=False))
    post = fit.posterior
    assert fit.converged
    assert post.step_size > 0.05 and post.n_divergent == 0, (post.step_size, post.n_divergent)
    assert np.all(post.rhat_F < 1.1), post.rhat_F
    # the draws sit on the best fit: its flux ratios within 3 posterior std of the draws' mean
    z = (post.log_flux_ratios.mean(axis=0) - fit.log_flux_ratios) / post.std
    assert np.all(np.abs(z) < 3.0), z


def test_another_lens_of_the_same_shapes_reuses_the_compiled_fits(mock):
    """The CAB signs, quasar_source and the cutout placement are traced, and stacks are
    padded to the nominal cutout size: a second lens (another image-sign pattern, cusp
    cutouts shrunk) compiles neither the minimiser nor the Fisher matrix again."""
    from jaxcab.fit import fisher, optimise
    from jaxcab.fit.fisher import fisher_forecast

    other = make_mock("baseline", "cusp", 1e4, seed=4, theta_E=1.5, n_pix=90, cutout_size=16,
                      supersampling=1, source="sersic", source_size_scale=0.3)
    assert max(c.ny for c in other.cutouts) == 16 and min(c.ny for c in other.cutouts) < 16
    signs = [np.sign(np.asarray(m.truth.curved_arc.lambda_tan)) for m in (mock, other)]
    assert not np.array_equal(*signs)
    fit_cab(mock, 2, "truth", 0, max_steps=5)
    fisher_forecast(mock, "truth", "cab")
    n_opt, n_fisher = optimise.TRACE_COUNT["CABModel"], fisher.TRACE_COUNT["CABModel"]
    r = fit_cab(other, 2, "truth", 0, max_steps=5)
    fc = fisher_forecast(other, "truth", "cab")
    assert optimise.TRACE_COUNT["CABModel"] == n_opt
    assert fisher.TRACE_COUNT["CABModel"] == n_fisher
    assert r.per_realization.shape == (2, 6) and np.all(np.isfinite(fc.sigma))
