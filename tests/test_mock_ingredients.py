"""Ingredients of the mock generator: lens draws, subhalo, sources, configurations, SNR/P_min.

Distributions are checked by KS tests (scipy.stats, fixed seeds, p > 1e-3) against the
paper's Table tab:mock_params written out here independently of the prior tables.
"""

import dataclasses
import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import jaxcab  # noqa: F401  (float64)
from jaxcab import lensing
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.nfw import NFW, m200_to_angles
from jaxcab.mass.shear import Shear
from jaxcab.mass.sis import SIS
from jaxcab.mocks import configuration as cfg
from jaxcab.mocks import information as info
from jaxcab.mocks import lens_sampling as ls
from jaxcab.mocks import sources as src
from jaxcab.mocks import subhalo as sh
from jaxcab.solve import caustics, point_in_caustic, solve_lens_equation

P_KS = 1e-3
PI = math.pi


def ks(sample, dist):
    return stats.kstest(np.asarray(sample), dist.cdf).pvalue


# ------------------------------------------------------------------------------------------
# lens_sampling


@pytest.fixture(scope="module")
def lens_draws():
    rng = np.random.default_rng(2024)
    return [ls.sample_lens_params(rng, case="multipoles") for _ in range(400)]


def test_table_distributions(lens_draws):
    macro = [d.macro for d in lens_draws]
    col = lambda name: np.array([getattr(m, name) for m in macro])
    assert np.all(col("theta_E") == 3.0)
    assert np.all(col("center_x") == 0.0) and np.all(col("center_y") == 0.0)
    assert ks(col("t"), stats.norm(1.0, 0.1)) > P_KS
    assert ks(col("q"), stats.uniform(0.5, 0.45)) > P_KS
    assert ks(col("phi"), stats.uniform(-PI, 2 * PI)) > P_KS
    assert ks(col("gamma_ext"), stats.uniform(0.0, 0.15)) > P_KS
    assert ks(col("phi_ext"), stats.uniform(-PI, 2 * PI)) > P_KS
    mp = [d.multipoles for d in lens_draws]
    mcol = lambda name: np.array([getattr(m, name) for m in mp])
    assert ks(mcol("a1"), stats.norm(0.0, 0.005)) > P_KS
    assert ks(mcol("phi1"), stats.uniform(-PI / 2, PI)) > P_KS
    assert ks(mcol("a3"), stats.norm(0.0, 0.005)) > P_KS
    assert ks(mcol("phi3"), stats.uniform(-PI / 6, PI / 3)) > P_KS
    a4 = mcol("a4")
    assert set(np.round(a4, 12)) == {-0.015, 0.015}
    assert stats.binomtest(int(np.sum(a4 > 0)), a4.size, 0.5).pvalue > P_KS
    assert np.all(mcol("phi4") == 0.0)
    # the draws are not all alike (independent variates per parameter)
    assert abs(np.corrcoef(col("q"), col("gamma_ext"))[0, 1]) < 0.2


def test_physical_multipoles():
    rng = np.random.default_rng(7)
    mp = [ls.sample_lens_params(rng, case="multipoles_physical").multipoles for _ in range(300)]
    assert ks([m.a4 for m in mp], stats.norm(0.0, 0.01)) > P_KS
    assert ks([m.phi4 for m in mp], stats.uniform(-PI / 8, PI / 4)) > P_KS
    assert ks([m.a1 for m in mp], stats.norm(0.0, 0.005)) > P_KS


