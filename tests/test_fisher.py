"""Tests of jaxcab.fit.fisher: the Fisher algebra on a linear-Gaussian toy, and forecasts on
the small well-constrained mock of tests/test_fit.py (16-px cutouts, compact Sérsic source,
P_min = 1e4, supersampling 1).

Compiles: one fisher_information per set-up (CAB, macro) and one log-likelihood (the
finite-difference curvature check).
"""

import jax
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import MacroModel, cab_init
from jaxcab.fit import fisher as fm
from jaxcab.fit.fisher import (
    cab_scaling_direction,
    fisher_forecast,
    gaussian_fisher,
    invert_fisher,
    profile_fisher,
)
from jaxcab.likelihood import ImagePositions, log_likelihood, make_data, make_problem
from jaxcab.stats import ETA, log_flux_ratios
from jaxcab.vocabulary import JaxcabDeprecationWarning


# ------------------------------------------------------------------ linear-Gaussian toy
def _toy(seed=0, n_pix=200, n_nl=3, n_lin=4):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n_pix, n_nl + n_lin))
    var = rng.uniform(0.5, 2.0, n_pix)
    return z, var


def test_toy_fisher_inverse_is_the_estimator_covariance():
    # m = Z p with Gaussian noise: the GLS estimator's covariance is exactly F^-1
    z, var = _toy()
    f = gaussian_fisher(z, var)
    names = [f"p{k}" for k in range(z.shape[1])]
    cov, cond = invert_fisher(f, names)
    np.testing.assert_allclose(cov, np.linalg.inv(z.T @ (z / var[:, None])), rtol=1e-10)
    assert 1.0 <= cond < 1e3
    rng = np.random.default_rng(1)
    n_draw = 4000
    noise = rng.normal(size=(n_draw, z.shape[0])) * np.sqrt(var)
    est = (noise / var) @ z @ cov  # GLS fits of pure-noise data around p = 0
    emp = np.cov(est, rowvar=False)
    # sampling error of a variance from 4000 draws: sqrt(2/4000) = 2.2%; 4 sigma
    np.testing.assert_allclose(np.diag(emp), np.diag(cov), rtol=0.09)


def test_toy_profile_equals_marginal_block():
    z, var = _toy(seed=2)
    f = gaussian_fisher(z, var)
    names = [f"p{k}" for k in range(z.shape[1])]
    full_cov, _ = invert_fisher(f, names)
    prof = profile_fisher(f, 3, names)
    prof_cov, _ = invert_fisher(prof, names[:3])
    np.testing.assert_allclose(prof_cov, full_cov[:3, :3], rtol=1e-10)
    # profiling loses information: the profiled F is below the nonlinear block of F
    assert np.all(np.linalg.eigvalsh(f[:3, :3] - prof) > -1e-10)


def test_toy_singular_and_ill_conditioned_fisher_raise_naming_parameters():
    z, var = _toy(seed=3, n_lin=0)
    zero = np.concatenate([z, np.zeros((z.shape[0], 1))], axis=1)
    with pytest.raises(ValueError, match="no information on ghost"):
        invert_fisher(gaussian_fisher(zero, var), ["a", "b", "c", "ghost"])
    # b and c nearly collinear (1e-9): the degenerate direction names both
    twin = z.copy()
    twin[:, 2] = z[:, 1] * (1 + 1e-9) + 1e-9 * z[:, 0]
    with pytest.raises(ValueError, match=r"ill-conditioned[\s\S]*eigenvalue.*(b.*c|c.*b)"):
        invert_fisher(gaussian_fisher(twin, var), ["a", "b", "c"])
    with pytest.raises(ValueError, match="not finite"):
        invert_fisher(np.full((2, 2), np.nan), ["a", "b"])


# ---------------------------------------------------------------------------- the mock
@pytest.fixture(scope="module")
def cab(mock):
    return fisher_forecast(mock, "truth", "cab")


@pytest.fixture(scope="module")
def macro(mock):
    return fisher_forecast(mock, "truth", "epl_shear")


