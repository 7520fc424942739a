"""Noise model, realisations and residual resampling.

Statistical checks use fixed keys and tolerances of ~4-5 standard errors of the estimator.
"""

import jax
import jax.numpy as jnp
import lenstronomy.Util.simulation_util as sim_util
import numpy as np
import pytest
from lenstronomy.Data.imaging_data import ImageData

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.noise import (
    NoiseModel,
    add_noise,
    arc_snr,
    noise_map,
    pixel_snr,
    resample_residuals,
    validate_data,
    variance,
)


def test_defaults_are_the_papers():
    noise = NoiseModel()
    assert float(noise.sigma_bkg) == 0.0058 and float(noise.t_exp) == 1428.0


@pytest.mark.parametrize(
    "kwargs", [dict(sigma_bkg=0.0), dict(sigma_bkg=-1.0), dict(t_exp=0.0), dict(t_exp=np.nan)]
)
def test_bad_noise_model(kwargs):
    with pytest.raises(ValueError):
        NoiseModel(**kwargs)


def test_variance_matches_lenstronomy(rng):
    sigma_bkg, t_exp = rng.uniform(0.003, 0.01), rng.uniform(500, 3000)
    model = rng.normal(0.0, 0.5, (9, 9))  # negative pixels included
    kw = sim_util.data_configure_simple(9, 0.05, exposure_time=t_exp, background_rms=sigma_bkg)
    ref = ImageData(**kw).C_D_model(model)
    noise = NoiseModel(sigma_bkg, t_exp)
    np.testing.assert_allclose(variance(model, noise), ref, rtol=1e-14)
    np.testing.assert_allclose(noise_map(model, noise) ** 2, ref, rtol=1e-14)


MODEL = jnp.array([-0.01, 0.0, 0.004, 0.05, 1.0, 20.0, 200.0])  # 200/s: 2.9e5 counts


def test_noise_mean_and_variance_over_realisations():
    noise = NoiseModel()
    n = 4000
    data = add_noise(jax.random.key(0), MODEL, noise, n=n)
    assert data.shape == (n, MODEL.size)
    var = np.asarray(variance(MODEL, noise))
    mean_err = (np.asarray(data.mean(0)) - np.asarray(MODEL)) / np.sqrt(var / n)
    assert np.all(np.abs(mean_err) < 4.5), mean_err
    rel_var = np.asarray(data.var(0)) / var
    assert np.all(np.abs(rel_var - 1) < 4.5 * np.sqrt(2 / n)), rel_var
    gauss = add_noise(jax.random.key(1), MODEL, noise, n=n, gaussian_shot_noise=True)
    rel_var = np.asarray(gauss.var(0)) / var
    assert np.all(np.abs(rel_var - 1) < 4.5 * np.sqrt(2 / n)), rel_var


def test_shot_noise_is_exact_poisson_below_threshold():
    """With a negligible background, (data - model) t_exp + lam are integers (photon counts)."""
    noise = NoiseModel(sigma_bkg=1e-12, t_exp=1428.0)
    model = jnp.array([0.001, 0.002, 0.01, 0.05, 0.5, 5.0, 30.0])  # lam = 1.4 ... 4.3e4
    n = 4000  # shapes and n as in the test above: no new compilation
    data = add_noise(jax.random.key(3), model, noise, n=n)
    counts = np.asarray((data - model) * noise.t_exp + model * noise.t_exp)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(counts >= -1e-6)
    # low counts: a Poisson law (mean and P(0)), not a clipped Gaussian
    c = np.round(counts[:, 0])
    lam = 1.428
    assert abs(c.mean() - lam) < 4.5 * np.sqrt(lam / n)
    assert abs(np.mean(c == 0) - np.exp(-lam)) < 4.5 * np.sqrt(0.25 / n)
    gauss = add_noise(jax.random.key(3), model, noise, n=n, gaussian_shot_noise=True)
    counts_g = np.asarray((gauss - model) * noise.t_exp + model * noise.t_exp)
    assert np.max(np.abs(counts_g - np.round(counts_g))) > 0.1


