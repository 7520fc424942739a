"""EPL: values vs lenstronomy and mpmath, series convergence, custom JVP vs plain autodiff,
gradients vs finite differences, invariants, transforms, validation."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.Util.param_util import phi_q2_ellipticity

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import hessian
from jaxcab.mass.base import stack
from jaxcab.mass.epl import EPL, N_TERMS, _alpha_major, _alpha_major_series

NAMES = ("theta_E", "t", "q", "phi", "center_x", "center_y")

_deflection = eqx.filter_jit(lambda m, x, y: jnp.stack(m.deflection(x, y)))
_potential = eqx.filter_jit(lambda m, x, y: m.potential(x, y))
_hessian = eqx.filter_jit(lambda m, x, y: jnp.stack(hessian(m, x, y)))
_kappa = eqx.filter_jit(lambda m, x, y: m.convergence(x, y))


def _random_params(rng):
    return dict(
        theta_E=rng.uniform(0.5, 2.0),
        t=rng.uniform(0.5, 1.5),
        q=rng.uniform(0.2, 1.0),
        phi=rng.uniform(-np.pi, np.pi),
        center_x=rng.normal(0.0, 0.3),
        center_y=rng.normal(0.0, 0.3),
    )


def _lenstronomy_kwargs(p):
    e1, e2 = phi_q2_ellipticity(p["phi"], p["q"])
    return [
        dict(
            theta_E=p["theta_E"],
            gamma=p["t"] + 1.0,
            e1=e1,
            e2=e2,
            center_x=p["center_x"],
            center_y=p["center_y"],
        )
    ]


def _compare_with_lenstronomy(p, x, y):
    """Worst relative errors (deflection, potential, Hessian, convergence) vs lenstronomy."""
    lm = LensModel(["EPL"])
    kw = _lenstronomy_kwargs(p)
    m = EPL(**p)
    a = np.asarray(_deflection(m, x, y))
    la = np.stack(lm.alpha(x, y, kw))
    h = np.asarray(_hessian(m, x, y))
    lh = np.stack(lm.hessian(x, y, kw))
    psi = np.asarray(_potential(m, x, y))
    lpsi = lm.potential(x, y, kw)
    kap = np.asarray(_kappa(m, x, y))
    return (
        np.max(np.linalg.norm(a - la, axis=0) / np.linalg.norm(la, axis=0)),
        np.max(np.abs(psi - lpsi) / np.abs(lpsi)),
        np.max(np.abs(h - lh).max(axis=0) / np.abs(lh).max(axis=0)),
        np.max(np.abs(kap - lm.kappa(x, y, kw)) / kap),
    )


# lenstronomy's EPL is analytic (scipy's complex hyp2f1, closed-form shear), so the comparison
# is at the level of float64 rounding: 1e-8 is the required bound; measured worst ~3e-15.
def test_matches_lenstronomy_random(rng):
    worst = np.zeros(4)
    for _ in range(24):
        p = _random_params(rng)
        x, y = rng.uniform(-3.0, 3.0, (2, 40))
        worst = np.maximum(worst, _compare_with_lenstronomy(p, x, y))
    assert np.all(worst < 1e-8), worst
    assert np.all(worst < 1e-13), worst  # what is actually achieved


@pytest.mark.parametrize("q", [1.0, 1.0 - 1e-12, 1.0 - 1e-6, 0.2])
def test_matches_lenstronomy_near_round_and_flattest(q, rng):
    # near q = 1 lenstronomy's (e1, e2) -> (phi, q) round trip loses ~1e-16 in q: harmless
    p = dict(theta_E=1.3, t=1.2, q=q, phi=0.7, center_x=0.1, center_y=-0.2)
    x, y = rng.uniform(-3.0, 3.0, (2, 40))
    assert np.all(np.asarray(_compare_with_lenstronomy(p, x, y)) < 1e-12)


def test_round_limit_is_circular_power_law(rng):
    # q = 1: alpha = theta_E^t r^(1-t) r_hat, exactly
    x, y = rng.uniform(-2.0, 2.0, (2, 20))
    te, t = 1.4, 0.7
    ax, ay = EPL(te, t, 1.0, 0.3).deflection(x, y)
    r = np.hypot(x, y)
    np.testing.assert_allclose(ax, te**t * r ** (1 - t) * x / r, rtol=1e-14)
    np.testing.assert_allclose(ay, te**t * r ** (1 - t) * y / r, rtol=1e-14)


# ----------------------------------------------------------------------------- convergence


def _alpha_mpmath(x1, x2, theta_E, t, q):
    x1, x2, theta_E, t, q = (mp.mpf(v) for v in (x1, x2, theta_E, t, q))
    z = mp.mpc(q * x1, x2)
    f = (1 - q) / (1 + q)
    b = theta_E * mp.sqrt(q)
    return 2 / (1 + q) * (b / abs(z)) ** t * z * mp.hyp2f1(1, t / 2, 2 - t / 2, -f * z / mp.conj(z))


_alpha_vec = jax.jit(lambda v: jnp.stack(_alpha_major(*v)))
_alpha_jac = jax.jit(jax.jacfwd(lambda v: jnp.stack(_alpha_major(*v))))


@pytest.mark.parametrize("t", [0.5, 1.0, 1.5])
def test_series_value_and_gradient_vs_mpmath_at_q_02(t):
    """The fixed N_TERMS series, value and all first derivatives, against mpmath's hyp2f1."""
    mp.mp.dps = 30
    q, theta_E = 0.2, 1.1
    # angles include both axes; the minor axis (w = +f, no alternation) converges slowest
    angles = [0.0, 0.4, 1.0, np.pi / 2, 2.5]
    for ang in angles:
        x1, x2 = 1.3 * np.cos(ang), 1.3 * np.sin(ang)
        args = [x1, x2, theta_E, t, q]
        ref = complex(_alpha_mpmath(*args))
        a1, a2 = np.asarray(_alpha_vec(jnp.asarray(args)))
        assert abs(complex(a1, a2) - ref) / abs(ref) < 2e-15
        g = np.asarray(_alpha_jac(jnp.asarray(args)))
        for j in range(5):

            def fj(v, j=j, args=args):
                vals = list(args)
                vals[j] = v
                return _alpha_mpmath(*vals)

            d = complex(mp.diff(fj, mp.mpf(args[j])))
            # relative to the size of the Jacobian (some entries vanish on the axes)
            scale = np.linalg.norm(g)
            assert abs(complex(g[0, j], g[1, j]) - d) / scale < 2e-14, (ang, j)


