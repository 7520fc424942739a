"""The flat sky level: ``Uniform`` against lenstronomy's ``UNIFORM``, the ``sky=True`` column
of both fit set-ups (one linear amplitude, no parameter), its passage from a macromodel to
the CAB, and the macromodel's certificate (``fit_macromodel(certify=True)``) and Sérsic core
(``sersic_core``), both passed on with it."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_macromodel
from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import fit_inputs, truth_source
from jaxcab.fit.setups import MacroModel, macro_params, sample_core
from jaxcab.io.lenstronomy import light_from_lenstronomy, light_to_lenstronomy
from jaxcab.light.uniform import Uniform
from jaxcab.likelihood import log_likelihood
from jaxcab.mocks import make_mock


@pytest.fixture(scope="module")
def mocks():
    """A small mock and the same with a sky level of 20 % of the arcs' peak added."""
    m = make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                  supersampling=1, source="sersic", source_size_scale=0.3)
    c = 0.2 * float(np.max(m.arc_model))
    return m, dataclasses.replace(m, data=m.data + c, model=m.model + c), c


def test_uniform_matches_lenstronomy_and_round_trips():
    from lenstronomy.LightModel.light_model import LightModel

    x, y = np.meshgrid(np.linspace(-2, 2, 7), np.linspace(-1, 3, 5))
    u = Uniform(2.5)
    ref = LightModel(["UNIFORM"]).surface_brightness(x, y, [{"amp": 2.5}])
    np.testing.assert_allclose(np.asarray(u.surface_brightness(x, y)), ref, rtol=1e-15)
    assert u.n_linear == 1 and u.basis(x, y).shape == (1, *x.shape)
    assert float(u.with_amplitudes(jnp.array([-0.5])).amp) == -0.5
    names, kwargs = light_to_lenstronomy(u)
    assert names == ["UNIFORM"] and kwargs == [{"amp": 2.5}]
    back = light_from_lenstronomy(names, kwargs)
    assert isinstance(back, Uniform) and float(back.amp) == 2.5
    with pytest.raises(ValueError, match="UNIFORM"):
        light_from_lenstronomy(["UNIFORM"], [{"amp": 1.0, "center_x": 0.0}])


def test_sky_column_absorbs_a_constant_level(mocks):
    """At the true lens: with ``sky=True`` the solved level is the added constant (per
    arcsec²) and the chi² is that of the data without it; without it the fit is far worse.
    On data without a sky the extra column changes the chi² by noise only."""
    m, ms, c = mocks
    inp, inps = fit_inputs(m), fit_inputs(ms)
    p = macro_params(m.truth.lens_params, truth_source(m), inp.x_images, inp.y_images,
                     multipoles=False)
    p = {k: jnp.asarray(v) for k, v in p.items()}
    plain, sky = MacroModel(), MacroModel(sky=True)

    def fit(setup, i):
        return log_likelihood(i.problem, i.data, *setup.build(p))

    base, with_sky = fit(plain, inp), fit(sky, inps)
    assert sky.build(p)[1].n_linear == plain.build(p)[1].n_linear + 1
    level = float(with_sky.amplitudes[sky.build(p)[1].n_linear - 1]) * m.frame.pixel_scale**2
    assert abs(level - c) < 0.02 * c
    n = float(base.n_pixels)
    # the sky's Poisson variance lowers this chi² a little; missing the sky costs 20x more
    assert float(with_sky.chi2) < float(base.chi2) + 3.0 * np.sqrt(2.0 * n)
    assert float(fit(plain, inps).chi2) > 10.0 * float(base.chi2)
    assert abs(float(fit(sky, inp).chi2) - float(base.chi2)) < 3.0 * np.sqrt(2.0)


def test_fit_flags_are_booleans(mocks):
    _, ms, _ = mocks
    with pytest.raises(TypeError, match="sky"):
        fit_macromodel(ms, init="truth", sky="yes")
    with pytest.raises(TypeError, match="certify"):
        fit_macromodel(ms, init="truth", certify=1)
    for bad in ("big", -0.01):
        with pytest.raises(ValueError, match="core"):
            fit_macromodel(ms, init="truth", sersic_core=bad)


@pytest.mark.slow
def test_macro_fit_with_sky_is_certified_and_passes_it_to_the_cab(mocks):
    _, ms, _ = mocks
    r = fit_macromodel(ms, init="truth", n_starts=1, max_steps=200, polish=False, sky=True,
                       certify=True, sersic_core="auto")
    assert r.model.sky
    assert r.model.sersic_core == sample_core(fit_inputs(ms).problem) > 0
    assert r.hess_min is not None and np.isfinite(r.hess_max) and r.hess_max > 0
    # from the truth on this well-posed small problem the optimum is reached and certified
    assert r.converged and r.certified and r.hess_min > -1e-3
    setup, _ = cab_init(ms, r)
    assert setup.sky and setup.sersic_core == r.model.sersic_core
    assert not cab_init(ms, r, lens_light=None)[0].sky