def test_overrides_and_reproducibility():
    a = ls.sample_lens_params(11, case="multipoles")
    assert a == ls.sample_lens_params(11, case="multipoles")
    b = ls.sample_lens_params(11, case="multipoles", theta_E=1.5, t=ls.Normal(1.0, 0.0), a4=0.02)
    assert b.macro.theta_E == 1.5 and b.macro.t == 1.0 and b.multipoles.a4 == 0.02
    # the other parameters keep their draws
    assert dataclasses.replace(b.macro, theta_E=3.0, t=a.macro.t) == a.macro
    assert dataclasses.replace(b.multipoles, a4=a.multipoles.a4) == a.multipoles
    base = ls.sample_lens_params(11)
    assert base.multipoles is None and base.macro == a.macro
    with pytest.raises(ValueError, match="unknown parameter"):
        ls.sample_lens_params(0, bogus=1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        ls.sample_lens_params(0, a4=0.01)  # no multipoles in the baseline case
    with pytest.raises(ValueError, match="case"):
        ls.sample_lens_params(0, case="complex")
    with pytest.raises(ValueError, match="override"):
        ls.sample_epl_shear(0, q="wide")
    with pytest.raises(ValueError):
        ls.Uniform(1.0, 0.0)


def test_lens_building_and_json(lens_draws):
    p = lens_draws[3]
    lens = p.lens()
    epl, shear = lens.components[0], lens.components[1]
    assert isinstance(epl, EPL) and isinstance(shear, Shear)
    assert float(epl.t) == p.macro.t and float(shear.gamma) == p.macro.gamma_ext
    multipoles = lens.components[2:]
    assert [m.m for m in multipoles] == [1, 3, 4]
    for m, (a, phi_m) in zip(
        multipoles,
        [
            (p.multipoles.a1, p.multipoles.phi1),
            (p.multipoles.a3, p.multipoles.phi3),
            (p.multipoles.a4, p.multipoles.phi4),
        ],
        strict=True,
    ):
        assert isinstance(m, EllipticalMultipole)
        assert float(m.a_m) == a and float(m.phi_m) == phi_m
        assert float(m.q) == p.macro.q and float(m.phi) == p.macro.phi
        assert float(m.theta_E) == p.macro.theta_E
    # the composite deflection is the sum of separately built profiles
    x, y = np.array([1.3, -2.0]), np.array([2.2, 0.4])
    parts = [
        EPL(p.macro.theta_E, p.macro.t, p.macro.q, p.macro.phi),
        Shear(p.macro.gamma_ext, p.macro.phi_ext),
        EllipticalMultipole(4, p.multipoles.a4, 0.0, p.macro.q, p.macro.phi, p.macro.theta_E),
        EllipticalMultipole(1, p.multipoles.a1, p.multipoles.phi1, p.macro.q, p.macro.phi, 3.0),
        EllipticalMultipole(3, p.multipoles.a3, p.multipoles.phi3, p.macro.q, p.macro.phi, 3.0),
    ]
    want = np.sum([np.asarray(c.deflection(x, y)) for c in parts], axis=0)
    np.testing.assert_allclose(np.asarray(lens.deflection(x, y)), want, rtol=1e-12, atol=1e-14)
    back = ls.MockLensParams.from_dict(json.loads(json.dumps(p.to_dict())))
    assert back == p
    base = ls.sample_lens_params(1)
    assert ls.MockLensParams.from_dict(json.loads(json.dumps(base.to_dict()))) == base
    with pytest.raises(ValueError, match="MockLensParams"):
        ls.MockLensParams.from_dict({"macro": {"theta_E": 1.0}})


# ------------------------------------------------------------------------------------------
# subhalo


def test_concentration_vs_colossus():
    from colossus.cosmology import cosmology as cc
    from colossus.halo import concentration

    other = cc.setCosmology("WMAP9")
    m = np.array([1e7, 3e7, 1e8, 5e8, 1e9])
    c = sh.concentration_dj19(m, 0.6)
    assert cc.getCurrent() is other  # the caller's colossus cosmology is restored
    ref = cc.setCosmology("planck18")
    want = concentration.concentration(m * ref.h, "200c", 0.6, model="diemer19")
    np.testing.assert_allclose(c, want, rtol=1e-10)
    assert np.all(np.diff(c) < 0) and np.all((c > 5) & (c < 30))
    # colossus' planck18 is astropy's Planck18 (massive neutrinos counted in its Om0)
    from astropy.cosmology import Planck18

    assert ref.H0 == pytest.approx(Planck18.H0.value, rel=1e-12)
    assert ref.Om0 == pytest.approx(Planck18.Om0 + Planck18.Onu0, rel=2e-4)
    assert ref.Ob0 == pytest.approx(Planck18.Ob0, rel=1e-3)
    with pytest.raises(ValueError, match="m200"):
        sh.concentration_dj19(-1.0)


def test_mass_and_concentration_draws():
    rng = np.random.default_rng(5)
    m = sh.sample_m200(rng, size=400)
    assert ks(np.log10(m), stats.uniform(7.0, 2.0)) > P_KS
    c = sh.sample_c200(rng, m, 0.6)
    assert ks(np.log10(c / sh.concentration_dj19(m, 0.6)), stats.norm(0.0, 0.2)) > P_KS
    with pytest.raises(ValueError, match="m200_range"):
        sh.sample_m200(rng, (1e9, 1e7))


@pytest.fixture(scope="module")
def quad():
    lens = ls.sample_lens_params(3).lens()
    images = solve_lens_equation(lens, 0.05, 0.02, min_magnification=0.1)
    assert len(images) == 4
    return lens, images


def test_theta_10_root(quad):
    lens, im = quad
    m200, c200 = 2e8, 12.0
    R_s, alpha_Rs = m200_to_angles(m200, c200, 0.6, 1.9)
    psi = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)

    def min_change(d, x0, y0):
        # the halo at distance d in 16 directions, one stacked NFW each, magnification of
        # the composite lens at the (fixed) image position
        mu0 = lensing.magnification(lens, x0, y0)
        halos = NFW(
            np.full(16, R_s), np.full(16, alpha_Rs), x0 + d * np.cos(psi), y0 + d * np.sin(psi)
        )
        mu = jax.vmap(lambda h: lensing.magnification(lens + h, x0, y0))(halos)
        return float(jnp.min(jnp.abs(jnp.log(jnp.abs(mu / mu0)))))

    for i in (0, 1):
        x0, y0 = im.x[i], im.y[i]
        t10 = sh.theta_10(m200, c200, lens, x0, y0)
        assert min_change(t10, x0, y0) == pytest.approx(0.1, abs=1e-7)
        assert min_change(0.8 * t10, x0, y0) > 0.1 > min_change(1.25 * t10, x0, y0)
    # the halo alone: |ln|mu_NFW(theta_10)|| = 0.1
    t_alone = sh.theta_10(m200, c200)
    mu = float(lensing.magnification(NFW(R_s, alpha_Rs), t_alone, 0.0))
    assert abs(np.log(abs(mu))) == pytest.approx(0.1, abs=1e-8)
    assert t_alone < sh.theta_10(m200, c200, lens, im.x[0], im.y[0])
    with pytest.raises(ValueError, match="threshold"):
        sh.theta_10(m200, c200, threshold=0.0)
    with pytest.raises(ValueError, match="x_image"):
        sh.theta_10(m200, c200, lens)


