"""NFW profile, its physical parametrisation and the cosmology helpers.

References: lenstronomy 1.14.2 (analytic NFW: compared at 1e-8 relative away from the points
where its own formulas cancel, see ``test_lenstronomy_near_x1_and_centre``) and a 50-digit
mpmath evaluation of the textbook closed forms (compared at 1e-12, at x = 1 exactly, x = 1 +- 1e-9,
x -> 0 and elsewhere).
"""

import astropy.units as u
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from astropy.cosmology import FlatLambdaCDM, Planck18
from lenstronomy.Cosmo.lens_cosmo import LensCosmo
from lenstronomy.Cosmo.nfw_param import NFWParam
from lenstronomy.LensModel.lens_model import LensModel

import jaxcab  # noqa: F401  (float64)
from jaxcab import cosmology as jc
from jaxcab.lensing import hessian
from jaxcab.mass.base import StackedLens, stack
from jaxcab.mass.nfw import NFW, m200_to_angles

mp = pytest.importorskip("mpmath")
mp.mp.dps = 50
MP_STEP = mp.mpf("1e-15")  # central differences: error ~1e-30, rounding ~1e-35

LENS = LensModel(["NFW"])


# ---------------------------------------------------------------- 50-digit reference


def _mp_c(x):
    if x < 1:
        return mp.acosh(1 / x) / mp.sqrt(1 - x * x)
    if x > 1:
        return mp.acos(1 / x) / mp.sqrt(x * x - 1)
    return mp.mpf(1)


def mp_nfw(X, Y, Rs, a, cx=0, cy=0):
    """(alpha_x, alpha_y, psi, kappa, f_xx, f_xy, f_yy) from the closed forms, as mpf."""
    X, Y, Rs, a, cx, cy = (mp.mpf(v) for v in (X, Y, Rs, a, cx, cy))
    g1 = 1 - mp.log(2)
    dx, dy = X - cx, Y - cy
    r = mp.sqrt(dx * dx + dy * dy)
    x = r / Rs
    c = _mp_c(x)
    g = mp.log(x / 2) + c
    f = mp.mpf(1) / 3 if x == 1 else (1 - c) / (x * x - 1)
    h = mp.log(x / 2) ** 2 + (x * x - 1) * c * c
    alpha = a * g / (g1 * x)
    kappa = a * f / (2 * g1 * Rs)
    psi = a * Rs * h / (2 * g1)
    # radial lens: f_ij = (alpha/r) delta_ij + (2 kappa - 2 alpha/r) x_i x_j / r^2
    ar = alpha / r
    b = (2 * kappa - 2 * ar) / r**2
    return (
        alpha * dx / r,
        alpha * dy / r,
        psi,
        kappa,
        ar + b * dx * dx,
        b * dx * dy,
        ar + b * dy * dy,
    )


def _ours(m, X, Y):
    ax, ay = m.deflection(X, Y)
    f_xx, f_xy, f_yx, f_yy = hessian(m, X, Y)
    return ax, ay, m.potential(X, Y), m.convergence(X, Y), f_xx, f_xy, f_yx, f_yy


# (alpha_x, alpha_y, psi, kappa, f_xx, f_xy, f_yx, f_yy), compiled once per shape: eager
# dispatch of the branchy profile is slow on a shared 2-core machine (jit == eager is tested).
_ours_jit = eqx.filter_jit(_ours)


def ours(m, X, Y):
    return _ours_jit(m, jnp.asarray(X), jnp.asarray(Y))  # arrays, so floats don't recompile


# Points at x = r / R_s given exactly: R_s = 1.5, centre 0, (X, Y) = R_s x (0.6, 0.8) except x = 1
# on the axis (then r / R_s is exactly 1.0 in floating point).
RS, ALPHA = 1.5, 0.7
SPECIAL_X = [1.0, 1 + 1e-9, 1 - 1e-9, 1 + 1e-6, 1 - 1e-6, 1.04, 0.96, 1.1, 0.9]
SPECIAL_X += [1e-3, 1e-5, 1e-9, 30.0]  # 1.04 / 0.96: inside the series branch, near its edge


