"""Posterior -> arviz InferenceData (jaxcab.fit.arviz): contents, diagnostics against
blackjax's split estimators (jaxcab.fit.sample.split_diagnostics), errors."""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit.arviz import flux_ratio_summary, to_inference_data
from jaxcab.fit.sample import Posterior, split_diagnostics
from jaxcab.stats import PAIR_LABELS, log_flux_ratios


def _ar1(rng, n, d, rho, drift=0.0):
    x = np.zeros((n, d))
    for t in range(1, n):
        x[t] = rho * x[t - 1] + np.sqrt(1 - rho**2) * rng.normal(size=d)
    return x + drift * np.linspace(-1, 1, n)[:, None] * np.arange(1, d + 1)


def _posterior(rng, n=400, rho=0.3, drift=0.0):
    """A synthetic chain with the structure of a NUTS Posterior."""
    u = _ar1(rng, n, 3, rho, drift)
    mu = np.exp(np.array([1.0, 1.2, 0.8, 0.5]) + 0.05 * _ar1(rng, n, 4, rho, drift))
    F = np.asarray(log_flux_ratios(mu))
    ess_F, rhat_F = split_diagnostics(F)
    ess_u, rhat_u = split_diagnostics(u)
    return Posterior(
        samples={"theta_E": 1.5 + 0.01 * u[:, 0], "ps_x": 0.1 * u[:, :3] + np.arange(3)},
        u=u, magnifications=mu, log_flux_ratios=F, logdensity=-0.5 * np.sum(u**2, 1),
        acceptance_rate=0.8, n_divergent=1, divergent=np.arange(n) == 7,
        num_integration_steps=np.full(n, 7), step_size=0.3, ess_F=ess_F, rhat_F=rhat_F,
        ess_u=ess_u, rhat_u=rhat_u, warmup_s=0.0, sample_s=0.0)


def test_contents(rng):
    p = _posterior(rng)
    idata = to_inference_data(p)  # one chain: split in two halves
    post = idata.posterior
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 200
    np.testing.assert_array_equal(post["theta_E"].values.reshape(-1), p.samples["theta_E"])
    np.testing.assert_array_equal(post["ps_x"].values.reshape(-1, 3), p.samples["ps_x"])
    np.testing.assert_array_equal(post["log_flux_ratios"].values.reshape(-1, 6),
                                  p.log_flux_ratios)
    assert list(post["log_flux_ratios"].coords["pair"].values) == list(PAIR_LABELS)
    stats = idata.sample_stats
    assert int(stats["diverging"].sum()) == 1
    np.testing.assert_array_equal(stats["lp"].values.reshape(-1), p.logdensity)
    # independent chains are chains; not split by default
    two = to_inference_data([p, _posterior(rng)])
    assert two.posterior.sizes["chain"] == 2 and two.posterior.sizes["draw"] == 400


def test_diagnostics_match_blackjax(rng):
    good = _posterior(rng, rho=0.3)
    s = flux_ratio_summary(good)
    assert list(s.index) == [f"log_flux_ratios[{k}]" for k in PAIR_LABELS]
    # arviz's rank-normalised ESS and blackjax's ESS of the same split chain agree ~20%
    np.testing.assert_allclose(s["ess_bulk"].values, good.ess_F, rtol=0.25)
    assert np.all(s["r_hat"].values < 1.02)
    # a drifting chain is flagged by both
    bad = _posterior(rng, rho=0.3, drift=3.0)
    s_bad = flux_ratio_summary(bad)
    assert np.all(s_bad["r_hat"].values > 1.1) and np.all(bad.rhat_F > 1.1)


def test_errors(rng):
    p = _posterior(rng)
    with pytest.raises(ValueError, match="Posterior"):
        to_inference_data([])
    with pytest.raises(ValueError, match="one length"):
        to_inference_data([p, _posterior(rng, n=300)])
    with pytest.raises(ValueError, match="at least 8"):
        to_inference_data(_posterior(rng, n=6))


def test_arviz_import_retries_after_the_stamp_file_race(monkeypatch):
    """The first import of arviz by two processes at once can fail in its stamp-file rename
    (FileNotFoundError); the import is retried once."""
    import builtins

    from jaxcab.fit import arviz as module

    real_import = builtins.__import__
    calls = []

    def flaky(name, *args, **kwargs):
        if name == "arviz":
            calls.append(name)
            if len(calls) == 1:
                raise FileNotFoundError("daily_warning.tmp -> daily_warning")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", flaky)
    az = module._import_arviz()
    assert calls == ["arviz", "arviz"] and hasattr(az, "InferenceData")
