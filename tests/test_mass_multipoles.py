"""EllipticalMultipole: lenstronomy 1.14.2 values, q -> 1, rotation, invariants, gradients.

lenstronomy's MULTIPOLE_ELL is analytic for m = 1, 3, 4 (deflection, potential and Hessian are
closed forms), so ours is compared at 1e-10 of the amplitude scale for 0.2 <= q <= 0.95. Its
deflection and potential cancel as q -> 1 (error ~ 1e-16 / (1 - q)^((m+1)/2): ~2e-8 at
q = 0.999 for m = 4), so there their tolerance is 1e-7 (its Hessian stays exact); at q = 1 it
switches to the circular MULTIPOLE, compared exactly. lenstronomy keeps its ellipse on the
x axis, so it is compared at phi = 0; orientation is tested by rotation covariance.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.LensModel.Profiles.multipole import EllipticalMultipole as LenstronomyEM

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import hessian
from jaxcab.mass import multipoles
from jaxcab.mass.base import stack
from jaxcab.mass.multipoles import EllipticalMultipole

LENS = LenstronomyEM()
MS = (1, 3, 4)


def _kwargs_lenstronomy(p: EllipticalMultipole) -> dict:
    t = float(p.theta_E)
    return dict(
        m=p.m,
        a_m=float(p.a_m) * t,
        phi_m=float(p.phi_m),
        q=float(p.q),
        center_x=float(p.center_x),
        center_y=float(p.center_y),
        r_E=t,
    )


@eqx.filter_jit
def _all(p, x, y):
    return p.deflection(x, y), p.potential(x, y), hessian(p, x, y), p.convergence(x, y)


def _with(p, name, value):
    return eqx.tree_at(lambda s: getattr(s, name), p, jnp.asarray(value, dtype=jnp.float64))


def _random_profile(rng, m, q=None, phi=0.0):
    q = rng.uniform(0.2, 0.95) if q is None else q
    a = rng.choice([-1.0, 1.0]) * rng.uniform(0.005, 0.1)
    return EllipticalMultipole(
        m, a, rng.uniform(-np.pi, np.pi), q, phi, rng.uniform(0.5, 2.0), *rng.normal(0, 0.2, 2)
    )


def _points(rng, p, n=24, rmin=0.05, rmax=3.0):
    r = rng.uniform(rmin, rmax, n)
    t = rng.uniform(-np.pi, np.pi, n)
    return float(p.center_x) + r * np.cos(t), float(p.center_y) + r * np.sin(t)


def _max_rel(ours, ref):
    ours, ref = np.asarray(ours), np.asarray(ref)
    return np.max(np.abs(ours - ref)) / np.max(np.abs(ref))


def _compare(p, x, y):
    """Max relative errors (deflection, potential, Hessian, convergence) vs lenstronomy."""
    kw = _kwargs_lenstronomy(p)
    (ax, ay), psi, hess, kap = _all(p, x, y)
    lx, ly = LENS.derivatives(x, y, **kw)
    lxx, lxy, lyx, lyy = LENS.hessian(x, y, **kw)
    scale = abs(float(p.a_m)) * float(p.theta_E)
    err_alpha = max(np.max(np.abs(ax - lx)), np.max(np.abs(ay - ly))) / scale
    err_psi = np.max(np.abs(psi - LENS.function(x, y, **kw))) / scale
    err_hess = max(_max_rel(h, hl) for h, hl in zip(hess, (lxx, lxy, lyx, lyy), strict=True))
    err_kap = _max_rel(kap, 0.5 * (lxx + lyy))
    return err_alpha, err_psi, err_hess, err_kap


@pytest.mark.parametrize("m", MS)
def test_matches_lenstronomy(rng, m):
    errors = []
    for _ in range(8):  # 8 random parameter sets per order, 24 in all
        p = _random_profile(rng, m)
        errors.append(_compare(p, *_points(rng, p)))
    worst = np.max(np.array(errors), axis=0)
    assert np.all(worst < 1e-10), worst


@pytest.mark.parametrize("m", MS)
def test_near_and_at_circular(rng, m):
    # q = 1: lenstronomy uses its circular MULTIPOLE; ours is the q -> 1 limit of one formula
    p = _random_profile(rng, m, q=1.0)
    assert max(_compare(p, *_points(rng, p))) < 1e-12
    # q = 0.999: lenstronomy's deflection and potential lose up to ~3e-8 to cancellation,
    # its Hessian (no 1/(1 - q²) factors) stays exact
    p = _random_profile(rng, m, q=0.999)
    err_alpha, err_psi, err_hess, err_kap = _compare(p, *_points(rng, p))
    assert max(err_alpha, err_psi) < 1e-7
    assert max(err_hess, err_kap) < 1e-12
    # continuity into q = 1 (no jump where lenstronomy switches to the circular profile)
    p1 = _random_profile(rng, m, q=1.0)
    x, y = _points(rng, p1)
    p0 = _with(p1, "q", 1.0 - 1e-12)
    for u, v in zip(jax.tree.leaves(_all(p0, x, y)), jax.tree.leaves(_all(p1, x, y)), strict=True):
        assert _max_rel(u, v) < 1e-10


@pytest.mark.parametrize("m", MS)
def test_series_closed_form_switch_is_continuous(rng, m):
    q_switch = (1.0 - multipoles._X_SWITCH) / (1.0 + multipoles._X_SWITCH)
    p = _random_profile(rng, m, q=q_switch)
    x, y = _points(rng, p)
    lo = _with(p, "q", q_switch * (1 - 1e-13))
    hi = _with(p, "q", q_switch * (1 + 1e-13))
    for u, v in zip(jax.tree.leaves(_all(lo, x, y)), jax.tree.leaves(_all(hi, x, y)), strict=True):
        assert _max_rel(u, v) < 1e-11


def test_series_equals_closed_form_of_s_k(rng):
    """Both branches of S_k(x) = sum_j x^j / (2j + k) agree just above the switch."""
    mag = rng.uniform(multipoles._X_SWITCH, 1.2 * multipoles._X_SWITCH, 50)
    w = np.sqrt(mag) * np.exp(1j * rng.uniform(-np.pi, np.pi, 50))
    x = w * w
    yes, no = jnp.asarray(True), jnp.asarray(False)
    for a, b in zip(multipoles._s_odd(x, w, yes), multipoles._s_odd(x, w, no), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13)
    for a, b in zip(multipoles._s_even(x, yes), multipoles._s_even(x, no), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13)


@pytest.mark.parametrize("m", MS)
def test_rotation_covariance(rng, m):
    for q in (0.4, 0.9, 1.0):
        p0 = _random_profile(rng, m, q=q)
        phi = rng.uniform(-np.pi, np.pi)
        p = _with(p0, "phi", phi)
        x0, y0 = _points(rng, p0)
        cx, cy = float(p0.center_x), float(p0.center_y)
        c, s = np.cos(phi), np.sin(phi)
        x = cx + c * (x0 - cx) - s * (y0 - cy)
        y = cy + s * (x0 - cx) + c * (y0 - cy)
        (ax0, ay0), psi0, _, kap0 = _all(p0, x0, y0)
        (ax, ay), psi, _, kap = _all(p, x, y)
        np.testing.assert_allclose(ax, c * ax0 - s * ay0, atol=1e-13)
        np.testing.assert_allclose(ay, s * ax0 + c * ay0, atol=1e-13)
        np.testing.assert_allclose(psi, psi0, atol=1e-13)
        np.testing.assert_allclose(kap, kap0, rtol=1e-12)


@eqx.filter_jit
def _autodiff_of_potential(p, x, y):
    """grad psi and the Hessian of psi by autodiff (forward over reverse), point by point."""

    def grad_twice(z):
        g = jax.grad(lambda z: p.potential(z[0], z[1]))(z)
        return g, g

    hess, grad = jax.vmap(jax.jacfwd(grad_twice, has_aux=True))(jnp.stack([x, y], -1))
    return (grad[:, 0], grad[:, 1]), hess


@pytest.mark.parametrize("m", MS)
def test_invariants(rng, m):
    """grad psi = alpha, lap psi = 2 kappa, div alpha = 2 kappa, symmetric Hessian (autodiff)."""
    for q in (0.3, 0.85, 1.0):  # closed-form branch, series branch, circular
        p = _random_profile(rng, m, q=q, phi=rng.uniform(-np.pi, np.pi))
        x, y = _points(rng, p)
        (ax, ay), _, (fxx, fxy, fyx, fyy), kap = _all(p, x, y)
        (gx, gy), hess_psi = _autodiff_of_potential(p, x, y)
        scale = abs(float(p.a_m)) * float(p.theta_E)
        np.testing.assert_allclose(gx, ax, atol=1e-13 * scale)
        np.testing.assert_allclose(gy, ay, atol=1e-13 * scale)
        lap = hess_psi[:, 0, 0] + hess_psi[:, 1, 1]
        tol = 1e-11 * np.max(np.abs(kap))
        np.testing.assert_allclose(lap, 2.0 * kap, atol=tol)
        np.testing.assert_allclose(fxx + fyy, 2.0 * kap, atol=tol)
        np.testing.assert_allclose(fxy, fyx, atol=tol)


@eqx.filter_jit
def _per_point(p, x, y, w):
    (ax, ay), psi = p.deflection(x, y), p.potential(x, y)
    return w[0] * ax + w[1] * ay + w[2] * psi


def _objective(p, x, y, w):
    return jnp.sum(_per_point(p, x, y, w))


_grad_objective = eqx.filter_jit(jax.grad(_objective, argnums=(0, 1, 2)))
FIELDS = ("a_m", "phi_m", "q", "phi", "theta_E", "center_x", "center_y")


@pytest.mark.parametrize("m", MS)
@pytest.mark.parametrize("q", [0.55, 0.88, 1.0])  # closed-form branch, series branch, circular
def test_gradients_vs_finite_differences(rng, m, q):
    p = _random_profile(rng, m, q=q, phi=rng.uniform(-np.pi, np.pi))
    x, y = _points(rng, p, rmin=0.3, rmax=2.0)
    w = rng.normal(size=(3, len(x)))
    g_model, g_x, g_y = _grad_objective(p, x, y, w)
    h = 1e-5

    def at(name, value):
        return float(_objective(_with(p, name, value), x, y, w))

    for name in FIELDS:
        v = float(getattr(p, name))
        if name == "q" and q == 1.0:  # one-sided, second order (q may not exceed 1)
            fd = (3 * at(name, v) - 4 * at(name, v - h) + at(name, v - 2 * h)) / (2 * h)
        else:
            fd = (at(name, v + h) - at(name, v - h)) / (2 * h)
        ad = float(getattr(g_model, name))
        assert abs(ad - fd) <= 1e-6 * max(abs(fd), 1e-3), (name, ad, fd)
    # position: point k only moves term k of the sum
    fd_x = (_per_point(p, x + h, y, w) - _per_point(p, x - h, y, w)) / (2 * h)
    fd_y = (_per_point(p, x, y + h, w) - _per_point(p, x, y - h, w)) / (2 * h)
    np.testing.assert_allclose(g_x, fd_x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(g_y, fd_y, rtol=1e-6, atol=1e-9)


_grad_convergence = eqx.filter_jit(
    jax.grad(lambda p, x, y: jnp.sum(p.convergence(x, y)), argnums=(0, 1, 2))
)


@pytest.mark.parametrize("m", MS)
@pytest.mark.parametrize("q", [0.5, 1.0])
def test_finite_at_centre(rng, m, q):
    p = _random_profile(rng, m, q=q, phi=0.3)
    x, y = _points(rng, p)
    x[0], y[0] = float(p.center_x), float(p.center_y)  # the centre pixel
    x[1], y[1] = float(p.center_x) + 1e-9, float(p.center_y)  # inside the radius floor
    for v in jax.tree.leaves(_all(p, x, y)):
        assert np.all(np.isfinite(v))
    w = np.ones((3, len(x)))
    for g in jax.tree.leaves(_grad_objective(p, x, y, w)):
        assert np.all(np.isfinite(g))
    for g in jax.tree.leaves(_grad_convergence(p, x, y)):
        assert np.all(np.isfinite(g))


@pytest.mark.parametrize("m", MS)
def test_continuous_across_negative_axis(rng, m):
    """The eccentric anomaly wraps at x1 < 0, x2 = 0; the deflection must not."""
    p = _random_profile(rng, m, q=0.4, phi=0.0)
    cx, cy = float(p.center_x), float(p.center_y)
    x = cx - np.repeat(np.linspace(0.1, 3.0, 12), 2)
    y = cy + np.tile([1e-12, -1e-12], 12)
    (ax, ay), psi, _, kap = _all(p, x, y)
    for v in (ax, ay, psi, kap):
        np.testing.assert_allclose(v[0::2], v[1::2], atol=1e-10)


@pytest.mark.parametrize("m", MS)
def test_jit_equals_eager(rng, m):
    p = _random_profile(rng, m, phi=1.1)
    x, y = _points(rng, p)
    eager = (p.deflection(x, y), p.potential(x, y), p.convergence(x, y))
    jitted = eqx.filter_jit(
        lambda p, x, y: (p.deflection(x, y), p.potential(x, y), p.convergence(x, y))
    )(p, x, y)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)


@eqx.filter_jit
def _vmapped(profiles, x, y):
    return jax.vmap(lambda p: (p.deflection(x, y), p.potential(x, y)))(profiles)


@eqx.filter_jit
def _deflection(p, x, y):
    return p.deflection(x, y)


@pytest.mark.parametrize("m", [m if m == 3 else pytest.param(m, marks=pytest.mark.slow)
                               for m in MS])
def test_vmapped_parameter_gradient_equals_loop(rng, m):
    """grad w.r.t. q under vmap over models (the batched multi-start fits): finite at q = 1
    and in both branches of S_k (a vmapped cond differentiates both), equal to a loop. Mixing
    traced and constant fields once raised in the custom JVP (SymbolicZero.instantiate)."""
    p = _random_profile(rng, m, q=0.7)
    x, y = _points(rng, p)

    def f(q):
        ax, ay = _with(p, "q", q).deflection(x, y)
        return jnp.sum(ax * ax + ay)

    qs = jnp.array([1.0, 0.999, 0.5, 0.3])
    g_v = jax.vmap(jax.grad(f))(qs)
    assert np.all(np.isfinite(g_v))
    np.testing.assert_allclose(g_v, [jax.grad(f)(q) for q in qs], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("m", MS)
def test_vmap_over_stack_equals_loop(rng, m):
    # q spans both branches and the circular limit, so the vmapped branch choice is exercised
    profiles = [
        _random_profile(rng, m, q=q, phi=rng.uniform(-np.pi, np.pi)) for q in (0.3, 0.9, 1.0)
    ]
    x, y = _points(rng, profiles[0])
    stacked = stack(profiles)
    (ax, ay), psi = _vmapped(stacked.profiles, x, y)
    for i, p in enumerate(profiles):
        (lx, ly), lpsi, _, _ = _all(p, x, y)
        np.testing.assert_allclose(ax[i], lx, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(ay[i], ly, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(psi[i], lpsi, rtol=1e-13, atol=1e-15)
    sx, sy = _deflection(stacked, x, y)
    loop = [_deflection(p, x, y) for p in profiles]
    np.testing.assert_allclose(sx, sum(d[0] for d in loop), atol=1e-14)
    np.testing.assert_allclose(sy, sum(d[1] for d in loop), atol=1e-14)


GOOD = dict(m=4, a_m=0.01, phi_m=0.1, q=0.7, phi=0.2, theta_E=1.0)


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(m=2), "m must be"),
        (dict(m=5), "m must be"),
        (dict(m=4.0), "m must be"),
        (dict(m=True), "m must be"),
        (dict(q=0.0), "q must"),
        (dict(q=-0.3), "q must"),
        (dict(q=1.0 + 1e-9), "q must"),
        (dict(q=np.nan), "q must"),
        (dict(theta_E=0.0), "theta_E must"),
        (dict(theta_E=-1.0), "theta_E must"),
        (dict(a_m=np.inf), "a_m must"),
        (dict(phi_m=np.nan), "phi_m must"),
        (dict(phi=np.inf), "phi must"),
        (dict(center_x=np.nan), "center_x must"),
        (dict(center_y=-np.inf), "center_y must"),
    ],
)
def test_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        EllipticalMultipole(**{**GOOD, **bad})


def test_good_input_builds():
    p = EllipticalMultipole(**GOOD, center_x=0.1, center_y=-0.2)
    assert p.m == 4 and float(p.q) == 0.7
    assert EllipticalMultipole(**{**GOOD, "m": np.int64(3), "q": 1.0}).m == 3


@pytest.mark.parametrize("m,q", [(m, q) if m == 3 else pytest.param(m, q, marks=pytest.mark.slow)
                                 for m in MS for q in (0.3, 1.0)])
def test_closed_form_jvp_equals_autodiff(rng, m, q):
    """The custom JVP (closed-form Hessian in x, y; autodiff in the parameters) against plain
    autodiff of the deflection, forward and reverse, one order up (the derivative of the
    Hessian used by curved_arc_quantities), and at / inside the ln r floor of the centre."""
    p = _random_profile(rng, m, q=q, phi=rng.uniform(-np.pi, np.pi))
    x, y = _points(rng, p, n=12)
    cx, cy = float(p.center_x), float(p.center_y)
    x = np.concatenate([x, [cx, cx + 3e-7]])
    y = np.concatenate([y, [cy, cy - 2e-7]])

    def jac(fn, xx, yy):
        return jax.vmap(jax.jacfwd(lambda v: jnp.stack(fn(v[0], v[1]))))(
            jnp.stack([xx, yy], axis=-1))

    ours, ref = np.array(jac(p.deflection, x, y)), np.array(jac(p._deflection, x, y))
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-13 * scale.max())
    np.testing.assert_allclose(ours[:-2], ref[:-2], rtol=0, atol=1e-13)
    rev = jax.vmap(jax.jacrev(lambda v: jnp.stack(p.deflection(v[0], v[1]))))(
        jnp.stack([x, y], axis=-1))
    np.testing.assert_allclose(np.array(rev), ours, rtol=0, atol=1e-14 * scale.max())
    # one order up, at one point
    x0, y0 = float(x[3]), float(y[3])
    t3 = jax.jacfwd(lambda v: jnp.stack(hessian(p, v[0], v[1])))(jnp.array([x0, y0]))
    t3_ref = jax.jacfwd(jax.jacfwd(lambda v: jnp.stack(p._deflection(v[0], v[1]))))(
        jnp.array([x0, y0]))
    np.testing.assert_allclose(np.array(t3).ravel(), np.array(t3_ref).ravel(), atol=1e-12)
    # parameters: reverse-mode gradient of a projection, unchanged
    w = jnp.asarray(rng.normal(size=(2, x.size)))

    def proj(fn_name):
        return jax.grad(lambda lens: jnp.sum(w * jnp.stack(getattr(lens, fn_name)(x, y))))(p)

    for a, b in zip(jax.tree.leaves(proj("deflection")), jax.tree.leaves(proj("_deflection")),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
