"""CAB deflectors and the CAB quantities of any lens (paper §2.3)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LensModel.lens_model_extensions import LensModelExtensions
from lenstronomy.LensModel.Profiles.curved_arc_tan_diff import CurvedArcTanDiff
from lenstronomy.Util.param_util import ellipticity2phi_q, phi_q2_ellipticity

from jaxcab import lensing
from jaxcab.lensing import cab_from_lens
from jaxcab.mass.base import StackedLens, stack
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.shear import Shear
from jaxcab.mass.sie import SIE, sie_deflection_rotated

LT_SIS = LensModel(["CURVED_ARC_SIS_MST"])
LT_SIE = LensModel(["CURVED_ARC_TAN_DIFF"])


def _jitted(fun):
    """jit once (eager vmap(jacfwd) re-traces on every call); coordinates as arrays, since
    filter_jit would treat Python floats as static and recompile for every value."""
    compiled = eqx.filter_jit(fun)
    return lambda lens, x, y: compiled(lens, jnp.asarray(x, float), jnp.asarray(y, float))


HESS = _jitted(lensing.hessian)
RAY = _jitted(lensing.ray_shoot)
MAG = _jitted(lensing.magnification)
NAMES = ["x0", "y0", "lambda_rad", "lambda_tan", "s_tan", "phi_tan", "dtan_lambda_tan"]


def _draw(rng, s_sign=1.0, saddle=False, dtan=None):
    lam_rad = rng.uniform(0.7, 1.4)
    lam_tan = -rng.uniform(1.5, 8.0) if saddle else rng.uniform(1.5, 8.0)
    return dict(
        x0=rng.uniform(-1.5, 1.5),
        y0=rng.uniform(-1.5, 1.5),
        lambda_rad=lam_rad,
        lambda_tan=lam_tan,
        s_tan=s_sign * rng.uniform(0.4, 1.5),
        phi_tan=rng.uniform(-np.pi, np.pi),
        dtan_lambda_tan=rng.uniform(-1.0, 1.0) * abs(lam_tan) if dtan is None else dtan,
        alpha0_x=0.0,
        alpha0_y=0.0,
    )


def _lt_kwargs(p, tan_diff=True):
    s = np.sign(p["s_tan"])
    kw = dict(
        tangential_stretch=p["lambda_tan"],
        radial_stretch=p["lambda_rad"],
        curvature=abs(p["s_tan"]),
        direction=p["phi_tan"] - s * np.pi / 2,
        center_x=p["x0"],
        center_y=p["y0"],
    )
    if tan_diff:
        kw["dtan_dtan"] = s * p["dtan_lambda_tan"] / p["lambda_tan"]
    return kw


def _sis(p):
    return CurvedArcSIS(**{k: v for k, v in p.items() if k != "dtan_lambda_tan"})


def _points(rng, p, n=30, r=0.6):
    return p["x0"] + rng.uniform(-r, r, n), p["y0"] + rng.uniform(-r, r, n)


def _lens():
    return SIE(1.2, 0.7, 0.4, 0.03, -0.02) + Shear(0.05, 1.1)


def _lt_lens():
    e1, e2 = phi_q2_ellipticity(0.4, 0.7)
    g = 0.05
    # EPL(gamma = 2) = SIE with an analytic Hessian (lenstronomy's SIE one is finite differences,
    # too noisy for the further finite differences of curved_arc_estimate)
    return LensModel(["EPL", "SHEAR"]), [
        dict(theta_E=1.2, gamma=2.0, e1=e1, e2=e2, center_x=0.03, center_y=-0.02),
        dict(gamma1=g * np.cos(2.2), gamma2=g * np.sin(2.2)),
    ]


# image-plane points around the lens (minima and saddles, away from critical curves)
POINTS = [(1.1, 0.5), (-0.3, -1.2), (-1.3, 0.4), (0.5, 1.4), (1.6, -0.9)]


@pytest.mark.parametrize("s_sign", [1.0, -1.0])
@pytest.mark.parametrize("saddle", [False, True])
def test_sis_vs_lenstronomy(rng, s_sign, saddle):
    p = _draw(rng, s_sign, saddle)
    x, y = _points(rng, p)
    model = _sis(p)
    kw = [_lt_kwargs(p, tan_diff=False)]
    # lenstronomy's SIS + convergence sheet is analytic, Hessian included
    np.testing.assert_allclose(model.deflection(x, y), LT_SIS.alpha(x, y, kw), atol=1e-12)
    np.testing.assert_allclose(model.potential(x, y), LT_SIS.potential(x, y, kw), atol=1e-12)
    np.testing.assert_allclose(
        np.array(HESS(model, x, y)), np.array(LT_SIS.hessian(x, y, kw)), atol=1e-10
    )


@pytest.mark.parametrize("s_sign", [1.0, -1.0])
@pytest.mark.parametrize("saddle", [False, True])
def test_sie_vs_lenstronomy(rng, s_sign, saddle):
    p = _draw(rng, s_sign, saddle)
    x, y = _points(rng, p)
    model = CurvedArcSIE(**p)
    kw = [_lt_kwargs(p)]
    # lenstronomy's SIE is an NIE with a 1e-10 core: 1e-8; its Hessian is finite differences
    np.testing.assert_allclose(model.deflection(x, y), LT_SIE.alpha(x, y, kw), atol=1e-8)
    np.testing.assert_allclose(model.potential(x, y), LT_SIE.potential(x, y, kw), atol=1e-8)
    h_lt = np.array(LT_SIE.hessian(x, y, kw))
    np.testing.assert_allclose(
        np.array(HESS(model, x, y)), h_lt, rtol=1e-4, atol=1e-4 * np.abs(h_lt).max()
    )
    # the SIE parameters themselves (lenstronomy's stretch2sie_mst)
    theta_e, e1, e2, _, cx, cy = CurvedArcTanDiff.stretch2sie_mst(**kw[0])
    te, q, phi, mcx, mcy = model.sie_parameters()
    phi_lt, q_lt = ellipticity2phi_q(e1, e2)
    np.testing.assert_allclose([te, q, mcx, mcy], [theta_e, q_lt, cx, cy], rtol=1e-12, atol=1e-12)
    assert abs(np.sin(phi - phi_lt)) < 1e-10  # same major axis (mod pi)


def test_sie_at_zero_dtan_is_sis(rng):
    p = _draw(rng, dtan=0.0)
    x, y = _points(rng, p)
    np.testing.assert_allclose(
        CurvedArcSIE(**p).deflection(x, y), LT_SIS.alpha(x, y, [_lt_kwargs(p, False)]), atol=1e-13
    )
    np.testing.assert_allclose(
        CurvedArcSIE(**p).potential(x, y), _sis(p).potential(x, y), atol=1e-13
    )


def _as_jnp(p):
    return {k: jnp.float64(v) for k, v in p.items()}


def _scalar_sie(d):
    model = CurvedArcSIE(**{k: d[k] for k in NAMES}, alpha0_x=d["alpha0_x"], alpha0_y=d["alpha0_y"])
    ax, ay = model.deflection(d["x"], d["y"])
    return 0.7 * ax - 1.3 * ay + model.potential(d["x"], d["y"])


def _scalar_sis(d):
    names = [n for n in NAMES if n != "dtan_lambda_tan"]
    model = CurvedArcSIS(**{k: d[k] for k in names}, alpha0_x=d["alpha0_x"], alpha0_y=d["alpha0_y"])
    ax, ay = model.deflection(d["x"], d["y"])
    return 0.7 * ax - 1.3 * ay + model.potential(d["x"], d["y"])


def _fd_check(fun, params, names, h=1e-6, rtol=1e-6, atol=1e-8):
    grads = jax.grad(fun)(params)
    for name in names:
        up = dict(params, **{name: params[name] + h})
        dn = dict(params, **{name: params[name] - h})
        fd = (fun(up) - fun(dn)) / (2 * h)
        np.testing.assert_allclose(grads[name], fd, rtol=rtol, atol=atol, err_msg=name)


@pytest.mark.parametrize("dtan", [None, 0.0])
@pytest.mark.parametrize("saddle", [False, True])
def test_gradients_vs_finite_differences(rng, dtan, saddle):
    p = _draw(rng, rng.choice([-1.0, 1.0]), saddle, dtan)
    p.update(alpha0_x=0.1, alpha0_y=-0.2, x=p["x0"] + 0.3, y=p["y0"] - 0.2)
    p = _as_jnp(p)
    names = NAMES + ["alpha0_x", "alpha0_y", "x", "y"]
    # at dtan = 0 the central difference straddles both signs of the ellipticity
    _fd_check(_scalar_sie, p, names)
    _fd_check(_scalar_sis, p, [n for n in names if n != "dtan_lambda_tan"])


def test_smooth_through_zero_dtan(rng):
    p = _as_jnp(_draw(rng, dtan=0.0))
    p.update(x=p["x0"] + 0.4, y=p["y0"] + 0.1)

    def f(d):
        return CurvedArcSIE(**{k: d[k] for k in NAMES}).deflection(d["x"], d["y"])[0]

    g0 = jax.grad(f)(p)["dtan_lambda_tan"]
    for h in (1e-9, 1e-6, 1e-4):
        up, dn = dict(p, dtan_lambda_tan=h), dict(p, dtan_lambda_tan=-h)
        # value continuous, slope the same on both sides (the sgn() is analytic here)
        if h >= 1e-6:  # below, the difference quotient is round-off
            np.testing.assert_allclose((f(up) - f(dn)) / (2 * h), g0, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(jax.grad(f)(up)["dtan_lambda_tan"], g0, rtol=1e-3, atol=1e-9)
        np.testing.assert_allclose(jax.grad(f)(dn)["dtan_lambda_tan"], g0, rtol=1e-3, atol=1e-9)


def test_finite_at_centre_of_curvature(rng):
    p = _as_jnp(_draw(rng))
    _, _, _, cx, cy = CurvedArcSIE(**p).sie_parameters()
    d = dict(p, x=cx, y=cy)
    for fun in (_scalar_sie, _scalar_sis):
        assert np.isfinite(fun(d))
        assert all(np.isfinite(v) for v in jax.tree.leaves(jax.grad(fun)(d)))




def _model(d):
    return CurvedArcSIE(**{k: d[k] for k in NAMES}, alpha0_x=d["alpha0_x"], alpha0_y=d["alpha0_y"])


def _reference_deflection(d):
    """CurvedArcSIE's deflection by the module docstring's formula, differentiated by autodiff
    through ``sie_deflection_rotated`` (the SIE's own JVP), not by the model's closed form."""
    m = _model(d)
    eps = m.epsilon
    b = (1.0 - m.lambda_rad / m.lambda_tan) / jnp.abs(m.s_tan) / jnp.sqrt(1.0 + eps)
    c, s = jnp.cos(m.phi_tan + jnp.pi / 4), jnp.sin(m.phi_tan + jnp.pi / 4)
    ox, oy = jnp.sin(m.phi_tan) / m.s_tan, -jnp.cos(m.phi_tan) / m.s_tan  # theta0 - theta_c

    def sie(u, v):
        a1, a2 = sie_deflection_rotated(c * u + s * v, -s * u + c * v, b, (1 - eps) / (1 + eps))
        return c * a1 - s * a2, s * a1 + c * a2

    (ax, ay), (a0x, a0y) = sie(d["x"] - (m.x0 - ox), d["y"] - (m.y0 - oy)), sie(ox, oy)
    inv = 1.0 / m.lambda_rad
    return (
        inv * (ax - a0x) + (1 - inv) * (d["x"] - m.x0) + m.alpha0_x,
        inv * (ay - a0y) + (1 - inv) * (d["y"] - m.y0) + m.alpha0_y,
    )


def _functional(deflection):
    def f(d, w):
        ax, ay = deflection(d)
        return jnp.sum(w[0] * ax + w[1] * ay)

    return f


def _derivatives(deflection):
    """jitted (value, grad in everything, a JVP, lensing Hessian) of d -> sum(w . deflection)."""
    f = _functional(deflection)

    def run(d, w, t):
        alpha = jax.jacfwd(lambda v: jnp.stack(deflection(d | dict(x=v[0], y=v[1]))))
        lens_h = jax.vmap(alpha)(jnp.stack([d["x"], d["y"]], axis=-1))  # [n, i, j]: da_i/dx_j
        jvp = jax.jvp(lambda e: f(e, w), (d,), (t,))[1]
        return deflection(d), jax.grad(f)(d, w), jvp, lens_h

    return jax.jit(run)


def _field_hessian(deflection, d, w):
    """Forward-over-reverse Hessian of sum(w . deflection) in the fields, eager (compiling it
    takes far longer than running it on a few points)."""
    f = _functional(deflection)
    fields = {k: v for k, v in d.items() if k not in ("x", "y")}
    return jax.hessian(lambda g: f(d | g, w))(fields)


def _model_deflection(d):
    return _model(d).deflection(d["x"], d["y"])


MODEL_DERIVATIVES = _derivatives(_model_deflection)
REFERENCE_DERIVATIVES = _derivatives(_reference_deflection)

# s = 1 - q² of the SIE on both sides of its series switches (sie._S_SERIES = 1e-3 for the
# deflection, sie._S_SERIES_DS = 0.05 for its q-derivative), generic values, and the limits
REGIMES = [1e-3 * (1 + f) for f in (-1e-3, 1e-3)] + [0.05 * (1 + f) for f in (-2e-3, 2e-3)]
REGIMES = REGIMES + [-v for v in REGIMES] + [0.7, -0.9, 0.0, "clipped", "lambda_tan=lambda_rad"]


def _regime(rng, which, saddle):
    p = _draw(rng, rng.choice([-1.0, 1.0]), saddle)
    p.update(alpha0_x=0.1, alpha0_y=-0.2)
    if which == "lambda_tan=lambda_rad":  # no SIE (theta_E = 0, eps = 0)
        p["lambda_tan"] = p["lambda_rad"]
    den = p["s_tan"] * p["lambda_tan"] * (1.0 - p["lambda_tan"] / p["lambda_rad"])
    if which == "clipped":
        p["dtan_lambda_tan"] = 2.0 * den  # eps = 2, clipped to 0.99999
    elif not isinstance(which, str):
        p["dtan_lambda_tan"] = which / (2.0 - which) * den  # the eps of s = 2 eps / (1 + eps)
    x, y = _points(rng, p, n=40, r=1.5)
    # with the centre of curvature, where the SIE deflection is set to 0
    cx, cy = CurvedArcSIE(**p).sie_parameters()[3:]
    return _as_jnp(p) | dict(x=jnp.append(x, cx), y=jnp.append(y, cy))


@pytest.mark.parametrize("saddle", [False, True])
@pytest.mark.parametrize("which", REGIMES)
def test_closed_form_derivatives_equal_autodiff(rng, which, saddle):
    d = _regime(rng, which, saddle)
    if not isinstance(which, str):
        eps = _model(d).epsilon
        np.testing.assert_allclose(2 * eps / (1 + eps), which, rtol=1e-9, atol=1e-15)
    w = jnp.asarray(rng.normal(size=(2, d["x"].size)))
    t = {k: jnp.asarray(rng.normal(size=np.shape(v))) for k, v in d.items()}
    new, ref = MODEL_DERIVATIVES(d, w, t), REFERENCE_DERIVATIVES(d, w, t)
    (a_new, g_new, j_new, l_new), (a_ref, g_ref, j_ref, l_ref) = new, ref
    np.testing.assert_allclose(a_new, a_ref, rtol=1e-13, atol=1e-13)
    for k in d:
        np.testing.assert_allclose(g_new[k], g_ref[k], rtol=1e-10, atol=1e-11, err_msg=k)
    np.testing.assert_allclose(j_new, j_ref, rtol=1e-10)
    np.testing.assert_allclose(l_new, l_ref, rtol=1e-10, atol=1e-10)
    # lensing.hessian is the same forward mode
    h = HESS(_model(d), d["x"], d["y"])
    np.testing.assert_allclose(np.array(h), l_ref.reshape(-1, 4).T, rtol=1e-10, atol=1e-10)


def _check_field_hessian(rng, which):
    d = _regime(rng, which, saddle=False)
    w = jnp.asarray(rng.normal(size=(2, d["x"].size)))
    h_new = _field_hessian(_model_deflection, d, w)
    h_ref = _field_hessian(_reference_deflection, d, w)
    for k, j in ((k, j) for k in h_ref for j in h_ref):
        np.testing.assert_allclose(h_new[k][j], h_ref[k][j], rtol=1e-8, atol=1e-9, err_msg=(k, j))


@pytest.mark.slow
@pytest.mark.parametrize("which", REGIMES)
def test_field_hessian_equals_autodiff(rng, which):
    """Forward-over-reverse through the closed-form JVP (~20 s each, mostly op-by-op set-up)."""
    _check_field_hessian(rng, which)


@pytest.mark.parametrize("which", [v for v in REGIMES if v != "lambda_tan=lambda_rad"])
def test_gradients_vs_finite_differences_at_switches(rng, which):
    """Also where the central difference straddles a switch of the SIE's series."""
    d = _regime(rng, which, saddle=False)
    d = d | dict(x=d["x"][0], y=d["y"][0])
    if which == "clipped":  # q ~ 0.002: the SIE loses ~5 digits to round-off, a longer step
        _fd_check(_scalar_sie, d, list(d), h=1e-4, rtol=1e-5)
    else:
        _fd_check(_scalar_sie, d, list(d))


def _canonical(c):
    """Map (phi_tan, s_tan, dtan) to the representative with s_tan > 0 (both eigenvectors flip)."""
    flip = np.sign(c[3])
    return np.array(
        [c[0], c[1], np.angle(np.exp(1j * (c[2] + (flip < 0) * np.pi))), flip * c[3], flip * c[4]]
    )


@pytest.mark.parametrize("s_sign", [1.0, -1.0])
@pytest.mark.parametrize("saddle", [False, True])
def test_quantities_of_model_are_its_parameters(rng, s_sign, saddle):
    p = _draw(rng, s_sign, saddle)
    model = CurvedArcSIE(**p)
    c = lensing.curved_arc_quantities(model, p["x0"], p["y0"])
    want = [p["lambda_rad"], p["lambda_tan"], p["phi_tan"], p["s_tan"], p["dtan_lambda_tan"]]
    np.testing.assert_allclose(_canonical(np.array(c)), _canonical(np.array(want)), atol=1e-10)
    mu = MAG(model, p["x0"], p["y0"])
    np.testing.assert_allclose(mu, p["lambda_rad"] * p["lambda_tan"], rtol=1e-12)
    np.testing.assert_allclose(model.deflection(p["x0"], p["y0"]), [0.0, 0.0], atol=1e-14)


def test_quantities_vs_lenstronomy():
    lens = _lens()
    lm, kw = _lt_lens()
    ext = LensModelExtensions(lm)
    xs, ys = np.array(POINTS).T
    c = lensing.curved_arc_quantities(lens, xs, ys)
    for i, (x, y) in enumerate(POINTS):
        # lenstronomy: forward finite differences; a 1e-5 step gives ~1e-5 relative errors
        est = ext.curved_arc_estimate(x, y, kw, smoothing_3rd=1e-5, tan_diff=True)
        assert c.s_tan[i] > 0  # centre of curvature on the lens side for these points
        np.testing.assert_allclose(c.lambda_rad[i], est["radial_stretch"], rtol=1e-6)
        np.testing.assert_allclose(c.lambda_tan[i], est["tangential_stretch"], rtol=1e-6)
        dphi = np.angle(np.exp(1j * (c.phi_tan[i] - np.pi / 2 - est["direction"])))
        assert abs(dphi) < 1e-6
        np.testing.assert_allclose(c.s_tan[i], est["curvature"], rtol=1e-4)
        np.testing.assert_allclose(
            c.dtan_lambda_tan[i] / c.lambda_tan[i], est["dtan_dtan"], rtol=1e-4, atol=1e-5
        )
        # radial eigenvector orientation rule (away from the origin), and e_tan = e_rad + 90 deg
        _, _, vr1, vr2, vt1, vt2 = ext.radial_tangential_stretch(x, y, kw)
        np.testing.assert_allclose(
            [np.cos(c.phi_tan[i]), np.sin(c.phi_tan[i])], [vt1, vt2], atol=1e-6
        )
    # vectorised over any shape: equals the pointwise values
    c2 = lensing.curved_arc_quantities(lens, xs[:4].reshape(2, 2), ys[:4].reshape(2, 2))
    for a, b in zip(c2, c, strict=True):
        assert a.shape == (2, 2)
        np.testing.assert_allclose(a.ravel(), b[:4], rtol=1e-13)
    mu = MAG(lens, xs, ys)
    np.testing.assert_allclose(c.lambda_rad * c.lambda_tan, mu, rtol=1e-12)


def test_quantities_gradients_vs_finite_differences():
    """d(CAB quantities)/d(lens parameters and position), as a fit of a macromodel needs."""
    p0 = dict(theta_E=1.2, q=0.7, phi=0.4, gamma=0.05, x=1.1, y=0.5)
    p0 = {k: jnp.float64(v) for k, v in p0.items()}

    def quantities(d):
        lens = SIE(d["theta_E"], d["q"], d["phi"], 0.03, -0.02) + Shear(d["gamma"], 1.1)
        c = lensing.curved_arc_quantities(lens, d["x"], d["y"])
        return jnp.stack([c.lambda_rad, c.lambda_tan, c.phi_tan, c.s_tan, c.dtan_lambda_tan])

    jac = jax.jacfwd(quantities)(p0)
    h = 1e-5
    for name in p0:
        fd = (
            quantities(dict(p0, **{name: p0[name] + h}))
            - quantities(dict(p0, **{name: p0[name] - h}))
        ) / (2 * h)
        np.testing.assert_allclose(jac[name], fd, rtol=1e-5, atol=1e-6, err_msg=name)


def _round_trip(lens, x0, y0):
    model = cab_from_lens(lens, x0, y0)
    c_lens = np.array(lensing.curved_arc_quantities(lens, x0, y0))
    c_model = np.array(lensing.curved_arc_quantities(model, x0, y0))
    np.testing.assert_allclose(c_model, c_lens, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(
        np.array(HESS(model, x0, y0)),
        np.array(HESS(lens, x0, y0)),
        atol=1e-10,
    )
    np.testing.assert_allclose(RAY(model, x0, y0), RAY(lens, x0, y0), atol=1e-13)
    # near theta0 the source positions agree to second order: error(d) ~ d², ratio 4 on halving
    c = c_lens
    et = np.array([np.cos(c[2]), np.sin(c[2])])
    er = np.array([np.sin(c[2]), -np.cos(c[2])])
    for direction in (et, er, (et + er) / np.sqrt(2)):
        errs = []
        for d in (2e-3, 1e-3):
            bm = np.array(RAY(model, x0 + d * direction[0], y0 + d * direction[1]))
            bl = np.array(RAY(lens, x0 + d * direction[0], y0 + d * direction[1]))
            errs.append(np.linalg.norm(bm - bl))
        # (an isothermal lens can even match to third order: ratio 8)
        assert errs[0] / errs[1] > 3.5 or errs[0] < 1e-12
    # and the curved-arc SIS from the same lens shares everything but dtan_lambda_tan
    sis = cab_from_lens(lens, x0, y0, profile=CurvedArcSIS)
    c_sis = np.array(lensing.curved_arc_quantities(sis, x0, y0))
    np.testing.assert_allclose(c_sis[:4], c_lens[:4], rtol=1e-8, atol=1e-8)
    assert abs(c_sis[4]) < 1e-10
    with pytest.raises(TypeError, match="profile must be CurvedArcSIE or CurvedArcSIS"):
        cab_from_lens(lens, x0, y0, profile=SIE)


@pytest.mark.parametrize("point", POINTS[:3])
def test_round_trip_sie_shear(point):
    _round_trip(_lens(), *point)


def test_round_trip_epl_shear_multipole():
    from jaxcab.mass.epl import EPL
    from jaxcab.mass.multipoles import EllipticalMultipole

    lens = (
        EPL(1.1, 0.9, 0.75, 0.3, 0.02, 0.01)
        + Shear(0.06, -0.4)
        + EllipticalMultipole(4, 0.01, 0.2, 0.75, 0.3, 1.1, 0.02, 0.01)
    )
    for point in POINTS[:2]:
        _round_trip(lens, *point)


def test_jit_equals_eager_and_vmap_over_stack(rng):
    models = [CurvedArcSIE(**_draw(rng, saddle=bool(i % 2))) for i in range(4)]
    x, y = rng.uniform(-1.5, 1.5, (2, 12))

    @eqx.filter_jit
    def defl(m, x, y):
        return m.deflection(x, y)

    for m in models:
        np.testing.assert_allclose(defl(m, x, y), m.deflection(x, y), atol=1e-13)
    stacked = stack(models)
    per = jax.vmap(lambda m: m.deflection(x, y))(stacked.profiles)
    for i, m in enumerate(models):
        np.testing.assert_allclose(np.array(per)[:, i], m.deflection(x, y), atol=1e-13)
    np.testing.assert_allclose(
        stacked.deflection(x, y), np.sum([m.deflection(x, y) for m in models], axis=0), atol=1e-12
    )
    # cab_from_lens with arrays of theta0 builds the same batched model
    lens = _lens()
    xs, ys = np.array(POINTS[:4]).T
    batched = cab_from_lens(lens, xs, ys)
    looped = stack([cab_from_lens(lens, a, b) for a, b in POINTS[:4]])
    np.testing.assert_allclose(
        StackedLens(batched).deflection(x, y), looped.deflection(x, y), atol=1e-12
    )
    # jitted CAB quantities equal eager
    cq = eqx.filter_jit(lensing.curved_arc_quantities)(lens, xs, ys)
    np.testing.assert_allclose(
        np.array(cq), np.array(lensing.curved_arc_quantities(lens, xs, ys)), atol=1e-13
    )


@pytest.mark.parametrize("name", ["lambda_rad", "lambda_tan", "s_tan"])
@pytest.mark.parametrize("bad", [0.0, np.nan, np.inf])
def test_bad_input(rng, name, bad):
    p = _draw(rng)
    with pytest.raises(ValueError, match=name):
        CurvedArcSIE(**dict(p, **{name: bad}))
    with pytest.raises(ValueError, match=name):
        _sis(dict(p, **{name: bad}))


@pytest.mark.parametrize("name", ["x0", "phi_tan", "dtan_lambda_tan", "alpha0_x"])
def test_bad_input_nonfinite(rng, name):
    with pytest.raises(ValueError, match=name):
        CurvedArcSIE(**dict(_draw(rng), **{name: np.nan}))


def test_negative_stretches_allowed(rng):
    p = dict(_draw(rng, -1.0, saddle=True), lambda_rad=-0.8)
    assert np.all(np.isfinite(CurvedArcSIE(**p).deflection(0.1, 0.2)))


def test_finite_source_magnification_point_limit():
    lens = _lens()
    xs, ys = np.array(POINTS).T
    mu_ps = np.abs(np.array(MAG(lens, xs, ys)))
    errs = []
    for fwhm in (1e-3, 3e-4):
        mu = lensing.finite_source_magnification(lens, xs, ys, fwhm)
        errs.append(np.abs(mu / mu_ps - 1))
    # the finite-source correction is O(fwhm²) (~1e-4 at 1e-3" for lambda_tan ~ 10)
    assert np.max(errs[0]) < 2e-4
    assert np.max(errs[1]) < 2e-5
    np.testing.assert_allclose(errs[0] / errs[1], (1e-3 / 3e-4) ** 2, rtol=0.15)
    signed = lensing.finite_source_magnification(lens, xs, ys, 1e-3, signed=True)
    np.testing.assert_array_equal(np.sign(signed), np.sign(MAG(lens, xs, ys)))


def test_finite_source_magnification_vs_lenstronomy():
    lens = _lens()
    lm, kw = _lt_lens()
    xs, ys = np.array(POINTS).T
    fwhm = 0.01  # finite-source corrections of 0.1 - 1 % here
    sigma = fwhm / (2 * np.sqrt(2 * np.log(2)))
    # brute force on a square 0.5" grid of 1 mas pixels, wide enough for the lensed Gaussian
    # and small enough to miss the other images
    ref = LensModelExtensions(lm).magnification_finite(
        xs, ys, kw, source_sigma=sigma, window_size=0.5, grid_number=500
    )
    mu = eqx.filter_jit(lensing.finite_source_magnification)(lens, xs, ys, fwhm)
    np.testing.assert_allclose(mu, ref, rtol=5e-5)
    assert np.max(np.abs(mu / np.abs(MAG(lens, xs, ys)) - 1)) > 1e-3
