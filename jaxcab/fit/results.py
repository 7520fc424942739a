"""The result types of the fits: :class:`FitResult` (:func:`~jaxcab.fit.fit_macromodel`)
and :class:`CABResult` (:func:`~jaxcab.fit.fit_cab`); :class:`NotConvergedError`. Flux ratios
follow :mod:`jaxcab.stats`: natural logarithms, ``[F01, F02, F03, F12, F13, F23]``, image
k = cutout k."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxcab.fit.sample import Posterior
from jaxcab.fit.setups import CABModel, MacroModel
from jaxcab.stats import DEFAULT_PCC, DEFAULT_SIGMA_S, systematic_covariance_matrix


def method_of(setup: CABModel | MacroModel) -> str:
    """The method name (:mod:`jaxcab.vocabulary`) of a fit set-up."""
    if isinstance(setup, CABModel):
        return "cab"
    return "epl_shear_multipoles" if setup.multipoles else "epl_shear"


class NotConvergedError(ValueError):
    """A step that needs a converged fit found none (e.g. sampling after ``fit_cab`` where no
    realisation converged)."""


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """A macromodel fit. ``params``: best-fit constrained parameters (names:
    :mod:`jaxcab.fit.setups`); ``derived``: q, phi, gamma_ext, phi_ext (and a_m, phi_m) of
    the lens; ``magnifications`` (4,) |mu| and ``log_flux_ratios`` (6,) at the fitted image
    positions; ``loss`` (-log L + weak prior) and ``converged`` of the best start;
    ``grad_norm``: its whitened gradient norm at the end (``converged`` needs it small:
    :mod:`jaxcab.fit.optimise`); ``start_losses``, ``start_converged``, ``start_steps``
    (n_starts,) of every start;
    ``loss_start`` (the guess); ``compile_s``, ``run_s``. With ``sample=True``:
    ``posterior`` (:class:`~jaxcab.fit.sample.Posterior`), ``covariance`` (6, 6) of the
    flux-ratio draws, ``sigma`` (6,) half-width of their central 50% credible interval (the
    paper's macromodel sigma_ij), ``sigma_std`` (6,) their std; otherwise None.

    ``start_*`` are those of the multi-start stage; ``search`` records the rest:
    ``"info"`` (:class:`~jaxcab.fit.global_search.SearchInfo` of the point-source stage, None
    with an ``init``), ``"polish_losses"``, ``"polish_converged"``, ``"polish_steps"`` (the
    restart from the best start with the preconditioner recomputed there), ``"screened"``,
    ``"polish_screened"`` (n_starts,) the starts each stage's screen stopped
    (:class:`~jaxcab.fit.optimise.BFGSOptions` ``screen_steps``) and
    ``"best_stage"`` ("starts" | "polish"). With ``fit_macromodel(certify=True)``:
    ``hess_min``, ``hess_max`` (extreme eigenvalues of the whitened Hessian at the best fit)
    and ``certified`` (:mod:`~jaxcab.fit.certify`); otherwise None."""

    model: MacroModel
    params: dict[str, np.ndarray]
    derived: dict[str, float]
    magnifications: np.ndarray
    log_flux_ratios: np.ndarray
    loss: float
    converged: bool
    start_losses: np.ndarray
    start_converged: np.ndarray
    start_steps: np.ndarray
    loss_start: float
    compile_s: float
    run_s: float
    covariance: np.ndarray | None = None
    sigma: np.ndarray | None = None
    sigma_std: np.ndarray | None = None
    posterior: Posterior | None = None
    search: dict | None = None
    grad_norm: float | None = None
    hess_min: float | None = None
    hess_max: float | None = None
    certified: bool | None = None

    @property
    def method(self) -> str:
        """``"epl_shear"`` or ``"epl_shear_multipoles"`` (:mod:`jaxcab.vocabulary`)."""
        return method_of(self.model)

    @property
    def lens(self):
        """The fitted lens object."""
        return self.model.lens({k: jnp.asarray(v) for k, v in self.params.items()})


@dataclasses.dataclass(frozen=True, eq=False)
class CABResult:
    """A CAB fit over ``N_s`` noise realisations.

    ``params``: best-fit constrained parameters, each with a leading ``N_s`` axis;
    ``per_realization`` (N_s, 6) log flux ratios; ``log_flux_ratios`` (6,) their geometric
    median over the converged realisations (NaN if none converged); ``converged`` (N_s,)
    (best start of each realisation), ``converged_all``; ``losses``, ``steps``
    (N_s, n_starts); ``best`` (N_s,) start index; ``loss_start`` (the guess on realisation
    0); ``compile_s``, ``run_s`` (the one vmapped call); ``whiten`` the optimiser's
    preconditioner (``minimise(whiten=...)`` repeats a fit exactly). With ``sample=True``
    (Appendix C): ``posterior`` (NUTS on realisation ``sampled_realization``),
    ``sigma_stat`` (6, 6) Sigma_stat and ``stat_kind`` ("mcmc" | "empirical"; with
    ``sample="laplace"`` "laplace" | "empirical" and no ``posterior``),
    ``sigma_sys`` (6, 6) Sigma_sys of ``(sigma_s, c)``, ``covariance`` (6, 6) their sum,
    ``sigma`` (6,) sqrt of its diagonal; otherwise None. ``excluded_pixels``: cutout pixels
    left out of the likelihood (``fit_cab(exclude=...)``). ``grad_norm`` (N_s,): the whitened
    gradient norm at the end of each realisation's best start. With ``fit_cab(certify=True)``:
    ``hess_min``, ``hess_max`` (N_s,) extreme eigenvalues of the whitened Hessian there and
    ``certified`` (N_s,) (:mod:`~jaxcab.fit.certify`); otherwise None.
    """

    model: CABModel
    init: dict[str, np.ndarray]
    params: dict[str, np.ndarray]
    per_realization: np.ndarray
    log_flux_ratios: np.ndarray
    converged: np.ndarray
    losses: np.ndarray
    steps: np.ndarray
    best: np.ndarray
    loss_start: float
    compile_s: float
    run_s: float
    whiten: tuple[np.ndarray, np.ndarray]
    covariance: np.ndarray | None = None
    sigma: np.ndarray | None = None
    sigma_stat: np.ndarray | None = None
    sigma_sys: np.ndarray | None = None
    stat_kind: str | None = None
    sigma_s: float | None = None
    c: float | None = None
    posterior: Posterior | None = None
    sampled_realization: int | None = None
    excluded_pixels: int = 0
    grad_norm: np.ndarray | None = None
    hess_min: np.ndarray | None = None
    hess_max: np.ndarray | None = None
    certified: np.ndarray | None = None

    @property
    def method(self) -> str:
        """``"cab"`` (:mod:`jaxcab.vocabulary`)."""
        return "cab"

    @property
    def converged_all(self) -> bool:
        return bool(np.all(self.converged))

    @property
    def n_converged(self) -> int:
        return int(np.sum(self.converged))

    def empirical_covariance(self, sigma_s: float = DEFAULT_SIGMA_S,
                             c: float | None = None) -> np.ndarray | None:
        """(6, 6) covariance of the prediction without NUTS: the covariance of the converged
        realisations' best fits divided by their number (the standard error of their mean,
        the counterpart of Sigma_MCMC / N_s) plus Sigma_sys(sigma_s, c) (``c`` default
        ``sqrt(DEFAULT_PCC) sigma_s``); None with fewer than 2 converged realisations."""
        ok = np.asarray(self.converged) & np.all(np.isfinite(self.per_realization), axis=1)
        if ok.sum() < 2:
            return None
        c = float(np.sqrt(DEFAULT_PCC) * sigma_s) if c is None else float(c)
        stat = np.cov(self.per_realization[ok], rowvar=False) / ok.sum()
        return stat + systematic_covariance_matrix(sigma_s, c)
