"""The fits give the numbers recorded before the fit layer was restructured
(``tests/data/same_numbers.json``, made by ``tests/data/make_same_numbers.py`` on the code of
that time): log flux ratios of ``fit_macromodel``, ``fit_cab`` (3 realisations),
``fisher_forecast`` and one campaign task, to 1e-10; the macromodel fit's ratios to 1e-8. XLA's
CPU code is compiled for the host's instruction set, so the same pinned packages give other
roundoff on another CPU model: the macromodel fit's ratios moved by 1.5e-9 on an "AMD EPYC"
host (2026-12-25, the code of e169ee9, on which they had matched to 1e-10 elsewhere). The CAB
fits are compared to 1e-5 in log flux ratio (their σ is ~1e-2): they stop after 40 BFGS
steps, where the host moves the numbers by ~4e-7."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_same_numbers",
                                               DATA / "make_same_numbers.py")
make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make)
EXPECTED = json.loads((DATA / "same_numbers.json").read_text())


@pytest.fixture(scope="module")
def mock():
    return make.mock()


CAB_TOL = 1e-5
MACRO_TOL = 1e-8


def _same(got, want, path="", tol=1e-10):
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for k in want:
            _same(got[k], want[k], f"{path}.{k}", tol)
    elif want is None:
        assert got is None, path
    else:
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float),
                                   rtol=tol, atol=tol, err_msg=path)


@pytest.fixture(scope="module")
def cab_result(mock):
    return make.cab_fit(mock)


def test_same_numbers_cab(mock, cab_result):
    _same(make.cab(mock, cab_result), EXPECTED["cab"], "cab", CAB_TOL)


def test_cab_fits_record_their_gradient_and_converged_means_small(cab_result):
    from jaxcab.fit.optimise import DEFAULT_GTOL

    g = cab_result.grad_norm
    assert g.shape == (3,) and np.all(np.isfinite(g)) and np.all(g > 0)
    assert np.all(g[cab_result.converged] <= DEFAULT_GTOL)


@pytest.mark.parametrize("name", [
    "macro",
    pytest.param("fisher", marks=pytest.mark.slow),
    pytest.param("campaign", marks=pytest.mark.slow),
])
def test_same_numbers(mock, name):
    _same(make.compute(name, mock), EXPECTED[name], name, MACRO_TOL if name == "macro" else 1e-10)


@pytest.mark.slow
def test_fisher_forecast_takes_a_cab_result(mock, cab_result):
    from jaxcab.fit import fisher_forecast

    k = int(np.flatnonzero(cab_result.converged)[0]) if cab_result.converged.any() else 0
    params = {name: v[k] for name, v in cab_result.params.items()}
    by_hand = fisher_forecast(mock, (cab_result.model, params), "cab")
    direct = fisher_forecast(mock, cab_result, "cab")
    np.testing.assert_array_equal(direct.log_flux_ratio_covariance,
                                  by_hand.log_flux_ratio_covariance)


@pytest.mark.slow
def test_macro_laplace_is_the_fisher_covariance_at_the_best_fit(mock):
    from jaxcab.fit import fisher_forecast, fit_macromodel
    from jaxcab.fit.uncertainty import HALF_WIDTH_50

    r = fit_macromodel(mock, init="truth", n_starts=1, max_steps=40, polish=False,
                       sample="laplace")
    np.testing.assert_allclose(r.log_flux_ratios, EXPECTED["macro"]["log_flux_ratios"],
                               rtol=1e-10, atol=1e-10)
    cov = fisher_forecast(mock, r, "macro").log_flux_ratio_covariance
    np.testing.assert_array_equal(r.covariance, cov)
    np.testing.assert_allclose(r.sigma, HALF_WIDTH_50 * np.sqrt(np.diag(cov)), rtol=1e-15)
    np.testing.assert_allclose(r.sigma_std, np.sqrt(np.diag(cov)), rtol=1e-15)