def test_subhalo_placement(quad):
    lens, im = quad
    rng = np.random.default_rng(9)
    draws = [sh.sample_subhalo(rng, lens, im.x, im.y) for _ in range(300)]
    idx = np.array([d.image_index for d in draws])
    assert stats.chisquare(np.bincount(idx, minlength=4)).pvalue > P_KS
    dx = np.array([d.center_x - im.x[d.image_index] for d in draws])
    dy = np.array([d.center_y - im.y[d.image_index] for d in draws])
    t10 = np.array([d.theta_10 for d in draws])
    assert ks((dx**2 + dy**2) / t10**2, stats.uniform(0.0, 1.0)) > P_KS
    assert ks(np.mod(np.arctan2(dy, dx), 2 * np.pi), stats.uniform(0.0, 2 * np.pi)) > P_KS
    assert ks(np.log10([d.m200 for d in draws]), stats.uniform(7.0, 2.0)) > P_KS
    d = sh.sample_subhalo(4, lens, im.x, im.y, image_index=2)
    assert d.image_index == 2 and d == sh.sample_subhalo(4, lens, im.x, im.y, image_index=2)
    assert d.theta_10 == pytest.approx(sh.theta_10(d.m200, d.c200, lens, im.x[2], im.y[2]))
    halo = d.lens()
    R_s, alpha_Rs = m200_to_angles(d.m200, d.c200, 0.6, 1.9)
    assert float(halo.R_s) == pytest.approx(R_s, rel=1e-12)
    assert float(halo.center_x) == d.center_x
    assert sh.SubhaloParams.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    with pytest.raises(ValueError, match="image_index"):
        sh.sample_subhalo(0, lens, im.x, im.y, image_index=4)


def test_subhalo_draw_without_theta10_disk_is_redrawn(quad, monkeypatch):
    """A draw whose theta_10 does not exist (an image near a critical curve) is rejected and
    redrawn from the same stream; after max_draws failures the error is clear."""
    lens, im = quad
    calls = []
    real = sh.theta_10

    def flaky(m200, c200, *args, **kwargs):
        calls.append(m200)
        if len(calls) == 1:
            raise ValueError("theta_10: never changes ln|mu|")
        return real(m200, c200, *args, **kwargs)

    monkeypatch.setattr(sh, "theta_10", flaky)
    d = sh.sample_subhalo(5, lens, im.x, im.y)
    assert len(calls) == 2 and calls[0] != calls[1] and d.m200 == calls[1]
    assert d.theta_10 == pytest.approx(real(d.m200, d.c200, lens, im.x[d.image_index],
                                            im.y[d.image_index]))
    monkeypatch.setattr(sh, "theta_10", lambda *a, **k: (_ for _ in ()).throw(ValueError("x")))
    with pytest.raises(ValueError, match="no theta_10 disk in 3 draws"):
        sh.sample_subhalo(5, lens, im.x, im.y, max_draws=3)


