"""The uncertainty budgets of the fits' flux ratios: the macromodel's (NUTS draws or Laplace)
and the CAB's Sigma_stat + Sigma_sys (paper Appendix C), with jaxcab's own calibration of the
systematic budget by default (:data:`DEFAULT_SIGMA_S`, :data:`DEFAULT_PCC`)."""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from jaxcab.fit.fisher import fisher_forecast
from jaxcab.stats import (
    DEFAULT_PCC,
    DEFAULT_SIGMA_S,
    statistical_covariance,
    systematic_covariance_matrix,
)

__all__ = ["DEFAULT_PCC", "DEFAULT_SIGMA_S", "HALF_WIDTH_50", "CABUncertainty", "cab_laplace",
           "cab_uncertainty", "macro_laplace", "macro_uncertainty"]

#: half-width of the central 50% interval of a unit Gaussian
HALF_WIDTH_50 = 0.6744897501960817


def macro_laplace(source, result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(covariance, sigma, std)`` of a macromodel fit's flux ratios from the Laplace
    (Fisher) covariance at its best fit (:func:`~jaxcab.fit.fisher.fisher_forecast` on
    ``source``: a Mock's noiseless model, an Observation's data): ``sigma`` = the half-width
    of the central 50% interval of that Gaussian (0.6745 std, the paper's macromodel
    convention). ``ValueError`` where the Fisher matrix cannot be inverted."""
    cov = np.asarray(fisher_forecast(source, result).log_flux_ratio_covariance)
    std = np.sqrt(np.diag(cov))
    return cov, HALF_WIDTH_50 * std, std


def macro_uncertainty(posterior) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(covariance, sigma, std)`` of a macromodel's flux ratios: the (6, 6) covariance of
    the posterior draws, ``sigma`` the half-width of the central 50% credible interval (the
    paper's macromodel sigma_ij, §4: not rescaled to a Gaussian sigma) and the std."""
    return posterior.covariance, posterior.half_width_50, posterior.std


@dataclasses.dataclass(frozen=True)
class CABUncertainty:
    """The CAB budget (Appendix C): ``sigma_stat`` = Sigma_stat (6, 6), ``stat_kind``
    ("mcmc": Sigma_MCMC / N_s, or "empirical": the covariance of the realisations),
    ``sigma_sys`` = Sigma_sys (6, 6) from ``(sigma_s, c)``, ``covariance`` their sum,
    ``sigma`` (6,) ``sqrt(diag(covariance))``."""

    covariance: np.ndarray
    sigma: np.ndarray
    sigma_stat: np.ndarray
    sigma_sys: np.ndarray
    stat_kind: str
    sigma_s: float
    c: float


def cab_uncertainty(per_realization: Float[np.ndarray, "n_s 6"],
                    mcmc_covariance: Float[np.ndarray, "6 6"] | None, *,
                    sigma_s: float = DEFAULT_SIGMA_S, c: float | None = None,
                    max_ratio: float = 3.0) -> CABUncertainty:
    """Sigma_stat + Sigma_sys of the CAB estimator (Appendix C). ``per_realization``: the
    converged realisations' log flux ratios; ``mcmc_covariance``: Sigma_MCMC of one
    realisation's posterior (None: the empirical covariance, which needs N_s >= 2); Sigma_stat
    by :func:`jaxcab.stats.statistical_covariance` (Sigma_MCMC / N_s, or the empirical
    fallback), for N_s = 1 Sigma_MCMC itself. ``c`` defaults to ``sqrt(DEFAULT_PCC) sigma_s``."""
    if not sigma_s >= 0:
        raise ValueError(f"sigma_s must be >= 0, got {sigma_s!r}")
    c = float(np.sqrt(DEFAULT_PCC) * sigma_s) if c is None else float(c)
    per = np.asarray(per_realization, dtype=float)
    mcmc = None if mcmc_covariance is None else np.asarray(mcmc_covariance, dtype=float)
    if (mcmc is not None and per.ndim == 2 and per.shape[0] == 1 and per.shape[1] == 6
            and mcmc.shape == (6, 6)):
        stat, kind = mcmc, "mcmc"
    else:
        stat, kind = statistical_covariance(per, mcmc, max_ratio=max_ratio)
    sys = systematic_covariance_matrix(sigma_s, c)
    cov = stat + sys
    return CABUncertainty(cov, np.sqrt(np.diag(cov)), stat, sys, kind, float(sigma_s), c)


def cab_laplace(problem, data_k, setup, params_k, per_ok, sigma_s, c):
    """cab_uncertainty with the Fisher covariance at one realisation's best fit as
    Sigma_MCMC ("laplace"); the empirical fallback where the Fisher matrix is singular."""
    try:
        fc = fisher_forecast((problem, data_k), (setup, params_k), "cab")
        cov = np.asarray(fc.log_flux_ratio_covariance)
    except (ValueError, np.linalg.LinAlgError):
        cov = None
    if cov is not None and not np.all(np.isfinite(cov)):
        cov = None
    budget = cab_uncertainty(per_ok, cov, sigma_s=sigma_s, c=c)
    return dataclasses.replace(budget, stat_kind="laplace" if budget.stat_kind == "mcmc"
                               else budget.stat_kind)
