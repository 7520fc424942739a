"""The default macromodel fit (no init: the global search of jaxcab.fit.global_search) finds
the optimum that a fit started at the truth finds, and rejects bad input.

Two small high-SNR mocks (Sérsic host, so that the source model can be exact; theta_E = 1.5",
90 x 90 pixels, 16-pixel cutouts, supersampling 1, compact source), a cross and a fold. Per
mock one compile of the loss gradient and one of the BFGS, shared by the default fit, its
polish and the fit from the truth (same n_starts); the point-source stage compiles once.
"""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_macromodel, macro_params, source_params
from jaxcab.fit.global_search import (
    check_image_positions,
    point_source_candidates,
    spread_starts,
)
from jaxcab.fit.setups import MacroModel
from jaxcab.mocks import make_mock

MOCK_KW = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1, source="sersic",
               source_size_scale=0.3)
FIT_KW = dict(max_steps=300)  # the default n_starts = 8


@pytest.fixture(scope="module", params=[("cross", 1), ("fold", 2)], ids=lambda p: f"{p[0]}{p[1]}")
def fits(request):
    config, seed = request.param
    mock = make_mock("baseline", config, 3e3, seed=seed, **MOCK_KW)
    default = fit_macromodel(mock, **FIT_KW)
    truth = fit_macromodel(mock, init="truth", **FIT_KW)
    return mock, default, truth


@pytest.mark.slow
def test_default_fit_finds_the_optimum_of_the_fit_from_the_truth(fits):
    mock, fit, ref = fits
    assert np.isfinite(fit.loss) and fit.loss < ref.loss + 1.0, (fit.loss, ref.loss)
    # the same basin: the flux ratios of the two fits agree far below their spread between
    # basins (~1, the failure this guards against) ...
    np.testing.assert_allclose(fit.log_flux_ratios, ref.log_flux_ratios, atol=0.05)
    # ... and are those of the truth up to noise and the EPL's slope degeneracy
    np.testing.assert_allclose(fit.log_flux_ratios, mock.truth.log_flux_ratios, atol=0.2)
    # the search is reported: every start and the polish keep their outcome
    info = fit.search["info"]
    assert fit.start_losses.shape == fit.search["polish_losses"].shape == (8,)
    assert info.selected.size >= 1 and np.all(np.isfinite(info.scores))
    assert fit.loss == pytest.approx(min(np.nanmin(fit.start_losses),
                                         np.nanmin(fit.search["polish_losses"])))


@pytest.mark.slow
def test_point_source_stage_reproduces_the_image_positions(fits):
    mock, _, _ = fits
    t = mock.truth
    cands = point_source_candidates(t.x_images, t.y_images, n_candidates=64)
    ok = np.isfinite(cands.chi2)
    assert np.sum(ok) >= 16
    # an SIE + shear fits four exact image positions to far below 4 mas
    assert np.min(cands.chi2[ok]) < 1e-2
    assert np.all(cands.q[ok] >= 0.2) and np.all(cands.gamma_ext[ok] <= 0.4)
    best = int(np.argmin(np.where(ok, cands.chi2, np.inf)))
    assert abs(cands.theta_E[best] - t.lens_params.macro.theta_E) < 0.15


def test_spread_starts_keeps_start_zero_and_spreads_source_scales():
    space = MacroModel().space
    u = np.zeros((2, space.size))
    u[1] += 0.1
    starts = spread_starts(space, u, 5)
    sl = space.slices()
    np.testing.assert_array_equal(starts[0], u[0])
    np.testing.assert_array_equal(starts[[2, 4]][:, sl["theta_E"]], u[[0, 0]][:, sl["theta_E"]])
    logs = np.sort(starts[1:, sl["R_sersic"]].ravel() - u[[1, 0, 1, 0], 0])
    np.testing.assert_allclose(logs, np.linspace(np.log(1 / 3), np.log(3), 4))


def _truth_params(mock, **changes):
    t = mock.truth
    s = t.source
    src = source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                        0.5 * s.R_sersic)
    p = macro_params(t.lens_params, src, t.x_images, t.y_images, multipoles=False)
    p.update(changes)
    return p