# ------------------------------------------------------------------------------------------
# sources


def test_cosmos_catalog():
    cat = src.load_cosmos_sersics()
    n = len(cat)
    assert n == 276
    for arr in (cat.ident, cat.n_sersic, cat.half_light_radius, cat.g_abs, cat.position_angle):
        assert arr.shape == (n,) and not arr.flags.writeable
    assert np.unique(cat.ident).size == n
    assert np.all((cat.n_sersic >= 0.5) & (cat.n_sersic <= 4.1))
    assert np.all((cat.half_light_radius > 0.05) & (cat.half_light_radius < 3.0))
    assert np.all((cat.g_abs >= 0) & (cat.g_abs < 1))
    assert np.all((cat.position_angle >= 0) & (cat.position_angle < 2 * np.pi))
    assert (src.data_path("LICENSE.GalSim")).is_file()
    assert (src.data_path("README.md")).is_file()


def _moments(sb, X, Y):
    w = sb / sb.sum()
    mx, my = (w * X).sum(), (w * Y).sum()
    qxx = (w * (X - mx) ** 2).sum()
    qyy = (w * (Y - my) ** 2).sum()
    qxy = (w * (X - mx) * (Y - my)).sum()
    return mx, my, np.array([[qxx, qxy], [qxy, qyy]])


def test_sersic_from_catalog_orientation_and_shape():
    cat = src.load_cosmos_sersics()
    i = int(np.argmax((cat.g_abs > 0.3) & (cat.n_sersic < 1.5)))
    p = src.sersic_from_catalog(i, center_x=0.2, center_y=-0.1, size_scale=0.5)
    g, beta = cat.g_abs[i], cat.position_angle[i]
    assert p.R_sersic == pytest.approx(0.5 * cat.half_light_radius[i])
    assert -np.pi / 2 <= p.phi < np.pi / 2
    light = p.light()
    half = 8 * p.R_sersic
    xs = np.linspace(-half, half, 501)
    X, Y = np.meshgrid(xs + 0.2, xs - 0.1)
    mx, my, q2 = _moments(np.asarray(light.surface_brightness(X, Y)), X, Y)
    assert (mx, my) == (pytest.approx(0.2, abs=1e-6), pytest.approx(-0.1, abs=1e-6))
    evals, evecs = np.linalg.eigh(q2)
    major = evecs[:, 1]
    # GalSim's shear(g, beta): axis ratio (1 - g) / (1 + g), major axis along beta
    assert np.sqrt(evals[0] / evals[1]) == pytest.approx((1 - g) / (1 + g), rel=2e-3)
    assert abs(abs(major @ [np.cos(beta), np.sin(beta)]) - 1.0) < 1e-6
    rng = np.random.default_rng(3)
    picks = [src.draw_cosmos_sersic(rng) for _ in range(300)]
    assert stats.ks_2samp([p.n_sersic for p in picks], cat.n_sersic).pvalue > P_KS
    assert src.SersicSourceParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    assert src.angular_size_scale(1.9) == pytest.approx(1.0)
    assert 0.8 < src.angular_size_scale(0.7) < 0.9
    with pytest.raises(ValueError, match="index"):
        src.sersic_from_catalog(len(cat))
    with pytest.raises(ValueError, match="size_scale"):
        src.sersic_from_catalog(0, size_scale=0.0)


def test_aegis_stamps_and_denoising():
    stamps = src.load_aegis_stamps()
    assert [s.name for s in stamps] == [
        "AEGIS_23409",
        "AEGIS_14886",
        "AEGIS_9024",
        "AEGIS_17038",
        "AEGIS_24216",
    ]
    assert [s.image.shape for s in stamps] == [(46, 70), (156, 142), (50, 48), (44, 39), (104, 103)]
    assert all(s.pixel_scale == 0.03 for s in stamps)
    for s in stamps:
        img = s.image
        d = src.denoise_stamp(img)
        assert d.shape == img.shape and np.all(d >= 0)
        frame = np.ones(img.shape, bool)
        frame[2:-2, 2:-2] = False
        assert np.all(d[frame] == 0.0)
        assert np.unravel_index(np.argmax(d), d.shape) in [
            (i, j)
            for i in range(img.shape[0])
            for j in range(img.shape[1])
            if abs(i - np.unravel_index(np.argmax(img), img.shape)[0]) <= 3
            and abs(j - np.unravel_index(np.argmax(img), img.shape)[1]) <= 3
        ]
        # flux of the galaxy (background-subtracted stamp near the kept region) is kept
        from scipy import ndimage

        near = ndimage.binary_dilation(d > 0, iterations=3)
        raw = img - np.median(img[frame])
        assert d.sum() == pytest.approx(raw[near].sum(), rel=0.1)
    assert src.stamp_by_name("AEGIS_9024") is stamps[2]
    with pytest.raises(ValueError, match="no stamp"):
        src.stamp_by_name("COSMOS_1")


