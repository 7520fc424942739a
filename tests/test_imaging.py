"""Pixel grids, the separable Gaussian PSF and point-source rendering, against lenstronomy 1.14.2.

Tolerances: our binning + PSF and lenstronomy's (``ndimage.gaussian_filter`` with the same
sampled, truncated kernel) are the same linear map inside the frame, so images agree to
rounding (asserted 1e-10 of the peak; measured ~1e-15). Point sources: lenstronomy samples the
PSF on a sub-grid and shifts it by linear interpolation, a discretisation of our exact pixel
integral; with ``point_source_supersampling_factor=11`` the difference is ~3e-4 of the peak
(asserted 1e-3) and it shrinks as the factor grows.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import lenstronomy.Util.param_util as param_util
import lenstronomy.Util.simulation_util as sim_util
import lenstronomy.Util.util as lutil
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.pixel_grid import PixelGrid as LPixelGrid
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.psf import (
    GaussianPSF,
    blur_operator,
    kernel_radius,
    point_source_basis,
    point_source_image,
    render_surface_brightness,
    required_margin,
)
from jaxcab.lensing import ray_shoot
from jaxcab.light.point_source import PointSources
from jaxcab.mass.shear import Shear
from jaxcab.mass.sis import SIS

FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))
# one compilation per call shape instead of op-by-op compilation in eager mode
render_jit = eqx.filter_jit(render_surface_brightness)


# --------------------------------------------------------------------------------- helpers
def lens_data(n, d, origin=(0.0, 0.0)):
    """A lenstronomy ImageData for our PixelGrid(n, n, d, origin) (no inversion of x)."""
    kw = sim_util.data_configure_simple(n, d)
    kw["ra_at_xy_0"] += origin[0]
    kw["dec_at_xy_0"] += origin[1]
    return ImageData(**kw)


def gaussian_ellipse_sb(p):
    """jnp version of lenstronomy's GAUSSIAN_ELLIPSE (amp = total flux)."""
    phi, q = param_util.ellipticity2phi_q(p["e1"], p["e2"])

    def sb(x, y):
        dx, dy = x - p["center_x"], y - p["center_y"]
        xr = np.cos(phi) * dx + np.sin(phi) * dy
        yr = -np.sin(phi) * dx + np.cos(phi) * dy
        r2 = q * xr**2 + yr**2 / q
        return p["amp"] / (2 * np.pi * p["sigma"] ** 2) * jnp.exp(-0.5 * r2 / p["sigma"] ** 2)

    return sb


def random_source(rng):
    return dict(
        amp=rng.uniform(5, 20),
        sigma=rng.uniform(0.06, 0.15),
        e1=rng.uniform(-0.3, 0.3),
        e2=rng.uniform(-0.3, 0.3),
        center_x=rng.uniform(-0.1, 0.1),
        center_y=rng.uniform(-0.1, 0.1),
    )


# ------------------------------------------------------------------------------------ grid
def test_grid_matches_lenstronomy_pixel_grid(rng):
    nx, ny, d = 7, 5, 0.05
    origin = tuple(rng.uniform(-0.3, 0.3, 2))
    g = PixelGrid(nx, ny, d, origin)
    ra0 = origin[0] - 0.5 * (nx - 1) * d
    dec0 = origin[1] - 0.5 * (ny - 1) * d
    lg = LPixelGrid(nx, ny, np.array([[d, 0.0], [0.0, d]]), ra0, dec0)
    x_l, y_l = lg.pixel_coordinates  # ra_coord[y-axis, x-axis]
    x, y = g.coordinates()
    assert x.shape == (ny, nx)
    np.testing.assert_allclose(x, x_l, atol=1e-14)
    np.testing.assert_allclose(y, y_l, atol=1e-14)
    xs, ys = rng.uniform(-0.2, 0.2, (2, 10))
    i, j = g.arcsec_to_pixel(xs, ys)
    col_l, row_l = lg.map_coord2pix(xs, ys)
    np.testing.assert_allclose(j, col_l, atol=1e-12)
    np.testing.assert_allclose(i, row_l, atol=1e-12)
    xb, yb = g.pixel_to_arcsec(i, j)
    np.testing.assert_allclose(xb, xs, atol=1e-14)
    np.testing.assert_allclose(yb, ys, atol=1e-14)


def test_default_grid_is_centred_like_make_grid():
    for n in (6, 7):
        x_l, y_l = lutil.make_grid(n, 0.05)
        x, y = PixelGrid(n, n).coordinates()
        np.testing.assert_allclose(x.ravel(), x_l, atol=1e-14)
        np.testing.assert_allclose(y.ravel(), y_l, atol=1e-14)


