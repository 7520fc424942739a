"""Source light profiles: Sérsic (exact and lenstronomy b_n), shapelets, composition.

Reference: lenstronomy 1.14.2 ``LightModel`` (analytic there, so values agree to ~1e-15; the
tolerance 1e-8 leaves room for rounding only). Gradients: central finite differences in float64.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import lenstronomy.Util.param_util as param_util
import numpy as np
import pytest
import scipy.special as sp
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.LightModel.Profiles.shapelets import ShapeletSet

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import ray_shoot
from jaxcab.light.base import CompositeLight, LightProfile
from jaxcab.light.sersic import Sersic, b_n_approx, b_n_exact
from jaxcab.light.shapelets import Shapelets, hermite_functions, shapelet_orders
from jaxcab.mass.shear import Shear
from jaxcab.mass.sis import SIS

RTOL = 1e-8


# ----------------------------------------------------------------------------- helpers


def _random_sersic(rng, b_n="exact"):
    return Sersic(
        amp=rng.uniform(0.5, 5.0),
        R_sersic=rng.uniform(0.1, 0.8),
        n_sersic=rng.uniform(0.6, 7.5),
        q=rng.uniform(0.3, 1.0),
        phi=rng.uniform(-np.pi, np.pi),
        center_x=rng.uniform(-0.2, 0.2),
        center_y=rng.uniform(-0.2, 0.2),
        b_n=b_n,
    )


def _random_shapelets(rng, n_max=5):
    n_basis = (n_max + 1) * (n_max + 2) // 2
    return Shapelets(
        n_max,
        beta=rng.uniform(0.05, 0.3),
        center_x=rng.uniform(-0.1, 0.1),
        center_y=rng.uniform(-0.1, 0.1),
        coefficients=rng.normal(size=n_basis),
    )


def _sersic_kwargs(s: Sersic) -> dict:
    e1, e2 = param_util.phi_q2_ellipticity(float(s.phi), float(s.q))
    return dict(
        amp=float(s.amp),
        R_sersic=float(s.R_sersic),
        n_sersic=float(s.n_sersic),
        e1=e1,
        e2=e2,
        center_x=float(s.center_x),
        center_y=float(s.center_y),
    )


def _shapelet_kwargs(s: Shapelets) -> dict:
    return dict(
        amp=np.asarray(s.coefficients),
        n_max=s.n_max,
        beta=float(s.beta),
        center_x=float(s.center_x),
        center_y=float(s.center_y),
    )


def _sersic_points(rng, s, n=200, half=1.5):
    """Random points, away from lenstronomy's 1e-4" centre smoothing."""
    x = rng.uniform(-half, half, n)
    y = rng.uniform(-half, half, n)
    keep = np.sqrt(np.asarray(s.elliptical_radius_squared(x, y))) * float(s.R_sersic) > 1e-3
    return x[keep], y[keep]


_weighted_sb = eqx.filter_jit(lambda m, x, y, w: jnp.sum(w * m.surface_brightness(x, y)))
_grad_params = eqx.filter_jit(eqx.filter_grad(_weighted_sb))
_grad_position = jax.jit(jax.grad(_weighted_sb, argnums=(1, 2)))


