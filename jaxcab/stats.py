"""Log flux ratios and the statistics of flux-ratio predictions.

Conventions (paper Eq. log_mag_log_FR): natural logarithms, M_i = ln|mu_i| and
F_ij = M_i - M_j, collected in the order :data:`PAIRS` = (0,1), (0,2), (0,3), (1,2), (1,3), (2,3).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
"""The six image pairs (i, j) of the flux-ratio vector [F01, F02, F03, F12, F13, F23]."""

PAIR_LABELS: tuple[str, ...] = tuple(f"F{i}{j}" for i, j in PAIRS)

#: the paper's baseline CAB systematic budget (Table tab:sys_uncert, 2" cutouts, 80 mas PSF,
#: 50 mas pixels): sigma_s = 0.030 and PCC = 0.24 (in the paper's normalisation)
PAPER_SIGMA_S = 0.030
PAPER_PCC = 0.24
#: jaxcab's own calibration of the default set-up (baseline, 2" cutouts, 80 mas PSF, 50 mas
#: pixels; 100 noiseless mocks at the SNR of the 27-mock suite, P_min = 700, SIE + MST CAB
#: from the truth, 99 certified): the paper's estimator gives sigma_s = 0.181 +- 0.071
#: (bootstrap; robust 1.4826 median |S| = 0.050) and PCC = c² / sigma_s² = 1/2 (exact for
#: magnification-consistent errors). Made by ``examples/sys_uncert.py``, row
#: ``c2.0-baseline-noiseless-pmin700`` of ``examples/results/sys_uncert/table.csv``.
#: Re-estimate both for your set-up: :func:`jaxcab.campaign.calibrate.calibrate_systematics`.
DEFAULT_SIGMA_S = 0.18
DEFAULT_PCC = 0.5
#: measurement uncertainty of the observed log flux ratios (paper §4, JWST)
SIGMA_MEAS = 0.02

_I = np.array([i for i, _ in PAIRS])
_J = np.array([j for _, j in PAIRS])


def log_flux_ratios(fluxes: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 6"]:
    """[F01, F02, F03, F12, F13, F23] from four magnifications or fluxes (signs ignored)."""
    f = jnp.asarray(fluxes, dtype=jnp.float64)
    if f.shape[-1:] != (4,):
        raise ValueError(f"need 4 magnifications/fluxes on the last axis, got shape {f.shape}")
    m = jnp.log(jnp.abs(f))
    return m[..., _I] - m[..., _J]


# ------------------------------------------------------------------------------------------
# the CAB estimator and its uncertainty budget (paper Eq. log_FR_estimator, Appendix C)


def geometric_median(
    points: Float[ArrayLike, "n d"],
    *,
    weights: Float[ArrayLike, " n"] | None = None,
    tol: float = 1e-10,
    max_iter: int = 1000,
) -> np.ndarray:
    """The geometric median of ``n`` points in ``d`` dimensions (Weiszfeld's algorithm, with
    the Vardi & Zhang (2000) step at a data point so it converges even when the median is
    one of the points). Used on the N_s x 6 CAB log-flux-ratio vectors.

    Returns the (d,) median; ``ValueError`` for an empty or non-finite sample.
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"points must have shape (n >= 1, d), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points must be finite (a failed fit should be dropped first)")
    w = np.ones(x.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (x.shape[0],) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be non-negative, one per point, not all zero")
    y = np.average(x, axis=0, weights=w)
    scale = max(float(np.max(np.abs(x - y))), 1e-300)
    for _ in range(max_iter):
        d = np.linalg.norm(x - y, axis=1)
        at = d <= 1e-15 * scale
        inv = np.where(at, 0.0, w / np.where(at, 1.0, d))
        t = (inv[:, None] * x).sum(axis=0) / inv.sum() if inv.sum() > 0 else y
        eta = w[at].sum()
        if eta > 0:  # Vardi-Zhang: y is a data point
            r = np.linalg.norm((inv[:, None] * (x - y)).sum(axis=0))
            gamma = min(1.0, eta / r) if r > 0 else 1.0
            y_new = (1.0 - gamma) * t + gamma * y
        else:
            y_new = t
        if np.linalg.norm(y_new - y) <= tol * scale:
            return y_new
        y = y_new
    return y


def _eta_matrix() -> np.ndarray:
    """eta_{ijkl} = d_ik + d_jl - d_il - d_jk - 2 d_ik d_jl over the pairs of :data:`PAIRS`."""
    eta = np.zeros((6, 6))
    for a, (i, j) in enumerate(PAIRS):
        for b, (k, l) in enumerate(PAIRS):
            dik, djl, dil, djk = (float(u == v) for u, v in ((i, k), (j, l), (i, l), (j, k)))
            eta[a, b] = dik + djl - dil - djk - 2.0 * dik * djl
    return eta


ETA = _eta_matrix()
"""eta_{ijkl} of Appendix C: +1 / -1 for two flux ratios sharing one label with the same /
opposite sign, 0 otherwise (and on the diagonal)."""


def _incidence() -> np.ndarray:
    b = np.zeros((6, 4))
    for a, (i, j) in enumerate(PAIRS):
        b[a, i], b[a, j] = 1.0, -1.0
    return b


INCIDENCE = _incidence()
"""B (6, 4): F = B M for log-magnifications M, rows in :data:`PAIRS` order."""


def systematic_covariance_matrix(sigma_s: float, c: float) -> np.ndarray:
    """Sigma_sys of Appendix C: sigma_s² on the diagonal, ± c² between flux ratios with one
    common label (sign from :data:`ETA`), 0 between disjoint pairs."""
    return sigma_s**2 * np.eye(6) + c**2 * ETA


def consistent_systematic_covariance(sigma_s: float) -> np.ndarray:
    """(sigma_s² / 2) B B^T: the rank-3 covariance of magnification-consistent errors (iid
    errors of variance sigma_s² / 2 on each ln|mu_i|). Equal to
    ``systematic_covariance_matrix(sigma_s, sigma_s / sqrt(2))``, i.e. PCC = 1/2."""
    if not (np.isfinite(sigma_s) and sigma_s >= 0):
        raise ValueError(f"sigma_s must be finite and >= 0, got {sigma_s!r}")
    return 0.5 * sigma_s**2 * INCIDENCE @ INCIDENCE.T


def systematic_covariance(errors: Float[ArrayLike, "n_mock 6"]) -> tuple[float, float]:
    """(sigma_s, c) from the systematic errors S = F_true - F_hat of high-SNR mocks (one row
    per mock, flux ratios in :data:`PAIRS` order), by the paper's estimators:

        sigma_s² = sum_p sum_ij S_ij² / (6 N),   c² = sum_p S^T eta S / (24 N).

    c is returned as sqrt(c²) with the sign of c² (c² < 0 would mean anticorrelation against
    the model's expectation). Convention: jaxcab's PCC is c² / sigma_s², the off-diagonal of
    :func:`systematic_covariance_matrix` over its diagonal.

    Errors consistent with four log-magnifications, S = B d (:data:`INCIDENCE`), give
    c² / sigma_s² = 1/2 exactly, mock by mock (ETA = B B^T - 2 I and (B^T B)² = 4 B^T B). The
    CAB estimator keeps that form: each realisation's F lies in the 3-D column space of B, and
    so does their geometric median (a limit of convex combinations). A PCC off 1/2 therefore
    needs errors that are not magnification-consistent. The paper's Table sys_uncert reports
    0.21-0.25, which this estimator cannot give on such errors (a normalisation over 12 pairs,
    or the square of the correlation, would give 0.25).
    """
    s = np.asarray(errors, dtype=float)
    if s.ndim != 2 or s.shape[1] != 6 or s.shape[0] == 0:
        raise ValueError(f"errors must have shape (n_mock >= 1, 6), got {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("errors must be finite")
    n = s.shape[0]
    sigma2 = float(np.sum(s**2) / (6 * n))
    c2 = float(np.einsum("pa,ab,pb->", s, ETA, s) / (24 * n))
    return float(np.sqrt(sigma2)), float(np.sign(c2) * np.sqrt(abs(c2)))


def statistical_covariance(
    per_realization: Float[ArrayLike, "n_s 6"],
    mcmc_covariance: Float[ArrayLike, "6 6"] | None = None,
    *,
    max_ratio: float = 3.0,
) -> tuple[np.ndarray, str]:
    """Sigma_stat of the CAB estimator (Appendix C, Eq. Sigma_stat).

    With the covariance of one realisation's posterior (NUTS), Sigma_stat = Sigma_MCMC / N_s;
    the paper warns this breaks down when the best fits of the realisations scatter more
    than their posteriors allow, and then uses the empirical covariance of the realisations.
    Rule used here: the empirical covariance is taken when its diagonal exceeds
    ``max_ratio``² x the MCMC one for any flux ratio (or when no MCMC covariance is given).
    Returns (Sigma_stat, "mcmc" | "empirical").
    """
    f = np.asarray(per_realization, dtype=float)
    if f.ndim != 2 or f.shape[1] != 6 or f.shape[0] < 2:
        raise ValueError(f"per_realization must have shape (N_s >= 2, 6), got {f.shape}")
    n_s = f.shape[0]
    empirical = np.cov(f, rowvar=False)
    if mcmc_covariance is None:
        return empirical, "empirical"
    mcmc = np.asarray(mcmc_covariance, dtype=float)
    if mcmc.shape != (6, 6):
        raise ValueError(f"mcmc_covariance must be 6 x 6, got {mcmc.shape}")
    if np.any(np.diag(empirical) > max_ratio**2 * np.diag(mcmc)):
        return empirical, "empirical"
    return mcmc / n_s, "mcmc"


def normalized_errors(
    pred: Float[ArrayLike, "*b 6"],
    cov: Float[ArrayLike, "*b 6 6"],
    true: Float[ArrayLike, "*b 6"],
    sigma_meas: float = 0.02,
) -> tuple[np.ndarray, np.ndarray]:
    """(Delta F, delta F) of paper Eq. prediction_errors: Delta F = F_pred - F_true and
    delta F = Delta F / sqrt(sigma_ij² + sigma_meas²), sigma_ij² the diagonal of ``cov``."""
    p = np.asarray(pred, dtype=float)
    t = np.asarray(true, dtype=float)
    c = np.asarray(cov, dtype=float)
    if p.shape[-1] != 6 or t.shape != p.shape or c.shape != p.shape + (6,):
        raise ValueError(f"need pred, true (..., 6) and cov (..., 6, 6); got {p.shape}, "
                         f"{t.shape}, {c.shape}")
    if not sigma_meas >= 0:
        raise ValueError(f"sigma_meas must be >= 0, got {sigma_meas!r}")
    var = np.diagonal(c, axis1=-2, axis2=-1)
    if np.any(var < 0):
        raise ValueError("cov has a negative variance on its diagonal")
    delta = p - t
    return delta, delta / np.sqrt(var + sigma_meas**2)


def anomaly_flags(
    normalized: Float[ArrayLike, "*b 6"], levels=(3.0, 5.0)
) -> dict[float, np.ndarray]:
    """For each level k (default 3 and 5 sigma): |delta F| > k, elementwise."""
    d = np.abs(np.asarray(normalized, dtype=float))
    return {float(k): d > k for k in levels}


def total_covariance(sigma_stat: Float[ArrayLike, "6 6"], sigma_s: float, c: float) -> np.ndarray:
    """Sigma_stat + Sigma_sys: the covariance of F_true around the CAB estimator; its
    diagonal is sigma_ij² = (sigma_ij^[1])² / N_s + sigma_s² when Sigma_stat = Sigma_MCMC / N_s."""
    return np.asarray(sigma_stat, dtype=float) + systematic_covariance_matrix(sigma_s, c)
