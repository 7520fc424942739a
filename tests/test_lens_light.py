"""Lens light: in the simulator, the mocks (``make_mock(lens_light=..., psf=...)``), the fit
set-ups (``n_lens_light``), and a CAB fit of a tiny lens-light mock.

The mock is the tiny high-SNR quad of tests/test_fit.py (theta_E = 1.5", 90 x 90 pixels,
16 x 16 cutouts, Sérsic host, P_min = 1e4) plus one Sérsic of lens light whose mean flux
over the cutouts equals the arc's (``lens_light=True``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import MacroModel, cab_init, fit_cab, macro_params, source_params
from jaxcab.fit.setups import lens_light_params, with_lens_light
from jaxcab.imaging.cutouts import Cutout, stack_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.imaging.psf_kernels import hst_like_kernel
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood import (
    SourceAndLensLight,
    log_likelihood,
    make_data,
    make_problem,
    render_cutouts,
)
from jaxcab.likelihood.simulate import simulate_image
from jaxcab.mass.sie import SIE
from jaxcab.mocks import make_mock
from jaxcab.stats import geometric_median

SMALL = dict(theta_E=1.5, n_pix=90, cutout_size=16, supersampling=1, source="sersic",
             source_size_scale=0.3)
SIGMA_S = 0.03  # the paper's baseline CAB systematic (sigma_s, fit.sample.DEFAULT_SIGMA_S)


@pytest.fixture(scope="module")
def mock():
    return make_mock("baseline", "cross", 1e4, seed=3, lens_light=True, **SMALL)


def test_mock_with_lens_light(mock):
    ll = mock.settings["lens_light"]
    assert len(ll) == 1 and ll[0]["amp"] > 0
    # at the lens centre by default
    c = mock.truth.lens_params.macro
    assert (ll[0]["center_x"], ll[0]["center_y"]) == (c.center_x, c.center_y)
    assert 0.4 * 1.5 <= ll[0]["R_sersic"] <= 0.7 * 1.5
    # the data hold the lens light: model = arc + point sources + lens light; the light is
    # as bright as the arc of the mock without lens light (arc_ratio = 1), the host then
    # re-tuned brighter to reach P_min with the extra noise: between 0.2 and 1 of the arc
    light = np.asarray(mock.model - mock.arc_model - mock.point_source_model)
    on = np.concatenate([np.ravel(cu.extract(light)) for cu in mock.cutouts])
    arc = np.concatenate([np.ravel(cu.extract(mock.arc_model)) for cu in mock.cutouts])
    assert 0.2 < on.mean() / arc.mean() < 1.0
    # P_min is tuned with the lens light counted as noise
    assert abs(mock.p_min / 1e4 - 1) < 0.05


def test_simulator_equals_likelihood_model_hst_like():
    """The simulator's full-frame image and the likelihood's cutout model are the same
    pixels, for a pixel (HST-like, 3x supersampled) PSF with lens light and point sources."""
    frame = PixelGrid(40, 40, 0.05)
    k = hst_like_kernel(0.19, 0.05, 3, 6)
    psf = PixelPSF(k, 3)
    lens = SIE(0.8, 0.8, 0.3)
    src = Sersic(30.0, 0.1, 1.5, 0.8, 0.2, 0.02, 0.01)
    ll = Sersic(8.0, 0.5, 4.0, 0.85, 0.4) + Sersic(3.0, 0.2, 1.0, 0.7, 0.1)
    cutouts = (Cutout(4, 5, 12), Cutout(22, 22, 10, 13))
    ps = PointSources(jnp.array([-0.45, 0.4]), jnp.array([-0.5, 0.35]), jnp.array([5., 9.]))
    sim = simulate_image(lens, src, ps, frame, psf, NoiseModel(), key=jax.random.PRNGKey(0),
                         supersampling=3, cutouts=cutouts, lens_light=ll)
    assert float(jnp.abs(sim.lens_light_model).max()) > 0.1 * float(sim.arc_model.max())
    problem = make_problem(frame, cutouts, psf, 3)
    ours = render_cutouts(problem, lens, SourceAndLensLight(src, ll), ps)
    ref, _ = stack_cutouts(sim.model, cutouts)
    assert float(jnp.abs(ours - ref).max()) / float(ref.max()) < 1e-10
    np.testing.assert_allclose(sim.cutouts.lens_light_model,
                               stack_cutouts(sim.lens_light_model, cutouts)[0])


def test_hst_like_mock_has_a_pixel_psf():
    k = hst_like_kernel(0.188, 0.05)
    assert k.shape == (63, 63) and abs(k.sum() - 1) < 1e-12
    # not a Gaussian: the spikes along the diagonal make it non-circular, the Moffat wings
    # hold far more flux beyond 2 FWHM than a Gaussian of that FWHM (1.5e-5)
    u = (np.arange(63) - 31) * 0.05 / 3
    x, y = np.meshgrid(u, u)
    r = np.hypot(x, y)
    assert k[r > 2 * 0.188].sum() > 0.02
    assert k[31 + 20, 31 + 20] > 2 * k[31, 31 + 28]  # diagonal spike vs axis at equal radius
    with pytest.raises(ValueError, match="odd"):
        hst_like_kernel(0.188, 0.05, 2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(psf="airy"), "psf must be"),
        (dict(psf=np.ones(5)), "2-D"),
        (dict(lens_light=[dict(R_sersic=0.5, n_sersic=4, q=0.9)]), "missing"),
        (dict(lens_light=[dict(R_sersic=0.5, n_sersic=4, q=0.9, phi=0, amp=1, arc_ratio=1)]),
         "not both"),
        (dict(lens_light={"R_sersic": 1.0}), "list of dicts"),
    ],
)
def test_bad_mock_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_mock("baseline", "cross", 1e4, seed=3, **SMALL, **kwargs)


def test_fit_models_with_lens_light(mock):
    """The set-ups' lens light: its parameter entries, build, and the likelihood at the
    truth of the noiseless lens-light mock (chi² ~ 0, amplitude = the true one)."""
    t = mock.truth
    s = t.source
    src = source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                        0.5 * s.R_sersic)
    p = macro_params(t.lens_params, src, t.x_images, t.y_images, multipoles=False)
    setup, p = with_lens_light(MacroModel(), p, mock.settings["lens_light"])
    assert setup.n_lens_light == 1 and "lens_light_e" in setup.space.names
    u = setup.space.to_unconstrained(p)
    back = setup.space.to_constrained(u)
    for k in ("lens_light_R_sersic", "lens_light_n_sersic", "lens_light_e"):
        np.testing.assert_allclose(back[k], p[k], rtol=1e-10)
    problem = make_problem(mock.frame, mock.cutouts, mock.psf, mock.supersampling)
    data = make_data(problem, mock.model, mock.noise)
    res = log_likelihood(problem, data, *setup.build(p))
    without = log_likelihood(problem, data, *MacroModel().build(
        {k: v for k, v in p.items() if not k.startswith("lens_light")}))
    assert float(res.chi2) < 1e-3 * problem.n_pixels < float(without.chi2)
    n_src = 1 + 21  # Sérsic + shapelets n_max = 5, then the lens light
    np.testing.assert_allclose(res.amplitudes[n_src], mock.settings["lens_light"][0]["amp"],
                               rtol=1e-3)
    with pytest.raises(ValueError, match="share one centre"):
        lens_light_params([dict(R_sersic=1, n_sersic=4, q=0.9, phi=0, center_x=0, center_y=0),
                           dict(R_sersic=1, n_sersic=4, q=0.9, phi=0, center_x=0.1,
                                center_y=0)])
    with pytest.raises(ValueError, match="n_lens_light"):
        MacroModel(n_lens_light=-1)


@pytest.mark.slow
def test_cab_fit_of_lens_light_mock_is_unbiased(mock):
    """CAB fit (init at the truth, lens light modelled) of the noiseless model and 4 noise
    realisations, in one compiled call. The noiseless optimum is within 2 x 0.05 (the
    upper CAB systematic sigma_s of the paper's Table tab:sys_uncert) of the truth
    (measured 0.051; 0.05 without lens light, tests/test_fit.py); the noisy estimator
    (geometric median) within 3 sigma, sigma² = (pi/2) sd² / N + sigma_s² (sd: the scatter
    of single realisations, pi/2: the median's efficiency, sigma_s = 0.03)."""
    model, params = with_lens_light(*cab_init(mock, "truth"), mock.settings["lens_light"])
    noisy = np.asarray(mock.noise_realizations(4))
    images = np.concatenate([mock.model[None], noisy])
    r = fit_cab(mock, init=(model, params), images=images, max_steps=150)
    truth = mock.truth.log_flux_ratios
    assert r.converged[0]
    assert np.abs(r.per_realization[0] - truth).max() < 0.1
    ok = r.converged[1:]
    assert ok.sum() >= 3
    per = r.per_realization[1:][ok]
    est = np.asarray(geometric_median(per))
    sd = per.std(axis=0, ddof=1)
    sigma = np.sqrt(np.pi / 2 * sd**2 / len(per) + SIGMA_S**2)
    assert np.all(np.abs(est - truth) < 3 * sigma), (est - truth, sigma)
    # the lens light was fitted, not dropped: its size stays near the truth (only four
    # patches of it are in the cutouts; measured 0.738" vs 0.680" for the noiseless fit)
    np.testing.assert_allclose(r.params["lens_light_R_sersic"][0, 0],
                               mock.settings["lens_light"][0]["R_sersic"], rtol=0.15)