def _check_grad_fd(model, x, y, rng, rtol, rel_step=1e-6, max_entries=6):
    """Gradients of sum(w * I(x, y)) (random w) w.r.t. every parameter and every point vs
    central finite differences."""
    w = rng.normal(size=np.shape(x))
    f = lambda m: float(_weighted_sb(m, x, y, w))
    grads = _grad_params(model, x, y, w)
    g_leaves = jax.tree.leaves(eqx.filter(grads, eqx.is_array))
    p_leaves, treedef = jax.tree.flatten(eqx.filter(model, eqx.is_array))
    static = eqx.filter(model, eqx.is_array, inverse=True)
    assert len(g_leaves) == len(p_leaves)
    for k, (g, p) in enumerate(zip(g_leaves, p_leaves, strict=True)):
        p = np.asarray(p, dtype=float)
        g = np.asarray(g, dtype=float).reshape(p.shape)
        for idx in list(np.ndindex(p.shape))[:max_entries]:
            h = rel_step * max(abs(p[idx]), 0.1)

            def shifted(d, k=k, idx=idx):
                new = list(p_leaves)
                new[k] = p_leaves[k].at[idx].add(d)
                return eqx.combine(jax.tree.unflatten(treedef, new), static)

            fd = (f(shifted(h)) - f(shifted(-h))) / (2 * h)
            scale = max(abs(fd), abs(float(g[idx])), 1e-3)
            assert abs(float(g[idx]) - fd) < rtol * scale, (k, idx, float(g[idx]), fd)
    # position: d/dx_i of sum(w I) = w_i dI/dx(x_i)
    gx, gy = _grad_position(model, x, y, w)
    h = 1e-6
    sb = eqx.filter_jit(lambda m, x, y: m.surface_brightness(x, y))
    fdx = w * (sb(model, x + h, y) - sb(model, x - h, y)) / (2 * h)
    fdy = w * (sb(model, x, y + h) - sb(model, x, y - h)) / (2 * h)
    np.testing.assert_allclose(gx, fdx, rtol=rtol, atol=rtol * np.max(np.abs(gx)))
    np.testing.assert_allclose(gy, fdy, rtol=rtol, atol=rtol * np.max(np.abs(gy)))


# ----------------------------------------------------------------------------- b_n


def test_b_n_exact_solves_half_light_condition():
    n = np.linspace(0.5, 8.0, 61)
    b = np.asarray(b_n_exact(jnp.asarray(n)))
    # the defining condition, evaluated by scipy (independent of the JAX gammainc used inside)
    assert np.max(np.abs(sp.gammainc(2 * n, b) - 0.5)) < 1e-12
    np.testing.assert_allclose(b, sp.gammaincinv(2 * n, 0.5), rtol=1e-12)
    # n = 1/2: P(1, b) = 1 - e^-b = 1/2, so b = ln 2
    assert abs(float(b_n_exact(0.5)) - np.log(2.0)) < 1e-14


def test_b_n_exact_gradient_first_and_second():
    g = jax.jit(jax.grad(b_n_exact))
    gg = jax.jit(jax.grad(jax.grad(b_n_exact)))
    for n in [0.5, 0.9, 2.0, 4.0, 8.0]:
        h = 1e-5
        fd = (sp.gammaincinv(2 * (n + h), 0.5) - sp.gammaincinv(2 * (n - h), 0.5)) / (2 * h)
        assert abs(float(g(n)) - fd) < 1e-8
        h2 = 1e-4
        fd2 = (float(g(n + h2)) - float(g(n - h2))) / (2 * h2)
        assert abs(float(gg(n)) - fd2) < 1e-7 * max(1.0, abs(fd2))


def test_b_n_exact_vs_lenstronomy_approx():
    n = np.linspace(0.5, 8.0, 151)
    exact = np.asarray(b_n_exact(jnp.asarray(n)))
    approx = np.asarray(b_n_approx(jnp.asarray(n)))
    np.testing.assert_allclose(approx, 1.9992 * n - 0.3271, rtol=1e-15)
    diff = approx - exact
    # lenstronomy's fit is poorest at n = 1/2 (0.6725 vs ln 2 = 0.6931); 6.2e-3 at n = 1;
    # below 1.5e-3 (2e-4 relative) for n >= 2
    assert abs(diff[0] - (0.6725 - np.log(2.0))) < 1e-12
    assert np.max(np.abs(diff)) < 0.021
    assert np.max(np.abs(diff[n >= 2.0])) < 1.5e-3
    # and the half-light fraction it implies, P(2n, b_approx), is off by up to ~1%
    frac = sp.gammainc(2 * n, approx)
    assert 0.005 < np.max(np.abs(frac - 0.5)) < 0.02


