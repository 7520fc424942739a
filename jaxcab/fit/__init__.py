"""Fitting (paper §3.2): the macromodel and CAB fits of a quad, their results, uncertainties,
forecasts and checks. The user API is exported here; the modules:

- ``_inputs``: the door, a Mock or an Observation -> the fit's inputs (:func:`fit_inputs`);
- ``_init``: initial guesses (the truth, a macromodel fit -> CAB: :func:`cab_init`);
- ``setups``: :class:`MacroModel`, :class:`CABModel` (parameters -> lens, source, quasars;
  their magnifications and log flux ratios); ``transforms``: :class:`ParameterSpace`;
- ``optimise``: :class:`Objective`, :class:`BFGSOptions`, :func:`minimise` (whitened,
  multi-start BFGS, vmapped over realisations); ``global_search``: starts from the images;
- ``macro``: :func:`fit_macromodel`; ``cab``: :func:`fit_cab`; ``results``: the result types;
- ``predict``: :func:`predict_flux_ratios`, the whole chain from an image (no truth);
- ``sample``: NUTS (:class:`NUTSOptions`, :func:`sample_posterior`); ``uncertainty``: the
  budgets; ``fisher``: :func:`fisher_forecast`; ``forecast_scan``: forecasts over a grid;
  ``resample``: residual resampling for real data; ``storage``: fit files; ``arviz``: ArviZ
  export;
- ``checks``: ``robustness`` (:func:`cab_robustness_check`), ``cutout_check``
  (:func:`cab_cutout_check`), ``source_order`` (:func:`source_order_bic`); ``far_side``:
  the mask of ``fit_cab(exclude="far_side")`` (:func:`far_side_mask`).
"""

from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import FitInputs, fit_inputs, with_cutout_size
from jaxcab.fit.cab import fit_cab
from jaxcab.fit.checks import (
    CutoutCheck,
    RobustnessCheck,
    SourceOrderBIC,
    cab_cutout_check,
    cab_robustness_check,
    robust_covariance,
    source_order_bic,
)
from jaxcab.fit.far_side import far_side_mask
from jaxcab.fit.fisher import Forecast, fisher_forecast
from jaxcab.fit.macro import fit_macromodel
from jaxcab.fit.optimise import BFGSOptions, Objective, minimise
from jaxcab.fit.predict import Prediction, predict_flux_ratios
from jaxcab.fit.results import CABResult, FitResult, NotConvergedError
from jaxcab.fit.sample import NUTSOptions, Posterior, sample_posterior
from jaxcab.fit.setups import (
    AbstractSetup,
    CABModel,
    MacroModel,
    cab_magnifications,
    cab_model_from_lens,
    macro_params,
    source_params,
)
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
    "AbstractSetup", "BFGSOptions", "CABModel", "CABResult", "CutoutCheck", "Ellipticity",
    "FitInputs", "FitResult", "Forecast", "Identity", "Interval", "MacroModel",
    "NUTSOptions", "NotConvergedError", "Objective", "ParameterSpace", "Positive", "Posterior",
    "Prediction",
    "RobustnessCheck", "SignedLog", "SourceOrderBIC", "Transform", "amplitude_angle",
    "cab_cutout_check", "cab_init", "cab_magnifications", "cab_model_from_lens",
    "cab_robustness_check", "components", "ellipticity_from_q_phi", "far_side_mask",
    "fisher_forecast", "fit_cab", "fit_inputs", "fit_macromodel", "macro_params", "minimise",
    "predict_flux_ratios",
    "q_phi_from_ellipticity", "robust_covariance", "sample_posterior", "source_order_bic",
    "source_params", "with_cutout_size",
]