def _special_point(xv):
    if xv == 1.0:
        return RS * 1.0, 0.0
    return RS * xv * 0.6, RS * xv * 0.8


# ---------------------------------------------------------------- values


def _random_case(rng, n_pts=16):
    Rs = rng.uniform(0.05, 3.0)
    a = rng.uniform(0.01, 2.0)
    cx, cy = rng.uniform(-0.5, 0.5, 2)
    xs = np.exp(rng.uniform(np.log(0.01), np.log(10.0), n_pts))
    # a few near x = 1, where lenstronomy still holds 1e-8 (|x - 1| >= 3e-4; see below)
    xs[:4] = 1.0 + rng.choice([-1, 1], 4) * rng.uniform(3e-4, 3e-3, 4)
    phi = rng.uniform(0, 2 * np.pi, n_pts)
    return Rs, a, cx, cy, cx + Rs * xs * np.cos(phi), cy + Rs * xs * np.sin(phi)


def test_values_vs_lenstronomy(rng):
    """Deflection, potential, autodiff Hessian, convergence: 24 parameter sets x 16 points.

    Tolerance 1e-8 relative (both analytic); the Hessian relative to its largest component
    at each point. Measured worst: ~3e-11 (set by lenstronomy's cancellations at x ~ 0.01).
    """
    for _ in range(24):
        Rs, a, cx, cy, X, Y = _random_case(rng)
        kw = [dict(Rs=Rs, alpha_Rs=a, center_x=cx, center_y=cy)]
        m = NFW(Rs, a, cx, cy)
        lx, ly = LENS.alpha(X.copy(), Y.copy(), kw)
        lpsi = LENS.potential(X.copy(), Y.copy(), kw)
        lH = np.array(LENS.hessian(X.copy(), Y.copy(), kw))
        ax, ay, psi, kappa, *H = ours(m, X, Y)
        norm = np.hypot(lx, ly)
        np.testing.assert_array_less(np.abs(ax - lx) / norm, 1e-8)
        np.testing.assert_array_less(np.abs(ay - ly) / norm, 1e-8)
        np.testing.assert_allclose(psi, lpsi, rtol=1e-8, atol=0)
        scale = np.abs(lH).max(axis=0)
        np.testing.assert_array_less(np.abs(np.array(H) - lH) / scale, 1e-8)
        np.testing.assert_allclose(kappa, 0.5 * (lH[0] + lH[3]), rtol=1e-8)


@pytest.mark.parametrize("xv", SPECIAL_X)
def test_values_vs_mpmath(xv):
    """x = 1 exactly, 1 +- 1e-9, 1 +- 1e-6, x -> 0, large x: all to 1e-12 relative."""
    X, Y = _special_point(xv)
    ax, ay, psi, kappa, f_xx, f_xy, _, f_yy = ours(NFW(RS, ALPHA), X, Y)
    got = [float(v) for v in (ax, ay, psi, kappa, f_xx, f_xy, f_yy)]
    ref = [float(v) for v in mp_nfw(X, Y, RS, ALPHA)]
    a_norm = np.hypot(ref[0], ref[1])
    h_norm = max(abs(v) for v in ref[4:])
    # the potential as x -> 0 is O(x² ln² x) (1.8e-17 at x = 1e-9) and its float64 evaluation
    # under jit (XLA reassociates the log1p forms) is good to ~2e-11 relative there
    rtol = [1e-12, 1e-12, 1e-10, 1e-12, 1e-12, 1e-12, 1e-12]
    for i, scale in enumerate([a_norm, a_norm, ref[2], ref[3], h_norm, h_norm, h_norm]):
        assert abs(got[i] - ref[i]) <= rtol[i] * abs(scale), (i, got[i], ref[i])


