"""Flux-ratio statistics: log flux ratios, geometric median, Sigma_sys estimators, delta F."""

import numpy as np
import pytest
from scipy.optimize import minimize

from jaxcab import stats


def test_log_flux_ratios_order_and_sign():
    mu = np.array([4.0, -2.0, 1.5, -8.0])
    f = np.asarray(stats.log_flux_ratios(mu))
    m = np.log(np.abs(mu))
    expect = [m[0] - m[1], m[0] - m[2], m[0] - m[3], m[1] - m[2], m[1] - m[3], m[2] - m[3]]
    np.testing.assert_allclose(f, expect, rtol=1e-14)
    assert stats.PAIR_LABELS == ("F01", "F02", "F03", "F12", "F13", "F23")
    with pytest.raises(ValueError):
        stats.log_flux_ratios(np.ones(3))


def test_geometric_median_minimises_sum_of_distances(rng):
    x = rng.standard_normal((31, 6)) + rng.standard_normal(6)
    x[:3] += 20.0  # outliers barely move the median
    med = stats.geometric_median(x)
    cost = lambda y: np.sum(np.linalg.norm(x - y, axis=1))
    ref = minimize(cost, np.median(x, axis=0), method="Nelder-Mead",
                   options=dict(xatol=1e-10, fatol=1e-12, maxiter=40000, maxfev=40000)).x
    assert cost(med) <= cost(ref) + 1e-8
    assert np.linalg.norm(med - np.mean(x[3:], axis=0)) < 1.0


def test_geometric_median_special_cases():
    # 1-D: the ordinary median of an odd sample
    x = np.array([[0.0], [1.0], [10.0], [2.0], [-5.0]])
    np.testing.assert_allclose(stats.geometric_median(x), [1.0], atol=1e-8)
    # median at a repeated data point (Vardi-Zhang step)
    pts = np.array([[0.0, 0.0]] * 5 + [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(stats.geometric_median(pts), [0.0, 0.0], atol=1e-9)
    # collinear even sample: any point between the middle two is a median; cost is minimal
    with pytest.raises(ValueError):
        stats.geometric_median(np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError):
        stats.geometric_median(np.zeros((0, 6)))


def test_eta_matches_the_paper_matrix():
    c = np.array([
        [0, 1, 1, -1, -1, 0], [1, 0, 1, 1, 0, -1], [1, 1, 0, 0, 1, 1],
        [-1, 1, 0, 0, 1, -1], [-1, 0, 1, 1, 0, 1], [0, -1, 1, -1, 1, 0]])
    np.testing.assert_array_equal(stats.ETA, c)
    sig = stats.systematic_covariance_matrix(0.03, 0.015)
    np.testing.assert_allclose(np.diag(sig), 0.03**2)
    assert np.all(np.linalg.eigvalsh(sig) > 0)


def test_systematic_covariance_recovers_sigma_s_and_c(rng):
    # errors of the form S_ij = e_i - e_j with iid e: sigma_s² = 2 s², c² = s², PCC = 0.5;
    # and a generic Sigma_sys drawn as a Gaussian
    e = rng.normal(0.0, 0.02, (20000, 4))
    s = np.stack([e[:, i] - e[:, j] for i, j in stats.PAIRS], axis=1)
    sigma_s, c = stats.systematic_covariance(s)
    assert abs(sigma_s / (np.sqrt(2) * 0.02) - 1) < 0.02
    assert abs(c / 0.02 - 1) < 0.03
    cov = stats.systematic_covariance_matrix(0.03, np.sqrt(0.25) * 0.03)
    draws = rng.multivariate_normal(np.zeros(6), cov, size=40000)
    sigma_s, c = stats.systematic_covariance(draws)
    assert abs(sigma_s / 0.03 - 1) < 0.02
    assert abs(c**2 / sigma_s**2 - 0.25) < 0.02
    with pytest.raises(ValueError):
        stats.systematic_covariance(np.ones((3, 5)))


def test_pcc_of_magnification_consistent_errors_is_one_half(rng):
    """An identity of the paper's estimators: errors S = B d coming from four log-magnification
    errors d (any d, one mock at a time) give c² / sigma_s² = 1/2 exactly (eta = B B^T - 2 I
    and (B^T B)² = 4 B^T B for the 4-image incidence matrix B)."""
    b = np.zeros((6, 4))
    for a, (i, j) in enumerate(stats.PAIRS):
        b[a, i], b[a, j] = 1.0, -1.0
    np.testing.assert_array_equal(stats.ETA, b @ b.T - 2 * np.eye(6))
    for _ in range(5):
        d = rng.standard_t(2.0, size=(1, 4))  # heavy-tailed, one mock
        sigma_s, c = stats.systematic_covariance(d @ b.T)
        assert c**2 / sigma_s**2 == pytest.approx(0.5, rel=1e-12)


def test_statistical_covariance_fallback(rng):
    mcmc = np.diag(np.full(6, 0.04**2))
    tight = rng.multivariate_normal(np.zeros(6), mcmc, size=30)
    cov, kind = stats.statistical_covariance(tight, mcmc)
    assert kind == "mcmc"
    np.testing.assert_allclose(cov, mcmc / 30)
    wide = tight * 10.0
    cov, kind = stats.statistical_covariance(wide, mcmc)
    assert kind == "empirical"
    np.testing.assert_allclose(cov, np.cov(wide, rowvar=False))


def test_normalized_errors_and_flags():
    pred = np.array([0.1, 0.2, 0.3, 0.1, 0.2, 0.1])
    true = pred - np.array([0.0, 0.05, -0.15, 0.2, 0.0, 0.01])
    cov = np.diag(np.full(6, 0.03**2))
    d, nd = stats.normalized_errors(pred, cov, true)
    np.testing.assert_allclose(d, pred - true)
    np.testing.assert_allclose(nd, (pred - true) / np.sqrt(0.03**2 + 0.02**2))
    flags = stats.anomaly_flags(nd)
    np.testing.assert_array_equal(flags[3.0], np.abs(nd) > 3)
    assert flags[5.0].sum() == 1 and flags[3.0].sum() == 2
    with pytest.raises(ValueError):
        stats.normalized_errors(pred, cov[:5, :5], true)


def test_consistent_systematic_covariance_is_the_rank_three_form(rng):
    cov = stats.consistent_systematic_covariance(0.03)
    np.testing.assert_allclose(cov, stats.systematic_covariance_matrix(0.03, 0.03 / np.sqrt(2)),
                               atol=1e-16)
    assert np.linalg.matrix_rank(cov) == 3
    draws = rng.multivariate_normal(np.zeros(6), cov, size=20000)
    sigma_s, c = stats.systematic_covariance(draws)
    assert c**2 / sigma_s**2 == pytest.approx(0.5, rel=1e-9)
    assert sigma_s == pytest.approx(0.03, rel=0.03)
    with pytest.raises(ValueError):
        stats.consistent_systematic_covariance(-1.0)


def test_geometric_median_keeps_errors_magnification_consistent(rng):
    # realisations F = B M scattered in log-magnification: their geometric median is B m for
    # some m, so the paper's PCC estimator gives exactly 1/2 on F_true - median
    b = stats.INCIDENCE
    m = rng.normal(0.0, 0.05, (30, 4))
    med = stats.geometric_median(m @ b.T)
    m_fit, *_ = np.linalg.lstsq(b, med, rcond=None)
    np.testing.assert_allclose(b @ m_fit, med, atol=1e-12)
    sigma_s, c = stats.systematic_covariance((b @ rng.normal(size=4) - med)[None])
    assert c**2 / sigma_s**2 == pytest.approx(0.5, rel=1e-9)
