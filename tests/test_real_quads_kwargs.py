"""lenstronomy-style data in: :func:`jaxcab.io.lenstronomy.observation_from_kwargs` against
lenstronomy 1.14.2's ``ImageModel`` / ``ImageLinearFit`` built from the same kwargs.

Frames with ``T = diag(-d, d)`` (RA to the left), a rotated and flipped ``T``, and a sheared,
non-square one; a pixel PSF (asymmetric, so a flip would show) with and without a PSF
variance map; EPL + shear (analytic Hessians), Sérsic source and lens light, four point
sources. The kernel's and the variance map's outer rings are zero: there lenstronomy's
``ndimage.shift`` and jaxcab's flux-conserving bilinear stamp agree exactly (see
:mod:`jaxcab.imaging.pixel_psf`). Cutouts lie more than the kernel radius inside the frame
(lenstronomy convolves the whole frame with zero padding). Model images and log L agree to
<= 1e-8 relative (measured: model 2e-15 of the peak, log L 1.5e-12 relative, all three
frames; `python` loop over TRANSFORMS with the test helpers).
"""

import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_linear_solve import ImageLinearFit
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource
from lenstronomy.Util import util

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.cutouts import Cutout, cutout_mask, make_cutouts, stack_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.io.lenstronomy import (
    lens_to_lenstronomy,
    light_to_lenstronomy,
    observation_from_kwargs,
)
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood import SourceAndLensLight, log_likelihood, make_data, render_cutouts
from jaxcab.likelihood.imaging import psf_variance
from jaxcab.likelihood.problem import problem_for
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear

D = 0.05
NY, NX = 40, 40  # lenstronomy's supersampled grids must be square
CUTOUTS = (Cutout(6, 6, 12, 12), Cutout(6, 22, 12, 13), Cutout(19, 6, 11, 12),
           Cutout(19, 22, 12, 12))
# quasar pixel positions (col, row), inside their cutouts, off the pixel centres
QUASAR_PIX = np.array([[11.3, 11.8], [28.6, 11.2], [11.9, 24.4], [27.2, 25.3]])


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


TRANSFORMS = {
    "flipped": np.diag([-D, D]),
    "rotated": D * rotation(0.4) @ np.diag([-1.0, 1.0]),
    "sheared": np.array([[-0.0502, 0.003], [0.002, 0.0497]]),
}


def kernel_and_variance(n=11, seed=0):
    """Asymmetric kernel and variance map, zero on their outer ring."""
    rng = np.random.default_rng(seed)
    u = np.arange(n) - (n - 1) / 2
    x, y = np.meshgrid(u, u)
    k = np.exp(-0.5 * (x**2 + 1.4 * y**2) / 1.6**2) + 0.2 * np.exp(
        -0.5 * ((x - 1.5) ** 2 + (y + 1.0) ** 2) / 1.2**2)
    k *= 1 + 0.05 * rng.uniform(size=k.shape)
    k[[0, -1], :] = k[:, [0, -1]] = 0.0
    var = (0.08 * k) ** 2 * (1 + rng.uniform(size=k.shape))
    return k / k.sum() * 1.3, var  # not normalised: lenstronomy rescales the map by sum²


def models(rng):
    lens = EPL(0.62, 1.1, 0.8, 0.3, 0.02, -0.01) + Shear(0.05, 1.1)
    source = Sersic(30.0, 0.25, 1.8, 0.7, 0.5, 0.03, 0.01, b_n="approx")
    lens_light = Sersic(8.0, 0.5, 3.0, 0.8, 1.2, 0.0, 0.02, b_n="approx")
    amp = rng.uniform(30.0, 60.0, 4)
    return lens, source, lens_light, amp


def kwargs(transform, rng, with_variance=True):
    centre = np.array([(NX - 1) / 2, (NY - 1) / 2])
    ra0, dec0 = -transform @ centre + np.array([0.03, -0.02])
    kernel, var = kernel_and_variance()
    kw_data = dict(image_data=np.zeros((NY, NX)), background_rms=0.01, exposure_time=900.0,
                   transform_pix2angle=transform, ra_at_xy_0=float(ra0), dec_at_xy_0=float(dec0))
    kw_psf = dict(psf_type="PIXEL", kernel_point_source=kernel,
                  point_source_supersampling_factor=1)
    if with_variance:
        kw_psf["psf_variance_map"] = var
    xy = transform @ QUASAR_PIX.T + np.array([[ra0], [dec0]])
    return kw_data, kw_psf, xy[0], xy[1]