# ----------------------------------------------------------------------------- Sérsic


def test_sersic_matches_lenstronomy(rng):
    lm = LightModel(["SERSIC_ELLIPSE"])
    for _ in range(6):
        s = _random_sersic(rng, b_n="approx")
        x, y = _sersic_points(rng, s)
        ref = lm.surface_brightness(x, y, [_sersic_kwargs(s)])
        np.testing.assert_allclose(s.surface_brightness(x, y), ref, rtol=RTOL, atol=0)


def test_sersic_exact_differs_from_approx_only_through_b_n(rng):
    s = _random_sersic(rng, b_n="exact")
    x, y = _sersic_points(rng, s, n=50)
    u = np.asarray(s.elliptical_radius_squared(x, y))
    b = float(b_n_exact(s.n_sersic))
    expected = float(s.amp) * np.exp(-b * (u ** (0.5 / float(s.n_sersic)) - 1.0))
    np.testing.assert_allclose(s.surface_brightness(x, y), expected, rtol=1e-13)
    # at R = R_sersic the value is amp whatever b_n
    c, sn = np.cos(float(s.phi)), np.sin(float(s.phi))
    r1 = float(s.R_sersic) / np.sqrt(float(s.q))  # on the major axis
    for method in ("exact", "approx"):
        t = dataclasses.replace(s, b_n=method)
        val = t.surface_brightness(float(s.center_x) + c * r1, float(s.center_y) + sn * r1)
        assert abs(float(val) / float(s.amp) - 1.0) < 1e-13


def test_sersic_centre_finite_and_lenstronomy_smoothing(rng):
    s = _random_sersic(rng, b_n="approx")
    cx, cy = float(s.center_x), float(s.center_y)
    centre = s.surface_brightness(cx, cy)
    assert abs(float(centre) / (float(s.amp) * np.exp(float(s.b_n_value))) - 1.0) < 1e-14
    # lenstronomy floors R at 1e-4": its centre value is ours at elliptical radius 1e-4"
    lm = LightModel(["SERSIC_ELLIPSE"])
    ref_centre = lm.surface_brightness(np.array([cx]), np.array([cy]), [_sersic_kwargs(s)])
    r1 = 1e-4 / np.sqrt(float(s.q))
    at_floor = s.surface_brightness(cx + np.cos(float(s.phi)) * r1, cy + np.sin(float(s.phi)) * r1)
    np.testing.assert_allclose(ref_centre, at_floor, rtol=1e-10)
    assert float(ref_centre[0]) < float(centre)

    # values and gradients (all parameters and position) finite at and next to the centre
    f = lambda m, x, y: m.surface_brightness(x, y)
    for d in (0.0, 1e-200, 1e-12):
        for method in ("exact", "approx"):
            m = dataclasses.replace(s, b_n=method)
            assert np.isfinite(float(f(m, cx + d, cy)))
            g_model = eqx.filter_grad(f)(m, cx + d, cy)
            g_pos = jax.grad(lambda a, b, m=m: f(m, a, b), argnums=(0, 1))(cx + d, cy)
            assert all(np.isfinite(float(v)) for v in jax.tree.leaves(g_model))
            assert all(np.isfinite(float(v)) for v in g_pos)