def test_lenstronomy_near_x1_and_centre():
    """Documents where lenstronomy 1.14.2 is *not* a reference (so no 1e-8 test there).

    Its closed forms cancel: at x = 1 +- 1e-9 the Hessian is wrong at O(0.1) relative
    (F = (1 - C) / (x^2 - 1) with C from arccosh(1/x) ~ sqrt(2 eps)), at 1 +- 1e-6 at ~1e-5;
    for x < 1e-3 the deflection and potential lose digits (ln(x/2) + arccosh(1/x) cancels;
    at x = 1e-9 the potential is off by orders of magnitude). Ours matches mpmath there
    (``test_values_vs_mpmath``).
    """
    kw = [dict(Rs=RS, alpha_Rs=ALPHA, center_x=0.0, center_y=0.0)]
    for xv, min_err in [(1 + 1e-9, 1e-3), (1 - 1e-9, 1e-3), (1e-9, 1e-3)]:
        X, Y = _special_point(xv)
        ref = [float(v) for v in mp_nfw(X, Y, RS, ALPHA)]
        lH = np.array(LENS.hessian(np.array([X]), np.array([Y]), kw))[:, 0]
        lpsi = LENS.potential(np.array([X]), np.array([Y]), kw)[0]
        err = max(
            np.max(np.abs(lH[[0, 1, 3]] - np.array(ref[4:]))) / max(abs(v) for v in ref[4:]),
            abs(lpsi - ref[2]) / abs(ref[2]),
        )
        assert err > min_err


def _scalar_outputs(p):
    """alpha_x, alpha_y, psi, kappa and f_xx, f_xy as functions of (R_s, alpha_Rs, cx, cy, X, Y)."""
    lens = NFW(p[0], p[1], p[2], p[3])
    X, Y = p[4], p[5]
    ax, ay = lens.deflection(X, Y)
    f_xx, f_xy, _, _ = hessian(lens, X, Y)
    return jnp.stack([ax, ay, lens.potential(X, Y), lens.convergence(X, Y), f_xx, f_xy])


_JAC_FWD = jax.jit(jax.jacfwd(_scalar_outputs))
_JAC_REV = jax.jit(jax.jacrev(_scalar_outputs))


def JAC_OUTPUTS(p):
    """Jacobian of ``_scalar_outputs`` by forward mode, checked equal to reverse mode.

    Reverse mode is where a NaN in an unselected ``where`` branch would surface (0 * NaN).
    """
    fwd, rev = np.asarray(_JAC_FWD(p)), np.asarray(_JAC_REV(p))
    np.testing.assert_allclose(rev, fwd, rtol=1e-12, atol=1e-12 * np.abs(fwd).max())
    return fwd


def test_centre_pixel():
    """At r = 0: deflection 0, potential 0 (exact limits), kappa = +inf; gradients finite.

    alpha(0) = 0 and psi(0) = 0 for every (R_s, alpha_Rs), so their derivatives with respect to
    both are exactly 0; grad_theta psi = alpha = 0. The Hessian diverges logarithmically at the
    centre: autodiff returns 0 there (as for the SIS) and finite values next to it.
    """
    cx, cy = 0.3, -0.2
    ax, ay, psi, kappa, *H = ours(NFW(RS, ALPHA, cx, cy), cx, cy)
    assert float(ax) == 0.0 and float(ay) == 0.0 and float(psi) == 0.0
    assert float(kappa) == np.inf
    assert np.all(np.isfinite(np.array(H)))
    p = jnp.array([RS, ALPHA, cx, cy, cx, cy])
    J = np.asarray(JAC_OUTPUTS(p))  # rows alpha_x, alpha_y, psi, kappa, f_xx, f_xy
    assert np.all(np.isfinite(J))
    np.testing.assert_array_equal(J[:3, :2], 0.0)  # d(alpha, psi)/d(R_s, alpha_Rs)
    np.testing.assert_array_equal(J[2, 4:], 0.0)  # grad psi = alpha(0) = 0
    # next to the centre everything is finite, the Hessian large (log divergence)
    *_, f_xx, _, _, _ = ours(NFW(RS, ALPHA, cx, cy), cx + 1e-12, cy)
    assert np.isfinite(f_xx) and f_xx > 10.0
    for offset in (1e-12, 1e-45):  # r / R_s down to 1e-50 is evaluated, below it is the centre
        assert np.all(np.isfinite(np.asarray(JAC_OUTPUTS(p.at[4].add(offset)))))


