"""Observations (jaxcab.observation): validation, automatic image finding and labelling, fits
of an Observation equal to fits of the Mock it came from, residual resampling (fit_cab on data
without a known noise model)."""

import dataclasses

import jax
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.fit._inputs import _problem_and_data
from jaxcab.fit.resample import residual_realizations
from jaxcab.imaging.cutouts import Cutout
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.observation import Observation, find_quasar_images, make_observation

STEPS = 40


@pytest.fixture(scope="module")
def macro(mock):
    """A macro fit of the mock's observation without truth (generic guess)."""
    obs = Observation.from_mock(mock, keep_truth=False)
    return obs, fit_macromodel(obs, n_starts=1, max_steps=150, n_candidates=8, polish=False)


def _match(x, y, xt, yt):
    """Index of the nearest true image of each found one."""
    d = np.hypot(x[:, None] - xt[None], y[:, None] - yt[None])
    return np.argmin(d, axis=1), np.min(d, axis=1)


def test_from_mock_carries_everything(mock):
    obs = Observation.from_mock(mock)
    np.testing.assert_array_equal(obs.data, mock.data)
    assert obs.cutouts == mock.cutouts and obs.frame == mock.frame
    np.testing.assert_array_equal(obs.x_images, mock.truth.x_images)
    assert obs.z_lens == mock.settings["z_lens"] and obs.has_truth
    assert not Observation.from_mock(mock, keep_truth=False).has_truth
    with pytest.raises(ValueError, match="no truth"):
        _ = Observation.from_mock(mock, keep_truth=False).truth


def test_find_quasar_images(mock):
    # on the quasars alone the parabola refinement is exact (Gaussian PSF); on the data the
    # bright arcs (P_min = 1e4) pull the peaks by up to ~half a pixel
    x, y = find_quasar_images(mock.point_source_model, mock.frame)
    idx, dist = _match(x, y, mock.truth.x_images, mock.truth.y_images)
    assert sorted(idx) == [0, 1, 2, 3] and np.max(dist) < 1e-5
    x, y = find_quasar_images(mock.data, mock.frame)
    idx, dist = _match(x, y, mock.truth.x_images, mock.truth.y_images)
    assert sorted(idx) == [0, 1, 2, 3]
    assert np.max(dist) < 0.6 * mock.frame.pixel_scale
    # the rule: image 0 the brightest peak, then counter-clockwise about the centroid
    i, j = mock.frame.arcsec_to_pixel(x, y)
    peak = mock.data[np.round(i).astype(int), np.round(j).astype(int)]
    assert np.argmax(peak) == 0
    rel = np.arctan2(y - y.mean(), x - x.mean()) - np.arctan2(y[0] - y.mean(), x[0] - x.mean())
    assert np.all(np.diff(np.mod(rel, 2 * np.pi)) > 0)
    # reproducible under a rotation of the image: the same images with the same labels.
    # np.rot90 of image[row=y, col=x] (square frame, origin 0) maps (x, y) -> (y, -x)
    xr, yr = find_quasar_images(np.rot90(mock.data), mock.frame)
    np.testing.assert_allclose(xr, y, atol=1e-9)
    np.testing.assert_allclose(yr, -x, atol=1e-9)


def test_find_quasar_images_errors(mock):
    with pytest.raises(ValueError, match="found 1 peaks"):
        find_quasar_images(np.pad([[1.0]], ((10, 79), (10, 79))), mock.frame)
    with pytest.raises(ValueError, match="shape"):
        find_quasar_images(np.zeros((3, 3)), mock.frame)
    with pytest.raises(ValueError, match="min_separation"):
        find_quasar_images(mock.data, mock.frame, min_separation=0.0)


def test_make_observation_finds_images_and_cutouts(mock):
    obs = make_observation(mock.data, mock.frame, mock.psf, mock.noise, cutout_size=16)
    idx, _ = _match(obs.x_images, obs.y_images, mock.truth.x_images, mock.truth.y_images)
    assert sorted(idx) == [0, 1, 2, 3]
    # cutouts by the paper's rule around the found images: each holds its true image
    from jaxcab.imaging.cutouts import validate_cutouts

    validate_cutouts(mock.frame, obs.cutouts, mock.truth.x_images[idx], mock.truth.y_images[idx])
    assert all(c.shape == (16, 16) for c in obs.cutouts)