@pytest.mark.parametrize("s", [2, 3])
def test_supersampled_grid_matches_make_subgrid(s):
    g = PixelGrid(6, 6, 0.05, (0.1, -0.07))
    x, y = g.coordinates()
    xs_l, ys_l = lutil.make_subgrid(np.asarray(x).ravel(), np.asarray(y).ravel(), s)
    xs, ys = g.supersampled(s).coordinates()
    np.testing.assert_allclose(xs.ravel(), xs_l, atol=1e-14)
    np.testing.assert_allclose(ys.ravel(), ys_l, atol=1e-14)
    # sub-pixel centres average to the pixel centre
    np.testing.assert_allclose(g.bin(xs, s), x, atol=1e-14)
    np.testing.assert_allclose(g.bin(ys, s), y, atol=1e-14)


def test_window_and_margin_share_pixel_centres():
    g = PixelGrid(20, 16, 0.05, (0.02, 0.3))
    x, y = g.coordinates()
    w = g.window(3, 5, 7, 9)
    xw, yw = w.coordinates()
    np.testing.assert_allclose(xw, x[3:10, 5:14], atol=1e-14)
    np.testing.assert_allclose(yw, y[3:10, 5:14], atol=1e-14)
    e = w.extended(2)
    xe, ye = e.coordinates()
    assert e.shape == (11, 13)
    np.testing.assert_allclose(xe, x[1:12, 3:16], atol=1e-14)
    np.testing.assert_allclose(ye, y[1:12, 3:16], atol=1e-14)
    assert g.contains(0.02, 0.3) and not g.contains(1.0, 0.3)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(nx=0, ny=3),
        dict(nx=3, ny=2.5),
        dict(nx=3, ny=3, pixel_scale=0.0),
        dict(nx=3, ny=3, pixel_scale=-0.05),
        dict(nx=3, ny=3, origin=(np.nan, 0.0)),
    ],
)
def test_grid_bad_input(kwargs):
    with pytest.raises(ValueError):
        PixelGrid(**kwargs)


def test_grid_bad_derived():
    g = PixelGrid(4, 4)
    with pytest.raises(ValueError):
        g.extended(-1)
    with pytest.raises(ValueError):
        g.supersampled(0)
    with pytest.raises(ValueError):
        g.bin(jnp.zeros((8, 7)), 2)


# ---------------------------------------------------------------------------- extended light
@pytest.mark.parametrize("s", [1, 3])
@pytest.mark.parametrize("supersampled_convolution", [False, True])
def test_lensed_image_matches_lenstronomy(rng, s, supersampled_convolution):
    """A Gaussian source lensed by SIS + shear, on a rectangular cutout inside a 48x48 frame."""
    n, d, sigma = 48, 0.05, 0.08
    theta_e = rng.uniform(0.5, 0.7)
    gamma, phi = rng.uniform(0.0, 0.1), rng.uniform(0, np.pi)
    src = random_source(rng)
    src["sigma"] = 0.05
    lens_l = LensModel(["SIS", "SHEAR"])
    kw_lens = [
        dict(theta_E=theta_e, center_x=0.0, center_y=0.0),
        dict(gamma1=gamma * np.cos(2 * phi), gamma2=gamma * np.sin(2 * phi)),
    ]
    image_model = ImageModel(
        lens_data(n, d),
        PSF(psf_type="GAUSSIAN", fwhm=sigma * FWHM),
        lens_model_class=lens_l,
        source_model_class=LightModel(["GAUSSIAN_ELLIPSE"]),
        kwargs_numerics=dict(
            supersampling_factor=s, supersampling_convolution=supersampled_convolution
        ),
    )
    ref = image_model.image(kwargs_lens=kw_lens, kwargs_source=[src])

    lens = SIS(theta_e) + Shear(gamma, phi)
    source = gaussian_ellipse_sb(src)
    frame = PixelGrid(n, n, d)
    psf = GaussianPSF(sigma)
    margin = required_margin(psf, d, s, supersampled_convolution=supersampled_convolution)
    row0, col0, h, w = margin + 2, margin, 20, 28  # rectangular, not centred
    cut = frame.window(row0, col0, h, w)
    model = render_jit(
        lambda x, y: source(*ray_shoot(lens, x, y)),
        cut,
        psf,
        s,
        margin,
        supersampled_convolution=supersampled_convolution,
    )
    peak = ref.max()
    err = np.max(np.abs(np.asarray(model) - ref[row0 : row0 + h, col0 : col0 + w])) / peak
    assert err < 1e-10, err


