"""Priors on physical quantities and the satellite SIS of the macromodel set-up (real lenses:
a published model's slope / axis-ratio priors, PSJ1606's satellite with its light)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.optimise import loss_function
from jaxcab.fit.priors import BOUND_WIDTH, GaussianPrior, as_priors
from jaxcab.fit.setups import MacroModel, macro_params, source_params
from jaxcab.lensing import ray_shoot
from jaxcab.likelihood.positions import ImagePositions
from jaxcab.mass.sis import SIS

SAT = {"satellite_theta_E": jnp.asarray(0.1), "satellite_center": jnp.array([0.4, -1.3]),
       "satellite_light_R_sersic": jnp.asarray(0.12),
       "satellite_light_n_sersic": jnp.asarray(3.0)}


def _params(mock, multipoles=False):
    t = mock.truth
    s = t.source
    src = source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                        0.5 * s.R_sersic)
    return macro_params(t.lens_params, src, t.x_images, t.y_images, multipoles=multipoles)


def _loss(mock, setup, params):
    inp = fit_inputs(mock)
    u = setup.space.to_unconstrained(params)
    obj = loss_function(setup, inp.problem, positions=ImagePositions(0.005), u_ref=u)
    return float(obj(u, inp.data)), obj, u, inp.data


def test_gaussian_prior_adds_its_exact_term_to_the_loss_and_residuals(mock):
    params = _params(mock)
    base = MacroModel(n_max=2)
    priors = (GaussianPrior("gamma", 2.1, 0.1), GaussianPrior("q", 0.6, 0.2, 0.45, 0.999))
    with_p = dataclasses.replace(base, priors=priors)
    l0, *_ = _loss(mock, base, params)
    l1, obj, u, data = _loss(mock, with_p, params)
    q = mock.truth.lens_params.macro.q
    gamma = float(params["t"]) + 1.0
    expect = 0.5 * (((gamma - 2.1) / 0.1) ** 2 + ((q - 0.6) / 0.2) ** 2)
    assert 0.45 < q < 0.999  # inside the bounds: no wall
    assert l1 - l0 == pytest.approx(expect, rel=1e-9, abs=1e-9)
    # the least-squares form carries the same terms: loss = 0.5 |r|^2
    r = obj.residuals(u, data)
    assert 0.5 * float(jnp.sum(r**2)) == pytest.approx(l1, rel=1e-9)


def test_multipole_priors_read_the_amplitudes(mock):
    params = _params(mock, multipoles=True)
    params["multipole_4"] = jnp.array([0.006, -0.008])  # a4 = 0.01
    setup = MacroModel(multipoles=True, priors=(GaussianPrior("a4", 0.0, 0.01),
                                                GaussianPrior("a1", 0.002, 0.01)))
    r = np.asarray(setup.prior_residuals(params))
    a1 = float(jnp.hypot(*params["multipole_1"]))
    np.testing.assert_allclose(r, [1.0, 0.0, (a1 - 0.002) / 0.01, 0.0], atol=1e-12)
    # finite gradient at a vanishing amplitude
    g = jax.grad(lambda c: jnp.sum(setup.prior_residuals({**params, "multipole_4": c}) ** 2))
    assert np.all(np.isfinite(np.asarray(g(jnp.zeros(2)))))


def test_truncation_wall_is_zero_inside_and_quadratic_outside():
    p = GaussianPrior("q", 0.6, 0.2, 0.45, 0.999)
    e = {"e_lens": None}
    for q, wall in ((0.5, 0.0), (0.44, 0.01), (0.40, 0.05)):
        # q from e = (1 - q) / (1 + q) along e1 (phi = 0)
        e["e_lens"] = jnp.array([(1 - q) / (1 + q), 0.0])
        r = np.asarray(p.residuals(e))
        assert r[0] == pytest.approx((q - 0.6) / 0.2, abs=1e-12)
        assert r[1] == pytest.approx(wall / BOUND_WIDTH, abs=1e-9)
    g = jax.grad(lambda v: 0.5 * jnp.sum(p.residuals({"e_lens": jnp.array([v, 0.0])}) ** 2))
    q_lo = 0.45
    e_lo = (1 - q_lo) / (1 + q_lo)
    # the gradient is continuous across the bound (the wall starts with zero slope)
    assert float(g(e_lo - 1e-12)) == pytest.approx(float(g(e_lo + 1e-12)), rel=1e-5)


def test_prior_inputs_are_checked():
    with pytest.raises(ValueError, match="quantity must be one of"):
        GaussianPrior("slope", 2.0, 0.1)
    with pytest.raises(ValueError, match="sigma"):
        GaussianPrior("gamma", 2.0, 0.0)
    with pytest.raises(ValueError, match="lower < upper"):
        GaussianPrior("q", 0.5, 0.1, 0.9, 0.2)
    with pytest.raises(TypeError, match="mean must be a number"):
        GaussianPrior("gamma", "2", 0.1)
    with pytest.raises(TypeError, match="sequence of GaussianPrior"):
        as_priors(GaussianPrior("gamma", 2.0, 0.1))
    assert as_priors([("gamma", 2.0, 0.1), {"quantity": "q", "mean": 0.5, "sigma": 0.2}]) == (
        GaussianPrior("gamma", 2.0, 0.1), GaussianPrior("q", 0.5, 0.2))
    # a prior on a parameter the set-up lacks
    with pytest.raises(ValueError, match="satellite_theta_E"):
        MacroModel(priors=(GaussianPrior("satellite_theta_E", 0.15, 0.1),))
    with pytest.raises(ValueError, match="multipole_1"):
        MacroModel(priors=(GaussianPrior("a1", 0.0, 0.01),))
    with pytest.raises(ValueError, match="needs satellite=True"):
        MacroModel(satellite_light=True)
    assert math.isinf(GaussianPrior("gamma", 2.0, 0.1).upper)


def test_satellite_sis_adds_to_the_lens_and_its_light_to_the_linear_solve(mock):
    params = {**_params(mock), **SAT}
    setup = MacroModel(n_max=2, satellite=True, satellite_light=True)
    plain = MacroModel(n_max=2)
    x = jnp.linspace(-1.5, 1.5, 7)
    y = jnp.linspace(1.2, -1.0, 7)
    bx, by = ray_shoot(setup.lens(params), x, y)
    bx0, by0 = ray_shoot(plain.lens(params), x, y)
    ax, ay = SIS(0.1, 0.4, -1.3).deflection(x, y)
    np.testing.assert_allclose(bx0 - bx, ax, atol=1e-13)
    np.testing.assert_allclose(by0 - by, ay, atol=1e-13)
    _, light, _ = setup.build(params)
    _, light0, _ = plain.build(params)
    assert light.n_linear == light0.n_linear + 1  # the satellite's Sérsic amplitude
    # one more linear amplitude never raises the loss (the same parameters otherwise)
    l_sat, *_ = _loss(mock, setup, params)
    only_mass = MacroModel(n_max=2, satellite=True)
    l_mass, *_ = _loss(mock, only_mass, {k: v for k, v in params.items()
                                         if not k.startswith("satellite_light")})
    assert l_sat <= l_mass + 1e-9
    # the prior on the satellite reads its parameters
    pr = dataclasses.replace(setup, priors=(GaussianPrior("satellite_x", 0.3, 0.05),
                                            GaussianPrior("satellite_theta_E", 0.15, 0.1)))
    l_pr, *_ = _loss(mock, pr, params)
    expect = 0.5 * (((0.4 - 0.3) / 0.05) ** 2 + ((0.1 - 0.15) / 0.1) ** 2)
    assert l_pr - l_sat == pytest.approx(expect, rel=1e-9)


def test_cab_from_a_satellite_fit_inherits_the_satellite_light(mock):
    from jaxcab.fit._init import cab_init
    from jaxcab.fit.results import FitResult

    setup = MacroModel(n_max=2, satellite=True, satellite_light=True)
    params = {k: np.asarray(v) for k, v in {**_params(mock), **SAT}.items()}
    mu = np.asarray(setup.magnifications(params))
    fit = FitResult(model=setup, params=params, derived={}, magnifications=mu,
                    log_flux_ratios=np.zeros(6), loss=0.0, converged=True,
                    start_losses=np.zeros(1), start_converged=np.ones(1, bool),
                    start_steps=np.zeros(1), loss_start=0.0, compile_s=0.0, run_s=0.0)
    model, p = cab_init(mock, fit)
    assert model.satellite_light and model.n_lens_light == 0
    np.testing.assert_allclose(p["satellite_center"], SAT["satellite_center"])
    assert "satellite_theta_E" not in p  # the CAB absorbs the satellite's mass
    model.space.validate(p)
    _, light, _ = model.build({k: jnp.asarray(v) for k, v in p.items()})
    assert light.lens_light.n_linear == 1


@pytest.mark.slow
def test_fit_macromodel_with_a_satellite_and_priors_reports_them(mock, tmp_path):
    """A short fit (not converged on purpose: 5 steps) carries the satellite through the
    search and the result; the CAB started from it inherits the satellite's light."""
    from jaxcab.fit._init import cab_init
    from jaxcab.fit.storage import load_result, save_result

    sat = {"theta_E": 0.05, "center_x": 0.4, "center_y": -1.3, "R_sersic": 0.1,
           "n_sersic": 2.0}
    fit = jaxcab.fit_macromodel(mock, n_starts=1, n_candidates=4, max_steps=5, polish=False,
                                n_max=1, satellite=sat,
                                priors=[("gamma", 2.0, 0.1), ("satellite_x", 0.4, 0.05)])
    assert fit.model.satellite and fit.model.satellite_light
    assert {"satellite_theta_E", "satellite_x", "satellite_y"} <= set(fit.derived)
    assert fit.model.priors[0] == GaussianPrior("gamma", 2.0, 0.1)
    assert np.isfinite(fit.loss)
    save_result(tmp_path / "fit.npz", fit)
    back, _, _ = load_result(tmp_path / "fit.npz")
    assert back.model == fit.model  # satellite, its light and the priors round-trip
    model, params = cab_init(mock, fit)
    assert model.satellite_light
    np.testing.assert_allclose(params["satellite_center"], fit.params["satellite_center"])
    assert "satellite_theta_E" not in params  # the CAB absorbs the satellite's mass
    model.space.validate(params)
    with pytest.raises(ValueError, match="missing"):
        jaxcab.fit_macromodel(mock, satellite={"theta_E": 0.1})
    with pytest.raises(TypeError, match="satellite must be a dict"):
        jaxcab.fit_macromodel(mock, satellite=0.1)
