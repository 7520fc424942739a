"""Certified optima, the least-squares solvers and the SIS + MST CAB variant (issue 17)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab
from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.certify import Certificate, certify
from jaxcab.fit.optimise import LeastSquaresOptions, loss_function, solver_options


@pytest.fixture(scope="module")
def objective(mock):
    inp = fit_inputs(mock)
    setup, p0 = cab_init(mock, "truth")
    u0 = setup.space.to_unconstrained(p0)
    return loss_function(setup, inp.problem, u_ref=u0), inp.data, u0


def test_residuals_are_the_loss_as_a_sum_of_squares(objective):
    obj, data, u0 = objective
    u = u0 + 0.01 * jnp.sin(jnp.arange(u0.size))
    r = obj.residuals(u, data)
    np.testing.assert_allclose(0.5 * float(jnp.sum(r**2)), float(obj(u, data)), rtol=1e-12)
    # their Jacobian is the gradient's: J^T r = grad
    g = jax.grad(obj)(u, data)
    jtr = jax.jacfwd(obj.residuals)(u, data).T @ r
    np.testing.assert_allclose(jtr, g, rtol=1e-8, atol=1e-8 * float(jnp.max(jnp.abs(g))))


def test_certificate_tells_a_minimum_from_a_saddle_and_a_slope():
    cert = Certificate(1.0, 0.01, 0.5, 2.0, 0.1)
    assert cert.positive_definite and cert.certified
    assert not Certificate(1.0, 0.01, -2e-3, 2.0, 0.1).certified  # saddle
    assert Certificate(1.0, 0.01, -1e-5, 2.0, 0.1).certified  # a soft direction, FD noise
    assert not Certificate(1.0, 0.5, 0.5, 2.0, 0.1).certified  # on a slope
    assert not Certificate(np.nan, 0.01, 0.5, 2.0, 0.1).certified


def test_certify_at_the_start_and_at_the_optimum(mock, objective):
    obj, data, u0 = objective
    start = certify(obj, data, u0)
    assert start.grad_norm > 1.0 and not start.certified  # the true CAB is not the optimum
    r = fit_cab(mock, images=mock.data[None], max_steps=400, certify=True)
    assert r.certified.shape == (1,) and r.hess_min.shape == (1,)
    assert bool(r.certified[0]) == (r.hess_min[0] > 0 and r.grad_norm[0] <= 0.1)
    assert r.certified[0] and r.converged[0]
    assert r.hess_min[0] <= r.hess_max[0]
    with pytest.raises(ValueError, match="t_mat must have shape"):
        certify(obj, data, u0, np.eye(3))


def test_autodiff_and_difference_hessians_agree_on_a_mock(objective):
    """On a mock (no ill-conditioned amplitude solve) the two Hessians of the certificate
    agree; the autodiff one is the default."""
    obj, data, u0 = objective
    u = u0 + 0.01 * jnp.cos(jnp.arange(u0.size))
    ad, fd = certify(obj, data, u), certify(obj, data, u, hessian="fd")
    assert ad.loss == fd.loss and ad.grad_norm == fd.grad_norm
    np.testing.assert_allclose(ad.hess_max, fd.hess_max, rtol=1e-4)
    np.testing.assert_allclose(ad.hess_min, fd.hess_min, rtol=1e-3, atol=1e-4)
    with pytest.raises(ValueError, match="hessian must be one of"):
        certify(obj, data, u, hessian="bfgs")


@pytest.mark.slow
def test_least_squares_solver_from_the_bfgs_optimum_certifies_it(mock):
    """LM started at BFGS's optimum converges and certifies; it may only lower the loss (BFGS
    stops where the Cauchy test is met, on a soft direction: 508.34 -> 508.14 on this mock,
    in 55 LM steps) and barely moves the flux ratios. From the truth the two solvers may end
    in different local optima of this multimodal loss (508.34 BFGS, 510.63 LM), which is why
    certificates and starts matter."""
    img = mock.data[None]
    bfgs = fit_cab(mock, images=img, max_steps=400)
    start = (bfgs.model, {k: v[0] for k, v in bfgs.params.items()})
    lm = fit_cab(mock, images=img, init=start, certify=True,
                 solver=LeastSquaresOptions(max_steps=300))
    assert lm.converged[0] and lm.certified[0] and bfgs.converged[0]
    assert lm.losses.min() <= bfgs.losses.min() + 1e-9 * abs(bfgs.losses.min())
    np.testing.assert_allclose(lm.log_flux_ratios, bfgs.log_flux_ratios, atol=0.05)


def test_solver_options_by_name():
    assert solver_options("bfgs", max_steps=3).max_steps == 3
    assert solver_options("dogleg").method == "dogleg"
    with pytest.raises(ValueError, match="solver must be one of"):
        solver_options("adam")
    with pytest.raises(ValueError, match="LeastSquaresOptions.method"):
        LeastSquaresOptions(method="bfgs")


def test_sis_variant_has_no_dtan_and_equals_sie_at_dtan_zero(mock):
    setup, p0 = cab_init(mock, "truth")
    sis, p_sis = setup.with_deflector("sis", p0)
    assert "dtan_lambda_tan" not in sis.space.slices()
    assert sis.space.size == setup.space.size - setup.n_images
    p_zero = {**p0, "dtan_lambda_tan": jnp.zeros(setup.n_images)}
    x, y = jnp.asarray(mock.truth.x_images) + 0.1, jnp.asarray(mock.truth.y_images) - 0.05
    a_sie = setup.lens(p_zero).lens.deflection(x, y)
    a_sis = sis.lens(p_sis).lens.deflection(x, y)
    np.testing.assert_allclose(np.asarray(a_sis), np.asarray(a_sie), atol=1e-13)
    r = fit_cab(mock, images=mock.data[None], max_steps=200, cab="sis")
    assert r.model.deflector == "sis" and "dtan_lambda_tan" not in r.params
    # a (CABModel, params) start keeps its deflector unless cab= says otherwise
    kept = fit_cab(mock, images=mock.data[None], init=(sis, p_sis), max_steps=200)
    assert kept.model.deflector == "sis"
    np.testing.assert_allclose(kept.per_realization, r.per_realization, atol=1e-10)
    with pytest.raises(ValueError, match="cab must be one of"):
        fit_cab(mock, images=mock.data[None], cab="nfw")


@pytest.mark.slow
def test_polish_finishes_what_bfgs_left_on_a_slope(mock):
    """1 BFGS step stops far from the optimum (not converged); the LM polish from there
    reaches a small gradient; a polish is a LeastSquaresOptions or nothing."""
    from jaxcab.fit.optimise import BFGSOptions

    img = mock.data[None]
    short = fit_cab(mock, images=img, solver=BFGSOptions(max_steps=1, restarts=0))
    polished = fit_cab(mock, images=img, solver=BFGSOptions(
        max_steps=1, restarts=0, polish=LeastSquaresOptions(max_steps=300)))
    assert not short.converged[0] and short.grad_norm[0] > 0.1
    assert polished.converged[0] and polished.grad_norm[0] <= 0.1
    assert polished.losses.min() < short.losses.min()
    with pytest.raises(TypeError, match="polish must be None or a LeastSquaresOptions"):
        BFGSOptions(polish="levenberg_marquardt")


def test_truth_profile_pins_the_flux_ratios_and_compares_losses(mock):
    """Pinned at the truth, the loss can only be >= the free optimum's (up to the solver);
    the flux ratios end at the truth; truth_profile refuses an Observation."""
    from jaxcab.fit.checks.truth_profile import truth_profile
    from jaxcab.observation import Observation

    img = mock.data[None]
    r = fit_cab(mock, images=img, max_steps=400)
    prof = truth_profile(mock, r, img, max_steps=60)
    assert prof.pin_rms < 1e-3
    assert prof.delta_loss > -1e-6 * abs(prof.loss_free)
    assert prof.verdict == "model prefers the bias"
    np.testing.assert_allclose(prof.errors_free,
                               mock.truth.log_flux_ratios - r.per_realization[0])
    with pytest.raises(TypeError, match="needs a Mock"):
        truth_profile(Observation.from_mock(mock), r, img)


def test_an_explicit_solver_keeps_its_max_steps():
    """fit_cab / fit_macromodel pass their own max_steps only when given, or when no solver
    object is (the calibration rows of one session ran at 300 steps for want of this)."""
    from jaxcab.fit.optimise import BFGSOptions, max_steps_option

    solver = BFGSOptions(max_steps=1000)
    assert max_steps_option(None, {"solver": solver}, 300) == {}
    assert max_steps_option(None, {}, 300) == {"max_steps": 300}
    assert max_steps_option(50, {"solver": solver}, 300) == {"max_steps": 50}