@pytest.mark.parametrize("n, tol", [(0.5, 2e-4), (1.0, 2e-4), (4.0, 2e-4), (8.0, 3e-3)])
def test_sersic_half_light_radius(n, tol):
    """Flux inside the ellipse R < R_sersic (midpoint rule, 1000² cells) = half the total."""
    q, r_s, phi, cx, cy = 0.6, 0.3, 0.4, 0.1, -0.05
    half = r_s / np.sqrt(q) * 1.001
    cells = 1000
    h = 2 * half / cells
    g = -half + h * (np.arange(cells) + 0.5)
    X, Y = np.meshgrid(g + cx, g + cy)

    def inside_fraction(s):
        inside = s.elliptical_radius_squared(X, Y) < 1.0
        return float(jnp.sum(jnp.where(inside, s.surface_brightness(X, Y), 0.0)) * h * h) / float(
            s.total_flux()
        )

    s = Sersic(1.3, r_s, n, q, phi, cx, cy)
    assert abs(inside_fraction(s) - 0.5) < tol * 0.5
    if n == 0.5:  # the same integral sees the 2% offset of lenstronomy's b_n at n = 1/2
        approx = dataclasses.replace(s, b_n="approx")
        assert abs(inside_fraction(approx) - 0.5) > 0.005


def test_sersic_total_flux_on_grid():
    s = Sersic(2.0, 0.25, 1.0, 0.7, -0.3, 0.05, 0.02)
    g = np.linspace(-4.0, 4.0, 1601)
    h = g[1] - g[0]
    X, Y = np.meshgrid(g, g)
    total = float(jnp.sum(s.surface_brightness(X, Y)) * h * h)
    assert abs(total / float(s.total_flux()) - 1.0) < 1e-4


@pytest.mark.parametrize("method", ["exact", "approx"])
def test_sersic_gradients_vs_finite_differences(rng, method):
    for _ in range(2):
        s = _random_sersic(rng, b_n=method)
        x, y = _sersic_points(rng, s, n=12, half=1.0)
        _check_grad_fd(s, x, y, rng, rtol=1e-6)


def test_sersic_validation():
    good = dict(amp=1.0, R_sersic=0.3, n_sersic=2.0, q=0.7, phi=0.1)
    Sersic(**good)
    Sersic(**{**good, "n_sersic": 0.5, "q": 1.0})
    Sersic(**{**good, "n_sersic": 8.0})
    for key, bad in [
        ("n_sersic", 0.49),
        ("n_sersic", 8.01),
        ("q", 0.0),
        ("q", 1.01),
        ("R_sersic", 0.0),
        ("R_sersic", -0.1),
        ("amp", np.nan),
        ("center_x", np.inf),
    ]:
        with pytest.raises(ValueError, match=key):
            Sersic(**{**good, key: bad})
    with pytest.raises(ValueError, match="b_n"):
        Sersic(**good, b_n="ciotti")
    for bad in (-0.01, np.inf, "0.01"):
        with pytest.raises(ValueError, match="core"):
            Sersic(**good, core=bad)