# ---------------------------------------------------------------- gradients


def test_gradients_vs_finite_differences(rng):
    """Jacobian w.r.t. every parameter and the position vs central differences (h = 1e-5).

    Tolerance 1e-7 relative to the largest entry of each row (FD truncation ~h^2, rounding
    ~eps/h; measured ~1e-9).
    """
    jac, f = JAC_OUTPUTS, jax.jit(_scalar_outputs)
    for _ in range(6):
        Rs, a, cx, cy = rng.uniform(0.2, 2.0), rng.uniform(0.1, 1.5), *rng.uniform(-0.3, 0.3, 2)
        xv = np.exp(rng.uniform(np.log(0.05), np.log(5.0)))
        phi = rng.uniform(0, 2 * np.pi)
        p = np.array([Rs, a, cx, cy, cx + Rs * xv * np.cos(phi), cy + Rs * xv * np.sin(phi)])
        J = np.asarray(jac(jnp.asarray(p)))
        step = 1e-5
        fd = np.stack(
            [
                (
                    np.asarray(f(jnp.asarray(p + step * e)))
                    - np.asarray(f(jnp.asarray(p - step * e)))
                )
                / (2 * step)
                for e in np.eye(6)
            ],
            axis=1,
        )
        scale = np.abs(fd).max(axis=1, keepdims=True)
        np.testing.assert_array_less(np.abs(J - fd) / scale, 1e-7)


@pytest.mark.parametrize("xv", [1.0, 1 + 1e-9, 1 - 1e-9, 0.96, 1.1, 0.5, 1e-5])
def test_gradients_at_special_points_vs_mpmath(xv):
    """d/d(R_s, alpha_Rs, X, Y) of alpha_x, psi, kappa, f_xx at x = 1, 1 +- 1e-9, ... 1e-5.

    Reference: 50-digit numerical derivatives of the closed forms; tolerance 1e-10 relative to
    the largest entry of each row (measured ~1e-15).
    """
    X, Y = _special_point(xv)
    p = jnp.array([RS, ALPHA, 0.0, 0.0, X, Y])
    J = np.asarray(JAC_OUTPUTS(p))[[0, 2, 3, 4]][:, [0, 1, 4, 5]]
    assert np.all(np.isfinite(J))
    base = [RS, ALPHA, X, Y]
    ref = np.zeros((4, 4))
    for j in range(4):

        def fn(t, j=j):
            args = list(base)
            args[j] = t
            return mp_nfw(args[2], args[3], args[0], args[1])

        for i, k in enumerate([0, 2, 3, 4]):
            # explicit step: mpmath's default step is so small that at x = 1 it hits the
            # cancellation of the closed forms even at 50 digits
            ref[i, j] = float(mp.diff(lambda t, k=k: fn(t)[k], mp.mpf(base[j]), h=MP_STEP))
    scale = np.abs(ref).max(axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(J - ref) / scale, 1e-10)


# ---------------------------------------------------------------- invariants