@pytest.mark.parametrize("s", [1, 3])
def test_cutout_with_margin_equals_full_frame(rng, s):
    """A cutout rendered with a margin equals the same pixels of a full-frame rendering; with
    no margin its edge pixels lose the light from outside."""
    src = random_source(rng)
    sb = gaussian_ellipse_sb(src)
    frame = PixelGrid(40, 40)
    psf = GaussianPSF(rng.uniform(0.06, 0.1))
    m = required_margin(psf, frame.pixel_scale, s)
    full = render_jit(sb, frame, psf, s, m)
    window = frame.window(14, 18, 12, 14)  # its left edge 0.1" from the source
    cut = render_jit(sb, window, psf, s, m)
    np.testing.assert_allclose(cut, full[14:26, 18:32], rtol=0, atol=1e-13 * full.max())
    wider = render_jit(sb, window, psf, s, m + 3)  # a larger margin changes nothing
    np.testing.assert_allclose(wider, cut, rtol=0, atol=1e-13 * full.max())
    no_margin = render_jit(sb, window, psf, s, 0)
    edge_loss = np.max(np.abs(np.asarray(no_margin) - cut)) / full.max()
    assert edge_loss > 1e-3, edge_loss
    default = blur_operator(psf, window, s)  # margin=None: the required margin
    assert default.k_x.shape == (14, (14 + 2 * m) * s)
    assert default.k_y.shape == (12, (12 + 2 * m) * s)
    with pytest.raises(ValueError, match="margin"):
        blur_operator(psf, frame, s, m - 1)


def test_flux_is_conserved_and_units_are_flux_per_pixel(rng):
    src = random_source(rng)
    frame = PixelGrid(40, 40)
    img = render_jit(gaussian_ellipse_sb(src), frame, GaussianPSF(0.08), 3, 8)
    np.testing.assert_allclose(img.sum(), src["amp"], rtol=1e-6)


def test_blur_batched_equals_loop_and_jit(rng):
    frame = PixelGrid(12, 10)
    psf = GaussianPSF(0.08)
    blur = blur_operator(psf, frame, 2)
    sb = jnp.asarray(rng.normal(size=(3, *frame.extended(8).supersampled(2).shape)))
    batched = blur(sb)
    np.testing.assert_allclose(batched, jnp.stack([blur(b) for b in sb]), atol=1e-14)
    jitted = eqx.filter_jit(lambda p, s_: blur_operator(p, frame, 2, 8)(s_))(psf, sb)
    np.testing.assert_allclose(jitted, batched, atol=1e-14)
    vmapped = jax.vmap(blur)(sb)
    np.testing.assert_allclose(vmapped, batched, atol=1e-14)


def test_blur_gradient_wrt_sigma(rng):
    frame = PixelGrid(10, 10)
    sb = gaussian_ellipse_sb(random_source(rng))
    x, y = frame.extended(8).supersampled(3).coordinates()
    s_img = sb(x, y)
    weights = jnp.asarray(rng.normal(size=frame.shape))

    def f(sig):
        return jnp.sum(weights * blur_operator(GaussianPSF(sig), frame, 3, 8)(s_img))

    f = jax.jit(f)
    sig0, h = 0.0813, 1e-6  # radius int(5 sig / d + 0.5) = 8 on [sig0 - h, sig0 + h]
    fd = (f(sig0 + h) - f(sig0 - h)) / (2 * h)
    g = jax.grad(f)(sig0)
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(jax.grad(f))(sig0), g, rtol=1e-12)


def test_psf_kernel_radius_and_validation():
    psf = GaussianPSF(0.08)
    assert kernel_radius(psf, 0.05) == int(5 * 1.6 + 0.5)
    assert required_margin(psf, 0.05, 3, supersampled_convolution=True) == int(
        np.ceil(int(5 * 1.6 * 3 + 0.5) / 3)
    )
    np.testing.assert_allclose(GaussianPSF.from_fwhm(0.188).sigma, 0.188 / FWHM)
    np.testing.assert_allclose(psf.fwhm, 0.08 * FWHM)
    for bad in (0.0, -0.1, np.nan):
        with pytest.raises(ValueError, match="sigma"):
            GaussianPSF(bad)
    with pytest.raises(ValueError, match="truncation"):
        GaussianPSF(0.08, truncation=0.0)