@pytest.mark.parametrize("order", [1, 3])
def test_interpolated_image_flux_and_centre(order):
    stamp = src.load_aegis_stamps()[0]
    image = src.denoise_stamp(stamp.image)
    ny, nx = image.shape
    gl = 0.5 + np.array([-0.5, 0.5]) / np.sqrt(3.0)  # 2-point Gauss-Legendre nodes on [0, 1]
    for scale, phi in ((0.03, 0.0), (0.012, 0.7), (0.08, -2.0)):
        g = src.InterpolatedImage.from_stamp(
            image, scale, amp=3.0, center_x=0.3, center_y=-0.2, phi=phi, order=order
        )
        # exact flux: Gauss-Legendre (exact for the bicubic / bilinear pieces) on each stamp
        # pixel interval, rotated with the stamp so the pieces are polynomials in the nodes
        cols = (np.arange(-3, nx + 2)[:, None] + gl).ravel()
        rows = (np.arange(-3, ny + 2)[:, None] + gl).ravel()
        C, R = np.meshgrid(cols, rows)
        u, v = (C - float(g.ref_col)) * scale, (R - float(g.ref_row)) * scale
        X = 0.3 + np.cos(phi) * u - np.sin(phi) * v
        Y = -0.2 + np.sin(phi) * u + np.cos(phi) * v
        sb = np.asarray(g.surface_brightness(X, Y))
        flux = sb.sum() * (scale / 2) ** 2
        assert flux == pytest.approx(3.0, rel=1e-12)
        mx, my, _ = _moments(sb, X, Y)
        # the light-weighted centre of the interpolant is the stamp's centroid, at the centre
        assert (mx, my) == (pytest.approx(0.3, abs=1e-12), pytest.approx(-0.2, abs=1e-12))
        assert float(g.total_flux()) == pytest.approx(3.0)
        half = max(image.shape) * scale
        assert float(g.surface_brightness(0.3 + 2 * half, -0.2)) == 0.0
        np.testing.assert_allclose(
            np.asarray(g.basis(X[::50, ::50], Y[::50, ::50]))[0] * 3.0, sb[::50, ::50], rtol=1e-12
        )
    # a pixel centre of the stamp samples the stamp (interpolation through the samples)
    g = src.InterpolatedImage.from_stamp(image, 0.03, order=order)
    i, j = 20, 30
    x = (j - float(g.ref_col)) * 0.03
    y = (i - float(g.ref_row)) * 0.03
    assert float(g.surface_brightness(x, y)) == pytest.approx(
        image[i, j] / image.sum() / 0.03**2, rel=1e-10, abs=1e-12
    )


def test_interpolated_image_gradients_jit_vmap():
    stamp = src.load_aegis_stamps()[1]
    image = src.denoise_stamp(stamp.image)
    g = src.InterpolatedImage.from_stamp(image, 0.03, amp=2.0, center_x=0.1, phi=0.4)
    x, y = 0.37, -0.52

    @jax.jit
    def sb(p):
        fields = lambda s: (s.center_x, s.center_y, s.pixel_scale, s.phi)
        return eqx.tree_at(fields, g, (p[0], p[1], p[2], p[3])).surface_brightness(x, y)

    p0 = jnp.array([0.1, 0.0, 0.03, 0.4])
    grad = np.asarray(jax.grad(sb)(p0))
    assert np.all(np.isfinite(grad)) and np.all(grad != 0.0)
    h = 1e-6
    fd = [(sb(p0.at[k].add(h)) - sb(p0.at[k].add(-h))) / (2 * h) for k in range(4)]
    np.testing.assert_allclose(grad, np.asarray(fd), rtol=1e-5, atol=1e-6 * np.abs(grad).max())
    # position gradient also finite at a stamp pixel centre and far outside (zero)
    gx = jax.grad(lambda xx: g.surface_brightness(xx, 0.0))
    assert np.isfinite(float(gx(0.0))) and float(gx(50.0)) == 0.0
    xs = jnp.linspace(-1.0, 1.0, 7)
    f = lambda gg, a, b: gg.surface_brightness(a, b)
    np.testing.assert_allclose(jax.jit(f)(g, xs, xs), f(g, xs, xs), rtol=1e-13, atol=1e-13)
    looped = jnp.stack([f(g, a, -a) for a in xs])
    np.testing.assert_allclose(jax.vmap(lambda a: f(g, a, -a))(xs), looped, rtol=1e-13, atol=1e-13)
    assert float(g.with_amplitudes(jnp.array([5.0])).amp) == 5.0
    with pytest.raises(ValueError, match="order"):
        src.InterpolatedImage.from_stamp(image, 0.03, order=2)
    with pytest.raises(ValueError, match="positive sum"):
        src.InterpolatedImage.from_stamp(-image, 0.03)
    with pytest.raises(ValueError, match="pixel_scale"):
        src.InterpolatedImage.from_stamp(image, 0.0)