def test_forecast_shapes_and_invariants(cab, macro, mock):
    for fc in (cab, macro):
        n = len(fc.parameter_names)
        assert fc.fisher.shape == fc.covariance.shape == (n, n)
        assert fc.log_flux_ratio_covariance.shape == fc.correlation.shape == (6, 6)
        assert np.all(np.isfinite(fc.sigma)) and np.all(fc.sigma > 0)
        np.testing.assert_allclose(np.diag(fc.correlation), 1.0, rtol=1e-12)
        # six flux ratios are combinations of three: rank 3
        w = np.linalg.eigvalsh(fc.log_flux_ratio_covariance)
        assert np.all(np.abs(w[:3]) < 1e-9 * w[-1]) and w[3] > 1e-6 * w[-1]
        # point magnifications (the truth's finite-source ones differ by 5e-6)
        np.testing.assert_allclose(fc.log_flux_ratios,
                                   log_flux_ratios(mock.truth.point_magnification), atol=1e-8)
    assert "lambda_tan[2]" in cab.parameter_names and "theta_E" in macro.parameter_names
    # predicted scatter of best fits: the Fisher sigma without noiseless terms (CAB: none;
    # CAB gauge: no flux-ratio effect), below it with the macro's image-position term
    np.testing.assert_allclose(cab.sigma_fit_scatter, cab.sigma, rtol=1e-6)
    assert np.all(macro.sigma_fit_scatter < macro.sigma)
    # a high-SNR quad: percent-level forecasts (measured 0.035-0.065 for both set-ups)
    assert np.all(cab.sigma < 0.2) and np.all(macro.sigma < 0.2)


def test_flux_ratios_sharing_a_label_have_the_expected_sign(cab, macro):
    # F_ij and F_ik share M_i with the same sign (+), F_ij and F_jk with opposite signs (-):
    # with roughly independent, similar errors on each M_i, sign(corr) = eta (stats.ETA)
    shared = ETA != 0
    for fc in (cab, macro):
        assert np.all(np.sign(fc.correlation[shared]) == ETA[shared])


def test_cab_scaling_degeneracy_is_exact_and_does_not_reach_flux_ratios(mock):
    degenerate = r"ill-conditioned[\s\S]*eigenvalue -?\S+e-1\d: .*lambda_rad"
    with pytest.raises(ValueError, match=degenerate):
        fisher_forecast(mock, "truth", "cab", cab_gauge=False)
    setup, params = cab_init(mock, "truth")
    t = cab_scaling_direction(setup, params)
    fr = fm._log_flux_ratio_fn(setup)
    g = np.asarray(jax.jacfwd(fr)(fm._flat(setup.space, params)))
    assert np.max(np.abs(g @ t)) < 1e-9 * np.max(np.abs(g)) * np.max(np.abs(t))


@pytest.fixture(scope="module")
def cab_prior(mock):
    return fisher_forecast(mock, "truth", "cab", cab_gauge=False, priors={"R_sersic": 1e-3})


def test_cab_flux_ratio_covariance_independent_of_how_the_scale_is_fixed(mock, cab, cab_prior):
    # a prior on the source size breaks the same degeneracy: same flux-ratio covariance
    prior = cab_prior
    np.testing.assert_allclose(prior.log_flux_ratio_covariance, cab.log_flux_ratio_covariance,
                               rtol=1e-5, atol=1e-8 * cab.sigma.max() ** 2)
    # profiled vs included amplitudes: the same nonlinear marginal covariance
    incl = fisher_forecast(mock, "truth", "cab", cab_gauge=False, priors={"R_sersic": 1e-3},
                           profile_linear=False)
    n = len(prior.parameter_names)
    assert incl.parameter_names[:n] == prior.parameter_names
    assert incl.parameter_names[n] == "amp[0]"
    np.testing.assert_allclose(incl.covariance[:n, :n], prior.covariance, rtol=1e-6,
                               atol=1e-9 * np.max(np.abs(prior.covariance)))
    np.testing.assert_allclose(incl.sigma, prior.sigma, rtol=1e-6)
    # and with the gauge (amplitudes included): flux ratios unchanged
    incl_g = fisher_forecast(mock, "truth", "cab", profile_linear=False)
    np.testing.assert_allclose(incl_g.sigma, cab.sigma, rtol=1e-5)


