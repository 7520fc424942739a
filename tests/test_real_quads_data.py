"""The reader of the shared real-quad folders on the four lenses (skipped without the folder).

The folder is ``$JAXCAB_REAL_QUADS``, or ``shared/data/real_quads`` beside the clone (CI:
``../shared``) or one level higher (a git worktree under ``wt/``).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.io.real_quads import SHARED_LENSES, find_real_quads, load_real_quad
from jaxcab.lensing import magnification
from jaxcab.light.point_source import PointSources
from jaxcab.likelihood.imaging import psf_variance, psf_variance_amplitudes
from jaxcab.likelihood.problem import make_data, make_problem, problem_for

ROOT = find_real_quads(__file__)
pytestmark = pytest.mark.skipif(ROOT is None, reason="shared real_quads folder not found")


@pytest.mark.parametrize("lens", SHARED_LENSES)
def test_load_real_quad(lens):
    q = load_real_quad(ROOT / lens)
    obs = q.observation
    with np.load(next((ROOT / lens).glob("*_hst.npz"))) as d:
        np.testing.assert_allclose(obs.frame.transform_pix2angle, d["transform_pix2angle"],
                                   rtol=1e-13)
        assert obs.data.shape == d["image_data"].shape and np.array_equal(obs.data,
                                                                          d["image_data"])
        i, j = obs.frame.arcsec_to_pixel(obs.x_images, obs.y_images)
        np.testing.assert_allclose(j, d["x_image_pix"], atol=1e-9)
        np.testing.assert_allclose(i, d["y_image_pix"], atol=1e-9)
        # the samana-masked map, rescaled by the kernel's sum² as lenstronomy does
        vm = d["psf_variance_map_samana_masked"] / d["psf_kernel"].sum() ** 2
        np.testing.assert_allclose(obs.psf.variance_map, vm, rtol=1e-12)
    assert obs.frame.orientation[0][0] < 0  # RA grows to the left
    assert obs.name == lens and 0 < obs.z_lens < obs.z_source
    assert len(obs.cutouts) == 4
    # the published start macromodel reproduces samana's lenstronomy magnifications
    mu = np.asarray(magnification(q.start_lens(), obs.x_images, obs.y_images))
    np.testing.assert_allclose(mu, q.meta["checks"]["macromodel_mu"], atol=6e-4)
    assert q.start_lens_light().n_linear == len(q.meta["lens_light"]["model_list"])


def test_log_flux_ratios_and_variants():
    q = load_real_quad(ROOT / "J1251+2935")
    f, c = q.log_flux_ratios()
    r = q.flux_ratios
    np.testing.assert_allclose(f[:3], -np.log(r), rtol=1e-14)
    np.testing.assert_allclose(f[3], np.log(r[0] / r[1]), rtol=1e-14)
    np.testing.assert_allclose(np.diag(c)[:3], np.diag(q.flux_ratio_cov) / r**2, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(c) > -1e-12) and c.shape == (6, 6)
    # F12 = F02 - F01: its variance follows the pair's covariance
    np.testing.assert_allclose(c[3, 3], c[0, 0] + c[1, 1] - 2 * c[0, 1], rtol=1e-12)
    assert load_real_quad(ROOT / "J1251+2935", variance_map="none").observation.psf \
        .variance_map is None
    full = load_real_quad(ROOT / "J1251+2935", variance_map="full").observation.psf.variance_map
    assert float(np.sum(full)) > float(np.sum(q.observation.psf.variance_map))
    with pytest.raises(ValueError, match="variance_map must be one of"):
        load_real_quad(ROOT / "J1251+2935", variance_map="masked")
    with pytest.raises(ValueError, match="not a folder"):
        load_real_quad(ROOT / "nope")


def test_psf_variance_on_real_data():
    """The variance term on a real lens: amplitudes from the 5x5 box (lenstronomy's rule,
    checked here by hand on the frame), E peaks at the quasars above the background."""
    q = load_real_quad(ROOT / "PSJ1606-2333")
    obs = q.observation
    problem = problem_for(obs)
    data = make_data(problem, obs.data, obs.noise)
    ps = PointSources(obs.x_images, obs.y_images, np.ones(4))
    amp = np.asarray(psf_variance_amplitudes(problem, data.data, ps))
    i, j = (np.asarray(v) for v in obs.frame.arcsec_to_pixel(obs.x_images, obs.y_images))
    k = np.asarray(obs.psf.kernel)
    c = (k.shape[0] - 1) // 2
    for n in range(4):
        r, s = int(round(i[n] - 0.49999)), int(round(j[n] - 0.49999))
        box = obs.data[r - 2:r + 3, s - 2:s + 3].sum()
        np.testing.assert_allclose(amp[n], max(box, 0) / k[c - 2:c + 3, c - 2:c + 3].sum(),
                                   rtol=1e-12)
    e = np.asarray(psf_variance(problem, data.data, ps))
    assert np.all(e.reshape(4, -1).max(axis=1) > float(obs.noise.sigma_bkg) ** 2)
    # the observation's problem fixes the boxes at the observed positions: a model position a
    # pixel away gets the same amplitudes (no step in the likelihood), where lenstronomy's
    # rule (a problem without fixed boxes) moves its box with the model
    moved = PointSources(obs.x_images + 0.05, obs.y_images - 0.05, np.ones(4))  # > 1 pixel
    np.testing.assert_array_equal(psf_variance_amplitudes(problem, data.data, moved), amp)
    free = make_problem(obs.frame, obs.cutouts, obs.psf, obs.supersampling,
                        pad_to=problem.shape[1:])
    assert free.amp_boxes is None
    np.testing.assert_array_equal(psf_variance_amplitudes(free, data.data, ps), amp)
    assert np.all(np.asarray(psf_variance_amplitudes(free, data.data, moved)) != amp)
    with pytest.raises(ValueError, match="amplitude boxes"):
        psf_variance_amplitudes(problem, data.data, PointSources(obs.x_images[:3],
                                                                 obs.y_images[:3], np.ones(3)))


@pytest.mark.parametrize("lens", SHARED_LENSES)
def test_published_model_as_a_fit_set_up(lens):
    """The published start values, lens light, satellite and launch-script priors become a
    valid fit_macromodel set-up (names, shapes, domains), and the start's lens is the
    published one."""
    from jaxcab.fit.priors import GaussianPrior
    from jaxcab.fit.setups import MacroModel, lens_light_params

    q = load_real_quad(ROOT / lens)
    sat = q.satellite()
    assert (sat is not None) == (lens == "PSJ1606-2333")
    priors = q.priors()
    assert GaussianPrior("gamma", 2.1, 0.1) in priors
    qp = next(p for p in priors if p.quantity == "q")
    spec = q.meta["samana_launch_script"]["kwargs_sample_macro_fixed"]["q"]
    assert (qp.mean, qp.sigma, qp.lower, qp.upper) == tuple(spec[1:])
    assert {p.quantity for p in q.priors(multipoles=False)}.isdisjoint({"a1", "a3", "a4"})
    comps = q.lens_light_components()
    assert len(comps) == 1  # the published main-deflector light; the satellite's is apart
    params = {**q.start_params(), **lens_light_params(comps)}
    setup = MacroModel(multipoles=True, n_lens_light=1, priors=priors,
                       satellite=sat is not None, satellite_light=sat is not None)
    if sat is not None:
        from jaxcab.fit.macro import satellite_params

        params.update(satellite_params(sat)[0])
        np.testing.assert_allclose(params["satellite_center"], [-0.2786378, -1.2375726],
                                   atol=1e-6)
    setup.space.validate(params)
    # without the multipoles' small start amplitude the start lens is the published one
    plain = dataclasses.replace(setup, multipoles=False, priors=q.priors(multipoles=False))
    params = {k: v for k, v in params.items() if not k.startswith("multipole_")}
    plain.space.validate(params)
    mu = np.asarray(magnification(plain.lens(params), params["ps_x"], params["ps_y"]))
    np.testing.assert_allclose(mu, q.meta["checks"]["macromodel_mu"], atol=2e-3)
    assert float(params["t"]) + 1.0 == pytest.approx(q.start["gamma"], abs=1e-12)


def test_residual_resampling_keeps_the_likelihood_noise_level():
    """Residual realisations of J1251's committed macromodel fit (PSF variance map on): each
    pixel's draw is normalised by the likelihood's own variance (pixel noise + PSF-model
    variance), so a resampled data set has, at the fit's parameters, the data's chi² (to the
    scatter of a bootstrap); with the pixel noise alone the quasar-core residuals, moved onto
    the arcs, gave 3x the data's chi²."""
    import jax
    import jax.numpy as jnp

    from jaxcab.fit import fit_inputs
    from jaxcab.fit.resample import residual_realizations
    from jaxcab.fit.storage import load_result
    from jaxcab.likelihood import log_likelihood

    saved = (Path(__file__).parents[1] / "examples" / "results" / "real_quads" / "J1251+2935"
             / "macro.npz")
    fit, _, _ = load_result(saved)
    q = load_real_quad(ROOT / "J1251+2935")
    inp = fit_inputs(q.observation)
    p = {k: jnp.asarray(v) for k, v in fit.params.items()}
    built = fit.model.build(p)
    res = log_likelihood(inp.problem, inp.data, *built)
    r = residual_realizations(jax.random.PRNGKey(0), inp.problem, inp.data, fit.model,
                              fit.params, 4)
    mask = np.asarray(inp.problem.mask)
    np.testing.assert_allclose(((np.asarray(inp.data.data) - r.model) / r.sigma)[mask],
                               -np.asarray(res.residuals)[mask], rtol=1e-9, atol=1e-12)
    new = fit_inputs(q.observation, images=r.images).data
    chi2 = np.asarray(log_likelihood(inp.problem, new, *built).chi2)
    assert np.all(np.abs(chi2 / float(res.chi2) - 1.0) < 0.1), (chi2, float(res.chi2))