def lenstronomy_classes(kw_data, kw_psf, m, supersampling, linear):
    lens, source, lens_light, _ = m
    names, _ = lens_to_lenstronomy(lens)
    numerics = dict(supersampling_factor=supersampling, supersampling_convolution=False)
    cls = ImageLinearFit if linear else ImageModel
    extra = dict(likelihood_mask=cutout_mask(PixelGrid(NX, NY, D), CUTOUTS)) if linear else {}
    return cls(ImageData(**kw_data), PSF(**{k: np.copy(v) if isinstance(v, np.ndarray) else v
                                            for k, v in kw_psf.items()}),
               lens_model_class=LensModel(names), source_model_class=LightModel(["SERSIC_ELLIPSE"]),
               lens_light_model_class=LightModel(["SERSIC_ELLIPSE"]),
               point_source_class=PointSource(["UNLENSED"]), kwargs_numerics=numerics, **extra)


def lt_kwargs(m, x, y):
    lens, source, lens_light, amp = m
    return dict(kwargs_lens=lens_to_lenstronomy(lens)[1],
                kwargs_source=light_to_lenstronomy(source)[1],
                kwargs_lens_light=light_to_lenstronomy(lens_light)[1],
                kwargs_ps=[dict(ra_image=np.asarray(x), dec_image=np.asarray(y),
                                point_amp=np.asarray(amp))])


@pytest.mark.parametrize("name", list(TRANSFORMS))
def test_frame_is_lenstronomy_pixel_grid(name):
    """Pixel and sub-pixel centres and sky -> pixel equal lenstronomy's (1e-13 arcsec)."""
    t = TRANSFORMS[name]
    NY = 36  # noqa: N806  (a non-square frame: rows and columns not mixed up)
    lt = ImageData(np.zeros((NY, NX)), transform_pix2angle=t, ra_at_xy_0=0.3, dec_at_xy_0=-0.7)
    grid = PixelGrid.from_transform(NX, NY, t, 0.3, -0.7)
    x, y = grid.coordinates()
    ra, dec = lt.pixel_coordinates
    np.testing.assert_allclose(x, ra, atol=1e-13)
    np.testing.assert_allclose(y, dec, atol=1e-13)
    sq = ImageData(np.zeros((NX, NX)), transform_pix2angle=t, ra_at_xy_0=0.3, dec_at_xy_0=-0.7)
    ra_q, dec_q = sq.pixel_coordinates  # make_subgrid needs a square grid
    ra_s, dec_s = util.make_subgrid(util.image2array(ra_q), util.image2array(dec_q), 3)
    xs, ys = PixelGrid.from_transform(NX, NX, t, 0.3, -0.7).supersampled(3).coordinates()
    np.testing.assert_allclose(xs, util.array2image(ra_s), atol=1e-13)
    np.testing.assert_allclose(ys, util.array2image(dec_s), atol=1e-13)
    col, row = lt.map_coord2pix(0.11, 0.23)
    i, j = grid.arcsec_to_pixel(0.11, 0.23)
    np.testing.assert_allclose([float(j), float(i)], [col, row], atol=1e-12)
    win = grid.window(5, 7, 4, 6)
    np.testing.assert_allclose(win.coordinates()[0], ra[5:9, 7:13], atol=1e-13)
    np.testing.assert_allclose(grid.transform_pix2angle, t, rtol=1e-14)
    assert grid.aligned is False
    with pytest.raises(ValueError, match="aligned grid"):
        _ = grid.x


@pytest.mark.parametrize("name", list(TRANSFORMS))
def test_model_and_log_likelihood_match_lenstronomy(name, rng):
    m = models(rng)
    kw_data, kw_psf, x, y = kwargs(TRANSFORMS[name], rng)
    ps = PointSources(jnp.asarray(x), jnp.asarray(y), jnp.asarray(m[3]))
    kw = lt_kwargs(m, x, y)
    model_lt = lenstronomy_classes(kw_data, kw_psf, m, 2, False).image(**kw)

    obs = observation_from_kwargs(kw_data, kw_psf, x, y, cutouts=CUTOUTS, supersampling=2)
    problem = problem_for(obs)
    light = SourceAndLensLight(m[1], m[2])
    ours = render_cutouts(problem, m[0], light, ps)
    ref, _ = stack_cutouts(jnp.asarray(model_lt), CUTOUTS)
    assert float(jnp.abs(ours - ref).max()) < 1e-8 * float(ref.max())

    # noisy data -> ImageLinearFit (amplitudes solved, PSF variance map in both variances)
    data = model_lt + rng.normal(size=model_lt.shape) * np.sqrt(0.01**2 + model_lt / 900.0)
    kw_data = {**kw_data, "image_data": data}
    fit = lenstronomy_classes(kw_data, kw_psf, m, 2, True)
    ref_logl, param = fit.likelihood_data_given_model(**kw, source_marg=False)
    obs = observation_from_kwargs(kw_data, kw_psf, x, y, cutouts=CUTOUTS, supersampling=2)
    res = log_likelihood(problem, make_data(problem, obs.data, obs.noise), m[0], light, ps)
    assert abs(float(res.log_likelihood) - ref_logl) < 1e-8 * abs(ref_logl)
    np.testing.assert_allclose(res.amplitudes, param, rtol=1e-7)
    # the variance map is a real part of it
    e = psf_variance(problem, make_data(problem, obs.data, obs.noise).data, ps)
    assert float(e.max()) > 0.01**2
    obs_plain = observation_from_kwargs(kw_data, {k: v for k, v in kw_psf.items()
                                                  if k != "psf_variance_map"},
                                        x, y, cutouts=CUTOUTS, supersampling=2)
    pb = problem_for(obs_plain)
    plain = log_likelihood(pb, make_data(pb, obs.data, obs.noise), m[0], light, ps)
    assert abs(float(plain.log_likelihood) - ref_logl) > 0.01 * abs(ref_logl)


