"""Pixel PSF (jaxcab.imaging.pixel_psf) against lenstronomy 1.14.2's PSF('PIXEL') ImageModel.

Extended light: same arithmetic as lenstronomy (bin, FFT-convolve with zero padding), so the
images agree to ~1e-12 of the peak (FFT rounding); compared at 1e-10. Point sources: the same
bilinear kernel shift, except that lenstronomy drops the part of the outermost kernel ring that
the shift moves out of the stamp (see the module docstring): for the test kernel, whose edge
is 6e-4 of its peak, measured 3e-4 (pixel kernel) and 8e-5 (3x supersampled kernel) of the
image peak, compared at 1e-3 (the acceptance level). The whole
frame is a rectangle (no mask), where lenstronomy's supersampling is reliable.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging import psf as gaussian
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.pixel_psf import (
    PixelPSF,
    pixel_blur_operator,
    point_source_basis,
    point_source_image,
    render_surface_brightness,
)
from jaxcab.light.sersic import Sersic

D = 0.05
GRID = PixelGrid(44, 44, D, (0.03, -0.02))  # lenstronomy needs square frames
RECT = PixelGrid(44, 38, D, (0.03, -0.02))  # nx != ny to catch transposes


def _kernel(n, s=1, seed=0):
    """A non-Gaussian, asymmetric PSF stamp (core + offset wing + ring) of n x n sub-pixels
    of side D / s, truncated where its halo is ~1e-4 of its peak."""
    rng = np.random.default_rng(seed)
    u = (np.arange(n) - (n - 1) / 2) * D / s
    x, y = np.meshgrid(u, u)
    r = np.hypot(x, y)
    sig = (n - 1) / 2 * D / s / 4.0
    k = np.exp(-0.5 * (x**2 + 1.3 * y**2) / sig**2)
    k += 0.3 * np.exp(-0.5 * ((x - 0.6 * sig) ** 2 + (y + 0.4 * sig) ** 2) / (0.9 * sig) ** 2)
    k += 0.02 * np.exp(-0.5 * ((r - 2.5 * sig) / (0.4 * sig)) ** 2)
    k += 0.01 * (1.0 + (r / sig) ** 2) ** -1.5  # power-law halo: the stamp is truncated
    k *= 1 + 0.05 * rng.uniform(size=k.shape)
    return k


def _light():
    return Sersic(30.0, 0.25, 2.5, 0.7, 0.4, 0.05, -0.03, b_n="approx")


def _lenstronomy_model(kernel, s_kernel, supersampling, supersampled_convolution):
    ny, nx = GRID.shape
    x0, y0 = GRID.pixel_to_arcsec(0, 0)
    data = ImageData(
        image_data=np.zeros((ny, nx)),
        transform_pix2angle=np.eye(2) * D,
        ra_at_xy_0=float(x0),
        dec_at_xy_0=float(y0),
    )
    psf = PSF(
        "PIXEL", kernel_point_source=kernel.copy(), point_source_supersampling_factor=s_kernel
    )
    numerics = dict(
        supersampling_factor=supersampling,
        supersampling_convolution=supersampled_convolution,
        supersampling_kernel_size=None,
    )
    return ImageModel(
        data,
        psf,
        lens_light_model_class=LightModel(["SERSIC_ELLIPSE"]),
        point_source_class=PointSource(["UNLENSED"]),
        kwargs_numerics=numerics,
    )


def _kwargs_light(p):
    from jaxcab.io.lenstronomy import light_to_lenstronomy

    return light_to_lenstronomy(p)[1]


@pytest.mark.parametrize(
    "n, s_kernel, supersampling, supersampled_convolution",
    [(25, 1, 1, False), (31, 1, 3, False), (45, 3, 3, True), (45, 3, 2, False)],
)
def test_extended_light_vs_lenstronomy(n, s_kernel, supersampling, supersampled_convolution):
    kernel = _kernel(n, s_kernel)
    psf = PixelPSF(kernel, s_kernel)
    light = _light()
    lt = _lenstronomy_model(kernel, s_kernel, supersampling, supersampled_convolution)
    ref = lt.image(kwargs_lens_light=_kwargs_light(light), point_source_add=False)
    # margin 0 = lenstronomy's frame convolution (zero padded)
    ours = render_surface_brightness(
        light.surface_brightness,
        GRID,
        psf,
        supersampling,
        margin=0,
        supersampled_convolution=supersampled_convolution,
    )
    assert np.abs(ours - ref).max() / ref.max() < 1e-10
    # the default margin: the inner pixels (further than the kernel radius from the frame edge)
    # are the same, the edge pixels get the light from outside the frame
    full = render_surface_brightness(
        light.surface_brightness,
        GRID,
        psf,
        supersampling,
        supersampled_convolution=supersampled_convolution,
    )
    m = psf.margin(supersampled_convolution)
    inner = (slice(m, -m), slice(m, -m))
    assert np.abs(full[inner] - ref[inner]).max() / ref.max() < 1e-10


def test_point_sources_vs_lenstronomy(rng):
    for n, s_kernel in ((25, 1), (45, 3)):
        kernel = _kernel(n, s_kernel, seed=n)
        edge = max(np.abs(kernel[[0, -1]]).max(), np.abs(kernel[:, [0, -1]]).max())
        assert 1e-5 < edge / kernel.max() < 1e-3  # a truncated stamp, as real PSFs
        psf = PixelPSF(kernel, s_kernel)
        x = rng.uniform(-0.5, 0.5, 4) + GRID.origin[0]
        y = rng.uniform(-0.4, 0.4, 4) + GRID.origin[1]
        amp = rng.uniform(50, 200, 4)
        lt = _lenstronomy_model(kernel, s_kernel, 1, False)
        kw_ps = [dict(ra_image=x, dec_image=y, point_amp=amp)]
        ref = lt.image(kwargs_ps=kw_ps, source_add=False, lens_light_add=False)
        ours = point_source_image(psf, GRID, x, y, amp)
        assert np.abs(ours - ref).max() / ref.max() < 1e-3
        np.testing.assert_allclose(ours.sum(), amp.sum(), rtol=1e-12)  # flux conserved


def test_point_source_at_pixel_centre_is_the_kernel():
    kernel = _kernel(11)
    psf = PixelPSF(kernel)
    x, y = GRID.pixel_to_arcsec(20, 17)
    img = point_source_basis(psf, GRID, x, y)[0]
    np.testing.assert_allclose(img[15:26, 12:23], kernel / kernel.sum(), rtol=0, atol=1e-15)


def test_gaussian_kernel_reproduces_gaussian_psf(rng):
    g = gaussian.GaussianPSF(0.08)
    r = gaussian.kernel_radius(g, D)
    k1 = np.exp(-0.5 * (np.arange(-r, r + 1) * D / 0.08) ** 2)
    psf = PixelPSF(np.outer(k1, k1))
    light = _light()
    for s in (1, 3):
        ours = render_surface_brightness(light.surface_brightness, RECT, psf, s)
        ref = gaussian.render_surface_brightness(light.surface_brightness, RECT, g, s)
        assert np.abs(ours - ref).max() / ref.max() < 1e-12
    # point sources: the Gaussian integrated over sub-pixels of D/5, bilinearly shifted and
    # summed, converges to the exactly pixel-integrated Gaussian (error ~ (D/5)^2 curvature)
    s, n = 5, 61
    u = (np.arange(n) - (n - 1) / 2) * D / s
    f = gaussian.pixel_fractions(u, D / s, 0.0, 0.08)[0]
    psf5 = PixelPSF(np.outer(f, f), s)
    x, y = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
    ours = point_source_basis(psf5, RECT, x, y)
    ref = gaussian.point_source_basis(g, RECT, x, y)
    # bilinear interpolation error ~ h^2 / 8 |f''| ~ (D/5)^2 / (8 sigma^2) ~ 2e-3 of the peak
    assert np.abs(ours - ref).max() / ref.max() < 5e-3


def test_point_source_gradients(rng):
    psf = PixelPSF(_kernel(25, 3, seed=3), 3)
    w = jnp.asarray(rng.normal(size=GRID.shape))

    def loss(pos):
        return jnp.sum(w * point_source_image(psf, GRID, pos[:2], pos[2:], jnp.array([1.0, 2.0])))

    pos = jnp.array([0.0123, -0.2031, 0.1517, 0.0419])  # away from sub-pixel centres
    grad = jax.grad(loss)(pos)
    assert np.all(np.isfinite(grad))
    h = 1e-6  # the image is piecewise bilinear: a step inside one linear piece
    fd = np.array([(loss(pos.at[i].add(h)) - loss(pos.at[i].add(-h))) / (2 * h) for i in range(4)])
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())
    # jit equals eager, and vmapped over sources equals looped
    np.testing.assert_allclose(jax.jit(loss)(pos), loss(pos), rtol=1e-14)
    xs, ys = jnp.array([0.1, -0.2]), jnp.array([0.05, 0.3])
    batched = point_source_basis(psf, GRID, xs, ys)
    for k in range(2):
        np.testing.assert_allclose(batched[k], point_source_basis(psf, GRID, xs[k], ys[k])[0])


def test_blur_operator_batches_and_jits():
    psf = PixelPSF(_kernel(15))
    blur = pixel_blur_operator(psf, RECT, 2)
    x, y = RECT.extended(blur.margin).supersampled(2).coordinates()
    sb = jnp.stack([_light().surface_brightness(x, y), jnp.ones_like(x)])
    out = eqx.filter_jit(lambda b, a: b(a))(blur, sb)
    assert out.shape == (2, *RECT.shape)
    np.testing.assert_allclose(out[0], blur(sb[0]), rtol=1e-13, atol=1e-13 * out[0].max())
    # a uniform surface brightness stays uniform (flux per pixel = area) with a full margin
    np.testing.assert_allclose(out[1], D**2, rtol=1e-12)


@pytest.mark.parametrize(
    "kernel, s, match",
    [
        (np.ones((4, 5)), 1, "odd"),
        (np.ones((5,)), 1, "2-D"),
        (np.full((3, 3), np.nan), 1, "NaN"),
        (-np.ones((3, 3)), 1, "positive sum"),
        (np.ones((3, 3)), 0, "supersampling_factor"),
    ],
)
def test_bad_kernels(kernel, s, match):
    with pytest.raises(ValueError, match=match):
        PixelPSF(kernel, s)


def test_bad_options():
    psf = PixelPSF(np.ones((9, 9)), 3)
    with pytest.raises(ValueError, match="supersampling_factor"):
        pixel_blur_operator(psf, GRID, 2, supersampled_convolution=True)
    with pytest.raises(ValueError, match="even factor"):
        PixelPSF(np.ones((9, 9)), 2).pixel_kernel  # noqa: B018
    with pytest.raises(ValueError, match="margin"):
        pixel_blur_operator(psf, GRID, 1, margin=-1)
    np.testing.assert_allclose(PixelPSF(np.ones((3, 3)) * 7).kernel.sum(), 1.0)
