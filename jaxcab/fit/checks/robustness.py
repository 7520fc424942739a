"""Robustness of a CAB prediction to the analysis choices, and an uncertainty that includes it.

The paper's Appendix App:cutout advises varying the cutout size and checking that the CAB
prediction does not move; its Σ_sys is calibrated on high-SNR mocks whose source is a smooth
Sérsic, so it leaves out the source-model error ("this uncertainty budget does not include
... uncertainty due to source light reconstruction", App. uncertainties). Both are choices
whose error does not average out over the N_s noise realisations: Σ_stat = Σ_MCMC / N_s
shrinks, the bias stays.

:func:`cab_robustness_check` refits the same realisations under variants of the analysis
(by default: 24-pixel cutouts, the paper's App:cutout remedy near critical curves; and
shapelet order 12 instead of 5, the source model) and returns the shifts of the
predictions, plus :func:`robust_covariance`: the base covariance with each variant's shift
added as one systematic direction, ``Sigma_0 + sum_v d_v d_v^T`` with ``d_v = F_v - F_0``.


Measurements: ``examples/results/README.md`` §11 and §12.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping

import numpy as np
from jaxtyping import ArrayLike, Float

from jaxcab.fit._inputs import with_cutout_size
from jaxcab.fit.cab import fit_cab
from jaxcab.fit.results import CABResult
from jaxcab.mocks import Mock
from jaxcab.observation import Observation
from jaxcab.stats import DEFAULT_SIGMA_S

#: the default variants of :func:`cab_robustness_check`: options of :func:`fit_cab` plus
#: ``cutout_size`` (default side in pixels, :func:`~jaxcab.fit.with_cutout_size`)
DEFAULT_VARIANTS: dict[str, dict] = {
    "base": {},
    "24 px cutouts": {"cutout_size": 24},
    "n_max 12": {"n_max": 12},
}


def robust_covariance(f0: Float[ArrayLike, " 6"], cov0: Float[ArrayLike, "6 6"],
                      f_variants: Float[ArrayLike, "n 6"]) -> np.ndarray:
    """``cov0 + sum_v d_v d_v^T``, ``d_v = f_v - f0`` (6, 6): the shift of each variant's
    prediction ``f_variants[v]`` from the base prediction ``f0`` as a systematic direction
    (a variant that does not move adds nothing; non-finite shifts give NaN)."""
    f0, cov0 = np.asarray(f0, dtype=float), np.asarray(cov0, dtype=float)
    fv = np.atleast_2d(np.asarray(f_variants, dtype=float))
    if f0.shape != (6,) or cov0.shape != (6, 6) or fv.shape[-1] != 6:
        raise ValueError(f"need f0 (6,), cov0 (6, 6) and f_variants (n, 6); got {f0.shape}, "
                         f"{cov0.shape}, {fv.shape}")
    d = fv - f0
    return cov0 + d.T @ d


def _sigma(result: CABResult, sigma_s: float, c: float | None) -> tuple[np.ndarray, np.ndarray]:
    """``(covariance, sigma)`` of a result: its budget (NUTS / Laplace) or, without sampling,
    :meth:`CABResult.empirical_covariance`; NaN where neither exists."""
    cov = result.covariance
    if cov is None:
        cov = result.empirical_covariance(sigma_s, c)
    if cov is None:
        return np.full((6, 6), np.nan), np.full(6, np.nan)
    return np.asarray(cov), np.sqrt(np.clip(np.diag(cov), 0.0, None))


@dataclasses.dataclass(frozen=True)
class RobustnessCheck:
    """CAB predictions of one data set under several variants of the analysis.

    ``labels`` (n,) the variants, the first the base; ``results`` one :class:`CABResult`
    each; ``log_flux_ratios`` (n, 6); ``sigma`` (n, 6) each result's own; ``shift``
    (n, n, 6) ``|F_a - F_b| / sqrt(sigma_a² + sigma_b²)`` and ``max_shift`` its maximum (a
    heuristic: the fits share the data, so the shifts are not independent Gaussians);
    ``covariance`` (6, 6) :func:`robust_covariance` of the base with the other variants and
    ``sigma_robust`` (6,) its diagonal's root.
    """

    labels: tuple[str, ...]
    results: tuple[CABResult, ...]
    log_flux_ratios: np.ndarray
    sigma: np.ndarray
    shift: np.ndarray
    max_shift: float
    covariance: np.ndarray
    sigma_robust: np.ndarray


def _variant_data(mock_or_data, options: dict, min_size: int):
    options = dict(options)
    size = options.pop("cutout_size", None)
    if size is not None:
        mock_or_data = with_cutout_size(mock_or_data, size, min_size)
    return mock_or_data, options


def cab_robustness_check(mock_or_data: Mock | Observation,
                         variants: Mapping[str, dict] | None = None,
                         n_realizations: int = 30, init="truth", seed: int = 0, *,
                         min_size: int = 10, sigma_s: float = DEFAULT_SIGMA_S,
                         c: float | None = None, log=print,
                         **fit_cab_options) -> RobustnessCheck:
    """:func:`~jaxcab.fit.fit_cab` of ``mock_or_data`` under each of ``variants`` (label ->
    options of ``fit_cab``, plus ``cutout_size``; default :data:`DEFAULT_VARIANTS`; the first
    is the base, at least two), same realisations (``seed``), same ``init``;
    ``fit_cab_options`` go to every fit (a variant's own options win). Returns a
    :class:`RobustnessCheck`. Each variant of another shape compiles its own fit. ``log``: a
    progress line per variant (None: silent)."""
    variants = dict(DEFAULT_VARIANTS if variants is None else variants)
    if len(variants) < 2:
        raise ValueError(f"give at least two variants (the first is the base), got "
                         f"{list(variants)}")
    for label, opts in variants.items():
        if not isinstance(opts, Mapping):
            raise ValueError(f"variant {label!r}: options must be a mapping of fit_cab "
                             f"keywords (plus cutout_size), got {opts!r}")
    results = []
    for k, (label, opts) in enumerate(variants.items()):
        data_k, opts_k = _variant_data(mock_or_data, opts, min_size)
        res = fit_cab(data_k, n_realizations, init, seed, sigma_s=sigma_s, c=c,
                      **{**fit_cab_options, **opts_k})
        results.append(res)
        if log is not None:
            log(f"robustness check {k + 1}/{len(variants)}: {label}, converged "
                f"{res.n_converged}/{res.converged.size}, {res.compile_s + res.run_s:.0f} s")
    f = np.stack([r.log_flux_ratios for r in results])
    covs, sig = zip(*(_sigma(r, sigma_s, c) for r in results), strict=True)
    sig = np.stack(sig)
    n = len(results)
    shift = np.zeros((n, n, 6))
    for a, b in itertools.combinations(range(n), 2):
        shift[a, b] = shift[b, a] = np.abs(f[a] - f[b]) / np.sqrt(sig[a] ** 2 + sig[b] ** 2)
    cov = robust_covariance(f[0], covs[0], f[1:])
    return RobustnessCheck(tuple(variants), tuple(results), f, sig, shift,
                           float(np.nanmax(shift)), cov,
                           np.sqrt(np.clip(np.diag(cov), 0.0, None)))