def test_potential_gradient_laplacian_and_symmetry(rng):
    """grad psi = alpha; laplacian psi (autodiff of psi) = 2 kappa; f_xy = f_yx.

    Includes x = 1 exactly and 1 +- 1e-9 (series branch) and points across the branch edges
    |x^2 - 1| = 0.1. Tolerances 1e-12 relative (all exact up to rounding).
    """
    Rs, a, cx, cy = 0.8, 0.4, 0.1, -0.05
    m = NFW(Rs, a, cx, cy)
    xs = np.concatenate(
        [[1.0, 1 + 1e-9, 1 - 1e-9, np.sqrt(0.9), np.sqrt(1.1)], np.exp(rng.uniform(-5, 2.5, 11))]
    )
    phi = np.concatenate([[0.0] * 5, rng.uniform(0, 2 * np.pi, 11)])
    X, Y = cx + Rs * xs * np.cos(phi), cy + Rs * xs * np.sin(phi)
    X[0], Y[0] = cx + Rs, cy

    pts = jnp.stack([X, Y], -1)
    grad_psi = jax.jit(jax.vmap(jax.grad(lambda t: m.potential(t[0], t[1]))))(pts)
    ax, ay, _, kappa, f_xx, f_xy, f_yx, f_yy = (np.asarray(v) for v in ours(m, X, Y))
    norm = np.hypot(ax, ay)
    np.testing.assert_array_less(np.abs(grad_psi[:, 0] - ax) / norm, 1e-12)
    np.testing.assert_array_less(np.abs(grad_psi[:, 1] - ay) / norm, 1e-12)

    hess_psi = jax.jit(jax.vmap(jax.hessian(lambda t: m.potential(t[0], t[1]))))(pts)
    np.testing.assert_allclose(0.5 * (hess_psi[:, 0, 0] + hess_psi[:, 1, 1]), kappa, rtol=1e-12)

    np.testing.assert_allclose(0.5 * (f_xx + f_yy), kappa, rtol=1e-12)
    np.testing.assert_allclose(f_xy, f_yx, rtol=1e-12, atol=1e-14 * np.abs(f_xx).max())


def test_jit_equals_eager(rng):
    Rs, a, cx, cy, X, Y = _random_case(rng)
    m = NFW(Rs, a, cx, cy)

    def everything(lens, X, Y):
        return (*lens.deflection(X, Y), lens.potential(X, Y), lens.convergence(X, Y))

    eager = everything(m, X, Y)
    jitted = eqx.filter_jit(everything)(m, X, Y)
    for e, j in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(j, e, rtol=1e-14, atol=0)


def test_vmap_stack_equals_loop(rng):
    """A stacked batch of 5 halos: StackedLens sums and a vmap over the batch equal loops."""
    halos = [NFW(*rng.uniform(0.05, 1.0, 2), *rng.uniform(-1, 1, 2)) for _ in range(5)]
    X, Y = rng.uniform(-1.5, 1.5, (2, 16))  # 16 points everywhere: one compile per model type
    st = stack(halos)
    loop = [sum(vals) for vals in zip(*(ours(h, X, Y) for h in halos), strict=True)]
    for got, ref in zip(ours(st, X, Y), loop, strict=True):
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)
    per_halo = eqx.filter_jit(eqx.filter_vmap(lambda h: _ours(h, X, Y)))(st.profiles)
    for i, h in enumerate(halos):
        for got, ref in zip(per_halo, ours(h, X, Y), strict=True):
            np.testing.assert_allclose(got[i], ref, rtol=1e-13, atol=1e-15)


# ---------------------------------------------------------------- physical parametrisation


def _random_halo(rng):
    m200 = 10 ** rng.uniform(7, 9)
    c200 = rng.uniform(5, 30)
    zl = rng.uniform(0.3, 1.0)
    zs = zl + rng.uniform(0.2, 2.5)
    return m200, c200, zl, zs