def test_cored_sersic_is_smooth_at_a_sample_on_its_centre():
    # n = 4: without a core d I / d centre diverges as r^(1/4 - 1) next to the centre (and
    # is set to 0 on it); with a core it is finite, matches finite differences and is small
    x, y = jnp.array([0.0, 0.02, -0.5]), jnp.array([0.0, 0.01, 0.3])
    core = 0.004

    def f(c, core):
        s = Sersic(1.0, 0.3, 4.0, 0.8, 0.2, c[0], c[1], core=core)
        return jnp.sum(s.surface_brightness(x, y) * jnp.array([1.0, 0.5, 2.0]))

    c0 = jnp.zeros(2)
    g = jax.grad(f)(c0, core)
    h = 1e-7
    fd = np.array([(f(c0 + h * e, core) - f(c0 - h * e, core)) / (2 * h) for e in jnp.eye(2)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)
    off = jnp.array([1e-6, 0.0])  # the coreless cusp: a slope that diverges at the centre
    assert float(jnp.abs(jax.grad(f)(off, 0.0)[0])) > 100 * float(jnp.abs(g[0]) + 1.0)
    # outside the core the profile is the Sérsic to O(core² / R_sersic²): to first order
    # d ln I = -(b / 2n) u^(1/2n) (1/u - 1) core² / R_sersic², u = (R / R_sersic)²
    far = Sersic(1.0, 0.3, 4.0, 0.8, 0.2)
    xs, ys = jnp.array([0.3, -0.6, 0.05]), jnp.array([0.1, 0.4, 0.02])
    cored = dataclasses.replace(far, core=core)
    rel = np.asarray(cored.surface_brightness(xs, ys) / far.surface_brightness(xs, ys)) - 1
    u = np.asarray(far.elliptical_radius_squared(xs, ys))
    first = -(float(far.b_n_value) / 8.0) * u**0.125 * (1.0 / u - 1.0) * (core / 0.3) ** 2
    np.testing.assert_allclose(rel, first, rtol=0.05)


def test_cored_sersic_stays_as_wide_as_its_core():
    """However small R_sersic, the cored profile's half-maximum radius stays ~ core (n = 4:
    about 0.67 core as R_sersic -> 0), so a fit cannot shrink it below the samples."""
    core = 0.01
    r = jnp.linspace(0.0, 0.05, 2001)

    def half_width(r_sersic):
        s = Sersic(1.0, r_sersic, 4.0, 1.0, 0.0, core=core)
        i = np.asarray(s.surface_brightness(r, jnp.zeros_like(r)))
        return float(np.asarray(r)[np.argmax(i < 0.5 * i[0])])

    widths = [half_width(rs) for rs in (1e-6, 1e-4, 1e-3)]
    assert min(widths) > 0.5 * core and max(widths) - min(widths) < 0.01 * core


# ----------------------------------------------------------------------------- shapelets


def test_shapelet_ordering_and_basis_match_lenstronomy(rng):
    n1, n2 = shapelet_orders(3)
    assert list(zip(n1.tolist(), n2.tolist(), strict=True))[:6] == [
        (0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2),
    ]  # fmt: skip
    for n_max in (0, 1, 5, 10):
        s = _random_shapelets(rng, n_max)
        beta = float(s.beta)
        x = float(s.center_x) + rng.uniform(-6, 6, 150) * beta
        y = float(s.center_y) + rng.uniform(-6, 6, 150) * beta
        ref = ShapeletSet().function_split(
            x, y, np.ones(s.n_basis), n_max, beta, float(s.center_x), float(s.center_y)
        )
        basis = s.basis(x, y)
        assert basis.shape == (s.n_basis, 150) and s.n_linear == s.n_basis
        np.testing.assert_allclose(basis, np.asarray(ref), rtol=0, atol=1e-12)


def test_shapelets_match_lenstronomy(rng):
    lm = LightModel(["SHAPELETS"])
    for n_max in (0, 2, 5, 8):
        s = _random_shapelets(rng, n_max)
        beta = float(s.beta)
        # lenstronomy zeroes H_n beyond u = 5 sqrt(n + 2) >= 7.07: stay inside
        x = float(s.center_x) + rng.uniform(-6.5, 6.5, 300) * beta
        y = float(s.center_y) + rng.uniform(-6.5, 6.5, 300) * beta
        ref = lm.surface_brightness(x, y, [_shapelet_kwargs(s)])
        ours = s.surface_brightness(x, y)
        np.testing.assert_allclose(ours, ref, rtol=RTOL, atol=RTOL * np.max(np.abs(ref)))
        np.testing.assert_allclose(
            jnp.tensordot(s.coefficients, s.basis(x, y), axes=1), ours, rtol=1e-12, atol=1e-13
        )


def test_shapelet_orthonormality():
    """int B_i B_j dx dy = beta² delta_ij (lenstronomy's dimensionless ShapeletSet basis)."""
    beta = 0.13
    s = Shapelets(5, beta, 0.02, -0.01)
    g = np.linspace(-9 * beta, 9 * beta, 361)
    h = g[1] - g[0]
    X, Y = np.meshgrid(g + 0.02, g - 0.01)
    B = s.basis(X, Y).reshape(s.n_basis, -1)
    gram = np.asarray(B @ B.T) * h * h
    np.testing.assert_allclose(gram, beta**2 * np.eye(21), rtol=0, atol=1e-12)
    # 1-D Hermite functions: orthonormal on the real line
    u = np.linspace(-12, 12, 961)
    phi = np.asarray(hermite_functions(u, 12))
    np.testing.assert_allclose(phi @ phi.T * (u[1] - u[0]), np.eye(13), atol=1e-12)


def test_shapelet_gradients_vs_finite_differences(rng):
    s = _random_shapelets(rng, 4)
    beta = float(s.beta)
    x = float(s.center_x) + rng.uniform(-3, 3, 15) * beta
    y = float(s.center_y) + rng.uniform(-3, 3, 15) * beta
    _check_grad_fd(s, x, y, rng, rtol=1e-6, max_entries=15)


def test_shapelets_validation():
    Shapelets(0, 0.1)
    with pytest.raises(ValueError, match="beta"):
        Shapelets(3, 0.0)
    with pytest.raises(ValueError, match="beta"):
        Shapelets(3, -0.1)
    with pytest.raises(ValueError, match="n_max"):
        Shapelets(-1, 0.1)
    with pytest.raises(ValueError, match="n_max"):
        Shapelets(2.0, 0.1)
    with pytest.raises(ValueError, match="coefficients"):
        Shapelets(2, 0.1, coefficients=np.ones(5))
    with pytest.raises(ValueError, match="coefficients"):
        Shapelets(2, 0.1, coefficients=np.full(6, np.nan))
    empty = Shapelets(2, 0.1)
    with pytest.raises(ValueError, match="coefficients"):
        empty.surface_brightness(0.0, 0.0)
    with pytest.raises(ValueError, match="6 amplitudes"):
        empty.with_amplitudes(np.ones(7))
    assert empty.basis(0.0, 0.0).shape == (6,)


# ----------------------------------------------------------------------------- composition


def test_composite_linear_interface(rng):
    sersic = _random_sersic(rng)
    shapelets = Shapelets(5, 0.1, 0.02, 0.01)  # amplitudes to be solved for
    src = sersic + shapelets
    assert isinstance(src, CompositeLight) and isinstance(src, LightProfile)
    assert src.n_linear == 22 and len(src) == 2
    x = rng.uniform(-0.5, 0.5, (3, 1))
    y = rng.uniform(-0.5, 0.5, (1, 4))
    basis = src.basis(x, y)
    assert basis.shape == (22, 3, 4)
    np.testing.assert_allclose(basis[0], sersic.surface_brightness(x, y) / sersic.amp, rtol=1e-14)
    coeffs = rng.normal(size=22)
    solved = src.with_amplitudes(coeffs)
    np.testing.assert_allclose(solved.amplitudes, coeffs, rtol=0)
    np.testing.assert_allclose(
        solved.surface_brightness(x, y), jnp.tensordot(coeffs, basis, axes=1), rtol=1e-12
    )
    # with_amplitudes leaves the non-linear parameters alone
    assert float(solved[0].R_sersic) == float(sersic.R_sersic)
    assert float(solved[1].beta) == 0.1
    # + flattens
    three = src + Sersic(1.0, 0.2, 1.0, 1.0, 0.0)
    assert len(three) == 3 and three.n_linear == 23
    with pytest.raises(ValueError, match="22 amplitudes"):
        src.with_amplitudes(np.ones(21))
    with pytest.raises(ValueError, match="1 amplitudes"):
        sersic.with_amplitudes(np.ones(2))
    with pytest.raises(ValueError):
        CompositeLight(())


def test_lensed_surface_brightness_matches_lenstronomy(rng):
    theta_e, gamma, phi_g = 1.1, 0.07, 0.6
    lens = SIS(theta_e, 0.03, -0.02) + Shear(gamma, phi_g)
    g1, g2 = gamma * np.cos(2 * phi_g), gamma * np.sin(2 * phi_g)
    kw_lens = [dict(theta_E=theta_e, center_x=0.03, center_y=-0.02), dict(gamma1=g1, gamma2=g2)]
    sersic = _random_sersic(rng, b_n="approx")
    shapelets = _random_shapelets(rng, 5)
    source = sersic + shapelets

    x = rng.uniform(-1.8, 1.8, 400)
    y = rng.uniform(-1.8, 1.8, 400)
    bx, by = ray_shoot(lens, x, y)
    ref_bx, ref_by = LensModel(["SIS", "SHEAR"]).ray_shooting(x, y, kw_lens)
    np.testing.assert_allclose(bx, ref_bx, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(by, ref_by, rtol=1e-12, atol=1e-14)
    # keep away from lenstronomy's Sérsic centre smoothing and shapelet cut
    u = np.asarray(sersic.elliptical_radius_squared(bx, by)) * float(sersic.R_sersic) ** 2
    ok = (u > 1e-6) & (np.abs(np.asarray(bx) - float(shapelets.center_x)) < 7 * shapelets.beta)
    ok &= np.abs(np.asarray(by) - float(shapelets.center_y)) < 7 * shapelets.beta
    x, y = x[ok], y[ok]
    bx, by = ray_shoot(lens, x, y)
    ref_bx, ref_by = LensModel(["SIS", "SHEAR"]).ray_shooting(x, y, kw_lens)
    ref = LightModel(["SERSIC_ELLIPSE", "SHAPELETS"]).surface_brightness(
        ref_bx, ref_by, [_sersic_kwargs(sersic), _shapelet_kwargs(shapelets)]
    )
    ours = source.surface_brightness(bx, by)
    np.testing.assert_allclose(ours, ref, rtol=RTOL, atol=RTOL * np.max(np.abs(ref)))


# ----------------------------------------------------------------------------- transforms


def test_jit_equals_eager(rng):
    source = _random_sersic(rng) + _random_shapelets(rng, 5)
    x = rng.uniform(-1, 1, (7, 5))
    y = rng.uniform(-1, 1, (7, 5))
    sb = eqx.filter_jit(lambda m, a, b: m.surface_brightness(a, b))
    basis = eqx.filter_jit(lambda m, a, b: m.basis(a, b))
    np.testing.assert_allclose(sb(source, x, y), source.surface_brightness(x, y), rtol=1e-13)
    np.testing.assert_allclose(basis(source, x, y), source.basis(x, y), rtol=1e-13, atol=1e-300)
    coeffs = rng.normal(size=source.n_linear)
    solved = eqx.filter_jit(lambda m, c, a, b: m.with_amplitudes(c).surface_brightness(a, b))
    np.testing.assert_allclose(
        solved(source, coeffs, x, y),
        source.with_amplitudes(coeffs).surface_brightness(x, y),
        rtol=1e-13,
    )


@pytest.mark.parametrize("kind", ["sersic_exact", "sersic_approx", "shapelets"])
def test_vmap_over_parameters_equals_loop(rng, kind):
    if kind == "shapelets":
        models = [_random_shapelets(rng, 3) for _ in range(4)]
    else:
        models = [_random_sersic(rng, kind.split("_")[1]) for _ in range(4)]
    batch = jax.tree.map(lambda *leaves: jnp.stack(leaves), *models)
    x = rng.uniform(-0.6, 0.6, 20)
    y = rng.uniform(-0.6, 0.6, 20)

    def everything(m):  # values, basis images and parameter gradients (b_n's custom rule too)
        grad = eqx.filter_grad(lambda m: jnp.sum(m.surface_brightness(x, y) ** 2))(m)
        return m.surface_brightness(x, y), m.basis(x, y), grad

    batched = eqx.filter_jit(eqx.filter_vmap(everything))(batch)
    single = eqx.filter_jit(everything)
    looped = [single(m) for m in models]
    for i in range(len(models)):
        for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(looped[i]), strict=True):
            np.testing.assert_allclose(a[i], b, rtol=1e-12, atol=1e-300)
