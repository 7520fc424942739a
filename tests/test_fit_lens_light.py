"""Fits of a mock with lens light: the deflector's Sérsic modelled (solved linearly) by both
set-ups, found automatically on a mock made with it, passed from a macromodel to CAB."""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.fit._init import cab_init, lens_light_components
from jaxcab.mocks import make_mock


@pytest.fixture(scope="module")
def mock():
    return make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=1, source="sersic", source_size_scale=0.3,
                     lens_light=True)


def test_lens_light_components(mock):
    comps = lens_light_components(mock)
    assert len(comps) == 1 and comps[0]["R_sersic"] == mock.settings["lens_light"][0]["R_sersic"]
    assert lens_light_components(mock, None) is None
    two = lens_light_components(mock, 2)
    assert len(two) == 2 and two[0]["R_sersic"] > two[1]["R_sersic"] > 0
    with pytest.raises(ValueError, match="lens_light"):
        lens_light_components(mock, "sersic")
    with pytest.raises(ValueError, match="lens_light"):
        lens_light_components(mock, -1)


def test_cab_with_lens_light_recovers_the_flux_ratios(mock):
    """Noiseless data: with the lens light modelled, the CAB fit recovers F_ij within this
    small set-up's CAB systematic (0.05, as without lens light: test_fit; measured: max
    deviation 0.051 with lens light, 0.046 without, in different directions: the free
    lens light absorbs a little of the CAB model's residual, loss 23 -> 1.1). Without
    modelling it the same start fits far worse (the lens light is bright: arc_ratio 1)."""
    r = fit_cab(mock, init="truth", images=mock.model, max_steps=300)
    assert r.model.n_lens_light == 1 and "lens_light_R_sersic" in r.params
    assert r.converged_all
    np.testing.assert_allclose(r.per_realization[0], mock.truth.log_flux_ratios, atol=0.06)
    bare = fit_cab(mock, init="truth", images=mock.model, max_steps=300, lens_light=None)
    assert bare.model.n_lens_light == 0
    assert float(bare.losses[0].min()) > float(r.losses[0].min()) + 100.0


@pytest.mark.slow
def test_macro_lens_light_is_passed_to_cab(mock):
    macro = fit_macromodel(mock, init="truth", n_starts=1, max_steps=20, polish=False)
    assert macro.model.n_lens_light == 1
    setup, params = cab_init(mock, macro)
    assert setup.n_lens_light == 1
    np.testing.assert_array_equal(params["lens_light_R_sersic"],
                                  macro.params["lens_light_R_sersic"])
    setup0, params0 = cab_init(mock, macro, lens_light=None)
    assert setup0.n_lens_light == 0 and "lens_light_e" not in params0


def test_fisher_forecast_models_the_lens_light(mock):
    """The Fisher forecast at the truth of a mock with lens light includes its parameters
    (and their amplitudes): the forecast flux-ratio errors grow, none is NaN."""
    from jaxcab.fit.fisher import fisher_forecast

    fc = fisher_forecast(mock, "truth", "epl_shear")
    assert "lens_light_R_sersic[0]" in fc.parameter_names
    assert np.all(np.isfinite(fc.sigma)) and np.all(fc.sigma > 0)


def test_quasar_images_found_next_to_a_bright_lens_galaxy(mock):
    """The lens light's core is the brightest, sharpest peak of this image; peaks near the
    lens centre are ignored, so the four quasar images are found (and, without that rule,
    the core is taken for one)."""
    from jaxcab.observation import find_quasar_images

    t = mock.truth

    def offsets(**kw):
        x, y = find_quasar_images(mock.data, mock.frame, **kw)
        d = np.hypot(x[:, None] - t.x_images[None], y[:, None] - t.y_images[None])
        return np.min(d, axis=1), np.argmin(d, axis=1)

    d, idx = offsets()
    assert sorted(idx) == [0, 1, 2, 3] and np.max(d) < 2 * mock.frame.pixel_scale
    d0, _ = offsets(exclude_radius=0.0)
    assert np.max(d0) > 1.0  # the galaxy's core, ~theta_E from every image
    with pytest.raises(ValueError, match="exclude_radius"):
        find_quasar_images(mock.data, mock.frame, exclude_radius=-1.0)