def test_fisher_is_the_curvature_of_minus_log_likelihood(mock, macro):
    # noiseless data at the truth, where the macromodel is exact (chi2 ~ 0): -log L with the
    # amplitudes solved (= profiled) rises as 1/2 u^T F u; central second differences along
    # random directions of unit Fisher norm. (The CAB of the true lens leaves chi2 ~ 90 at
    # 16 px, so there F is only the Gauss-Newton part of the Hessian: not tested tightly.)
    from jaxcab.fit import MacroModel, macro_params
    from jaxcab.fit._inputs import truth_source as _truth_source

    setup = MacroModel()
    tr = mock.truth
    params = macro_params(tr.lens_params, _truth_source(mock), tr.x_images, tr.y_images,
                          multipoles=False)
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    data = make_data(problem, mock.model, mock.noise)
    space = setup.space
    v0 = np.asarray(fm._flat(space, params))

    positions = ImagePositions()  # the macro forecast has the fit's image-position term

    def nll(v):
        return -float(log_likelihood(problem, data, *setup.build(space.split(v)),
                                     positions=positions).log_likelihood)

    rng = np.random.default_rng(4)
    l0 = nll(v0)
    assert abs(l0) < 1e-8
    for _ in range(3):
        u = rng.normal(size=v0.size) * np.sqrt(np.diag(macro.covariance))
        # the pure-Sersic truth has zero shapelet amplitudes: beta is (almost) unconstrained
        u[space.slices()["beta_shapelets"]] = 0.0
        u /= np.sqrt(u @ macro.fisher @ u)
        h = 0.3
        curv = (nll(v0 + h * u) + nll(v0 - h * u) - 2 * l0) / h**2
        # tolerance: the model's nonlinearity over 0.3 sigma (measured below 1e-3)
        np.testing.assert_allclose(curv, 1.0, rtol=0.01)


def test_cab_likelihood_is_flat_along_the_scaling_direction(mock):
    setup, params = cab_init(mock, "truth")
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    data = make_data(problem, mock.model, mock.noise)
    space = setup.space
    v0 = np.asarray(fm._flat(space, params))
    t = cab_scaling_direction(setup, params)

    def nll(v):
        return -float(log_likelihood(problem, data, *setup.build(space.split(v)))
                      .log_likelihood)

    # a 1% rescaling (the exact group action, whose tangent is t): -log L (~45 here)
    # unchanged to rounding; a 1% change of one stretch alone moves it by far more
    c = 1.01
    scaled = v0.copy()
    sl = space.slices()
    for name in ("R_sersic", "beta_shapelets"):
        scaled[sl[name]] = v0[sl[name]] / c
    q = np.asarray(setup.quasar_source)
    scaled[sl["source_center"]] = q + (v0[sl["source_center"]] - q) / c
    for name in ("lambda_rad", "lambda_tan", "dtan_lambda_tan"):
        scaled[sl[name]] = v0[sl[name]] * c
    np.testing.assert_allclose(scaled - v0, 0.01 * t, atol=1e-3 * np.abs(t).max())
    assert abs(nll(scaled) - nll(v0)) < 1e-6
    bump = np.zeros_like(v0)
    bump[space.slices()["lambda_tan"].start] = 0.01 * v0[space.slices()["lambda_tan"].start]
    assert abs(nll(v0 + bump) - nll(v0)) > 1.0


