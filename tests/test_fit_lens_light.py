"""Fits of a mock with lens light: the deflector's Sérsic modelled (solved linearly) by both
set-ups, found automatically on a mock made with it, passed from a macromodel to CAB."""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.fit.results import cab_init, lens_light_components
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


def test_macro_lens_light_is_passed_to_cab(mock):
    macro = fit_macromodel(mock, init="truth", n_starts=1, max_steps=20, polish=False)
    assert macro.model.n_lens_light == 1
    setup, params = cab_init(mock, macro)
    assert setup.n_lens_light == 1
    np.testing.assert_array_equal(params["lens_light_R_sersic"],
                                  macro.params["lens_light_R_sersic"])
    setup0, params0 = cab_init(mock, macro, lens_light=None)
    assert setup0.n_lens_light == 0 and "lens_light_e" not in params0
