"""SIS, Shear and ConvergenceSheet: values vs lenstronomy, gradients vs finite differences,
invariants, transforms, validation."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.LensModel.lens_model import LensModel

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import hessian
from jaxcab.mass.base import stack
from jaxcab.mass.shear import Shear
from jaxcab.mass.sheet import ConvergenceSheet
from jaxcab.mass.sis import SIS


def _sis(rng):
    p = dict(
        theta_E=rng.uniform(0.3, 2.0), center_x=rng.normal(0, 0.3), center_y=rng.normal(0, 0.3)
    )
    return SIS(**p), "SIS", p


def _shear(rng):
    gamma, phi = rng.uniform(0.0, 0.2), rng.uniform(-np.pi, np.pi)
    kw = dict(gamma1=gamma * np.cos(2 * phi), gamma2=gamma * np.sin(2 * phi))
    return Shear(gamma, phi), "SHEAR", kw


def _sheet(rng):
    kappa = rng.uniform(-0.3, 0.5)
    return ConvergenceSheet(kappa), "CONVERGENCE", dict(kappa=kappa)


MAKERS = [_sis, _shear, _sheet]
IDS = ["SIS", "Shear", "ConvergenceSheet"]

_all = eqx.filter_jit(
    lambda m, x, y: (jnp.stack(m.deflection(x, y)), m.potential(x, y), jnp.stack(hessian(m, x, y)))
)


# All three are analytic in lenstronomy: agreement to float64 rounding; 1e-10 required.
@pytest.mark.parametrize("make", MAKERS, ids=IDS)
def test_matches_lenstronomy(make, rng):
    for _ in range(10):
        m, name, kw = make(rng)
        lm = LensModel([name])
        x, y = rng.uniform(-3.0, 3.0, (2, 30))
        a, psi, h = (np.asarray(v) for v in _all(m, x, y))
        la = np.stack(lm.alpha(x, y, [kw]))
        lh = np.stack(lm.hessian(x, y, [kw]))
        lpsi = lm.potential(x, y, [kw])
        scale_a = np.linalg.norm(la, axis=0).max() + 1e-300
        np.testing.assert_allclose(a, la, rtol=1e-10, atol=1e-10 * scale_a)
        np.testing.assert_allclose(psi, lpsi, rtol=1e-10, atol=1e-10 * np.abs(lpsi).max())
        np.testing.assert_allclose(h, lh, rtol=1e-10, atol=1e-10 * np.abs(lh).max())
        if name != "SHEAR":  # lenstronomy's SHEAR kappa is 0 by construction, like ours
            np.testing.assert_allclose(m.convergence(x, y), lm.kappa(x, y, [kw]), rtol=1e-10)


# ----------------------------------------------------------------------------- gradients

CASES = {
    "SIS": (SIS, np.array([1.1, 0.2, -0.3])),
    "Shear": (Shear, np.array([0.08, 0.6])),
    "ConvergenceSheet": (ConvergenceSheet, np.array([0.2])),
}


def _loss(cls, values, x, y):
    m = cls(*values)
    ax, ay = m.deflection(x, y)
    f_xx, f_xy, _, f_yy = hessian(m, x, y)
    w = jnp.linspace(0.5, 1.5, x.size)
    return jnp.sum(w * (ax - 0.3 * ay + 0.7 * m.potential(x, y) + 0.2 * f_xx - 0.4 * f_xy + f_yy))


@pytest.mark.parametrize("name", list(CASES))
def test_gradients_vs_finite_differences(name, rng):
    cls, values = CASES[name]
    values = jnp.asarray(values)
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 5)))
    loss = jax.jit(lambda v, x, y: _loss(cls, v, x, y))
    g = jax.grad(loss)(values, x, y)
    gx = jax.grad(loss, argnums=1)(values, x, y)
    h = 1e-6
    for i in range(values.size):
        e = jnp.zeros(values.size).at[i].set(h)
        fd = (loss(values + e, x, y) - loss(values - e, x, y)) / (2 * h)
        assert abs(g[i] - fd) <= 1e-7 * max(1.0, abs(fd)), (name, i, g[i], fd)
    for k in range(2):
        e = jnp.zeros(x.size).at[k].set(h)
        fd = (loss(values, x + e, y) - loss(values, x - e, y)) / (2 * h)
        assert abs(gx[k] - fd) <= 1e-7 * max(1.0, abs(fd))


def test_sis_finite_at_centre():
    values = jnp.array([1.1, 0.2, -0.3])
    x, y = jnp.array([0.2, 1.0]), jnp.array([-0.3, 0.4])  # first point at the centre
    m = SIS(*values)
    a, psi, h = _all(m, x, y)
    assert a[0, 0] == 0.0 and a[1, 0] == 0.0 and psi[0] == 0.0
    assert np.all(np.isfinite(np.asarray(h)))
    g = jax.grad(lambda v, x: _loss(SIS, v, x, y), argnums=(0, 1))(values, x)
    assert all(np.all(np.isfinite(np.asarray(gi))) for gi in g)


# ----------------------------------------------------------------------------- invariants


@eqx.filter_jit
def _psi_hessian(m, x, y):
    return jax.vmap(jax.hessian(lambda p: m.potential(p[0], p[1])))(jnp.stack([x, y], -1))


@pytest.mark.parametrize("make", MAKERS, ids=IDS)
def test_hessian_symmetric_and_laplacian_is_twice_kappa(make, rng):
    m, _, _ = make(rng)
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 12)))
    _, _, (f_xx, f_xy, f_yx, f_yy) = _all(m, x, y)
    np.testing.assert_allclose(f_xy, f_yx, rtol=1e-13, atol=1e-15)
    kappa = m.convergence(x, y)
    np.testing.assert_allclose(0.5 * (f_xx + f_yy), kappa, rtol=1e-12, atol=1e-15)
    hpsi = _psi_hessian(m, x, y)
    np.testing.assert_allclose(hpsi[:, 0, 0] + hpsi[:, 1, 1], 2 * kappa, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(hpsi[:, 0, 1], f_xy, rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------- transforms


@pytest.mark.parametrize("make", MAKERS, ids=IDS)
def test_jit_equals_eager(make, rng):
    m, _, _ = make(rng)
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 3, 4)))
    a, psi, h = _all(m, x, y)
    assert a.shape == (2, 3, 4)
    np.testing.assert_allclose(a, jnp.stack(m.deflection(x, y)), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(psi, m.potential(x, y), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(h, jnp.stack(hessian(m, x, y)), rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("make", MAKERS, ids=IDS)
def test_vmap_over_stack_equals_loop(make, rng):
    lenses = [make(rng)[0] for _ in range(3)]
    s = stack(lenses)
    x, y = jnp.asarray(rng.uniform(-2, 2, (2, 8)))
    per = jax.vmap(lambda p: jnp.stack(p.deflection(x, y)))(s.profiles)
    loop = jnp.stack([jnp.stack(m.deflection(x, y)) for m in lenses])
    np.testing.assert_allclose(per, loop, rtol=1e-14, atol=1e-16)
    a, psi, h = _all(s, x, y)
    np.testing.assert_allclose(a, loop.sum(0), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(psi, sum(m.potential(x, y) for m in lenses), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(
        h, sum(jnp.stack(hessian(m, x, y)) for m in lenses), rtol=1e-13, atol=1e-15
    )


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: SIS(0.0), "SIS.theta_E"),
        (lambda: SIS(-1.0), "SIS.theta_E"),
        (lambda: SIS(np.nan), "SIS.theta_E"),
        (lambda: SIS(1.0, center_x=np.inf), "SIS.center_x"),
        (lambda: SIS(1.0, center_y=np.nan), "SIS.center_y"),
        (lambda: Shear(-0.01, 0.0), "Shear.gamma"),
        (lambda: Shear(np.nan, 0.0), "Shear.gamma"),
        (lambda: Shear(0.1, np.inf), "Shear.phi"),
        (lambda: ConvergenceSheet(np.nan), "ConvergenceSheet.kappa"),
        (lambda: ConvergenceSheet(-np.inf), "ConvergenceSheet.kappa"),
    ],
)
def test_bad_input_raises(build, match):
    with pytest.raises(ValueError, match=match):
        build()


# ----------------------------------------------------------------------------- cored SIS


def test_cored_sis_matches_lenstronomy_nie(rng):
    # lenstronomy's NIE at e1 = e2 = 0 (it sets q = 1 - 1e-8 internally: 1e-7 relative; its
    # Hessian near q = 1 loses more digits: 1e-5 of the largest entry)
    lm = LensModel(["NIE"])
    for _ in range(5):
        p = dict(theta_E=rng.uniform(0.05, 1.5), center_x=rng.normal(0, 0.3),
                 center_y=rng.normal(0, 0.3))
        core = rng.uniform(0.002, 0.2)
        kw = dict(p, e1=0.0, e2=0.0, s_scale=core)
        m = SIS(**p, core=core)
        x = np.concatenate([[p["center_x"]], p["center_x"] + rng.normal(0, 3 * core, 10),
                            rng.uniform(-3.0, 3.0, 20)])
        y = np.concatenate([[p["center_y"]], p["center_y"] + rng.normal(0, 3 * core, 10),
                            rng.uniform(-3.0, 3.0, 20)])
        a, psi, h = (np.asarray(v) for v in _all(m, x, y))
        la = np.stack(lm.alpha(x, y, [kw]))
        np.testing.assert_allclose(a, la, rtol=1e-7, atol=1e-12)
        lh = np.stack(lm.hessian(x, y, [kw]))
        np.testing.assert_allclose(h, lh, rtol=1e-5, atol=1e-5 * np.abs(lh).max())
        np.testing.assert_allclose(m.convergence(x, y), lm.kappa(x, y, [kw]), rtol=3e-5)
        # the potential up to its constant; ours is 0 at the centre
        lpsi = lm.potential(x, y, [kw])
        np.testing.assert_allclose(psi - psi[0], lpsi - lpsi[0], rtol=1e-7, atol=1e-12)
        assert abs(psi[0]) < 1e-15


def test_cored_sis_invariants_and_limits(rng):
    core = 0.01
    m = SIS(0.3, 0.1, -0.2, core=core)
    x, y = jnp.asarray(rng.uniform(-1, 1, (2, 12)))
    _, _, (f_xx, f_xy, f_yx, f_yy) = _all(m, x, y)
    np.testing.assert_allclose(0.5 * (f_xx + f_yy), m.convergence(x, y), rtol=1e-12)
    hpsi = _psi_hessian(m, x, y)
    np.testing.assert_allclose(hpsi[:, 0, 0], f_xx, rtol=1e-10, atol=1e-13)
    # the deflection is the potential's gradient
    g = jax.vmap(jax.grad(lambda p: m.potential(p[0], p[1])))(jnp.stack([x, y], -1))
    np.testing.assert_allclose(g.T, np.stack(m.deflection(x, y)), rtol=1e-10, atol=1e-14)
    # far from the core: the SIS, to O(core / r) in the deflection
    far = SIS(0.3, 0.1, -0.2)
    xf, yf = jnp.array([1.1, -2.0]), jnp.array([0.5, 1.5])
    r = np.hypot(np.asarray(xf) - 0.1, np.asarray(yf) + 0.2)
    rel = np.abs(np.asarray(m.deflection(xf, yf)[0]) / np.asarray(far.deflection(xf, yf)[0]) - 1)
    assert np.all(rel < 1.01 * core / r) and np.all(rel > 0.5 * core / r)
    # the limit core -> 0 is the SIS
    tiny = SIS(0.3, 0.1, -0.2, core=1e-12)
    np.testing.assert_allclose(np.stack(tiny.deflection(xf, yf)), np.stack(far.deflection(xf, yf)),
                               rtol=1e-10)
    with pytest.raises(ValueError, match="core"):
        SIS(0.3, core=-0.01)


def test_cored_sis_is_smooth_in_its_centre_at_a_sample_point():
    # a sample exactly on the centre: without a core d(alpha)/d(centre) diverges there,
    # with one it is finite, continuous, and matches finite differences
    x, y = jnp.array([0.0, 0.004]), jnp.array([0.0, -0.002])
    core = 0.005

    def f(c):
        ax, ay = SIS(0.1, c[0], c[1], core=core).deflection(x, y)
        return jnp.sum(ax * jnp.array([1.0, 0.3]) - 0.7 * ay)

    c0 = jnp.zeros(2)
    g = jax.grad(f)(c0)
    h = 1e-7
    fd = np.array([(f(c0 + h * e) - f(c0 - h * e)) / (2 * h) for e in jnp.eye(2)])
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    assert np.all(np.abs(np.asarray(g)) < 0.1 / core)