@pytest.mark.parametrize("change, match", [
    (dict(data=np.zeros((5, 5))), "data shape"),
    (dict(data=np.full((90, 90), np.nan)), "NaN"),
    (dict(psf="gauss"), "psf must be"),
    (dict(noise=0.1), "noise must be"),
    (dict(supersampling=0), "supersampling"),
    (dict(x_images=np.zeros(3), y_images=np.zeros(3)), "4 images"),
    (dict(cutouts=(Cutout(0, 0, 10),) * 4), "overlap"),
    (dict(noise_map=np.zeros((90, 90))), "noise_map"),
    (dict(noise_map=np.full((90, 90), np.inf)), "inside cutout 0"),
    (dict(z_lens=2.0, z_source=1.0), "below z_source"),
    (dict(frame=(90, 90)), "PixelGrid"),
])
def test_validation(mock, change, match):
    obs = Observation.from_mock(mock)
    kw = {f.name: getattr(obs, f.name) for f in dataclasses.fields(obs)}
    kw.update(change)
    with pytest.raises(ValueError, match=match):
        Observation(**kw)


def test_noise_map_outside_cutouts_may_be_masked(mock):
    rms = np.full(mock.frame.shape, np.inf)
    for c in mock.cutouts:
        rms[c.rows, c.cols] = np.asarray(c.extract(mock.noise_map))
    obs = Observation.from_mock(mock)
    obs = dataclasses.replace(obs, noise_map=rms)
    _, problem, data = _problem_and_data(obs)
    mask = np.asarray(problem.mask)
    from jaxcab.imaging.cutouts import stack_cutouts

    expect = np.asarray(stack_cutouts(mock.noise_map, mock.cutouts)[0]) ** 2
    np.testing.assert_allclose(np.asarray(data.fixed_variance)[mask], expect[mask], rtol=1e-15)
    # a batch of frames gets the same map
    _, _, batch = _problem_and_data(obs, np.stack([mock.data, mock.model]))
    np.testing.assert_array_equal(np.asarray(batch.fixed_variance)[1], data.fixed_variance)


@pytest.mark.slow
def test_fits_equal_mock_fits(mock):
    obs = Observation.from_mock(mock)
    a = fit_macromodel(mock, init="truth", n_starts=1, max_steps=STEPS)
    b = fit_macromodel(obs, init="truth", n_starts=1, max_steps=STEPS)
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])
    ca = fit_cab(mock, init="truth", images=mock.model, max_steps=STEPS)
    cb = fit_cab(obs, init="truth", images=mock.model, max_steps=STEPS)
    np.testing.assert_array_equal(ca.per_realization, cb.per_realization)
    with pytest.raises(ValueError, match="residuals of an acceptable fit"):
        fit_cab(obs, init="truth", n_realizations=2)


@pytest.mark.slow
def test_macro_fit_without_truth(mock, macro):
    obs, fit = macro
    with pytest.raises(ValueError, match="no truth"):
        fit_macromodel(obs, init="truth", max_steps=1)
    assert fit.converged
    np.testing.assert_allclose(fit.log_flux_ratios, mock.truth.log_flux_ratios, atol=0.1)


@pytest.mark.slow
def test_residual_realizations(macro):
    obs, fit = macro
    _, problem, data = _problem_and_data(obs)
    r = residual_realizations(jax.random.PRNGKey(0), problem, data, fit.model, fit.params, 5)
    mask = np.asarray(problem.mask)
    assert r.images.shape == (5, *problem.shape)
    assert 0.5 < r.chi2_reduced < 1.5  # an acceptable fit of Gaussian-like noise
    # every pixel of every realisation is model + sigma * (a normalised residual of the fit)
    pool = ((np.asarray(data.data) - r.model) / r.sigma)[mask]
    draws = ((r.images - r.model) / r.sigma)[:, mask]
    dist = np.min(np.abs(draws.ravel()[:, None] - pool[None, :]), axis=1)
    assert np.max(dist) < 1e-10
    assert np.all(r.images[:, ~mask] == 0)
    # reproducible from the key, and new draws from a new key
    again = residual_realizations(jax.random.PRNGKey(0), problem, data, fit.model, fit.params, 5)
    np.testing.assert_array_equal(again.images, r.images)
    with pytest.raises(ValueError, match="reduced chi"):
        residual_realizations(jax.random.PRNGKey(0), problem, data, fit.model, fit.params, 5,
                              max_chi2_reduced=0.1)
    with pytest.raises(ValueError, match="n must be"):
        residual_realizations(jax.random.PRNGKey(0), problem, data, fit.model, fit.params, 0)