def test_realisations_are_independent_and_reproducible():
    noise = NoiseModel()
    model = jnp.full((40, 40), 0.05)
    key = jax.random.key(7)
    data = add_noise(key, model, noise, n=30)
    z = np.asarray((data - model) / noise_map(model, noise)).reshape(30, -1)
    corr = np.corrcoef(z)
    off = corr[~np.eye(30, dtype=bool)]
    assert np.max(np.abs(off)) < 5 / np.sqrt(z.shape[1]), np.max(np.abs(off))
    np.testing.assert_array_equal(add_noise(key, model, noise, n=30), data)
    keys = jax.random.split(key, 30)
    np.testing.assert_array_equal(add_noise(keys[4], model, noise), data[4])
    assert not np.allclose(add_noise(jax.random.key(8), model, noise, n=30), data)
    jitted = jax.jit(add_noise, static_argnums=3)(key, model, noise, 30)
    np.testing.assert_allclose(jitted, data, rtol=0, atol=1e-15)


def test_add_noise_errors():
    noise = NoiseModel()
    with pytest.raises(ValueError, match="NaN"):
        add_noise(jax.random.key(0), jnp.array([1.0, jnp.nan]), noise)
    for bad_n in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="n must"):
            add_noise(jax.random.key(0), jnp.ones(3), noise, n=bad_n)


def test_resample_residuals(rng):
    shape = (4, 10, 10)
    sigma = rng.uniform(0.5, 2.0, shape)
    residuals = sigma * rng.standard_t(5, shape)  # heavy tails, kept by the bootstrap
    mask = np.ones(shape, dtype=bool)
    mask[:, :2] = False
    out = resample_residuals(jax.random.key(0), residuals, sigma, 25, mask=mask)
    assert out.shape == (25, *shape)
    pool = np.sort((residuals / sigma)[mask])
    drawn = np.asarray(out / sigma).ravel()
    dist = np.min(np.abs(drawn[:, None] - pool[None, :]), axis=1)
    assert np.max(dist) < 1e-12 * np.max(np.abs(pool))  # every draw is a pool value
    assert abs(drawn.mean() - pool.mean()) < 5 * pool.std() / np.sqrt(drawn.size)
    assert abs(drawn.std() / pool.std() - 1) < 0.05
    np.testing.assert_array_equal(
        resample_residuals(jax.random.key(0), residuals, sigma, 25, mask=mask), out
    )
    with pytest.raises(ValueError, match="shape"):
        resample_residuals(jax.random.key(0), residuals, sigma[0], 5)
    with pytest.raises(ValueError, match="> 0"):
        resample_residuals(jax.random.key(0), residuals, -sigma, 5)
    with pytest.raises(ValueError, match="NaN"):
        resample_residuals(jax.random.key(0), np.full(shape, np.nan), sigma, 5)
    with pytest.raises(ValueError, match="no pixel"):
        resample_residuals(jax.random.key(0), residuals, sigma, 5, mask=np.zeros(shape, bool))


def test_validate_data():
    validate_data(np.ones((3, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        validate_data(np.array([[1.0, np.nan]]))
    with pytest.raises(ValueError, match="shape"):
        validate_data(np.ones((3, 3)), np.ones((3, 4)))
    with pytest.raises(ValueError, match="> 0"):
        validate_data(np.ones((2, 2)), np.zeros((2, 2)))


def test_snr_formulas_of_appendix_a(rng):
    noise = NoiseModel()
    arc = rng.exponential(0.02, (20, 20))
    quasar = np.zeros((20, 20))
    quasar[8:11, 8:11] = 3.0
    total = arc + quasar
    t, sb = 1428.0, 0.0058
    snr_pix = arc / np.sqrt(total / t + sb**2)
    np.testing.assert_allclose(pixel_snr(arc, total, noise), snr_pix, rtol=1e-14)
    sel = snr_pix > 1
    expected = arc[sel].sum() / np.sqrt(total[sel].sum() / t + sb**2 * sel.sum())
    np.testing.assert_allclose(arc_snr(arc, total, noise), expected, rtol=1e-13)