def test_draw_real_galaxy():
    a = src.draw_real_galaxy(12, amp=4.0, center_x=0.05, size_scale=0.8)
    assert a == src.draw_real_galaxy(12, amp=4.0, center_x=0.05, size_scale=0.8)
    assert a.pixel_scale == pytest.approx(0.024) and -np.pi <= a.phi < np.pi
    light = a.light()
    assert float(light.amp) == 4.0 and float(light.center_x) == 0.05
    assert src.RealGalaxyParams.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    rng = np.random.default_rng(0)
    names = [src.draw_real_galaxy(rng).name for _ in range(200)]
    counts = np.array([names.count(s.name) for s in src.load_aegis_stamps()])
    assert counts.sum() == 200 and stats.chisquare(counts).pvalue > P_KS
    assert src.draw_real_galaxy(1, random_rotation=False).phi == 0.0


# ------------------------------------------------------------------------------------------
# configurations


@pytest.fixture(scope="module")
def sie_shear():
    lens = EPL(3.0, 1.0, 0.7, 0.3) + Shear(0.04, 1.1)
    caustic = caustics(lens).tangential[0][:-1]
    return lens, caustic


def _quad(lens, beta):
    im = solve_lens_equation(lens, *beta, min_magnification=0.1)
    assert len(im) == 4
    return im


def test_constructed_configurations(sie_shear):
    lens, caustic = sie_shear
    r = np.hypot(*caustic.T)
    cusp_point = caustic[np.argmax(r)]  # the outermost caustic point is a cusp
    fold_point = caustic[np.argmin(r)]  # the innermost, the middle of a fold
    cases = {
        "cross": np.array([0.02, -0.03]),
        "cusp": 0.92 * cusp_point,
        "fold": 0.92 * fold_point,
    }
    rng = np.random.default_rng(0)
    for want, beta in cases.items():
        im = _quad(lens, beta)
        assert cfg.classify_configuration(im.x, im.y) == want
        for _ in range(10):
            perm = rng.permutation(4)
            assert cfg.classify_configuration(im.x[perm], im.y[perm]) == want
        # invariant under a rotation and a scaling about the centre
        a = rng.uniform(0, 2 * np.pi)
        xr = 1.7 * (np.cos(a) * im.x - np.sin(a) * im.y) + 0.4
        yr = 1.7 * (np.sin(a) * im.x + np.cos(a) * im.y) - 0.2
        assert cfg.classify_configuration(xr, yr, center=(0.4, -0.2)) == want
    # hand-made angles: gaps (40, 40, 140, 140) deg -> cusp; (20, 100, 140, 100) -> fold
    deg = np.radians
    assert (
        cfg.classify_configuration(np.cos(deg([0, 40, 80, 220])), np.sin(deg([0, 40, 80, 220])))
        == "cusp"
    )
    angles = deg([80, 100, 200, 340])
    assert cfg.classify_configuration(np.cos(angles), np.sin(angles)) == "fold"
    angles = deg([10, 95, 185, 280])
    assert cfg.classify_configuration(np.cos(angles), np.sin(angles)) == "cross"
    np.testing.assert_allclose(cfg.angular_gaps(np.cos(angles), np.sin(angles)).sum(), 2 * np.pi)
    with pytest.raises(ValueError, match="exactly 4"):
        cfg.classify_configuration([1.0, -1.0, 0.0], [0.0, 0.0, 1.0])