# ----------------------------------------------------------------------------- point sources
def _lenstronomy_point_sources(n, d, sigma, x, y, amp, ps_supersampling):
    ps = PointSource(["LENSED_POSITION"], lens_model=LensModel([]))
    image_model = ImageModel(
        lens_data(n, d),
        PSF(psf_type="GAUSSIAN", fwhm=sigma * FWHM),
        point_source_class=ps,
        kwargs_numerics=dict(point_source_supersampling_factor=ps_supersampling),
    )
    return image_model.image(kwargs_ps=[dict(ra_image=x, dec_image=y, point_amp=amp)])


def test_point_sources_match_lenstronomy(rng):
    n, d, sigma = 40, 0.05, 0.08
    x, y = rng.uniform(-0.5, 0.5, (2, 4))
    amp = rng.uniform(2, 20, 4)
    ours = np.asarray(point_source_image(GaussianPSF(sigma), PixelGrid(n, n, d), x, y, amp))
    errs = {}
    for s in (3, 11, 21):
        ref = _lenstronomy_point_sources(n, d, sigma, x, y, amp, s)
        errs[s] = np.max(np.abs(ours - ref)) / ref.max()
    assert errs[11] < 1e-3, errs
    assert errs[21] < errs[3], errs  # lenstronomy converges to the exact pixel integral
    np.testing.assert_allclose(ours.sum(), amp.sum(), rtol=1e-9)


def test_point_sources_module(rng):
    x, y = rng.uniform(-0.3, 0.3, (2, 4))
    amp = rng.uniform(1, 5, 4)
    ps = PointSources(x, y, amp)
    psf, grid = GaussianPSF(0.08), PixelGrid(36, 30)
    basis = ps.basis(psf, grid)
    assert basis.shape == (4, 30, 36) and ps.n_linear == 4
    np.testing.assert_allclose(jnp.tensordot(amp, basis, 1), ps.image(psf, grid), atol=1e-14)
    np.testing.assert_allclose(basis.sum(axis=(1, 2)), 1.0, atol=1e-8)
    np.testing.assert_allclose(basis, point_source_basis(psf, grid, x, y), atol=0)
    ps2 = ps.with_amplitudes(2 * amp)
    np.testing.assert_allclose(ps2.image(psf, grid), 2 * ps.image(psf, grid), atol=1e-14)
    # the brightest pixel is the one containing the source
    i, j = np.unravel_index(np.argmax(basis[0]), grid.shape)
    ii, jj = grid.arcsec_to_pixel(x[0], y[0])
    assert (i, j) == (int(np.floor(ii + 0.5)), int(np.floor(jj + 0.5)))
    with pytest.raises(ValueError):
        ps.with_amplitudes(amp[:3])
    with pytest.raises(ValueError):
        PointSources(x, y[:3], amp)
    with pytest.raises(ValueError):
        PointSources(x, y, np.r_[np.nan, amp[1:]])


def test_point_source_gradients_vs_finite_differences(rng):
    grid = PixelGrid(16, 16)
    weights = jnp.asarray(rng.normal(size=grid.shape))
    x, y = rng.uniform(-0.2, 0.2, (2, 2))
    amp = rng.uniform(1, 3, 2)

    def f(p):
        psf = GaussianPSF(p[0])
        return jnp.sum(weights * point_source_image(psf, grid, p[1:3], p[3:5], p[5:7]))

    f = jax.jit(f)
    p0 = jnp.concatenate([jnp.array([0.08]), x, y, amp])
    g = jax.grad(f)(p0)
    h = 1e-6
    fd = np.array([(f(p0.at[k].add(h)) - f(p0.at[k].add(-h))) / (2 * h) for k in range(p0.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(jax.jit(jax.grad(f))(p0), g, rtol=1e-12)


def test_point_sources_jit_vmap():
    grid = PixelGrid(12, 12)
    psf = GaussianPSF(0.08)
    xs = jnp.array([[0.01, -0.1], [0.05, 0.2], [-0.13, 0.0]])
    amp = jnp.array([1.0, 2.0])

    def render(ps):
        return ps.image(psf, grid)

    render_jit_ps = eqx.filter_jit(render)
    stack = jax.vmap(lambda x: render(PointSources(x, -x, amp)))(xs)
    loop = jnp.stack([render_jit_ps(PointSources(x, -x, amp)) for x in xs])
    np.testing.assert_allclose(stack, loop, atol=1e-15)
    np.testing.assert_allclose(render(PointSources(xs[0], -xs[0], amp)), loop[0], atol=1e-15)
    # a source far outside the grid contributes zero, finite gradients
    g = jax.jit(jax.grad(lambda x: point_source_image(psf, grid, x, 0.0, 1.0).sum()))(
        jnp.array([30.0])
    )
    assert np.all(np.isfinite(g))