def test_default_cutouts_are_two_arcsec(rng):
    kw_data, kw_psf, x, y = kwargs(TRANSFORMS["flipped"], rng, with_variance=False)
    big = np.zeros((120, 120))
    t = np.diag([-0.04, 0.04])
    kw_data = {**kw_data, "image_data": big, "transform_pix2angle": t,
               "ra_at_xy_0": 2.38, "dec_at_xy_0": -2.38}
    xs, ys = np.array([1.0, -1.0, 0.1, -0.2]), np.array([0.2, -0.1, 1.1, -1.2])
    obs = observation_from_kwargs(kw_data, kw_psf, xs, ys, z_lens=0.5, z_source=2.0, name="a")
    assert obs.cutouts == make_cutouts(obs.frame, xs, ys, size=50)  # 2" / 0.04"
    assert obs.cutouts != make_cutouts(obs.frame, xs, ys, size=40)
    assert obs.frame.pixel_scale == pytest.approx(0.04) and obs.name == "a"


def test_bad_input_names_the_problem(rng):
    kw_data, kw_psf, x, y = kwargs(TRANSFORMS["flipped"], rng)
    opts = dict(cutouts=CUTOUTS)
    for key in ("image_data", "background_rms", "transform_pix2angle", "ra_at_xy_0"):
        with pytest.raises(ValueError, match=key):
            observation_from_kwargs({k: v for k, v in kw_data.items() if k != key}, kw_psf,
                                    x, y, **opts)
    with pytest.raises(ValueError, match="phi_rot"):
        observation_from_kwargs({**kw_data, "phi_rot": 0.1}, kw_psf, x, y, **opts)
    img = np.zeros((NY, NX))
    img[3, 4] = np.nan
    with pytest.raises(ValueError, match="1 NaN/inf pixels"):
        observation_from_kwargs({**kw_data, "image_data": img}, kw_psf, x, y, **opts)
    with pytest.raises(ValueError, match="odd"):
        observation_from_kwargs(kw_data, {**kw_psf, "kernel_point_source": np.ones((10, 10))},
                                x, y, **opts)
    with pytest.raises(ValueError, match="psf_type"):
        observation_from_kwargs(kw_data, {**kw_psf, "psf_type": "NONE"}, x, y, **opts)
    with pytest.raises(ValueError, match="off the frame"):
        observation_from_kwargs(kw_data, kw_psf, x + 5.0, y, **opts)
    overlapping = (CUTOUTS[0], Cutout(8, 8, 12, 12), *CUTOUTS[2:])
    with pytest.raises(ValueError, match="overlap"):
        observation_from_kwargs(kw_data, kw_psf, x, y, cutouts=overlapping)
    with pytest.raises(ValueError, match="exposure_time"):
        observation_from_kwargs({**kw_data, "exposure_time": np.ones((NY, NX))}, kw_psf,
                                x, y, **opts)
    with pytest.raises(ValueError, match="5x5 pixel box"):
        tight = (Cutout(10, 9, 5, 5), *CUTOUTS[1:])
        observation_from_kwargs(kw_data, kw_psf, x, y, cutouts=tight)


def test_fits_writer_refuses_a_rotated_frame(rng, tmp_path):
    from jaxcab.io.fits import write_observation

    kw_data, kw_psf, x, y = kwargs(TRANSFORMS["rotated"], rng)
    obs = observation_from_kwargs(kw_data, kw_psf, x, y, cutouts=CUTOUTS)
    with pytest.raises(ValueError, match="aligned grid"):
        write_observation(tmp_path / "a.fits", obs)