def test_sample_source_in_caustic(sie_shear):
    lens, caustic = sie_shear
    rng = np.random.default_rng(21)
    for _ in range(4):
        s = cfg.sample_source_in_caustic(lens, rng)
        assert bool(point_in_caustic(caustic, s.beta_x, s.beta_y))
        assert len(s.images) == 4 and sorted(s.images.parity.tolist()) == [-1, -1, 1, 1]
        np.testing.assert_array_less(s.images.residual, 1e-9)
        assert s.configuration == cfg.classify_configuration(s.images.x, s.images.y)
    for want in ("cusp", "fold"):
        s = cfg.sample_source_in_caustic(lens, 5, configuration=want)
        assert s.configuration == want and len(s.images) == 4
    first = cfg.sample_source_in_caustic(lens, 33, max_tries=1)
    other = next(c for c in cfg.CONFIGURATIONS if c != first.configuration)
    with pytest.raises(RuntimeError, match=f"no {other} quad"):
        cfg.sample_source_in_caustic(lens, 33, configuration=other, max_tries=1)
    with pytest.raises(ValueError, match="configuration"):
        cfg.sample_source_in_caustic(lens, 0, configuration="doubly")


# ------------------------------------------------------------------------------------------
# information


NOISE = (0.0058, 1428.0)


def test_pixel_and_arc_snr():
    from jaxcab.imaging.noise import NoiseModel

    s = np.array([0.0, 0.001, 0.02, 0.5])
    s_arc = np.array([0.0, 0.0008, 0.01, 0.1])
    sig, t = NOISE
    np.testing.assert_allclose(info.pixel_snr(s, NOISE), s / np.sqrt(s / t + sig**2), rtol=1e-14)
    want = s_arc / np.sqrt(s / t + sig**2)
    np.testing.assert_allclose(info.arc_pixel_snr(s_arc, s, NOISE), want, rtol=1e-14)
    np.testing.assert_allclose(
        info.arc_pixel_snr(s_arc, s, NoiseModel(sigma_bkg=sig, t_exp=t)), want, rtol=1e-14
    )
    on = want > 1
    assert on.tolist() == [False, False, True, True]
    total = s_arc[on].sum() / np.sqrt(s[on].sum() / t + sig**2 * on.sum())
    assert float(info.snr_arc(s_arc, s, NOISE)) == pytest.approx(total, rel=1e-13)
    assert float(info.snr_arc(np.zeros(3), np.zeros(3), NOISE)) == 0.0
    assert info.reference_precision(0.05, 0.08) == 0.08
    with pytest.raises(ValueError, match="noise"):
        info.pixel_snr(s, 0.0058)
    with pytest.raises(ValueError, match="> 0"):
        info.pixel_snr(s, (0.0, 1428.0))


class _Cab:
    def __init__(self, phi_tan, s_tan):
        self.phi_tan, self.s_tan = phi_tan, s_tan


def test_constraining_power_hand_made():
    delta = 0.08
    # theta_0 = (3, 0), e_tan = +y, e_rad = +x, s_tan = 1/3: centre of curvature at the origin
    cab = _Cab(np.pi / 2, 1.0 / 3.0)
    r, phi = np.array([3.5, 2.2, 3.0, 3.4]), np.array([0.2, -0.5, 0.3, 0.0])
    x, y = r * np.cos(phi), r * np.sin(phi)
    p = np.asarray(info.constraining_power(x, y, cab, (3.0, 0.0), delta))
    paper = 1.0 / (delta / np.abs(r[:2] - 3.0) + (1.0 / 3.0) * delta / np.abs(phi[:2]))
    np.testing.assert_allclose(p[:2], paper, rtol=1e-13)
    assert p[2] == 0.0 and p[3] == 0.0  # on the arc's circle, on the radial line
    assert float(info.constraining_power(3.0, 0.0, cab, (3.0, 0.0), delta)) == 0.0
    # s_tan < 0: the centre of curvature on the far side, theta_c = (6, 0)
    cab_neg = _Cab(np.pi / 2, -1.0 / 3.0)
    xn, yn = 6.0 - r * np.cos(phi), r * np.sin(phi)
    pn = np.asarray(info.constraining_power(xn, yn, cab_neg, (3.0, 0.0), delta))
    np.testing.assert_allclose(pn[:2], paper, rtol=1e-13)
    # straight arc (s_tan = 0) = the limit of a very large circle
    xs, ys = np.array([3.3, 2.5]), np.array([0.4, -0.2])
    straight = np.asarray(info.constraining_power(xs, ys, _Cab(np.pi / 2, 0.0), (3.0, 0.0), delta))
    dr, dt = np.abs(xs - 3.0), np.abs(ys)
    np.testing.assert_allclose(straight, dr * dt / (delta * (dr + dt)), rtol=1e-13)
    big = np.asarray(info.constraining_power(xs, ys, _Cab(np.pi / 2, 1e-5), (3.0, 0.0), delta))
    np.testing.assert_allclose(big, straight, rtol=1e-4)
    # with the CAB quantities of a lens: an SIS's arcs are circles about its centre
    sis = SIS(2.0)
    x0, y0 = 2.0 * np.cos(0.8), 2.0 * np.sin(0.8)
    cq = lensing.curved_arc_quantities(sis, x0, y0)
    r2, phi2 = np.array([2.3, 1.8]), 0.8 + np.array([0.1, -0.25])
    p2 = info.constraining_power(r2 * np.cos(phi2), r2 * np.sin(phi2), cq, (x0, y0), delta)
    want = 1.0 / (delta / np.abs(r2 - 2.0) + 0.5 * delta / np.abs(phi2 - 0.8))
    np.testing.assert_allclose(np.asarray(p2), want, rtol=1e-8)
    g = jax.grad(lambda a: info.constraining_power(a, 0.0, cab, (3.0, 0.0), delta))(3.0)
    assert np.isfinite(float(g))
    with pytest.raises(ValueError, match="delta_ref"):
        info.constraining_power(x, y, cab, (3.0, 0.0), 0.0)


