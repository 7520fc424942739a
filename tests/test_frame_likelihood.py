"""Full-frame likelihood with given amplitudes: model image vs lenstronomy's ImageModel, the
chi² vs lenstronomy's ImageData.log_likelihood, jit / grad, bad input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import lenstronomy.Util.param_util as param_util
import lenstronomy.Util.simulation_util as sim_util
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, add_noise
from jaxcab.imaging.psf import GaussianPSF, required_margin
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood import frame_log_likelihood, frame_model
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear

FRAME = PixelGrid(40, 40, 0.05)
PSF_ = GaussianPSF(0.08)
NOISE = NoiseModel()
S = 2
FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))


def models():
    lens = EPL.from_ellipticity(0.6, 1.1, 0.1, -0.05) + Shear.from_components(0.03, 0.02)
    source = Sersic(20.0, 0.12, 1.5, 0.8, 0.3, 0.03, -0.02, b_n="approx")
    return lens, source


@eqx.filter_jit
def _model(lens, source, ps):
    return frame_model(lens, source, ps, FRAME, PSF_, supersampling=S)


def test_model_image_matches_lenstronomy():
    lens, source = models()
    got = np.asarray(_model(lens, source, None))
    epl, shear = lens[0], lens[1]
    e1, e2 = (float(v) for v in epl.ellipticity)
    se1, se2 = param_util.phi_q2_ellipticity(float(source.phi), float(source.q))
    kw_lens = [
        dict(theta_E=0.6, gamma=2.1, e1=e1, e2=e2, center_x=0.0, center_y=0.0),
        dict(gamma1=float(shear.gamma1), gamma2=float(shear.gamma2)),
    ]
    kw_src = [
        dict(amp=20.0, R_sersic=0.12, n_sersic=1.5, e1=se1, e2=se2, center_x=0.03, center_y=-0.02)
    ]
    kw_data = sim_util.data_configure_simple(FRAME.nx, FRAME.pixel_scale, 1428.0, 0.0058)
    im = ImageModel(
        ImageData(**kw_data),
        PSF(psf_type="GAUSSIAN", fwhm=0.08 * FWHM),
        lens_model_class=LensModel(["EPL", "SHEAR"]),
        source_model_class=LightModel(["SERSIC_ELLIPSE"]),
        kwargs_numerics=dict(supersampling_factor=S),
    )
    ref = im.image(kw_lens, kw_src)
    # lenstronomy pads the frame with its edge pixels; compare away from the edge
    m = required_margin(PSF_, FRAME.pixel_scale, S)
    inner = (slice(m, -m), slice(m, -m))
    err = np.max(np.abs(got[inner] - ref[inner])) / ref.max()
    assert err < 1e-8, err
    assert ref[inner].max() == ref.max()  # the arc lies inside the compared region


def test_log_likelihood_matches_lenstronomy():
    lens, source = models()
    ps = PointSources(jnp.array([0.3, -0.4]), jnp.array([0.2, 0.1]), jnp.array([40.0, 25.0]))
    model = _model(lens, source, ps)
    data = add_noise(jax.random.key(3), model, NOISE, 2)
    mask = np.ones(FRAME.shape)
    mask[:5] = 0.0
    got = np.asarray(frame_log_likelihood(data, model, NOISE, mask))
    kw_data = sim_util.data_configure_simple(FRAME.nx, FRAME.pixel_scale, 1428.0, 0.0058)
    for k in range(2):
        kw_data["image_data"] = np.asarray(data[k])
        want = ImageData(**kw_data).log_likelihood(np.asarray(model), mask)
        np.testing.assert_allclose(got[k], want, rtol=1e-12)
    rms = jnp.full(FRAME.shape, 0.1)
    np.testing.assert_allclose(
        frame_log_likelihood(data[0], model, rms), -0.5 * jnp.sum((data[0] - model) ** 2) / 0.01
    )


@pytest.mark.slow
def test_log_likelihood_gradient_vs_finite_differences():
    lens, source = models()
    ps = PointSources(jnp.array([0.3, -0.4]), jnp.array([0.2, 0.1]), jnp.array([40.0, 25.0]))
    data = add_noise(jax.random.key(3), _model(lens, source, ps), NOISE)

    @eqx.filter_jit
    def loss(lens, source):
        m = frame_model(lens, source, ps, FRAME, PSF_, supersampling=S)
        return frame_log_likelihood(data, m, NOISE)

    grads = eqx.filter_grad(loss)(lens, source)
    leaves = jax.tree.leaves(eqx.filter(grads, eqx.is_array))
    assert all(np.all(np.isfinite(np.asarray(g))) for g in leaves)
    assert float(jnp.abs(grads[0].theta_E)) > 0.0
    # a finite difference in theta_E
    h = 1e-5
    up = loss(eqx.tree_at(lambda l: l[0].theta_E, lens, lens[0].theta_E + h), source)
    down = loss(eqx.tree_at(lambda l: l[0].theta_E, lens, lens[0].theta_E - h), source)
    np.testing.assert_allclose(grads[0].theta_E, (up - down) / (2 * h), rtol=1e-5)


def test_bad_input_raises():
    lens, source = models()
    m = required_margin(PSF_, FRAME.pixel_scale, S)
    with pytest.raises(ValueError, match="margin"):
        frame_model(lens, source, None, FRAME, PSF_, supersampling=S, margin=m - 1)
    with pytest.raises(TypeError, match="psf"):
        frame_model(lens, source, None, FRAME, "gaussian")
    with pytest.raises(ValueError, match="supersampling"):
        frame_model(lens, source, None, FRAME, PSF_, supersampling=0)
    with pytest.raises(ValueError, match="shape"):
        frame_log_likelihood(jnp.zeros((3, 3)), jnp.zeros(FRAME.shape), NOISE)