@pytest.mark.parametrize(
    "cosmo", [Planck18, FlatLambdaCDM(H0=72.0, Om0=0.27, Ob0=0.045)], ids=["Planck18", "flat72"]
)
def test_from_m200_vs_lenstronomy(rng, cosmo):
    """(R_s, alpha_Rs) vs LensCosmo.nfw_physical2angle, 20 halos, same astropy object: 1e-8.

    Measured ~3e-10: lenstronomy's rho_crit is astropy's, truncated to 2.77536627e11 h^2.
    """
    for _ in range(20):
        m200, c200, zl, zs = _random_halo(rng)
        ref = LensCosmo(zl, zs, cosmo).nfw_physical2angle(m200, c200)
        h = NFW.from_m200(m200, c200, zl, zs, center_x=0.1, center_y=-0.2, cosmology=cosmo)
        np.testing.assert_allclose([float(h.R_s), float(h.alpha_Rs)], ref, rtol=1e-8)
        assert float(h.center_x) == 0.1 and float(h.center_y) == -0.2


def test_from_m200_default_cosmology_is_planck18():
    a = NFW.from_m200(1e8, 15.0, 0.6, 1.9)
    b = NFW.from_m200(1e8, 15.0, 0.6, 1.9, cosmology=Planck18)
    assert float(a.R_s) == float(b.R_s) and float(a.alpha_Rs) == float(b.alpha_Rs)


def test_from_m200_physical_consistency(rng):
    """Independent of lenstronomy: the projected mass inside R_s and R200 come back.

    M_2d(< R_s) = pi R_s alpha_Rs Sigma_crit [M_sun/arcsec^2] must equal
    M200 (1 - ln 2) / (ln(1 + c) - c / (1 + c)); c200 R_s must be R200 with
    M200 = (800 pi / 3) rho_crit R200^3. Both exact up to rounding (1e-12).
    """
    for _ in range(5):
        m200, c200, zl, zs = _random_halo(rng)
        h = NFW.from_m200(m200, c200, zl, zs)
        m2d = np.pi * float(h.R_s) * float(h.alpha_Rs) * jc.sigma_crit_arcsec2(zl, zs)
        mc = np.log1p(c200) - c200 / (1 + c200)
        np.testing.assert_allclose(m2d, m200 * (1 - np.log(2)) / mc, rtol=1e-12)
        r200_mpc = c200 * float(h.R_s) / jc.arcsec_per_kpc(zl) * 1e-3
        np.testing.assert_allclose(
            800 * np.pi / 3 * jc.rho_crit(zl) * r200_mpc**3, m200, rtol=1e-12
        )


def test_from_m200_arrays_give_a_stackable_batch(rng):
    m200 = 10 ** rng.uniform(7, 9, 5)
    c200 = rng.uniform(5, 30, 5)
    cx, cy = rng.uniform(-1, 1, (2, 5))
    batch = StackedLens(NFW.from_m200(m200, c200, 0.6, 1.9, center_x=cx, center_y=cy))
    singles = [NFW.from_m200(m200[i], c200[i], 0.6, 1.9, cx[i], cy[i]) for i in range(5)]
    X, Y = rng.uniform(-1, 1, (2, 16))
    loop = [sum(vals) for vals in zip(*(ours(h, X, Y) for h in singles), strict=True)]
    for got, ref in zip(ours(batch, X, Y), loop, strict=True):
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)
    # scalar mass, array of centres: the fields broadcast
    same_mass = NFW.from_m200(1e8, 12.0, 0.6, 1.9, center_x=cx, center_y=0.0)
    assert same_mass.R_s.shape == same_mass.center_y.shape == (5,)
    np.testing.assert_array_equal(same_mass.center_x, cx)


