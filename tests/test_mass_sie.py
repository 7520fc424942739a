"""SIE: values vs lenstronomy, q -> 1, gradients, singular centre, transforms, validation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.LensModel.Profiles.epl import EPL as LenstronomyEPL
from lenstronomy.LensModel.Profiles.sie import SIE as LenstronomySIE
from lenstronomy.Util.param_util import phi_q2_ellipticity

from jaxcab import lensing
from jaxcab.mass.base import stack
from jaxcab.mass.sie import SIE, sie_deflection_rotated
from jaxcab.mass.sis import SIS

LT_SIE = LenstronomySIE()
LT_EPL = LenstronomyEPL()


def _draw(rng, q=None):
    return dict(
        theta_E=rng.uniform(0.5, 2.0),
        q=rng.uniform(0.2, 1.0) if q is None else q,
        phi=rng.uniform(-np.pi, np.pi),
        center_x=rng.uniform(-0.3, 0.3),
        center_y=rng.uniform(-0.3, 0.3),
    )


def _lt_kwargs(p):
    e1, e2 = phi_q2_ellipticity(p["phi"], p["q"])
    return dict(theta_E=p["theta_E"], e1=e1, e2=e2, center_x=p["center_x"], center_y=p["center_y"])


# q just inside and outside the series/closed-form switch |1 - q²| = 1e-3, and q = 1
QS = [None, None, None, 0.15, np.sqrt(1 - 1.0001e-3), np.sqrt(1 - 0.9999e-3), 0.99999, 1.0]


@pytest.mark.parametrize("q", QS)
def test_values_vs_lenstronomy(rng, q):
    p = _draw(rng, q)
    x, y = rng.uniform(-2.5, 2.5, (2, 40))
    lens = SIE(**p)
    kw = _lt_kwargs(p)
    ax, ay = lens.deflection(x, y)
    # lenstronomy EPL(gamma=2) is analytic (hypergeometric series to machine precision)
    ex, ey = LT_EPL.derivatives(x, y, gamma=2.0, **kw)
    np.testing.assert_allclose(ax, ex, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ay, ey, rtol=0, atol=1e-12)
    psi_lt = LT_EPL.function(x, y, gamma=2.0, **kw)
    np.testing.assert_allclose(lens.potential(x, y), psi_lt, atol=1e-12)
    # lenstronomy SIE is the NIE with a 1e-10 core and q capped at 1 - 1e-8 (1e-8 errors at q = 1)
    sx, sy = LT_SIE.derivatives(x, y, **kw)
    atol = 1e-7 if q == 1.0 else 1e-8
    np.testing.assert_allclose(ax, sx, atol=atol)
    np.testing.assert_allclose(ay, sy, atol=atol)
    np.testing.assert_allclose(lens.potential(x, y), LT_SIE.function(x, y, **kw), atol=atol)
    # Hessian: vs the analytic EPL one at 1e-10, vs lenstronomy's finite-difference SIE one at 1e-4
    h = np.array(lensing.hessian(lens, x, y))
    np.testing.assert_allclose(h, np.array(LT_EPL.hessian(x, y, gamma=2.0, **kw)), atol=1e-10)
    h_lt = np.array(LT_SIE.hessian(x, y, **kw))
    np.testing.assert_allclose(h, h_lt, rtol=1e-4, atol=1e-4 * np.abs(h_lt).max())


def test_invariants(rng):
    p = _draw(rng)
    lens = SIE(**p)
    x, y = rng.uniform(-2, 2, (2, 25))
    f_xx, f_xy, f_yx, f_yy = lensing.hessian(lens, x, y)
    np.testing.assert_allclose(f_xy, f_yx, atol=1e-13)
    # laplacian psi = 2 kappa, and grad psi = alpha
    np.testing.assert_allclose(0.5 * (f_xx + f_yy), lens.convergence(x, y), rtol=1e-12)
    gx, gy = jax.vmap(jax.grad(lambda a, b: lens.potential(a, b), argnums=(0, 1)))(x, y)
    ax, ay = lens.deflection(x, y)
    np.testing.assert_allclose(gx, ax, atol=1e-13)
    np.testing.assert_allclose(gy, ay, atol=1e-13)
    # isothermal: alpha is homogeneous of degree 0 about the centre
    dx, dy = x - p["center_x"], y - p["center_y"]
    bx, by = lens.deflection(p["center_x"] + 3.7 * dx, p["center_y"] + 3.7 * dy)
    np.testing.assert_allclose(bx, ax, atol=1e-13)
    np.testing.assert_allclose(by, ay, atol=1e-13)


def test_round_is_sis(rng):
    p = _draw(rng, 1.0)
    x, y = rng.uniform(-2, 2, (2, 30))
    a = SIE(**p).deflection(x, y)
    b = SIS(p["theta_E"], p["center_x"], p["center_y"]).deflection(x, y)
    np.testing.assert_allclose(a, b, atol=1e-15)


def test_q_above_one_is_rotated_ellipse(rng):
    """The internal kernel is analytic through q = 1: q > 1 is axis ratio 1/q turned by pi/2."""
    x1, x2 = rng.uniform(-2, 2, (2, 30))
    q, b = 0.6, 1.3
    a1, a2 = sie_deflection_rotated(x1, x2, b, 1.0 / q**2)
    # the same mass in the frame turned by +pi/2: x1' = x2, x2' = -x1
    c1, c2 = sie_deflection_rotated(x2, -x1, b * q, q**2)  # b' = theta_E sqrt(1/q') -> b q
    np.testing.assert_allclose(a1, -c2, atol=1e-14)
    np.testing.assert_allclose(a2, c1, atol=1e-14)


def _fd_check(fun, params, names, h=1e-6, rtol=1e-6, atol=1e-8):
    grads = jax.grad(fun)(params)
    for name in names:
        up = dict(params, **{name: params[name] + h})
        dn = dict(params, **{name: params[name] - h})
        fd = (fun(up) - fun(dn)) / (2 * h)
        np.testing.assert_allclose(grads[name], fd, rtol=rtol, atol=atol, err_msg=name)


@pytest.mark.parametrize("q", [None, 1.0])
def test_gradients_vs_finite_differences(rng, q):
    p = _draw(rng, q)
    p.update(x=rng.uniform(-2, 2), y=rng.uniform(-2, 2))
    p = {k: jnp.float64(v) for k, v in p.items()}

    def scalar(d):
        if q == 1.0:
            # q = 1 + h is outside the SIE's range: use the kernel, which continues to q > 1
            dx, dy = d["x"] - d["center_x"], d["y"] - d["center_y"]
            c, s = jnp.cos(d["phi"]), jnp.sin(d["phi"])
            a1, a2 = sie_deflection_rotated(
                c * dx + s * dy, -s * dx + c * dy, d["theta_E"] * jnp.sqrt(d["q"]), d["q"] ** 2
            )
            return 0.7 * a1 + 1.3 * a2 + (c * dx + s * dy) * a1 + (-s * dx + c * dy) * a2
        lens = SIE(d["theta_E"], d["q"], d["phi"], d["center_x"], d["center_y"])
        ax, ay = lens.deflection(d["x"], d["y"])
        return 0.7 * ax + 1.3 * ay + lens.potential(d["x"], d["y"])

    _fd_check(scalar, p, list(p))


def test_finite_at_centre():
    def f(d):
        lens = SIE(d["theta_E"], d["q"], d["phi"], d["cx"], d["cy"])
        ax, ay = lens.deflection(d["cx"], d["cy"])
        return ax + ay + lens.potential(d["cx"], d["cy"])

    for q in (0.6, 1.0):
        d = dict(theta_E=1.0, q=q, phi=0.3, cx=0.1, cy=-0.2)
        d = {k: jnp.float64(v) for k, v in d.items()}
        assert np.isfinite(f(d))
        assert all(np.isfinite(v) for v in jax.tree.leaves(jax.grad(f)(d)))
        h = lensing.hessian(SIE(1.0, q, 0.3, 0.1, -0.2), 0.1, -0.2)
        assert np.all(np.isfinite(np.array(h)))


def test_jit_equals_eager_and_vmap_equals_loop(rng):
    lenses = [SIE(**_draw(rng)) for _ in range(4)]
    x, y = rng.uniform(-2, 2, (2, 10))

    @eqx.filter_jit
    def defl(lens, x, y):
        return lens.deflection(x, y)

    for lens in lenses:
        np.testing.assert_allclose(defl(lens, x, y), lens.deflection(x, y), atol=1e-14)
    stacked = stack(lenses)
    ax, ay = stacked.deflection(x, y)
    np.testing.assert_allclose(ax, sum(ln.deflection(x, y)[0] for ln in lenses), atol=1e-13)
    np.testing.assert_allclose(ay, sum(ln.deflection(x, y)[1] for ln in lenses), atol=1e-13)


def test_equals_epl_isothermal(rng):
    from jaxcab.mass.epl import EPL

    for q in (0.3, 0.8, 1.0):
        p = _draw(rng, q)
        x, y = rng.uniform(-2, 2, (2, 30))
        a = SIE(**p).deflection(x, y)
        b = EPL(p["theta_E"], 1.0, p["q"], p["phi"], p["center_x"], p["center_y"]).deflection(x, y)
        np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(theta_E=0.0, q=0.5, phi=0.0),
        dict(theta_E=-1.0, q=0.5, phi=0.0),
        dict(theta_E=1.0, q=0.0, phi=0.0),
        dict(theta_E=1.0, q=1.2, phi=0.0),
        dict(theta_E=1.0, q=0.5, phi=np.nan),
        dict(theta_E=1.0, q=0.5, phi=0.0, center_x=np.inf),
    ],
)
def test_bad_input(kwargs):
    with pytest.raises(ValueError, match="SIE"):
        SIE(**kwargs)


# ------------------------------------------- closed-form JVP of the kernel (custom_jvp)
def _mp_kernel(x1, x2, q2, k):
    """b = 1 kernel in mpmath: atan(sqrt(s) z) / sqrt(s), s = +-(1 - q²), its atanh form."""
    import mpmath as mp

    psi = mp.sqrt(q2 * x1**2 + x2**2)
    s = (1 - q2) if k == 0 else (q2 - 1)
    z = (x1 if k == 0 else x2) / psi
    if s == 0:
        return z
    if s > 0:
        return mp.atan(mp.sqrt(s) * z) / mp.sqrt(s)
    return mp.atanh(mp.sqrt(-s) * z) / mp.sqrt(-s)


# q² on both sides of the value (1e-3) and derivative (0.05) series switches, and far away
@pytest.mark.parametrize("q2", [0.04, 0.9499, 0.9501, 1 - 1.0001e-3, 1 - 0.9999e-3, 1.0,
                                1.0501, 3.0])
def test_kernel_derivatives_vs_mpmath(rng, q2):
    import mpmath as mp

    mp.mp.dps = 40
    x1, x2 = rng.uniform(-2, 2, 2)
    b = 1.3

    def f(v):
        return jnp.stack(sie_deflection_rotated(v[0], v[1], b, v[2]))

    v = jnp.array([x1, x2, q2])
    jac_f, jac_r = np.array(jax.jacfwd(f)(v)), np.array(jax.jacrev(f)(v))
    np.testing.assert_array_equal(jac_f, jac_r)
    hess = np.array(jax.jacfwd(jax.jacrev(f))(v))
    for k in (0, 1):
        def g(a, c, q, k=k):
            return b * _mp_kernel(a, c, q, k)

        point = (mp.mpf(x1), mp.mpf(x2), mp.mpf(q2))
        for i in range(3):
            order = tuple(int(j == i) for j in range(3))
            ref = float(mp.diff(g, point, order))
            assert abs(jac_f[k, i] - ref) <= 1e-12 * max(1.0, abs(ref)), (k, i)
            for j in range(3):
                order2 = tuple(int(m == i) + int(m == j) for m in range(3))
                ref2 = float(mp.diff(g, point, order2))
                assert abs(hess[k, i, j] - ref2) <= 1e-9 * max(1.0, abs(ref2)), (k, i, j)
    # derivative in b: the kernel itself
    db = jax.jacfwd(lambda bb: jnp.stack(sie_deflection_rotated(x1, x2, bb, q2)))(b)
    np.testing.assert_allclose(np.array(db) * b, np.array(f(v)), rtol=1e-15)


def test_kernel_derivatives_at_centre_are_zero():
    jac = jax.jacfwd(lambda v: jnp.stack(sie_deflection_rotated(v[0], v[1], v[2], v[3])))(
        jnp.array([0.0, 0.0, 1.2, 0.6])
    )
    np.testing.assert_array_equal(np.array(jac), 0.0)
