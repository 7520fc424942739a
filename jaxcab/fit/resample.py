"""Noise realisations for real data: residual resampling around an acceptable fit.

Paper §3.2.3 (footnote): for real data the noise is not known, so the ``N_s`` data sets of the
CAB fits are drawn from the residuals of an acceptable fit. Here (used by
:func:`jaxcab.fit.fit_cab` on an :class:`~jaxcab.observation.Observation` with a
:class:`~jaxcab.fit.FitResult` as ``init``):

1. the best-fit model cutouts ``m`` of the fit (amplitudes solved linearly on the data, as in
   the fit) and the residuals ``r = d - m`` on the real cutout pixels;
2. the rms ``sigma``: the given noise map, or the model-based ``sqrt(sigma_bkg² + max(m, 0) /
   t_exp)``, plus the PSF-model variance around the quasar images where the PSF has a
   variance map (:func:`jaxcab.likelihood.imaging.psf_variance`): the variance the
   likelihood uses, so that the PSF residuals at the quasar cores are not moved, at their
   full size, onto faint arc pixels;
3. realisation ``k`` = ``m + sigma * r*``, with ``r*`` drawn per pixel, independently and with
   replacement, from the pool of normalised residuals ``r / sigma`` of all cutout pixels
   (:func:`jaxcab.imaging.noise.resample_residuals`): the empirical noise distribution at the
   local noise level; spatial correlations are not reproduced.

The fit is "acceptable" when its reduced chi² is near 1; :func:`residual_realizations` returns
it (``chi2_reduced``) and raises ``ValueError`` above ``max_chi2_reduced`` (default 3), where
the residuals hold model structure rather than noise.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from jaxcab._checks import is_int
from jaxcab.imaging.noise import resample_residuals
from jaxcab.likelihood.imaging import likelihood_variance, log_likelihood
from jaxcab.likelihood.problem import CutoutData, CutoutProblem

#: Largest reduced chi² of a fit whose residuals are resampled as noise.
DEFAULT_MAX_CHI2_REDUCED = 3.0


@dataclasses.dataclass(frozen=True, eq=False)
class ResidualRealizations:
    """``images`` (n, n_cut, H, W): the new data sets (0 on padded pixels); ``model``
    (n_cut, H, W): the best-fit model cutouts; ``sigma`` (n_cut, H, W): the rms used (1 on
    padded pixels); ``chi2_reduced``: chi² / number of cutout pixels of the fit."""

    images: np.ndarray
    model: np.ndarray
    sigma: np.ndarray
    chi2_reduced: float


def residual_realizations(
    key: PRNGKeyArray,
    problem: CutoutProblem,
    data: CutoutData,
    setup,
    params: dict,
    n: int,
    *,
    max_chi2_reduced: float = DEFAULT_MAX_CHI2_REDUCED,
) -> ResidualRealizations:
    """``n`` data sets resampled from the residuals of the fit ``(setup, params)`` (a
    :class:`~jaxcab.fit.MacroModel` or :class:`~jaxcab.fit.CABModel` and its constrained
    parameters) to ``data`` (one stack, not a batch); see the module docstring."""
    if data.batched:
        raise ValueError("residual resampling needs the one observed data set, not a batch")
    if not is_int(n) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    p = {k: jnp.asarray(v) for k, v in params.items()}
    built = setup.build(p)
    res = log_likelihood(problem, data, *built)
    mask = np.asarray(problem.mask)
    model = np.where(mask, np.asarray(res.model), 0.0)
    chi2_red = float(res.chi2) / problem.n_pixels
    if not np.isfinite(chi2_red) or chi2_red > max_chi2_reduced:
        raise ValueError(
            f"the fit's reduced chi² is {chi2_red:.3g} > {max_chi2_reduced}: its residuals are "
            "not noise; improve the fit (or raise max_chi2_reduced) before resampling them"
        )
    var = np.asarray(likelihood_variance(problem, data, jnp.asarray(model), built[2]))
    sigma = np.where(mask, np.sqrt(var), 1.0)
    residuals = np.where(mask, np.asarray(data.data) - model, 0.0)
    draws = np.asarray(resample_residuals(key, residuals, sigma, int(n), mask=mask))
    images = np.where(mask, model + draws, 0.0)
    return ResidualRealizations(images, model, sigma, chi2_red)