def test_cosmology_helpers_vs_lenstronomy_and_astropy():
    """Distances, Sigma_crit (lenstronomy constants), rho_crit, arcsec per kpc."""
    cosmo = FlatLambdaCDM(H0=68.0, Om0=0.31)
    for cos in (Planck18, cosmo):
        for zl, zs in [(0.6, 1.9), (0.35, 0.9), (1.0, 3.2)]:
            lc = LensCosmo(zl, zs, cos)
            np.testing.assert_allclose(jc.D_d(zl, cos), lc.dd, rtol=1e-12)
            np.testing.assert_allclose(jc.D_s(zs, cos), lc.ds, rtol=1e-12)
            np.testing.assert_allclose(jc.D_ds(zl, zs, cos), lc.dds, rtol=1e-12)
            np.testing.assert_allclose(jc.sigma_crit(zl, zs, cos), lc.sigma_crit, rtol=1e-12)
            np.testing.assert_allclose(
                jc.sigma_crit_arcsec2(zl, zs, cos), lc.sigma_crit_angle, rtol=1e-12
            )
            h = cos.H0.value / 100
            np.testing.assert_allclose(
                jc.rho_crit(zl, cos), NFWParam(cos).rhoc_z(zl) * h**2, rtol=1e-8
            )
            np.testing.assert_allclose(
                jc.rho_crit(zl, cos), cos.critical_density(zl).to_value(u.M_sun / u.Mpc**3)
            )
            np.testing.assert_allclose(
                jc.arcsec_per_kpc(zl, cos),
                cos.arcsec_per_kpc_proper(zl).to_value(u.arcsec / u.kpc),
                rtol=1e-8,
            )
            # with astropy's (CODATA 2018 / IAU) constants Sigma_crit differs by ~2.8e-4
            from astropy import constants as ac

            sc_astropy = (
                (ac.c**2 / (4 * np.pi * ac.G) * cos.angular_diameter_distance(zs))
                / (cos.angular_diameter_distance(zl) * cos.angular_diameter_distance(zl, zs))
            ).to_value(u.M_sun / u.Mpc**2)
            rel = abs(jc.sigma_crit(zl, zs, cos) / sc_astropy - 1)
            assert 1e-5 < rel < 1e-3
    assert jc.default_cosmology() is Planck18
    np.testing.assert_allclose(jc.D_d(0.6), Planck18.angular_diameter_distance(0.6).value)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(R_s=0.0, alpha_Rs=1.0),
        dict(R_s=-0.5, alpha_Rs=1.0),
        dict(R_s=np.nan, alpha_Rs=1.0),
        dict(R_s=1.0, alpha_Rs=-0.1),
        dict(R_s=1.0, alpha_Rs=np.inf),
        dict(R_s=1.0, alpha_Rs=0.1, center_x=np.nan),
        dict(R_s=1.0, alpha_Rs=0.1, center_y=np.inf),
    ],
)
def test_nfw_bad_input(kwargs):
    with pytest.raises(ValueError, match="NFW"):
        NFW(**kwargs)


@pytest.mark.parametrize(
    "args",
    [
        (0.0, 10.0, 0.6, 1.9),
        (-1e8, 10.0, 0.6, 1.9),
        (np.nan, 10.0, 0.6, 1.9),
        (1e8, 0.0, 0.6, 1.9),
        (1e8, -3.0, 0.6, 1.9),
        (1e8, np.inf, 0.6, 1.9),
        (1e8, 10.0, 0.6, 0.6),
        (1e8, 10.0, 0.6, 0.4),
        (1e8, 10.0, 0.0, 1.9),
        (1e8, 10.0, np.nan, 1.9),
        (1e8, 10.0, 0.6, np.inf),
        (np.array([1e8, -1.0]), 10.0, 0.6, 1.9),
    ],
)
def test_from_m200_bad_input(args):
    with pytest.raises(ValueError):
        NFW.from_m200(*args)
    with pytest.raises(ValueError):
        m200_to_angles(*args)


def test_cosmology_bad_input():
    with pytest.raises(ValueError, match="z_source"):
        jc.sigma_crit(1.0, 0.5)
    with pytest.raises(ValueError, match="z_source"):
        jc.D_ds(0.5, 0.5)
    with pytest.raises(ValueError, match="z"):
        jc.arcsec_per_kpc(0.0)
    with pytest.raises(ValueError, match="z"):
        jc.rho_crit(np.nan)
    with pytest.raises(TypeError, match="cosmology"):
        NFW.from_m200(1e8, 10.0, 0.6, 1.9, cosmology="Planck18")