def test_series_truncation_converged_at_q_02():
    """N_TERMS vs 400 terms: value, first derivatives in every argument, d²/dq²."""
    q = 0.2

    def f(v, n):
        return jnp.stack(_alpha_major_series(*v, n_terms=n))

    @jax.jit
    def errors(v):
        out = []

        def d2q(v, n):
            along_q = lambda q: f(v.at[4].set(q), n)
            return jax.jacfwd(jax.jacfwd(along_q))(v[4])

        for g in (f, jax.jacfwd(f), d2q):
            short = jax.vmap(lambda v, g=g: g(v, N_TERMS))(v)
            long = jax.vmap(lambda v, g=g: g(v, 400))(v)
            axes = tuple(range(1, short.ndim))
            err = jnp.sqrt(jnp.sum((short - long) ** 2, axes) / jnp.sum(long**2, axes))
            out.append(jnp.max(err))
        return jnp.stack(out)

    ang = np.linspace(0.0, np.pi, 9)
    v = jnp.array(
        [[1.3 * np.cos(a), 1.3 * np.sin(a), 1.1, t, q] for t in (0.5, 1.0, 1.5) for a in ang]
    )
    errs = np.asarray(errors(v))
    # measured 1.7e-16, 1.3e-15, 4e-15: below the rounding error of the derivatives themselves
    # (~1e-14 vs mpmath above); 100 terms fail the last bound, 80 terms the last two
    assert errs[0] < 1e-15 and errs[1] < 3e-15 and errs[2] < 1e-14, errs


def test_custom_jvp_matches_plain_autodiff(rng):
    """The hand-written JVP (closed-form position derivatives) vs autodiff of the series."""

    def custom(v):
        return jnp.stack(_alpha_major(*v))

    def plain(v):
        return jnp.stack(_alpha_major_series(*v))

    v = jnp.stack(
        [
            jnp.array([*rng.uniform(-2, 2, 2), rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), q])
            for q in (0.2, 0.55, 1.0)
        ]
    )
    for transform in (jax.jacfwd, jax.jacrev, jax.hessian):
        got = jax.jit(jax.vmap(transform(custom)))(v)
        want = jax.jit(jax.vmap(transform(plain)))(v)
        err = np.linalg.norm((got - want).reshape(3, -1), axis=1)
        assert np.all(err < 1e-12 * np.linalg.norm(want.reshape(3, -1), axis=1)), transform