@pytest.mark.slow
def test_fit_cab_resamples_residuals(mock, macro):
    obs, fit = macro
    _, problem, data = _problem_and_data(obs)
    # resample="macro": the macromodel's model plus its resampled residuals
    res = fit_cab(obs, n_realizations=3, init=fit, seed=1, max_steps=STEPS, resample="macro")
    assert res.per_realization.shape == (3, 6)
    imgs = residual_realizations(jax.random.PRNGKey(1), problem, data, fit.model, fit.params, 3)
    direct = fit_cab(obs, init=fit, images=imgs.images, seed=1, max_steps=STEPS)
    np.testing.assert_array_equal(direct.per_realization, res.per_realization)
    # resample="cab" (default): the CAB's own fit of the image, its model plus its residuals,
    # every realisation started from that fit
    steps = 300  # the fit of the image must converge: its residuals stand for the noise
    own = fit_cab(obs, n_realizations=3, init=fit, seed=1, max_steps=steps)
    first = fit_cab(obs, init=fit, images=np.asarray(obs.data), seed=1, max_steps=steps)
    assert first.converged[0]
    p0 = {k: v[0] for k, v in first.params.items()}
    imgs = residual_realizations(jax.random.PRNGKey(1), problem, data, first.model, p0, 3)
    direct = fit_cab(obs, init=(first.model, p0), images=imgs.images, seed=1, max_steps=steps)
    np.testing.assert_array_equal(direct.per_realization, own.per_realization)
    assert not np.array_equal(own.per_realization, res.per_realization)
    with pytest.raises(ValueError, match="resample must be one of"):
        fit_cab(obs, init=fit, resample="data")


def test_hand_built_gaussian_psf_and_grid_checks():
    frame = PixelGrid(40, 40, 0.05)
    yy, xx = np.asarray(frame.coordinates()[1]), np.asarray(frame.coordinates()[0])
    xs, ys = np.array([0.6, -0.4, -0.5, 0.3]), np.array([0.2, 0.55, -0.35, -0.6])
    amps = np.array([4.0, 3.0, 2.0, 1.0])
    img = sum(a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 0.06**2))
              for a, x, y in zip(amps, xs, ys, strict=True))
    obs = make_observation(img, frame, GaussianPSF(0.06), NoiseModel(0.01, 1000.0),
                           cutout_size=10)
    # brightest first, then counter-clockwise: 0 (angle ~20 deg), 1 (~130), 2 (~215), 3 (~295)
    np.testing.assert_allclose(obs.x_images, xs, atol=1e-9)
    np.testing.assert_allclose(obs.y_images, ys, atol=1e-9)
    with pytest.raises(ValueError, match="both x_images and y_images"):
        make_observation(img, frame, GaussianPSF(0.06), NoiseModel(), x_images=xs)


@pytest.mark.slow
def test_fits_round_trip_recovers_the_mock_fit(mock, macro, tmp_path):
    """Acceptance (issue 8): the mock written to FITS and read back as a user would (no truth,
    positions from the IMAGES table) fits to the same flux ratios as the mock itself."""
    from jaxcab.io.fits import read_observation, write_observation

    write_observation(tmp_path / "mock.fits", mock)
    obs = read_observation(tmp_path / "mock.fits")
    assert obs.frame == mock.frame and obs.cutouts == mock.cutouts and not obs.has_truth
    np.testing.assert_array_equal(obs.data, mock.data)
    fit = fit_macromodel(obs, n_starts=1, max_steps=150, n_candidates=8, polish=False)
    # the positions pass through the table's pixel coordinates (rounding ~1e-16"), which the
    # optimiser's stopping tolerance turns into ~1e-9 differences (measured 1.7e-9)
    np.testing.assert_allclose(fit.log_flux_ratios, macro[1].log_flux_ratios, rtol=0,
                               atol=1e-6)


def test_fisher_takes_an_observation(mock):
    """fisher_forecast's input: the observed data (no noiseless model), its rms map if any."""
    from jaxcab.fit.fisher import _problem_and_data as fisher_inputs
    from jaxcab.imaging.cutouts import stack_cutouts

    obs = Observation.from_mock(mock, noise_map=True)
    got, problem, data = fisher_inputs(obs)
    assert got is obs and problem.cutouts == mock.cutouts
    np.testing.assert_array_equal(np.asarray(data.data),
                                  np.asarray(stack_cutouts(mock.data, mock.cutouts)[0]))
    mask = np.asarray(problem.mask)
    rms = np.asarray(stack_cutouts(mock.noise_map, mock.cutouts)[0])
    np.testing.assert_allclose(np.asarray(data.fixed_variance)[mask], rms[mask] ** 2, rtol=1e-15)
