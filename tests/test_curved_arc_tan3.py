"""CurvedArcTan3: CurvedArcSIE with free 2nd and 3rd tangential derivatives of lambda_tan."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcab import lensing
from jaxcab.mass.curved_arc import CurvedArcSIE
from jaxcab.mass.curved_arc_tan3 import CurvedArcTan3

SIE_NAMES = ["x0", "y0", "lambda_rad", "lambda_tan", "s_tan", "phi_tan", "dtan_lambda_tan",
             "alpha0_x", "alpha0_y"]
NAMES = [*SIE_NAMES, "d2tan_lambda_tan", "d3tan_lambda_tan"]

# (lambda_tan, s_tan, dtan_lambda_tan): minimum / saddle, both curvature signs, both dtan signs
CASES = [(3.0, 0.8, 0.6), (-2.5, 0.8, -0.4), (4.0, -1.1, 0.9), (-5.0, -0.5, -1.2)]


def _params(case, d2=0.0, d3=0.0):
    lam_tan, s_tan, dtan = case
    return dict(x0=0.3, y0=-0.7, lambda_rad=1.1, lambda_tan=lam_tan, s_tan=s_tan, phi_tan=0.7,
                dtan_lambda_tan=dtan, d2tan_lambda_tan=d2, d3tan_lambda_tan=d3, alpha0_x=0.1,
                alpha0_y=-0.2)


def _sie(p):
    return CurvedArcSIE(**{k: p[k] for k in SIE_NAMES})


def _points(p, n=12, r=0.6, seed=0):
    rng = np.random.default_rng(seed)
    return p["x0"] + rng.uniform(-r, r, n), p["y0"] + rng.uniform(-r, r, n)


def _centre(p):
    """theta_c and e_r0 = (theta0 - theta_c) R0^-1 (= sgn(s_tan) e_rad)."""
    sig = np.sign(p["s_tan"])
    e_r0 = sig * np.array([np.sin(p["phi_tan"]), -np.cos(p["phi_tan"])])
    return np.array([p["x0"], p["y0"]]) - e_r0 / abs(p["s_tan"]), e_r0


def _jacobian(model, x, y):
    def alpha(q):
        return jnp.stack(model.deflection(q[0], q[1]))

    return jnp.eye(2) - jax.jacfwd(alpha)(jnp.stack([x, y]))


@eqx.filter_jit
def _lambda_tan_derivatives(model, cx, cy, r0, sig, u0):
    """lambda_tan and its first three derivatives in t along the circle about theta_c through
    theta0 (t the arc length from theta0, increasing along e_tan(theta0)); the tangential
    eigenvector is e_u there. Jitted once for every model of one type."""

    def lam(t):
        u = u0 + sig * t / r0
        e_u = jnp.stack([-jnp.sin(u), jnp.cos(u)])
        a = _jacobian(model, cx + r0 * jnp.cos(u), cy + r0 * jnp.sin(u))
        return 1.0 / (e_u @ a @ e_u)

    d1 = jax.jacfwd(lam)
    d2 = jax.jacfwd(d1)
    d3 = jax.jacfwd(d2)
    t0 = jnp.zeros(())
    return jnp.stack([lam(t0), d1(t0), d2(t0), d3(t0)])


def _on_circle(model, p):
    (cx, cy), e_r0 = _centre(p)
    geometry = (cx, cy, 1.0 / abs(p["s_tan"]), np.sign(p["s_tan"]), np.arctan2(e_r0[1], e_r0[0]))
    return np.asarray(_lambda_tan_derivatives(model, *(jnp.asarray(g) for g in geometry)))


def _canonical(c):
    """(lambda_rad, lambda_tan, phi_tan, s_tan, dtan) with s_tan > 0 (both eigenvectors flip)."""
    flip = np.sign(c[3])
    return np.array(
        [c[0], c[1], np.angle(np.exp(1j * (c[2] + (flip < 0) * np.pi))), flip * c[3], flip * c[4]]
    )


@pytest.mark.parametrize("case", CASES)
def test_zero_excess_is_curved_arc_sie(case):
    p = _params(case)
    model, sie = CurvedArcTan3(**p), _sie(p)
    x, y = _points(p)
    np.testing.assert_allclose(model.deflection(x, y), sie.deflection(x, y), rtol=0, atol=1e-14)
    np.testing.assert_allclose(model.potential(x, y), sie.potential(x, y), rtol=0, atol=1e-14)


@pytest.mark.parametrize("case", CASES)
def test_quantities_at_theta0_are_the_fields(case):
    p = _params(case, d2=0.9, d3=-1.3)
    model = CurvedArcTan3(**p)
    np.testing.assert_allclose(model.deflection(p["x0"], p["y0"]),
                               [p["alpha0_x"], p["alpha0_y"]], rtol=0, atol=1e-14)
    c = lensing.curved_arc_quantities(model, p["x0"], p["y0"])
    want = [p["lambda_rad"], p["lambda_tan"], p["phi_tan"], p["s_tan"], p["dtan_lambda_tan"]]
    np.testing.assert_allclose(_canonical(np.array(c)), _canonical(np.array(want)), atol=1e-9)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("d2, d3", [(0.9, 0.0), (0.0, -1.3), (-0.7, 2.1)])
def test_excess_derivatives_along_the_arc(case, d2, d3):
    """d2, d3 are the excess over CurvedArcSIE of d²/dt², d³/dt³ of lambda_tan (with the cross
    term of dtan_lambda_tan != 0); the first derivative is dtan_lambda_tan for both."""
    p = _params(case, d2, d3)
    got, sie = _on_circle(CurvedArcTan3(**p), p), _on_circle(_sie(p), p)
    np.testing.assert_allclose(got[:2], [p["lambda_tan"], p["dtan_lambda_tan"]], rtol=1e-9)
    np.testing.assert_allclose(got[:2] - sie[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(got[2:] - sie[2:], [d2, d3], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("case", CASES[:2])
def test_eigenvectors_stay_radial_tangential(case):
    """Isothermal about theta_c: A = diag(1, .) / lambda_rad in the polar basis, off theta0."""
    p = _params(case, d2=0.9, d3=-1.3)
    model = CurvedArcTan3(**p)
    (cx, cy), _ = _centre(p)
    for x, y in zip(*_points(p, n=5, r=0.8, seed=1), strict=True):
        d = np.array([x - cx, y - cy])
        e_r = d / np.linalg.norm(d)
        e_u = np.array([-e_r[1], e_r[0]])
        a = np.asarray(_jacobian(model, jnp.asarray(x), jnp.asarray(y)))
        np.testing.assert_allclose(e_r @ a @ e_r, 1.0 / p["lambda_rad"], rtol=1e-12)
        np.testing.assert_allclose([e_r @ a @ e_u, e_u @ a @ e_r], 0.0, atol=1e-12)


def _scalar(d):
    model = CurvedArcTan3(**{k: d[k] for k in NAMES})
    ax, ay = model.deflection(d["x"], d["y"])
    return jnp.sum(jnp.sin(ax) + ay**2)


@pytest.mark.parametrize("case", [CASES[0], CASES[3]])
def test_gradients_vs_finite_differences(case):
    p = _params(case, d2=0.9, d3=-1.3)
    x, y = _points(p, n=6)
    d = {k: jnp.asarray(v) for k, v in p.items()} | {"x": jnp.asarray(x), "y": jnp.asarray(y)}
    grads = jax.grad(_scalar)(d)
    h = 1e-6
    for name in NAMES:
        fd = (_scalar(dict(d, **{name: d[name] + h})) - _scalar(dict(d, **{name: d[name] - h})))
        np.testing.assert_allclose(grads[name], fd / (2 * h), rtol=1e-6, atol=1e-8, err_msg=name)


def test_finite_at_centre_of_curvature():
    p = _params(CASES[0], d2=0.9, d3=-1.3)
    (cx, cy), _ = _centre(p)
    d = {k: jnp.asarray(v) for k, v in p.items()} | {"x": jnp.asarray(cx), "y": jnp.asarray(cy)}
    assert np.isfinite(float(_scalar(d)))
    assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(jax.grad(_scalar)(d)))


@pytest.mark.parametrize("case", CASES)
def test_potential_gradient_is_deflection(case):
    p = _params(case, d2=0.9, d3=-1.3)
    model = CurvedArcTan3(**p)
    x, y = _points(p)
    gx, gy = jax.vmap(jax.grad(lambda a, b: model.potential(a, b), argnums=(0, 1)))(
        jnp.asarray(x), jnp.asarray(y))
    np.testing.assert_allclose(np.stack([gx, gy]), np.stack(model.deflection(x, y)),
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["d2tan_lambda_tan", "d3tan_lambda_tan", "dtan_lambda_tan"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_bad_input(name, bad):
    with pytest.raises(ValueError, match=name):
        CurvedArcTan3(**dict(_params(CASES[0]), **{name: bad}))


@pytest.mark.parametrize("name", ["lambda_rad", "lambda_tan", "s_tan"])
def test_bad_input_zero(name):
    with pytest.raises(ValueError, match=name):
        CurvedArcTan3(**dict(_params(CASES[0]), **{name: 0.0}))


# --- the CAB fit's "tan3" variant ---

TAN = ("dtan_lambda_tan", "d2tan_lambda_tan", "d3tan_lambda_tan")


def test_cab_model_space_and_round_trips():
    from jaxcab.fit.setups import CABModel

    sie = CABModel.from_signs([1.0] * 4, [3.0, -2.0, 4.0, -5.0], [0.8] * 4)
    tan3 = CABModel.from_signs([1.0] * 4, [3.0, -2.0, 4.0, -5.0], [0.8] * 4, deflector="tan3")
    sl = tan3.space.slices()
    for name in TAN:
        assert sl[name].stop - sl[name].start == 4, name
    assert tan3.space.size == sie.space.size + 8
    assert "d2tan_lambda_tan" not in sie.space.slices()
    p_sie = {"dtan_lambda_tan": jnp.ones(4), "lambda_rad": jnp.ones(4)}
    m, p = sie.with_deflector("tan3", p_sie)
    assert m.deflector == "tan3" and set(TAN) <= set(p)
    np.testing.assert_array_equal(p["dtan_lambda_tan"], 1.0)
    np.testing.assert_array_equal(p["d2tan_lambda_tan"], 0.0)
    back, p_back = m.with_deflector("sie", dict(p, d2tan_lambda_tan=jnp.ones(4)))
    assert back == sie and set(p_back) == set(p_sie)
    sis, p_sis = m.with_deflector("sis", p)
    assert sis.deflector == "sis" and not set(TAN) & set(p_sis)
    m2, p2 = sis.with_deflector("tan3", p_sis)
    assert m2 == tan3 and all(np.all(p2[n] == 0.0) for n in TAN)


def test_cab_tan3_lens_equals_sie_at_zero():
    from jaxcab.fit.fisher import cab_scaling_direction
    from jaxcab.fit.setups import CABModel

    lam_tan = np.array([3.0, -2.0, 4.0, -5.0])
    sie = CABModel.from_signs([1.1] * 4, lam_tan, [0.8, 0.8, -0.7, 0.9], (0.05, -0.02))
    p0 = dict(ps_x=jnp.array([1.0, -1.1, 0.2, -0.1]), ps_y=jnp.array([0.1, 0.0, 1.2, -1.0]),
              lambda_rad=jnp.full(4, 1.1), lambda_tan=jnp.asarray(lam_tan),
              s_tan=jnp.array([0.8, 0.8, -0.7, 0.9]), phi_tan=jnp.array([1.6, -1.5, 3.1, 0.1]),
              dtan_lambda_tan=jnp.array([0.5, -0.3, 0.2, 0.0]))
    tan3, p3 = sie.with_deflector("tan3", p0)
    x = p0["ps_x"][:, None] + jnp.linspace(-0.3, 0.3, 5)
    y = p0["ps_y"][:, None] - jnp.linspace(-0.2, 0.25, 5)
    (a_sie, a_tan3) = (jax.vmap(lambda lens, a, b: jnp.stack(lens.deflection(a, b)))(
        m.lens(p).lens, x, y) for m, p in ((sie, p0), (tan3, p3)))
    np.testing.assert_allclose(np.asarray(a_tan3), np.asarray(a_sie), rtol=0, atol=1e-14)
    p3 = dict(p3, d2tan_lambda_tan=jnp.full(4, 0.3), d3tan_lambda_tan=jnp.full(4, -0.2))
    a_x = jax.vmap(lambda lens, a, b: jnp.stack(lens.deflection(a, b)))(tan3.lens(p3).lens, x, y)
    assert not np.allclose(np.asarray(a_x), np.asarray(a_sie))
    # the source-plane scaling moves the new derivatives like lambda_tan: exact invariance
    c = 1.3
    scaled = dict(p3, **{n: c * p3[n] for n in ("lambda_rad", "lambda_tan", *TAN)})
    a_c = jax.vmap(lambda lens, a, b: jnp.stack(lens.deflection(a, b)))(
        tan3.lens(scaled).lens, x, y)
    beta = [np.asarray(jnp.stack([x, y], axis=1) - a - sie.quasar_source[:, None])
            for a in (a_x, a_c)]
    np.testing.assert_allclose(c * beta[1], beta[0], rtol=0, atol=1e-13)
    t = cab_scaling_direction(tan3, {**p3, "R_sersic": 0.1, "beta_shapelets": 0.05,
                                     "source_center": jnp.zeros(2)})
    sl = tan3.space.slices()
    np.testing.assert_array_equal(t[sl["d2tan_lambda_tan"]], 0.3)
    np.testing.assert_array_equal(t[sl["d3tan_lambda_tan"]], -0.2)


@pytest.mark.slow
def test_fit_cab_tan3_smoke(mock):
    from jaxcab.fit import fit_cab

    r = fit_cab(mock, images=mock.data[None], max_steps=5, cab="tan3")
    assert r.model.deflector == "tan3"
    assert np.all(np.isfinite(r.per_realization))
    for name in TAN:
        assert np.all(np.isfinite(r.params[name])), name


def test_tan3_accepted_by_campaign_specs():
    from jaxcab.campaign import parse_spec
    from jaxcab.campaign.calibrate import calibration_spec

    spec = parse_spec(calibration_spec("baseline", 2, 0, cab="tan3"))
    assert spec.tasks[0].fit["cab_deflector"] == "tan3"


def test_no_lenstronomy_export():
    from jaxcab.io.lenstronomy import lens_to_lenstronomy

    with pytest.raises(ValueError, match="CurvedArcTan3 has no lenstronomy profile"):
        lens_to_lenstronomy(CurvedArcTan3(**_params(CASES[0], d2=0.9)))
