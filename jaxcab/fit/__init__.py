"""Fitting: parameter transforms, the macromodel and CAB set-ups, multi-start BFGS vmapped over
noise realisations, and the result objects (paper §3.2).

- ``transforms``: bijections constrained <-> unconstrained, :class:`ParameterSpace`;
- ``models``: :class:`MacroModel`, :class:`CABModel` (parameters -> lens, source, quasars);
- ``optimise``: :func:`minimise` (BFGS, whitened, multi-start, vmapped);
- ``results``: :func:`fit_macromodel` -> :class:`FitResult`, :func:`fit_cab` ->
  :class:`CABResult`;
- ``cutout_check``: :func:`cab_cutout_check`, the CAB prediction at several cutout sizes;
- ``robustness``: :func:`cab_robustness_check`, the CAB prediction under variants of the
  analysis (cutout size, source model) and a covariance that includes their shifts;
- ``source_order``: :func:`source_order_bic`, the source's shapelet order by BIC.
"""

from jaxcab.fit.cutout_check import CutoutCheck, cab_cutout_check, with_cutout_size
from jaxcab.fit.far_side import far_side_mask
from jaxcab.fit.models import (
    CABModel,
    MacroModel,
    cab_magnifications,
    cab_model_from_lens,
    macro_params,
    source_params,
)
from jaxcab.fit.optimise import Optimisation, fd_hessian, loss_function, make_starts, minimise
from jaxcab.fit.results import CABResult, FitResult, cab_init, fit_cab, fit_macromodel
from jaxcab.fit.robustness import RobustnessCheck, cab_robustness_check, robust_covariance
from jaxcab.fit.source_order import SourceOrderBIC, source_order_bic
from jaxcab.fit.transforms import (
    Ellipticity,
    Identity,
    Interval,
    ParameterSpace,
    Positive,
    SignedLog,
    Transform,
    amplitude_angle,
    components,
    ellipticity_from_q_phi,
    q_phi_from_ellipticity,
)

__all__ = [
    "CABModel", "CABResult", "CutoutCheck", "Ellipticity", "FitResult", "Identity", "Interval",
    "MacroModel", "Optimisation", "ParameterSpace", "Positive", "RobustnessCheck", "SignedLog",
    "SourceOrderBIC",
    "Transform", "amplitude_angle", "cab_cutout_check", "cab_init", "cab_magnifications",
    "cab_model_from_lens", "cab_robustness_check", "components", "ellipticity_from_q_phi",
    "far_side_mask", "fd_hessian", "fit_cab", "fit_macromodel", "loss_function",
    "macro_params", "make_starts", "minimise", "q_phi_from_ellipticity", "robust_covariance",
    "source_order_bic", "source_params", "with_cutout_size",
]