# ------------------------------------------------------------------------------ gradients


def _loss(values, x, y):
    m = EPL(*values)
    ax, ay = m.deflection(x, y)
    f_xx, f_xy, _, f_yy = hessian(m, x, y)
    w = jnp.linspace(0.5, 1.5, x.size)
    return jnp.sum(w * (ax - 0.3 * ay + 0.7 * m.potential(x, y) + 0.2 * f_xx - 0.4 * f_xy + f_yy))


_grad_loss = jax.jit(jax.grad(_loss))
_grad_loss_x = jax.jit(jax.grad(_loss, argnums=1))
_loss_jit = jax.jit(_loss)


@pytest.mark.parametrize("q", [0.25, 0.7, 1.0])
def test_gradients_vs_finite_differences(q, rng):
    # includes the Hessian, so second derivatives of the series are checked too; at q = 1
    # the central difference crosses q > 1, where the series is still analytic (validation is
    # skipped under jit)
    values = jnp.array([1.2, rng.uniform(0.6, 1.4), q, 0.4, 0.05, -0.1])
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 6)))
    g = np.asarray(_grad_loss(values, x, y))
    for i, name in enumerate(NAMES):
        h = 1e-5
        e = jnp.zeros(6).at[i].set(h)
        fd = (_loss_jit(values + e, x, y) - _loss_jit(values - e, x, y)) / (2 * h)
        assert abs(g[i] - fd) <= 1e-7 * max(1.0, abs(fd)), (name, g[i], fd)
    # position
    gx = _grad_loss_x(values, x, y)
    for k in range(2):
        e = jnp.zeros(x.size).at[k].set(1e-5)
        fd = (_loss_jit(values, x + e, y) - _loss_jit(values, x - e, y)) / 2e-5
        assert abs(gx[k] - fd) <= 1e-7 * max(1.0, abs(fd))


@pytest.mark.parametrize("t", [0.5, 1.0, 1.5])
@pytest.mark.parametrize("q", [0.4, 1.0])
def test_finite_at_centre(t, q):
    values = jnp.array([1.2, t, q, 0.4, 0.3, -0.2])
    # first point exactly at the centre; 6 points as in the test above (same compiled shape)
    x = jnp.array([0.3, 1.0, -0.5, 0.2, 1.5, -1.1])
    y = jnp.array([-0.2, 0.5, 0.4, -1.3, 0.1, -0.6])
    m = EPL(*values)
    a = _deflection(m, x, y)
    assert a[0, 0] == 0.0 and a[1, 0] == 0.0 and _potential(m, x, y)[0] == 0.0
    assert np.all(np.isfinite(np.asarray(_hessian(m, x, y))))
    assert np.all(np.isfinite(np.asarray(_grad_loss(values, x, y))))
    assert np.all(np.isfinite(np.asarray(_grad_loss_x(values, x, y))))
    assert _kappa(m, x, y)[0] == np.inf


# ----------------------------------------------------------------------------- invariants


@eqx.filter_jit
def _psi_derivatives(m, x, y):
    pts = jnp.stack([x, y], -1)
    psi = lambda p: m.potential(p[0], p[1])
    return jax.vmap(jax.grad(psi))(pts), jax.vmap(jax.hessian(psi))(pts)


