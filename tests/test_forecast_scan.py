"""Tests of jaxcab.fit.forecast_scan: the brightness scan reuses one compiled Fisher (retrace
counter), larger cutouts lower the forecast error (the paper's finding), and the CAB Fisher
sigma agrees with the scatter of best fits to noise realisations (a cheap version of the
acceptance run, examples/fisher_vs_nuts.py).

Mock: that of tests/test_fit.py (theta_E = 1.5", 90 x 90 pixels, 16-pixel cutouts, compact
Sérsic host, P_min = 1e4, supersampling 1). Compiles: the CAB Fisher at 16 and 10 pixels,
one vmapped BFGS over the realisations.
"""

import jax
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab
from jaxcab.fit.fisher import TRACE_COUNT, fisher_forecast
from jaxcab.fit.forecast_scan import data_quality, scan_brightness, scan_setting
from jaxcab.mocks import make_mock

MOCK_KW = dict(theta_E=1.5, n_pix=90, supersampling=1, source="sersic", source_size_scale=0.3)
MAKE = dict(case="baseline", configuration="cross", p_min=1e4, seed=3)


@pytest.fixture(scope="module")
def mock():
    return make_mock(MAKE["case"], MAKE["configuration"], MAKE["p_min"], seed=MAKE["seed"],
                     cutout_size=16, **MOCK_KW)


@pytest.fixture(scope="module")
def brightness(mock):
    before = TRACE_COUNT["CABModel"]
    scan = scan_brightness(mock, [0.25, 1.0, 4.0], "cab")
    return scan, TRACE_COUNT["CABModel"] - before


def test_brightness_scan_compiles_once_and_error_falls_with_brightness(mock, brightness):
    scan, traced = brightness
    assert traced <= 1  # 0 if another test compiled these shapes first
    before = TRACE_COUNT["CABModel"]
    again = scan_brightness(mock, p_min=[3e3, 3e4], method="cab")
    assert TRACE_COUNT["CABModel"] == before  # new data values, same shapes: no retrace
    assert scan.complete and scan.sigma.shape == (3, 6) and again.sigma.shape == (2, 6)
    # the targets were hit (amplitude_for_p_min's 5% tolerance)
    np.testing.assert_allclose(again.p_min, [3e3, 3e4], rtol=0.05)
    assert np.all(np.diff(scan.snr_arc) > 0) and np.all(np.diff(scan.p_min) > 0)
    # a brighter host constrains every flux ratio better
    assert np.all(np.diff(scan.sigma, axis=0) < 0)
    # factor 1 is the mock itself: the same forecast as fisher_forecast(mock)
    direct = fisher_forecast(mock, "truth", "cab")
    np.testing.assert_allclose(scan.sigma[1], direct.sigma, rtol=1e-6)
    snr, pm = data_quality(mock)
    np.testing.assert_allclose([snr, pm], [mock.snr_arc, mock.p_min], rtol=1e-6)


def test_larger_cutouts_lower_the_statistical_error():
    # the same lens, source and host brightness (hold="amplitude"), 10 vs 16 pixel cutouts
    scan = scan_setting("cutout_size", [10, 16], "cab", mock_kwargs={**MAKE, **MOCK_KW})
    assert scan.complete and list(scan.values) == [10, 16]
    assert scan.forecasts[1].n_pixels > scan.forecasts[0].n_pixels
    assert np.all(scan.sigma[1] < scan.sigma[0])


@pytest.mark.slow  # compile-bound: one vmapped BFGS over 20 realisations
def test_cab_fisher_sigma_matches_the_scatter_of_realisation_fits(mock, brightness):
    # 20 noise realisations fitted from the truth; the std of 20 fits has a relative
    # sampling error of 1/sqrt(38) = 16%: accept ratios in [0.6, 1.6] (3 sigma), and the
    # mean ratio over the six F_ij within 25% of 1
    n = 20
    images = np.asarray(mock.noise_realizations(n, jax.random.PRNGKey(11)))
    fits = fit_cab(mock, init="truth", images=images)
    ok = fits.converged
    assert ok.sum() >= n - 1
    scatter = np.std(fits.per_realization[ok], axis=0, ddof=1)
    fisher = brightness[0].sigma[1]  # the mock at factor 1
    ratio = fisher / scatter
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    assert abs(np.mean(ratio) - 1.0) < 0.25, ratio


def test_bad_input(mock):
    with pytest.raises(ValueError, match="exactly one"):
        scan_brightness(mock, [1.0], p_min=[1e3])
    with pytest.raises(ValueError, match="scales"):
        scan_brightness(mock, [1.0, -2.0])
    with pytest.raises(ValueError, match="method"):
        scan_brightness(mock, [1.0], "sie")
    with pytest.raises(ValueError, match="name must be one of"):
        scan_setting("colour", [1, 2])
    with pytest.raises(ValueError, match="hold"):
        scan_setting("cutout_size", [10], hold="snr")
    with pytest.raises(ValueError, match="mock_kwargs"):
        scan_setting("cutout_size", [10], mock_kwargs={"cutout_size": 12})
