"""simulate_image: full-frame mocks against lenstronomy 1.14.2, noise, cutouts, bad input.

Tolerances: the lensed extended light is the same linear map of the same surface brightness
(EPL + SHEAR analytic in lenstronomy), so it agrees to rounding away from the frame edge
(asserted 1e-9 of the peak); within the PSF margin of the frame edge lenstronomy pads with the
edge pixels while we trace the light there, so that band is excluded. Point sources:
lenstronomy's interpolated supersampled PSF (factor 11) vs our exact pixel integral, ~3e-4 of
the peak (asserted 1e-3).
"""

import jax
import jax.numpy as jnp
import lenstronomy.Util.simulation_util as sim_util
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
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.io.lenstronomy import lens_to_lenstronomy, light_to_lenstronomy
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.likelihood.simulate import render_arc, simulate_image
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear

FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))
FRAME = PixelGrid(64, 64)
PSF_ = GaussianPSF(0.08)
NOISE = NoiseModel()


@pytest.fixture(scope="module")
def models():
    rng = np.random.default_rng(11)
    lens = EPL(0.9, 1.1, 0.8, 0.7) + Shear(0.04, 0.3)
    source = Sersic(15.0, 0.2, 2.5, 0.8, -0.4, 0.02, 0.05, b_n="approx") + Shapelets(
        4, 0.12, 0.02, 0.05, rng.normal(0.0, 2.0, 15)
    )
    ps = PointSources(rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), rng.uniform(5, 20, 3))
    return lens, source, ps


def _lenstronomy_image(lens, source, ps, s, with_ps):
    lens_names, kw_lens = lens_to_lenstronomy(lens)
    src_names, kw_src = light_to_lenstronomy(source)
    lens_model = LensModel(lens_names)
    kw = dict(
        lens_model_class=lens_model,
        source_model_class=LightModel(src_names),
        kwargs_numerics=dict(supersampling_factor=s, point_source_supersampling_factor=11),
    )
    kw_ps = None
    if with_ps:
        kw["point_source_class"] = PointSource(["LENSED_POSITION"], lens_model=lens_model)
        kw_ps = [
            dict(
                ra_image=np.asarray(ps.x), dec_image=np.asarray(ps.y), point_amp=np.asarray(ps.amp)
            )
        ]
    data = ImageData(**sim_util.data_configure_simple(FRAME.nx, FRAME.pixel_scale))
    im = ImageModel(data, PSF(psf_type="GAUSSIAN", fwhm=0.08 * FWHM), **kw)
    return im.image(kw_lens, kw_src, kwargs_ps=kw_ps)


@pytest.mark.parametrize("s", [2])
def test_full_frame_matches_lenstronomy(models, s):
    lens, source, ps = models
    sim = simulate_image(
        lens, source, ps, FRAME, PSF_, NOISE, key=jax.random.key(0), supersampling=s
    )
    m = sim.margin
    inner = (slice(m, -m), slice(m, -m))
    ref_arc = _lenstronomy_image(lens, source, ps, s, with_ps=False)
    ref = _lenstronomy_image(lens, source, ps, s, with_ps=True)
    err_arc = np.max(np.abs(np.asarray(sim.arc_model)[inner] - ref_arc[inner])) / ref_arc.max()
    err = np.max(np.abs(np.asarray(sim.model)[inner] - ref[inner])) / ref.max()
    assert err_arc < 1e-9, err_arc
    assert err < 1e-3, err


def test_outputs_noise_and_cutouts(models):
    lens, source, ps = models
    cutouts = (Cutout(10, 12, 16), Cutout(36, 30, 18, 20))
    key = jax.random.key(5)
    sim = simulate_image(
        lens,
        source,
        ps,
        FRAME,
        PSF_,
        NOISE,
        key=key,
        supersampling=1,
        cutouts=cutouts,
        n_realizations=3,
    )
    model = np.asarray(sim.model)
    np.testing.assert_allclose(model, sim.arc_model + sim.point_source_model, atol=0)
    np.testing.assert_allclose(
        sim.noise_map, np.sqrt(0.0058**2 + np.maximum(model, 0) / 1428.0), rtol=1e-14
    )
    assert sim.data.shape == (3, 64, 64) and sim.cutouts.data.shape == (3, 2, 18, 20)
    # normalised residuals: unit variance, zero mean (3 x 4096 pixels)
    r = (np.asarray(sim.data) - model) / np.asarray(sim.noise_map)
    assert abs(r.std() - 1.0) < 0.05 and abs(r.mean()) < 0.05
    # the same key gives the same data; one realisation has the frame shape
    again = simulate_image(
        lens, source, ps, FRAME, PSF_, NOISE, key=key, supersampling=1, n_realizations=3
    )
    np.testing.assert_array_equal(again.data, sim.data)
    one = simulate_image(lens, source, ps, FRAME, PSF_, NOISE, key=key, supersampling=1)
    assert one.data.shape == (64, 64) and one.cutouts is None
    # cutouts are the frame's pixels, padded, with their mask
    for name in ("model", "arc_model", "point_source_model", "noise_map", "data"):
        full = getattr(sim, name)
        np.testing.assert_array_equal(getattr(sim.cutouts, name), stack_cutouts(full, cutouts)[0])
    assert sim.cutouts.mask.sum() == 16 * 16 + 18 * 20
    # no lens: the unlensed source; no source: point sources only
    unlensed = simulate_image(None, source, None, FRAME, PSF_, NOISE, key=key, supersampling=1)
    np.testing.assert_allclose(unlensed.model.sum(), unlensed.arc_model.sum(), rtol=1e-14)
    ps_only = simulate_image(lens, None, ps, FRAME, PSF_, NOISE, key=key)
    np.testing.assert_array_equal(ps_only.arc_model, jnp.zeros(FRAME.shape))
    np.testing.assert_allclose(ps_only.model, sim.point_source_model, atol=0)


def test_chunked_evaluation_is_exact(models):
    lens, source, _ = models
    a = render_arc(lens, source, FRAME, PSF_, 2, 8, 7)  # 7 does not divide the 160 rows
    b = render_arc(lens, source, FRAME, PSF_, 2, 8, 1000)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-14 * float(b.max()))


def test_bad_input(models):
    lens, source, ps = models
    kw = dict(key=jax.random.key(0))
    with pytest.raises(ValueError, match="off the"):
        simulate_image(lens, source, ps, FRAME, PSF_, NOISE, cutouts=[Cutout(60, 0, 10)], **kw)
    with pytest.raises(ValueError, match="overlap"):
        simulate_image(
            lens, source, ps, FRAME, PSF_, NOISE, cutouts=[Cutout(0, 0, 10), Cutout(5, 5, 10)], **kw
        )
    with pytest.raises(ValueError, match="supersampling"):
        simulate_image(lens, source, ps, FRAME, PSF_, NOISE, supersampling=0, **kw)
    with pytest.raises(ValueError, match="chunk_rows"):
        simulate_image(lens, source, ps, FRAME, PSF_, NOISE, chunk_rows=0, **kw)
    with pytest.raises(ValueError, match="frame"):
        simulate_image(lens, source, ps, (64, 64), PSF_, NOISE, **kw)
    with pytest.raises(ValueError, match="n must be"):
        simulate_image(lens, source, ps, FRAME, PSF_, NOISE, n_realizations=0, **kw)
    with pytest.raises(ValueError, match="sigma_bkg"):
        simulate_image(lens, source, ps, FRAME, PSF_, NoiseModel(-1.0), **kw)