def test_hessian_symmetric_and_laplacian_is_twice_kappa(rng):
    for _ in range(3):
        m = EPL(**_random_params(rng))
        x, y = jnp.asarray(rng.uniform(-2, 2, (2, 15)))
        f_xx, f_xy, f_yx, f_yy = _hessian(m, x, y)
        np.testing.assert_allclose(f_xy, f_yx, rtol=1e-13, atol=0)
        kappa = _kappa(m, x, y)
        np.testing.assert_allclose(0.5 * (f_xx + f_yy), kappa, rtol=1e-12)
        # laplacian and gradient of the potential by autodiff of psi = x . alpha / (2 - t)
        gpsi, hpsi = _psi_derivatives(m, x, y)
        np.testing.assert_allclose(hpsi[:, 0, 0] + hpsi[:, 1, 1], 2 * kappa, rtol=1e-12)
        np.testing.assert_allclose(hpsi[:, 0, 1], hpsi[:, 1, 0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(gpsi.T, _deflection(m, x, y), rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------------------- transforms


def test_jit_equals_eager(rng):
    m = EPL(**_random_params(rng))
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 3, 4)))
    eager = jnp.stack(m.deflection(x, y))
    assert eager.shape == (2, 3, 4)
    np.testing.assert_allclose(_deflection(m, x, y), eager, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(_potential(m, x, y), m.potential(x, y), rtol=1e-14)
    np.testing.assert_allclose(_hessian(m, x, y), jnp.stack(hessian(m, x, y)), rtol=1e-13)


@eqx.filter_jit
def _stacked_all(s, x, y):
    per = jax.vmap(lambda p: jnp.stack(p.deflection(x, y)))(s.profiles)
    return per, jnp.stack(s.deflection(x, y)), s.potential(x, y), jnp.stack(hessian(s, x, y))


def test_vmap_over_stack_equals_loop(rng):
    lenses = [EPL(**_random_params(rng)) for _ in range(4)]
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 10)))
    per, total, psi, hess = _stacked_all(stack(lenses), x, y)
    loop = jnp.stack([_deflection(m, x, y) for m in lenses])
    np.testing.assert_allclose(per, loop, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(total, loop.sum(0), rtol=1e-13)
    np.testing.assert_allclose(psi, sum(_potential(m, x, y) for m in lenses), rtol=1e-13)
    np.testing.assert_allclose(hess, sum(_hessian(m, x, y) for m in lenses), rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "name, value",
    [
        ("q", 0.0),
        ("q", -0.3),
        ("q", 1.0 + 1e-9),
        ("q", np.nan),
        ("t", 0.0),
        ("t", 2.0),
        ("t", -0.5),
        ("t", np.inf),
        ("theta_E", 0.0),
        ("theta_E", -1.0),
        ("theta_E", np.nan),
        ("phi", np.inf),
        ("center_x", np.nan),
        ("center_y", -np.inf),
    ],
)
def test_bad_input_raises(name, value):
    p = dict(theta_E=1.0, t=1.0, q=0.7, phi=0.0, center_x=0.0, center_y=0.0)
    p[name] = value
    with pytest.raises(ValueError, match=f"EPL.{name}"):
        EPL(**p)


# ----------------------------------------------------------------------------- converters
def test_from_ellipticity_and_shear_components_match_lenstronomy_under_jit(rng):
    from lenstronomy.Util import param_util

    from jaxcab.mass.shear import Shear

    @jax.jit
    def convert(e1, e2, g1, g2):
        m = EPL.from_ellipticity(1.2, 1.1, e1, e2, 0.1, -0.2)
        s = Shear.from_components(g1, g2)
        return jnp.stack([m.q, m.phi, *m.ellipticity, s.gamma, s.phi, s.gamma1, s.gamma2])

    for _ in range(5):
        e1, e2, g1, g2 = rng.uniform(-0.4, 0.4, 4)
        got = np.asarray(convert(e1, e2, g1, g2))
        phi, q = param_util.ellipticity2phi_q(e1, e2)
        phi_g, gamma = param_util.shear_cartesian2polar(g1, g2)
        np.testing.assert_allclose(got[:2], [q, phi], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(got[2:4], [e1, e2], rtol=1e-12, atol=1e-15)  # round trip
        np.testing.assert_allclose(got[4:6], [gamma, phi_g], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(got[6:], [g1, g2], rtol=1e-12, atol=1e-15)


def test_converters_have_finite_gradients_at_zero():
    from jaxcab.mass.shear import Shear

    def loss(v):
        m = EPL.from_ellipticity(1.0, 1.0, v[0], v[1])
        s = Shear.from_components(v[2], v[3])
        ax, ay = (m + s).deflection(jnp.array([0.7, -0.3]), jnp.array([0.2, 0.9]))
        return jnp.sum(ax * ay)

    g = jax.jit(jax.grad(loss))(jnp.zeros(4))
    assert np.all(np.isfinite(np.asarray(g))), g
    with pytest.raises(ValueError, match="q"):
        EPL.from_ellipticity(1.0, 1.0, 1.2, 0.0)
