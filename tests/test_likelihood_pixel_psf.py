"""The cutout likelihood with a pixel PSF (and lens light) against lenstronomy 1.14.2's
``ImageModel`` with ``PSF('PIXEL')``: lensed Sérsic source + unlensed Sérsic lens light +
point sources, random parameters, on cutouts lying further than the kernel radius from the
frame edge (there lenstronomy's zero-padded frame convolution and the margin-traced cutouts
see the same light).

Extended light is the same arithmetic (bin, FFT convolution): measured ~2e-15 of the peak,
compared at 1e-12.
Point sources differ by the part of the outer kernel ring that lenstronomy's shift drops
(see :mod:`jaxcab.imaging.pixel_psf`): measured 1e-4 to 5e-4 of the peak for these stamps
(edge ~1e-4 of the peak), compared at 1e-3, the acceptance level.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.cutouts import Cutout, stack_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.io.lenstronomy import lens_to_lenstronomy, light_to_lenstronomy
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood import (
    SourceAndLensLight,
    log_likelihood,
    make_data,
    make_problem,
    render_cutouts,
)
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear

D = 0.05
FRAME = PixelGrid(48, 48, D)
# two rectangular cutouts of different sizes (padding), > 8 pixels from the frame edge
CUTOUTS = (Cutout(9, 10, 12, 14), Cutout(26, 24, 13, 11))


def psf_kernel(n, s=1, seed=0):
    """A non-Gaussian, asymmetric stamp (elliptical core + offset wing + ring + halo) of
    n x n sub-pixels of side D / s, with an edge ~1e-4 of its peak."""
    rng = np.random.default_rng(seed)
    u = (np.arange(n) - (n - 1) / 2) * D / s
    x, y = np.meshgrid(u, u)
    r = np.hypot(x, y)
    sig = (n - 1) / 2 * D / s / 4.0
    k = np.exp(-0.5 * (x**2 + 1.3 * y**2) / sig**2)
    k += 0.3 * np.exp(-0.5 * ((x - 0.6 * sig) ** 2 + (y + 0.4 * sig) ** 2) / (0.9 * sig) ** 2)
    k += 0.02 * np.exp(-0.5 * ((r - 2.5 * sig) / (0.4 * sig)) ** 2)
    k += 0.01 * (1.0 + (r / sig) ** 2) ** -1.5
    return k * (1 + 0.05 * rng.uniform(size=k.shape))


def random_models(rng):
    """Random EPL + shear, Sérsic source, Sérsic lens light, and one point source per
    cutout (inside it)."""
    lens = EPL(rng.uniform(0.5, 0.7), rng.uniform(0.8, 1.2), rng.uniform(0.7, 0.9),
               rng.uniform(0, np.pi), rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05))
    lens = lens + Shear(rng.uniform(0.02, 0.08), rng.uniform(0, np.pi))
    source = Sersic(rng.uniform(20, 40), rng.uniform(0.1, 0.2), rng.uniform(1, 3),
                    rng.uniform(0.6, 0.9), rng.uniform(0, np.pi), rng.uniform(-0.05, 0.05),
                    rng.uniform(-0.05, 0.05), b_n="approx")
    lens_light = Sersic(rng.uniform(5, 10), rng.uniform(0.3, 0.6), rng.uniform(2, 4),
                        rng.uniform(0.6, 0.9), rng.uniform(0, np.pi), rng.uniform(-0.05, 0.05),
                        rng.uniform(-0.05, 0.05), b_n="approx")
    xs, ys = [], []
    for c in CUTOUTS:
        x, y = c.grid(FRAME).coordinates()
        xs.append(float(jnp.mean(x)) + rng.uniform(-0.1, 0.1))
        ys.append(float(jnp.mean(y)) + rng.uniform(-0.1, 0.1))
    ps = PointSources(jnp.array(xs), jnp.array(ys), jnp.array(rng.uniform(20, 60, 2)))
    return lens, source, lens_light, ps


def lenstronomy_image(kernel, s_kernel, supersampling, supersampled_convolution, models,
                      point_sources=True):
    lens, source, lens_light, ps = models
    x0, y0 = FRAME.pixel_to_arcsec(0, 0)
    data = ImageData(image_data=np.zeros(FRAME.shape), transform_pix2angle=np.eye(2) * D,
                     ra_at_xy_0=float(x0), dec_at_xy_0=float(y0))
    psf = PSF("PIXEL", kernel_point_source=kernel.copy(),
              point_source_supersampling_factor=s_kernel)
    lens_names, kw_lens = lens_to_lenstronomy(lens)
    src_names, kw_src = light_to_lenstronomy(source)
    ll_names, kw_ll = light_to_lenstronomy(lens_light)
    numerics = dict(supersampling_factor=supersampling,
                    supersampling_convolution=supersampled_convolution,
                    supersampling_kernel_size=None)
    model = ImageModel(data, psf, lens_model_class=LensModel(lens_names),
                       source_model_class=LightModel(src_names),
                       lens_light_model_class=LightModel(ll_names),
                       point_source_class=PointSource(["UNLENSED"]), kwargs_numerics=numerics)
    kw_ps = [dict(ra_image=np.asarray(ps.x), dec_image=np.asarray(ps.y),
                  point_amp=np.asarray(ps.amp))]
    return model.image(kwargs_lens=kw_lens, kwargs_source=kw_src, kwargs_lens_light=kw_ll,
                       kwargs_ps=kw_ps, point_source_add=point_sources)


CASES = [(11, 1, 1, False), (13, 1, 2, False), (33, 3, 3, True), (33, 3, 3, False)]


@pytest.mark.parametrize("n, s_kernel, supersampling, supersampled_convolution", CASES)
def test_cutout_model_vs_lenstronomy(n, s_kernel, supersampling, supersampled_convolution,
                                     rng):
    kernel = psf_kernel(n, s_kernel, seed=n)
    models = random_models(rng)
    lens, source, lens_light, ps = models
    psf = PixelPSF(kernel, s_kernel)
    problem = make_problem(FRAME, CUTOUTS, psf, supersampling,
                           supersampled_convolution=supersampled_convolution)
    light = SourceAndLensLight(source, lens_light)
    opts = (kernel, s_kernel, supersampling, supersampled_convolution, models)

    ref_ext, _ = stack_cutouts(jnp.asarray(lenstronomy_image(*opts, point_sources=False)),
                               CUTOUTS)
    ours_ext = render_cutouts(problem, lens, light, None)
    peak = float(ref_ext.max())
    assert np.abs(ours_ext - ref_ext).max() / peak < 1e-12
    # the lens light alone is a real part of it (not a vanishing contribution)
    ll_only = render_cutouts(problem, lens, SourceAndLensLight(None, lens_light), None)
    assert float(ll_only.max()) > 0.05 * peak

    ref, _ = stack_cutouts(jnp.asarray(lenstronomy_image(*opts)), CUTOUTS)
    ours = render_cutouts(problem, lens, light, ps)
    assert np.abs(ours - ref).max() / float(ref.max()) < 1e-3


def test_solved_amplitudes_match_lenstronomy_image(rng):
    """Noiseless lenstronomy data: the solve recovers the true amplitudes (source, lens
    light, point sources) and the solved model matches the data to 1e-3 of its peak."""
    kernel = psf_kernel(13, 1, seed=4)
    models = random_models(rng)
    lens, source, lens_light, ps = models
    psf = PixelPSF(kernel)
    problem = make_problem(FRAME, CUTOUTS, psf, 2)
    image = lenstronomy_image(kernel, 1, 2, False, models)
    data = make_data(problem, image, NoiseModel(0.005, 1000.0))
    light = SourceAndLensLight(source.with_amplitudes(jnp.ones(1)),
                               lens_light.with_amplitudes(jnp.ones(1)))
    res = log_likelihood(problem, data, lens, light, ps.with_amplitudes(jnp.ones(2)))
    truth = np.concatenate([[float(source.amp), float(lens_light.amp)], np.asarray(ps.amp)])
    np.testing.assert_allclose(res.amplitudes, truth, rtol=2e-3)
    assert np.abs(res.model - data.data).max() / float(data.data.max()) < 1e-3
    assert not bool(res.ill_conditioned)


def test_gradients_through_pixel_psf(rng):
    """d log L / d (lens, lens light, point-source positions) with a pixel PSF: finite and
    equal to central finite differences."""
    kernel = psf_kernel(33, 3, seed=5)
    lens, source, lens_light, ps = random_models(rng)
    psf = PixelPSF(kernel, 3)
    problem = make_problem(FRAME, CUTOUTS, psf, 3, supersampled_convolution=True)
    truth_light = SourceAndLensLight(source, lens_light)
    image = render_cutouts(problem, lens, truth_light, ps)
    noise = NoiseModel(0.005, 1000.0)
    noisy = image + 0.01 * jnp.asarray(rng.normal(size=image.shape))
    data = make_data(problem, jnp.where(problem.mask, noisy, 0.0), noise)

    @jax.jit
    def loss(p):
        epl = lens[0]
        ln = EPL(p[0], epl.t, epl.q, epl.phi, epl.center_x, epl.center_y) + lens[1]
        ll = Sersic(1.0, p[1], lens_light.n_sersic, lens_light.q, lens_light.phi,
                    lens_light.center_x, lens_light.center_y, b_n="approx")
        pts = PointSources(p[2:4], p[4:6], jnp.ones(2))
        return log_likelihood(problem, data, ln, SourceAndLensLight(source, ll),
                              pts).log_likelihood

    # positions away from the kernel's sub-pixel nodes: inside one bilinear piece
    p0 = jnp.concatenate([jnp.array([lens[0].theta_E + 0.003, lens_light.R_sersic * 1.02]),
                          ps.x + 0.0013, ps.y - 0.0021])
    grad = jax.grad(loss)(p0)
    assert np.all(np.isfinite(grad)) and np.all(np.abs(grad) > 0)
    h = 1e-6
    fd = np.array([(loss(p0.at[i].add(h)) - loss(p0.at[i].add(-h))) / (2 * h)
                   for i in range(p0.size)])
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_bad_psf_and_options():
    with pytest.raises(ValueError, match="GaussianPSF or a PixelPSF"):
        make_problem(FRAME, CUTOUTS, np.ones((3, 3)))
    with pytest.raises(ValueError, match="supersampling_factor"):
        make_problem(FRAME, CUTOUTS, PixelPSF(psf_kernel(9, 3), 3), 2,
                     supersampled_convolution=True)
    with pytest.raises(ValueError, match="lens_light must be a LightProfile"):
        SourceAndLensLight(None, None)