def _synthetic_cutouts():
    """Four arcs on a circle of radius 3" (Gaussian ring segments) with a quasar each."""
    d = 0.05
    out = []
    for k, phi0 in enumerate([0.3, 1.9, 3.4, 4.9]):
        x0, y0 = 3.0 * np.cos(phi0), 3.0 * np.sin(phi0)
        u = (np.arange(40) - 19.5) * d
        X, Y = np.meshgrid(x0 + u, y0 + u)
        r, ph = np.hypot(X, Y), np.arctan2(Y, X)
        dph = np.mod(ph - phi0 + np.pi, 2 * np.pi) - np.pi
        length = 0.3 + 0.1 * k
        arc = np.exp(-0.5 * ((r - 3.0) / 0.12) ** 2 - 0.5 * (3.0 * dph / length) ** 2) * 0.01
        qso = 0.5 * np.exp(-0.5 * ((X - x0) ** 2 + (Y - y0) ** 2) / 0.08**2)
        cab = _Cab(phi0 + np.pi / 2, 1.0 / 3.0)
        out.append(info.ArcCutout(X, Y, arc, qso, cab, (x0, y0)))
    return out


def test_p_tot_monotone_and_amplitude_solve():
    cutouts = _synthetic_cutouts()
    delta = 0.08
    amps = np.geomspace(0.1, 1e6, 36)
    values = [info.p_min_of_amplitude(a, cutouts, delta, NOISE) for a in amps]
    assert values[0] == 0.0 and np.all(np.diff(values) >= 0) and values[-1] > 1e5
    # the host path equals the jax functions
    a = 37.0
    tots = [
        info.p_tot(c.x, c.y, a * c.s_arc, a * c.s_arc + c.s_fixed, c.cab, c.image_xy, delta, NOISE)
        for c in cutouts
    ]
    assert float(info.p_min(tots)) == pytest.approx(
        info.p_min_of_amplitude(a, cutouts, delta, NOISE), rel=1e-12
    )
    for target in (400.0, 700.0, 900.0, 5e5):
        amp = info.amplitude_for_p_min(target, cutouts, delta, NOISE)
        reached = info.p_min_of_amplitude(amp, cutouts, delta, NOISE)
        assert abs(reached / target - 1) < 0.05
        assert info.p_min_of_amplitude(0.9 * amp, cutouts, delta, NOISE) < target
    # from a far initial guess
    amp = info.amplitude_for_p_min(700.0, cutouts, delta, NOISE, initial=1e-6)
    assert abs(info.p_min_of_amplitude(amp, cutouts, delta, NOISE) / 700 - 1) < 0.05
    # one pixel alone jumps from 0 to P_i > target: cannot be hit within 5%
    one = [
        info.ArcCutout(
            np.array([3.5]),
            np.array([0.6]),
            np.array([1.0]),
            0.0,
            _Cab(np.pi / 2, 1 / 3),
            (3.0, 0.0),
        )
    ]
    with pytest.raises(RuntimeError, match="jumps"):
        info.amplitude_for_p_min(0.1, one, delta, NOISE)
    with pytest.raises(ValueError, match="target"):
        info.amplitude_for_p_min(-1.0, cutouts, delta, NOISE)