@pytest.mark.slow
def test_bad_input(fits):
    mock, _, _ = fits
    t = mock.truth
    x, y = np.asarray(t.x_images), np.asarray(t.y_images)
    with pytest.raises(ValueError, match="4 image positions"):
        fit_macromodel(mock, image_positions=(x[:3], y[:3]))
    with pytest.raises(ValueError, match="finite"):
        fit_macromodel(mock, image_positions=(np.r_[x[:3], np.nan], y))
    with pytest.raises(ValueError, match="coincide"):
        check_image_positions(np.r_[x[:3], x[0]], np.r_[y[:3], y[0]])
    with pytest.raises(ValueError, match="4 image positions"):
        point_source_candidates(x[:2], y[:2])
    # NaN or inconsistent initial values
    with pytest.raises(ValueError, match="finite"):
        fit_macromodel(mock, init=_truth_params(mock, theta_E=np.nan))
    with pytest.raises(ValueError, match="shape"):
        fit_macromodel(mock, init=_truth_params(mock, ps_x=x[:3]))
    with pytest.raises(ValueError, match="missing"):
        fit_macromodel(mock, init={k: v for k, v in _truth_params(mock).items()
                                   if k != "t"})
    with pytest.raises(ValueError, match="init"):
        fit_macromodel(mock, init="somewhere")


def _reference_residuals(v, x, y, sigma):
    # the residuals of _ps_fit_batch written with the autodiff lens Jacobian
    import jax.numpy as jnp

    from jaxcab.fit.global_search import PS_PRIOR_E, PS_PRIOR_GAMMA, _lens_from_v
    from jaxcab.lensing import jacobian, ray_shoot

    lens = _lens_from_v(v)
    bx, by = ray_shoot(lens, x, y)
    a = jacobian(lens, x, y)
    d = jnp.stack([jnp.mean(bx) - bx, jnp.mean(by) - by], axis=-1)
    u = jnp.linalg.solve(a, d[..., None])[..., 0] / sigma
    return jnp.concatenate([u[:, 0], u[:, 1], v[1:3] / PS_PRIOR_E, v[5:7] / PS_PRIOR_GAMMA])


def test_point_source_fit_reaches_the_reference_least_squares_optimum():
    """The best candidate of point_source_candidates (lowest chi² + prior) is the optimum of
    the stage-1 least squares: scipy's least_squares (finite differences) on the residuals
    written with the autodiff lens Jacobian, started 1e-4 away, returns to it with the same
    objective; every finite candidate's chi² is that of those residuals."""
    import jax
    import jax.numpy as jnp
    from scipy.optimize import least_squares

    from jaxcab.fit.transforms import Ellipticity

    ref = jax.jit(_reference_residuals)
    rng, kick = np.random.default_rng(7), np.random.default_rng(8)
    sigma = 0.004
    for _ in range(2):
        # quad-like positions: four ~90 degrees apart on a ~1.3" ring (any such four are fit
        # exactly by a one-parameter family of SIE + shear lenses)
        ang = np.arange(4) * np.pi / 2 + rng.uniform(0, 2 * np.pi) + rng.normal(0, 0.2, 4)
        rad = 1.3 * (1 + 0.1 * rng.normal(size=4))
        x, y = rad * np.cos(ang) + 0.05, rad * np.sin(ang) - 0.03
        cands = point_source_candidates(x, y, n_candidates=64, sigma=sigma)
        r = (1 - cands.q) / (1 + cands.q)
        e = np.stack([r * np.cos(2 * cands.phi), r * np.sin(2 * cands.phi)], axis=1)
        v = np.column_stack([np.log(cands.theta_E),
                             np.asarray(jax.vmap(Ellipticity().inverse)(jnp.asarray(e))),
                             cands.center_x, cands.center_y,
                             cands.gamma_ext * np.cos(2 * cands.phi_ext),
                             cands.gamma_ext * np.sin(2 * cands.phi_ext)])

        def fun(p, x=x, y=y):
            return np.asarray(ref(jnp.asarray(p), x, y, sigma))

        ok = np.flatnonzero(np.isfinite(cands.chi2))
        assert ok.size >= 16
        res = np.stack([fun(v[i]) for i in ok])
        # atol: v is rebuilt from (q, phi, ...), which loses digits near q = 1
        np.testing.assert_allclose(np.sum(res[:, :8] ** 2, axis=1), cands.chi2[ok],
                                   rtol=1e-8, atol=1e-9)
        k = int(np.argmin(np.sum(res ** 2, axis=1)))
        # trust-region reflective with 3-point differences: the valley along the degenerate
        # direction is ~1e4 times narrower than long, too narrow for MINPACK's 2-point
        # Jacobian
        sol = least_squares(fun, v[ok[k]] + kick.normal(0, 1e-4, 7), jac="3-point",
                            x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(np.sum(sol.fun ** 2), np.sum(res[k] ** 2), rtol=1e-9)
        np.testing.assert_allclose(sol.x, v[ok[k]], atol=1e-6)