def test_macro_forecast_and_priors(mock, macro):
    # a tight prior on the slope can only shrink every flux-ratio error
    tight = fisher_forecast(mock, "truth", "epl_shear", priors={"t": 1e-4})
    assert np.all(tight.sigma <= macro.sigma * (1 + 1e-9))
    assert tight.parameter_sigma()["t"] < 1e-4
    np.testing.assert_allclose(tight.fisher - macro.fisher,
                               np.diag((np.array(macro.parameter_names) == "t") * 1e8),
                               atol=1e-6 * np.abs(macro.fisher).max())


def test_the_old_method_name_and_the_default_method(mock, macro):
    with pytest.warns(JaxcabDeprecationWarning, match="'macro'.*'epl_shear'"):
        old = fisher_forecast(mock, "truth", "macro")
    assert old.method == macro.method == "epl_shear"
    np.testing.assert_array_equal(old.log_flux_ratio_covariance,
                                  macro.log_flux_ratio_covariance)
    # "macro" meant either macromodel: the one of the set-up or of the parameters
    with pytest.warns(JaxcabDeprecationWarning, match="'epl_shear_multipoles'"):
        assert fm.resolve_method("macro", {"multipole_1": 0.0}) == "epl_shear_multipoles"
    with pytest.warns(JaxcabDeprecationWarning, match="'epl_shear_multipoles'"):
        assert fm.resolve_method("macro_multipoles", "truth") == "epl_shear_multipoles"
    # no method: the set-up's (of model=, a pair or a fit result), else CAB
    setup, params = cab_init(mock, "truth")
    assert fm.resolve_method(None, "truth") == "cab"
    assert fm.resolve_method(None, (setup, params)) == "cab"
    assert fm.resolve_method(None, {}, MacroModel(multipoles=True)) == "epl_shear_multipoles"
    assert fm.resolve_method(None, (MacroModel(), {})) == "epl_shear"


def test_bad_input(mock):
    with pytest.raises(ValueError, match="method"):
        fisher_forecast(mock, "truth", "sie")
    with pytest.raises(ValueError, match="unknown parameter"):
        fisher_forecast(mock, "truth", "epl_shear", priors={"q": 0.1})
    with pytest.raises(ValueError, match="sigma"):
        fisher_forecast(mock, "truth", "epl_shear", priors={"t": 0.0})
    with pytest.raises(ValueError, match="positions"):
        fisher_forecast(mock, "truth", "epl_shear", positions="fit")
    with pytest.raises(TypeError, match="positions"):
        fisher_forecast(mock, "truth", "epl_shear", positions=0.004)
    with pytest.raises(TypeError, match="Mock"):
        fisher_forecast(np.zeros((90, 90)), {}, "epl_shear")
    # wrong types: TypeError before anything is computed
    for kw, name in ((dict(method=1), "method"), (dict(model="epl_shear"), "model"),
                     (dict(priors=[0.1]), "priors"), (dict(profile_linear="yes"),
                                                      "profile_linear"),
                     (dict(cab_gauge=None), "cab_gauge"), (dict(cond_max="1e12"), "cond_max")):
        with pytest.raises(TypeError, match=name):
            fisher_forecast(mock, "truth", **kw)
    with pytest.raises(TypeError, match="params"):
        fisher_forecast(mock, [1.0, 2.0], "epl_shear")
    with pytest.raises(ValueError, match="params"):
        fisher_forecast(mock, "best", "cab")
    setup, params = cab_init(mock, "truth")
    with pytest.raises(ValueError, match="MacroModel"):
        fisher_forecast(mock, (setup, params), "epl_shear")
    with pytest.raises(ValueError, match=r"MacroModel\(multipoles=True\)"):
        fisher_forecast(mock, "truth", "epl_shear_multipoles", model=MacroModel())
    with pytest.raises(ValueError, match="shape"):
        fisher_forecast(mock, (setup, {**params, "ps_x": params["ps_x"][:3]}), "cab")
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    batch = make_data(problem, np.stack([mock.model, mock.model]), mock.noise)
    with pytest.raises(ValueError, match="batch"):
        fisher_forecast((problem, batch), (setup, params), "cab")
